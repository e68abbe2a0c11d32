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
    """State of the ascent of L layouts, passed from step to step.

    Attributes: point (L, 3) [m], objective (L,), projected gradient (L, 3), next trial length (L,) [m].
    """

    point: Array
    value: Array
    grad: Array
    trial_m: Array

    def take(self, rows: Rows) -> Ascent:
        return Ascent(self.point[rows], self.value[rows], self.grad[rows], self.trial_m[rows])

    def put(self, rows: Rows, other: Ascent) -> None:
        """Write ``other`` (the state of layouts ``rows``) back into this one."""
        self.point[rows], self.value[rows], self.grad[rows], self.trial_m[rows] = (
            other.point,
            other.value,
            other.grad,
            other.trial_m,
        )


def _rows(f: BatchFbsObjective, rows: Rows, n: int) -> BatchFbsObjective:
    return f if len(rows) == n else f.take(rows)


class StepRule(Protocol):
    """One ascent step ``state -> state`` of L layouts (leading axis); a layout whose point is
    returned unchanged has no step that improves it."""

    def step(self, f: BatchFbsObjective, bounds: FbsBounds, state: Ascent) -> Ascent: ...


@dataclass(frozen=True)
class FixedStep:
    """The paper's rule (20): L <- proj(L + alpha grad f), alpha in m^2 s/bit."""

    alpha: float = 1e-3

    def step(self, f: BatchFbsObjective, bounds: FbsBounds, state: Ascent) -> Ascent:
        new = bounds.project(state.point + self.alpha * state.grad)
        value, grad = f.value_and_grad(new)
        return Ascent(new, value, bounds.projected_gradient(new, grad), state.trial_m.copy())


@dataclass(frozen=True)
class BacktrackingStep:
    """Move along the gradient at most ``max_step_m``; halve until the objective rises (Armijo).

    The trial length starts at twice the last accepted one (capped), so a
    warm-started FBS near its optimum spends few evaluations. Returns the
    unchanged point when no step of at least ``min_step_m`` improves the
    objective. Each layout of a batch halves its own length; a layout leaves
    the line search as soon as it accepts or runs out of length.
    """

    max_step_m: float = 10.0
    min_step_m: float = 0.01
    armijo: float = 1e-4

    def step(self, f: BatchFbsObjective, bounds: FbsBounds, state: Ascent) -> Ascent:
        n = len(state.point)
        direction = state.grad / norm(state.grad)[:, None]
        length = np.minimum(state.trial_m, self.max_step_m)
        out = Ascent(state.point.copy(), state.value.copy(), state.grad.copy(), np.full(n, self.min_step_m))
        search = np.flatnonzero(length >= self.min_step_m)
        while len(search):
            start = state.point[search]
            new = bounds.take(search).project(start + length[search, None] * direction[search])
            value = _rows(f, search, n).value(new)
            rise = value - state.value[search]
            ok = (rise > 0) & (rise >= self.armijo * dot(state.grad[search], new - start))
            won = search[ok]
            if len(won):
                _, grad = _rows(f, won, n).value_and_grad(new[ok])
                rows = Ascent(new[ok], value[ok], bounds.take(won).projected_gradient(new[ok], grad), length[won])
                rows.trial_m = np.minimum(2 * rows.trial_m, self.max_step_m)
                out.put(won, rows)
            search = search[~ok]
            length[search] *= 0.5
            search = search[length[search] >= self.min_step_m]
        return out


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
    """The projected ascent of L layouts, each stopping on its own (the one definition of the algorithm)."""
    rule = rule or BacktrackingStep()
    point = bounds.project(fbs)
    value, grad = f.value_and_grad(point)
    trial = np.where(trial_m == 0, np.inf, trial_m)  # `trial_m or inf` of the one-layout call
    state = Ascent(point, value, bounds.projected_gradient(point, grad), trial)
    live = np.arange(len(point))
    for _ in range(max_steps):
        live = live[norm(state.grad[live]) >= tol]
        if len(live) == 0:
            break
        before = state.take(live)
        after = rule.step(_rows(f, live, len(point)), bounds.take(live), before)
        state.put(live, after)
        live = live[np.any(after.point != before.point, axis=-1)]
    return state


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
