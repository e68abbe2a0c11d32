"""The one result type every solver returns, with JSON round-trip and table export."""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..core.channel import ChannelModel, channel_to_dict, make_channel
from ..core.errors import InputError
from ..core.evaluation import Deployment, Evaluation, Violation, evaluate
from ..core.model import PAPER_CHANNEL
from ..core.numeric import Array
from ..core.params import Params
from ..core.util import atomic_write_text
from .geo import GeoFrame, frame_from_json
from .sites import LaunchSite, default_sites, parse_sites
from .vehicle import VehicleParams, make_vehicle

STATUSES = ("converged", "infeasible", "max_iter")
HISTORY_MODES = ("full", "totals")
#: Above this many UAVs the default history keeps totals only (docs/reference.md §3.9).
FULL_HISTORY_MAX_UAVS = 1000


@dataclass
class History:
    """Per-iteration record of a run; entry 0 is the start.

    ``eta_total`` (linear), ``rate_total_bps`` and ``n_satisfied`` always; in
    ``full`` mode also UAV positions (T+1, M, 3) [m], ``gamma`` (T+1, M) and
    FBS positions (T+1, 3) [m].
    """

    mode: str = "full"
    eta_total: list[float] = field(default_factory=list)
    rate_total_bps: list[float] = field(default_factory=list)
    n_satisfied: list[int] = field(default_factory=list)
    uavs: list[Array] = field(default_factory=list)
    gamma: list[Array] = field(default_factory=list)
    fbs: list[Array] = field(default_factory=list)

    def record(
        self, eta_total: float, rate_total_bps: float, n_satisfied: int, uavs: Array, gamma: Array, fbs: Array
    ) -> None:
        """Append one iteration's totals (and, in full mode, its state)."""
        self.eta_total.append(float(eta_total))
        self.rate_total_bps.append(float(rate_total_bps))
        self.n_satisfied.append(int(n_satisfied))
        if self.mode == "full":
            self.uavs.append(uavs.copy())
            self.gamma.append(gamma.copy())
            self.fbs.append(np.array(fbs, dtype=float))

    @classmethod
    def for_swarm(cls, mode: str, n_uavs: int) -> History:
        """An empty history; ``auto`` is ``full`` up to 1000 UAVs and ``totals`` above (docs/reference.md §3.9)."""
        if mode == "auto":
            mode = "full" if n_uavs <= FULL_HISTORY_MAX_UAVS else "totals"
        if mode not in HISTORY_MODES:
            raise ValueError(f"unknown history mode {mode!r}; choose auto, full or totals")
        return cls(mode=mode)

    def __len__(self) -> int:
        return len(self.eta_total)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "mode": self.mode,
            "eta_total": self.eta_total,
            "rate_total_bps": self.rate_total_bps,
            "n_satisfied": self.n_satisfied,
        }
        if self.mode == "full":
            out["uavs"] = [u.tolist() for u in self.uavs]
            out["gamma"] = [g.tolist() for g in self.gamma]
            out["fbs"] = [f.tolist() for f in self.fbs]
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> History:
        data = data or {"mode": "totals"}
        return cls(
            mode=data.get("mode", "totals"),
            eta_total=[float(v) for v in data.get("eta_total", [])],
            rate_total_bps=[float(v) for v in data.get("rate_total_bps", [])],
            n_satisfied=[int(v) for v in data.get("n_satisfied", [])],
            uavs=[np.asarray(u, dtype=float) for u in data.get("uavs", [])],
            gamma=[np.asarray(g, dtype=float) for g in data.get("gamma", [])],
            fbs=[np.asarray(f, dtype=float) for f in data.get("fbs", [])],
        )


#: What the packages above add to a result: ``SolveResult.plot``, ``.to_geojson``, ``.to_kml``,
#: ``.to_mission``, ``.plan_mission`` and ``.view`` call the function registered under their
#: name. uavjrc.formats fills it when imported (``import uavjrc`` imports it), so that this
#: module never imports the writers: formats import the result, never the other way round.
OUTPUTS: dict[str, Callable[..., Any]] = {}


