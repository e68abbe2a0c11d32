"""Export a deployment to maps and flight plans: GeoJSON, KML, QGroundControl and MAVLink files.

Every format needs the scenario's origin (:class:`uavjrc.geo.GeoFrame`), which
:func:`uavjrc.geo.import_targets` sets and the result JSON carries. Horizontal
positions become latitude and longitude through the local ENU frame; heights
stay metres above the take-off point (flat ground, see docs/geography.md):

- GeoJSON (RFC 7946): targets, UAV hover points and the FBS as Point features
  with their figures, each UAV-target and UAV-FBS link as a LineString, the
  area as a Polygon. A position's third number is the height above take-off.
- KML 2.2: the same, heights ``relativeToGround``.
- ``qgc``: one QGroundControl ``.plan`` file per vehicle (plan format version 1,
  mission version 2), home at the launch point, takeoff, waypoint at the hover
  point, loiter unlimited, and the area as an inclusion geofence.
- ``wpl``: one ``QGC WPL 110`` text file per vehicle with the same mission items
  (home first, as the format requires). The format has no fence section.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .errors import InputError
from .geo import GeoFrame
from .util import atomic_write_text

if TYPE_CHECKING:
    from .result import SolveResult

Array = NDArray[np.float64]
FORMATS = ("geojson", "kml", "qgc", "wpl")
MISSION_FORMATS = ("qgc", "wpl")

# MAVLink numbers (common.xml) used by the mission files.
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LOITER_UNLIM = 17
MAV_CMD_NAV_TAKEOFF = 22
MAV_FRAME_GLOBAL = 0
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_AUTOPILOT_PX4 = 12
MAV_TYPE_QUADROTOR = 2
#: QGroundControl's AltitudeMode for heights relative to home.
QGC_ALTITUDE_RELATIVE = 1
KML_NS = "http://www.opengis.net/kml/2.2"


def require_geo(result: SolveResult, source: str | None = None) -> GeoFrame:
    """The result's frame, or an :class:`InputError` saying how to get one."""
    if result.geo is None:
        raise InputError(
            "has no origin, so its metres cannot be placed on a map; make the scenario with "
            "'uavjrc scenario import' or give it an [origin] table (lat_deg, lon_deg)",
            source,
            "origin",
        )
    return result.geo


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
    figures: list[dict[str, float]]
    fbs_figures: dict[str, float]

    @property
    def vehicle_names(self) -> tuple[str, ...]:
        """Every UAV, then the FBS."""
        return (*self.uav_names, "fbs")


def geo_deployment(result: SolveResult, source: str | None = None) -> GeoDeployment:
    """Convert a result's positions to degrees and collect its per-UAV figures."""
    frame = require_geo(result, source)
    dep, ev, p = result.deployment, result.evaluation, result.params
    m = len(dep.uavs)
    frame.check_range(
        np.vstack([dep.uavs[:, :2], dep.fbs[None, :2]]), source, [*(f"uavs[{k}]" for k in range(m)), "fbs"]
    )
    ground = frame.to_geodetic(np.vstack([dep.targets, dep.uavs[:, :2], dep.fbs[None, :2]]))
    if frame.geofence_deg is not None:
        area = frame.geofence_deg
    else:
        box = np.array([[p.x_min_m, p.y_min_m], [p.x_max_m, p.y_min_m], [p.x_max_m, p.y_max_m], [p.x_min_m, p.y_max_m]])
        area = frame.to_geodetic(box)
    width = len(str(max(m - 1, 0)))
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
        "rate_min_bps": p.rate_min_bps,
        "n_rate_satisfied": ev.n_rate_satisfied,
    }
    return GeoDeployment(
        frame,
        ground[:m],
        ground[m : 2 * m],
        dep.uavs[:, 2].copy(),
        ground[2 * m],
        float(dep.fbs[2]),
        area,
        tuple(names),
        tuple(f"uav-{i:0{width}d}" for i in range(m)),
        figures,
        fbs_figures,
    )


def _finite(value: Any) -> float | None:
    number = float(value)
    return number if math.isfinite(number) else None


# --- GeoJSON -----------------------------------------------------------------------


