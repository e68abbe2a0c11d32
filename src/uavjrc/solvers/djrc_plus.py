"""DJRC+, a distributed planner that meets every UAV's rate wherever it can (docs/djrc_plus.md).

It keeps DJRC's information model and machinery (start layout, neighbour
sensing, the undo of simultaneous moves that end too close, the FBS ascent)
and changes the two decisions:

* **UAV best response** (:func:`best_response`). From its own state and the
  FBS broadcast, each UAV solves its own small problem exactly: maximise its
  radar SNR eta_m over its position and gamma subject to r_m >= R_min (times a
  small margin) at the broadcast interference. For a fixed received power the
  least gamma is ``a d_mh^2``, so the UAV maximises
  ``(1 - a d_mh^2) / d_mn^4``: its optimum lies in the vertical plane through
  its target and the FBS, either on the target-FBS line (closed form) or on
  one of the height bounds d_g and H_FBS - d_h (one cubic, bisected). Every
  UAV then transmits exactly the power R_min needs, so a satisfied UAV gives
  its slack back to the radar and stops interfering more than it must.
* **A feasibility-seeking FBS** (``fbs_objective="sensing"``, see
  :mod:`uavjrc.solvers.fbs_objectives`): the FBS maximises the radar SNR the
  UAVs would have at R_min, with a barrier that keeps each one inside its
  radar range, instead of the sum rate.

Every iteration: the FBS updates from what it measures, broadcasts, every UAV
best-responds at once (a move that would end closer than d_g to a neighbour
is shortened, then undone, as in DJRC). Row m of :func:`best_response`
depends on row m, the broadcast and the neighbour sensing only, so the step is
O(M) numpy plus k-d tree queries, with no loop over UAVs. The answer is the
best feasible iterate (audited as every answer is).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from ..core import model
from ..core.channel import ChannelModel, maps_batches
from ..core.model import dot, norm
from ..core.params import Params
from ..core.system import FEASIBILITY_RTOL, check_layout_radius, close_pairs, layout_coordinates
from ..scenario.result import SolveResult
from ..scenario.scenario import Scenario
from . import register
from .common import FbsOptions, Style, start_positions
from .djrc import DJRC, Broadcast, KdTreeSensor, SwarmState, Totals, UavState, measure, totals, undo_close_moves
from .fbs import FbsBounds, FbsOutcome, LayoutRows, optimise_fbs, optimise_fbs_batch
from .fbs_objectives import DIMENSIONLESS_TOL, FbsObjectiveName, FbsView, Sensing, batch_capable, common_power_w

Array = NDArray[np.float64]
#: Rounds of the smallest-enclosing-circle approximation of the FBS start candidates.
ENCLOSING_ROUNDS = 64
#: Sensing rounds within one iteration for UAVs whose simultaneous move had to be undone.
RETRY_ROUNDS = 3
#: A move is pushed this fraction beyond d_g from the neighbour it would hit, against rounding.
CLEARANCE_SLACK = 1e-6
#: Turns [rad] of the pushed-off point round the blocking neighbour that a blocked UAV also scores.
SLIDE_ANGLES = tuple(np.deg2rad(a) for a in (-60.0, -30.0, 30.0, 60.0))
#: Rounds of the start's spreading of crowded targets (each O(M log M)); what is left is layered as in DJRC.
SPREAD_ROUNDS = 50


class DjrcPlusOptions(FbsOptions):
    """DJRC+ options (defaults chosen here, see docs/djrc_plus.md)."""

    max_iter: int = Field(200, ge=0, description="most outer iterations")
    rate_margin: float = Field(1e-3, ge=0, lt=1, description="UAVs aim at SINR (1 + this) times the R_min SINR")
    damping: float = Field(1.0, gt=0, le=1, description="share of the way to its best position a UAV moves")
    settle_m: float = Field(0.01, gt=0, description="stop when no UAV and not the FBS moved more than this [m]")
    patience: int = Field(10, ge=1, description="stop when the best feasible objective has not risen for this long")
    stall_rtol: float = Field(1e-6, ge=0, description="a rise smaller than this share does not count")
    fbs_start: Literal["predicted", "centroid"] = Field(
        "predicted", description="FBS start: the best predicted candidate, or eq. (15)'s target centroid"
    )
    fbs_starts: int = Field(
        8, ge=0, description="FBS start candidates above the most central targets, besides eq. (15)'s centroid"
    )
    fbs_polish: int = Field(4, ge=1, description="how many of the best-scored FBS starts are improved")
    fbs_start_steps: int = Field(20, ge=0, description="ascent steps of the predicted objective per FBS start")
    fbs_objective: FbsObjectiveName = Field(
        "sensing", description="what the FBS maximises: sensing (default), sum_rate (P2), max_min_rate, least_power"
    )
    history: Literal["auto", "full", "totals"] = Field(
        "auto", description="per-iteration record: full state, totals only, or auto (full up to 1000 UAVs)"
    )
    start: Literal["spread", "layers"] = Field(
        "spread",
        description="UAVs of targets closer than d_g start pushed apart at height d_g (spread) or stacked as in DJRC",
    )


@dataclass(frozen=True)
class BestResponse:
    """Outcome of :func:`best_response` (rows as in :class:`~uavjrc.solvers.djrc.UavState`).

    ``position`` is where each UAV goes, ``gamma`` the power split it then
    uses, ``target_position`` its unconstrained best position, ``need_w`` the
    received power it aims at [W], ``short`` marks UAVs that cannot meet
    R_min inside their radar range there.
    """

    position: Array
    gamma: Array
    target_position: Array
    need_w: Array
    moved: NDArray[np.bool_]
    short: NDArray[np.bool_]


class ProximitySensor(KdTreeSensor):
    """DJRC's neighbour sensing, plus where the nearest sensed neighbour is.

    ``ids`` names the UAV at each of ``positions`` (default: its row), so a
    sensor may hold part of the swarm. With ``layout_size`` the UAVs are those
    of several independent layouts of that many UAVs each, numbered row-major
    over all of them (UAV ``id`` in layout ``id // layout_size``), and each
    point senses its owner's layout only: one k-d tree in which the layouts lie
    far apart (:func:`~uavjrc.core.system.layout_coordinates`), with the distances,
    to the bit, of a tree of each layout alone.
    """

    def __init__(self, positions: Array, ids: NDArray[np.intp] | None = None, layout_size: int | None = None):
        self._positions = positions
        self._ids = np.arange(len(positions)) if ids is None else ids
        self._layout_size = layout_size
        super().__init__(positions if layout_size is None else layout_coordinates(positions, self._ids // layout_size))

    def clearance(self, points: Array, owners: NDArray[np.intp], radius: float) -> Array:
        return self.nearest(points, owners, radius)[0]

    def nearest(self, points: Array, owners: NDArray[np.intp], radius: float) -> tuple[Array, Array]:
        """Distance [m] and position (M, 3) of the nearest other UAV within ``radius`` (inf / nan beyond)."""
        where = np.full((len(points), 3), np.nan)
        if self._tree.n == 0 or len(points) == 0:
            return np.full(len(points), np.inf), where
        if self._layout_size is not None:
            check_layout_radius(radius)
            points = layout_coordinates(points, owners // self._layout_size)
        dist, idx = self._tree.query(points, k=min(2, self._tree.n), distance_upper_bound=radius)
        dist, idx = dist.reshape(len(points), -1), idx.reshape(len(points), -1)
        found = np.isfinite(dist)
        who = np.where(found, self._ids[np.minimum(idx, self._tree.n - 1)], -1)
        mine = who == owners[:, None]
        dist = np.where(mine, np.inf, dist)
        pick = np.argmin(dist, axis=1)
        rows = np.arange(len(points))
        d = dist[rows, pick]
        hit = np.isfinite(d)
        where[hit] = self._positions[np.minimum(idx[rows, pick], self._tree.n - 1)[hit]]
        return d, where


class UnionSensor:
    """Sensing of two groups of UAVs at once (the nearest neighbour in either)."""

    def __init__(self, first: ProximitySensor, second: ProximitySensor):
        self.sensors = (first, second)

    def clearance(self, points: Array, owners: NDArray[np.intp], radius: float) -> Array:
        return self.nearest(points, owners, radius)[0]

    def nearest(self, points: Array, owners: NDArray[np.intp], radius: float) -> tuple[Array, Array]:
        (d1, w1), (d2, w2) = (s.nearest(points, owners, radius) for s in self.sensors)
        second = d2 < d1
        return np.where(second, d2, d1), np.where(second[:, None], w2, w1)


# --- the UAV's own problem ----------------------------------------------------------------


def _on_height(a: Array, x_fbs: Array, z_fbs: Array, height: Array) -> Array:
    """Best horizontal offset x in [0, X] from the target at height c (closed form).

    Maximises ``(1 - a ((X - x)^2 + e^2)) / (x^2 + c^2)^2`` (e = Z - c). The
    derivative has the sign of ``a P(x)`` with the monic cubic
    ``P = x^3 - 3 X x^2 + (2 X^2 + 2 e^2 - c^2 - 2 / a) x + X c^2``. P(0) > 0
    and, whenever gamma < 1 is possible below the FBS (a e^2 < 1), P(X) < 0,
    so P has three real roots (one below 0, one in (0, X), one above X) and
    the maximiser is the middle one, from the trigonometric formula.
    """
    e2 = (z_fbs - height) ** 2
    c2 = height**2
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        linear = 2.0 * x_fbs**2 + 2.0 * e2 - c2 - 2.0 / a
        # x = t + X turns P into t^3 + p t + q.
        p = linear - 3.0 * x_fbs**2
        q = -2.0 * x_fbs**3 + x_fbs * linear + x_fbs * c2
        radius = 2.0 * np.sqrt(np.maximum(-p / 3.0, 0.0))
        cosine = np.clip(1.5 * q / p * np.sqrt(-3.0 / p), -1.0, 1.0)
        middle = radius * np.cos(np.arccos(cosine) / 3.0 - 2.0 * np.pi / 3.0) + x_fbs  # k = 1: the middle root
    return np.clip(np.where((a > 0) & np.isfinite(middle), middle, 0.0), 0.0, x_fbs)


def bisect_on_height(a: Array, x_fbs: Array, z_fbs: Array, height: Array, steps: int = 60) -> Array:
    """The same maximiser as :func:`_on_height` by bisection on the sign of the derivative (a cross-check)."""
    e2 = (z_fbs - height) ** 2
    c2 = height**2
    lo, hi = np.zeros_like(a), x_fbs.copy()
    for _ in range(steps):  # bisection steps, every UAV at once
        mid = 0.5 * (lo + hi)
        up = a * (x_fbs - mid) * (mid * mid + c2) - 2.0 * mid * (1.0 - a * ((x_fbs - mid) ** 2 + e2)) > 0
        lo, hi = np.where(up, mid, lo), np.where(up, hi, mid)
    return 0.5 * (lo + hi)


def best_position(state: UavState, fbs: Array, a: Array, params: Params) -> Array:
    """Each UAV's position maximising ``(1 - a d_mh^2) / d_mn^4`` at height d_g.

    ``fbs`` is the FBS position (3,) [m], or one per row (M, 3) (a batch of layouts).

    UAVs fly at d_g, the lowest height the optimum allows (a higher UAV is
    farther from its target and, because the FBS must fly d_h above the
    highest UAV, lifts the FBS away from everyone). At a fixed height the
    maximiser lies on the horizontal line from above the target towards
    the FBS (both distances shrink towards it), where one cubic is bisected.
    """
    return _best_on_ground(state.target, fbs, a, params)


def _best_on_ground(target: Array, fbs: Array, a: Array, params: Params) -> Array:
    """:func:`best_position` for UAVs of targets ``target`` (M, 2) [m], the FBS (3,) or per row (M, 3) [m]."""
    offset = fbs[..., :2] - target
    x_fbs = np.sqrt(np.einsum("ij,ij->i", offset, offset))
    with np.errstate(invalid="ignore", divide="ignore"):
        direction = np.where(x_fbs[:, None] > 0, offset / x_fbs[:, None], np.array([1.0, 0.0]))
    height = np.full(len(a), params.d_g_m)
    x = _on_height(a, x_fbs, np.broadcast_to(fbs[..., 2], a.shape), height)
    return np.column_stack([target + x[:, None] * direction, height])


def within_reach(position: Array, target: Array, reach: Array) -> Array:
    """``position`` (K, 3) [m], or where the line from it to above the target crosses the range ``reach`` [m].

    A UAV outside its full-power radar range (pushed out, or left behind by the FBS) comes back to the
    edge instead of holding where no gamma can hold C1.
    """
    offset = position[:, :2] - target
    flat = model.row_norm(np.column_stack([offset, np.zeros(len(offset))]))
    ground = np.sqrt(np.maximum(reach**2 - position[:, 2] ** 2, 0.0)) * (1.0 - 10 * CLEARANCE_SLACK)
    with np.errstate(invalid="ignore", divide="ignore"):
        shrink = np.where(flat > ground, ground / flat, 1.0)
    return np.column_stack([target + offset * shrink[:, None], position[:, 2]])


def radar_score(
    points: Array, fbs: Array, need_w: Array, state: UavState, params: Params, channel: ChannelModel
) -> Array:
    """eta_m a UAV would have at ``points`` with the least gamma that gives received power ``need_w`` there.

    -inf beyond the full-power radar range, where no gamma holds C1: a UAV never chooses such a point.
    """
    gamma = need_w / (params.full_power_received_w * channel.gain(points - fbs, params))
    dist = model.target_distance(points, state.target)
    snr = model.radar_snr(gamma, dist, state.rcs, params)
    return np.where(dist <= model.radar_range(np.zeros(len(dist)), state.rcs, params), snr, -np.inf)


def least_gamma(
    position: Array, fbs: Array, need_w: Array, state: UavState, params: Params, channel: ChannelModel
) -> tuple[Array, NDArray[np.bool_]]:
    """Least gamma giving received power ``need_w`` [W] at ``position`` (M, 3) [m], capped by C1 and [0, 1].

    Returns
    -------
    gamma : ndarray (M,)
        The power split each UAV uses there.
    short : ndarray (M,) of bool
        UAVs whose C1 cap is below what R_min needs there.
    """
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
    """Every UAV's best response to the broadcast, row-wise (row m sees row m, the broadcast, its sensing).

    The UAV aims at the received power ``Psi (1 + rate_margin) (I_m + N)``,
    with I_m the broadcast total minus its own contribution; fits the channel
    locally as ``h = kappa / d^2`` (exact for the paper's channel); moves
    ``damping`` of the way to its best position -- pushed off the nearest
    neighbour, or half way, or not at all, where the sensing finds another
    UAV closer than d_g -- and takes the least gamma that gives that power
    there with the true channel.
    """
    fbs = broadcast.fbs
    gain_now = channel.gain(state.position - fbs, params)
    received = state.gamma * params.full_power_received_w * gain_now
    interference = np.maximum(broadcast.total_received_w - received, 0.0)
    need = params.sinr_min * (1.0 + rate_margin) * (interference + params.comm_noise_w)
    kappa = gain_now * model.row_norm(state.position - fbs) ** 2  # h * d^2: the local free-space constant
    a = need / (params.full_power_received_w * kappa)
    best = best_position(state, fbs, a, params)
    # Hopeless: the best position lies beyond even the full-power radar range (C1 cannot hold there for
    # any gamma). Such a UAV holds, radar at full power, instead of chasing the FBS (and crowding every
    # other hopeless UAV onto the ring around it where R_min is reachable).
    reach = model.radar_range(np.zeros(len(a)), state.rcs, params)
    hopeless = model.target_distance(best, state.target) > reach
    best[hopeless] = within_reach(state.position[hopeless], state.target[hopeless], reach[hopeless])

    def score(points: Array, rows: NDArray[np.intp]) -> Array:
        return radar_score(points, _of_rows(fbs, rows), need[rows], _rows(state, rows), params, channel)

    position = _clear_move(state, state.position + damping * (best - state.position), sensor, params, score)
    gamma, short = least_gamma(position, fbs, need, state, params, channel)
    gamma[hopeless] = 0.0
    short |= hopeless
    moved = np.any(position != state.position, axis=1)
    return BestResponse(position, gamma, best, need, moved, short)


def _clear_move(
    state: UavState,
    wanted: Array,
    sensor: ProximitySensor,
    params: Params,
    score: Callable[[Array, NDArray[np.intp]], Array],
) -> Array:
    """Where each UAV goes towards ``wanted`` keeping d_g from every sensed neighbour's current position.

    A UAV whose wanted point is free goes there. A blocked one scores a
    fixed set of alternatives -- pushed off its nearest neighbour, one or two
    d_g along or across its way, half way, or staying -- with ``score(points,
    rows)`` and takes the best free one (staying is always free: C3 holds now).
    """
    d_g = params.d_g_m
    position = wanted.copy()
    blocked = np.any(wanted != state.position, axis=1)  # a UAV that stays is clear: C3 holds now
    distance, neighbour = sensor.nearest(wanted[blocked], state.ids[blocked], d_g)
    blocked[blocked] = distance < d_g
    if not blocked.any():
        return position
    neighbour = neighbour[distance < d_g]
    rows = np.flatnonzero(blocked)
    here, goal = state.position[rows], wanted[rows]
    with np.errstate(invalid="ignore", divide="ignore"):
        away = (goal - neighbour) / model.row_norm(goal - neighbour)[:, None]
        way = goal - here
        way[:, 2] = 0.0
        along = way / model.row_norm(way)[:, None]
    across = np.column_stack([-along[:, 1], along[:, 0], np.zeros(len(rows))])
    reach = d_g * (1.0 + CLEARANCE_SLACK)
    options = [neighbour + reach * away, 0.5 * (here + goal)]
    options += [goal + k * reach * d for k in (-2, -1, 1, 2) for d in (along, across)]
    # Sliding round the neighbour: its contact circle turned either way from the pushed-off point.
    options += [neighbour + reach * _turned(away, angle) for angle in SLIDE_ANGLES]
    n_options = len(options)
    # Every alternative of every blocked UAV at once (option-major); a scan of the options in order
    # that keeps a free one when it beats the best so far ends at the first free maximum above staying.
    candidate = _in_bounds(np.concatenate(options), np.tile(here[:, 2], n_options), params)
    owner = np.tile(rows, n_options)
    ok = np.all(np.isfinite(candidate), axis=1)
    value = np.full(len(candidate), -np.inf)
    value[ok] = score(candidate[ok], owner[ok])
    ok &= value > np.tile(score(here, rows), n_options)
    ok[ok] = sensor.clearance(candidate[ok], state.ids[owner[ok]], d_g) >= d_g
    value = np.where(ok, value, -np.inf).reshape(n_options, len(rows))
    pick, column = np.argmax(value, axis=0), np.arange(len(rows))
    moves = value[pick, column] > -np.inf
    position[rows] = np.where(moves[:, None], candidate.reshape(n_options, len(rows), 3)[pick, column], here)
    return position


def _turned(vectors: Array, angle: float) -> Array:
    """``vectors`` (K, 3) turned by ``angle`` [rad] about the vertical."""
    c, s = np.cos(angle), np.sin(angle)
    return np.column_stack(
        [c * vectors[:, 0] - s * vectors[:, 1], s * vectors[:, 0] + c * vectors[:, 1], vectors[:, 2]]
    )


def _in_bounds(points: Array, heights: Array, params: Params) -> Array:
    """Points clipped to the area; heights outside [d_g, current] reset to the current height."""
    out = points.copy()
    out[:, 0] = np.clip(out[:, 0], params.x_min_m, params.x_max_m)
    out[:, 1] = np.clip(out[:, 1], params.y_min_m, params.y_max_m)
    bad = (out[:, 2] < params.d_g_m) | (out[:, 2] > np.maximum(heights, params.d_g_m))
    out[bad, 2] = heights[bad]
    return out


# --- where the UAVs and the FBS start ---------------------------------------------------


def spread_start(targets: Array, params: Params, rounds: int = SPREAD_ROUNDS) -> tuple[Array, list[int]]:
    """Start positions (M, 3) [m] at height d_g, UAVs of targets closer than d_g pushed apart horizontally.

    Each round, every pair closer than d_g is pushed apart along its line,
    each UAV by half the shortfall (a pair of coincident targets along x),
    and the points are clipped to the area: a lone pair ends d_g apart about
    its midpoint, the split the optimum makes between two victims of equal
    weight (DJRC's stacked start gave the upper UAV the whole way, 0.1-0.4 dB
    on clustered layouts; docs/djrc_plus.md). Pairs still too close after
    ``rounds`` rounds are layered as DJRC layers them (:func:`start_positions`);
    the UAVs that even that cannot separate are returned. O(rounds M log M).
    """
    xy = targets.astype(float).copy()
    reach = params.d_g_m * (1.0 + 10 * CLEARANCE_SLACK)
    lo, hi = np.array([params.x_min_m, params.y_min_m]), np.array([params.x_max_m, params.y_max_m])
    for _ in range(rounds):  # a fixed handful of vectorised rounds
        pairs, dist = close_pairs(xy, params.d_g_m)
        if not len(pairs):
            break
        i, j = pairs.T
        with np.errstate(invalid="ignore", divide="ignore"):
            unit = (xy[i] - xy[j]) / dist[:, None]
        unit[dist == 0] = (1.0, 0.0)
        push = 0.5 * (reach - dist)[:, None] * unit
        shift = np.zeros_like(xy)
        np.add.at(shift, i, push)
        np.add.at(shift, j, -push)
        xy = np.clip(xy + shift, lo, hi)
    return start_positions(xy, params)


def enclosing_centre(points: Array, rounds: int = ENCLOSING_ROUNDS) -> Array:
    """Approximate centre of the smallest circle around ``points`` (..., M, 2) [m] (Badoiu-Clarkson).

    Each round steps 1/(k+1) of the way towards the farthest point: O(M) per
    round, within about R / sqrt(rounds) of the true centre. A leading
    layout axis gives one centre per layout, each with the bits it has alone.
    """
    centre = points.mean(axis=-2)
    flat = points.reshape(-1, 2)
    for k in range(1, rounds + 1):  # fixed rounds, each one O(M) reduction
        offset = flat - np.repeat(centre.reshape(-1, 2), points.shape[-2], axis=0)
        far_index = np.argmax(np.einsum("ij,ij->i", offset, offset).reshape(points.shape[:-1]), axis=-1)
        far = np.take_along_axis(points, far_index[..., None, None], axis=-2)[..., 0, :]
        centre = centre + (far - centre) / (k + 1)
    return centre


def fbs_candidates(targets: Array, fbs: Array, count: int) -> Array:
    """FBS start candidates (..., C, 3) at the height of ``fbs`` (..., 3) [m], for ``targets`` (..., M, 2) [m].

    Eq. (15)'s centroid ``fbs``; the centre of the smallest circle around the
    targets (where the farthest targets are equally far, the shape of the
    optimum when radar range binds); and the points above the ``count``
    targets nearest the centroid (the optimum often serves one target from
    right above it).
    """
    offset = (targets - fbs[..., None, :2]).reshape(-1, 2)
    distance = model.row_norm(np.column_stack([offset, np.zeros(len(offset))])).reshape(targets.shape[:-1])
    order = np.argsort(distance, axis=-1)[..., :count]
    hubs = np.take_along_axis(targets, order[..., None], axis=-2)
    ground = np.concatenate([fbs[..., None, :2], enclosing_centre(targets)[..., None, :], hubs], axis=-2)
    height = np.broadcast_to(fbs[..., None, 2:], (*ground.shape[:-1], 1))
    return np.concatenate([ground, height], axis=-1)


def plus_start(targets: Array, params: Params, options: DjrcPlusOptions) -> tuple[Array, list[int]]:
    """DJRC+'s start positions [m] and the UAVs left in breach of C3: option ``start``
    (:func:`spread_start`, or DJRC's layers :func:`~uavjrc.solvers.common.start_positions`)."""
    if options.start == "layers":
        return start_positions(targets, params)
    return spread_start(targets, params)


class PredictedSensing(LayoutRows):
    """The ``sensing`` objective at the UAVs' predicted best responses: what the FBS expects to get.

    For an FBS at L every UAV is placed where :func:`best_position` puts it
    at the common power P*; the value is :class:`~uavjrc.solvers.fbs_objectives.Sensing`
    there. Each UAV maximises its own radar SNR, so (envelope theorem) the
    gradient is Sensing's gradient with the UAVs held at those positions.
    ``state``'s arrays and ``fbs`` may lead with a layout axis (L, M, ...) and
    (L, 3) (``state.weight`` given): a :class:`~uavjrc.solvers.fbs.BatchFbsObjective`.
    """

    per_layout = ("position", "gamma", "target", "rcs", "weights", "a", "scale")

    def __init__(self, state: UavState, fbs: Array, params: Params, channel: ChannelModel):
        self.position, self.gamma, self.target, self.rcs = state.position, state.gamma, state.target, state.rcs
        self.weights = state.weights()
        self.need_w = common_power_w(state.position.shape[-2], params)
        delta = state.position - fbs[..., None, :]
        kappa = channel.gain(delta, params) * model.row_norm(delta) ** 2
        self.a = self.need_w / (params.full_power_received_w * kappa)
        dist = model.target_distance(state.position, state.target)
        self.scale = model.scalar(dot(self.weights, model.radar_snr(np.zeros(dist.shape), dist, state.rcs, params)))
        self.params = params
        self.channel = channel
        self.evaluations = 0

    def _at(self, fbs: Array) -> Sensing:
        m = self.position.shape[-2]
        fbs_rows = np.repeat(fbs.reshape(-1, 3), m, axis=0)  # every UAV row with its layout's FBS
        where = _best_on_ground(self.target.reshape(-1, 2), fbs_rows, self.a.reshape(-1), self.params)
        view = FbsView(self.position, self.gamma, fbs, self.target, self.rcs, self.weights)
        return Sensing.at(where.reshape(self.position.shape), self.need_w, view, self.params, self.channel, self.scale)

    def value(self, fbs: Array) -> float | Array:
        self.evaluations += 1
        return self._at(fbs).value(fbs)

    def value_and_grad(self, fbs: Array) -> tuple[float | Array, Array]:
        self.evaluations += 1
        return self._at(fbs).value_and_grad(fbs)


class _LayoutByLayout:
    """A channel model that maps only one layout's offsets (M, 3), seen as a batched one: layout by layout.

    For models without ``batched = True`` (see :class:`~uavjrc.core.channel.ChannelModel`), where a
    batch of FBS start candidates needs gains of offsets (L, M, 3): each layout's gains are then
    the model's own, computed alone.
    """

    batched = True

    def __init__(self, channel: ChannelModel):
        self.channel = channel
        self.name = channel.name

    def gain(self, delta: Array, params: Params) -> Array:
        if delta.ndim < 3:
            return self.channel.gain(delta, params)
        layouts = delta.reshape(-1, *delta.shape[-2:])
        return np.stack([self.channel.gain(d, params) for d in layouts]).reshape(delta.shape[:-1])

    def gain_grad(self, delta: Array, params: Params) -> tuple[Array, Array]:
        if delta.ndim < 3:
            return self.channel.gain_grad(delta, params)
        parts = [self.channel.gain_grad(d, params) for d in delta.reshape(-1, *delta.shape[-2:])]
        gain = np.stack([h for h, _ in parts]).reshape(delta.shape[:-1])
        return gain, np.stack([g for _, g in parts]).reshape(delta.shape)


def choose_start(state: UavState, fbs: Array, params: Params, channel: ChannelModel, options: DjrcPlusOptions) -> Array:
    """Where the FBS starts: the best of eq. (15)'s centroid and points above the most central targets.

    Every candidate (at the lowest FBS height the UAVs' start allows) is
    scored by :class:`PredictedSensing`; the ``fbs_polish`` best are improved
    by a short ascent of it, and the highest predicted value wins (the first
    of equals, in order of score). O((candidates + polish x steps) M).
    ``state``'s arrays and ``fbs`` may lead with a layout axis (L, M, ...)
    and (L, 3): every layout's candidates are scored, and polished, in one
    batch, each with the bits it gets alone.
    """
    if not maps_batches(channel):
        channel = _LayoutByLayout(channel)
    if state.position.ndim == 2:
        layouts = UavState(*(x[None] for x in (state.position, state.gamma, state.target, state.rcs, state.ids)))
        return choose_start(replace(layouts, weight=state.weights()[None]), fbs[None], params, channel, options)[0]
    floor = FbsBounds.for_uavs(state.position, params).lo[:, 2]
    candidates = fbs_candidates(state.target, fbs, options.fbs_starts)  # (L, C, 3): a fixed handful each
    candidates[..., 2] = floor[:, None]
    n_layouts, n_candidates = candidates.shape[:2]
    repeated = UavState(
        *(
            np.repeat(x, n_candidates, axis=0)
            for x in (state.position, state.gamma, state.target, state.rcs, state.ids)
        ),
        np.repeat(state.weights(), n_candidates, axis=0),
    )
    starts = candidates.reshape(-1, 3)
    predicted = PredictedSensing(repeated, starts, params, channel)  # one problem per candidate
    scores = predicted.value(starts).reshape(n_layouts, n_candidates)
    order = np.argsort(scores, axis=1)[:, ::-1][:, : options.fbs_polish]  # the few most promising, O(steps M) each
    chosen = (np.arange(n_layouts)[:, None] * n_candidates + order).reshape(-1)
    out = optimise_fbs_batch(
        starts[chosen],
        repeated.position[chosen],
        repeated.gamma[chosen],
        params,
        channel,
        max_steps=options.fbs_start_steps,
        rule=options.step_rule(),
        tol=options.fbs_tol * DIMENSIONLESS_TOL,
        objective=predicted.take(chosen),
    )
    value = out.value.reshape(order.shape)
    value = np.where(np.isnan(value), -np.inf, value)  # a NaN never wins
    rows, pick = np.arange(n_layouts), np.argmax(value, axis=1)
    won = value[rows, pick] > -np.inf
    return np.where(won[:, None], out.fbs.reshape(*order.shape, 3)[rows, pick], fbs)


# --- the swarm ----------------------------------------------------------------------------


def _rows(u: UavState, rows: NDArray[np.intp]) -> UavState:
    """The UAVs ``rows`` only (their own rows of every array)."""
    weight = None if u.weight is None else u.weight[rows]
    return UavState(u.position[rows], u.gamma[rows], u.target[rows], u.rcs[rows], u.ids[rows], weight)


def retry_response(
    mine: UavState,
    best: Array,
    around: ProximitySensor | UnionSensor,
    fbs: Array,
    need_w: Array,
    params: Params,
    channel: ChannelModel,
) -> tuple[Array, Array, NDArray[np.bool_]]:
    """The retry of UAVs whose move was undone, row-wise (row m sees row m, the broadcast and its sensing).

    Parameters
    ----------
    mine : UavState
        The retrying UAVs, at the positions they went back to [m].
    best : ndarray (K, 3)
        Their best positions of this iteration (``BestResponse.target_position``) [m].
    around : ProximitySensor or UnionSensor
        What they sense: every UAV where the iteration began, and the movers that kept their move.
    fbs : ndarray (3,)
        The broadcast FBS position [m].
    need_w : ndarray (K,)
        The received power each aims at (``BestResponse.need_w``) [W].
    params, channel
        The system.

    Returns
    -------
    position : ndarray (K, 3)
        Where each goes [m] (its current position if no alternative is free and better).
    gamma : ndarray (K,)
        Its power split there.
    short : ndarray (K,) of bool
        Whether it cannot meet R_min there inside its radar range.
    """

    def score(points: Array, sub: NDArray[np.intp]) -> Array:
        return radar_score(points, _of_rows(fbs, sub), need_w[sub], _rows(mine, sub), params, channel)

    where = _clear_move(mine, best, around, params, score)
    gamma, short = least_gamma(where, fbs, need_w, mine, params, channel)
    return where, gamma, short


@dataclass(frozen=True)
class PlusStep:
    """One DJRC+ iteration's outcome: the new state, how far things moved [m], the largest relative gamma change."""

    state: SwarmState
    uav_move_m: float
    fbs_move_m: float
    gamma_change: float = 0.0

    def settled(self, settle_m: float, rate_margin: float) -> bool:
        """Nothing moved more than ``settle_m`` and no power split changed by a tenth of the margin."""
        return max(self.uav_move_m, self.fbs_move_m) < settle_m and self.gamma_change < 0.1 * rate_margin


def fbs_update(state: SwarmState, params: Params, channel: ChannelModel, options: DjrcPlusOptions) -> FbsOutcome:
    """The FBS side of one DJRC+ iteration: its ascent of ``options.fbs_objective`` from what it knows.

    ``state`` is what the FBS knows at the start of the iteration (the UAVs'
    positions [m], power splits, targets, RCS and weights, its own position
    [m], the iteration number and its step-rule state ``fbs_trial_m`` [m]).
    At iteration 0 the FBS does not move: the UAVs answer the start first
    (the FBS's view of them is only first-order right once they sit at their
    best responses to where it is; then their own re-optimisation does not
    change the gradient). ``state`` may be DJRC's batch form (arrays (L, M, ...),
    FBS (L, 3)): then every layout's ascent runs as one batch (fields (L, ...)).
    """
    u = state.uavs
    view = FbsView(u.position, u.gamma, state.fbs, u.target, u.rcs, u.weights())
    objective, tol = options.objective(view, params, channel)
    ascend = optimise_fbs_batch if state.fbs.ndim == 2 else optimise_fbs
    return ascend(
        state.fbs,
        u.position,
        u.gamma,
        params,
        channel,
        max_steps=options.fbs_steps if state.iteration > 0 else 0,
        tol=tol,
        rule=options.step_rule(),
        trial_m=state.fbs_trial_m,
        objective=objective,
    )


def step_change(old_position: Array, old_gamma: Array, position: Array, gamma: Array) -> tuple[float, float]:
    """The largest UAV move [m] and the largest relative gamma change between two iterates (rows matched)."""
    if not len(position):
        return 0.0, 0.0
    move, change = _layout_changes(old_position, old_gamma, position, gamma, len(position))
    return float(move[0]), float(change[0])


def _layout_changes(
    old_position: Array, old_gamma: Array, position: Array, gamma: Array, m: int
) -> tuple[Array, Array]:
    """:func:`step_change` of every layout of ``m`` rows: largest move [m] and relative gamma change, each (L,)."""
    move = model.row_norm(position - old_position).reshape(-1, m)
    with np.errstate(invalid="ignore", divide="ignore"):
        change = np.where(gamma > 0, np.abs(gamma - old_gamma) / gamma, np.abs(gamma - old_gamma))
    return np.max(move, axis=1), np.max(change.reshape(-1, m), axis=1)


class Swarms:
    """How UAVs in rows sense each other and which simultaneous moves are undone, within each swarm.

    One swarm (``layout_size`` None), or independent layouts of ``layout_size``
    UAVs each, in rows (UAV ids = rows): a batch, each layout seeing only itself.
    """

    def __init__(self, d_g: float, layout_size: int | None = None):
        self.d_g = d_g
        self.layout_size = layout_size

    def sensor(
        self, positions: Array, ids: NDArray[np.intp], present: NDArray[np.bool_] | None = None
    ) -> ProximitySensor:
        """Sensing of the UAVs at ``positions`` (those marked ``present``, default all)."""
        if present is None:
            return ProximitySensor(positions, None if self.layout_size is None else ids, self.layout_size)
        return ProximitySensor(positions[present], ids[present], self.layout_size)

    def undo(self, position: Array, movers: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """DJRC's :func:`~uavjrc.solvers.djrc.undo_close_moves`, within each layout."""
        m = self.layout_size
        if m is None:
            return undo_close_moves(position, movers, self.d_g)
        return undo_close_moves(position.reshape(-1, m, 3), movers.reshape(-1, m), self.d_g).reshape(-1)


def respond(
    u: UavState,
    broadcast: Broadcast,
    swarm: Swarms,
    params: Params,
    channel: ChannelModel,
    options: DjrcPlusOptions,
) -> tuple[Array, Array, NDArray[np.bool_]]:
    """The UAV side of one iteration: simultaneous best responses, the C3 repair and the retry rounds.

    ``swarm`` says how the UAVs sense each other and which simultaneous
    moves are undone (:class:`Swarms`): for many layouts in rows,
    ``broadcast.fbs`` and ``broadcast.total_received_w`` are given per row. The UAVs whose move was
    undone get :data:`RETRY_ROUNDS` more sensing rounds: they sense the
    swarm where it now is -- the UAVs that stayed, through the iteration's
    sensor (which also still shows where the movers were: a conservative
    reading), and the movers at their new positions -- and move towards
    the same best positions (:func:`retry_response`, row-wise).

    Returns
    -------
    position : ndarray (M, 3)
        Where each UAV ends the iteration [m].
    gamma : ndarray (M,)
        Its power split there.
    short : ndarray (M,) of bool
        Whether it cannot meet R_min there inside its radar range.
    """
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
        mine = replace(_rows(u, rows), position=position[rows])
        best, need = reply.target_position[rows], reply.need_w[rows]
        position[rows], gamma[rows], short[rows] = retry_response(
            mine, best, around, _of_rows(fbs, rows), need, params, channel
        )
        undo = np.zeros(len(undo), dtype=bool)
        undo[rows] = swarm.undo(position, np.isin(np.arange(len(undo)), rows))[rows]
    if undo.any():
        rows = np.flatnonzero(undo)
        position[rows] = u.position[rows]
        gamma[rows], short[rows] = least_gamma(
            position[rows], _of_rows(fbs, rows), reply.need_w[rows], _rows(u, rows), params, channel
        )
    return position, gamma, short


def _of_rows(fbs: Array, rows: NDArray[np.intp]) -> Array:
    """The FBS position of UAVs ``rows``: the one (3,) of a swarm, or their rows of a per-row (M, 3)."""
    return fbs if fbs.ndim == 1 else fbs[rows]


def plus_step(state: SwarmState, params: Params, channel: ChannelModel, options: DjrcPlusOptions) -> PlusStep:
    """One DJRC+ iteration: FBS update from its measurements, broadcast, simultaneous best responses."""
    u = state.uavs
    fbs = fbs_update(state, params, channel, options)
    broadcast = measure(replace(state, fbs=fbs.fbs), params, channel)
    position, gamma, short = respond(u, broadcast, Swarms(params.d_g_m), params, channel, options)
    moved = np.any(position != u.position, axis=1)
    short_rows = np.flatnonzero(short)
    new = SwarmState(
        replace(u, position=position, gamma=gamma),
        fbs.fbs,
        state.iteration + 1,
        len(short_rows),
        tuple(int(k) for k in short_rows[:50]),
        int(np.count_nonzero(moved)),
        fbs.trial_m,
    )
    uav_move, gamma_change = step_change(u.position, u.gamma, position, gamma)
    return PlusStep(new, uav_move, float(np.linalg.norm(fbs.fbs - state.fbs)), gamma_change)


class KeepBest:
    """DJRC+'s FBS-side stopping state: the best feasible iterate and when the progress stalled.

    Used by :class:`DjrcPlus` and by the distributed runtime's FBS agent, each
    from what it knows (every UAV's state after an iteration).

    Parameters
    ----------
    options : DjrcPlusOptions
        ``patience`` and ``stall_rtol`` are used.
    """

    def __init__(self, options: DjrcPlusOptions):
        self.options = options
        self.best: tuple[float, Any] | None = None  # (weighted radar SNR, the caller's snapshot)
        self.improved_at = 0
        self.most_satisfied = (-1, 0)

    def keep(self, iteration: int, feasible: bool, uavs: UavState, params: Params, snapshot: Any) -> None:
        """Remember ``snapshot`` if iteration ``iteration`` is feasible and its weighted radar SNR the best so far."""
        if not feasible:
            return
        snr = model.radar_snr(uavs.gamma, model.target_distance(uavs.position, uavs.target), uavs.rcs, params)
        self.keep_value(iteration, float(dot(uavs.weights(), snr)), snapshot)

    def keep_value(self, iteration: int, value: float, snapshot: Any) -> None:
        """:meth:`keep` of a feasible iterate whose weighted radar SNR ``value`` is known."""
        if self.best is None or value > self.best[0] * (1.0 + self.options.stall_rtol):
            self.improved_at = iteration
        if self.best is None or value > self.best[0]:
            self.best = (value, snapshot)

    def stalled(self, iteration: int, n_satisfied: int) -> bool:
        """No better feasible iterate (by more than ``stall_rtol``) for ``patience`` iterations; without
        one, no more UAVs meeting R_min for three times as long."""
        o = self.options
        if self.best is not None:
            return iteration - self.improved_at >= o.patience
        if n_satisfied > self.most_satisfied[0]:
            self.most_satisfied = (n_satisfied, iteration)
        return iteration - self.most_satisfied[1] >= 3 * o.patience


# --- many layouts at once ----------------------------------------------------------------


@dataclass(frozen=True)
class LayoutIterate:
    """One batched iteration of one layout: its :class:`PlusStep`, its totals and its weighted radar SNR."""

    step: PlusStep
    totals: Totals
    value: float


def _stacked(states: list[SwarmState]) -> UavState:
    """The UAVs of equally sized layouts as one swarm of L M rows (ids: rows; weights explicit)."""
    m = len(states[0].uavs.gamma)
    return UavState(
        np.concatenate([s.uavs.position for s in states]),
        np.concatenate([s.uavs.gamma for s in states]),
        np.concatenate([s.uavs.target for s in states]),
        np.concatenate([s.uavs.rcs for s in states]),
        np.arange(m * len(states)),
        np.concatenate([s.uavs.weights() for s in states]),
    )


def _layout_axis(u: UavState, m: int) -> UavState:
    """The rows of :func:`_stacked` with a leading layout axis (L, M, ...) (views): DJRC's batch form."""
    assert u.weight is not None
    return UavState(*(x.reshape(-1, m, *x.shape[1:]) for x in (u.position, u.gamma, u.target, u.rcs, u.ids, u.weight)))


def plus_step_layouts(
    states: list[SwarmState], params: Params, channel: ChannelModel, options: DjrcPlusOptions
) -> list[LayoutIterate]:
    """One DJRC+ iteration of many layouts of M UAVs at once: ``[plus_step(s) for s in states]``, bit for bit.

    The FBS side (ascent, measurement, totals) runs on DJRC's batch form
    (L, M, ...); the UAV side (:func:`respond`) on the layouts' UAVs as the
    rows of one swarm (L M, ...), every operation row-wise, the broadcast
    repeated per row, the sensing and the undo of moves within each layout
    (:class:`Swarms`). Every per-layout reduction is taken in the same form
    as one layout's, so each layout gets the bits it would get alone. Also
    returns each layout's totals and weighted radar SNR (for :class:`KeepBest`).
    """
    m = len(states[0].uavs.gamma)
    u = _stacked(states)
    trial = np.array([s.fbs_trial_m for s in states])
    before = SwarmState(_layout_axis(u, m), np.array([s.fbs for s in states]), states[0].iteration, fbs_trial_m=trial)
    ascent = fbs_update(before, params, channel, options)
    heard = measure(replace(before, fbs=ascent.fbs), params, channel)
    broadcast = Broadcast(np.repeat(heard.fbs, m, axis=0), np.repeat(heard.total_received_w, m))
    position, gamma, short = respond(u, broadcast, Swarms(params.d_g_m, m), params, channel, options)
    uav_move, gamma_change = _layout_changes(u.position, u.gamma, position, gamma, m)
    fbs_move = norm(ascent.fbs - before.fbs)  # np.linalg.norm of each layout's shift
    moved = np.any(position != u.position, axis=1).reshape(-1, m).sum(axis=1)
    short = short.reshape(-1, m)
    n_short = short.sum(axis=1)
    after = SwarmState(_layout_axis(replace(u, position=position, gamma=gamma), m), ascent.fbs, before.iteration + 1)
    last = totals(after, params, channel)
    snr = model.radar_snr(
        after.uavs.gamma, model.target_distance(after.uavs.position, after.uavs.target), after.uavs.rcs, params
    )
    value = dot(after.uavs.weights(), snr)  # KeepBest's weights @ snr, per layout
    out = []
    for k, s in enumerate(states):
        rows = np.flatnonzero(short[k]) if n_short[k] else ()
        new = SwarmState(
            replace(s.uavs, position=after.uavs.position[k], gamma=after.uavs.gamma[k]),
            ascent.fbs[k],
            s.iteration + 1,
            int(n_short[k]),
            tuple(int(i) for i in rows[:50]),
            int(moved[k]),
            float(ascent.trial_m[k]),
        )
        step = PlusStep(new, float(uav_move[k]), float(fbs_move[k]), float(gamma_change[k]))
        out.append(LayoutIterate(step, last.layout(k), float(value[k])))
    return out


@register
class DjrcPlus(DJRC):
    """DJRC+: UAV best responses and a feasibility-seeking FBS (see the module notes).

    Parameters
    ----------
    scenario : Scenario
    options : DjrcPlusOptions
    channel : ChannelModel
    """

    name = "djrc+"
    Options = DjrcPlusOptions
    label = "DJRC+"
    style = Style("C3", "P")
    options: DjrcPlusOptions

    def __init__(self, scenario: Scenario, options: DjrcPlusOptions, channel: ChannelModel, **kwargs: Any):
        super().__init__(scenario, options, channel, **kwargs)
        self._rule = KeepBest(options)

    def start_layout(self) -> tuple[Array, list[int]]:
        """Start positions [m] and the UAVs left in breach of C3 (:func:`plus_start`)."""
        return plus_start(self.scenario.targets, self.params, self.options)

    def setup(self) -> None:
        """DJRC's start (positions, gamma = 0, eq. 15), then the FBS picks the best predicted start."""
        super().setup()
        assert self.state is not None
        if self.options.fbs_start == "centroid":
            return
        fbs = choose_start(self.state.uavs, self.state.fbs, self.params, self.channel, self.options)
        self.state = replace(self.state, fbs=fbs)

    def next(self) -> None:
        """One iteration, then stop when the swarm settles or stalls (feasible or not), or at T_m."""
        if self._at_limit():
            return
        self._advance(plus_step(self.state, self.params, self.channel, self.options))

    def _at_limit(self) -> bool:
        """Whether T_m is reached (then the run ends with ``max_iter``)."""
        assert self.state is not None
        if self.state.iteration < self.options.max_iter:
            return False
        self.status = "max_iter"
        self.message = f"T_m = {self.options.max_iter} iterations reached before the swarm settled" + (
            "; the best feasible iterate is returned"
            if self._rule.best
            else f"; {self._unsatisfied()} UAVs below R_min"
        )
        return True

    def _advance(self, step: PlusStep, last: Totals | None = None, value: float | None = None) -> None:
        """Take iteration ``step``: record it, keep it if best, stop when settled or stalled.

        ``last`` and ``value`` (its :class:`~uavjrc.solvers.djrc.Totals` and weighted radar SNR)
        are given by a batch, which computes them for all its layouts at once.
        """
        self.state = step.state
        self._record(last)
        if value is None:
            self._rule.keep(self.state.iteration, self._last.feasible, self.state.uavs, self.params, self.state)
        elif self._last.feasible:
            self._rule.keep_value(self.state.iteration, value, self.state)
        if step.settled(self.options.settle_m, self.options.rate_margin) or self._rule.stalled(
            self.state.iteration, self._last.n_satisfied
        ):
            self._settled()

    def _record(self, last: Totals | None = None) -> None:
        """Record the iterate (its totals computed here unless given)."""
        assert self.state is not None
        self._last = totals(self.state, self.params, self.channel) if last is None else last
        u = self.state.uavs
        self.history.record(
            self._last.eta_total, self._last.rate_total_bps, self._last.n_satisfied, u.position, u.gamma, self.state.fbs
        )

    def _settled(self) -> None:
        if self._rule.best is not None:
            self.status = "converged"
            self.message = (
                f"the swarm settled after {self.state.iteration} iterations; the best feasible iterate is returned"
            )
        else:
            self.status = "infeasible"
            self.message = (
                f"the swarm settled after {self.state.iteration} iterations with {self.state.n_stuck} UAVs that "
                f"cannot meet R_min within their radar range (UAVs {list(self.state.stuck)[:10]}); "
                "raise p_total_w, lower rate_min_bps, or spread the targets"
            )

    @classmethod
    def run_batch(cls, scenarios: list[Scenario], options: DjrcPlusOptions, channel: ChannelModel) -> list[SolveResult]:
        """Solve layouts of one size and parameters in lockstep: the answers of ``solve(s, "djrc+")``, bit for bit.

        Every layout starts as :meth:`setup` starts it; then all layouts
        still running take each iteration together (:func:`plus_step_layouts`),
        and a layout that has stopped is left as it is. An FBS objective or
        a channel model that is not batch-capable (``fbs_objectives.BATCHED``,
        ``ChannelModel.batched``) runs the layouts one by one.
        """
        solvers = [cls(s, options, channel) for s in scenarios]
        batched = batch_capable(options.fbs_objective, channel)
        if len(solvers) < 2 or not batched:  # nothing to share, or parts that map one layout only
            return [s.run() for s in solvers]
        # The errstate of LifecycleSolver.run: trial steps may overflow harmlessly (every answer is audited).
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            for solver in solvers:
                DJRC.setup(solver)  # the start layout and eq. (15), layout by layout (once)
            if options.fbs_start != "centroid":
                u = _stacked([s.state for s in solvers])
                starts = choose_start(
                    _layout_axis(u, len(scenarios[0].targets)),
                    np.array([s.state.fbs for s in solvers]),
                    solvers[0].params,
                    channel,
                    options,
                )
                for solver, fbs in zip(solvers, starts, strict=True):
                    solver.state = replace(solver.state, fbs=fbs)
            running = [s for s in solvers if s.has_next()]
            while running:
                due = [s for s in running if not s._at_limit()]
                if due:
                    steps = plus_step_layouts([s.state for s in due], due[0].params, channel, options)
                    for solver, it in zip(due, steps, strict=True):
                        solver._advance(it.step, it.totals, it.value)
                running = [s for s in running if s.has_next()]
            return [s.result() for s in solvers]

    def result(self) -> SolveResult:
        if self._rule.best is not None:
            self.state = self._rule.best[1]
        return super().result()


__all__ = [
    "BestResponse",
    "DjrcPlus",
    "DjrcPlusOptions",
    "KeepBest",
    "ProximitySensor",
    "best_position",
    "best_response",
    "fbs_update",
    "least_gamma",
    "plus_start",
    "plus_step",
    "retry_response",
    "spread_start",
    "step_change",
]
