"""FBS placement, problem P2: maximise an objective (the sum rate R_t by default) over the FBS position.

Projected gradient ascent on the box ``[X_min, X_max] x [Y_min, Y_max] x
[max_m H_m + d_h, H_max]``. Both the objective and the step-size rule are
strategy objects. An :class:`FbsObjective` is built from the UAVs' state
(positions and power splits) and offers ``value(fbs)`` and
``value_and_grad(fbs)`` with an exact gradient; :class:`SumRate` (the
paper's P2, with the gradient of :func:`uavjrc.model.sum_rate_and_grad`) is
the default, and any other objective drops in unchanged. The step rule:
:class:`FixedStep` is the paper's ``L += alpha grad f``;
:class:`BacktrackingStep` (the default) walks along the gradient direction a
distance capped in metres and halves it until the objective rises, which works at any
scale of the rate without tuning alpha.

The fair objectives live in :mod:`uavjrc.solvers.fbs_objectives`.

Batches
-------
The ascent is written once, for a leading axis of L independent layouts
(:func:`optimise_fbs_batch`); :func:`optimise_fbs` is the batch of one. Each
layout keeps its own step length and stops on its own; a layout that has
stopped (or whose line search has accepted) drops out of the arrays
evaluated next, so every layout takes exactly the steps, and gets exactly
the bits, that it would alone. The objectives of this package accept
leading axes (:class:`BatchFbsObjective`): every sum over UAVs is an
``axis=-1`` (or ``axis=-2``) reduction of a C-contiguous array and every dot
product a stacked ``matmul``, which numpy evaluates row by row with the same
kernels as the one-layout ``sum`` and ``@``.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from .. import model
from ..channel import ChannelModel
from ..params import Params
from ..system import fbs_floor

Array = NDArray[np.float64]
Rows = NDArray[np.intp]


def dot(a: Array, b: Array) -> Array:
    """``a @ b`` over the last axis, row by row for leading axes (...,): the bits of the 1-D ``a @ b``.

    A stacked ``matmul`` of (1, k) by (k, 1) slices calls the same BLAS dot as the 1-D product.
    """
    return (a[..., None, :] @ b[..., :, None])[..., 0, 0]


def vecmat(w: Array, a: Array) -> Array:
    """``w @ a`` for weights (..., M) and rows (..., M, k), row by row: the bits of the 1-D ``w @ a``."""
    return (w[..., None, :] @ a)[..., 0, :]


def norm(v: Array) -> Array:
    """Euclidean norm over the last axis, the bits of ``np.linalg.norm`` of each 1-D row."""
    return np.sqrt(dot(v, v))


@dataclass(frozen=True)
class FbsBounds:
    """Box of allowed FBS positions [m]; ``lo[..., 2]`` is max UAV height + d_h (capped at H_max).

    ``lo`` is (3,) for one layout or (L, 3) for a batch; ``hi`` is (3,).
    """

    lo: Array
    hi: Array

    @classmethod
    def for_uavs(cls, uavs: Array, params: Params) -> FbsBounds:
        """The box for UAVs (..., M, 3) [m]."""
        floor = np.asarray(fbs_floor(uavs[..., 2], params))
        lo = np.empty((*floor.shape, 3))
        lo[..., 0], lo[..., 1], lo[..., 2] = params.x_min_m, params.y_min_m, floor
        return cls(lo, np.array([params.x_max_m, params.y_max_m, params.h_max_m]))

    def take(self, rows: Rows) -> FbsBounds:
        """The boxes of layouts ``rows`` of a batch."""
        return FbsBounds(self.lo[rows], self.hi)

    def project(self, point: Array) -> Array:
        return np.clip(point, self.lo, self.hi)

    def projected_gradient(self, point: Array, grad: Array) -> Array:
        """Gradient with the components that push out of an active bound removed."""
        blocked = ((point <= self.lo) & (grad < 0)) | ((point >= self.hi) & (grad > 0))
        return np.where(blocked, 0.0, grad)


@runtime_checkable
class FbsObjective(Protocol):
    """What the FBS maximises over its position (3,) [m], for UAVs held fixed.

    An objective is built from the UAVs' state (positions (M, 3) [m] and
    power splits (M,)), e.g. ``SumRate(uavs, gamma, params, channel)``.
    """

    def value(self, fbs: Array) -> float:
        """The objective with the FBS at ``fbs``."""
        ...

    def value_and_grad(self, fbs: Array) -> tuple[float, Array]:
        """The objective and its exact gradient with respect to ``fbs`` (3,) (per metre)."""
        ...


@runtime_checkable
class BatchFbsObjective(Protocol):
    """An :class:`FbsObjective` of L layouts at once, for :func:`optimise_fbs_batch`.

    Built from UAV state with a leading layout axis (positions (L, M, 3) [m],
    power splits (L, M)); ``value`` maps FBS positions (L, 3) to (L,),
    ``value_and_grad`` to ((L,), (L, 3)), and ``take(rows)`` is the objective
    of layouts ``rows`` only. Row l of every answer must be bit-for-bit the
    one-layout objective of layout l (see the module notes). Every objective
    of this package is both: built from (M, 3) arrays it is an
    :class:`FbsObjective`, from (L, M, 3) arrays a :class:`BatchFbsObjective`.
    """

    def value(self, fbs: Array) -> Array: ...

    def value_and_grad(self, fbs: Array) -> tuple[Array, Array]: ...

    def take(self, rows: Rows) -> BatchFbsObjective: ...


class LayoutRows:
    """``take(rows)`` for objectives whose array attributes named in ``per_layout`` lead with the layout axis.

    Attributes that are scalars (0-d) are shared by every layout and kept as they are.
    """

    per_layout: tuple[str, ...] = ()

    def take(self, rows: Rows) -> LayoutRows:
        """The objective of layouts ``rows`` of the batch."""
        out = copy.copy(self)
        for name in self.per_layout:
            value = getattr(self, name)
            if np.ndim(value) > 0:
                setattr(out, name, value[rows])
        return out


class SumRate(LayoutRows):
    """P2: the sum rate R_t [bit/s] and its gradient [bit/s/m] as a function of the FBS position.

    Parameters
    ----------
    uavs : ndarray (..., M, 3)
        UAV positions [m]; a leading axis (L,) makes it a batch of layouts.
    gamma : ndarray (..., M)
        Power split factors.
    params : Params
    channel : ChannelModel
    """

    per_layout = ("uavs", "received_unit")

    def __init__(self, uavs: Array, gamma: Array, params: Params, channel: ChannelModel):
        self.uavs = uavs
        self.received_unit = model.comm_power(gamma, params) * params.gain_uav_tx * params.gain_fbs_rx
        self.params = params
        self.channel = channel

    def value(self, fbs: Array) -> float | Array:
        """R_t [bit/s] with the FBS at ``fbs`` (..., 3)."""
        return model.sum_rate(self.received_unit, self.uavs - fbs[..., None, :], self.params, self.channel)

    def value_and_grad(self, fbs: Array) -> tuple[float | Array, Array]:
        """R_t [bit/s] and its gradient [bit/s/m]."""
        return model.sum_rate_and_grad(self.received_unit, self.uavs - fbs[..., None, :], self.params, self.channel)


class _OneLayout:
    """A one-layout :class:`FbsObjective` seen as a batch of one, the form the ascent works in."""

    def __init__(self, f: FbsObjective):
        self.f = f

    def value(self, fbs: Array) -> Array:
        return np.array([self.f.value(fbs[0])], dtype=float)

    def value_and_grad(self, fbs: Array) -> tuple[Array, Array]:
        value, grad = self.f.value_and_grad(fbs[0])
        return np.array([value], dtype=float), np.asarray(grad, dtype=float)[None]

    def take(self, rows: Rows) -> _OneLayout:
        return self  # the ascent only asks for rows of a batch of one when it is [0]


@dataclass
class Ascent:
    """State of the ascent of L layouts, updated in place row by row as each layout steps.

    Attributes: point (L, 3) [m], objective (L,), projected gradient (L, 3), next trial length (L,) [m].
    """

    point: Array
    value: Array
    grad: Array
    trial_m: Array


def _rows(f: BatchFbsObjective, rows: Rows, n: int) -> BatchFbsObjective:
    return f if len(rows) == n else f.take(rows)


class StepRule(Protocol):
    """How the ascent of L layouts (leading axis) moves: ``ascend`` runs every layout to its stop.

    A layout stops when its projected gradient norm falls below ``tol``, when
    no step improves its objective, or after ``max_steps`` steps; each layout
    stops on its own, and a stopped layout is no longer evaluated.
    """

    def ascend(self, f: BatchFbsObjective, bounds: FbsBounds, state: Ascent, max_steps: int, tol: float) -> Ascent: ...


def _going(state: Ascent, rows: Rows, tol: float) -> NDArray[np.bool_]:
    """Which of the layouts ``rows`` go on: projected gradient norm at least ``tol``."""
    return norm(state.grad[rows]) >= tol


@dataclass(frozen=True)
class FixedStep:
    """The paper's rule (20): L <- proj(L + alpha grad f), alpha in m^2 s/bit."""

    alpha: float = 1e-3

    def ascend(self, f: BatchFbsObjective, bounds: FbsBounds, state: Ascent, max_steps: int, tol: float) -> Ascent:
        n = len(state.point)
        live = np.arange(n)
        for _ in range(max_steps):
            live = live[_going(state, live, tol)]
            if len(live) == 0:
                break
            start = state.point[live]
            new = bounds.take(live).project(start + self.alpha * state.grad[live])
            value, grad = _rows(f, live, n).value_and_grad(new)
            state.point[live], state.value[live] = new, value
            state.grad[live] = bounds.take(live).projected_gradient(new, grad)
            live = live[np.any(new != start, axis=-1)]  # a layout the projection holds in place has stopped
        return state


