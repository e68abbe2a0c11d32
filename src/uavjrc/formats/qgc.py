"""QGroundControl ``.plan`` files (JSON, ``fileType`` Plan, version 1): the ``qgc`` export format.

One plan per vehicle with its mission items (:func:`uavjrc.formats.plans.mission_items`),
the geofence as an inclusion polygon and every launch site as a rally point (docs/formats.md).
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from ..core.escape import json_strings
from .georef import GeoMission, GeoVehicle
from .plans import FIRMWARE, _site, _victim, mission_items
from .registry import register_format

MAV_TYPE_QUADROTOR = 2
#: QGroundControl's AltitudeMode for heights relative to home.
QGC_ALTITUDE_RELATIVE = 1


def qgc_plan(g: GeoMission, v: GeoVehicle, firmware: str = "px4") -> dict[str, Any]:
    """A QGroundControl plan (``fileType`` Plan, version 1) for one vehicle, with fence and rally points."""
    items = []
    for k, it in enumerate(mission_items(v, _victim(g, v))):
        entry: dict[str, Any] = {
            "type": "SimpleItem",
            "autoContinue": True,
            "command": it.command,
            "doJumpId": k + 1,
            "frame": it.frame,
            "params": [*it.params, it.lat, it.lon, it.alt],
        }
        if it.is_nav:
            entry |= {"Altitude": it.alt, "AltitudeMode": QGC_ALTITUDE_RELATIVE, "AMSLAltAboveTerrain": None}
        items.append(entry)
    home = v.track_deg[0].tolist()
    rally = [[s["lat_deg"], s["lon_deg"], g.takeoff_height_m[v.role]] for s in g.sites]
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "uavjrc",
        "mission": {
            "version": 2,
            "firmwareType": FIRMWARE[firmware],
            "vehicleType": MAV_TYPE_QUADROTOR,
            "cruiseSpeed": _max_speed(v),
            "hoverSpeed": _max_speed(v),
            "globalPlanAltitudeMode": QGC_ALTITUDE_RELATIVE,
            "plannedHomePosition": [*home, _site(g, v)["alt_amsl_m"]],
            "items": items,
        },
        "geoFence": {
            "version": 2,
            "circles": [],
            "polygons": [{"inclusion": True, "version": 1, "polygon": g.area_deg.tolist()}],
        },
        "rallyPoints": {"version": 2, "points": rally},
    }


def _max_speed(v: GeoVehicle) -> float:
    w = v.waypoints_m
    dt = np.diff(w[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        speed = np.where(dt > 0, np.hypot(*np.diff(w[:, 1:3], axis=0).T) / dt, 0.0)
    return float(np.max(speed, initial=0.0))


__all__ = ["qgc_plan", "qgc_text"]


@register_format(
    "qgc", suffix=".plan", kind="plans", options=("firmware",), help="QGroundControl plans, one per vehicle"
)
def qgc_text(g: GeoMission, v: GeoVehicle, firmware: str = "px4") -> str:
    """:func:`qgc_plan` as the text of a ``.plan`` file (every string through ``json_strings``)."""
    plan = json_strings(qgc_plan(g, v, firmware))
    return json.dumps(plan, indent=2, ensure_ascii=False, allow_nan=False) + "\n"
