"""Operation events: victims found, victims rescued, vehicles failing (CSV or GeoJSON).

CSV columns ``time_s, kind, name`` and a position as ``lat_deg, lon_deg``
(geographic scenarios) or ``x_m, y_m`` (local metres); a ``rescued`` or
``vehicle_fault`` row leaves the position empty. GeoJSON: Point features
with properties ``time_s``, ``kind``, ``name`` (their coordinates are only
used for victims). Every problem is refused as :class:`~uavjrc.core.errors.InputError`
naming the file, the row or feature, the field and the problem.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import InputError
from ..core.util import read_text
from ..scenario.scenario import Scenario

KINDS = ("victim", "rescued", "vehicle_fault")
#: Airframe names an operation flies (docs/operations.md, "Fleet").
VEHICLE_NAME = re.compile(r"(uav|fbs)-(\d+)")


@dataclass(frozen=True)
class Event:
    """One event of an operation.

    Attributes
    ----------
    time_s : float
        When it happens [s from the start of the operation].
    kind : {'victim', 'rescued', 'vehicle_fault'}
    name : str
        The victim's name, or the airframe's (``uav-K``, ``fbs-K``) for a fault.
    xy : tuple of float, optional
        A new victim's ground position in the local frame [m].
    where : str
        Where it came from (``row 3``, ``features[2]``), for messages.
    """

    time_s: float
    kind: str
    name: str
    xy: tuple[float, float] | None = None
    where: str = ""


def load_events(
    path: str | Path,
    scenario: Scenario,
    duration_s: float,
    fleet: int | None = None,
) -> list[Event]:
    """Read and check an events file against ``scenario`` and an operation of ``duration_s`` [s].

    ``fleet`` (number of UAV airframes), when given, bounds the UAV names a
    fault may name. Returns the events sorted by time (stable).
    """
    source = str(path)
    text = read_text(path)
    is_json = Path(path).suffix.lower() in (".geojson", ".json") or text.lstrip().startswith("{")
    raw = _read_geojson(text, source, scenario) if is_json else _read_csv(text, source, scenario)
    return check_events(raw, scenario, duration_s, fleet, source)


def check_events(
    events: Sequence[Event], scenario: Scenario, duration_s: float, fleet: int | None, source: str | None = None
) -> list[Event]:
    """The checks every event list passes (files and the Python API alike); returns them sorted by time."""
    known = set(_scenario_names(scenario))
    victims: dict[str, float] = {}
    rescued: set[str] = set()
    lo, hi = _area(scenario)
    for e in sorted(events, key=lambda e: e.time_s):
        where = e.where or e.name
        if e.kind not in KINDS:
            raise InputError(f"unknown kind {e.kind!r}; use one of {', '.join(KINDS)}", source, f"{where}.kind")
        if not (0 <= e.time_s <= duration_s):
            raise InputError(
                f"time {e.time_s:g} s is outside the operation (0 to {duration_s:g} s)", source, f"{where}.time_s"
            )
        if not e.name:
            raise InputError("is empty", source, f"{where}.name")
        if e.kind == "victim":
            if e.name in known or e.name in victims:
                raise InputError(f"name {e.name!r} is used twice", source, f"{where}.name")
            if e.xy is None:
                raise InputError("a victim needs a position", source, where)
            xy = np.asarray(e.xy)
            if np.any(xy < lo) or np.any(xy > hi) or not _in_fence(scenario, xy):
                raise InputError(
                    f"victim at ({xy[0]:.1f}, {xy[1]:.1f}) m lies outside the area", source, f"{where}.position"
                )
            victims[e.name] = e.time_s
        elif e.kind == "rescued":
            if e.name not in known and e.name not in victims:
                raise InputError(f"no victim named {e.name!r} is known by then", source, f"{where}.name")
            if e.name in rescued:
                raise InputError(f"victim {e.name!r} is rescued twice", source, f"{where}.name")
            rescued.add(e.name)
        else:
            _check_vehicle(e.name, fleet, source, f"{where}.name")
    return sorted(events, key=lambda e: e.time_s)


def _check_vehicle(name: str, fleet: int | None, source: str | None, field: str) -> None:
    match = VEHICLE_NAME.fullmatch(name)
    if match is None:
        raise InputError(f"unknown vehicle {name!r}; airframes are named uav-K and fbs-K", source, field)
    if match.group(1) == "uav" and fleet is not None and int(match.group(2)) >= fleet:
        raise InputError(f"unknown vehicle {name!r}; the fleet is uav-0 to uav-{fleet - 1}", source, field)


def _scenario_names(scenario: Scenario) -> list[str]:
    return list(scenario.target_names or [f"target-{k}" for k in range(scenario.n_targets)])


def _area(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    p = scenario.params
    return np.array([p.x_min_m, p.y_min_m]), np.array([p.x_max_m, p.y_max_m])


def _in_fence(scenario: Scenario, xy: np.ndarray) -> bool:
    """Whether ``xy`` lies inside the geofence polygon (true without one)."""
    fence = scenario.geo.fence_enu() if scenario.geo is not None else None
    if fence is None:
        return True
    from matplotlib.path import Path as MplPath  # a point-in-polygon test (matplotlib is a dependency)

    return bool(MplPath(fence).contains_point(xy, radius=1e-6) or MplPath(fence).contains_point(xy, radius=-1e-6))


# --- readers ----------------------------------------------------------------------------


def _number(value: Any, source: str, field: str) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise InputError(f"must be a number, got {value!r}", source, field) from None
    if not math.isfinite(out) or isinstance(value, bool):
        raise InputError(f"must be a finite number, got {value!r}", source, field)
    return out


def _to_local(scenario: Scenario, lat: float, lon: float, source: str, field: str) -> tuple[float, float]:
    if scenario.geo is None:
        raise InputError("lat/lon need a geographic scenario (one with an origin); give x_m, y_m", source, field)
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise InputError(f"({lat:g}, {lon:g}) is not a latitude and longitude", source, field)
    x, y = scenario.geo.to_enu(lat, lon)
    return float(x), float(y)


def _read_csv(text: str, source: str, scenario: Scenario) -> list[Event]:
    reader = csv.reader(io.StringIO(text))
    try:
        header = [h.strip().lower() for h in next(reader)]
    except StopIteration:
        raise InputError("is empty (a header time_s, kind, name, then one row per event)", source) from None
    for h in header:
        if header.count(h) > 1:
            raise InputError(f"column {h!r} appears twice", source, h)
    for key in ("time_s", "kind", "name"):
        if key not in header:
            raise InputError(f"needs a {key!r} column (time_s, kind, name, then x_m, y_m or lat_deg, lon_deg)", source)
    geographic = "lat_deg" in header or "lon_deg" in header
    pair = ("lat_deg", "lon_deg") if geographic else ("x_m", "y_m")
    if geographic and ("x_m" in header or "y_m" in header):
        raise InputError("give the position as lat_deg, lon_deg or as x_m, y_m, not both", source)
    events = []
    for k, row in enumerate(reader, start=2):
        if not any(cell.strip() for cell in row):
            continue
        where = f"row {k}"
        if len(row) > len(header):
            raise InputError(f"has {len(row)} cells for {len(header)} columns", source, where)
        cells = dict(zip(header, (c.strip() for c in row), strict=False))
        time_s = _number(cells.get("time_s", ""), source, f"{where}.time_s")
        kind, name = cells.get("kind", ""), cells.get("name", "")
        xy = None
        if kind == "victim":
            for key in pair:
                if key not in header or not cells.get(key):
                    raise InputError("missing (a victim needs a position)", source, f"{where}.{key}")
            a, b = (_number(cells[key], source, f"{where}.{key}") for key in pair)
            xy = _to_local(scenario, a, b, source, where) if geographic else (a, b)
        events.append(Event(time_s, kind, name, xy, where))
    return events


def _read_geojson(text: str, source: str, scenario: Scenario) -> list[Event]:
    try:
        data = json.loads(text)
    except (json.JSONDecodeError, RecursionError, ValueError) as exc:
        raise InputError(f"invalid JSON ({exc})", source) from None
    if not isinstance(data, dict) or data.get("type") != "FeatureCollection":
        raise InputError("must be a GeoJSON FeatureCollection", source, "type")
    features = data.get("features")
    if not isinstance(features, list):
        raise InputError("must be a list of Features", source, "features")
    return list(_features(features, source, scenario))


def _features(features: Iterable[Any], source: str, scenario: Scenario) -> Iterable[Event]:
    for k, feature in enumerate(features):
        where = f"features[{k}]"
        geometry = feature.get("geometry") if isinstance(feature, dict) else None
        props = feature.get("properties") if isinstance(feature, dict) else None
        if not isinstance(geometry, dict) or geometry.get("type") != "Point" or not isinstance(props, dict):
            raise InputError("must be a Point Feature with properties time_s, kind, name", source, where)
        for key in ("time_s", "kind", "name"):
            if key not in props:
                raise InputError("missing", source, f"{where}.properties.{key}")
        time_s = _number(props["time_s"], source, f"{where}.properties.time_s")
        kind, name = str(props["kind"]), str(props["name"])
        xy = None
        if kind == "victim":
            coords = geometry.get("coordinates")
            if not isinstance(coords, list) or len(coords) not in (2, 3):
                raise InputError(f"must be [longitude, latitude], got {coords!r}", source, f"{where}.geometry")
            lon, lat = (_number(c, source, f"{where}.geometry.coordinates") for c in coords[:2])
            xy = _to_local(scenario, lat, lon, source, f"{where}.geometry")
        yield Event(time_s, kind, name, xy, where)


__all__ = ["KINDS", "VEHICLE_NAME", "Event", "check_events", "load_events"]
