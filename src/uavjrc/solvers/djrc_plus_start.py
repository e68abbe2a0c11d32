"""Where DJRC+'s UAVs and FBS start: the spread start and the FBS's best predicted start (docs/djrc_plus.md)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..core import model
from ..core.channel import ChannelModel
from ..core.model import dot
from ..core.numeric import Array
from ..core.params import Params
from ..core.system import close_pairs
from .common import start_positions
from .djrc_plus_options import DjrcPlusOptions
from .djrc_plus_response import CLEARANCE_SLACK, best_position
from .djrc_swarm import UavState
from .fbs import FbsBounds, LayoutRows, optimise_fbs
from .fbs_objectives import DIMENSIONLESS_TOL, FbsView, Sensing, common_power_w
from .stepper import batch_channel

#: Rounds of the smallest-enclosing-circle approximation of the FBS start candidates.
ENCLOSING_ROUNDS = 64
#: Rounds of the start's spreading of crowded targets (each O(M log M)); what is left is layered as in DJRC.
SPREAD_ROUNDS = 50


def spread_start(targets: Array, params: Params, rounds: int = SPREAD_ROUNDS) -> tuple[Array, list[int]]:
    """Start positions (M, 3) [m] at height d_g, UAVs of targets closer than d_g pushed apart horizontally.

    Each round every pair closer than d_g is pushed apart along its line, each by half the shortfall
    (coincident targets along x), clipped to the area. Pairs still too close after ``rounds`` rounds
    are layered as by DJRC (:func:`start_positions`, which returns the UAVs left in breach of C3).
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
    """Approximate centre of the smallest circle around ``points`` (..., M, 2) [m], one per layout
    (Badoiu-Clarkson: each round steps 1/(k+1) of the way to the farthest point; within about R / sqrt(rounds))."""
    centre = points.mean(axis=-2)
    layouts = points.reshape(-1, *points.shape[-2:])
    rows = np.arange(len(layouts))
    for k in range(1, rounds + 1):  # fixed rounds, each one O(M) reduction
        offset = (layouts - centre.reshape(-1, 1, 2)).reshape(-1, 2)
        far = np.argmax(np.einsum("ij,ij->i", offset, offset).reshape(len(layouts), -1), axis=-1)
        centre = centre + (layouts[rows, far].reshape(centre.shape) - centre) / (k + 1)
    return centre


def fbs_candidates(targets: Array, fbs: Array, count: int) -> Array:
    """FBS start candidates (..., C, 3) at the height of ``fbs`` (..., 3) [m], for ``targets`` (..., M, 2) [m]:
    eq. (15)'s centroid ``fbs``, the centre of the smallest circle around the targets, and the points above
    the ``count`` targets nearest the centroid."""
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

    For an FBS at L each UAV sits at :func:`~uavjrc.solvers.djrc_plus_response.best_position` for the
    common power P*, from its start's ground point; value and (envelope theorem) gradient are those of
    :class:`~uavjrc.solvers.fbs_objectives.Sensing` there. Arrays may lead with a layout axis (L layouts at once).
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
        self._last: tuple[Array, Sensing] | None = None

    def _at(self, fbs: Array) -> Sensing:
        # The ascent asks for the gradient where it has just asked for the value: reuse that point's answers.
        if self._last is not None and np.array_equal(self._last[0], fbs):
            return self._last[1]
        m = self.position.shape[-2]
        fbs_rows = np.repeat(fbs.reshape(-1, 3), m, axis=0)  # every UAV row with its layout's FBS
        # From where each UAV starts, so two victims that stand together are not both served from above.
        ground = self.position[..., :2].reshape(-1, 2)
        where = best_position(ground, fbs_rows, self.a.reshape(-1), self.params)
        view = FbsView(self.position, self.gamma, fbs, self.target, self.rcs, self.weights)
        uavs = where.reshape(self.position.shape)
        sensing = Sensing(view, self.params, self.channel, uavs=uavs, need_w=self.need_w, scale=self.scale)
        self._last = (fbs.copy(), sensing)
        return sensing

    def take(self, rows: NDArray[np.intp]) -> PredictedSensing:
        out = super().take(rows)
        out._last = None if self._last is None else (self._last[0][rows], self._last[1].take(rows))
        return out

    def value(self, fbs: Array) -> float | Array:
        return self._at(fbs).value(fbs)

    def value_and_grad(self, fbs: Array) -> tuple[float | Array, Array]:
        return self._at(fbs).value_and_grad(fbs)


def choose_start(state: UavState, fbs: Array, params: Params, channel: ChannelModel, options: DjrcPlusOptions) -> Array:
    """Where the FBS starts: the best of eq. (15)'s centroid ``fbs`` [m] and points above the most central targets.

    Candidates (at the lowest FBS height the start allows) are scored by :class:`PredictedSensing`; the
    ``fbs_polish`` best ascend it and the highest value wins (the first of equals). ``state`` and ``fbs``
    may lead with a layout axis (L, M, ...) and (L, 3): every layout in one batch.
    """
    channel = batch_channel(channel)
    if state.position.ndim == 2:
        return choose_start(state.rows(np.newaxis), fbs[None], params, channel, options)[0]
    floor = FbsBounds.for_uavs(state.position, params).lo[:, 2]
    candidates = fbs_candidates(state.target, fbs, options.fbs_starts)  # (L, C, 3): a fixed handful each
    candidates[..., 2] = floor[:, None]
    n_layouts, n_candidates = candidates.shape[:2]
    repeated = state.rows(np.repeat(np.arange(n_layouts), n_candidates))  # one problem per candidate
    starts = candidates.reshape(-1, 3)
    predicted = PredictedSensing(repeated, starts, params, channel)
    scores = predicted.value(starts).reshape(n_layouts, n_candidates)
    order = np.argsort(scores, axis=1)[:, ::-1][:, : options.fbs_polish]  # the few most promising, O(steps M) each
    chosen = (np.arange(n_layouts)[:, None] * n_candidates + order).reshape(-1)
    out = optimise_fbs(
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


__all__ = ["PredictedSensing", "choose_start", "enclosing_centre", "fbs_candidates", "plus_start", "spread_start"]