def to_geojson(result: SolveResult, source: str | None = None) -> dict[str, Any]:
    """The deployment as a GeoJSON FeatureCollection (RFC 7946), ready for ``json.dumps``."""
    g = geo_deployment(result, source)
    features: list[dict[str, Any]] = []
    for k, ((lat, lon), name) in enumerate(zip(g.targets_deg.tolist(), g.target_names, strict=True)):
        props = {"kind": "target", "index": k, "name": name, "weight": g.figures[k]["weight"]}
        props["rcs_m2"] = g.figures[k]["rcs_m2"]
        features.append(_feature("Point", [lon, lat], props))
    fbs_position = [g.fbs_deg[1], g.fbs_deg[0], g.fbs_height_m]
    for m, ((lat, lon), h, name) in enumerate(zip(g.uavs_deg.tolist(), g.heights_m, g.uav_names, strict=True)):
        uav_position = [lon, lat, float(h)]
        figs = g.figures[m]
        features.append(_feature("Point", uav_position, {"kind": "uav", "index": m, "name": name, **figs}))
        t_lat, t_lon = g.targets_deg[m].tolist()
        radar = {"kind": "radar_link", "uav": m, "target": m, "distance_m": figs["target_distance_m"]}
        radar.update(radar_range_m=figs["radar_range_m"], in_range=_in_range(figs))
        features.append(_feature("LineString", [uav_position, [t_lon, t_lat, 0.0]], radar))
        comm = {"kind": "comm_link", "uav": m, "rate_bps": figs["rate_bps"], "rate_margin_bps": figs["rate_margin_bps"]}
        features.append(_feature("LineString", [uav_position, fbs_position], comm))
    features.append(_feature("Point", fbs_position, {"kind": "fbs", "name": "fbs", **g.fbs_figures}))
    ring = [[lon, lat] for lat, lon in g.area_deg.tolist()]
    features.append(_feature("Polygon", [[*ring, ring[0]]], {"kind": "area"}))
    return {
        "type": "FeatureCollection",
        "name": result.method,
        "properties": {
            "origin": {"lat_deg": g.frame.lat_deg, "lon_deg": g.frame.lon_deg},
            "heights": "metres above the take-off point (flat ground)",
            "method": result.method,
            "feasible": result.feasible,
        },
        "features": features,
    }


def _in_range(figures: Mapping[str, float | None]) -> bool:
    d, r = figures["target_distance_m"], figures["radar_range_m"]
    return d is not None and r is not None and d <= r


def _feature(kind: str, coordinates: Any, properties: dict[str, Any]) -> dict[str, Any]:
    return {"type": "Feature", "geometry": {"type": kind, "coordinates": coordinates}, "properties": properties}


# --- KML ---------------------------------------------------------------------------

#: KML colours are aabbggrr; the same hues as the HTML view.
_KML_STYLES = {"target": "ff2828dc", "uav": "ffd6641e", "fbs": "ff3caa14", "radar": "ff999999", "comm": "ff00a5ff"}


