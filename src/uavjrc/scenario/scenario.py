"""Scenarios: the ground targets and the parameters, with the TOML format of docs/reference.md §5."""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..core import model
from ..core.channel import ChannelModel, FixedProbabilityChannel, channel_to_dict, make_channel
from ..core.errors import InputError
from ..core.numeric import Array, finite_float, short_repr
from ..core.params import _BOXES, Params, make_params
from ..core.util import atomic_write_text, read_text
from ..core.validation import as_number_array, normalise_weights
from .geo import GeoFrame, rename_fence_field
from .sites import LaunchSite, check_sites, parse_sites
from .vehicle import VehicleParams, make_vehicle, vehicle_changes

_TARGET_KEYS = {"x", "y", "weight", "rcs_m2", "name"}


@dataclass(frozen=True)
class Scenario:
    """Ground targets and parameters of one problem instance.

    Attributes
    ----------
    targets : ndarray (N, 2)
        Target ground positions (x_n, y_n) [m]; one UAV is assigned to each.
    params : Params
        System parameters.
    weights : ndarray (N,)
        Objective weights w_n, normalised to sum to one.
    rcs : ndarray (N,)
        Radar cross-section sigma_n of each target [m^2].
    name : str
        A label carried into results.
    channel : ChannelModel
        UAV-FBS channel model (the scenario's ``[channel]`` table); the paper's by default.
    geo : GeoFrame, optional
        Where the local frame is on the Earth (origin, geofence); see :mod:`uavjrc.scenario.geo`.
    target_names : tuple of str, optional
        One label per target, carried into results and exports.
    vehicle, fbs_vehicle : VehicleParams
        The UAVs' and the FBS's airframe (``[vehicle]``, ``[fbs_vehicle]``); the
        FBS takes the UAVs' values unless given. See docs/mission.md.
    launch : tuple of LaunchSite
        The launch sites (``[[launch]]``); one site with one pad at the origin by default.
    """

    targets: Array
    params: Params = field(default_factory=Params)
    weights: Array | None = None
    rcs: Array | None = None
    name: str = "scenario"
    channel: ChannelModel = field(default_factory=FixedProbabilityChannel)
    geo: GeoFrame | None = None
    target_names: tuple[str, ...] | None = None
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    fbs_vehicle: VehicleParams | None = None
    launch: tuple[LaunchSite, ...] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.params, Params):
            raise InputError(f"must be a Params object, got {type(self.params).__name__}", None, "params")
        t = as_number_array(self.targets, "targets", None)
        if t.ndim != 2 or t.shape[1] not in (2, 3) or len(t) == 0:
            raise InputError(f"need at least one target as [x, y], got shape {t.shape}", None, "targets")
        if t.shape[1] == 3 and np.any(t[:, 2] != 0):
            k = int(np.flatnonzero(t[:, 2] != 0)[0])
            raise InputError(f"ground targets have z = 0, got {float(t[k, 2])!r}", None, f"targets[{k}]")
        n = len(t)
        w = np.ones(n) if self.weights is None else self.weights
        r = np.full(n, self.params.rcs_m2) if self.rcs is None else as_number_array(self.rcs, "rcs_m2", None)
        object.__setattr__(self, "targets", t[:, :2].copy())
        object.__setattr__(self, "weights", normalise_weights(w, n))
        object.__setattr__(self, "rcs", r)
        try:  # a name or a [channel] table is accepted as well as a model
            object.__setattr__(self, "channel", make_channel(self.channel))
        except InputError:  # a parameter out of range names its field (channel.a)
            raise
        except ValueError as exc:
            raise InputError(str(exc), None, "channel") from None
        if self.target_names is not None:
            names = tuple(str(v) for v in self.target_names)
            if len(names) != n:
                raise InputError(f"must hold {n} names (one per target), got {len(names)}", None, "target_names")
            object.__setattr__(self, "target_names", names)
        self._check()
        if self.geo is not None:
            self.geo.check_range(self.targets, None, "targets")
            self.geo.check_targets(self.targets, None, "targets")
            try:
                self.geo.check_within_box(self.params, None)
            except InputError as exc:  # named as in the TOML file
                raise InputError(exc.problem, None, rename_fence_field(exc.field, "geofence.polygon_deg")) from None
        self._resolve_flight()

    def _resolve_flight(self) -> None:
        """Resolve the FBS airframe and the launch sites, refusing a given site outside the box or the geofence."""
        from .sites import PLAN_MARGIN

        for name in ("vehicle", "fbs_vehicle"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, VehicleParams):
                raise InputError(f"must be a VehicleParams object, got {type(value).__name__}", None, name)
        if self.fbs_vehicle is None:
            object.__setattr__(self, "fbs_vehicle", self.vehicle)
        if self.launch is None:  # the default site at the origin is checked when a mission is planned
            object.__setattr__(self, "launch", parse_sites(None, self.geo, None))
            return
        sites = tuple(self.launch)
        if not sites or not all(isinstance(s, LaunchSite) for s in sites):
            raise InputError("must be one or more LaunchSite objects", None, "launch")
        object.__setattr__(self, "launch", sites)
        spacing = max(self.vehicle.separation_m, self.fbs_vehicle.separation_m) * (1.0 + PLAN_MARGIN)
        check_sites(sites, self.params, self.geo.fence_enu() if self.geo is not None else None, spacing, None)

    def _check(self) -> None:
        p = self.params
        if not np.all(np.isfinite(self.targets)):
            raise InputError("must be finite numbers", None, "targets")
        if self.rcs.shape != (self.n_targets,) or not np.all(np.isfinite(self.rcs)) or np.any(self.rcs <= 0):
            raise InputError("must be positive finite numbers, one per target", None, "rcs_m2")
        # The same magnitude check as params.rcs_m2 gets: a finite radar SNR d_g above the target.
        with np.errstate(over="ignore", invalid="ignore"):
            constant = model.radar_constant(self.rcs, p)  # eqs. (1) and (4) [m^4 / W]
            peak_snr = model.radar_snr(0.0, p.d_g_m, self.rcs, p)
        bad = ~(np.isfinite(constant) & np.isfinite(peak_snr) & np.isfinite(constant * p.p_total_w))
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise InputError(
                f"{float(self.rcs[k])!r} m^2 gives an infinite radar SNR d_g above the target; use realistic values",
                None,
                f"targets[{k}].rcs_m2",
            )
        x, y = self.targets.T
        outside = (x < p.x_min_m) | (x > p.x_max_m) | (y < p.y_min_m) | (y > p.y_max_m)
        if outside.any():
            k = int(np.flatnonzero(outside)[0])
            box = f"[{p.x_min_m:g}, {p.x_max_m:g}] x [{p.y_min_m:g}, {p.y_max_m:g}] m"
            where = f"({float(x[k])!r}, {float(y[k])!r})"  # repr: 1000.0000000001 must not read as 1000
            raise InputError(f"{where} lies outside the area {box}", None, f"targets[{k}]")

    def _sites_valid(self) -> bool:
        from .sites import PLAN_MARGIN

        spacing = max(self.vehicle.separation_m, self.fbs_vehicle.separation_m) * (1.0 + PLAN_MARGIN)
        try:
            check_sites(self.launch, self.params, self.geo.fence_enu() if self.geo is not None else None, spacing, None)
        except InputError:
            return False
        return True

    @property
    def n_targets(self) -> int:
        """Number of targets N (= number of UAVs M)."""
        return len(self.targets)

    def with_params(self, **changes: Any) -> Scenario:
        """Copy with some parameters changed (validated)."""
        return dataclasses.replace(self, params=self.params.replace(**changes))

    @classmethod
    def random(cls, n_targets: int, seed: int, params: Params | None = None, name: str | None = None) -> Scenario:
        """Targets uniform in the area, reproducible on any machine for a given seed.

        Uses numpy's PCG64 generator (``default_rng(seed)``), whose stream is
        fixed across platforms and numpy versions.
        """
        if isinstance(n_targets, bool) or not isinstance(n_targets, int | np.integer) or n_targets < 1:
            raise InputError(f"need at least one target, got {short_repr(n_targets)}", None, "n_targets")
        if params is not None and not isinstance(params, Params):
            raise InputError(f"must be a Params object, got {type(params).__name__}", None, "params")
        p = params or Params()
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise InputError(f"must be a non-negative integer, got {short_repr(seed)}", None, "seed")
        rng = np.random.default_rng(seed)
        xy = rng.uniform(size=(n_targets, 2))
        lo = np.array([p.x_min_m, p.y_min_m])
        hi = np.array([p.x_max_m, p.y_max_m])
        return cls(lo + xy * (hi - lo), p, name=name or f"random-{n_targets}-seed{seed}")

    @classmethod
    def demo(cls) -> Scenario:
        """The built-in 3-target scenario of the paper's Figs. 2-3 (a layout chosen here)."""
        return cls(np.array([[300.0, 350.0], [520.0, 640.0], [650.0, 380.0]]), name="demo-3")

    # --- TOML ---------------------------------------------------------------------
    def to_toml(self) -> str:
        """The scenario in the TOML format of docs/reference.md §5 (all parameters written).

        A target's ``weight`` is written only when the weights differ, and its
        ``rcs_m2`` only when it differs from ``params.rcs_m2``, so that a later
        ``--set rcs_m2=...`` still applies to the targets that use the default.
        """
        lines = [f"name = {_toml_str(self.name)}", "", "[params]"]
        lines += [f"{k} = {_toml_float(v)}" for k, v in self.params.model_dump().items()]
        lines += ["", "[channel]"] + [_toml_pair(k, v) for k, v in channel_to_dict(self.channel).items()]
        if self.geo is not None:
            lines += ["", *self.geo.toml_lines()]
        lines += ["", "[vehicle]"] + [f"{k} = {_toml_float(v)}" for k, v in self.vehicle.model_dump().items()]
        fbs = vehicle_changes(self.fbs_vehicle, self.vehicle)
        if fbs:
            lines += ["", "[fbs_vehicle]"] + [f"{k} = {_toml_float(v)}" for k, v in fbs.items()]
        if self._sites_valid():  # the default site at an origin outside the box is left out, as read
            for site in self.launch:
                lines += ["", *site.toml_lines()]
        # omitted weights read back as equal ones: omit them only when that is exact
        equal_weights = np.array_equal(self.weights, normalise_weights(np.ones(self.n_targets), self.n_targets))
        names = self.target_names or (None,) * self.n_targets
        for (x, y), w, r, label in zip(self.targets, self.weights, self.rcs, names, strict=True):
            lines += ["", "[[targets]]"]
            if label is not None:
                lines.append(f"name = {_toml_str(label)}")
            lines += [f"x = {_toml_float(x)}", f"y = {_toml_float(y)}"]
            if not equal_weights:
                lines.append(f"weight = {_toml_float(w)}")
            if r != self.params.rcs_m2:
                lines.append(f"rcs_m2 = {_toml_float(r)}")
        return "\n".join(lines) + "\n"

    def save(self, path: str | Path) -> None:
        """Write the scenario to ``path`` atomically (never half-written)."""
        atomic_write_text(Path(path), self.to_toml())


