"""Shapes of flight paths: constant-velocity legs, their energy, pad timing, and detour candidates.

A path is an array of waypoints ``[t, x, y, z]`` (s, m) flown at constant
velocity between them. The planner (:mod:`uavjrc.flight.planner`) builds its
candidates from these pieces; see docs/mission.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..core.numeric import Array
from ..scenario.vehicle import VehicleParams

#: Detour offsets beside or above the straight leg's midpoint, in separations.
DETOURS = (1.5, 3.0)


def leg_path(start_t: float, points: Sequence[Array], vp: VehicleParams) -> Array:
    """Waypoints [t, x, y, z] through ``points`` at the fastest constant velocity each leg allows.

    Zero-length legs are dropped, so times increase strictly.
    """
    pts = np.asarray(points, dtype=float)
    d = np.diff(pts, axis=0)
    dt = vp.leg_time_s(np.hypot(d[:, 0], d[:, 1]), d[:, 2])
    keep = np.concatenate([[True], dt > 1e-12])
    t = start_t + np.concatenate([[0.0], np.cumsum(dt)])
    return np.column_stack([t, pts])[keep]


def path_energy_wh(waypoints: Array, vp: VehicleParams, on_s: float = 0.0, leave_s: float = 0.0) -> float:
    """Energy of a path [Wh]: each leg at P(V_h) plus climb power, plus the payload from ``on_s`` to ``leave_s``."""
    d = np.diff(np.asarray(waypoints, dtype=float), axis=0)
    if len(d) == 0:
        return vp.payload_power_w * (leave_s - on_s) / 3600.0
    dt = d[:, 0]
    power = vp.flight_power_w(np.hypot(d[:, 1], d[:, 2]) / dt, d[:, 3] / dt)
    return float(np.dot(power, dt) + vp.payload_power_w * (leave_s - on_s)) / 3600.0


def escape_time(path: Array, centre: Array, radius: float) -> float:
    """First time the path is at least ``radius`` from ``centre`` [s] (its end if never)."""
    for k in range(len(path) - 1):  # a handful of legs: the first one or two decide
        t0, t1 = path[k, 0], path[k + 1, 0]
        p0 = path[k, 1:] - centre
        v = (path[k + 1, 1:] - path[k, 1:]) / (t1 - t0)
        a, b, c = v @ v, 2.0 * p0 @ v, p0 @ p0 - radius * radius
        if c >= 0:
            return float(t0)
        if a > 0:  # c < 0: one root ahead
            tau = (-b + math.sqrt(b * b - 4.0 * a * c)) / (2.0 * a)
            if tau <= t1 - t0:
                return float(t0 + tau)
    return float(path[-1, 0])


def climb_out(path: Array, vp: VehicleParams, sep: float) -> float:
    """Earliest takeoff [s] of the next vehicle on the pad of ``path``: it climbs straight up at the climb speed.

    Both climb at the same speed while ``path`` rises vertically, so the gap
    stays ``climb * dt``. Once it leaves with horizontal speed a and climb rate
    b < climb, the vertical gap closes at ``c = climb - b`` while the horizontal one
    opens at a: the least distance is ``climb * dt * a / sqrt(a^2 + c^2)``, so
    ``dt >= sep * sqrt(1 + (c / a)^2) / climb``. (Assumes the follower climbs at
    the same speed; the exact check confirms every takeoff.)
    """
    w = vp.climb_speed_m_per_s
    if len(path) < 3:
        return float(path[0, 0] + sep / w)
    d = path[2] - path[1]
    a = float(np.hypot(d[1], d[2])) / d[0]
    c = max(w - d[3] / d[0], 0.0)
    factor = math.sqrt(1.0 + (c / a) ** 2) if a > 0 else 1.0
    return float(path[0, 0] + sep * factor / w)


def approach_gap(path: Array, vp: VehicleParams, sep: float) -> float:
    """Time [s] the previous vehicle on the pad must have touched down before ``path`` starts its vertical landing.

    The previous vehicle descends the column at ``descent``; ``path`` comes in on
    its last leg with horizontal speed a and descent rate b. With the previous
    touchdown G before, their least distance is ``(h0 + descent G) a / sqrt(a^2 + c^2)``
    with ``c = descent - b``, so ``G >= (sep sqrt(1 + (c / a)^2) - h0) / descent``.
    """
    vd, h0 = vp.descent_speed_m_per_s, vp.takeoff_height_m
    if len(path) < 3:
        return 0.0
    d = path[-2] - path[-3]
    a = float(np.hypot(d[1], d[2])) / d[0]
    b = max(-d[3] / d[0], 0.0)
    c = max(vd - b, 0.0)
    need = sep * math.sqrt(1.0 + (c / a) ** 2) if a > 0 else sep * vd / b if b > 0 else sep
    return max(0.0, (need - h0) / vd)


def detours(
    a: Array, b: Array, sep: float, z_lo: float, z_hi: float, vp: VehicleParams, layer: float
) -> list[list[Array]]:
    """Via-point lists from ``a`` to ``b``: straight first, then through a low layer, then beside or above.

    The low layer (height ``layer``) runs below the stations: the vehicle
    changes height at its end nearest the station (``a`` for a return, ``b``
    for an outbound flight) as steeply as its limits allow, and flies level
    the rest of the way. The other detours pass ``1.5`` or ``3`` separations
    beside, above or below a point at 20, 50 or 80 % of the straight leg.
    """
    out: list[list[Array]] = [[]]
    dxy = b[:2] - a[:2]
    norm = float(np.hypot(*dxy))
    unit = dxy / norm if norm > 1e-9 else np.array([1.0, 0.0])
    high = a if a[2] >= b[2] else b
    if high[2] > layer + 1e-9:
        towards = unit if high is a else -unit
        rate = vp.descent_speed_m_per_s if high is a else vp.climb_speed_m_per_s
        run = (high[2] - layer) / rate * vp.cruise_speed_m_per_s
        steep = [np.array([*(high[:2] + towards * min(run, norm)), layer])] if run < norm else []
        column = [np.array([*high[:2], layer])]
        for via in (steep, column):
            if via:
                out.append(via if high is a else via[::-1])
    side = np.array([-unit[1], unit[0], 0.0])
    for f in (0.5, 0.2, 0.8):
        point = a + f * (b - a)
        for k in DETOURS:
            for sign in (1.0, -1.0):
                out.append([point + sign * k * sep * side])
                z = min(max(point[2] + sign * k * sep, z_lo), z_hi)
                if k == DETOURS[0] and abs(z - point[2]) > 1e-9:
                    out.append([np.array([point[0], point[1], z])])
    return out


def shift_path(path: Array, dt: float) -> Array:
    """``path`` with its times moved by ``dt`` [s]."""
    return path + np.array([dt, 0.0, 0.0, 0.0])


def detours_at(point: Array, a: Array, b: Array, sep: float, z_lo: float, z_hi: float) -> list[list[Array]]:
    """Via points beside, above and below ``point``, where the straight leg from ``a`` to ``b`` meets a conflict."""
    dxy = b[:2] - a[:2]
    norm = float(np.hypot(*dxy))
    side = np.array([-dxy[1], dxy[0], 0.0]) / norm if norm > 1e-9 else np.array([1.0, 0.0, 0.0])
    out = [[point + sign * k * sep * side] for k in DETOURS for sign in (1.0, -1.0)]
    for sign in (1.0, -1.0):
        z = min(max(point[2] + sign * DETOURS[0] * sep, z_lo), z_hi)
        if abs(z - point[2]) > 1e-9:
            out.append([np.array([point[0], point[1], z])])
    return out


__all__ = [
    "DETOURS",
    "approach_gap",
    "climb_out",
    "detours",
    "detours_at",
    "escape_time",
    "leg_path",
    "path_energy_wh",
    "shift_path",
]
