"""DJRC+'s UAV side, row-wise (row m sees row m, the broadcast and its sensing; docs/djrc_plus.md).

Each UAV's own problem, its move clear of its neighbours and the retry of undone moves.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import cache

import numpy as np

from ..core import model
from ..core.channel import ChannelModel
from ..core.numeric import Array
from ..core.params import Params
from ..core.system import FEASIBILITY_RTOL, Mask, System, check_layout_radius, layout_coordinates, separation_limit
from .djrc_plus_options import DjrcPlusOptions
from .djrc_swarm import Broadcast, KdTreeSensor, UavState, undo_close_moves
from .fbs import Rows

#: ``score(points, rows)``: the radar SNR UAVs ``rows`` would have at ``points`` (:func:`_scorer`).
Scorer = Callable[[Array, Rows], Array]
#: Sensing rounds within one iteration for UAVs whose simultaneous move had to be undone.
RETRY_ROUNDS = 3
#: A move is pushed this fraction beyond d_g from the neighbour it would hit, against rounding.
CLEARANCE_SLACK = 1e-6
#: Turns [rad] of the pushed-off point round the blocking neighbour that a blocked UAV also scores.
SLIDE_ANGLES = tuple(np.deg2rad(a) for a in (-60.0, -30.0, 30.0, 60.0))
#: Most radar SNR [dB] a stuck UAV gives up to make room for the neighbour that blocks it (a concession).
CONCESSION_DB = 0.25


@dataclass(frozen=True)
class BestResponse:
    """Outcome of :func:`best_response`: where each UAV goes [m], its gamma there, its unconstrained best
    position [m], the received power it aims at [W], whether it moved and whether it is short of R_min."""

    position: Array
    gamma: Array
    target_position: Array
    need_w: Array
    moved: Mask
    short: Mask


class ProximitySensor(KdTreeSensor):
    """DJRC's neighbour sensing, plus where the nearest sensed neighbour is; ``ids`` names the UAV at each of
    ``positions`` (default: its row), ``layout_size`` makes them independent layouts of that many UAVs."""

    def __init__(self, positions: Array, ids: Rows | None = None, layout_size: int | None = None):
        self._positions = positions
        self._ids = np.arange(len(positions)) if ids is None else ids
        self._layout_size = layout_size
        super().__init__(positions if layout_size is None else layout_coordinates(positions, self._ids // layout_size))

    def _closest(self, points: Array, owners: Rows, radius: float) -> tuple[Array, Rows]:
        """Distance [m] to the nearest other UAV within ``radius`` (inf beyond) and its row in the tree."""
        n = self._tree.n
        if n == 0 or len(points) == 0:
            return np.full(len(points), np.inf), np.zeros(len(points), dtype=np.intp)
        if self._layout_size is not None:
            check_layout_radius(radius)
            points = layout_coordinates(points, owners // self._layout_size)
        dist, idx = self._tree.query(points, k=min(2, n), distance_upper_bound=radius)
        dist, idx = dist.reshape(len(points), -1), np.minimum(idx, n - 1).reshape(len(points), -1)
        dist = np.where(self._ids[idx] == owners[:, None], np.inf, dist)  # a missing neighbour reads inf anyway
        rows, pick = np.arange(len(points)), np.argmin(dist, axis=1)
        return dist[rows, pick], idx[rows, pick]

    def clearance(self, points: Array, owners: Rows, radius: float) -> Array:
        return self._closest(points, owners, radius)[0]

    def nearest(self, points: Array, owners: Rows, radius: float) -> tuple[Array, Array]:
        """Distance [m] and position (M, 3) of the nearest other UAV within ``radius`` (inf / nan beyond)."""
        dist, row = self._closest(points, owners, radius)
        where = np.full((len(points), 3), np.nan)
        hit = np.isfinite(dist)
        where[hit] = self._positions[row[hit]]
        return dist, where


class UnionSensor:
    """Sensing of two groups of UAVs at once (the nearest neighbour in either)."""

    def __init__(self, first: ProximitySensor, second: ProximitySensor):
        self.sensors = (first, second)

    def clearance(self, points: Array, owners: Rows, radius: float) -> Array:
        d1, d2 = (s.clearance(points, owners, radius) for s in self.sensors)
        return np.where(d2 < d1, d2, d1)

    def nearest(self, points: Array, owners: Rows, radius: float) -> tuple[Array, Array]:
        (d1, w1), (d2, w2) = (s.nearest(points, owners, radius) for s in self.sensors)
        second = d2 < d1
        return np.where(second, d2, d1), np.where(second[:, None], w2, w1)


#: What a UAV senses: one group of UAVs, or two at once.
Sensor = ProximitySensor | UnionSensor


def _on_height(a: Array, x_fbs: Array, z_fbs: Array | float, height: Array | float) -> Array:
    """Best horizontal offset x in [0, X] from the target at height c: the maximiser of
    ``(1 - a ((X - x)^2 + e^2)) / (x^2 + c^2)^2`` (e = Z - c), the middle real root of the monic cubic
    ``x^3 - 3 X x^2 + (2 X^2 + 2 e^2 - c^2 - 2 / a) x + X c^2`` (positive at 0, negative at X when
    a e^2 < 1), in closed form (trigonometric formula)."""
    e = z_fbs - height
    e2, c2, x2 = e * e, height * height, x_fbs * x_fbs  # x * x is numpy's x**2, also for a float
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        linear = 2.0 * x2 + 2.0 * e2 - c2 - 2.0 / a
        # x = t + X turns P into t^3 + p t + q.
        p = linear - 3.0 * x2
        q = -2.0 * x_fbs**3 + x_fbs * linear + x_fbs * c2
        radius = 2.0 * np.sqrt(np.maximum(-p / 3.0, 0.0))
        cosine = np.clip(1.5 * q / p * np.sqrt(-3.0 / p), -1.0, 1.0)
        middle = radius * np.cos(np.arccos(cosine) / 3.0 - 2.0 * np.pi / 3.0) + x_fbs  # k = 1: the middle root
    return np.clip(np.where((a > 0) & np.isfinite(middle), middle, 0.0), 0.0, x_fbs)


def best_position(target: Array, fbs: Array, a: Array, params: Params) -> Array:
    """Positions (M, 3) [m] maximising ``(1 - a d_mh^2) / d_mn^4`` for targets (M, 2) [m], FBS (3,) or (M, 3) [m]:
    at height d_g on the line from above the target towards the FBS (:func:`_on_height`)."""
    offset = fbs[..., :2] - target
    x_fbs = np.sqrt(np.einsum("ij,ij->i", offset, offset))
    with np.errstate(invalid="ignore", divide="ignore"):
        direction = offset / x_fbs[:, None]
    direction[~(x_fbs > 0)] = (1.0, 0.0)  # right above the target: any direction
    out = np.empty((len(a), 3))
    out[:, :2] = target + _on_height(a, x_fbs, fbs[..., 2], params.d_g_m)[:, None] * direction
    out[:, 2] = params.d_g_m
    return out


def within_reach(position: Array, target: Array, reach: Array) -> Array:
    """``position`` (K, 3) [m], or where the line from it to above the target crosses the range ``reach`` [m]
    (a UAV outside its full-power radar range comes back to its edge)."""
    offset = position[:, :2] - target
    flat = model.row_norm(np.column_stack([offset, np.zeros(len(offset))]))
    ground = np.sqrt(np.maximum(reach**2 - position[:, 2] ** 2, 0.0)) * (1.0 - 10 * CLEARANCE_SLACK)
    with np.errstate(invalid="ignore", divide="ignore"):
        shrink = np.where(flat > ground, ground / flat, 1.0)
    return np.column_stack([target + offset * shrink[:, None], position[:, 2]])


def radar_score(
    points: Array, fbs: Array, need_w: Array, state: UavState, params: Params, channel: ChannelModel
) -> Array:
    """eta_m a UAV would have at ``points`` with the least gamma that gives received power ``need_w`` [W] there;
    -inf beyond the full-power radar range, where no gamma holds C1."""
    gamma = need_w / (params.full_power_received_w * channel.gain(points - fbs, params))
    dist = model.target_distance(points, state.target)
    snr = model.radar_snr(gamma, dist, state.rcs, params)
    in_range = System(params, channel).in_radar_range(dist, model.radar_range(np.zeros(len(dist)), state.rcs, params))
    return np.where(in_range, snr, -np.inf)


def least_gamma(
    position: Array, fbs: Array, need_w: Array, state: UavState, params: Params, channel: ChannelModel
) -> tuple[Array, Mask]:
    """Least gamma giving received power ``need_w`` [W] at ``position`` (M, 3) [m], capped by C1 and [0, 1],
    and whether that cap is below what R_min needs there (``short``)."""
    gain = channel.gain(position - fbs, params)
    gamma = need_w / (params.full_power_received_w * gain)
    dist = model.target_distance(position, state.target)
    # C1: (1 - gamma) K sigma p_t / d^4 >= eta_min  <=>  gamma <= 1 - eta_min d^4 / (K sigma p_t)
    full = model.radar_snr(np.zeros(len(dist)), dist, state.rcs, params)
    cap = np.clip(1.0 - params.snr_min / full, 0.0, 1.0)
    return np.minimum(gamma, cap), gamma > cap * (1 + FEASIBILITY_RTOL)


def best_response(
    state: UavState,
    broadcast: Broadcast,
    sensor: ProximitySensor,
    params: Params,
    channel: ChannelModel,
    rate_margin: float,
    damping: float,
) -> BestResponse:
    """Every UAV's best response to the broadcast: it aims at the received power ``Psi (1 + rate_margin)
    (I_m + N)`` (I_m: the broadcast total less its own), fits the channel as ``h = kappa / d^2``, moves
    ``damping`` of the way to its best position clear of its neighbours (:func:`_clear_move`) and takes
    the least gamma for that power there."""
    fbs = broadcast.fbs
    delta = state.position - fbs
    gain_now = channel.gain(delta, params)
    received = state.gamma * params.full_power_received_w * gain_now
    interference = np.maximum(broadcast.total_received_w - received, 0.0)
    need = params.sinr_min * (1.0 + rate_margin) * (interference + params.comm_noise_w)
    kappa = gain_now * model.row_norm(delta) ** 2  # h * d^2: the local free-space constant
    a = need / (params.full_power_received_w * kappa)
    best = best_position(state.target, fbs, a, params)
    # Hopeless (best position beyond even the full-power radar range): the UAV holds, radar at full
    # power, or comes back to the edge of its range, instead of chasing the FBS.
    reach = model.radar_range(np.zeros(len(a)), state.rcs, params)
    hopeless = ~System(params, channel).in_radar_range(model.target_distance(best, state.target), reach)
    best[hopeless] = within_reach(state.position[hopeless], state.target[hopeless], reach[hopeless])

    score = _scorer(state, fbs, need, params, channel)
    position = _clear_move(state, state.position + damping * (best - state.position), sensor, params, score)
    gamma, short = least_gamma(position, fbs, need, state, params, channel)
    gamma[hopeless] = 0.0
    short |= hopeless
    moved = np.any(position != state.position, axis=1)
    return BestResponse(position, gamma, best, need, moved, short)


def _clear_move(state: UavState, wanted: Array, sensor: ProximitySensor, params: Params, score: Scorer) -> Array:
    """Where each UAV goes towards ``wanted`` [m] keeping d_g from every sensed neighbour's current position;
    a blocked UAV takes the best free alternative by ``score`` (docs/djrc_plus.md)."""
    d_g = params.d_g_m
    position = wanted.copy()
    blocked = np.any(wanted != state.position, axis=1)  # a UAV that stays is clear: C3 holds now
    distance, neighbour = sensor.nearest(wanted[blocked], state.ids[blocked], d_g)
    close = distance < separation_limit(d_g)  # C3 with its tolerance (System.separated)
    blocked[blocked] = close
    if not blocked.any():
        return position
    neighbour = neighbour[close]
    rows = np.flatnonzero(blocked)
    here, goal = state.position[rows], wanted[rows]
    with np.errstate(invalid="ignore", divide="ignore"):
        away = (goal - neighbour) / model.row_norm(goal - neighbour)[:, None]
        way = goal - here
        way[:, 2] = 0.0
        along = way / model.row_norm(way)[:, None]
    across = np.column_stack([-along[:, 1], along[:, 0], np.zeros(len(rows))])
    reach = d_g * (1.0 + CLEARANCE_SLACK)
    steps = np.array([-2.0, -1.0, 1.0, 2.0])[:, None, None] * reach
    options = [
        (neighbour + reach * away)[None],
        (0.5 * (here + goal))[None],
        # one or two d_g along or across the way, in the order (-2 along, -2 across, -1 along, ...)
        (goal + steps[:, None] * np.stack([along, across])[None]).reshape(-1, len(rows), 3),
        # Sliding round the neighbour: its contact circle turned either way from the pushed-off point.
        neighbour + reach * _turned_by(away, SLIDE_ANGLES),
    ]
    candidate = np.concatenate(options).reshape(-1, 3)
    candidate = _in_bounds(candidate, np.tile(here[:, 2], len(candidate) // len(rows)), params)
    stay = score(here, rows)
    # Concessions are sensed with the moves; a UAV takes one only if no free move beats staying.
    giving, offer, offer_floor = _concession_points(here, goal, neighbour, stay, params)
    (moves, where), (gives, room) = _best_free(
        state, rows, [(candidate, np.arange(len(rows)), stay), (offer, giving, offer_floor)], sensor, params, score
    )
    position[rows] = np.where(moves[:, None], where, here)
    gives &= ~moves[giving]
    position[rows[giving[gives]]] = room[gives]
    return position


def _concession_points(
    here: Array, goal: Array, neighbour: Array, stay: Array, params: Params
) -> tuple[Rows, Array, Array]:
    """The room blocked UAVs (at ``here``, wanting ``goal``, blocked by ``neighbour``, (K, 3) [m]; radar SNR
    ``stay`` (K,)) may make for their blocker (docs/djrc_plus.md, clustered layouts): the indices (E,) of
    those that may give way, their points (5 E, 3) [m], option-major, and their SNR floors (E,)."""
    d_g = params.d_g_m
    giving = np.flatnonzero((_flat_norm(here - goal) < 0.5 * d_g * (1.0 - 1e-3)) & (stay >= params.snr_min))
    here, goal, neighbour = here[giving], goal[giving], neighbour[giving]
    with np.errstate(invalid="ignore", divide="ignore"):
        away = (here - neighbour) / _flat_norm(here - neighbour)[:, None]
    away[:, 2] = 0.0
    turns = (0.0, *SLIDE_ANGLES)
    points = (goal + 0.5 * d_g * (1.0 + CLEARANCE_SLACK) * _turned_by(away, turns)).reshape(-1, 3)
    points = _in_bounds(points, np.tile(here[:, 2], len(turns)), params)
    floor = np.maximum(params.snr_min * (1.0 - 1e-12), stay[giving] * 10.0 ** (-CONCESSION_DB / 10.0))
    return giving, points, floor


def _flat_norm(vectors: Array) -> Array:
    """Horizontal lengths of ``vectors`` (K, 3) [m]."""
    return np.hypot(vectors[:, 0], vectors[:, 1])


def _best_free(
    state: UavState, rows: Rows, groups: list[tuple[Array, Rows, Array]], sensor: Sensor, params: Params, score: Scorer
) -> list[tuple[Mask, Array]]:
    """For each group ``(candidate (n E, 3) [m] option-major, NaN rows none; who (E,); floor (E,))`` each UAV
    ``rows[who]``'s highest-``score`` free alternative above its floor (first of equals): whether any, where [m]."""
    d_g = params.d_g_m
    owner = np.concatenate([np.tile(who, len(c) // max(len(who), 1)) for c, who, _ in groups])
    floor = np.concatenate([np.tile(f, len(c) // max(len(who), 1)) for c, who, f in groups])
    points = np.concatenate([c for c, _, _ in groups])
    ok = np.all(np.isfinite(points), axis=1)
    value = np.full(len(points), -np.inf)
    value[ok] = score(points[ok], rows[owner[ok]])
    ok &= value > floor
    ok[ok] = sensor.clearance(points[ok], state.ids[rows[owner[ok]]], d_g) >= separation_limit(d_g)
    value = np.where(ok, value, -np.inf)
    out, start = [], 0
    for c, who, _ in groups:  # a fixed handful of groups
        k, n = len(who), len(c) // max(len(who), 1)
        v = value[start : start + len(c)].reshape(n, k)
        pick, column = np.argmax(v, axis=0) if n else np.zeros(k, dtype=np.intp), np.arange(k)
        found = v[pick, column] > -np.inf if n else np.zeros(k, dtype=bool)
        out.append((found, c.reshape(n, k, 3)[pick, column] if n else np.zeros((k, 3))))
        start += len(c)
    return out


@cache
def _cos_sin(angles: tuple[float, ...]) -> tuple[Array, Array]:
    """cos and sin of ``angles`` [rad], (n, 1) each (scalar cos/sin, as the turns were taken one by one)."""
    return np.array([np.cos(a) for a in angles])[:, None], np.array([np.sin(a) for a in angles])[:, None]


def _turned_by(vectors: Array, angles: tuple[float, ...]) -> Array:
    """``vectors`` (K, 3) turned by each of ``angles`` [rad] about the vertical: (len(angles), K, 3)."""
    c, s = _cos_sin(angles)
    x, y = vectors[:, 0], vectors[:, 1]
    z = np.broadcast_to(vectors[:, 2], (len(angles), len(vectors)))
    return np.stack([c * x - s * y, s * x + c * y, z], axis=-1)


def _in_bounds(points: Array, heights: Array, params: Params) -> Array:
    """Points clipped to the area; heights outside [d_g, current] reset to the current height."""
    out = points.copy()
    out[:, 0] = np.clip(out[:, 0], params.x_min_m, params.x_max_m)
    out[:, 1] = np.clip(out[:, 1], params.y_min_m, params.y_max_m)
    bad = (out[:, 2] < params.d_g_m) | (out[:, 2] > np.maximum(heights, params.d_g_m))
    out[bad, 2] = heights[bad]
    return out


def _scorer(u: UavState, fbs: Array, need_w: Array, params: Params, channel: ChannelModel) -> Scorer:
    """``score(points, rows)``: :func:`radar_score` at ``points`` of UAVs ``rows`` of ``u`` aiming at ``need_w`` [W]."""
    empty = np.empty((0, 3))

    def score(points: Array, rows: Rows) -> Array:
        seen = UavState(empty, empty[:, 0], u.target[rows], u.rcs[rows], np.empty(0, dtype=np.intp))
        return radar_score(points, _of_rows(fbs, rows), need_w[rows], seen, params, channel)

    return score


def retry_response(
    mine: UavState, best: Array, around: Sensor, fbs: Array, need_w: Array, params: Params, channel: ChannelModel
) -> tuple[Array, Array, Mask]:
    """The retry of UAVs ``mine`` whose move was undone: towards their best positions ``best`` [m] aiming
    at ``need_w`` [W], sensing ``around``, the FBS at ``fbs`` [m]; returns position, gamma, short as :func:`respond`."""
    where = _clear_move(mine, best, around, params, _scorer(mine, fbs, need_w, params, channel))
    gamma, short = least_gamma(where, fbs, need_w, mine, params, channel)
    return where, gamma, short


class Swarms:
    """How UAVs in rows sense each other and which simultaneous moves are undone: one swarm, or
    independent layouts of ``layout_size`` UAVs each (UAV ids = rows), each seeing only itself."""

    def __init__(self, d_g: float, layout_size: int | None = None):
        self.d_g = d_g
        self.layout_size = layout_size

    def sensor(self, positions: Array, ids: Rows, present: Mask | None = None) -> ProximitySensor:
        """Sensing of the UAVs at ``positions`` (those marked ``present``, default all)."""
        if present is None:
            return ProximitySensor(positions, None if self.layout_size is None else ids, self.layout_size)
        return ProximitySensor(positions[present], ids[present], self.layout_size)

    def undo(self, position: Array, movers: Mask) -> Mask:
        """DJRC's :func:`~uavjrc.solvers.djrc_swarm.undo_close_moves`, within each layout."""
        m = self.layout_size
        if m is None:
            return undo_close_moves(position, movers, self.d_g)
        return undo_close_moves(position.reshape(-1, m, 3), movers.reshape(-1, m), self.d_g).reshape(-1)


def respond(
    u: UavState, broadcast: Broadcast, swarm: Swarms, params: Params, channel: ChannelModel, options: DjrcPlusOptions
) -> tuple[Array, Array, Mask]:
    """The UAV side of one iteration: simultaneous best responses, the C3 repair and :data:`RETRY_ROUNDS`
    retry rounds for the UAVs whose move was undone (:func:`retry_response`), sensing the UAVs that stayed
    and the movers where they went. Returns where each UAV ends [m], its gamma and whether it is short."""
    fbs = broadcast.fbs
    sensor = swarm.sensor(u.position, u.ids)
    reply = best_response(u, broadcast, sensor, params, channel, options.rate_margin, options.damping)
    position, gamma, short = reply.position, reply.gamma, reply.short
    undo = swarm.undo(position, reply.moved)
    for _ in range(RETRY_ROUNDS):  # a few sensing rounds for the UAVs whose move was undone
        if not undo.any():
            break
        position = np.where(undo[:, None], u.position, position)
        rows = np.flatnonzero(undo)
        around = UnionSensor(sensor, swarm.sensor(position, u.ids, reply.moved & ~undo))
        mine = replace(u.rows(rows), position=position[rows])
        position[rows], gamma[rows], short[rows] = retry_response(
            mine, reply.target_position[rows], around, _of_rows(fbs, rows), reply.need_w[rows], params, channel
        )
        undo = swarm.undo(position, undo)  # only the retrying UAVs may have to go back again
    if undo.any():
        rows = np.flatnonzero(undo)
        position[rows] = u.position[rows]
        gamma[rows], short[rows] = least_gamma(
            position[rows], _of_rows(fbs, rows), reply.need_w[rows], u.rows(rows), params, channel
        )
    return position, gamma, short


def _of_rows(fbs: Array, rows: Rows) -> Array:
    """The FBS position of UAVs ``rows``: the one (3,) of a swarm, or their rows of a per-row (M, 3)."""
    return fbs if fbs.ndim == 1 else fbs[rows]


__all__ = [
    "CLEARANCE_SLACK",
    "RETRY_ROUNDS",
    "BestResponse",
    "ProximitySensor",
    "Swarms",
    "UnionSensor",
    "best_position",
    "best_response",
    "least_gamma",
    "radar_score",
    "respond",
    "retry_response",
    "within_reach",
]