def _toml_float(value: float) -> str:
    return repr(float(value))


def _toml_pair(key: str, value: Any) -> str:
    return f"{key} = {_toml_str(value) if isinstance(value, str) else _toml_float(value)}"


def _toml_str(text: str) -> str:
    """A TOML basic string: quote, backslash and control characters escaped, the rest verbatim.

    A lone surrogate (not a character, so not encodable as UTF-8) becomes U+FFFD, as in every
    writer (:func:`uavjrc.core.escape.json_text`).
    """
    from ..core.escape import json_text

    escaped = "".join(
        f"\\u{ord(ch):04X}" if ord(ch) < 0x20 or ord(ch) == 0x7F else "\\" + ch if ch in '"\\' else ch
        for ch in json_text(text)
    )
    return f'"{escaped}"'


def scenario_from_mapping(
    data: Mapping[str, Any], source: str | None = None, overrides: Mapping[str, Any] | None = None
) -> Scenario:
    """Build a scenario from parsed TOML, applying parameter ``overrides`` last.

    An error caused by an override is attributed to ``--set``, any other to
    ``source``.
    """
    tables = ("name", "params", "channel", "origin", "geofence", "vehicle", "fbs_vehicle", "launch", "targets")
    unknown = set(data) - set(tables)
    if unknown:
        raise InputError(f"unknown key (expected {', '.join(tables)})", source, sorted(unknown)[0])
    name = data.get("name", Path(source).stem if source else "scenario")
    if not isinstance(name, str):
        raise InputError(f"must be a string, got {name!r}", source, "name")
    raw_params = data.get("params", {})
    if not isinstance(raw_params, Mapping):
        raise InputError("must be a table of parameter names and values", source, "params")
    make_params(raw_params, source)  # the file on its own first, so its errors name the file
    overrides = dict(overrides or {})
    flight = {k: overrides.pop(k) for k in list(overrides) if k.startswith(FLIGHT_PREFIXES)}
    try:
        params = make_params({**raw_params, **overrides}, source)
    except InputError as exc:
        # The file alone is valid, so the overrides broke it.
        raise blame_override(exc, overrides) from None
    targets = data.get("targets")
    if not isinstance(targets, Sequence) or isinstance(targets, str) or len(targets) == 0:
        raise InputError("need at least one [[targets]] entry with x and y", source, "targets")
    xy, weights, rcs = _parse_targets(targets, params, source)
    channel = _parse_channel(data.get("channel", {}), source)
    geo = _parse_geo(data, source)
    names = _parse_names(targets, source)
    vehicle, fbs_vehicle = _parse_vehicles(data, flight, source)
    launch = parse_sites(data["launch"], geo, source) if "launch" in data else None
    try:
        return Scenario(xy, params, weights, rcs, name, channel, geo, names, vehicle, fbs_vehicle, launch)
    except InputError as exc:
        raise exc.with_source(source or "scenario") from None


