"""``operate``: run an operation, sample its service, size its fleet, and report it."""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.errors import InputError
from ..core.system import System
from ..scenario.result import SolveResult
from ..scenario.scenario import Scenario
from ..scenario.sites import PLAN_MARGIN
from .events import VEHICLE_NAME, Event, check_events
from .paths import leg_energy_wh
from .served import served_at
from .simulate import Simulation, Sortie, launch_pads

SCHEMA = "uavjrc.operation/1"


@dataclass
class Operation:
    """An operation simulated: its sorties, samples, re-plans, summary (and the simulation itself)."""

    simulation: Simulation
    samples: list[dict[str, Any]]
    summary: dict[str, Any]
    sample_s: float

    @property
    def sorties(self) -> list[Sortie]:
        return sorted(self.simulation.sorties, key=lambda s: (s.takeoff_s, s.vehicle))

    def to_dict(self) -> dict[str, Any]:
        """The ``uavjrc.operation/1`` document."""
        sim = self.simulation
        return {
            "schema": SCHEMA,
            "duration_s": sim.duration_s,
            "sample_s": self.sample_s,
            "sorties": [sortie_dict(s) for s in self.sorties],
            "samples": self.samples,
            "replans": [
                {"t_s": r.t_s, "trigger": r.trigger, "elapsed_s": r.elapsed_s, "status": r.status, "changed": r.changed}
                for r in sim.replans
            ],
            "victims": {
                name: {"x_m": float(xy[0]), "y_m": float(xy[1]), "known_s": known, "rescued_s": gone}
                for name, (xy, known, gone) in victim_table(sim).items()
            },
            "summary": self.summary,
            "params": sim.scenario.params.model_dump(),
            "vehicle": sim.kinds["uav"].model_dump(),
            "fbs_vehicle": sim.kinds["fbs"].model_dump(),
            "launch": [
                {"name": p.site, "pad": p.index, "x_m": float(p.xy[0]), "y_m": float(p.xy[1])} for p in sim.pads
            ],
        }


def sortie_dict(s: Sortie) -> dict[str, Any]:
    """One sortie as the missions' vehicle entry plus ``vehicle``, ``gamma``, ``lost`` (and ``gamma_changes``)."""
    return {
        "name": s.vehicle if s.role == "fbs" else f"uav-{s.target_name}",
        "vehicle": s.vehicle,
        "role": s.role,
        "target": None,
        "target_name": s.target_name,
        "launch": s.launch,
        "pad": s.pad,
        "station": [float(v) for v in s.station],
        "waypoints": [[float(v) for v in row] for row in s.waypoints],
        "on_station_s": float(s.on_station_s),
        "leave_station_s": float(s.leave_station_s),
        "energy_wh": float(s.energy_wh),
        "reserve_wh": float(s.reserve_wh),
        "gamma": None if s.gamma is None else float(s.gamma),
        "gamma_changes": [[float(t), float(g)] for t, g in s.gamma_changes],
        "repositions": [[float(v) for v in r] for r in s.repositions],
        "lost": bool(s.lost),
    }


def victim_table(sim: Simulation) -> dict[str, tuple[np.ndarray, float, float | None]]:
    """Every victim: ground position [m], when known and when rescued [s] (None: not rescued)."""
    names = sim.scenario.target_names or tuple(f"target-{k}" for k in range(sim.scenario.n_targets))
    table: dict[str, Any] = {n: [np.asarray(xy), 0.0, None] for n, xy in zip(names, sim.scenario.targets, strict=True)}
    for e in sim.events:
        if e.kind == "victim":
            table[e.name] = [np.asarray(e.xy), e.time_s, None]
        elif e.kind == "rescued":
            table[e.name][2] = e.time_s
    return {n: tuple(v) for n, v in table.items()}  # type: ignore[misc]


