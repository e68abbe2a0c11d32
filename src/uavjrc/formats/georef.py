"""Results and missions on the map: the latitude/longitude view that every export format writes.

Every format needs the scenario's origin (:class:`uavjrc.scenario.geo.GeoFrame`), which
:func:`uavjrc.scenario.imports.import_targets` sets and results and missions carry.
Horizontal positions become latitude and longitude through the local ENU
frame; heights are metres above the launch site's ground (flat ground, see
docs/geography.md). :func:`geo_deployment` does it for a result, :func:`geo_mission`
for a mission; the writers (:mod:`uavjrc.formats.geojson`, :mod:`uavjrc.formats.kml`,
the plans of :mod:`uavjrc.formats.plans`) only lay the figures out.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..core.errors import InputError
from ..core.numeric import Array
from ..scenario.geo import GeoFrame

if TYPE_CHECKING:
    from ..scenario.result import SolveResult

MISSION_SCHEMA = "uavjrc.mission/1"


def require_geo(result: SolveResult, source: str | None = None) -> GeoFrame:
    """The result's frame, or an :class:`InputError` saying how to get one."""
    if result.geo is None:
        raise _no_origin(source)
    return result.geo


def _no_origin(source: str | None) -> InputError:
    return InputError(
        "has no origin, so its metres cannot be placed on a map; make the scenario with "
        "'uavjrc scenario import' or give it an [origin] table (lat_deg, lon_deg)",
        source,
        "origin",
    )


@dataclass(frozen=True, eq=False)
class GeoDeployment:
    """A deployment in latitude and longitude, with the figures every format shows.

    Latitude/longitude arrays are (..., 2) in degrees; heights in metres above take-off.
    """

    frame: GeoFrame
    targets_deg: Array
    uavs_deg: Array
    heights_m: Array
    fbs_deg: Array
    fbs_height_m: float
    area_deg: Array
    target_names: tuple[str, ...]
    uav_names: tuple[str, ...]
    figures: list[dict[str, float | None]]
    fbs_figures: dict[str, float | None]


def box_ring(params: Any) -> Array:
    """The area box's corners (4, 2) in local metres, counter-clockwise from (x_min, y_min)."""
    p = params
    return np.array([[p.x_min_m, p.y_min_m], [p.x_max_m, p.y_min_m], [p.x_max_m, p.y_max_m], [p.x_min_m, p.y_max_m]])


def geo_deployment(result: SolveResult, source: str | None = None) -> GeoDeployment:
    """Convert a result's positions to degrees and collect its per-UAV figures."""
    frame = require_geo(result, source)
    dep, ev, p = result.deployment, result.evaluation, result.params
    m = len(dep.uavs)
    frame.check_range(
        np.vstack([dep.uavs[:, :2], dep.fbs[None, :2]]), source, [*(f"uavs[{k}]" for k in range(m)), "fbs"]
    )
    ground = frame.to_geodetic(np.vstack([dep.targets, dep.uavs[:, :2], dep.fbs[None, :2]]))
    area = frame.geofence_deg if frame.geofence_deg is not None else frame.to_geodetic(box_ring(p))
    names = result.target_names or tuple(f"target-{k}" for k in range(m))
    margin = ev.rate_bps - p.rate_min_bps
    with np.errstate(divide="ignore"):
        snr_db = 10.0 * np.log10(ev.radar_snr)
    columns = {
        "gamma": dep.gamma,
        "height_m": dep.uavs[:, 2],
        "rate_bps": ev.rate_bps,
        "rate_margin_bps": margin,
        "radar_snr": ev.radar_snr,
        "radar_snr_db": snr_db,
        "radar_range_m": ev.radar_range_m,
        "target_distance_m": ev.target_distance_m,
        "fbs_distance_m": ev.fbs_distance_m,
        "weight": dep.weights,
        "rcs_m2": dep.rcs,
    }
    figures = [{k: _finite(v[i]) for k, v in columns.items()} for i in range(m)]
    fbs_figures = {
        "height_m": float(dep.fbs[2]),
        "rate_total_bps": _finite(ev.rate_total_bps),
        "rate_min_bps": float(p.rate_min_bps),
        "n_rate_satisfied": float(ev.n_rate_satisfied),
    }
    return GeoDeployment(
        frame,
        ground[:m],
        ground[m : 2 * m],
        dep.uavs[:, 2].astype(float),
        ground[2 * m],
        float(dep.fbs[2]),
        np.asarray(area, dtype=float),
        tuple(names),
        tuple(f"uav-{i}" for i in range(m)),
        figures,
        fbs_figures,
    )