@dataclass(frozen=True)
class BacktrackingStep:
    """Move along the gradient at most ``max_step_m``; halve until the objective rises (Armijo).

    The trial length starts at twice the last accepted one (capped), so a
    warm-started FBS near its optimum spends few evaluations. A layout stops
    when no step of at least ``min_step_m`` improves the objective.

    In a batch every layout runs its own sequence of trials: each round
    evaluates one trial point of every layout still going, whether that is
    its first trial of a step or its third halving, so a round costs one
    evaluation however the layouts' line searches differ.
    """

    max_step_m: float = 10.0
    min_step_m: float = 0.01
    armijo: float = 1e-4

    def ascend(self, f: BatchFbsObjective, bounds: FbsBounds, state: Ascent, max_steps: int, tol: float) -> Ascent:
        n = len(state.point)
        direction, length, steps = np.zeros((n, 3)), np.zeros(n), np.zeros(n, dtype=np.intp)
        searching = np.zeros(n, dtype=bool)
        first = np.arange(n)[_going(state, np.arange(n), tol)] if max_steps > 0 else np.arange(0)
        self._begin(state, first, direction, length, searching)
        while searching.any():
            live = np.flatnonzero(searching)
            short = ~(length[live] >= self.min_step_m)  # no step left to try (or NaN): the layout has stopped
            state.trial_m[live[short]] = self.min_step_m
            searching[live[short]] = False
            live = live[~short]
            if len(live) == 0:
                break
            start = state.point[live]
            new = bounds.take(live).project(start + length[live, None] * direction[live])
            value = _rows(f, live, n).value(new)
            rise = value - state.value[live]
            ok = (rise > 0) & (rise >= self.armijo * dot(state.grad[live], new - start))
            length[live[~ok]] *= 0.5
            won = live[ok]
            if len(won):
                _, grad = _rows(f, won, n).value_and_grad(new[ok])
                state.point[won], state.value[won] = new[ok], value[ok]
                state.grad[won] = bounds.take(won).projected_gradient(new[ok], grad)
                state.trial_m[won] = np.minimum(2 * length[won], self.max_step_m)
                steps[won] += 1
                searching[won] = False
                going = won[steps[won] < max_steps]
                self._begin(state, going[_going(state, going, tol)], direction, length, searching)
        return state

    def _begin(self, state: Ascent, rows: Rows, direction: Array, length: Array, searching: NDArray[np.bool_]) -> None:
        """Start a step of layouts ``rows``: the gradient direction, the first trial length [m]."""
        grad = state.grad[rows]
        direction[rows] = grad / norm(grad)[:, None]
        length[rows] = np.minimum(state.trial_m[rows], self.max_step_m)
        searching[rows] = True


