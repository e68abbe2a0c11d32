"""The geographic frame: a local east-north-up frame around an origin (latitude, longitude).

The solvers work in metres in a flat box. A :class:`GeoFrame` ties that box to
the Earth: ``x`` is east and ``y`` north of an origin (latitude, longitude on
WGS84), in the ENU frame of :mod:`pymap3d`, and heights are metres above the
take-off point. The ground is taken as flat: every ground point lies on the
ellipsoid through the origin, so the frame suits areas a few tens of
kilometres across (:data:`MAX_RANGE_M`), not terrain. See docs/geography.md.

The geofence's geometry is in :mod:`uavjrc.scenario.fence`; reading victims from
GeoJSON or CSV into a scenario in :mod:`uavjrc.scenario.imports`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pymap3d
from numpy.typing import ArrayLike

from ..core.errors import InputError
from ..core.numeric import MAX_INTEGER_DIGITS, Array, finite_float
from .fence import MAX_FENCE_VERTICES, _check_inside, check_fence

#: Farthest a target or fence vertex may lie from the origin [m]. Beyond it the
#: flat-ground frame drifts from the Earth's curvature (the ground drops by
#: d^2 / 2R, 196 m at 50 km) and one radio model for the whole area makes no sense.
MAX_RANGE_M = 50_000.0
#: Fixed-point passes that put a ground point back on the ellipsoid; each cuts the
#: height error by (d/R)^2 < 1e-4, so three reach well below a micrometre at 50 km.
_GROUND_PASSES = 3
#: How far a geofence vertex may lie outside the result's box [m] (the ENU round trip's rounding).
FENCE_BOX_TOLERANCE_M = 1e-6


@dataclass(frozen=True, eq=False)  # identity equality: an array field has no single truth value
class GeoFrame:
    """The local frame of a scenario: its origin and, optionally, its geofence.

    Attributes
    ----------
    lat_deg, lon_deg : float
        Origin of the east-north-up frame [deg, WGS84]; the local (0, 0).
    geofence_deg : ndarray (K, 2), optional
        Inclusion fence as (latitude, longitude) vertices [deg], an open ring
        (the first vertex is not repeated). ``None`` when the area is the box.
    """

    lat_deg: float
    lon_deg: float
    geofence_deg: Array | None = None

    def __post_init__(self) -> None:
        check_latlon(np.array([self.lat_deg]), np.array([self.lon_deg]), None, "origin")
        if self.geofence_deg is not None:
            fence = np.asarray(self.geofence_deg, dtype=float)
            if fence.ndim != 2 or fence.shape[1] != 2 or not 3 <= len(fence) <= MAX_FENCE_VERTICES:
                raise InputError(
                    f"needs 3 to {MAX_FENCE_VERTICES} [lat, lon] vertices, got shape {fence.shape}", None, "geofence"
                )
            check_latlon(fence[:, 0], fence[:, 1], None, "geofence")
            object.__setattr__(self, "geofence_deg", fence)
            check_fence(fence[:, 1], self.fence_enu())

    # --- conversions ---------------------------------------------------------------
    def to_enu(self, lat_deg: ArrayLike, lon_deg: ArrayLike) -> Array:
        """East and north [m] of ground points (ellipsoid height 0), shape (..., 2)."""
        east, north, _ = pymap3d.geodetic2enu(
            np.asarray(lat_deg, dtype=float), np.asarray(lon_deg, dtype=float), 0.0, self.lat_deg, self.lon_deg, 0.0
        )
        return np.stack([np.asarray(east, dtype=float), np.asarray(north, dtype=float)], axis=-1)

    def to_geodetic(self, xy: ArrayLike) -> Array:
        """Latitude and longitude [deg] of the ground points with local ``(x, y)`` [m], shape (..., 2).

        The exact inverse of :meth:`to_enu`: the point keeps its east and north
        and is moved along the origin's vertical until it lies on the ellipsoid.
        """
        pts = np.asarray(xy, dtype=float)
        east, north = pts[..., 0], pts[..., 1]
        up = np.zeros_like(east)
        for _ in range(_GROUND_PASSES):
            _, _, height = pymap3d.enu2geodetic(east, north, up, self.lat_deg, self.lon_deg, 0.0)
            up = up - height
        lat, lon, _ = pymap3d.enu2geodetic(east, north, up, self.lat_deg, self.lon_deg, 0.0)
        return np.stack([np.asarray(lat, dtype=float), np.asarray(lon, dtype=float)], axis=-1)

    def fence_enu(self) -> Array | None:
        """The geofence in local metres (K, 2), or ``None``."""
        return None if self.geofence_deg is None else self.to_enu(self.geofence_deg[:, 0], self.geofence_deg[:, 1])

    def check_range(self, xy: Array, source: str | None, field: str | Sequence[str]) -> None:
        """Refuse local points farther than :data:`MAX_RANGE_M` from the origin.

        ``field`` names point ``k`` as ``field[k]``, or is one label per point.
        """
        dist = np.hypot(xy[:, 0], xy[:, 1])
        far = np.flatnonzero(~(dist <= MAX_RANGE_M))
        if far.size:
            k = int(far[0])
            raise InputError(
                f"lies {dist[k] / 1e3:.1f} km from the origin; the flat local frame covers "
                f"{MAX_RANGE_M / 1e3:g} km (split the area or choose an origin nearer the targets)",
                source,
                f"{field}[{k}]" if isinstance(field, str) else field[k],
            )

    def check_targets(self, xy: Array, source: str | None, labels: Sequence[str] | str) -> None:
        """Refuse targets (local metres) outside the geofence, if there is one."""
        fence = self.fence_enu()
        if fence is not None:
            _check_inside(xy, fence, source, labels)

    def check_within_box(self, params: Any, source: str | None) -> None:
        """Refuse a geofence with a vertex outside the box ``params`` gives the solvers
        (the area they plan in; a fence beyond it promises room the plan never uses)."""
        fence = self.fence_enu()
        if fence is None:
            return
        lo = np.array([params.x_min_m, params.y_min_m]) - FENCE_BOX_TOLERANCE_M
        hi = np.array([params.x_max_m, params.y_max_m]) + FENCE_BOX_TOLERANCE_M
        out = np.flatnonzero(~np.all((fence >= lo) & (fence <= hi), axis=1))
        if out.size:
            k = int(out[0])
            x, y = fence[k]
            raise InputError(
                f"vertex at ({x:.2f}, {y:.2f}) m lies outside the area "
                f"[{params.x_min_m:g}, {params.x_max_m:g}] x [{params.y_min_m:g}, {params.y_max_m:g}] m "
                "of params; the fence must lie within the box the deployment was planned in",
                source,
                f"geofence[{k}]",
            )

    def area_enu(self, params: Any) -> Array:
        """The area of the plans in local metres: the geofence, else the box of ``params`` (K, 2)."""
        fence = self.fence_enu()
        if fence is not None:
            return fence
        x0, x1, y0, y1 = params.x_min_m, params.x_max_m, params.y_min_m, params.y_max_m
        return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])

    # --- files ---------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """``{"origin": {...}}`` plus ``"geofence"`` ([[lat, lon], ...]) when there is one."""
        out: dict[str, Any] = {"origin": {"lat_deg": self.lat_deg, "lon_deg": self.lon_deg}}
        if self.geofence_deg is not None:
            out["geofence"] = self.geofence_deg.tolist()
        return out

    def toml_lines(self) -> list[str]:
        """The ``[origin]`` and ``[geofence]`` tables of a scenario file."""
        lines = ["[origin]", f"lat_deg = {self.lat_deg!r}", f"lon_deg = {self.lon_deg!r}"]
        if self.geofence_deg is not None:
            vertices = ", ".join(f"[{lat!r}, {lon!r}]" for lat, lon in self.geofence_deg.tolist())
            lines += ["", "[geofence]", f"polygon_deg = [{vertices}]"]
        return lines

    @classmethod
    def from_parts(cls, origin: Any, geofence: Any, source: str | None, fence_field: str) -> GeoFrame:
        """Build from an ``origin`` mapping and a ``geofence`` vertex list, errors naming ``source``."""
        if not isinstance(origin, Mapping):
            raise InputError("must be a table with lat_deg and lon_deg", source, "origin")
        extra = set(origin) - {"lat_deg", "lon_deg"}
        if extra:
            raise InputError("unknown key (expected lat_deg, lon_deg)", source, f"origin.{sorted(extra)[0]}")
        values = []
        for key in ("lat_deg", "lon_deg"):
            if key not in origin:
                raise InputError("missing (the origin needs lat_deg and lon_deg)", source, f"origin.{key}")
            values.append(_number(origin[key], source, f"origin.{key}"))
        fence = None
        if geofence is not None:
            fence = _vertex_array(geofence, source, fence_field)
        try:
            return cls(values[0], values[1], fence)
        except InputError as exc:
            raise InputError(exc.problem, source, rename_fence_field(exc.field, fence_field)) from None


def rename_fence_field(field: str | None, fence_field: str) -> str | None:
    """``geofence[3]`` -> ``fence_field[3]``: a fence error under the name the file gives the fence."""
    if field is None or not field.startswith("geofence"):
        return field
    return fence_field + field.removeprefix("geofence")


def frame_from_json(
    data: Mapping[str, Any], source: str | None = None, n_targets: int | None = None
) -> tuple[GeoFrame | None, tuple[str, ...] | None]:
    """The ``origin``/``geofence`` frame and the ``target_names`` of a result JSON (each ``None`` if absent).

    With ``n_targets``, ``target_names`` must hold exactly one name per target.
    """
    if "geofence" in data and "origin" not in data:
        raise InputError("needs an origin ({lat_deg, lon_deg}) to place it", source, "geofence")
    frame = GeoFrame.from_parts(data["origin"], data.get("geofence"), source, "geofence") if "origin" in data else None
    names = data.get("target_names")
    if names is not None:
        if not isinstance(names, list) or not all(isinstance(v, str) for v in names):
            raise InputError("must be a list of strings", source, "target_names")
        if n_targets is not None and len(names) != n_targets:
            raise InputError(
                f"holds {len(names)} names for {n_targets} targets; give one name per target", source, "target_names"
            )
        names = tuple(names)
    return frame, names


def check_latlon(lat: Array, lon: Array, source: str | None, field: str) -> None:
    """Refuse latitudes outside [-90, 90] and longitudes outside [-180, 180] degrees."""
    for values, limit, name in ((lat, 90.0, "latitude"), (lon, 180.0, "longitude")):
        bad = np.flatnonzero(~(np.abs(values) <= limit))
        if bad.size:
            k = int(bad[0])
            where = f"{field}[{k}]" if len(values) > 1 else field
            raise InputError(f"{name} {float(values[k])!r} is outside [-{limit:g}, {limit:g}] degrees", source, where)


def _number(value: Any, source: str | None, field: str) -> float:
    return finite_float(value, source, field)


def _json_int(text: str) -> int:
    """A JSON integer literal, refusing one too long for any float before Python parses it."""
    if len(text.lstrip("-")) > MAX_INTEGER_DIGITS:
        raise ValueError(f"a {len(text.lstrip('-'))}-digit integer is too large for a 64-bit float")
    return int(text)


def _vertex_array(vertices: Any, source: str | None, field: str) -> Array:
    """``[[lat, lon], ...]`` as a (K, 2) array, every entry a finite number."""
    if not isinstance(vertices, Sequence) or isinstance(vertices, str):
        raise InputError("must be a list of [lat_deg, lon_deg] pairs", source, field)
    rows = []
    for k, pair in enumerate(vertices):
        if not isinstance(pair, Sequence) or isinstance(pair, str) or len(pair) != 2:
            raise InputError(f"must be [lat_deg, lon_deg], got {pair!r}", source, f"{field}[{k}]")
        rows.append([_number(v, source, f"{field}[{k}]") for v in pair])
    return np.array(rows, dtype=float).reshape(-1, 2)


def centroid(lat_deg: Array, lon_deg: Array) -> tuple[float, float]:
    """The point under the mean of the targets' ECEF positions [deg] (safe across the antimeridian)."""
    x, y, z = pymap3d.geodetic2ecef(lat_deg, lon_deg, 0.0)
    lat, lon, _ = pymap3d.ecef2geodetic(np.mean(x), np.mean(y), np.mean(z))
    return float(lat), float(lon)


def parse_latlon(text: str, option: str) -> tuple[float, float]:
    """``"LAT,LON"`` [deg] from the command line."""
    parts = text.split(",")
    try:
        lat, lon = (float(p) for p in parts)
    except ValueError:
        raise InputError(f"expected LAT,LON in degrees, got {text!r}", option) from None
    if not (math.isfinite(lat) and math.isfinite(lon)):
        raise InputError(f"expected finite numbers, got {text!r}", option)
    check_latlon(np.array([lat]), np.array([lon]), option, "")
    return lat, lon


__all__ = ["MAX_RANGE_M", "GeoFrame", "centroid", "check_latlon", "frame_from_json", "parse_latlon"]