#: ``--set`` names with these prefixes address the ``[vehicle]`` and ``[fbs_vehicle]`` tables.
FLIGHT_PREFIXES = ("vehicle.", "fbs_vehicle.")


def _parse_vehicles(
    data: Mapping[str, Any], overrides: Mapping[str, Any], source: str | None
) -> tuple[VehicleParams, VehicleParams]:
    """``[vehicle]`` and ``[fbs_vehicle]`` (unset FBS keys take the vehicle's), then ``--set vehicle.KEY=...``."""
    tables = {}
    for name in ("vehicle", "fbs_vehicle"):
        table = data.get(name, {})
        if not isinstance(table, Mapping):
            raise InputError(f"must be a table of {name} keys and values", source, name)
        tables[name] = dict(table)
    vehicle = make_vehicle(tables["vehicle"], source, "vehicle")
    make_vehicle(tables["fbs_vehicle"], source, "fbs_vehicle", vehicle)
    extra = {"vehicle": {}, "fbs_vehicle": {}}
    for key, value in overrides.items():
        table, _, name = key.partition(".")
        extra[table][name] = value
    try:
        vehicle = make_vehicle({**tables["vehicle"], **extra["vehicle"]}, "--set", "vehicle")
        fbs = make_vehicle({**tables["fbs_vehicle"], **extra["fbs_vehicle"]}, "--set", "fbs_vehicle", vehicle)
    except InputError as exc:
        raise InputError(exc.problem, "--set", exc.field) from None
    return vehicle, fbs


