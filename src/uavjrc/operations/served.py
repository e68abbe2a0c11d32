"""Which victims are served at an instant: the paper's equations for what is then on station.

A victim is served at t when a UAV is on station for it (on_station_s <= t <
leave_station_s of a sortie not lost by then; its position is where its
waypoints put it at t, so a sortie moving to a re-planned station is
judged where it is), an FBS is on station, and --
with every UAV then on station transmitting (their interference counts) --
C1 holds for the victim (distance within the radar range of eq. 4) and C2
for that UAV (rate of eq. 7 at least R_min) at some FBS on station. The
checks are the System's (:class:`uavjrc.core.system.System`), tolerances included.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..core.numeric import Array
from ..core.system import System
from .paths import position_at


def gamma_at(sortie: Any, t: float) -> float:
    """The power split of a UAV sortie at ``t`` [s] (its ``gamma``, then each change in turn)."""
    gamma = sortie.gamma
    for when, value in sortie.gamma_changes:
        if when <= t:
            gamma = value
    return float(gamma)


def on_station(sortie: Any, t: float) -> bool:
    return sortie.on_station_s <= t < sortie.leave_station_s


def served_at(
    t: float, sorties: Sequence[Any], victims: dict[str, Array], system: System, rcs: float | dict[str, float]
) -> list[str]:
    """Names of the ``victims`` (name -> ground (x, y) [m]) served at ``t`` [s]."""
    uavs = [s for s in sorties if s.role == "uav" and on_station(s, t)]
    fbs = [s for s in sorties if s.role == "fbs" and on_station(s, t)]
    if not uavs or not fbs:
        return []
    positions = np.array([position_at(s.waypoints, t) for s in uavs])
    gamma = np.array([gamma_at(s, t) for s in uavs])
    names = [s.target_name for s in uavs]
    sigma = np.array([rcs[n] if isinstance(rcs, dict) else rcs for n in names])
    ground = np.array([np.append(victims.get(n, (np.nan, np.nan)), 0.0) for n in names])
    c1 = system.in_radar_range(np.linalg.norm(positions - ground, axis=1), system.radar_range(gamma, sigma))
    c2 = np.zeros(len(uavs), dtype=bool)
    for f in fbs:
        c2 |= system.meets_rate(system.rates(positions, gamma, position_at(f.waypoints, t)))
    ok = c1 & c2
    return sorted({n for n, good in zip(names, ok, strict=True) if good and n in victims})


__all__ = ["gamma_at", "on_station", "served_at"]
