"""The paths of sorties and their check against every committed sortie (a part of the simulation).

A sortie takes off from its pad, transits at the outbound height to a
holding point beside its station and moves in; it leaves away from the
holding side and comes home at the return height. A path is committed only
if it keeps the separation from every committed sortie (exact closest
approach, :func:`~uavjrc.operations.paths.closest_approach`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..core.numeric import Array
from ..flight import VehicleParams
from .paths import PathBuilder, closest_approach, cut_at, leg_energy_wh
from .sorties import AirframeState, LaunchPad, Sortie

#: Eight horizontal directions for a sortie's holding point and its exit from the station.
DIRECTIONS = np.array([[np.cos(a), np.sin(a)] for a in np.linspace(0, 2 * np.pi, 8, endpoint=False)])
#: Two paths exactly the separation apart are separated (the FBS may hover d_h = separation above a UAV) [m].
SEPARATION_TOL_M = 1e-6


class SortieRoutes:
    """Path shapes of sorties and the separation check, over the simulation's state.

    Uses ``kinds`` (role -> VehicleParams), ``sep`` [m], ``pads``, ``sorties``
    (committed) and ``airframes`` (name -> AirframeState), which
    :class:`~uavjrc.operations.simulate.Simulation` sets.
    """

    kinds: dict[str, VehicleParams]
    sep: float
    pads: list[LaunchPad]
    sorties: list[Sortie]
    airframes: dict[str, AirframeState]

    def _move_in_s(self, key: str) -> float:
        return 2 * self.sep / self.kinds["fbs" if key == "fbs" else "uav"].cruise_speed_m_per_s

    def _pad_of(self, role: str, index: int) -> LaunchPad:
        return self.pads[index % len(self.pads)]

    def _layers(self, role: str) -> tuple[float, float]:
        """Outbound and return transit heights [m]: takeoff height, and 1.5 separations above it."""
        a = self.kinds[role]
        return a.takeoff_height_m, a.takeoff_height_m + 1.5 * self.sep

    def _outbound(self, role: str, pad: LaunchPad, t0: float, station: Array, direction: int) -> PathBuilder:
        """Takeoff at ``t0``, transit at the outbound height, climb to the holding point beside ``station``."""
        a = self.kinds[role]
        out, _ = self._layers(role)
        hold = station[:2] + 2 * self.sep * DIRECTIONS[direction]
        b = PathBuilder((t0, pad.xy[0], pad.xy[1], 0.0), a).vertical(a.takeoff_height_m).vertical(out)
        return b.horizontal(*hold).vertical(float(station[2]))

    def _departure(self, role: str, pad: LaunchPad, station: Array, t: float, direction: int) -> PathBuilder:
        """Leave ``station`` at ``t`` away from the holding side, return at the return height, land."""
        a = self.kinds[role]
        _, back = self._layers(role)
        exit_xy = station[:2] - 2 * self.sep * DIRECTIONS[direction]
        b = PathBuilder((t, *station), a).horizontal(*exit_xy).vertical(back)
        return b.horizontal(*pad.xy).vertical(0.0)

    def _departure_wh(self, role: str, pad: LaunchPad, station: Array) -> float:
        """The most any exit direction's return costs [Wh]."""
        return max(
            float(leg_energy_wh(self._departure(role, pad, station, 0.0, d).array(), self.kinds[role]).sum())
            for d in range(len(DIRECTIONS))
        )

    def _clear(self, path: Array, exclude: Sequence[Sortie], extra: Sequence[Array] = ()) -> bool:
        """Whether ``path`` keeps the separation from every committed sortie but ``exclude`` (and ``extra`` paths)."""
        t0, t1 = path[0, 0], path[-1, 0]
        others = [
            s.waypoints
            for s in self.sorties
            if s.waypoints[0, 0] < t1 and s.waypoints[-1, 0] > t0 and not any(s is x for x in exclude)
        ]
        return closest_approach(path, [*others, *extra])[0] >= self.sep - SEPARATION_TOL_M

    def _clear_or_reroute(self, path: Array, exclude: Sequence[Sortie]) -> list[tuple[Sortie, Array]] | None:
        """Whether ``path`` is clear, possibly once one sortie's way home takes another side.

        A sortie's way home is planned when it is sent, long before it is
        flown; when that is all that blocks a new path, the other exits are
        tried for it. Returns the changes to make (empty: clear as it is),
        or None.
        """
        if self._clear(path, exclude):
            return []
        t0, t1 = path[0, 0], path[-1, 0]
        others = [
            s
            for s in self.sorties
            if s.waypoints[0, 0] < t1 and s.waypoints[-1, 0] > t0 and not any(s is x for x in exclude)
        ]
        _, k, when = closest_approach(path, [o.waypoints for o in others])
        blocker = others[k]
        if blocker.lost or when < blocker.leave_station_s:
            return None
        for direction in range(len(DIRECTIONS)):
            way = self._departure_path(blocker, blocker.leave_station_s, direction)
            if way is None:
                continue
            if self._clear(path, [*exclude, blocker], extra=[way]) and self._clear(way, [blocker], extra=[path]):
                return [(blocker, way)]
        return None

    def _departure_path(self, s: Sortie, t: float, direction: int) -> Array | None:
        """``s``'s path leaving its station at ``t`` towards the side opposite ``direction`` (None: too late)."""
        t = max(t, s.on_station_s)
        if t > s.leave_station_s:
            return None
        pad = LaunchPad(s.launch, s.pad, s.pad_xy)
        path = np.vstack([cut_at(s.waypoints, t), self._departure(s.role, pad, s.station, t, direction).array()[1:]])
        frame = self.airframes[s.vehicle]
        later = [x.takeoff_s for x in frame.sorties if x.takeoff_s > s.takeoff_s]
        if later and path[-1, 0] > min(later) - self.kinds[s.role].turnaround_s:
            return None
        return path

    def _set_departure(self, s: Sortie, path: Array, t: float) -> None:
        s.waypoints, s.leave_station_s = path, max(t, s.on_station_s)
        self._account(s)
        frame = self.airframes[s.vehicle]
        frame.ready_s = max(x.landed_s for x in frame.sorties) + self.kinds[s.role].turnaround_s

    def _account(self, s: Sortie) -> None:
        a = self.kinds[s.role]
        s.energy_wh = float(leg_energy_wh(s.waypoints, a, (s.on_station_s, s.leave_station_s)).sum())
        s.reserve_wh = a.battery_wh - s.energy_wh


__all__ = ["DIRECTIONS", "SEPARATION_TOL_M", "SortieRoutes"]
