"""The discrete-event simulation of an operation: re-plans, sorties, relief, faults.

Events are taken in time order: the file's events (a victim found or
rescued: re-plan the stations; a vehicle fault: the vehicle is lost, its
station served again) and the simulation's own relief events (a vehicle's
energy runs down: the next airframe takes over). Each station is served by
a chain of sorties; every sortie is committed only after the exact
closest-approach check against every sortie already committed, so the whole
operation is deconflicted at every step. docs/operations.md describes the
rules; :mod:`uavjrc.operations.served` decides what a sample counts as served.
"""

from __future__ import annotations

import heapq
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.evaluation import Deployment
from ..core.numeric import Array
from ..core.system import System
from ..flight import VehicleParams
from ..scenario.result import SolveResult
from ..scenario.scenario import Scenario
from .events import Event
from .paths import PathBuilder, closest_approach, cut_at, leg_energy_wh

#: Eight horizontal directions for a sortie's holding point and its exit from the station.
DIRECTIONS = np.array([[np.cos(a), np.sin(a)] for a in np.linspace(0, 2 * np.pi, 8, endpoint=False)])
#: Time shifts tried, in order, when a planned path comes too close to another [s].
SHIFTS_S = (0.0, -10.0, -20.0, -40.0, -60.0, 5.0, 10.0, 15.0, 20.0, 30.0, 40.0, 60.0, 90.0, 120.0, 180.0, 240.0, 300.0)
#: A station no sortie could be planned for is tried again this much later [s].
RETRY_S = 30.0
#: Relief is planned this long before the handover [s] (more than any transit here).
RELIEF_LEAD_S = 300.0
#: Slack between a relief's arrival at its holding point and the handover [s].
HOLD_SLACK_S = 20.0
#: Two paths exactly the separation apart are separated (the FBS may hover d_h = separation above a UAV) [m].
SEPARATION_TOL_M = 1e-6
#: Stations closer than this are the same station: the sortie on it stays [m].
SAME_STATION_M = 1e-6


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


