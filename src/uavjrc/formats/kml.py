"""KML 2.2 of a result or a mission for Google Earth (the ``kml`` export format).

``absolute`` altitudes (above mean sea level) = the launch site's ``alt_amsl_m`` + the
height above it, which is what the flight plans fly (relative altitude over a home at
``alt_amsl_m``). Ground points are ``clampToGround``. A mission's paths are ``gx:Track``
with one ``when`` per waypoint, so Google Earth's time slider plays the mission. The
document validates against the OGC KML 2.2 schema and Google's ``kml22gx.xsd``
(docs/formats.md).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime, timedelta
from typing import TYPE_CHECKING, Any

import numpy as np

from ..core.escape import xml_text
from ..core.numeric import Array
from ..scenario.result import register_output
from .georef import GeoVehicle, ccw_ring, geo_deployment, geo_mission
from .registry import register_format

if TYPE_CHECKING:
    from ..scenario.result import SolveResult

KML_NS = "http://www.opengis.net/kml/2.2"
GX_NS = "http://www.google.com/kml/ext/2.2"
#: Mission time zero in the KML tracks when no start time is given (a fixed, documented epoch).
DEFAULT_START = datetime(2000, 1, 1, tzinfo=UTC)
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


@register_format("kml", suffix=".kml", options=("start",), help="Google Earth, paths as tracks over time")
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


register_output("to_kml", to_kml)

__all__ = ["DEFAULT_START", "mission_kml", "to_kml"]
