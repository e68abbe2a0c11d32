"""A small mission built by hand (not by the planner), so the exporters' tests know every number.

One site ``pad-a`` with two pads, 812.5 m above sea level, at the origin of the
shipped example. ``uav-0`` flies to its station over one intermediate waypoint
(10 m/s, then 6 m/s), serves 600 s, holds 20 s with its payload off, returns at
8 m/s. The FBS takes off 10 s later, waits 5 s above its pad, flies at 7 m/s,
serves 500 s, returns at 4 m/s. Takeoffs climb at 2.5 m/s, landings descend at
1.6 m/s, all within the default vehicle's limits.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

ORIGIN = {"lat_deg": 42.62892005512312, "lon_deg": 13.29176002931169}
ALT_AMSL_M = 812.5
TAKEOFF_M = 10.0
PADS = np.array([[-5.5, 0.0], [5.5, 0.0]])
TARGETS = [[130.0, 262.0, 0.0]]
#: A clockwise fence (local metres), so the GeoJSON writer must turn it.
FENCE_M = [[-300.0, -300.0], [-300.0, 350.0], [300.0, 350.0], [300.0, -300.0]]


def _legs(t0: float, start: list[float], moves: list[tuple[list[float], float]]) -> list[list[float]]:
    """Waypoints from ``start`` at ``t0``: each move is (point, horizontal speed) or (point, -duration) for vertical."""
    rows = [[t0, *start]]
    for point, speed in moves:
        last = rows[-1]
        horizontal = math.hypot(point[0] - last[1], point[1] - last[2])
        dt = horizontal / speed if speed > 0 else -speed
        rows.append([last[0] + dt, *point])
    return rows


def hand_mission() -> dict[str, Any]:
    """The mission as ``Mission.to_dict()`` writes it."""
    from uavjrc.flight import VehicleParams

    pad0, pad1 = [*PADS[0], 0.0], [*PADS[1], 0.0]
    top0, top1 = [*PADS[0], TAKEOFF_M], [*PADS[1], TAKEOFF_M]
    via, station0 = [60.0, 120.0, 40.0], [120.0, 250.0, 40.0]
    uav = _legs(0.0, pad0, [(top0, -4.0), (via, 10.0), (station0, 6.0)])
    on0 = uav[-1][0]
    uav += _legs(on0, station0, [(station0, -600.0), (station0, -20.0), (top0, 8.0), (pad0, -TAKEOFF_M / 1.6)])[1:]
    station1 = [-150.0, 80.0, 80.0]
    fbs = _legs(10.0, pad1, [(top1, -4.0), (top1, -5.0), (station1, 7.0)])
    on1 = fbs[-1][0]
    fbs += _legs(on1, station1, [(station1, -500.0), (top1, 4.0), (pad1, -TAKEOFF_M / 1.6)])[1:]
    vehicle = VehicleParams().model_dump()
    vehicles = [
        _vehicle("uav-0", "uav", 0, "school yard", 0, station0, uav, on0, on0 + 600.0, 20.0),
        _vehicle("fbs", "fbs", None, None, 1, station1, fbs, on1, on1 + 500.0, 0.0),
    ]
    return {
        "schema": "uavjrc.mission/1",
        "vehicles": vehicles,
        "summary": {
            "time_to_full_service_s": max(on0, on1),
            "makespan_lower_bound_s": max(on0, on1),
            "min_separation_m": 11.0,
            "service_until_s": min(on0 + 600.0, on1 + 500.0),
            "fleet": 2,
        },
        "vehicle": vehicle,
        "fbs_vehicle": vehicle,
        "launch": [{"name": "pad-a", "x_m": 0.0, "y_m": 0.0, "pads": 2, "alt_amsl_m": ALT_AMSL_M}],
        "origin": dict(ORIGIN),
        "geofence": {"box_m": [-300.0, 300.0, -300.0, 350.0], "polygon_m": FENCE_M, "polygon_deg": None},
        "targets": TARGETS,
        "target_names": ["school yard"],
        "params": {"x_min_m": -300.0, "x_max_m": 300.0, "y_min_m": -300.0, "y_max_m": 350.0, "h_max_m": 100.0},
    }


def _vehicle(name, role, target, target_name, pad, station, waypoints, on, leave, hold) -> dict[str, Any]:
    return {
        "name": name,
        "role": role,
        "target": target,
        "target_name": target_name,
        "launch": "pad-a",
        "pad": pad,
        "station": station,
        "waypoints": waypoints,
        "on_station_s": on,
        "leave_station_s": leave,
        "hold_s": hold,
        "energy_wh": 61.5,
        "reserve_wh": 18.5,
    }