def register_output(name: str, function: Callable[..., Any]) -> Callable[..., Any]:
    """Make ``function(result, ...)`` the body of ``SolveResult.<name>``; returns ``function``."""
    OUTPUTS[name] = function
    return function


def _output(name: str) -> Callable[..., Any]:
    try:
        return OUTPUTS[name]
    except KeyError:
        raise RuntimeError(f"SolveResult.{name} is provided by uavjrc.formats: import uavjrc first") from None


@dataclass
class SolveResult:
    """Outcome of :func:`uavjrc.solve`, the same for every method.

    Like ``scipy.optimize.OptimizeResult``: ``status`` says how the run ended
    (``converged``, ``infeasible`` or ``max_iter``), ``success`` is true only
    when it converged with every constraint met, ``message`` says why in
    words, ``iterations`` counts outer iterations. ``feasible`` is the verdict
    of :func:`uavjrc.core.evaluation.evaluate` on the final deployment, never the
    solver's own claim.
    """

    method: str
    status: str
    message: str
    iterations: int
    params: Params
    deployment: Deployment
    evaluation: Evaluation
    history: History
    elapsed_s: float
    options: dict[str, Any] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)
    channel: ChannelModel = PAPER_CHANNEL
    #: Origin and geofence of the scenario's local frame, when it has one (:mod:`uavjrc.scenario.geo`).
    geo: GeoFrame | None = None
    target_names: tuple[str, ...] | None = None
    #: The airframes and launch sites of the scenario, for its mission (:mod:`uavjrc.flight`).
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    fbs_vehicle: VehicleParams | None = None
    launch: tuple[LaunchSite, ...] | None = None

    # --- construction -------------------------------------------------------------
    @classmethod
    def build(
        cls,
        method: str,
        status: str,
        message: str,
        iterations: int,
        deployment: Deployment,
        params: Params,
        *,
        history: History | None = None,
        elapsed_s: float = 0.0,
        options: dict[str, Any] | None = None,
        info: dict[str, Any] | None = None,
        channel: ChannelModel = PAPER_CHANNEL,
        evaluation: Evaluation | None = None,
    ) -> SolveResult:
        """Audit ``deployment`` and assemble the result.

        A ``converged`` status whose deployment fails the audit is turned into
        ``infeasible``, so that a result never claims feasibility it lacks.
        ``evaluation`` is the audit ``evaluate(deployment, params, channel)``
        when the caller already made it (to word its verdict), so it is not made twice.
        """
        if status not in STATUSES:
            raise ValueError(f"unknown status {status!r}")
        ev = evaluate(deployment, params, channel) if evaluation is None else evaluation
        if status == "converged" and not ev.feasible:
            status = "infeasible"
            message = f"{message}; but the final audit finds {summarise_violations(ev.violations)}"
        return cls(
            method,
            status,
            message,
            iterations,
            params,
            deployment,
            ev,
            history or History(mode="totals"),
            elapsed_s,
            dict(options or {}),
            dict(info or {}),
            channel,
        )

    # --- figures ----------------------------------------------------------------
    @property
    def feasible(self) -> bool:
        return self.evaluation.feasible

    @property
    def success(self) -> bool:
        return self.status == "converged" and self.feasible

    @property
    def violations(self) -> list[Violation]:
        return self.evaluation.violations

    @property
    def objective(self) -> float:
        """sum_m w_m eta_m (linear)."""
        return self.evaluation.objective

    @property
    def eta_total(self) -> float:
        return self.evaluation.eta_total

    @property
    def eta_total_db(self) -> float:
        return self.evaluation.eta_total_db

    @property
    def rate_total_bps(self) -> float:
        return self.evaluation.rate_total_bps

    @property
    def uavs(self) -> Array:
        return self.deployment.uavs

    @property
    def gamma(self) -> Array:
        return self.deployment.gamma

    @property
    def fbs(self) -> Array:
        return self.deployment.fbs

    # --- export ------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The result JSON of docs/reference.md §5."""
        dep, ev = self.deployment, self.evaluation
        return {
            "method": self.method,
            "status": self.status,
            "feasible": self.feasible,
            "success": self.success,
            "message": self.message,
            "iterations": self.iterations,
            "objective": _finite_or_none(self.objective),
            "eta_total": _finite_or_none(self.eta_total),
            "eta_total_db": _finite_or_none(self.eta_total_db),
            "rate_total_bps": _finite_or_none(self.rate_total_bps),
            "params": self.params.model_dump(),
            "targets": np.column_stack([dep.targets, np.zeros(len(dep.targets))]).tolist(),
            "weights": dep.weights.tolist(),
            "rcs_m2": dep.rcs.tolist(),
            "uavs": dep.uavs.tolist(),
            "gamma": dep.gamma.tolist(),
            "fbs": dep.fbs.tolist(),
            "radar_snr": json_list(ev.radar_snr),
            "radar_range_m": json_list(ev.radar_range_m),
            "sinr": json_list(ev.sinr),
            "rate_bps": json_list(ev.rate_bps),
            "violations": [v.to_dict() for v in ev.violations],
            "history": finite_json(self.history.to_dict()),
            "elapsed_s": self.elapsed_s,
            "channel": channel_to_dict(self.channel),
            "options": self.options,
            "info": finite_json(self.info),
            **(self.geo.to_dict() if self.geo is not None else {}),
            **({"target_names": list(self.target_names)} if self.target_names is not None else {}),
            "vehicle": self.vehicle.model_dump(),
            "fbs_vehicle": (self.fbs_vehicle or self.vehicle).model_dump(),
            "launch": [s.to_dict() for s in (self.launch or default_sites(self.geo))],
        }

    def to_json(self, path: str | Path | None = None) -> str:
        """Serialise to JSON; with ``path``, also write the file atomically."""
        text = json.dumps(self.to_dict(), indent=1, allow_nan=False, default=_jsonable)
        if path is not None:
            atomic_write_text(Path(path), text + "\n")
        return text

    @classmethod
    def from_dict(
        cls, data: dict[str, Any], channel: ChannelModel | None = None, source: str | None = None
    ) -> SolveResult:
        """Rebuild a result from its JSON dictionary, re-evaluating every figure: the one JSON reader.

        Only ``targets``, ``uavs``, ``gamma`` and ``fbs`` are required;
        ``params`` (default: Table I), ``weights``, ``rcs_m2`` and ``channel``
        (a name or an object with ``name`` and the model's parameters; the
        paper's model if absent) are optional, other keys are kept where
        they fit and ignored otherwise. The channel is the JSON's unless
        ``channel`` is given. A ``converged`` status whose deployment fails
        the audit comes back ``infeasible``.

        Raises
        ------
        InputError
            Naming ``source`` and the field, for any bad or missing value.
        """
        from ..core.params import make_params  # local: params <- result is the usual direction
        from .scenario import Scenario

        for key in ("targets", "uavs", "gamma", "fbs"):
            if key not in data:
                raise InputError("missing (need targets, uavs, gamma and fbs)", source, key)
        if channel is None:
            try:
                channel = make_channel(data.get("channel"))
            except InputError as exc:
                raise InputError(exc.problem, source, exc.field) from None
            except (TypeError, ValueError) as exc:
                raise InputError(str(exc).removeprefix("channel "), source, "channel") from None
        raw_params = data.get("params")
        if raw_params is not None and not isinstance(raw_params, dict):
            raise InputError("must be an object of parameter names and values", source, "params")
        params = make_params(raw_params, source)
        dep = Deployment.build(
            data["targets"],
            data["uavs"],
            data["gamma"],
            data["fbs"],
            params,
            data.get("weights"),
            data.get("rcs_m2"),
            source=source,
        )
        geo, names = frame_from_json(data, source, len(dep.targets))
        if geo is not None:
            geo.check_within_box(params, source)
        try:  # the scenario checks: targets inside the area and the geofence
            Scenario(dep.targets, params, dep.weights, dep.rcs, geo=geo)
        except InputError as exc:
            raise exc.with_source(source or "result") from None
        with np.errstate(all="ignore"):
            ev = evaluate(dep, params, channel)
        _check_finite(ev, source)
        method, iterations, elapsed = data.get("method"), data.get("iterations"), data.get("elapsed_s")
        try:
            history = History.from_dict(data.get("history"))
        except (TypeError, ValueError, AttributeError):  # keys other than the four are optional
            history = History(mode="totals")
        vehicle = make_vehicle(data.get("vehicle"), source, "vehicle")
        fbs_vehicle = make_vehicle(data.get("fbs_vehicle"), source, "fbs_vehicle", vehicle)
        launch = parse_sites(data.get("launch"), geo, source)
        return cls(
            method if isinstance(method, str) else "unknown",
            _status_of(data.get("status"), ev.feasible),
            str(data.get("message", "")),
            iterations if isinstance(iterations, int) and not isinstance(iterations, bool) and iterations >= 0 else 0,
            params,
            dep,
            ev,
            history,
            float(elapsed) if isinstance(elapsed, int | float) and not isinstance(elapsed, bool) else 0.0,
            _object(data.get("options")),
            _object(data.get("info")),
            channel,
            geo,
            names,
            vehicle,
            fbs_vehicle,
            launch,
        )

    def table(self) -> list[dict[str, float]]:
        """One row per UAV: position, gamma, radar SNR (dB), range, distance and rate."""
        dep, ev = self.deployment, self.evaluation
        return [
            {
                "uav": m,
                "target_x_m": dep.targets[m, 0],
                "target_y_m": dep.targets[m, 1],
                "x_m": dep.uavs[m, 0],
                "y_m": dep.uavs[m, 1],
                "h_m": dep.uavs[m, 2],
                "gamma": dep.gamma[m],
                "radar_snr_db": to_db(ev.radar_snr[m]),
                "target_distance_m": ev.target_distance_m[m],
                "radar_range_m": ev.radar_range_m[m],
                "rate_bps": ev.rate_bps[m],
            }
            for m in range(len(dep.uavs))
        ]

    def to_csv(self, path: str | Path | None = None) -> str:
        """The per-UAV :meth:`table` as CSV text (written atomically with ``path``)."""
        rows = self.table()
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
        if path is not None:
            atomic_write_text(Path(path), buf.getvalue())
        return buf.getvalue()

    def plot(self, ax: Any = None, **kwargs: Any) -> Any:
        """Plot the deployment (and trajectories, with a full history); see :mod:`uavjrc.formats.plotting`."""
        return _output("plot")(self, ax=ax, **kwargs)

    def to_geojson(self) -> dict[str, Any]:
        """The deployment as a GeoJSON FeatureCollection (needs an origin); see :mod:`uavjrc.formats.geojson`."""
        return _output("to_geojson")(self)

    def to_kml(self) -> str:
        """The deployment as KML text for Google Earth (needs an origin); see :mod:`uavjrc.formats.kml`."""
        return _output("to_kml")(self)

    def to_mission(self, format: str = "qgc", launch: Any = None, firmware: str = "px4") -> dict[str, str]:
        """One flight plan per vehicle, ``{file name: text}``, as ``qgc`` or ``wpl``, of the planned mission.

        The mission is planned first (:func:`uavjrc.flight.plan_mission`, from ``launch``, a
        sequence of :class:`~uavjrc.scenario.sites.LaunchSite`, or the result's own sites); see
        :mod:`uavjrc.formats.plans`.
        """
        return _output("to_mission")(self, format, launch, firmware)

    def plan_mission(self, launch: Any = None) -> Any:
        """The flyable mission of this deployment (a :class:`~uavjrc.flight.Mission`); see :mod:`uavjrc.flight`."""
        return _output("plan_mission")(self, launch)

    def view(self, path: str | Path | None = None) -> str:
        """A self-contained interactive HTML page (written to ``path`` if given); see :mod:`uavjrc.formats.view`."""
        return _output("view")(self, path)

    def summary(self) -> str:
        """A few human-readable lines."""
        ev = self.evaluation
        lines = [
            f"method      {self.method}",
            f"status      {self.status} ({self.message})",
            f"feasible    {self.feasible}",
            f"iterations  {self.iterations}",
            f"eta_total   {self.eta_total_db:.3f} dB  (objective {self.objective:.6g})",
            f"rate_total  {self.rate_total_bps / 1e6:.4f} Mbit/s  "
            f"({ev.n_rate_satisfied}/{len(ev.rate_bps)} UAVs >= R_min)",
            f"fbs         ({self.fbs[0]:.2f}, {self.fbs[1]:.2f}, {self.fbs[2]:.2f}) m",
            f"elapsed     {self.elapsed_s:.4f} s",
        ]
        if ev.violations:
            lines.append(f"violations  {summarise_violations(ev.violations)}")
        return "\n".join(lines)


