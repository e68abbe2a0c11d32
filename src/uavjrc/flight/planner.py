"""The mission planner: from a result's stations to deconflicted sorties and back.

1. **Outbound, longest first.** Every vehicle (the UAVs and the FBS) is ordered
   by its fastest direct flight from its best pad, longest first. In that order
   each takes the pad that lets it arrive first; it takes off when the pad's
   previous vehicle is ``separation_m`` away from the pad, climbs vertically to
   ``takeoff_height_m`` and flies one straight leg at the speed limits. A
   candidate whose path comes closer than the separation to a vehicle already
   planned (in flight or on station) tries detours through a point beside or
   above the straight leg, then a later takeoff, until the exact check passes.
2. **Returns, landings serialised.** Each vehicle's natural landing is where
   it serves until what is left is its return plus its reserve. From the last
   natural landing backwards, each vehicle gets the latest touchdown at or
   before its natural one where its pad is free (no takeoff waiting, no other
   vertical landing under way) and its return path is clear of every other
   vehicle. A vehicle whose slot comes earlier leaves its station that much
   earlier and lands with more than its reserve: waiting for a later slot
   would cost more service (docs/mission.md, "Landings").
3. **Proof.** The whole mission passes :func:`check_separation` (continuous,
   every pair) before it is returned; otherwise planning fails.

The time to full service is reported beside a lower bound (:func:`makespan_lower_bound`).
See docs/mission.md.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..core.errors import InputError
from ..core.numeric import Array
from ..scenario.sites import PLAN_MARGIN, LaunchSite, check_sites, default_sites
from ..scenario.vehicle import VehicleParams
from .airspace import Airspace
from .airspace import leg_pair_minima as _leg_pair_minima  # noqa: F401  (its former home; tests/test_flight.py)
from .legs import approach_gap, climb_out, detours, detours_at, escape_time, leg_path, path_energy_wh, shift_path
from .mission import Mission, VehiclePlan
from .pads import makespan_lower_bound, pad_assignment
from .separation import SEPARATION_RTOL, check_separation

if TYPE_CHECKING:
    from ..scenario.result import SolveResult

#: Step of a ground delay or a later landing slot when the exact check finds a conflict [s].
DELAY_STEP_S = 0.25
#: Longest ground delay or landing delay searched before planning gives up [s].
MAX_DELAY_S = 3600.0
#: Time that stands for "still on station" while later vehicles are planned [s].
_HORIZON_S = 1e7


@dataclass
class _Craft:
    """One vehicle while it is being planned."""

    index: int
    name: str
    role: str
    target: int | None
    target_name: str | None
    station: Array
    vp: VehicleParams


@dataclass(frozen=True)
class _Pad:
    site: int
    index: int
    xy: Array


def _offsets(limit: float) -> Array:
    """Delays tried after a conflict [s]: fine steps for 10 s, then 10 % longer each time."""
    fine = np.arange(0.0, 10.0, DELAY_STEP_S)
    coarse = 10.0 * 1.1 ** np.arange(1, 200)
    return np.concatenate([fine, coarse[coarse <= limit]])


def plan_mission(
    result: SolveResult,
    launch: Sequence[LaunchSite] | None = None,
    vehicle: VehicleParams | None = None,
    fbs_vehicle: VehicleParams | None = None,
    source: str | None = None,
) -> Mission:
    """Plan the flights of a result's UAVs and FBS from the launch sites to their stations and back.

    Parameters
    ----------
    result : SolveResult
        Stations (``uavs``, ``fbs``), area, origin and geofence; its
        ``vehicle``, ``fbs_vehicle`` and ``launch`` unless given here.
    launch : sequence of LaunchSite, optional
        Sites replacing the result's.
    vehicle, fbs_vehicle : VehicleParams, optional
        Airframes replacing the result's.
    source : str, optional
        The result's file, for error messages.

    Returns
    -------
    Mission
        Deconflicted and proved by :func:`check_separation`.

    Raises
    ------
    InputError
        A site outside the box or the geofence; a vehicle that cannot reach
        its station and come back with its reserve (named, with the shortfall
        in Wh); a mission that cannot be deconflicted within the search limits.
    """
    started = time.perf_counter()
    vp = vehicle or getattr(result, "vehicle", None) or VehicleParams()
    fvp = fbs_vehicle or getattr(result, "fbs_vehicle", None) or vp
    geo = getattr(result, "geo", None)
    sites = tuple(launch) if launch is not None else (getattr(result, "launch", None) or default_sites(geo))
    sep = max(vp.separation_m, fvp.separation_m)
    spacing = sep * (1.0 + PLAN_MARGIN)
    fence = geo.fence_enu() if geo is not None else None
    check_sites(sites, result.params, fence, spacing, source)
    crafts = _crafts(result, vp, fvp)
    pads = [_Pad(s, q, xy) for s, site in enumerate(sites) for q, xy in enumerate(site.pad_positions(spacing))]
    direct = _direct_times(crafts, pads)
    _check_reach(crafts, pads, direct, source)
    _check_stations(crafts, sep, source)
    air = Airspace(len(crafts), sep)
    try:
        _, pad_of, slot = pad_assignment(direct, len(pads), min(vp.pad_escape_s, fvp.pad_escape_s))
        outbound, ready = _plan_outbound(crafts, pads, direct, air, sep, result.params.h_max_m, pad_of, slot)
        plans = _plan_returns(crafts, pads, outbound, air, sep, result.params.h_max_m, ready)
    except InputError as exc:
        raise exc.with_source(source) if source else exc from None
    vehicles = [_vehicle_plan(c, sites, pads, outbound[c.index], plans[c.index]) for c in crafts]
    report = check_separation([v.waypoints for v in vehicles], sep)
    if not report.ok:  # the search above keeps the margin; this is the proof, never expected to fail
        c = report.conflicts[0]
        raise InputError(
            f"{vehicles[c.first].name} and {vehicles[c.second].name} come {c.distance_m:.3f} m apart "
            f"at t = {c.time_s:.2f} s; no mission written",
            source,
            "mission",
        )
    bound = makespan_lower_bound(direct, len(pads), min(vp.pad_escape_s, fvp.pad_escape_s))
    summary = _summary(vehicles, crafts, bound, report, time.perf_counter() - started)
    return Mission(
        vehicles,
        summary,
        vp,
        fvp,
        sites,
        geo.to_dict()["origin"] if geo is not None else None,
        mission_geofence(result),
        np.column_stack([result.deployment.targets, np.zeros(len(result.deployment.targets))]),
        list(_target_names(result)),
        result.params.model_dump(),
    )


def _target_names(result: SolveResult) -> Sequence[str]:
    names = getattr(result, "target_names", None)
    return names if names is not None else [f"target-{k}" for k in range(len(result.deployment.targets))]


def _crafts(result: SolveResult, vp: VehicleParams, fvp: VehicleParams) -> list[_Craft]:
    names = _target_names(result)
    crafts = [
        _Craft(m, f"uav-{m}", "uav", m, names[m], np.asarray(result.uavs[m], dtype=float), vp)
        for m in range(len(result.uavs))
    ]
    crafts.append(_Craft(len(crafts), "fbs", "fbs", None, None, np.asarray(result.fbs, dtype=float), fvp))
    return crafts


def _direct_times(crafts: list[_Craft], pads: list[_Pad]) -> Array:
    """Fastest direct flight of each vehicle from each pad [s], shape (V, pads)."""
    pad_xy = np.array([p.xy for p in pads])
    out = np.empty((len(crafts), len(pads)))
    for role_vp in {id(c.vp): c.vp for c in crafts}.values():  # one vectorised pass per airframe type
        rows = np.array([c.index for c in crafts if c.vp is role_vp])
        st = np.array([crafts[i].station for i in rows])
        dxy = np.hypot(st[:, None, 0] - pad_xy[None, :, 0], st[:, None, 1] - pad_xy[None, :, 1])
        out[rows] = role_vp.direct_time_s(dxy, st[:, 2:3])
    return out


def _check_reach(crafts: list[_Craft], pads: list[_Pad], direct: Array, source: str | None) -> None:
    """Refuse a vehicle that cannot fly to its station and back from its best pad with its reserve."""
    for c in crafts:  # a refusal names one vehicle; the energy per pad is vectorised
        vp, best = c.vp, pads[int(np.argmin(direct[c.index]))]
        start = np.array([*best.xy, 0.0])
        top = np.array([*best.xy, vp.takeoff_height_m])
        out = leg_path(0.0, [start, top, c.station], vp)
        back = leg_path(0.0, [c.station, top, start], vp)
        need = path_energy_wh(out, vp) + path_energy_wh(back, vp)
        if need > vp.usable_wh:
            raise InputError(
                f"cannot reach its station ({c.station[0]:.1f}, {c.station[1]:.1f}, {c.station[2]:.1f}) m "
                f"and return with its reserve: the round trip needs {need:.2f} Wh of the {vp.usable_wh:.2f} Wh usable "
                f"(short by {need - vp.usable_wh:.2f} Wh)",
                source,
                c.name,
            )


def _check_stations(crafts: list[_Craft], sep: float, source: str | None) -> None:
    """Refuse stations closer than the separation: no schedule can keep two such vehicles apart."""
    st = np.array([c.station for c in crafts])
    i, j = np.triu_indices(len(st), k=1)
    d = np.linalg.norm(st[i] - st[j], axis=1)
    bad = np.flatnonzero(d < sep * (1.0 - SEPARATION_RTOL))
    if bad.size:
        k = int(bad[np.argmin(d[bad])])
        a, b = crafts[i[k]].name, crafts[j[k]].name
        raise InputError(
            f"the stations of {a} and {b} are {d[k]:.3f} m apart, less than separation_m = {sep:g}", source, "uavs"
        )


def _plan_outbound(
    crafts: list[_Craft],
    pads: list[_Pad],
    direct: Array,
    air: Airspace,
    spacing: float,
    h_max: float,
    pad_of: Array,
    slot: Array,
) -> tuple[dict[int, Array], Array]:
    """Takeoff, climb and transit of every vehicle from its pad in its slot order; each path ends on arrival.

    Also returns when each pad is free after its last takeoff [s].
    """
    order = sorted(range(len(crafts)), key=lambda i: (int(slot[i]), -float(direct[i, pad_of[i]]), i))
    ready = np.zeros(len(pads))
    outbound: dict[int, Array] = {}
    for i in order:
        c = crafts[i]
        path, q = _first_clear_outbound(c, pads, direct[i], ready, air, spacing, h_max, int(pad_of[i]))
        outbound[i] = path
        ready[q] = max(escape_time(path, np.array([*pads[q].xy, 0.0]), spacing), climb_out(path, c.vp, spacing))
        air.set(i, np.vstack([path, [_HORIZON_S, *c.station]]))
    return outbound, ready


def _first_clear_outbound(
    c: _Craft, pads: list[_Pad], direct: Array, ready: Array, air: Airspace, spacing: float, h_max: float, pad: int
) -> tuple[Array, int]:
    """The earliest-arriving clear outbound path from ``pad`` over every detour and takeoff delay."""
    vp = c.vp
    h0 = vp.takeoff_height_m
    layer, z_hi = _layer(vp, spacing), max(h_max, c.station[2])
    shapes, keys = [], []
    delays = _offsets(MAX_DELAY_S)
    q = pad
    ground, top = np.array([*pads[q].xy, 0.0]), np.array([*pads[q].xy, h0])
    vias = detours(top, c.station, spacing, h0, z_hi, vp, layer)
    straight = shift_path(leg_path(0.0, [ground, top, c.station], vp), ready[q])
    point = air.conflict_point(c.index, np.vstack([straight, [_HORIZON_S, *c.station]]), h0)
    if point is not None:  # a conflict on the transit: detour right there too
        vias += detours_at(point, top, c.station, spacing, h0, z_hi)
    for via in vias:  # every detour once, from takeoff at t = 0
        shape = leg_path(0.0, [ground, top, *via, c.station], vp)
        keys.append(np.column_stack([ready[q] + delays + shape[-1, 0], np.full(len(delays), len(shapes))]))
        shapes.append((q, ready[q], shape))
    # (arrival, shape) of every candidate, earliest arrival first; ties keep the straight leg first
    order = np.vstack(keys)
    order = order[np.lexsort((order[:, 1], order[:, 0]))]

    def build(k: int) -> Array:
        shape = shapes[int(order[k, 1])][2]
        start_t = order[k, 0] - shape[-1, 0]
        return np.vstack([shift_path(shape, start_t), [_HORIZON_S, *c.station]])

    hit = air.first_clear(c.index, len(order), build)
    if hit is None:
        raise InputError(f"no conflict-free takeoff within {MAX_DELAY_S:g} s", None, c.name)
    return build(hit)[:-1], shapes[int(order[hit, 1])][0]


@dataclass
class _Return:
    path: Array  # the whole sortie
    leave_s: float


def _plan_returns(
    crafts: list[_Craft],
    pads: list[_Pad],
    outbound: dict[int, Array],
    air: Airspace,
    spacing: float,
    h_max: float,
    ready: Array,
) -> dict[int, _Return]:
    """Every vehicle's service and return, landings serialised backwards from the last natural one.

    A pad is busy until its last takeoff has left (vehicles wait on it) and
    then for each vertical landing, from its descent's start to touchdown.
    """
    pad_of = {i: _pad_index(pads, outbound[i]) for i in outbound}
    options = {c.index: _return_options(c, pads[pad_of[c.index]], spacing, h_max) for c in crafts}
    natural = {c.index: _natural_landing(c, outbound[c.index], options[c.index][0]) for c in crafts}
    for c in crafts:  # no vehicle serves past its natural leave time, so none holds its station longer
        leave = natural[c.index] - options[c.index][0][0][-1, 0]
        air.set(c.index, np.vstack([outbound[c.index], [leave, *c.station]]))
    busy: list[list[tuple[float, float]]] = [[(-np.inf, float(r))] for r in ready]
    plans: dict[int, _Return] = {}
    for i in sorted(natural, key=lambda k: (-natural[k], k)):
        c = crafts[i]
        q = pad_of[i]
        plan = _first_clear_return(c, outbound[i], options[i], natural[i], busy[q], air)
        plans[i] = plan
        touchdown = float(plan.path[-1, 0])
        busy[q].append((touchdown - c.vp.landing_s() - approach_gap(plan.path, c.vp, spacing), touchdown))
        air.set(i, plan.path)
    return plans


def _natural_landing(c: _Craft, out: Array, option: tuple[Array, float]) -> float:
    """Touchdown [s] when the vehicle serves until what is left is its return plus its reserve."""
    rel, e_ret = option
    serve = (c.vp.usable_wh - path_energy_wh(out, c.vp) - e_ret) * 3600.0 / c.vp.station_power_w
    return float(out[-1, 0]) + serve + float(rel[-1, 0])


def _layer(vp: VehicleParams, spacing: float) -> float:
    """Height of the low transit layer [m]: one and a half separations above the takeoff height."""
    return vp.takeoff_height_m + 1.5 * spacing


def _pad_index(pads: list[_Pad], path: Array) -> int:
    d = [float(np.hypot(*(p.xy - path[0, 1:3]))) for p in pads]
    return int(np.argmin(d))


def _return_options(c: _Craft, pad: _Pad, spacing: float, h_max: float) -> list[tuple[Array, float]]:
    """Return paths relative to their start (t = 0 at the station), with their energy [Wh], fastest first."""
    vp = c.vp
    top = np.array([*pad.xy, vp.takeoff_height_m])
    ground = np.array([*pad.xy, 0.0])
    out = []
    z_hi = max(h_max, c.station[2])
    for via in detours(c.station, top, spacing, vp.takeoff_height_m, z_hi, vp, _layer(vp, spacing)):
        rel = leg_path(0.0, [c.station, *via, top, ground], vp)
        out.append((rel, path_energy_wh(rel, vp)))
    first = out[0]
    return [first, *sorted(out[1:], key=lambda o: o[0][-1, 0])]


#: Spans below the latest touchdown searched in turn [s]: most vehicles land within the first.
_LANDING_SPANS = (30.0, 300.0, MAX_DELAY_S)


def _free_landings(latest: float, on: float, busy: list[tuple[float, float]], descent: float, span: tuple) -> Array:
    """Touchdowns in ``(latest - span[1], latest - span[0]]`` where the pad is free, latest first.

    Candidates: ``latest`` and just before each other landing's descent, then
    the delays of :func:`_offsets` below them.
    """
    starts, ends = np.array(busy).T
    bases = np.concatenate([[latest], starts[(starts <= latest) & (starts > latest - span[1])]])
    lands = np.unique((bases[:, None] - _offsets(span[1])[None, :]).ravel())[::-1]
    lands = lands[(lands >= on) & (lands <= latest - span[0]) & (lands > latest - span[1])]
    taken = ((lands[:, None] > starts) & (lands[:, None] - descent < ends)).any(axis=1)
    return lands[~taken]


def _first_clear_return(
    c: _Craft,
    out: Array,
    options: list[tuple[Array, float]],
    latest: float,
    busy: list[tuple[float, float]],
    air: Airspace,
) -> _Return:
    """The latest leave time whose return the energy pays for, lands on a free pad at or before ``latest``
    and keeps clear of every other vehicle.

    The vehicle serves until it must go; a touchdown before ``latest`` leaves the
    station earlier and lands with more than the reserve.
    """
    vp = c.vp
    on = float(out[-1, 0])
    e_out = path_energy_wh(out, vp)
    options, detoured = list(options), False
    for lo, hi in zip((0.0, *_LANDING_SPANS[:-1]), _LANDING_SPANS, strict=True):
        lands = _free_landings(latest, on, busy, vp.landing_s(), (lo, hi))
        if lands.size == 0:
            continue
        if not detoured:  # at the latest free slot, a conflict on the straight return gets detours there
            options += _return_detours_at_conflict(c, options[0][0], float(lands[0]), air)
            detoured = True
        rel_t = np.array([float(rel[-1, 0]) for rel, _ in options])
        e_ret = np.array([e for _, e in options])
        option = np.tile(np.arange(len(options)), len(lands))
        leave = np.repeat(lands, len(options)) - rel_t[option]
        paid = (leave >= on) & (e_out + vp.station_power_w * (leave - on) / 3600.0 + e_ret[option] <= vp.usable_wh)
        option, leave = option[paid], leave[paid]
        order = np.lexsort((option, -leave))  # the service lost is what counts; the straight return on ties
        option, leave = option[order], leave[order]

        def build(k: int, option: Array = option, leave: Array = leave, options: list = options) -> Array:
            return np.vstack([[[leave[k], *c.station]], shift_path(options[option[k]][0][1:], leave[k])])

        hit = air.first_clear(c.index, len(leave), build)
        if hit is not None:
            return _Return(np.vstack([out, build(hit)]), float(leave[hit]))
    raise InputError(
        f"no landing slot on its pad between its arrival on station at {on:.1f} s and {latest:.1f} s, "
        "when its energy runs out to the reserve (more pads or sites, or a larger battery)",
        None,
        c.name,
    )


def _return_detours_at_conflict(c: _Craft, straight: Array, land: float, air: Airspace) -> list[tuple[Array, float]]:
    """Returns through points beside, above and below where the straight return, landing at ``land``, conflicts."""
    vp = c.vp
    leave = land - straight[-1, 0]
    point = air.conflict_point(
        c.index, np.vstack([[[leave, *c.station]], shift_path(straight[1:], leave)]), vp.takeoff_height_m
    )
    if point is None:
        return []
    top, ground = straight[-2, 1:], straight[-1, 1:]
    out = []
    for via in detours_at(point, c.station, top, air.sep, vp.takeoff_height_m, max(c.station[2], point[2])):
        shape = leg_path(0.0, [c.station, *via, top, ground], vp)
        out.append((shape, path_energy_wh(shape, vp)))
    return out


def _vehicle_plan(c: _Craft, sites: Sequence[LaunchSite], pads: list[_Pad], out: Array, ret: _Return) -> VehiclePlan:
    pad = pads[_pad_index(pads, out)]
    on = float(out[-1, 0])
    energy = path_energy_wh(ret.path, c.vp, on, ret.leave_s)
    return VehiclePlan(
        c.name,
        c.role,
        c.target,
        c.target_name,
        sites[pad.site].name,
        pad.index,
        c.station.copy(),
        ret.path,
        on,
        ret.leave_s,
        energy,
        c.vp.battery_wh - energy,
    )


def _summary(vehicles: list[VehiclePlan], crafts: list[_Craft], bound: float, report: Any, elapsed: float) -> dict:
    full = max(v.on_station_s for v in vehicles)
    used = np.array([v.energy_wh / c.vp.usable_wh for v, c in zip(vehicles, crafts, strict=True)])
    return {
        "time_to_full_service_s": full,
        "makespan_lower_bound_s": bound,
        "bound_ratio": full / bound,
        "min_separation_m": report.min_distance_m,
        "min_separation_pair": [vehicles[k].name for k in report.pair] if report.pair else None,
        "min_separation_time_s": report.time_s,
        "separation_m": report.separation_m,
        "pairs_checked": report.n_pairs,
        "service_until_s": float(min(v.leave_station_s for v in vehicles)),
        "landed_s": max(v.landed_s for v in vehicles),
        "fleet": len(vehicles),
        "energy_used_fraction_median": float(np.median(used)),
        "energy_used_fraction_min": float(used.min()),
        "planning_s": elapsed,
    }


def mission_geofence(result: Any) -> dict[str, Any]:
    """The mission's ``geofence`` entry of anything with ``params`` and ``geo`` (a result or a scenario)."""
    p = result.params
    geo = getattr(result, "geo", None)
    fence = geo.fence_enu() if geo is not None else None
    return {
        "box_m": [p.x_min_m, p.x_max_m, p.y_min_m, p.y_max_m],
        "polygon_m": fence.tolist() if fence is not None else None,
        "polygon_deg": geo.geofence_deg.tolist() if geo is not None and geo.geofence_deg is not None else None,
    }


__all__ = [
    "DELAY_STEP_S",
    "PLAN_MARGIN",
    "leg_path",
    "makespan_lower_bound",
    "mission_geofence",
    "path_energy_wh",
    "plan_mission",
]