def _finite(value: Any) -> float | None:
    number = float(value)
    return number if math.isfinite(number) else None


@dataclass(frozen=True, eq=False)
class GeoVehicle:
    """One vehicle of a mission on the map.

    ``track_deg`` is (K, 2) latitude/longitude of its waypoints [deg]; ``times_s``
    and ``heights_m`` (above its site's ground) are (K,); ``ground_amsl_m`` is its
    launch site's ground altitude above mean sea level [m].
    """

    name: str
    role: str
    target: int | None
    target_name: str | None
    launch: str
    pad: int
    times_s: Array
    track_deg: Array
    heights_m: Array
    station_deg: Array
    station_height_m: float
    on_station_s: float
    leave_station_s: float
    energy_wh: float
    reserve_wh: float
    ground_amsl_m: float
    waypoints_m: Array


@dataclass(frozen=True, eq=False)
class GeoMission:
    """A mission (``uavjrc.mission/1``) converted to degrees for the writers."""

    frame: GeoFrame
    area_deg: Array
    targets_deg: Array
    target_names: tuple[str, ...]
    sites: tuple[dict[str, Any], ...]
    vehicles: tuple[GeoVehicle, ...]
    takeoff_height_m: dict[str, float]
    summary: dict[str, Any]


def is_mission(data: Mapping[str, Any]) -> bool:
    """Whether a parsed JSON document is a mission (by its ``schema``)."""
    return data.get("schema") == MISSION_SCHEMA


def geo_mission(mission: Mapping[str, Any], source: str | None = None) -> GeoMission:
    """Convert a mission's dict (``Mission.to_dict()``) to degrees; it must have an origin."""
    if mission.get("origin") is None:
        raise _no_origin(source)
    frame = GeoFrame.from_parts(mission["origin"], None, source, "geofence")
    area_deg = _area_deg(mission, frame, source)
    vehicles = mission["vehicles"]
    sites = tuple(_site_deg(s, frame) for s in mission["launch"])
    alt = {s["name"]: float(s.get("alt_amsl_m", 0.0)) for s in sites}
    wps = [np.asarray(v["waypoints"], dtype=float).reshape(-1, 4) for v in vehicles]
    stations = np.array([v["station"] for v in vehicles], dtype=float).reshape(-1, 3)
    targets = np.asarray(mission.get("targets", []), dtype=float).reshape(-1, 3)[:, :2]
    # one conversion for every point of every vehicle (stations and targets too)
    stacked = np.vstack([*(w[:, 1:3] for w in wps), stations[:, :2], targets])
    frame.check_range(stacked, source, "vehicles")
    ground = frame.to_geodetic(stacked)
    cuts = np.cumsum([len(w) for w in wps])[:-1] if wps else []
    tracks = np.split(ground[: sum(len(w) for w in wps)], cuts) if wps else []
    n_wp = sum(len(w) for w in wps)
    station_deg = ground[n_wp : n_wp + len(vehicles)]
    out = []
    for k, (v, w, track) in enumerate(zip(vehicles, wps, tracks, strict=True)):
        out.append(
            GeoVehicle(
                name=str(v["name"]),
                role=str(v["role"]),
                target=v.get("target"),
                target_name=v.get("target_name"),
                launch=str(v["launch"]),
                pad=int(v["pad"]),
                times_s=w[:, 0].copy(),
                track_deg=track,
                heights_m=w[:, 3].copy(),
                station_deg=station_deg[k],
                station_height_m=float(stations[k, 2]),
                on_station_s=float(v["on_station_s"]),
                leave_station_s=float(v["leave_station_s"]),
                energy_wh=float(v["energy_wh"]),
                reserve_wh=float(v["reserve_wh"]),
                ground_amsl_m=alt.get(str(v["launch"]), 0.0),
                waypoints_m=w,
            )
        )
    names = mission.get("target_names") or [f"target-{k}" for k in range(len(targets))]
    takeoff = {
        "uav": float((mission.get("vehicle") or {}).get("takeoff_height_m", 10.0)),
        "fbs": float((mission.get("fbs_vehicle") or mission.get("vehicle") or {}).get("takeoff_height_m", 10.0)),
    }
    return GeoMission(
        frame,
        area_deg,
        ground[n_wp + len(vehicles) :],
        tuple(str(n) for n in names),
        sites,
        tuple(out),
        takeoff,
        dict(mission.get("summary") or {}),
    )


