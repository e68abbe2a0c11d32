"""FBS placement, problem P2: maximise an objective (the sum rate R_t by default) over the FBS position.

Projected gradient ascent on the box ``[X_min, X_max] x [Y_min, Y_max] x
[max_m H_m + d_h, H_max]``. Both the objective and the step-size rule are
strategy objects. An :class:`FbsObjective` is built from the UAVs' state
(positions and power splits) and offers ``value(fbs)`` and
``value_and_grad(fbs)`` with an exact gradient; :class:`SumRate` (the
paper's P2, with the gradient of :func:`uavjrc.core.model.sum_rate_and_grad`) is
the default, and any other objective drops in unchanged. The step rule:
:class:`FixedStep` is the paper's ``L += alpha grad f``;
:class:`BacktrackingStep` (the default) walks along the gradient direction a
distance capped in metres and halves it until the objective rises, which works at any
scale of the rate without tuning alpha.

The fair objectives live in :mod:`uavjrc.solvers.fbs_objectives`.

Batches
-------
:func:`optimise_fbs_batch` places the FBS of L independent layouts at once
(a leading layout axis). Each rule defines its step logic once (trial point,
acceptance test, next trial length) and schedules it two ways: ``step``, one
step of one layout, looped over by :func:`optimise_fbs`; and ``ascend``, in
which every layout of a batch runs its own sequence of trials, stops on its
own and then drops out of the arrays evaluated next. So every layout takes
exactly the steps, and gets exactly the bits, that it gets alone (the
one-layout loop stays as lean as before, which matters at small M). The
objectives of this package accept leading axes (:class:`BatchFbsObjective`):
every sum over UAVs is an ``axis=-1`` (or ``axis=-2``) reduction of a
C-contiguous array and every dot product ``np.vecdot`` or a stacked
``matmul``, which numpy evaluates row by row with the same kernels (BLAS
included) as the one-layout ``sum`` and ``@``.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from ..core import model
from ..core.channel import ChannelModel
from ..core.model import dot, norm
from ..core.numeric import Array
from ..core.params import Params
from ..core.system import fbs_floor

Rows = NDArray[np.intp]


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


@dataclass
class Ascent:
    """State of the ascent: point [m], objective, projected gradient, next trial length [m].

    For one layout (3,), a float, (3,) and a float; for a batch of L layouts
    (L, 3), (L,), (L, 3) and (L,), updated in place row by row as each layout steps.
    """

    point: Array
    value: Any
    grad: Array
    trial_m: Any


def _rows(f: BatchFbsObjective, rows: Rows, n: int) -> BatchFbsObjective:
    return f if len(rows) == n else f.take(rows)


def _going(grad: Array, tol: float) -> Any:
    """Whether the ascent goes on: projected gradient norm at least ``tol`` (per layout of a batch)."""
    return norm(grad) >= tol


class StepRule(Protocol):
    """How the ascent moves. The step logic (trial point, acceptance, next trial length) is
    defined once per rule and scheduled two ways: ``step`` is one step of one layout
    (:func:`optimise_fbs` loops over it), ``ascend`` runs L layouts to their stops at
    once (:func:`optimise_fbs_batch`), each layout taking exactly the steps it takes alone.

    A layout stops when its projected gradient norm falls below ``tol``, when no
    step improves its objective, or after ``max_steps`` steps; a stopped layout
    of a batch is no longer evaluated.
    """

    def step(self, f: FbsObjective, bounds: FbsBounds, state: Ascent) -> Ascent: ...

    def ascend(self, f: BatchFbsObjective, bounds: FbsBounds, state: Ascent, max_steps: int, tol: float) -> Ascent: ...


@dataclass(frozen=True)
class FixedStep:
    """The paper's rule (20): L <- proj(L + alpha grad f), alpha in m^2 s/bit."""

    alpha: float = 1e-3

    def _trial(self, bounds: FbsBounds, point: Array, grad: Array) -> Array:
        return bounds.project(point + self.alpha * grad)

    def step(self, f: FbsObjective, bounds: FbsBounds, state: Ascent) -> Ascent:
        new = self._trial(bounds, state.point, state.grad)
        value, grad = f.value_and_grad(new)
        return Ascent(new, value, bounds.projected_gradient(new, grad), state.trial_m)

    def ascend(self, f: BatchFbsObjective, bounds: FbsBounds, state: Ascent, max_steps: int, tol: float) -> Ascent:
        n = len(state.point)
        live = np.arange(n)
        for _ in range(max_steps):
            live = live[_going(state.grad[live], tol)]
            if len(live) == 0:
                break
            start = state.point[live]
            new = self._trial(bounds.take(live), start, state.grad[live])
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

    In a batch (:meth:`ascend`) every layout runs its own sequence of trials:
    each round evaluates one trial point of every layout still going, whether
    that is its first trial of a step or its third halving, so a round costs
    one evaluation however the layouts' line searches differ.
    """

    max_step_m: float = 10.0
    min_step_m: float = 0.01
    armijo: float = 1e-4

    # --- the step logic, shared by step() and ascend() -------------------------------
    # (one layout's figures are floats, a batch's arrays: the builtin ``min`` is the same
    # minimum as ``np.minimum`` at a tenth of the cost on floats)
    def _first_length(self, trial_m: Any) -> Any:
        return min(trial_m, self.max_step_m) if isinstance(trial_m, float) else np.minimum(trial_m, self.max_step_m)

    def _has_length(self, length: Any) -> Any:
        return length >= self.min_step_m

    @staticmethod
    def _trial(bounds: FbsBounds, point: Array, direction: Array, length: Any) -> Array:
        """``length`` is a float for one layout, (L, 1) for a batch."""
        return bounds.project(point + length * direction)

    def _improves(self, rise: Any, grad: Array, moved: Array) -> Any:
        return (rise > 0) & (rise >= self.armijo * dot(grad, moved))

    def _next_trial(self, length: Any) -> Any:
        twice = 2 * length
        return min(twice, self.max_step_m) if isinstance(twice, float) else np.minimum(twice, self.max_step_m)

    # --- one step of one layout --------------------------------------------------------
    def step(self, f: FbsObjective, bounds: FbsBounds, state: Ascent) -> Ascent:
        direction = state.grad / norm(state.grad)
        length = self._first_length(state.trial_m)
        while self._has_length(length):
            new = self._trial(bounds, state.point, direction, length)
            value = f.value(new)
            if self._improves(value - state.value, state.grad, new - state.point):
                _, grad = f.value_and_grad(new)
                return Ascent(new, value, bounds.projected_gradient(new, grad), self._next_trial(length))
            length = 0.5 * length
        return Ascent(state.point, state.value, state.grad, self.min_step_m)

    # --- L layouts to their stops ---------------------------------------------------------
    def ascend(self, f: BatchFbsObjective, bounds: FbsBounds, state: Ascent, max_steps: int, tol: float) -> Ascent:
        everyone = np.arange(len(state.point))
        go = _LineSearch(f, bounds, state, everyone[_going(state.grad, tol)] if max_steps > 0 else everyone[:0])
        go.begin(slice(None), norm(go.grad), self)
        self._stop_short(go)  # a caller's first trial may already be too short
        while go.size:
            new = self._trial(go.bounds, go.point, go.direction, go.length[:, None])
            value = go.f.value(new)
            ok = self._improves(value - go.value, go.grad, new - go.point)
            accepted = np.count_nonzero(ok)
            if accepted == 0:
                go.length = 0.5 * go.length
                self._stop_short(go)
                continue
            every = accepted == go.size
            won = slice(None) if every else np.flatnonzero(ok)
            size = go.accept(won, new[won], value[won], self._next_trial(go.length[won]))
            ahead = (go.steps[won] < max_steps) & (size >= tol)
            if every and ahead.all():  # the common case: every layout took a step and goes on
                go.begin(won, size, self)
                continue
            if every:
                go.begin(ahead, size[ahead], self)
                go.leave(~ahead)
                continue
            # A step begun after an accepted one is at least min(2 min_step_m, max_step_m) long,
            # so only the halved rows can run out of length.
            go.begin(won[ahead], size[ahead], self)
            go.length = np.where(ok, go.length, 0.5 * go.length)
            stop = np.zeros(go.size, dtype=bool)
            stop[won[~ahead]] = True
            short = ~self._has_length(go.length)
            go.trial_m[short] = self.min_step_m
            go.leave(stop | short)
        return state

    def _stop_short(self, go: _LineSearch) -> None:
        """Layouts whose trial length fell below ``min_step_m`` (or is NaN) have no improving step: they stop."""
        short = ~self._has_length(go.length)
        go.trial_m[short] = self.min_step_m
        go.leave(short)


class _LineSearch:
    """The layouts of a batch still ascending (compacted: row k is layout ``rows[k]`` of ``state``).

    Holds each layout's point, objective, gradient and trial length as in
    :class:`Ascent`, plus its step direction, current trial length [m] and
    steps taken; a layout that stops is written back to ``state`` and dropped.
    """

    def __init__(self, f: BatchFbsObjective, bounds: FbsBounds, state: Ascent, rows: Rows):
        self.state, self.rows = state, rows
        everyone = len(rows) == len(state.point)
        self.f, self.bounds = (f, bounds) if everyone else (f.take(rows), bounds.take(rows))
        self.point, self.value = state.point[rows], state.value[rows]
        self.grad, self.trial_m = state.grad[rows], state.trial_m[rows]
        self.direction, self.length = np.zeros_like(self.point), np.zeros(len(rows))
        self.steps = np.zeros(len(rows), dtype=np.intp)

    @property
    def size(self) -> int:
        return len(self.rows)

    def begin(self, which: Rows | NDArray[np.bool_] | slice, grad_norm: Array, rule: BacktrackingStep) -> None:
        """Start a step of rows ``which`` (gradient norms ``grad_norm``) as :meth:`BacktrackingStep.step` does."""
        self.direction[which] = self.grad[which] / grad_norm[:, None]
        self.length[which] = rule._first_length(self.trial_m[which])

    def accept(self, which: Rows | slice, new: Array, value: Array, trial_m: Array) -> Array:
        """Rows ``which`` move to ``new`` (their objective ``value`` there): one step taken.

        Returns their new projected gradients' norms.
        """
        every = isinstance(which, slice)
        _, grad = (self.f if every else self.f.take(which)).value_and_grad(new)
        grad = (self.bounds if every else self.bounds.take(which)).projected_gradient(new, grad)
        self.point[which], self.value[which], self.grad[which], self.trial_m[which] = new, value, grad, trial_m
        self.steps[which] += 1
        return norm(grad)

    def leave(self, stop: NDArray[np.bool_]) -> None:
        """Rows ``stop`` have stopped: write them back to the state and drop them."""
        if not stop.any():
            return
        out = self.rows[stop]
        self.state.point[out], self.state.value[out] = self.point[stop], self.value[stop]
        self.state.grad[out], self.state.trial_m[out] = self.grad[stop], self.trial_m[stop]
        keep = np.flatnonzero(~stop)
        self.rows, self.f, self.bounds = self.rows[keep], self.f.take(keep), self.bounds.take(keep)
        for name in ("point", "value", "grad", "trial_m", "direction", "length", "steps"):
            setattr(self, name, getattr(self, name)[keep])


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
    bounds = FbsBounds.for_uavs(uavs, params)
    trial = np.full(len(fbs), np.inf) if trial_m is None else np.asarray(trial_m, dtype=float)
    state = _start(f, bounds, fbs, np.where(trial == 0, np.inf, trial))  # `trial_m or inf`, per layout
    state = (rule or BacktrackingStep()).ascend(f, bounds, state, max_steps, tol)
    return FbsOutcome(state.point, state.value, state.trial_m)


def _start(f: FbsObjective | BatchFbsObjective, bounds: FbsBounds, fbs: Array, trial_m: Any) -> Ascent:
    """The ascent's first state: the start projected into the box, its objective and projected gradient."""
    point = bounds.project(np.asarray(fbs, dtype=float))
    value, grad = f.value_and_grad(point)
    return Ascent(point, value, bounds.projected_gradient(point, grad), trial_m)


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
    the same ``uavs`` (and ``gamma``); they also set the FBS floor.
    :func:`optimise_fbs_batch` does the same for many layouts at once.
    """
    rule = rule or BacktrackingStep()
    bounds = FbsBounds.for_uavs(uavs, params)
    f = objective if objective is not None else SumRate(uavs, gamma, params, channel)
    state = _start(f, bounds, fbs, trial_m or np.inf)
    steps = 0
    while steps < max_steps and _going(state.grad, tol):
        new = rule.step(f, bounds, state)
        steps += 1
        moved = not np.array_equal(new.point, state.point)
        state = new
        if not moved:
            break
    return FbsOutcome(state.point, float(state.value), float(state.trial_m))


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
    "make_rule",
    "optimise_fbs",
    "optimise_fbs_batch",
]