def _object(value: Any) -> dict[str, Any]:
    return dict(value) if isinstance(value, dict) else {}


def _status_of(status: Any, feasible: bool) -> str:
    """The status to keep for a re-read result: never ``converged`` when the audit fails."""
    if status in STATUSES:
        return "infeasible" if status == "converged" and not feasible else status
    return "converged" if feasible else "infeasible"


def _check_finite(ev: Evaluation, source: str | None) -> None:
    """Refuse a deployment where the model is singular (a UAV on its target or at the FBS)."""
    on_target = np.flatnonzero(~np.isfinite(ev.radar_snr))
    on_fbs = np.flatnonzero(~np.isfinite(ev.channel_gain))
    if on_target.size and (not on_fbs.size or on_target[0] <= on_fbs[0]):
        problem = "sits on its target (distance 0): the radar SNR of eq. (1) is infinite"
        raise InputError(problem, source, f"uavs[{on_target[0]}]")
    if on_fbs.size:
        problem = "sits on the FBS (distance 0): the channel gain of eq. (5) is infinite"
        raise InputError(problem, source, f"uavs[{on_fbs[0]}]")
    if not (np.all(np.isfinite(ev.sinr)) and np.all(np.isfinite(ev.rate_bps))):
        raise InputError("the SINR of eq. (6) is not finite for this layout", source, "uavs")