def _parse_channel(table: Any, source: str | None) -> ChannelModel:
    """The ``[channel]`` table: ``name`` and the model's parameters (or ``environment``); absent: the paper's."""
    if not isinstance(table, Mapping):
        raise InputError("must be a table with name and the model's parameters", source, "channel")
    try:
        return make_channel(table)
    except InputError as exc:
        raise InputError(exc.problem, source, exc.field) from None
    except ValueError as exc:
        raise InputError(str(exc), source, "channel") from None


def _parse_geo(data: Mapping[str, Any], source: str | None) -> GeoFrame | None:
    """The ``[origin]`` and ``[geofence]`` tables (a geofence needs an origin)."""
    fence = data.get("geofence")
    if "origin" not in data:
        if fence is not None:
            raise InputError("needs an [origin] table (lat_deg, lon_deg) to place it", source, "geofence")
        return None
    if fence is not None:
        if not isinstance(fence, Mapping) or set(fence) != {"polygon_deg"}:
            raise InputError("must be a table with polygon_deg = [[lat, lon], ...]", source, "geofence")
        fence = fence["polygon_deg"]
    return GeoFrame.from_parts(data["origin"], fence, source, "geofence.polygon_deg")


def _parse_names(targets: Sequence[Any], source: str | None) -> tuple[str, ...] | None:
    """Target names, when any target has one (the others get ``target-<k>``)."""
    names = [entry.get("name") for entry in targets]
    if all(v is None for v in names):
        return None
    for k, value in enumerate(names):
        if value is not None and not isinstance(value, str):
            raise InputError(f"must be a string, got {value!r}", source, f"targets[{k}].name")
    return tuple(f"target-{k}" if v is None else v for k, v in enumerate(names))