def sample_service(sim: Simulation, sample_s: float) -> list[dict[str, Any]]:
    """``t_s``, ``known`` and ``served`` every ``sample_s`` [s] from 0 until the end (when every vehicle leaves)."""
    system = System(sim.scenario.params, sim.scenario.channel)
    table = victim_table(sim)
    rcs = float(sim.scenario.params.rcs_m2)
    out = []
    for t in np.arange(0.0, sim.duration_s, sample_s):
        known = {n: xy for n, (xy, t0, t1) in table.items() if t0 <= t and (t1 is None or t < t1)}
        served = served_at(float(t), sim.sorties, known, system, rcs)
        out.append({"t_s": float(t), "known": sorted(known), "served": served})
    return out


def wait_figures(sim: Simulation, samples: list[dict[str, Any]]) -> dict[str, float | None]:
    """Longest and mean wait [s] and recovery after faults, from the samples."""
    table = victim_table(sim)
    times = np.array([s["t_s"] for s in samples])
    served = {n: np.array([n in s["served"] for s in samples]) for n in table}
    first_link, longest = [], 0.0
    for name, (_, t0, t1) in table.items():
        end = sim.duration_s if t1 is None else t1
        ok = served[name] & (times >= t0) & (times < end)
        hits = times[ok]
        first_link.append((hits[0] if len(hits) else end) - t0)
        start = t0  # the start of the current unserved stretch
        for t, good in zip(times, served[name], strict=True):
            if t < t0 or t >= end:
                continue
            if good:
                longest = max(longest, t - start)
                start = math.inf
            elif start == math.inf:
                start = t
        if start != math.inf:
            longest = max(longest, end - start)
    recovery = []
    for t_fault, _, hit in sim.faults:
        victims = [n for n in hit if n != "fbs"] or [n for n in table if any(n in s["known"] for s in samples)]
        after = [t for t, s in zip(times, samples, strict=True) if t >= t_fault and set(victims) & set(s["served"])]
        if hit:
            recovery.append((after[0] if after else sim.duration_s) - t_fault)
    return {
        "max_wait_s": float(longest),
        "mean_wait_s": float(np.mean(first_link)) if first_link else 0.0,
        "max_first_link_s": float(np.max(first_link)) if first_link else 0.0,
        "recovery_s": float(max(recovery)) if recovery else None,
    }


def lower_bound(sim: Simulation) -> float:
    """Fewest UAV airframes any schedule needs in steady state: max over plans of sum(cycle / on-station time).

    A station served without a break needs, on average, one airframe per
    ``cycle / stay``: each airframe flies out, stays at most ``stay`` (its
    usable energy less the transits), flies back and turns around before
    it can serve again. The plan with the most stations fixes the bound.
    """
    a = sim.kinds["uav"]
    pad = sim.pads[0]
    best = 0.0
    for stations in sim.plans:
        need = 0.0
        for station in stations:
            out = sim._outbound("uav", pad, 0.0, station, 0).horizontal(*station[:2]).array()
            back = sim._departure("uav", pad, station, 0.0, 0).array()
            spent = leg_energy_wh(out, a).sum() + sim._departure_wh("uav", pad, station)
            stay = (a.usable_wh - spent) * 3600 / a.station_power_w
            cycle = out[-1, 0] + stay + back[-1, 0] + a.turnaround_s
            need += cycle / stay
        best = max(best, need)
    return best


def make_planner(
    method: str, options: dict[str, Any]
) -> Callable[[Scenario, SolveResult | None], tuple[SolveResult, float]]:
    """A cached re-planner: the same victims after the same earlier plan give the same stations."""
    from ..solvers import solve

    cache: dict[Any, tuple[SolveResult, float]] = {}

    def plan(scenario: Scenario, earlier: SolveResult | None) -> tuple[SolveResult, float]:
        key = (scenario.target_names, scenario.targets.tobytes(), None if earlier is None else earlier.uavs.tobytes())
        if key not in cache:
            start = time.perf_counter()
            result = solve(scenario, method, warm_start=earlier, **options)
            cache[key] = (result, time.perf_counter() - start)
        return cache[key]

    return plan


