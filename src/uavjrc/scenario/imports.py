"""Victims on a map into a scenario: a GeoJSON FeatureCollection or a CSV with lat/lon columns.

:func:`import_targets` reads victims' positions from a GeoJSON FeatureCollection
of Points (with an optional Polygon for the area) or a CSV with ``lat`` and
``lon`` columns and returns a :class:`~uavjrc.scenario.scenario.Scenario` in the
local frame of :mod:`uavjrc.scenario.geo` (docs/geography.md).
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import InputError
from ..core.numeric import Array
from ..core.util import read_text
from .geo import MAX_RANGE_M, GeoFrame, _json_int, _number, centroid, check_latlon, rename_fence_field
from .scenario import Scenario

#: Default margin around the targets' bounding box when the file has no Polygon [m].
DEFAULT_MARGIN_M = 200.0
_PROPERTIES = ("weight", "rcs_m2", "name")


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


__all__ = ["DEFAULT_MARGIN_M", "GeoTargets", "import_targets", "read_targets"]