def blame_override(exc: InputError, overrides: Mapping[str, Any]) -> InputError:
    """``exc`` re-addressed to ``--set NAME``, for parameters that were valid until ``overrides`` applied.

    The override named by the error's field comes first; then one of a box's
    pair (x_min_m >= x_max_m names one bound); then one the problem text names
    (``d_g_m + d_h_m must not exceed h_max_m``); else the first override.
    """
    named = (exc.field or "").removeprefix("params.")
    suspects = [named, *(n for pair in _BOXES if named in pair for n in pair)]
    suspects += [n for n in overrides if n in exc.problem] + list(overrides)
    for name in suspects:
        if name in overrides:
            return InputError(exc.problem, "--set", name)
    return exc


def _parse_targets(targets: Sequence[Any], params: Params, source: str | None) -> tuple[Array, Array, Array]:
    rows = []
    for k, entry in enumerate(targets):
        where = f"targets[{k}]"
        if not isinstance(entry, Mapping):
            raise InputError("must be a table with x and y", source, where)
        extra = set(entry) - _TARGET_KEYS
        if extra:
            raise InputError("unknown key (expected x, y, weight, rcs_m2, name)", source, f"{where}.{sorted(extra)[0]}")
        for key in ("x", "y"):
            if key not in entry:
                raise InputError("missing (every target needs x and y)", source, f"{where}.{key}")
        raw = [entry["x"], entry["y"], entry.get("weight", 1.0), entry.get("rcs_m2", params.rcs_m2)]
        keys = ("x", "y", "weight", "rcs_m2")
        row = [finite_float(value, source, f"{where}.{key}") for key, value in zip(keys, raw, strict=True)]
        if row[2] < 0:
            raise InputError(f"must not be negative, got {row[2]!r}", source, f"{where}.weight")
        if row[3] <= 0:
            raise InputError(f"must be positive, got {row[3]!r}", source, f"{where}.rcs_m2")
        rows.append(row)
    arr = np.array(rows)
    if not np.any(arr[:, 2] > 0):
        raise InputError("must not all be zero (they are normalised to sum to 1)", source, "targets[*].weight")
    return arr[:, :2], arr[:, 2], arr[:, 3]


def load_scenario(path: str | Path, overrides: Mapping[str, Any] | None = None) -> Scenario:
    """Read a scenario TOML file; raises :class:`InputError` naming file and field."""
    path = Path(path)
    source = str(path)
    text = read_text(path)
    if text.startswith("\ufeff"):
        raise InputError("starts with a UTF-8 byte-order mark (BOM), which TOML forbids; save it without BOM", source)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"invalid TOML ({exc})", source) from None
    except RecursionError:
        raise InputError("invalid TOML (nested too deeply)", source) from None
    return scenario_from_mapping(data, source, overrides)