def operate(
    scenario: Scenario,
    events: Sequence[Event],
    duration_s: float,
    *,
    method: str = "djrc+",
    fleet: int | str | None = None,
    sample_s: float = 10.0,
    vehicle: Any = None,
    fbs_vehicle: Any = None,
    launch: Sequence[Any] | None = None,
    options: dict[str, Any] | None = None,
) -> Operation:
    """Simulate a search-and-rescue operation over ``duration_s`` [s].

    Parameters
    ----------
    scenario : Scenario
        Area, parameters and the victims known at t = 0.
    events : sequence of Event
        Victims found, victims rescued, vehicle faults (checked here).
    duration_s : float
        Length of the operation [s].
    method : str
        Re-planning method (``djrc+``), warm-started from the current stations.
    fleet : int, 'auto' or None
        UAV airframes: a fixed number, the fewest that keep every known
        victim served (``auto``), or as many as needed (``None``).
    sample_s : float
        Sampling period of the service [s].
    vehicle, fbs_vehicle : VehicleParams, optional
        Vehicle types; the scenario's (``[vehicle]``, ``[fbs_vehicle]``) by default.
    launch : sequence of LaunchSite, optional
        Launch sites; the scenario's (``[[launch]]``) by default.
    options : dict, optional
        The method's options.

    Returns
    -------
    Operation
    """
    if not (duration_s > 0 and math.isfinite(duration_s)):
        raise InputError(f"must be a positive number of seconds, got {duration_s!r}", "--duration-s")
    if not (sample_s > 0 and math.isfinite(sample_s)):
        raise InputError(f"must be a positive number of seconds, got {sample_s!r}", "--sample-s")
    fixed = fleet if isinstance(fleet, int) else None
    if fixed is not None and fixed < 1:
        raise InputError(f"needs at least one UAV airframe, got {fixed}", "--fleet")
    events = check_events(events, scenario, duration_s, fixed)
    uav = scenario.vehicle if vehicle is None else vehicle
    fbs = scenario.fbs_vehicle if fbs_vehicle is None else fbs_vehicle
    sites = scenario.launch if launch is None else tuple(launch)
    pads = launch_pads(sites, max(uav.separation_m, fbs.separation_m) * (1 + PLAN_MARGIN))
    planner = make_planner(method, options or {})

    def run(n: int | None) -> Simulation:
        return Simulation(scenario, events, duration_s, uav, fbs, n, planner, pads).run()

    if fleet == "auto":
        sim, search = size_fleet(run, events, sample_s)
    else:
        sim, search = run(fixed), None
    samples = sample_service(sim, sample_s)
    return Operation(sim, samples, summarise(sim, samples, search), sample_s)


def size_fleet(
    run: Callable[[int | None], Simulation], events: Sequence[Event], sample_s: float
) -> tuple[Simulation, dict[str, Any]]:
    """The fewest UAV airframes that serve as well as an unlimited fleet (bisection).

    "As well": a served fraction within 0.001 and no longer wait than with
    as many airframes as needed (the open fleet, whose count bounds the
    search above; the lower bound and any faulted ``uav-K`` bound it below).
    """
    open_sim = run(None)
    goal = _service(open_sim, sample_s)
    faulted = [int(m.group(2)) + 1 for e in events if (m := VEHICLE_NAME.fullmatch(e.name)) and m.group(1) == "uav"]
    bound = lower_bound(open_sim)
    lo = max(1, *faulted, math.ceil(bound - 1e-9))
    hi = max(lo, sum(a.role == "uav" for a in open_sim.airframes.values()))
    best, tried = None, {}
    while lo < hi:
        mid = (lo + hi) // 2
        sim = run(mid)
        fraction, wait = _service(sim, sample_s)
        tried[mid] = {"served_fraction": fraction, "max_wait_s": wait}
        if fraction >= goal[0] - 0.001 and wait <= goal[1] + 1e-9:
            hi, best = mid, sim
        else:
            lo = mid + 1
    if best is None or best.fleet != hi:
        best = run(hi)
    return best, {"fleet_found": hi, "lower_bound": bound, "ratio": hi / bound if bound > 0 else None, "tried": tried}


def _service(sim: Simulation, sample_s: float) -> tuple[float, float]:
    samples = sample_service(sim, sample_s)
    fractions = [len(s["served"]) / len(s["known"]) for s in samples if s["known"]]
    return (float(np.mean(fractions)) if fractions else 1.0), wait_figures(sim, samples)["max_wait_s"]