class Simulation:
    """One operation over ``duration_s`` [s]: see the module notes.

    Parameters
    ----------
    scenario : Scenario
        The area, parameters and the victims known at t = 0.
    events : sequence of Event
        Checked events (:func:`~uavjrc.operations.events.check_events`).
    duration_s : float
        Length of the operation [s].
    airframe, fbs_airframe : VehicleParams
        The UAV and FBS vehicle types.
    fleet : int or None
        UAV airframes available (``None``: as many as needed).
    planner : callable
        ``planner(scenario, warm_start) -> (SolveResult, elapsed_s)``, the re-planning solver.
    pads : list of LaunchPad
    """

    def __init__(
        self,
        scenario: Scenario,
        events: Sequence[Event],
        duration_s: float,
        airframe: VehicleParams,
        fbs_airframe: VehicleParams,
        fleet: int | None,
        planner: Callable[[Scenario, SolveResult | None], tuple[SolveResult, float]],
        pads: list[LaunchPad],
    ):
        self.scenario, self.events, self.duration_s = scenario, list(events), float(duration_s)
        self.kinds = {"uav": airframe, "fbs": fbs_airframe}
        self.fleet, self.planner, self.pads = fleet, planner, pads
        self.sep = max(airframe.separation_m, fbs_airframe.separation_m)
        self.airframes: dict[str, AirframeState] = {}
        if fleet is not None:
            for k in range(fleet):
                self._new_airframe("uav", k)
        self.sorties: list[Sortie] = []
        self.active: dict[str, Sortie] = {}  # station key (victim name or "fbs") -> the sortie serving it next
        self.victims: dict[str, Array] = {}
        self.replans: list[Replan] = []
        self.plans: list[list[Array]] = []
        self.wanted: dict[
            str, tuple[Array, float | None]
        ] = {}  # the stations flown now, by key  # the UAV stations of every re-plan (the fleet bound)
        self.result: SolveResult | None = None
        self.waited_s = 0.0  # total time sorties waited for a UAV airframe (fleet sizing)
        self.faults: list[tuple[float, str, list[str]]] = []
        self.unplanned: list[tuple[float, str, str]] = []  # sorties no candidate path could fly: (t, station, why)
        self._queue: list[tuple[float, int, int, str, Any]] = []
        self._seq = 0

    # --- the event loop ------------------------------------------------------------------
    def run(self) -> Simulation:
        names = self.scenario.target_names or tuple(f"target-{k}" for k in range(self.scenario.n_targets))
        for name, xy in zip(names, self.scenario.targets, strict=True):
            self.victims[name] = np.asarray(xy, dtype=float)
        self._replan(0.0, "start")
        for e in self.events:
            self._push(e.time_s, 0, "event", e)
        while self._queue:
            t, _, _, kind, payload = heapq.heappop(self._queue)
            if t > self.duration_s:
                break
            if kind == "event":
                self._on_event(t, payload)
            elif kind == "relief":
                self._on_relief(t, payload)
            elif kind == "retry":
                self._on_retry(t, payload)
        self._close(self.duration_s)
        return self

    def _push(self, t: float, priority: int, kind: str, payload: Any) -> None:
        self._seq += 1
        heapq.heappush(self._queue, (t, priority, self._seq, kind, payload))

    def _on_event(self, t: float, e: Event) -> None:
        if e.kind == "victim":
            self.victims[e.name] = np.asarray(e.xy, dtype=float)
            self._replan(t, f"victim:{e.name}")
        elif e.kind == "rescued":
            self.victims.pop(e.name, None)
            gone = self.active.pop(e.name, None)
            if gone is not None:
                self._leave(gone, t)
            self._replan(t, f"rescued:{e.name}")
        else:
            self._fault(t, e.name)

    # --- re-planning ---------------------------------------------------------------------
    def _replan(self, t: float, trigger: str) -> None:
        if not self.victims:
            for key in list(self.active):
                self._leave(self.active.pop(key), t)
            self.result = None
            self.wanted = {}
            self.replans.append(Replan(t, trigger, 0.0, "no victims"))
            return
        names = tuple(self.victims)
        sc = Scenario(
            np.array([self.victims[n] for n in names]),
            params=self.scenario.params,
            channel=self.scenario.channel,
            geo=self.scenario.geo,
            target_names=names,
            vehicle=self.scenario.vehicle,
            fbs_vehicle=self.scenario.fbs_vehicle,
            launch=self.scenario.launch,
        )
        result, elapsed = self.planner(sc, self.result)
        self.result = result
        self.plans.append(list(result.uavs))
        uavs, gamma, fbs = self._steady(sc, result)
        wanted: dict[str, tuple[Array, float | None]] = {n: (uavs[k], float(gamma[k])) for k, n in enumerate(names)}
        wanted["fbs"] = (fbs, None)
        self.wanted = wanted
        switch = None
        changed = []
        for key, (station, _) in wanted.items():
            s = self.active.get(key)
            if s is not None and np.linalg.norm(s.station - station) <= SAME_STATION_M:
                continue
            changed.append(key)
        self.replans.append(Replan(t, trigger, elapsed, result.status, len(changed)))
        if not changed:
            self._retune(t, wanted)
            return
        for key in changed:
            self._cancel_relief(t, key)
        switch = self._switch_time(t, [k for k in changed if k not in self.active], wanted)
        moved = [k for k in changed if k in self.active and self._reposition(self.active[k], switch, wanted[k][0])]
        fresh = [k for k in changed if k not in moved]
        outgoing = {key: self.active.pop(key) for key in fresh if key in self.active}
        # Nothing served yet: every sortie goes on station as soon as it can (the FBS first, as
        # nothing is served without it); otherwise the new plan takes over at one instant.
        asap = not self.active and not outgoing
        for key in sorted(fresh, key=lambda k: k != "fbs"):
            station, gamma = wanted[key]
            on_s = t if asap else switch + self._move_in_s(key)
            sortie = self._dispatch(t, key, station, gamma, on_s, outgoing.get(key))
            if sortie is not None:
                self.active[key] = sortie
        for key, old in outgoing.items():
            if key not in self.active:  # no new sortie: the old one stays until it must leave
                self.active[key] = old
        self._retune(switch + self._move_in_s("fbs"), wanted)

    def _cancel_relief(self, t: float, key: str) -> None:
        """A relief for ``key`` that has not taken off by ``t`` is called off; the one on station stays active."""
        s = self.active.get(key)
        if s is None or s.relieves is None or s.takeoff_s <= t:
            return
        self.sorties.remove(s)
        frame = self.airframes[s.vehicle]
        frame.sorties.remove(s)
        frame.ready_s = max((x.landed_s for x in frame.sorties), default=-np.inf) + self.kinds[s.role].turnaround_s
        frame.ready_s = max(frame.ready_s, 0.0)
        self.active[key] = s.relieves
        self._push(max(t, s.relieves.leave_station_s - RELIEF_LEAD_S), 1, "relief", s.relieves)

    def _reposition(self, s: Sortie, t: float, station: Array) -> bool:
        """Move ``s``, on station at ``t``, straight to ``station`` (within its speed limits); False if it cannot.

        The move is flown at the speed limits (horizontal and vertical
        together); the sortie then stays until its energy allows, never
        later than planned, and its way home is checked again.
        """
        if s.lost or not (s.on_station_s <= t and t + 60.0 < s.leave_station_s):
            return False
        a = self.kinds[s.role]
        here = s.station
        step = station - here
        vertical = a.climb_speed_m_per_s if step[2] > 0 else a.descent_speed_m_per_s
        duration = max(float(np.hypot(*step[:2])) / a.cruise_speed_m_per_s, abs(float(step[2])) / vertical, 1e-3)
        head = np.vstack([cut_at(s.waypoints, t), [[t + duration, *station]]])
        pad = LaunchPad(s.launch, s.pad, s.pad_xy)
        spent = float(leg_energy_wh(head, a, (s.on_station_s, t + duration)).sum())
        stay = (a.usable_wh - spent - self._departure_wh(s.role, pad, station)) * 3600 / a.station_power_w
        leave = min(s.leave_station_s, t + duration + stay)
        if leave <= t + duration:
            return False
        frame = self.airframes[s.vehicle]
        later = [x.takeoff_s for x in frame.sorties if x.takeoff_s > s.takeoff_s]
        deadline = min(later) - a.turnaround_s if later else np.inf
        for direction in dict.fromkeys([s.hold_dir, *range(len(DIRECTIONS))]):
            back = self._departure(s.role, pad, station, leave, direction).array()
            path = np.vstack([head, back])
            if path[-1, 0] <= deadline and self._clear(path, exclude=(s,)):
                s.waypoints, s.station, s.leave_station_s, s.hold_dir = (
                    path,
                    np.asarray(station, float),
                    leave,
                    direction,
                )
                s.repositions.append((t, t + duration, *[float(v) for v in station]))
                self._account(s)
                frame.ready_s = max(x.landed_s for x in frame.sorties) + a.turnaround_s
                return True
        return False

    def _steady(self, sc: Scenario, result: SolveResult) -> tuple[Array, Array, Array]:
        """The stations to fly: the new plan, or one that moves fewer vehicles and is feasible too.

        Tried in order, the first feasible (every constraint, as the System
        audits a plan) wins: the current stations and FBS with the new plan's
        power splits, then with the current splits, then the current UAV
        stations with the new FBS, then the new plan itself. New victims
        take the new plan's stations in each.
        """
        uavs, gamma = result.uavs.copy(), result.gamma.copy()
        held = np.zeros(len(uavs), dtype=bool)
        now_gamma = gamma.copy()
        for k, name in enumerate(sc.target_names):
            s = self.active.get(name)
            if s is not None and not s.lost:
                uavs[k], now_gamma[k], held[k] = s.station, self._gamma_at(s, np.inf), True
        fbs_now = self.active["fbs"].station if "fbs" in self.active else result.fbs
        system = System(sc.params, sc.channel)
        for g, f in ((gamma, fbs_now), (now_gamma, fbs_now), (gamma, result.fbs)):
            if not held.any():
                break
            dep = Deployment.build(sc.targets, uavs, g, f, sc.params, sc.weights, sc.rcs)
            if system.evaluate(dep).feasible:
                return uavs, g, f
        return result.uavs, result.gamma, result.fbs

    def _retune(self, t: float, wanted: dict[str, tuple[Array, float | None]]) -> None:
        """UAVs kept on their stations take the new plan's power split at ``t`` (a radio setting, no new sortie)."""
        for sortie in self.sorties:
            if sortie.role != "uav" or sortie.lost or sortie.leave_station_s <= t or sortie.target_name not in wanted:
                continue
            station, gamma = wanted[sortie.target_name]
            same = np.linalg.norm(sortie.station - station) <= SAME_STATION_M
            if same and gamma is not None and gamma != self._gamma_at(sortie, t):
                sortie.gamma_changes.append((t, gamma))

    @staticmethod
    def _gamma_at(sortie: Sortie, t: float) -> float | None:
        gamma = sortie.gamma
        for when, value in sortie.gamma_changes:
            if when <= t:
                gamma = value
        return gamma

    def _switch_time(self, t: float, keys: Sequence[str], wanted: dict) -> float:
        """When the new plan takes over: once every new sortie can be at its holding point [s]."""
        latest = t
        for key in keys:
            role = "fbs" if key == "fbs" else "uav"
            outbound = self._outbound(role, self.pads[0], t, wanted[key][0], 0).array()
            latest = max(latest, outbound[-1, 0] + HOLD_SLACK_S)
        return latest

    def _move_in_s(self, key: str) -> float:
        return 2 * self.sep / self.kinds["fbs" if key == "fbs" else "uav"].cruise_speed_m_per_s

    # --- sorties -------------------------------------------------------------------------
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

    def _next_airframe(self, role: str, need: float) -> tuple[AirframeState | None, float]:
        """The airframe to fly from ``need`` [s] and when it can take off.

        An open pool (the FBS, or UAVs without ``--fleet N``) reuses the
        airframe ready first if it is ready by ``need`` and adds a new one
        otherwise; a fixed fleet takes the one ready first, however late.
        """
        pool = [a for a in self.airframes.values() if a.role == role and not a.lost]
        pool.sort(key=lambda a: (a.ready_s, int(a.name.split("-")[1])))
        open_fleet = role == "fbs" or self.fleet is None
        if pool and (pool[0].ready_s <= need or not open_fleet):
            return pool[0], max(need, pool[0].ready_s)
        if open_fleet:
            used = {int(a.name.split("-")[1]) for a in self.airframes.values() if a.role == role}
            return self._new_airframe(role, min(set(range(len(used) + 1)) - used)), need
        return None, np.inf

    def _new_airframe(self, role: str, k: int) -> AirframeState:
        a = AirframeState(f"{role}-{k}", role)
        self.airframes[a.name] = a
        return a

    def _dispatch(
        self, t: float, key: str, station: Array, gamma: float | None, on_s: float, partner: Sortie | None = None
    ) -> Sortie | None:
        """Fly a new sortie from ``t`` to ``station``, on station at ``on_s`` or as soon after as it can.

        It waits at a holding point two separations beside the station and
        moves in during the last ``2 separation / cruise speed``; takeoff
        times and holding sides are tried in turn (:data:`SHIFTS_S`,
        :data:`DIRECTIONS`) until the whole path, its way home included,
        keeps clear of every committed sortie.
        """
        role = "fbs" if key == "fbs" else "uav"
        a = self.kinds[role]
        move_in = self._move_in_s(key)
        transit = self._outbound(role, self.pads[0], 0.0, station, 0).array()[-1, 0]
        wanted_t0 = max(t, on_s - move_in - HOLD_SLACK_S - transit)
        frame, ready = self._next_airframe(role, wanted_t0)
        if frame is None or not np.isfinite(ready):
            self.unplanned.append((t, key, "no airframe left"))
            self._push(t + RETRY_S, 2, "retry", key)
            return None
        self.waited_s += max(0.0, ready - wanted_t0)
        pad = self._pad_of(role, int(frame.name.split("-")[1]))
        for shift in SHIFTS_S:
            for direction in range(len(DIRECTIONS)):
                b = self._outbound(role, pad, 0.0, station, direction)
                t0 = max(ready, on_s - move_in - HOLD_SLACK_S - b.last[0]) + shift
                if t0 < ready:
                    continue
                b = self._outbound(role, pad, t0, station, direction)
                b.hover_until(max(on_s - move_in, b.last[0])).horizontal(*station[:2])
                before = b.array()
                arrive = float(before[-1, 0])
                spent = float(leg_energy_wh(before, a).sum())
                stay = (a.usable_wh - spent - self._departure_wh(role, pad, station)) * 3600 / a.station_power_w
                if stay <= 0:
                    continue
                leave = arrive + stay
                back = self._departure(role, pad, station, leave, direction).array()
                path = np.vstack([before, back])
                handover = None
                if partner is not None and not partner.lost and partner.leave_station_s > arrive - move_in:
                    handover = self._departure_path(partner, max(t, arrive - move_in), direction)
                exclude = () if handover is None else (partner,)
                reroute = self._clear_or_reroute(path, exclude)
                if reroute is None:
                    continue
                if handover is not None and not self._clear(handover, exclude=exclude, extra=[path]):
                    continue
                for other, way in reroute:
                    self._set_departure(other, way, other.leave_station_s)
                if handover is not None:
                    self._set_departure(partner, handover, max(t, arrive - move_in))
                return self._commit(frame, role, key, station, gamma, pad, path, arrive, leave, direction)
        self.unplanned.append((t, key, "no clear path"))
        self._push(t + RETRY_S, 2, "retry", key)
        return None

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

    def _commit(self, frame, role, key, station, gamma, pad, path, arrive, leave, direction) -> Sortie:
        s = Sortie(
            frame.name,
            role,
            None if role == "fbs" else key,
            np.asarray(station, dtype=float),
            gamma,
            pad.site,
            pad.index,
            pad.xy,
            path,
            arrive,
            leave,
            direction,
        )
        self._account(s)
        self.sorties.append(s)
        frame.sorties.append(s)
        frame.ready_s = s.landed_s + self.kinds[role].turnaround_s
        if leave < self.duration_s:
            self._push(max(arrive, leave - RELIEF_LEAD_S), 1, "relief", s)
        return s

    def _account(self, s: Sortie) -> None:
        a = self.kinds[s.role]
        s.energy_wh = float(leg_energy_wh(s.waypoints, a, (s.on_station_s, s.leave_station_s)).sum())
        s.reserve_wh = a.battery_wh - s.energy_wh

    def _clear(self, path: Array, exclude: Sequence[Sortie], extra: Sequence[Array] = ()) -> bool:
        """Whether ``path`` keeps the separation from every committed sortie but ``exclude`` (and ``extra`` paths)."""
        t0, t1 = path[0, 0], path[-1, 0]
        others = [
            s.waypoints
            for s in self.sorties
            if s.waypoints[0, 0] < t1 and s.waypoints[-1, 0] > t0 and not any(s is x for x in exclude)
        ]
        return closest_approach(path, [*others, *extra])[0] >= self.sep - SEPARATION_TOL_M

    def _leave(self, s: Sortie, t: float, prefer: int | None = None) -> None:
        """Sortie ``s`` leaves its station at ``t`` (or a little later if its way home is not clear yet).

        The way home starts on the side opposite ``prefer`` (the next
        sortie's holding side) where that is clear. Leaving never comes
        later than planned, and never so late that the airframe misses the
        turnaround before its next sortie.
        """
        if s.lost or t >= s.leave_station_s:
            return
        t = max(t, s.on_station_s)
        a = self.kinds[s.role]
        pad = LaunchPad(s.launch, s.pad, s.pad_xy)
        frame = self.airframes[s.vehicle]
        later = [x.takeoff_s for x in frame.sorties if x.takeoff_s > s.takeoff_s]
        deadline = min(later) - a.turnaround_s if later else np.inf
        order = [d for d in ([prefer] if prefer is not None else []) + [s.hold_dir, *range(len(DIRECTIONS))]]
        for shift in (0.0, 5.0, 10.0, 20.0, 40.0, 60.0):
            when = t + shift
            if when >= s.leave_station_s:
                break
            head = cut_at(s.waypoints, when)
            for direction in dict.fromkeys(order):
                path = np.vstack([head, self._departure(s.role, pad, s.station, when, direction).array()[1:]])
                if path[-1, 0] <= deadline and self._clear(path, exclude=(s,)):
                    s.waypoints, s.leave_station_s = path, t
                    self._account(s)
                    frame.ready_s = max(x.landed_s for x in frame.sorties) + a.turnaround_s
                    return
        # No earlier way home is clear: it keeps its planned path and stops transmitting at t.
        s.leave_station_s = t
        self._account(s)

    # --- relief and faults ---------------------------------------------------------------
    def _on_relief(self, t: float, s: Sortie) -> None:
        key = s.target_name if s.role == "uav" else "fbs"
        if self.active.get(key) is not s or s.lost:
            return
        handover = s.leave_station_s
        relief = self._dispatch(t, key, s.station, self._gamma_at(s, handover), handover + self._move_in_s(key), s)
        if relief is None:
            return
        self.active[key] = relief
        relief.relieves = s

    def _on_retry(self, t: float, key: str) -> None:
        """Try again to serve a station whose sortie could not be planned (if it still needs one)."""
        if key not in self.wanted:
            return
        current = self.active.get(key)
        if current is not None and not current.lost and current.leave_station_s > t + RELIEF_LEAD_S:
            return
        if current is not None and not current.lost and current.leave_station_s > t:
            self._on_relief(t, current)
            return
        station, gamma = self.wanted[key]
        again = self._dispatch(t, key, station, gamma, t)
        if again is not None:
            self.active[key] = again

    def _fault(self, t: float, name: str) -> None:
        frame = self.airframes.get(name)
        if frame is None:
            frame = self._new_airframe(name.split("-")[0], int(name.split("-")[1]))
        frame.lost = True
        s = frame.flying_at(t)
        hit: list[str] = []
        if s is not None:
            serving = s.on_station_s <= t < s.leave_station_s
            s.waypoints = cut_at(s.waypoints, t)
            s.lost = True
            s.on_station_s, s.leave_station_s = min(s.on_station_s, t), min(s.leave_station_s, t)
            self._account(s)
            key = s.target_name if s.role == "uav" else "fbs"
            current = self.active.get(key)
            relieved = serving and current is not None and current.relieves is s
            if current is s or relieved:
                hit = [key]
                start = time.perf_counter()
                if relieved:  # a relief not yet in the air is called off; one in the air carries on
                    self._cancel_relief(t, key)
                if self.active.get(key) is s:  # the station as now planned (a re-plan may be taking over)
                    station, gamma = self.wanted.get(key, (s.station, self._gamma_at(s, t)))
                    again = self._dispatch(t, key, station, gamma, t)
                    if again is not None:
                        self.active[key] = again
                self.replans.append(Replan(t, f"vehicle_fault:{name}", time.perf_counter() - start, "re-served", 1))
        if not hit:
            self.replans.append(Replan(t, f"vehicle_fault:{name}", 0.0, "no station lost", 0))
        self.faults.append((t, name, hit))

    def _close(self, t: float) -> None:
        for key in list(self.active):
            self._leave(self.active.pop(key), t)


__all__ = ["DIRECTIONS", "LaunchPad", "Replan", "Simulation", "Sortie", "launch_pads"]