@dataclass(frozen=True)
class FbsOutcome:
    """Result of :func:`optimise_fbs`: FBS position [m], the objective there and the next trial step length [m].

    For :func:`optimise_fbs_batch` every field has a leading layout axis: (L, 3), (L,), (L,).
    """

    fbs: Array
    value: float | Array
    trial_m: float | Array


def optimise_fbs_batch(
    fbs: Array,
    uavs: Array,
    gamma: Array,
    params: Params,
    channel: ChannelModel,
    *,
    max_steps: int = 20,
    tol: float = 1.0,
    rule: StepRule | None = None,
    trial_m: Array | None = None,
    objective: BatchFbsObjective | None = None,
) -> FbsOutcome:
    """:func:`optimise_fbs` for L layouts at once: row l is bit-for-bit layout l's answer alone.

    Parameters
    ----------
    fbs : ndarray (L, 3)
        Start positions [m].
    uavs : ndarray (L, M, 3)
        UAV positions [m] (they set each layout's FBS floor).
    gamma : ndarray (L, M)
        Power splits.
    params : Params
    channel : ChannelModel
    max_steps, tol, rule
        As for :func:`optimise_fbs`, shared by every layout.
    trial_m : ndarray (L,), optional
        Each layout's first trial step length [m] (0 or omitted: no limit).
    objective : BatchFbsObjective, optional
        Built from the same ``uavs``; P2's :class:`SumRate` by default.

    Returns
    -------
    FbsOutcome
        With fields (L, 3), (L,) and (L,).
    """
    f = objective if objective is not None else SumRate(uavs, gamma, params, channel)
    trial = np.full(len(fbs), np.inf) if trial_m is None else np.asarray(trial_m, dtype=float)
    state = _ascend(f, FbsBounds.for_uavs(uavs, params), np.asarray(fbs, dtype=float), trial, max_steps, tol, rule)
    return FbsOutcome(state.point, state.value, state.trial_m)


