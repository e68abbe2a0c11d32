"""Geographic scenarios: a local east-north-up frame around an origin, and target import.

The solvers work in metres in a flat box. A :class:`GeoFrame` ties that box to
the Earth: ``x`` is east and ``y`` north of an origin (latitude, longitude on
WGS84), in the ENU frame of :mod:`pymap3d`, and heights are metres above the
take-off point. The ground is taken as flat: every ground point lies on the
ellipsoid through the origin, so the frame suits areas a few tens of
kilometres across (:data:`MAX_RANGE_M`), not terrain. See docs/geography.md.

:func:`import_targets` reads victims' positions from a GeoJSON FeatureCollection
of Points (with an optional Polygon for the area) or a CSV with ``lat`` and
``lon`` columns and returns a :class:`~uavjrc.scenario.scenario.Scenario`.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pymap3d
from numpy.typing import ArrayLike, NDArray

from ..core.errors import InputError
from ..core.numeric import MAX_INTEGER_DIGITS, finite_float
from ..core.util import read_text

if TYPE_CHECKING:
    from .scenario import Scenario

Array = NDArray[np.float64]

#: Farthest a target or fence vertex may lie from the origin [m]. Beyond it the
#: flat-ground frame drifts from the Earth's curvature (the ground drops by
#: d^2 / 2R, 196 m at 50 km) and one radio model for the whole area makes no sense.
MAX_RANGE_M = 50_000.0
#: Default margin around the targets' bounding box when the file has no Polygon [m].
DEFAULT_MARGIN_M = 200.0
#: Fixed-point passes that put a ground point back on the ellipsoid; each cuts the
#: height error by (d/R)^2 < 1e-4, so three reach well below a micrometre at 50 km.
_GROUND_PASSES = 3
_PROPERTIES = ("weight", "rcs_m2", "name")
#: Narrowest a geofence may be [m], as its mean width 2 A / P (area A, perimeter P; a long
#: strip of width w has 2 A / P ~ w). Below it the ring is a line (collinear vertices, even
#: ones that a parallel of latitude bends by millimetres in the local frame) and no UAV fits.
MIN_FENCE_WIDTH_M = 1.0
#: Most vertices a geofence may have: it bounds the self-intersection sweep's worst case (a ring
#: whose edges all overlap in x makes it compare every pair).
MAX_FENCE_VERTICES = 10_000
#: How far a geofence vertex may lie outside the result's box [m] (the ENU round trip's rounding).
FENCE_BOX_TOLERANCE_M = 1e-6
#: Distance [m] within which a vertex counts as touching another edge of its fence: far below any
#: real fence's detail, far above the local frame's rounding.
FENCE_TOUCH_M = 1e-2
#: Edges compared per block in the self-intersection test (bounds its memory to a few MB per array).
_PAIRS_PER_BLOCK = 1 << 18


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


def check_fence(lon_deg: Array, ring: Array) -> None:
    """The one check of a fence (an open ring): not across the antimeridian, enclosing area, simple.

    Parameters
    ----------
    lon_deg : ndarray (K,)
        The vertices' longitudes [deg].
    ring : ndarray (K, 2)
        The same vertices in local metres.

    Raises
    ------
    InputError
        Field ``geofence[k]`` (``k`` the first vertex of the offending edge) or ``geofence``.
    """
    jump = np.abs(np.diff(np.append(lon_deg, lon_deg[0])))
    across = np.flatnonzero(jump > 180.0)
    if across.size:
        k = int(across[0])
        raise InputError(
            f"the edge from vertex {k} crosses the antimeridian (180 degrees of longitude); uavjrc does not "
            "split areas there: choose an area on one side, or give the targets alone (the box then comes "
            "from --margin-m)",
            None,
            f"geofence[{k}]",
        )
    nxt = np.roll(ring, -1, axis=0)
    same = np.flatnonzero(np.all(ring == nxt, axis=1))
    if same.size:
        k = int(same[0])
        raise InputError(f"vertex {(k + 1) % len(ring)} repeats vertex {k}", None, f"geofence[{k}]")
    area = 0.5 * abs(float(np.sum(ring[:, 0] * nxt[:, 1] - nxt[:, 0] * ring[:, 1])))
    width = 2.0 * area / float(np.sum(np.hypot(*(nxt - ring).T)))
    if width < MIN_FENCE_WIDTH_M:
        raise InputError(
            f"encloses no area: it is {width:.3g} m wide on average (2 x area / perimeter), under "
            f"{MIN_FENCE_WIDTH_M:g} m; its vertices lie on a line",
            None,
            "geofence",
        )
    crossing = _first_crossing(ring)
    if crossing is not None:
        i, j = crossing
        raise InputError(
            f"crosses itself: the edge from vertex {i} meets the edge from vertex {j}; "
            "give the ring's vertices in order around the area",
            None,
            f"geofence[{i}]",
        )


def _orient(a: Array, b: Array, c: Array) -> Array:
    """Sign (-1, 0, 1) of the turn a -> b -> c; 0 when c is within :data:`FENCE_TOUCH_M` of the line a-b."""
    cross = (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0])
    length = np.hypot(b[..., 0] - a[..., 0], b[..., 1] - a[..., 1])  # |cross| / length: c's distance from a-b
    return np.where(np.abs(cross) <= FENCE_TOUCH_M * length, 0, np.sign(cross))


def _within_box(a: Array, b: Array, p: Array) -> Array:
    """Whether ``p`` lies in the bounding box of segment a-b (for a collinear p: on the segment)."""
    lo, hi = np.minimum(a, b) - FENCE_TOUCH_M, np.maximum(a, b) + FENCE_TOUCH_M
    return np.all((p >= lo) & (p <= hi), axis=-1)


def _first_crossing(ring: Array) -> tuple[int, int] | None:
    """The first pair of edges (i < j) of the ring that meet, other than neighbours at their shared vertex."""
    k = len(ring)
    start, end = ring, np.roll(ring, -1, axis=0)
    # neighbours i, i+1 share vertex i+1; they overlap only where the ring turns back on itself (a spike)
    after = np.roll(end, -1, axis=0)
    spike = (_orient(start, end, after) == 0) & (np.sum((end - start) * (after - end), axis=1) < 0)
    if spike.any():
        i = int(np.flatnonzero(spike)[0])
        return i, (i + 1) % k
    lo = np.minimum(start, end) - FENCE_TOUCH_M
    hi = np.maximum(start, end) + FENCE_TOUCH_M
    # Sweep along x: with the edges sorted by their lowest x, edge r's x-range overlaps exactly the
    # edges r+1 .. ends[r]-1 after it, so only those pairs (O(k) for a fence of any real shape) are listed.
    order = np.argsort(lo[:, 0], kind="stable")
    ends = np.searchsorted(lo[order, 0], hi[order, 0], side="right")
    counts = np.maximum(ends - np.arange(1, k + 1), 0)
    found: list[tuple[int, int]] = []
    for rows in _blocks(counts, _PAIRS_PER_BLOCK):
        n = counts[rows]
        r = np.repeat(rows, n)
        s = r + 1 + np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
        a, b = np.minimum(order[r], order[s]), np.maximum(order[r], order[s])
        keep = (b - a >= 2) & ~((a == 0) & (b == k - 1))  # not neighbours, which share a vertex
        keep &= (lo[a, 1] <= hi[b, 1]) & (lo[b, 1] <= hi[a, 1])
        a, b = a[keep], b[keep]
        p1, p2, q1, q2 = start[a], end[a], start[b], end[b]
        d1, d2 = _orient(q1, q2, p1), _orient(q1, q2, p2)
        d3, d4 = _orient(p1, p2, q1), _orient(p1, p2, q2)
        meet = ((d1 * d2 < 0) & (d3 * d4 < 0)) | (
            ((d1 == 0) & _within_box(q1, q2, p1))
            | ((d2 == 0) & _within_box(q1, q2, p2))
            | ((d3 == 0) & _within_box(p1, p2, q1))
            | ((d4 == 0) & _within_box(p1, p2, q2))
        )
        found += zip(a[meet].tolist(), b[meet].tolist(), strict=True)
    return min(found) if found else None


def _blocks(counts: NDArray[np.int_], most: int) -> list[NDArray[np.int_]]:
    """Split the rows 0..len(counts)-1 into consecutive runs of at most ``most`` pairs (a row alone may exceed it)."""
    bounds = np.searchsorted(np.cumsum(counts), np.arange(most, int(counts.sum()) + most, most), side="right")
    edges = np.unique(np.concatenate([[0], np.minimum(np.maximum(bounds, 1), len(counts)), [len(counts)]]))
    return [np.arange(lo, hi) for lo, hi in itertools.pairwise(edges) if hi > lo]


def distance_to_ring(points: Array, ring: Array) -> Array:
    """Distance [m] from each point (..., 2) to the nearest edge of the closed ``ring`` (K, 2), shape (...)."""
    p = np.asarray(points, dtype=float)[..., None, :]
    a, ab = ring, np.roll(ring, -1, axis=0) - ring
    t = np.clip(np.sum((p - a) * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-300), 0.0, 1.0)
    gap = a + t[..., None] * ab - p
    return np.min(np.hypot(gap[..., 0], gap[..., 1]), axis=-1)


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


# --- import ------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class GeoTargets:
    """Targets read from a geographic file, before they are put in a local frame.

    Attributes
    ----------
    lat_deg, lon_deg : ndarray (N,)
        Target positions [deg].
    weight, rcs_m2 : ndarray (N,)
        Per-target weight (NaN where not given) and radar cross-section [m^2] (NaN where not given).
    names : tuple of str
        One label per target (``target-<k>`` where the file gives none).
    polygon_deg : ndarray (K, 2), optional
        The area as an open ring of (lat, lon) vertices [deg].
    labels : tuple of str
        Where each target is in the file, for errors (``features[3]``, ``row 5``).
    polygon_label : str
        Where the Polygon's ring is in the file (``features[0].geometry.coordinates[0]``), for errors.
    """

    lat_deg: Array
    lon_deg: Array
    weight: Array
    rcs_m2: Array
    names: tuple[str, ...]
    polygon_deg: Array | None
    labels: tuple[str, ...]
    polygon_label: str = "geofence"


def read_targets(path: str | Path) -> GeoTargets:
    """Read a ``.geojson``/``.json`` FeatureCollection or a ``.csv`` file of targets."""
    source = str(path)
    text = read_text(path, encoding="utf-8-sig")
    if not text.strip():
        raise InputError("is empty (expected a GeoJSON FeatureCollection or a CSV with lat and lon)", source)
    if Path(path).suffix.lower() == ".csv":
        return _read_csv(text, source)
    return _read_geojson(text, source)


def _read_geojson(text: str, source: str) -> GeoTargets:
    try:
        data = json.loads(text, parse_constant=_refuse_constant, parse_int=_json_int)
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})", source) from None
    except (RecursionError, ValueError) as exc:
        raise InputError(f"invalid JSON ({exc})", source) from None
    if not isinstance(data, dict) or data.get("type") != "FeatureCollection":
        kind = data.get("type") if isinstance(data, dict) else type(data).__name__
        raise InputError(f"must be a GeoJSON FeatureCollection, got {kind!r}", source, "type")
    features = data.get("features")
    if not isinstance(features, list):
        raise InputError("must be a list of Features", source, "features")
    points: list[list[float]] = []
    props: list[tuple[float, float, str]] = []
    labels: list[str] = []
    polygon, polygon_label = None, "geofence"
    for k, feature in enumerate(features):
        where = f"features[{k}]"
        geometry = feature.get("geometry") if isinstance(feature, dict) else None
        if not isinstance(feature, dict) or feature.get("type") != "Feature" or not isinstance(geometry, dict):
            raise InputError("must be a GeoJSON Feature with a geometry", source, where)
        kind = geometry.get("type")
        coords = geometry.get("coordinates")
        if kind == "Point":
            points.append(_position(coords, source, f"{where}.geometry.coordinates"))
            props.append(_target_properties(feature.get("properties"), len(points) - 1, source, where))
            labels.append(where)
        elif kind == "Polygon":
            if polygon is not None:
                raise InputError("a second Polygon; give the area as one Polygon", source, where)
            polygon = _polygon(coords, source, f"{where}.geometry.coordinates")
            polygon_label = f"{where}.geometry.coordinates[0]"
        else:
            raise InputError(f"must be a Point (a target) or a Polygon (the area), got {kind!r}", source, where)
    if not points:
        raise InputError("holds no Point feature (each target is a Point)", source, "features")
    xy = np.array(points)
    weight, rcs, names = zip(*props, strict=True)
    return GeoTargets(xy[:, 1], xy[:, 0], np.array(weight), np.array(rcs), names, polygon, tuple(labels), polygon_label)


def _refuse_constant(name: str) -> float:
    raise ValueError(f"{name} is not a valid JSON number")


def _position(coords: Any, source: str, field: str) -> list[float]:
    """A GeoJSON position ``[lon, lat]`` or ``[lon, lat, alt]`` (altitude ignored), checked."""
    if not isinstance(coords, list) or len(coords) not in (2, 3):
        raise InputError(f"must be [longitude, latitude], got {coords!r}", source, field)
    lon, lat = (_number(v, source, field) for v in coords[:2])
    check_latlon(np.array([lat]), np.array([lon]), source, field)
    return [lon, lat]


def _polygon(coords: Any, source: str, field: str) -> Array:
    """The outer ring of a GeoJSON Polygon as open (lat, lon) vertices (holes are not supported)."""
    if not isinstance(coords, list) or len(coords) != 1 or not isinstance(coords[0], list):
        raise InputError("must be one linear ring (a Polygon without holes)", source, field)
    ring = np.array([_position(p, source, f"{field}[0][{i}]") for i, p in enumerate(coords[0])]).reshape(-1, 2)
    if len(ring) >= 2 and np.array_equal(ring[0], ring[-1]):
        ring = ring[:-1]
    if len(ring) < 3:
        raise InputError("needs at least 3 distinct vertices", source, field)
    return ring[:, ::-1].copy()


def _target_properties(props: Any, k: int, source: str, where: str) -> tuple[float, float, str]:
    """``weight``, ``rcs_m2`` (NaN where absent) and ``name`` of one target; other properties are ignored."""
    if props is None:
        props = {}
    if not isinstance(props, dict):
        raise InputError("must be an object", source, f"{where}.properties")
    return _target_values(props, k, source, f"{where}.properties")


def _target_values(values: Mapping[str, Any], k: int, source: str, where: str) -> tuple[float, float, str]:
    weight = values.get("weight")
    rcs = values.get("rcs_m2")
    name = values.get("name")
    weight = math.nan if weight is None else _number(weight, source, f"{where}.weight")
    rcs = math.nan if rcs is None else _number(rcs, source, f"{where}.rcs_m2")
    if weight < 0:
        raise InputError(f"must not be negative, got {weight!r}", source, f"{where}.weight")
    if rcs <= 0:
        raise InputError(f"must be positive, got {rcs!r}", source, f"{where}.rcs_m2")
    if name is None:
        name = f"target-{k}"
    if not isinstance(name, str | int | float) or isinstance(name, bool):
        raise InputError(f"must be a string, got {name!r}", source, f"{where}.name")
    return weight, rcs, str(name)


def _read_csv(text: str, source: str) -> GeoTargets:
    reader = csv.DictReader(io.StringIO(text))
    header = _csv_header(reader.fieldnames or [], source)
    for key in ("lat", "lon"):
        if key not in header:
            raise InputError(f"needs a {key!r} column (columns: lat, lon, optional weight, rcs_m2, name)", source, key)
    lat, lon, props, labels = [], [], [], []
    for k, row in enumerate(reader):
        where = f"row {k + 2}"  # line number in the file, the header being line 1
        if any(cell.strip() for cell in row.get(None) or ()):  # csv keys cells beyond the header by None
            raise InputError(
                f"has {len(reader.fieldnames or []) + len(row[None])} cells for {len(reader.fieldnames or [])} "
                "columns in the header",
                source,
                where,
            )
        cells = {key: (row.get(header[key]) or "").strip() for key in ("lat", "lon", *_PROPERTIES) if key in header}
        numbers: dict[str, Any] = {}
        for key, cell in cells.items():
            if key == "name" or not cell:
                numbers[key] = cell or None
                continue
            try:
                numbers[key] = float(cell)
            except ValueError:
                raise InputError(f"must be a number, got {cell!r}", source, f"{where}.{key}") from None
        for key in ("lat", "lon"):
            if numbers.get(key) is None:
                raise InputError("missing (every row needs lat and lon)", source, f"{where}.{key}")
            _number(numbers[key], source, f"{where}.{key}")
        check_latlon(np.array([numbers["lat"]]), np.array([numbers["lon"]]), source, where)
        lat.append(numbers["lat"])
        lon.append(numbers["lon"])
        props.append(_target_values(numbers, k, source, where))
        labels.append(where)
    if not lat:
        raise InputError("holds no target rows (a header with lat and lon, then one row per target)", source)
    weight, rcs, names = zip(*props, strict=True)
    return GeoTargets(np.array(lat), np.array(lon), np.array(weight), np.array(rcs), names, None, tuple(labels))


def _csv_header(names: Sequence[str], source: str) -> dict[str, str]:
    """Column name (trimmed, lower case) -> the header's own spelling; a name given twice is refused,
    since which of the two columns holds the value would be a guess."""
    header: dict[str, str] = {}
    for k, raw in enumerate(names):
        key = (raw or "").strip().lower()
        if key in header and key:  # unnamed columns (trailing commas) are ignored anyway
            first = list(header).index(key) + 1
            raise InputError(
                f"column {key!r} appears twice in the header (columns {first} and {k + 1}); keep one",
                source,
                "header",
            )
        header[key] = raw
    return header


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


def import_targets(
    path: str | Path,
    origin: tuple[float, float] | None = None,
    margin_m: float = DEFAULT_MARGIN_M,
    name: str | None = None,
) -> Scenario:
    """A scenario from a GeoJSON or CSV file of targets (see the module docstring).

    Parameters
    ----------
    path : path
        ``.geojson``/``.json`` FeatureCollection of Points (plus at most one
        Polygon, the area) or ``.csv`` with ``lat``, ``lon`` and optional
        ``weight``, ``rcs_m2``, ``name`` columns.
    origin : (lat_deg, lon_deg), optional
        Origin of the local frame [deg]; the targets' centroid by default.
    margin_m : float
        Margin around the targets' bounding box [m] when there is no Polygon.
    name : str, optional
        Scenario name (default: the file's stem).

    Returns
    -------
    Scenario
        Targets in local metres, the area in ``params``, and ``geo`` (origin
        and fence) and ``target_names`` set.
    """
    from ..core.params import make_params
    from .scenario import Scenario

    source = str(path)
    if isinstance(margin_m, bool) or not (isinstance(margin_m, int | float) and 0 < margin_m <= MAX_RANGE_M):
        raise InputError(f"must be a positive number of metres up to {MAX_RANGE_M:g}, got {margin_m!r}", "--margin-m")
    found = read_targets(path)
    lat0, lon0 = origin if origin is not None else centroid(found.lat_deg, found.lon_deg)
    try:
        frame = GeoFrame(lat0, lon0, found.polygon_deg)
    except InputError as exc:  # the Polygon's checks, named by where the ring is in the file
        raise InputError(exc.problem, source, rename_fence_field(exc.field, found.polygon_label)) from None
    xy = frame.to_enu(found.lat_deg, found.lon_deg)
    frame.check_range(xy, source, found.labels)
    fence = frame.fence_enu()
    if fence is not None:
        frame.check_range(fence, source, "geofence")
        frame.check_targets(xy, source, found.labels)
        lo, hi = fence.min(axis=0), fence.max(axis=0)
    else:
        lo, hi = xy.min(axis=0) - margin_m, xy.max(axis=0) + margin_m
    params = make_params({"x_min_m": lo[0], "x_max_m": hi[0], "y_min_m": lo[1], "y_max_m": hi[1]}, source)
    rcs = np.where(np.isnan(found.rcs_m2), params.rcs_m2, found.rcs_m2)
    weight = np.where(np.isnan(found.weight), 1.0, found.weight)
    try:
        return Scenario(xy, params, weight, rcs, name or Path(path).stem, geo=frame, target_names=found.names)
    except InputError as exc:
        raise exc.with_source(source) from None


def inside_ring(xy: Array, ring: Array) -> Array:
    """Which points (N, 2) lie inside the closed ``ring`` (K, 2) or within :data:`FENCE_TOUCH_M` of its edges."""
    from matplotlib.path import Path as PolygonPath

    inside = PolygonPath(ring).contains_points(xy)
    near = np.flatnonzero(~inside)  # outside, or on the boundary within the tolerance?
    rows = max(1, _PAIRS_PER_BLOCK // len(ring))
    for first in range(0, near.size, rows):
        chunk = near[first : first + rows]
        inside[chunk] = distance_to_ring(xy[chunk], ring) <= FENCE_TOUCH_M
    return inside


def _check_inside(xy: Array, fence: Array, source: str | None, labels: Sequence[str] | str) -> None:
    """Every target inside the fence (the solvers only know its bounding box); ``labels`` as for
    :meth:`GeoFrame.check_range`."""
    outside = np.flatnonzero(~inside_ring(xy, fence))
    if outside.size:
        k = int(outside[0])
        where = f"{labels}[{k}]" if isinstance(labels, str) else labels[k]
        raise InputError("lies outside the geofence (the Polygon that gives the area)", source, where)


__all__ = [
    "DEFAULT_MARGIN_M",
    "MAX_RANGE_M",
    "GeoFrame",
    "GeoTargets",
    "centroid",
    "check_latlon",
    "frame_from_json",
    "import_targets",
    "parse_latlon",
    "read_targets",
]