def _area_deg(mission: Mapping[str, Any], frame: GeoFrame, source: str | None) -> Array:
    """The mission's geofence as (K, 2) latitude/longitude [deg]: its polygon, else its box."""
    fence = mission.get("geofence") or {}
    if fence.get("polygon_deg") is not None:
        return np.asarray(fence["polygon_deg"], dtype=float).reshape(-1, 2)
    return frame.to_geodetic(mission_area_m(mission, source))


def mission_area_m(mission: Mapping[str, Any], source: str | None = None) -> Array:
    """The mission's geofence in local metres, an open ring (K, 2): its polygon, else its box."""
    fence = mission.get("geofence") or {}
    if fence.get("polygon_m") is not None:
        return np.asarray(fence["polygon_m"], dtype=float).reshape(-1, 2)
    box = fence.get("box_m")
    if box is None:
        p = mission.get("params") or {}
        box = [p.get(k) for k in ("x_min_m", "x_max_m", "y_min_m", "y_max_m")]
    try:
        x0, x1, y0, y1 = (float(v) for v in box)
    except (TypeError, ValueError):
        raise InputError("missing (a mission needs geofence.box_m or geofence.polygon_m)", source, "geofence") from None
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])


def _site_deg(site: Mapping[str, Any], frame: GeoFrame) -> dict[str, Any]:
    out = dict(site)
    if out.get("lat_deg") is None:
        lat, lon = frame.to_geodetic(np.array([[float(site["x_m"]), float(site["y_m"])]]))[0]
        out |= {"lat_deg": float(lat), "lon_deg": float(lon)}
    out.setdefault("alt_amsl_m", 0.0)
    out.setdefault("pads", 1)
    return out


def ccw_ring(ring_deg: Array) -> list[list[float]]:
    """A closed ``[lon, lat]`` ring from open (lat, lon) vertices, counter-clockwise (RFC 7946 exterior).

    The winding is the sign of the shoelace area in (longitude, latitude).
    """
    lonlat = np.asarray(ring_deg, dtype=float)[:, ::-1]
    x, y = lonlat[:, 0], lonlat[:, 1]
    signed = float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    if signed < 0:
        lonlat = lonlat[::-1]
    closed = np.vstack([lonlat, lonlat[:1]])
    return closed.tolist()


def _in_range(figures: Mapping[str, float | None]) -> bool:
    d, r = figures["target_distance_m"], figures["radar_range_m"]
    return d is not None and r is not None and d <= r


__all__ = [
    "MISSION_SCHEMA",
    "GeoDeployment",
    "GeoMission",
    "GeoVehicle",
    "box_ring",
    "ccw_ring",
    "geo_deployment",
    "geo_mission",
    "is_mission",
    "mission_area_m",
    "require_geo",
]
