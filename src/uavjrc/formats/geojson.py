"""GeoJSON (RFC 7946) of a result or a mission (the ``geojson`` export format).

Positions are ``[longitude, latitude]`` only, because RFC 7946's third number is the
height above the WGS84 *ellipsoid* and a site's altitude is known above mean sea level,
not above the ellipsoid. Heights are properties: ``height_m`` (above the launch site's
ground) and ``alt_amsl_m``; a path's per-vertex ``t_s`` and ``height_m`` are arrays.
Polygon exteriors are counter-clockwise (docs/formats.md).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from ..core.escape import json_strings
from ..scenario.result import register_output
from .georef import MISSION_SCHEMA, _in_range, ccw_ring, geo_deployment, geo_mission
from .registry import register_format

if TYPE_CHECKING:
    from ..scenario.result import SolveResult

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


@register_format("geojson", suffix=".geojson", help="map of the mission (RFC 7946)")
def mission_geojson_text(mission: Mapping[str, Any], source: str | None = None) -> str:
    """:func:`mission_geojson` as text: the ``geojson`` export format."""
    return geojson_text(mission_geojson(mission, source))


def geojson_text(document: Mapping[str, Any]) -> str:
    """A GeoJSON document as UTF-8-safe JSON text (every string through :func:`uavjrc.core.escape.json_text`)."""
    return json.dumps(json_strings(document), indent=1, ensure_ascii=False, allow_nan=False) + "\n"


def _feature(kind: str, coordinates: Any, properties: dict[str, Any]) -> dict[str, Any]:
    return {"type": "Feature", "geometry": {"type": kind, "coordinates": coordinates}, "properties": properties}


register_output("to_geojson", to_geojson)

__all__ = ["geojson_text", "mission_geojson", "mission_geojson_text", "to_geojson"]