def summarise_violations(violations: list[Violation], most: int = 5) -> str:
    """Short text naming the failed constraints and who fails them."""
    by_constraint: dict[str, list[str]] = {}
    for v in violations:
        who = "FBS" if v.uav is None else f"UAV {v.uav}"
        by_constraint.setdefault(v.constraint, []).append(who)
    parts = []
    for name, every in by_constraint.items():
        who = list(dict.fromkeys(every))  # a UAV in several C3 pairs is named once
        shown = ", ".join(who[:most]) + (f" and {len(who) - most} more" if len(who) > most else "")
        parts.append(f"{name} fails for {shown}")
    return "; ".join(parts) if parts else "no violations"


def to_db(value: float) -> float:
    """10 log10(value), with -inf for 0 (a UAV that spends all its power on comms)."""
    return float(10.0 * math.log10(value)) if value > 0 else -math.inf


def _finite_or_none(value: float) -> float | None:
    return value if math.isfinite(value) else None


def json_list(values: Array) -> list:
    """``values.tolist()`` with NaN and infinities as ``None`` (JSON has neither)."""
    if np.all(np.isfinite(values)):
        return values.tolist()
    return np.where(np.isfinite(values), values, None).tolist()


def finite_json(data: Any) -> Any:
    """A copy of nested dicts/lists with every non-finite float replaced by ``None``."""
    if isinstance(data, dict):
        return {k: finite_json(v) for k, v in data.items()}
    if isinstance(data, list | tuple):
        return [finite_json(v) for v in data]
    if isinstance(data, np.ndarray):
        return finite_json(data.tolist())
    if isinstance(data, float | np.floating):
        return float(data) if math.isfinite(data) else None
    return data


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"cannot serialise {type(value).__name__}")