def to_kml(result: SolveResult, source: str | None = None) -> str:
    """The deployment as a KML 2.2 document (heights ``relativeToGround``)."""
    g = geo_deployment(result, source)
    ET.register_namespace("", KML_NS)
    root = ET.Element(f"{{{KML_NS}}}kml")
    doc = _sub(root, "Document")
    _sub(doc, "name", f"uavjrc {result.method} deployment")
    for style, colour in _KML_STYLES.items():
        st = _sub(doc, "Style", id=style)
        _sub(_sub(st, "IconStyle"), "color", colour)
        line = _sub(st, "LineStyle")
        _sub(line, "color", colour)
        _sub(line, "width", "2")
    area = _placemark(_folder(doc, "Area"), "area", None, {})
    ring = [(lon, lat, 0.0) for lat, lon in g.area_deg.tolist()]
    boundary = _sub(_sub(_sub(area, "Polygon"), "outerBoundaryIs"), "LinearRing")
    _sub(boundary, "coordinates", _kml_coords([*ring, ring[0]]))
    _sub(_sub(_sub(area, "Style"), "PolyStyle"), "fill", "0")
    targets = _folder(doc, "Targets")
    for k, (lat, lon) in enumerate(g.targets_deg.tolist()):
        mark = _placemark(targets, g.target_names[k], "target", {"weight": g.figures[k]["weight"]})
        _point(mark, (lon, lat, 0.0))
    uavs, links = _folder(doc, "UAVs"), _folder(doc, "Links")
    fbs = (g.fbs_deg[1], g.fbs_deg[0], g.fbs_height_m)
    for m, ((lat, lon), h) in enumerate(zip(g.uavs_deg.tolist(), g.heights_m.tolist(), strict=True)):
        here = (lon, lat, h)
        _point(_placemark(uavs, g.uav_names[m], "uav", g.figures[m]), here)
        target = (*g.targets_deg[m, ::-1].tolist(), 0.0)
        _line(_placemark(links, f"{g.uav_names[m]} radar", "radar", {}), [here, target])
        comm = {"rate_margin_bps": g.figures[m]["rate_margin_bps"]}
        _line(_placemark(links, f"{g.uav_names[m]} to fbs", "comm", comm), [here, fbs])
    _point(_placemark(_folder(doc, "FBS"), "fbs", "fbs", g.fbs_figures), fbs)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode", xml_declaration=True) + "\n"


def _sub(parent: ET.Element, tag: str, text: str | None = None, **attrib: str) -> ET.Element:
    el = ET.SubElement(parent, f"{{{KML_NS}}}{tag}", attrib)
    if text is not None:
        el.text = text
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
            _sub(_sub(extended, "Data", name=key), "value", "" if value is None else repr(value))
    return mark


def _point(mark: ET.Element, position: tuple[float, float, float]) -> None:
    point = _sub(mark, "Point")
    _sub(point, "altitudeMode", "relativeToGround")
    _sub(point, "coordinates", _kml_coords([position]))


def _line(mark: ET.Element, positions: list[tuple[float, float, float]]) -> None:
    line = _sub(mark, "LineString")
    _sub(line, "altitudeMode", "relativeToGround")
    _sub(line, "coordinates", _kml_coords(positions))


def _kml_coords(positions: list[tuple[float, float, float]]) -> str:
    return " ".join(f"{lon!r},{lat!r},{float(h)!r}" for lon, lat, h in positions)


# --- mission files -----------------------------------------------------------------


@dataclass(frozen=True)
class Flight:
    """One vehicle's plan: home (launch point), hover point [deg] and height above home [m]."""

    name: str
    home_deg: tuple[float, float]
    hover_deg: tuple[float, float]
    height_m: float

    def items(self) -> list[tuple[int, int, float, float, float]]:
        """(command, frame, lat, lon, alt) of takeoff, waypoint and loiter-unlimited."""
        lat, lon = self.hover_deg
        rel = MAV_FRAME_GLOBAL_RELATIVE_ALT
        return [
            (MAV_CMD_NAV_TAKEOFF, rel, *self.home_deg, self.height_m),
            (MAV_CMD_NAV_WAYPOINT, rel, lat, lon, self.height_m),
            (MAV_CMD_NAV_LOITER_UNLIM, rel, lat, lon, self.height_m),
        ]


def flights(g: GeoDeployment, launch: tuple[float, float] | None = None) -> list[Flight]:
    """Every UAV's flight, then the FBS's, all from ``launch`` (default: the origin) [deg]."""
    home = launch if launch is not None else (g.frame.lat_deg, g.frame.lon_deg)
    home = (float(home[0]), float(home[1]))
    g.frame.check_range(g.frame.to_enu([home[0]], [home[1]]), "--launch", ["launch point"])
    hover = [*g.uavs_deg.tolist(), g.fbs_deg.tolist()]
    heights = [*g.heights_m.tolist(), g.fbs_height_m]
    return [
        Flight(name, home, (lat, lon), h) for name, (lat, lon), h in zip(g.vehicle_names, hover, heights, strict=True)
    ]


#: The constraints of the flight box: a vehicle sent outside them would leave the area or the ground.
BOX_CONSTRAINTS = ("C5", "C6", "C7")


