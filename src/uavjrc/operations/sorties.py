"""What an operation's simulation keeps: sorties, airframes, re-plans and launch pads."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.numeric import Array


@dataclass(eq=False)  # a sortie is itself: compared by identity
class Sortie:
    """One flight of one airframe (the missions' vehicle entry plus ``vehicle``, ``gamma``, ``lost``)."""

    vehicle: str
    role: str
    target_name: str | None
    station: Array
    gamma: float | None
    launch: str
    pad: int
    pad_xy: Array
    waypoints: Array
    on_station_s: float
    leave_station_s: float
    hold_dir: int
    lost: bool = False
    relieves: Sortie | None = None
    gamma_changes: list[tuple[float, float]] = field(default_factory=list)
    repositions: list[tuple[float, ...]] = field(default_factory=list)
    energy_wh: float = 0.0
    reserve_wh: float = 0.0

    @property
    def takeoff_s(self) -> float:
        return float(self.waypoints[0, 0])

    @property
    def landed_s(self) -> float:
        return float(self.waypoints[-1, 0])


@dataclass(eq=False)
class AirframeState:
    name: str
    role: str
    ready_s: float = 0.0
    lost: bool = False
    sorties: list[Sortie] = field(default_factory=list)

    def flying_at(self, t: float) -> Sortie | None:
        """The sortie in the air at ``t`` [s], if any."""
        return next((s for s in self.sorties if s.takeoff_s <= t < s.landed_s), None)


@dataclass
class Replan:
    t_s: float
    trigger: str
    elapsed_s: float
    status: str = ""
    changed: int = 0


@dataclass
class LaunchPad:
    """A pad of a launch site in the local frame [m]."""

    site: str
    index: int
    xy: Array


def launch_pads(sites: Sequence[Any], spacing_m: float) -> list[LaunchPad]:
    """Every pad of the launch sites (the missions' row of pads ``spacing_m`` apart)."""
    return [
        LaunchPad(str(site.name), k, np.asarray(xy, dtype=float))
        for site in sites
        for k, xy in enumerate(site.pad_positions(spacing_m))
    ]


__all__ = ["AirframeState", "LaunchPad", "Replan", "Sortie", "launch_pads"]
