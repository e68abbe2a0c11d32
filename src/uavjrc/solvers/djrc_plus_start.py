"""Where DJRC+'s UAVs and FBS start: the spread start and the FBS's best predicted start (docs/djrc_plus.md).

The driver is :mod:`uavjrc.solvers.djrc_plus`.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..core import model
from ..core.channel import ChannelModel
from ..core.model import dot
from ..core.numeric import Array
from ..core.params import Params
from ..core.system import close_pairs
from .common import start_positions
from .djrc_plus_options import DjrcPlusOptions
from .djrc_plus_response import (
    CLEARANCE_SLACK,
    _best_on_ground,
)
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

    For an FBS at L every UAV is placed where :func:`~uavjrc.solvers.djrc_plus_response.best_position` puts it
    at the common power P*, from its start position's ground point (its target, unless the start had to
    move it off a target closer than d_g to another); the value is :class:`~uavjrc.solvers.fbs_objectives.Sensing`
    there. Each UAV maximises its own radar SNR, so (envelope theorem) the
    gradient is Sensing's gradient with the UAVs held at those positions.
    ``state``'s arrays and ``fbs`` may lead with a layout axis (L, M, ...) and
    (L, 3) (``state.weight`` given): an objective of L layouts.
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

    def _at(self, fbs: Array) -> Sensing:
        m = self.position.shape[-2]
        fbs_rows = np.repeat(fbs.reshape(-1, 3), m, axis=0)  # every UAV row with its layout's FBS
        # Each UAV's best response is predicted from where it starts (above its target, or, for targets
        # closer than d_g, where the spread start put it), so two victims that stand together are not
        # both predicted to be served from right above them (uniform N = 4, seed 91: 0.67 dB).
        ground = self.position[..., :2].reshape(-1, 2)
        where = _best_on_ground(ground, fbs_rows, self.a.reshape(-1), self.params)
        view = FbsView(self.position, self.gamma, fbs, self.target, self.rcs, self.weights)
        uavs = where.reshape(self.position.shape)
        return Sensing(view, self.params, self.channel, uavs=uavs, need_w=self.need_w, scale=self.scale)

    def value(self, fbs: Array) -> float | Array:
        return self._at(fbs).value(fbs)

    def value_and_grad(self, fbs: Array) -> tuple[float | Array, Array]:
        return self._at(fbs).value_and_grad(fbs)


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
    channel = batch_channel(channel)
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
