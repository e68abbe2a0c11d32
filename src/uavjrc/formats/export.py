"""Export deployments and missions to maps: GeoJSON (RFC 7946) and KML 2.2.

Every format needs the scenario's origin (:class:`uavjrc.scenario.geo.GeoFrame`), which
:func:`uavjrc.scenario.geo.import_targets` sets and results and missions carry.
Horizontal positions become latitude and longitude through the local ENU
frame. Heights are metres above the launch site's ground (flat ground, see
docs/geography.md); the formats differ in how they say so (docs/formats.md):

- GeoJSON (RFC 7946): positions are ``[longitude, latitude]`` only, because
  RFC 7946's third number is the height above the WGS84 *ellipsoid* and a
  site's altitude is known above mean sea level, not above the ellipsoid.
  Heights are properties: ``height_m`` (above the launch site's ground) and
  ``alt_amsl_m``; a path's per-vertex ``t_s`` and ``height_m`` are arrays.
  Polygon exteriors are counter-clockwise.
- KML 2.2: ``absolute`` altitudes (above mean sea level) = the launch site's
  ``alt_amsl_m`` + the height above it, which is what the flight plans fly
  (relative altitude over a home at ``alt_amsl_m``). Ground points are
  ``clampToGround``. A mission's paths are ``gx:Track`` with one ``when`` per
  waypoint, so Google Earth's time slider plays the mission. The document
  validates against the OGC KML 2.2 schema and Google's ``kml22gx.xsd``.

The flight plans (``qgc``, ``wpl``) and the manifest are in :mod:`uavjrc.formats.plans`.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..core.errors import InputError
from ..core.escape import json_strings, xml_text
from ..scenario.geo import GeoFrame

if TYPE_CHECKING:
    from ..scenario.result import SolveResult

Array = NDArray[np.float64]
FORMATS = ("geojson", "kml", "qgc", "wpl", "manifest")
MISSION_FORMATS = ("qgc", "wpl")
MAP_FORMATS = ("geojson", "kml")
MISSION_SCHEMA = "uavjrc.mission/1"
KML_NS = "http://www.opengis.net/kml/2.2"
GX_NS = "http://www.google.com/kml/ext/2.2"
#: Mission time zero in the KML tracks when no start time is given (a fixed, documented epoch).
DEFAULT_START = datetime(2000, 1, 1, tzinfo=UTC)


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


# --- a deployment (a result) in degrees ------------------------------------------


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

    @property
    def vehicle_names(self) -> tuple[str, ...]:
        """Every UAV, then the FBS."""
        return (*self.uav_names, "fbs")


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


# --- a mission in degrees ----------------------------------------------------------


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


# --- GeoJSON -----------------------------------------------------------------------

#: How the GeoJSON documents say what their heights are.
GEOJSON_HEIGHTS = (
    "positions are [longitude, latitude] (WGS84); heights are properties: height_m above the launch "
    "site's ground (flat ground) and alt_amsl_m above mean sea level (the site's alt_amsl_m + height_m)"
)


def to_geojson(result: SolveResult, source: str | None = None) -> dict[str, Any]:
    """The deployment as a GeoJSON FeatureCollection (RFC 7946), ready for :func:`geojson_text`."""
    g = geo_deployment(result, source)
    features: list[dict[str, Any]] = []
    for k, ((lat, lon), name) in enumerate(zip(g.targets_deg.tolist(), g.target_names, strict=True)):
        props = {"kind": "target", "index": k, "name": name, "weight": g.figures[k]["weight"]}
        props["rcs_m2"] = g.figures[k]["rcs_m2"]
        features.append(_feature("Point", [lon, lat], props))
    fbs_position = [float(g.fbs_deg[1]), float(g.fbs_deg[0])]
    for m, ((lat, lon), h, name) in enumerate(zip(g.uavs_deg.tolist(), g.heights_m.tolist(), g.uav_names, strict=True)):
        figs = g.figures[m]
        features.append(_feature("Point", [lon, lat], {"kind": "uav", "index": m, "name": name, **figs}))
        t_lat, t_lon = g.targets_deg[m].tolist()
        radar = {"kind": "radar_link", "uav": m, "target": m, "distance_m": figs["target_distance_m"]}
        radar.update(radar_range_m=figs["radar_range_m"], in_range=_in_range(figs), height_m=[h, 0.0])
        features.append(_feature("LineString", [[lon, lat], [t_lon, t_lat]], radar))
        comm = {"kind": "comm_link", "uav": m, "rate_bps": figs["rate_bps"], "rate_margin_bps": figs["rate_margin_bps"]}
        comm["height_m"] = [h, g.fbs_height_m]
        features.append(_feature("LineString", [[lon, lat], fbs_position], comm))
    features.append(_feature("Point", fbs_position, {"kind": "fbs", "name": "fbs", **g.fbs_figures}))
    features.append(_feature("Polygon", [ccw_ring(g.area_deg)], {"kind": "area"}))
    return {
        "type": "FeatureCollection",
        "name": result.method,
        "properties": {
            "origin": {"lat_deg": g.frame.lat_deg, "lon_deg": g.frame.lon_deg},
            "heights": GEOJSON_HEIGHTS,
            "method": result.method,
            "feasible": result.feasible,
        },
        "features": features,
    }


def mission_geojson(mission: Mapping[str, Any], source: str | None = None) -> dict[str, Any]:
    """A mission as a GeoJSON FeatureCollection (RFC 7946): area, targets, sites, stations and paths."""
    g = geo_mission(mission, source)
    features = [_feature("Polygon", [ccw_ring(g.area_deg)], {"kind": "area"})]
    for k, ((lat, lon), name) in enumerate(zip(g.targets_deg.tolist(), g.target_names, strict=True)):
        features.append(_feature("Point", [lon, lat], {"kind": "target", "index": k, "name": name}))
    for s in g.sites:
        props = {"kind": "launch", "name": s["name"], "pads": s["pads"], "alt_amsl_m": s["alt_amsl_m"]}
        features.append(_feature("Point", [s["lon_deg"], s["lat_deg"]], props))
    for v in g.vehicles:
        common = {"vehicle": v.name, "role": v.role, "target": v.target, "target_name": v.target_name}
        station = {"kind": "station", "name": v.name, **common, "height_m": v.station_height_m}
        station |= {"alt_amsl_m": v.ground_amsl_m + v.station_height_m, "on_station_s": v.on_station_s}
        station |= {"leave_station_s": v.leave_station_s, "energy_wh": v.energy_wh, "reserve_wh": v.reserve_wh}
        features.append(_feature("Point", v.station_deg[::-1].tolist(), station))
        path = {"kind": "path", "name": v.name, **common, "launch": v.launch, "pad": v.pad}
        path |= {"t_s": v.times_s.tolist(), "height_m": v.heights_m.tolist()}
        path["alt_amsl_m"] = (v.ground_amsl_m + v.heights_m).tolist()
        features.append(_feature("LineString", v.track_deg[:, ::-1].tolist(), path))
    return {
        "type": "FeatureCollection",
        "name": "mission",
        "properties": {
            "schema": MISSION_SCHEMA,
            "origin": {"lat_deg": g.frame.lat_deg, "lon_deg": g.frame.lon_deg},
            "heights": GEOJSON_HEIGHTS,
            "summary": g.summary,
        },
        "features": features,
    }


def geojson_text(document: Mapping[str, Any]) -> str:
    """A GeoJSON document as UTF-8-safe JSON text (every string through :func:`uavjrc.core.escape.json_text`)."""
    return json.dumps(json_strings(document), indent=1, ensure_ascii=False, allow_nan=False) + "\n"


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


def _feature(kind: str, coordinates: Any, properties: dict[str, Any]) -> dict[str, Any]:
    return {"type": "Feature", "geometry": {"type": kind, "coordinates": coordinates}, "properties": properties}


# --- KML ---------------------------------------------------------------------------

#: KML colours are aabbggrr; the same hues as the HTML view.
_KML_STYLES = {
    "target": "ff2828dc",
    "uav": "ffd6641e",
    "fbs": "ff3caa14",
    "launch": "ff000000",
    "radar": "ff999999",
    "comm": "ff00a5ff",
    "area": "ff3c3c3c",
}


def to_kml(result: SolveResult, source: str | None = None, ground_amsl_m: float | None = None) -> str:
    """The deployment as a KML 2.2 document; heights ``absolute`` = ``ground_amsl_m`` + height above take-off.

    ``ground_amsl_m`` defaults to the ``alt_amsl_m`` of the result's first launch site (0 without one).
    """
    g = geo_deployment(result, source)
    if ground_amsl_m is None:
        sites = getattr(result, "launch", None)
        ground_amsl_m = float(sites[0].alt_amsl_m) if sites else 0.0
    root, doc = _kml_document(f"uavjrc {result.method} deployment")
    _kml_area(doc, g.area_deg)
    _kml_targets(doc, g.targets_deg, g.target_names)
    uavs, links = _folder(doc, "UAVs"), _folder(doc, "Links")
    fbs = (float(g.fbs_deg[1]), float(g.fbs_deg[0]), ground_amsl_m + g.fbs_height_m)
    for m, ((lat, lon), h) in enumerate(zip(g.uavs_deg.tolist(), g.heights_m.tolist(), strict=True)):
        here = (lon, lat, ground_amsl_m + h)
        _point(_placemark(uavs, g.uav_names[m], "uav", g.figures[m]), here, "absolute")
        t_lat, t_lon = g.targets_deg[m].tolist()
        _line(_placemark(links, f"{g.uav_names[m]} radar", "radar", {}), [here, (t_lon, t_lat, ground_amsl_m)])
        comm = {"rate_margin_bps": g.figures[m]["rate_margin_bps"]}
        _line(_placemark(links, f"{g.uav_names[m]} to fbs", "comm", comm), [here, fbs])
    _point(_placemark(_folder(doc, "FBS"), "fbs", "fbs", g.fbs_figures), fbs, "absolute")
    return _kml_text(root)


def mission_kml(mission: Mapping[str, Any], source: str | None = None, start: datetime | None = None) -> str:
    """A mission as KML 2.2: area, targets, sites, stations, links and one ``gx:Track`` per vehicle.

    ``start`` is the wall-clock time of mission time 0 (default :data:`DEFAULT_START`).
    """
    g = geo_mission(mission, source)
    start = start or DEFAULT_START
    root, doc = _kml_document("uavjrc mission")
    _kml_area(doc, g.area_deg)
    _kml_targets(doc, g.targets_deg, g.target_names)
    sites = _folder(doc, "Launch sites")
    for s in g.sites:
        data = {"pads": s["pads"], "alt_amsl_m": s["alt_amsl_m"]}
        _point(_placemark(sites, s["name"], "launch", data), (s["lon_deg"], s["lat_deg"], 0.0), "clampToGround")
    stations, links, tracks = _folder(doc, "Stations"), _folder(doc, "Links"), _folder(doc, "Paths")
    fbs = next((v for v in g.vehicles if v.role == "fbs"), None)
    for v in g.vehicles:
        style = "fbs" if v.role == "fbs" else "uav"
        here = (*v.station_deg[::-1].tolist(), v.ground_amsl_m + v.station_height_m)
        data = {"target_name": v.target_name, "on_station_s": v.on_station_s, "leave_station_s": v.leave_station_s}
        data |= {"height_m": v.station_height_m, "energy_wh": v.energy_wh, "reserve_wh": v.reserve_wh}
        _point(_placemark(stations, v.name, style, data), here, "absolute")
        if v.role != "fbs" and v.target is not None and 0 <= v.target < len(g.targets_deg):
            t_lat, t_lon = g.targets_deg[v.target].tolist()
            _line(_placemark(links, f"{v.name} radar", "radar", {}), [here, (t_lon, t_lat, v.ground_amsl_m)])
            if fbs is not None:
                there = (*fbs.station_deg[::-1].tolist(), fbs.ground_amsl_m + fbs.station_height_m)
                _line(_placemark(links, f"{v.name} to fbs", "comm", {}), [here, there])
        mark = _placemark(tracks, f"{v.name} path", style, {"launch": v.launch, "pad": v.pad})
        _track(mark, v, start)
    return _kml_text(root)


def _kml_document(name: str) -> tuple[ET.Element, ET.Element]:
    ET.register_namespace("", KML_NS)
    ET.register_namespace("gx", GX_NS)
    root = ET.Element(f"{{{KML_NS}}}kml")
    doc = _sub(root, "Document")
    _sub(doc, "name", name)
    for style, colour in _KML_STYLES.items():  # shared styles come before any feature (KML 2.2 schema order)
        st = _sub(doc, "Style", id=style)
        _sub(_sub(st, "IconStyle"), "color", colour)
        line = _sub(st, "LineStyle")
        _sub(line, "color", colour)
        _sub(line, "width", "2")
        if style == "area":
            _sub(_sub(st, "PolyStyle"), "fill", "0")
    return root, doc


def _kml_area(doc: ET.Element, area_deg: Array) -> None:
    area = _placemark(_folder(doc, "Area"), "area", "area", {})
    ring = [(lon, lat, 0.0) for lon, lat in ccw_ring(area_deg)]
    polygon = _sub(area, "Polygon")
    _sub(polygon, "altitudeMode", "clampToGround")
    _sub(_sub(_sub(polygon, "outerBoundaryIs"), "LinearRing"), "coordinates", _kml_coords(ring))


def _kml_targets(doc: ET.Element, targets_deg: Array, names: Sequence[str]) -> None:
    folder = _folder(doc, "Targets")
    for k, (lat, lon) in enumerate(targets_deg.tolist()):
        _point(_placemark(folder, names[k], "target", {"index": k}), (lon, lat, 0.0), "clampToGround")


def _kml_text(root: ET.Element) -> str:
    ET.indent(root)
    return ET.tostring(root, encoding="unicode", xml_declaration=True) + "\n"


def _sub(parent: ET.Element, tag: str, text: str | None = None, ns: str = KML_NS, **attrib: str) -> ET.Element:
    """A child element; every text and attribute value passes :func:`uavjrc.core.escape.xml_text`."""
    el = ET.SubElement(parent, f"{{{ns}}}{tag}", {k: xml_text(v) for k, v in attrib.items()})
    if text is not None:
        el.text = xml_text(text)
    return el


def _folder(doc: ET.Element, name: str) -> ET.Element:
    folder = _sub(doc, "Folder")
    _sub(folder, "name", name)
    return folder


def _placemark(parent: ET.Element, name: str, style: str | None, data: Mapping[str, Any]) -> ET.Element:
    mark = _sub(parent, "Placemark")
    _sub(mark, "name", name)
    if style:
        _sub(mark, "styleUrl", f"#{style}")
    if data:
        extended = _sub(mark, "ExtendedData")
        for key, value in data.items():
            _sub(_sub(extended, "Data", name=key), "value", _kml_value(value))
    return mark


def _kml_value(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool | str):
        return str(value)
    if isinstance(value, int | np.integer):
        return str(int(value))
    return repr(float(value))


def _point(mark: ET.Element, position: tuple[float, float, float], mode: str) -> None:
    point = _sub(mark, "Point")
    _sub(point, "altitudeMode", mode)
    _sub(point, "coordinates", _kml_coords([position]))


def _line(mark: ET.Element, positions: list[tuple[float, float, float]]) -> None:
    line = _sub(mark, "LineString")
    _sub(line, "altitudeMode", "absolute")
    _sub(line, "coordinates", _kml_coords(positions))


def _track(mark: ET.Element, v: GeoVehicle, start: datetime) -> None:
    """A ``gx:Track``: one ``when`` and one ``gx:coord`` (lon lat alt, absolute) per waypoint."""
    track = _sub(mark, "Track", ns=GX_NS)
    _sub(track, "altitudeMode", "absolute")
    for t in v.times_s.tolist():
        _sub(track, "when", _iso(start + timedelta(seconds=t)))
    alt = v.ground_amsl_m + v.heights_m
    for (lat, lon), a in zip(v.track_deg.tolist(), alt.tolist(), strict=True):
        _sub(track, "coord", f"{float(lon)!r} {float(lat)!r} {float(a)!r}", ns=GX_NS)


def _iso(moment: datetime) -> str:
    return moment.astimezone(UTC).strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z"


def _kml_coords(positions: Sequence[Sequence[float]]) -> str:
    """``lon,lat,alt`` tuples separated by spaces, every number a plain float (never a numpy repr)."""
    return " ".join(",".join(repr(float(c)) for c in p) for p in positions)


__all__ = [
    "DEFAULT_START",
    "FORMATS",
    "MAP_FORMATS",
    "MISSION_FORMATS",
    "MISSION_SCHEMA",
    "GeoDeployment",
    "GeoMission",
    "GeoVehicle",
    "box_ring",
    "ccw_ring",
    "geo_deployment",
    "geo_mission",
    "geojson_text",
    "is_mission",
    "mission_area_m",
    "mission_geojson",
    "mission_kml",
    "require_geo",
    "to_geojson",
    "to_kml",
]