def summarise(sim: Simulation, samples: list[dict[str, Any]], search: dict[str, Any] | None) -> dict[str, Any]:
    """The summary of an operation (docs/operations.md, "Metrics")."""
    fractions = [len(s["served"]) / len(s["known"]) for s in samples if s["known"]]
    uavs = sum(a.role == "uav" for a in sim.airframes.values())
    fbs = sum(a.role == "fbs" for a in sim.airframes.values())
    elapsed = [r.elapsed_s for r in sim.replans]
    bound = lower_bound(sim)
    from ..flight import check_separation  # the missions' continuous check, over every sortie at once

    report = check_separation([x.waypoints for x in sim.sorties], sim.sep - 1e-6) if len(sim.sorties) > 1 else None
    out: dict[str, Any] = {
        "served_fraction": float(np.mean(fractions)) if fractions else 1.0,
        **wait_figures(sim, samples),
        "fleet": uavs + fbs,
        "fleet_uav": uavs,
        "fleet_fbs": fbs,
        "fleet_lower_bound_uav": bound,
        "fleet_ratio": uavs / bound if bound > 0 else None,
        "sorties": len(sim.sorties),
        "energy_wh": float(sum(s.energy_wh for s in sim.sorties)),
        "replans": len(sim.replans),
        "replan_mean_s": float(np.mean(elapsed)) if elapsed else 0.0,
        "replan_max_s": float(np.max(elapsed)) if elapsed else 0.0,
        "waited_for_airframe_s": float(sim.waited_s),
        "lost": sorted({s.vehicle for s in sim.sorties if s.lost}),
        "min_separation_m": None if report is None or not np.isfinite(report.min_distance_m) else report.min_distance_m,
        "separation_conflicts": 0 if report is None else len(report.conflicts),
    }
    if search is not None:
        out["fleet_search"] = {k: v for k, v in search.items() if k != "tried"} | {
            "tried": {str(k): v for k, v in sorted(search["tried"].items())}
        }
    return out


def check_operation(doc: dict[str, Any]) -> list[str]:
    """What an operation document breaks, checked on the document itself before it is written.

    Three safety claims, each recomputed from the sorties alone: no two airborne vehicles
    closer than ``separation_m`` at any instant (the missions' continuous check over every
    sortie), no sortie beyond its airframe's usable energy, and no airframe flying within
    its turnaround after landing or after it was lost. Returns one line per breach (empty
    when the operation is safe).
    """
    from ..flight import check_separation

    sorties = doc["sorties"]
    kinds = {"uav": doc["vehicle"], "fbs": doc["fbs_vehicle"]}
    problems = []
    sep = min(k["separation_m"] for k in kinds.values())
    if len(sorties) > 1:
        report = check_separation([np.asarray(s["waypoints"], dtype=float) for s in sorties], sep * (1 - 1e-9))
        problems += [
            f"sorties {c.first} and {c.second} come {c.distance_m:.3f} m apart at {c.time_s:.1f} s"
            for c in report.conflicts
        ]
    for k, s in enumerate(sorties):
        kind = kinds[s["role"]]
        usable = kind["battery_wh"] * (1.0 - kind["reserve_fraction"])
        if s["energy_wh"] > usable * (1 + 1e-9):
            problems.append(f"sortie {k} ({s['vehicle']}) uses {s['energy_wh']:.2f} Wh of {usable:.2f} Wh usable")
    flights: dict[str, list[dict[str, Any]]] = {}
    for s in sorted(sorties, key=lambda s: s["waypoints"][0][0]):
        flights.setdefault(s["vehicle"], []).append(s)
    for name, own in flights.items():
        turnaround = kinds[own[0]["role"]]["turnaround_s"]
        for a, b in itertools.pairwise(own):
            if a["lost"]:
                problems.append(f"{name} flies again at {b['waypoints'][0][0]:.1f} s after it was lost")
            elif b["waypoints"][0][0] < a["waypoints"][-1][0] + turnaround - 1e-6:
                problems.append(f"{name} takes off at {b['waypoints'][0][0]:.1f} s, within its turnaround")
    return problems


__all__ = ["SCHEMA", "Operation", "check_operation", "lower_bound", "operate", "sample_service", "sortie_dict"]