def require_flyable(result: SolveResult, source: str | None = None) -> None:
    """Refuse a plan for any vehicle outside the flight area or its heights (C5-C7, as the audit judges).

    A map (GeoJSON, KML) may show such a deployment; a flight plan must not send a drone there.
    """
    for v in result.evaluation.violations:
        if v.constraint in BOX_CONSTRAINTS:
            where = "fbs" if v.uav is None else f"uavs[{v.uav}]"
            raise InputError(
                f"is outside the flight area ({v.constraint}: {v.detail}); no plan is written", source, where
            )


def to_mission(
    result: SolveResult, format: str = "qgc", launch: tuple[float, float] | None = None, source: str | None = None
) -> dict[str, str]:
    """One plan per vehicle as ``{file name: text}``: ``uav-0.plan``, …, ``fbs.plan`` (or ``.waypoints``)."""
    if format not in MISSION_FORMATS:
        raise InputError(f"unknown mission format {format!r}; choose {' or '.join(MISSION_FORMATS)}", "--format")
    require_flyable(result, source)
    g = geo_deployment(result, source)
    plans = flights(g, launch)
    if format == "wpl":
        return {f"{f.name}.waypoints": wpl_text(f) for f in plans}
    return {f"{f.name}.plan": json.dumps(qgc_plan(f, g.area_deg), indent=2) + "\n" for f in plans}


def qgc_plan(flight: Flight, fence_deg: Array) -> dict[str, Any]:
    """A QGroundControl plan (``fileType`` Plan, version 1) for one vehicle with an inclusion fence."""
    items = [
        {
            "type": "SimpleItem",
            "autoContinue": True,
            "command": command,
            "doJumpId": k + 1,
            "frame": frame,
            "params": [0, 0, 0, None, lat, lon, alt],
            "Altitude": alt,
            "AltitudeMode": QGC_ALTITUDE_RELATIVE,
            "AMSLAltAboveTerrain": None,
        }
        for k, (command, frame, lat, lon, alt) in enumerate(flight.items())
    ]
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "uavjrc",
        "mission": {
            "version": 2,
            "firmwareType": MAV_AUTOPILOT_PX4,
            "vehicleType": MAV_TYPE_QUADROTOR,
            "cruiseSpeed": 15,
            "hoverSpeed": 5,
            "globalPlanAltitudeMode": QGC_ALTITUDE_RELATIVE,
            # home altitude AMSL is unknown on flat ground; mission heights are relative to it
            "plannedHomePosition": [*flight.home_deg, 0],
            "items": items,
        },
        "geoFence": {
            "version": 2,
            "circles": [],
            "polygons": [{"inclusion": True, "version": 1, "polygon": fence_deg.tolist()}],
        },
        "rallyPoints": {"version": 2, "points": []},
    }


def wpl_text(flight: Flight) -> str:
    """The ``QGC WPL 110`` file: home (item 0, absolute frame), then the plan's items.

    Columns: seq, current, frame, command, param1-4, latitude, longitude, altitude, autocontinue.
    """
    rows = [(MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL, *flight.home_deg, 0.0), *flight.items()]
    lines = ["QGC WPL 110"]
    for seq, (command, frame, lat, lon, alt) in enumerate(rows):
        current = 1 if seq == 0 else 0
        lines.append(f"{seq}\t{current}\t{frame}\t{command}\t0\t0\t0\t0\t{lat:.10f}\t{lon:.10f}\t{alt:.4f}\t1")
    return "\n".join(lines) + "\n"


def write_files(folder: str | Path, files: Mapping[str, str]) -> list[Path]:
    """Write ``files`` into ``folder`` (created if needed), each atomically."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        paths = [folder / name for name in files]
        for path, text in zip(paths, files.values(), strict=True):
            atomic_write_text(path, text)
    except OSError as exc:
        raise InputError(f"cannot write the plans ({exc.strerror or exc})", str(folder), "--out") from None
    return paths


__all__ = [
    "FORMATS",
    "MISSION_FORMATS",
    "Flight",
    "GeoDeployment",
    "flights",
    "geo_deployment",
    "qgc_plan",
    "require_geo",
    "to_geojson",
    "to_kml",
    "to_mission",
    "wpl_text",
    "write_files",
]
