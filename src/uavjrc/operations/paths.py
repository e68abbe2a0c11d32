"""Sortie paths: piecewise-constant-velocity 4-D paths, their energy, and their closest approach.

A path is an array (K, 4) of waypoints ``[t_s, x_m, y_m, z_m]`` flown at
constant velocity between consecutive points (the missions' convention):
z is the height above the launch site's ground. Every leg built here is
purely vertical or purely horizontal, so its speed is within the vehicle's
limits by construction.
"""

from __future__ import annotations

import numpy as np

from ..core.numeric import Array
from ..flight import VehicleParams, check_separation


def leg_energy_wh(waypoints: Array, airframe: VehicleParams, on_station: tuple[float, float] | None = None) -> Array:
    """Energy of each leg of ``waypoints`` (K, 4) [Wh]: level power at its horizontal speed, plus climb.

    Within ``on_station`` (start, end) [s] the payload draws too (the
    station is a hover leg, so it lies between two waypoints).
    """
    dt = np.diff(waypoints[:, 0])
    step = np.diff(waypoints[:, 1:], axis=0)
    safe = np.where(dt > 0, dt, 1.0)
    horizontal = np.linalg.norm(step[:, :2], axis=1) / safe
    power = airframe.flight_power_w(horizontal, step[:, 2] / safe)
    if on_station is not None:
        lo = np.clip(waypoints[:-1, 0], on_station[0], on_station[1])
        hi = np.clip(waypoints[1:, 0], on_station[0], on_station[1])
        power = power + airframe.payload_power_w * (hi - lo) / safe
    return np.where(dt > 0, power * dt, 0.0) / 3600.0


class PathBuilder:
    """Appends vertical, horizontal and hover legs to a path starting at ``start`` (t, x, y, z)."""

    def __init__(self, start: tuple[float, float, float, float], airframe: VehicleParams):
        self.points = [np.asarray(start, dtype=float)]
        self.airframe = airframe

    @property
    def last(self) -> Array:
        return self.points[-1]

    def vertical(self, z: float) -> PathBuilder:
        """Climb or descend to height ``z`` [m] at the vertical speed limit."""
        t, x, y, z0 = self.last
        if z != z0:
            speed = self.airframe.climb_speed_m_per_s if z > z0 else self.airframe.descent_speed_m_per_s
            self.points.append(np.array([t + abs(z - z0) / speed, x, y, z]))
        return self

    def horizontal(self, x: float, y: float) -> PathBuilder:
        """Fly level to (x, y) [m] at the cruise speed."""
        t, x0, y0, z = self.last
        d = float(np.hypot(x - x0, y - y0))
        if d > 0:
            self.points.append(np.array([t + d / self.airframe.cruise_speed_m_per_s, x, y, z]))
        return self

    def hover_until(self, t: float) -> PathBuilder:
        """Hold the position until time ``t`` [s] (nothing if already later)."""
        if t > self.last[0]:
            self.points.append(np.array([t, *self.last[1:]]))
        return self

    def array(self) -> Array:
        return np.array(self.points)


def position_at(waypoints: Array, t: Array | float) -> Array:
    """Positions (..., 3) [m] on ``waypoints`` at times ``t`` [s] (clamped to the path's ends)."""
    times = np.atleast_1d(np.asarray(t, dtype=float))
    out = np.stack([np.interp(times, waypoints[:, 0], waypoints[:, k]) for k in (1, 2, 3)], axis=-1)
    return out if np.ndim(t) else out[0]


def cut_at(waypoints: Array, t: float) -> Array:
    """The part of ``waypoints`` up to time ``t`` [s] (the last point interpolated at ``t``)."""
    keep = waypoints[waypoints[:, 0] < t]
    return np.vstack([keep, [[t, *position_at(waypoints, t)]]])


def closest_approach(path: Array, others: list[Array]) -> tuple[float, int, float]:
    """Least 3-D distance between ``path`` and any of ``others`` while both are airborne.

    The missions' exact continuous check (:func:`uavjrc.flight.check_separation`)
    on the pairs (path, other) only.

    Returns
    -------
    distance : float
        The least distance [m] (inf when no other path overlaps in time).
    index : int
        Which of ``others`` comes closest (-1 when none overlaps).
    t_s : float
        When [s].
    """
    if not others:
        return np.inf, -1, np.nan
    pairs = np.column_stack([np.zeros(len(others), dtype=int), np.arange(1, len(others) + 1)])
    report = check_separation([path, *others], 0.0, pairs)
    if report.pair is None:
        return np.inf, -1, np.nan
    return report.min_distance_m, report.pair[1] - 1, float(report.time_s)


__all__ = ["PathBuilder", "closest_approach", "cut_at", "leg_energy_wh", "position_at"]
