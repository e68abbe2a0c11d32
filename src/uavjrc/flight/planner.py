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

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..core.errors import InputError
from ..core.numeric import Array
from ..scenario.sites import PLAN_MARGIN, LaunchSite, check_sites, default_sites
from ..scenario.vehicle import VehicleParams
from .mission import Mission, VehiclePlan
from .separation import SEPARATION_RTOL, _velocities, check_separation, stack_paths

if TYPE_CHECKING:
    from ..scenario.result import SolveResult

#: Step of a ground delay or a later landing slot when the exact check finds a conflict [s].
DELAY_STEP_S = 0.25
#: Longest ground delay or landing delay searched before planning gives up [s].
MAX_DELAY_S = 3600.0
#: Time that stands for "still on station" while later vehicles are planned [s].
_HORIZON_S = 1e7
#: Detour offsets beside or above the straight leg's midpoint, in separations.
_DETOURS = (1.5, 3.0)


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


# --- kinematics and energy -----------------------------------------------------------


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


def _escape_time(path: Array, centre: Array, radius: float) -> float:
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


def _climb_out(path: Array, vp: VehicleParams, sep: float) -> float:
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


def _approach_gap(path: Array, vp: VehicleParams, sep: float) -> float:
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


def _detours(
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
        for k in _DETOURS:
            for sign in (1.0, -1.0):
                out.append([point + sign * k * sep * side])
                z = min(max(point[2] + sign * k * sep, z_lo), z_hi)
                if k == _DETOURS[0] and abs(z - point[2]) > 1e-9:
                    out.append([np.array([point[0], point[1], z])])
    return out


def _shift(path: Array, dt: float) -> Array:
    """``path`` with its times moved by ``dt`` [s]."""
    return path + np.array([dt, 0.0, 0.0, 0.0])


def _detours_at(point: Array, a: Array, b: Array, sep: float, z_lo: float, z_hi: float) -> list[list[Array]]:
    """Via points beside, above and below ``point``, where the straight leg from ``a`` to ``b`` meets a conflict."""
    dxy = b[:2] - a[:2]
    norm = float(np.hypot(*dxy))
    side = np.array([-dxy[1], dxy[0], 0.0]) / norm if norm > 1e-9 else np.array([1.0, 0.0, 0.0])
    out = [[point + sign * k * sep * side] for k in _DETOURS for sign in (1.0, -1.0)]
    for sign in (1.0, -1.0):
        z = min(max(point[2] + sign * _DETOURS[0] * sep, z_lo), z_hi)
        if abs(z - point[2]) > 1e-9:
            out.append([np.array([point[0], point[1], z])])
    return out


def _offsets(limit: float) -> Array:
    """Delays tried after a conflict [s]: fine steps for 10 s, then 10 % longer each time."""
    fine = np.arange(0.0, 10.0, DELAY_STEP_S)
    coarse = 10.0 * 1.1 ** np.arange(1, 200)
    return np.concatenate([fine, coarse[coarse <= limit]])


# --- the exact check against what is planned -----------------------------------------


class _Airspace:
    """Paths already planned, stacked for the vectorised check of one candidate against all."""

    def __init__(self, n: int, sep: float) -> None:
        self.paths: list[Array | None] = [None] * n
        self.sep = sep
        self._stack: tuple[Array, Array, Array, Array] | None = None

    def set(self, i: int, path: Array | None) -> None:
        self.paths[i] = path
        self._stack = None

    def _stacked(self) -> tuple[Array, Array, Array, Array]:
        if self._stack is None:
            idx = np.array([i for i, p in enumerate(self.paths) if p is not None], dtype=int)
            if idx.size:
                t, p = stack_paths([self.paths[i] for i in idx])
                self._stack = (idx, t, p, _velocities(t, p))
            else:
                self._stack = (idx, np.empty((0, 1)), np.empty((0, 1, 3)), np.empty((0, 1, 3)))
        return self._stack

    def first_clear(self, i: int, count: int, build: Callable[[int], Array]) -> int | None:
        """The first of ``count`` candidate paths (``build(k)`` makes the k-th) of vehicle ``i`` that keeps the
        separation from every other path, or ``None``.

        Candidates go to the vectorised check in chunks of growing size (1, 8, 32, ...):
        the first usually passes, and a long search costs few numpy calls.
        """
        done, size = 0, 1
        while done < count:
            chunk = [build(k) for k in range(done, min(done + size, count))]
            hits = np.flatnonzero(self._clear_all(i, chunk))
            if hits.size:
                return done + int(hits[0])
            done += len(chunk)
            size = 8 if size == 1 else min(4 * size, 128)
        return None

    def conflict_point(self, i: int, path: Array, above_m: float) -> Array | None:
        """Where on ``path`` (vehicle ``i``) it comes closest to a vehicle it conflicts with, higher than
        ``above_m`` (conflicts at the pad are a matter of timing, not of a detour); ``None`` if nowhere."""
        pairs = self._pair_distances(i, [path])
        if pairs is None:
            return None
        _, dist, when = pairs
        points = np.column_stack([np.interp(when, path[:, 0], path[:, c]) for c in (1, 2, 3)]) if dist.size else None
        bad = np.flatnonzero(dist < self.sep * (1.0 - SEPARATION_RTOL))
        bad = bad[points[bad, 2] > above_m] if bad.size else bad
        if bad.size == 0:
            return None
        return points[bad[np.argmin(dist[bad])]]

    def _clear_all(self, i: int, candidates: Sequence[Array]) -> Array:
        ok = np.ones(len(candidates), dtype=bool)
        pairs = self._pair_distances(i, candidates)
        if pairs is not None:
            cand, dist, _ = pairs
            ok[cand[dist < self.sep * (1.0 - SEPARATION_RTOL)]] = False
        return ok

    def _pair_distances(self, i: int, candidates: Sequence[Array]) -> tuple[Array, Array, Array] | None:
        """Least distance (and when) of each candidate to each other path that can come within the separation.

        Broad phase first: every other path is cut to the candidates' time span,
        and a pair whose bounding boxes stay the separation apart cannot conflict.
        Returns (candidate index, distance, time) per remaining pair.
        """
        idx, t, p, v = self._stacked()
        keep = idx != i
        if not candidates or not keep.any():
            return None
        tc, pc = stack_paths(candidates)
        t, p, v = _window(t[keep], p[keep], v[keep], float(tc[:, 0].min()), float(tc[:, -1].max()))
        lo_o, hi_o = p.min(axis=1), p.max(axis=1)
        lo_c, hi_c = pc.min(axis=1), pc.max(axis=1)
        gap = np.maximum(0.0, np.maximum(lo_o[None] - hi_c[:, None], lo_c[:, None] - hi_o[None]))
        near = np.einsum("cnk,cnk->cn", gap, gap) < self.sep**2
        overlap = (t[None, :, 0] <= tc[:, None, -1]) & (tc[:, None, 0] <= t[None, :, -1])
        cand, other = np.nonzero(near & overlap)
        dist, when = _leg_pair_minima(tc[cand], pc[cand], t[other], p[other], self.sep)
        found = np.isfinite(dist)
        return cand[found], dist[found], when[found]


def _leg_pair_minima(ta: Array, pa: Array, tb: Array, pb: Array, sep: float) -> tuple[Array, Array]:
    """Least distance [m] and its time [s] of each pair of paths a[i], b[i], exact wherever it is below ``sep``.

    Only the pairs of legs flown at overlapping times whose bounding boxes lie closer than
    ``sep`` are solved (the closest approach of two constant-velocity legs, in closed form):
    two vehicles closer than ``sep`` at an instant are on such legs then. A pair with no such
    legs gets ``inf``. The proof of a finished mission is :func:`check_separation`, which
    solves every interval of every pair.
    """
    # legs flown at overlapping times first (cheap), then the boxes of just those
    q, i, j = np.nonzero((tb[:, None, :-1] <= ta[:, 1:, None]) & (ta[:, :-1, None] <= tb[:, None, 1:]))
    a0, a1, b0, b1 = pa[q, i], pa[q, i + 1], pb[q, j], pb[q, j + 1]
    gap = np.maximum(0.0, np.maximum(np.minimum(b0, b1) - np.maximum(a0, a1), np.minimum(a0, a1) - np.maximum(b0, b1)))
    close = np.einsum("ij,ij->i", gap, gap) < sep**2
    q, i, j = q[close], i[close], j[close]
    dist, when = np.full(len(ta), np.inf), np.full(len(ta), np.nan)
    if q.size == 0:
        return dist, when
    t0, t1 = np.maximum(ta[q, i], tb[q, j]), np.minimum(ta[q, i + 1], tb[q, j + 1])
    (xa, va), (xb, vb) = _on_leg(ta, pa, q, i, t0), _on_leg(tb, pb, q, j, t0)
    r0, dv = xa - xb, va - vb
    dv2 = np.einsum("ij,ij->i", dv, dv)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(dv2 > 0, -np.einsum("ij,ij->i", r0, dv) / dv2, 0.0)
    s = np.clip(s, 0.0, np.maximum(t1 - t0, 0.0))
    closest = r0 + dv * s[:, None]
    d2 = np.einsum("ij,ij->i", closest, closest)
    order = np.lexsort((d2, q))  # by pair, nearest first
    first = order[np.r_[True, q[order][1:] != q[order][:-1]]]
    dist[q[first]], when[q[first]] = np.sqrt(d2[first]), t0[first] + s[first]
    return dist, when


def _on_leg(t: Array, p: Array, q: Array, leg: Array, at: Array) -> tuple[Array, Array]:
    """Position at time ``at`` [s] and velocity [m/s] of path ``q`` on its leg ``leg`` (vectorised over rows)."""
    dt = t[q, leg + 1] - t[q, leg]
    with np.errstate(divide="ignore", invalid="ignore"):
        v = np.where(dt[:, None] > 0, (p[q, leg + 1] - p[q, leg]) / dt[:, None], 0.0)
    return p[q, leg] + v * (at - t[q, leg])[:, None], v


def _window(t: Array, p: Array, v: Array, t0: float, t1: float) -> tuple[Array, Array, Array]:
    """Stacked paths cut to the waypoints that bracket [t0, t1] (the last one repeated where a path is shorter)."""
    k = t.shape[1]
    first = np.clip((t <= t0).sum(axis=1) - 1, 0, k - 1)
    last = np.maximum(np.minimum((t < t1).sum(axis=1), k - 1), first)
    width = int((last - first).max()) + 1
    cols = np.minimum(first[:, None] + np.arange(width), last[:, None])
    rows = np.arange(len(t))[:, None]
    v = np.where((cols < last[:, None])[..., None], v[rows, cols], 0.0)
    return t[rows, cols], p[rows, cols], v


# --- the lower bound -------------------------------------------------------------------


def makespan_lower_bound(direct_s: Array, n_pads: int, spacing_s: float) -> float:
    """Least possible time to full service [s]; see :func:`pad_assignment`.

    ``direct_s`` is (V,) (each vehicle's fastest flight from its best pad, every
    pad taken as that good) or (V, pads) (from each pad).
    """
    return pad_assignment(np.asarray(direct_s, dtype=float), n_pads, spacing_s)[0]


def pad_assignment(direct_s: Array, n_pads: int, spacing_s: float) -> tuple[float, Array, Array]:
    """The least makespan over assignments of vehicles to pad takeoff slots, and one assignment attaining it.

    Parameters
    ----------
    direct_s : ndarray (V,) or (V, n_pads)
        Fastest direct flight of each vehicle from each pad [s] (vertical takeoff,
        then one straight leg at the speed limits): no plan gets the vehicle on
        station sooner after its takeoff. A (V,) array is the same from every pad.
    n_pads : int
        Pads over all sites.
    spacing_s : float
        Least spacing of two takeoffs from one pad [s]: the fastest time any
        vehicle needs to get ``separation_m`` away from the pad.

    Returns
    -------
    bound : float
        ``min over assignments max_j (k_j * spacing_s + direct_s[j, q_j])`` [s].
    pad, slot : ndarray (V,)
        The pad ``q_j`` and slot ``k_j`` of each vehicle in an assignment that attains it.

    Notes
    -----
    Why it is a lower bound: pad ``q``'s ``k``-th takeoff (0-based) is at
    ``k * spacing_s`` or later, and a vehicle taking off from ``q`` at ``t`` is
    on station at ``t + direct_s[j, q]`` or later; any plan is therefore one such
    assignment, and full service waits for its latest arrival. With one pad the
    minimum is the longest-first order (pairing the earliest slot with the
    longest flight: swapping two vehicles that break this order never lowers the
    maximum). With several pads the minimum is found exactly: a makespan ``T`` is
    attainable when every vehicle can be matched to its own (pad, slot) with
    ``k * spacing_s + direct_s[j, q] <= T`` (a bipartite matching); ``T`` is
    searched by bisection over the finitely many values ``k * spacing_s + direct_s[j, q]``.
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import maximum_bipartite_matching

    p = np.asarray(direct_s, dtype=float)
    if p.ndim == 1:
        p = np.repeat(p[:, None], n_pads, axis=1)
    v, q = p.shape
    slots = np.arange(v) * spacing_s  # no pad needs more than V slots
    arrive = p[:, :, None] + slots[None, None, :]  # (V, pads, slots)
    values = np.unique(arrive)

    def matching(limit: float) -> Array:
        graph = csr_matrix((arrive <= limit).reshape(v, q * v))
        return maximum_bipartite_matching(graph, perm_type="column")

    lo, hi = 0, len(values) - 1  # values[hi] is attainable: every vehicle alone on its own slot
    while lo < hi:
        mid = (lo + hi) // 2
        if (matching(values[mid]) >= 0).all():
            hi = mid
        else:
            lo = mid + 1
    match = matching(values[lo])
    pad, slot = match // v, match % v
    # slots of one pad in the order longest first, numbered 0, 1, ... (this never raises an arrival above the bound)
    for k in range(q):
        on = np.flatnonzero(pad == k)
        slot[on[np.argsort(-p[on, k], kind="stable")]] = np.arange(len(on))
    return float(values[lo]), pad, slot


# --- planning ------------------------------------------------------------------------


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
    air = _Airspace(len(crafts), sep)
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
    air: _Airspace,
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
        ready[q] = max(_escape_time(path, np.array([*pads[q].xy, 0.0]), spacing), _climb_out(path, c.vp, spacing))
        air.set(i, np.vstack([path, [_HORIZON_S, *c.station]]))
    return outbound, ready


def _first_clear_outbound(
    c: _Craft, pads: list[_Pad], direct: Array, ready: Array, air: _Airspace, spacing: float, h_max: float, pad: int
) -> tuple[Array, int]:
    """The earliest-arriving clear outbound path from ``pad`` over every detour and takeoff delay."""
    vp = c.vp
    h0 = vp.takeoff_height_m
    layer, z_hi = _layer(vp, spacing), max(h_max, c.station[2])
    shapes, keys = [], []
    delays = _offsets(MAX_DELAY_S)
    q = pad
    ground, top = np.array([*pads[q].xy, 0.0]), np.array([*pads[q].xy, h0])
    vias = _detours(top, c.station, spacing, h0, z_hi, vp, layer)
    straight = _shift(leg_path(0.0, [ground, top, c.station], vp), ready[q])
    point = air.conflict_point(c.index, np.vstack([straight, [_HORIZON_S, *c.station]]), h0)
    if point is not None:  # a conflict on the transit: detour right there too
        vias += _detours_at(point, top, c.station, spacing, h0, z_hi)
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
        return np.vstack([_shift(shape, start_t), [_HORIZON_S, *c.station]])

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
    air: _Airspace,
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
        busy[q].append((touchdown - c.vp.landing_s() - _approach_gap(plan.path, c.vp, spacing), touchdown))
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
    for via in _detours(c.station, top, spacing, vp.takeoff_height_m, z_hi, vp, _layer(vp, spacing)):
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
    air: _Airspace,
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
            return np.vstack([[[leave[k], *c.station]], _shift(options[option[k]][0][1:], leave[k])])

        hit = air.first_clear(c.index, len(leave), build)
        if hit is not None:
            return _Return(np.vstack([out, build(hit)]), float(leave[hit]))
    raise InputError(
        f"no landing slot on its pad between its arrival on station at {on:.1f} s and {latest:.1f} s, "
        "when its energy runs out to the reserve (more pads or sites, or a larger battery)",
        None,
        c.name,
    )


def _return_detours_at_conflict(c: _Craft, straight: Array, land: float, air: _Airspace) -> list[tuple[Array, float]]:
    """Returns through points beside, above and below where the straight return, landing at ``land``, conflicts."""
    vp = c.vp
    leave = land - straight[-1, 0]
    point = air.conflict_point(
        c.index, np.vstack([[[leave, *c.station]], _shift(straight[1:], leave)]), vp.takeoff_height_m
    )
    if point is None:
        return []
    top, ground = straight[-2, 1:], straight[-1, 1:]
    out = []
    for via in _detours_at(point, c.station, top, air.sep, vp.takeoff_height_m, max(c.station[2], point[2])):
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