def _ascend(
    f: BatchFbsObjective,
    bounds: FbsBounds,
    fbs: Array,
    trial_m: Array,
    max_steps: int,
    tol: float,
    rule: StepRule | None,
) -> Ascent:
    """The projected ascent of L layouts from ``fbs`` (L, 3), each stopping on its own."""
    point = bounds.project(fbs)
    value, grad = f.value_and_grad(point)
    trial = np.where(trial_m == 0, np.inf, trial_m)  # `trial_m or inf` of the one-layout call
    state = Ascent(point, value, bounds.projected_gradient(point, grad), trial)
    return (rule or BacktrackingStep()).ascend(f, bounds, state, max_steps, tol)


def optimise_fbs(
    fbs: Array,
    uavs: Array,
    gamma: Array,
    params: Params,
    channel: ChannelModel,
    *,
    max_steps: int = 20,
    tol: float = 1.0,
    rule: StepRule | None = None,
    trial_m: float | None = None,
    objective: FbsObjective | None = None,
) -> FbsOutcome:
    """Maximise ``objective`` (P2's sum rate by default) over the FBS position from ``fbs``.

    Projected gradient ascent; stops when the projected gradient norm falls
    below ``tol`` (bit/s/m for the sum rate), when no step improves the
    objective, or after ``max_steps`` steps (T_F). ``trial_m`` is the first
    trial step length of the backtracking rule (callers that warm-start
    pass back :attr:`FbsOutcome.trial_m`). ``objective`` must be built from
    the same ``uavs`` (and ``gamma``); they also set the FBS floor. It runs
    as a batch of one layout (:func:`optimise_fbs_batch`).
    """
    f = objective if objective is not None else SumRate(uavs, gamma, params, channel)
    bounds = FbsBounds.for_uavs(uavs[None], params)
    point = np.asarray(fbs, dtype=float)[None]
    state = _ascend(_OneLayout(f), bounds, point, np.array([trial_m or np.inf]), max_steps, tol, rule)
    return FbsOutcome(state.point[0], float(state.value[0]), float(state.trial_m[0]))


def make_rule(name: str, lr: float, max_step_m: float) -> StepRule:
    """Step rule from its option name: ``backtracking`` (default) or ``fixed`` (the paper's)."""
    if name == "fixed":
        return FixedStep(alpha=lr)
    if name == "backtracking":
        return BacktrackingStep(max_step_m=max_step_m)
    raise ValueError(f"unknown fbs_rule {name!r}; choose 'backtracking' or 'fixed'")


__all__ = [
    "Ascent",
    "BacktrackingStep",
    "BatchFbsObjective",
    "FbsBounds",
    "FbsObjective",
    "FbsOutcome",
    "FixedStep",
    "LayoutRows",
    "StepRule",
    "SumRate",
    "dot",
    "make_rule",
    "norm",
    "optimise_fbs",
    "optimise_fbs_batch",
    "vecmat",
]
