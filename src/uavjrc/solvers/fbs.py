"""FBS placement, problem P2: maximise an objective (the sum rate R_t by default) over the FBS position.

Projected gradient ascent on the box ``[X_min, X_max] x [Y_min, Y_max] x [max_m H_m + d_h, H_max]``,
written once over a leading layout axis (one layout is a batch of one; docs/solvers.md, "One FBS ascent"),
with the objective (:class:`FbsObjective`) and the step rule (:class:`BacktrackingStep`, the paper's
:class:`FixedStep`) as strategy objects.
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
    """Box of allowed FBS positions [m]: ``lo`` (L, 3), whose ``lo[:, 2]`` is max UAV height + d_h
    (capped at H_max), and ``hi`` (3,)."""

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
        """The boxes of layouts ``rows``."""
        return FbsBounds(self.lo[rows], self.hi)

    def project(self, point: Array) -> Array:
        """``np.clip(point, lo, hi)``, bit for bit (signed zeros and NaN alike), without its Python overhead."""
        return np.minimum(np.maximum(point, self.lo), self.hi)

    def projected_gradient(self, point: Array, grad: Array) -> Array:
        """Gradient with the components that push out of an active bound removed."""
        blocked = ((point <= self.lo) & (grad < 0)) | ((point >= self.hi) & (grad > 0))
        return np.where(blocked, 0.0, grad)


@runtime_checkable
class FbsObjective(Protocol):
    """What the FBS maximises over its position [m], for the UAVs held fixed.

    Of one layout it maps an FBS position (3,) to a float (:class:`OneLayout` makes it a batch of one);
    of L layouts (L, 3) to (L,), row l bit-for-bit layout l's alone, and ``take(rows)``
    (:class:`LayoutRows`) keeps layouts ``rows``.
    """

    def value(self, fbs: Array) -> float | Array:
        """The objective with the FBS at ``fbs``."""
        ...

    def value_and_grad(self, fbs: Array) -> tuple[float | Array, Array]:
        """The objective and its exact gradient with respect to ``fbs`` (per metre)."""
        ...


class LayoutRows:
    """``take(rows)`` for objectives whose arrays named in ``per_layout`` lead with the layout axis (0-d: shared)."""

    per_layout: tuple[str, ...] = ()

    def take(self, rows: Rows) -> LayoutRows:
        out = copy.copy(self)
        for name in self.per_layout:
            value = getattr(self, name)
            if np.ndim(value) > 0:
                setattr(out, name, value[rows])
        return out


class OneLayout:
    """An objective of one layout (FBS position (3,) -> float) as an :class:`FbsObjective` of a batch of one."""

    def __init__(self, objective: FbsObjective):
        self.objective = objective

    def value(self, fbs: Array) -> Array:
        return np.array([self.objective.value(fbs[0])])

    def value_and_grad(self, fbs: Array) -> tuple[Array, Array]:
        value, grad = self.objective.value_and_grad(fbs[0])
        return np.array([value]), grad[None]

    def take(self, rows: Rows) -> OneLayout:
        return self  # the ascent takes no rows of a batch of one but all of them


class SumRate(LayoutRows):
    """P2: the sum rate R_t [bit/s] and its gradient [bit/s/m] as a function of the FBS position.

    Parameters
    ----------
    uavs, gamma : ndarray (..., M, 3), (..., M)
        UAV positions [m] and power split factors; a leading axis (L,) makes it a batch of layouts.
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
        """R_t [bit/s] with the FBS at ``fbs`` (..., 3) [m]."""
        return model.sum_rate(self.received_unit, self.uavs - fbs[..., None, :], self.params, self.channel)

    def value_and_grad(self, fbs: Array) -> tuple[float | Array, Array]:
        return model.sum_rate_and_grad(self.received_unit, self.uavs - fbs[..., None, :], self.params, self.channel)


@dataclass
class Ascent:
    """State of the ascent of L layouts, updated in place as each layout steps: point (L, 3) [m],
    objective (L,), projected gradient (L, 3) and next trial length (L,) [m]."""

    point: Array
    value: Array
    grad: Array
    trial_m: Array


def _rows(x: Any, rows: Rows, n: int) -> Any:
    """``x.take(rows)``, or ``x`` itself when ``rows`` (sorted) are all of its ``n`` layouts."""
    return x if len(rows) == n else x.take(rows)


class StepRule(Protocol):
    """How the ascent moves: :meth:`ascend` runs L layouts to their stops (see :func:`optimise_fbs`)."""

    def ascend(self, f: FbsObjective, bounds: FbsBounds, state: Ascent, max_steps: int, tol: float) -> Ascent: ...


@dataclass(frozen=True)
class FixedStep:
    """The paper's rule (20): L <- proj(L + alpha grad f), alpha in m^2 s/bit."""

    alpha: float = 1e-3

    def ascend(self, f: FbsObjective, bounds: FbsBounds, state: Ascent, max_steps: int, tol: float) -> Ascent:
        n = len(state.point)
        live = np.arange(n)
        for _ in range(max_steps):
            live = live[norm(state.grad[live]) >= tol]
            if len(live) == 0:
                break
            box = _rows(bounds, live, n)
            start = state.point[live]
            new = box.project(start + self.alpha * state.grad[live])
            value, grad = _rows(f, live, n).value_and_grad(new)
            state.point[live], state.value[live] = new, value
            state.grad[live] = box.projected_gradient(new, grad)
            live = live[np.any(new != start, axis=-1)]  # a layout the projection holds in place has stopped
        return state


@dataclass(frozen=True)
class BacktrackingStep:
    """Move along the gradient at most ``max_step_m`` [m]; halve until the objective rises (Armijo).

    The trial length starts at twice the last accepted one (capped); a layout stops when no step of at
    least ``min_step_m`` [m] improves its objective. A round evaluates one trial point of every layout
    still going (a first trial or a halving), one evaluation however the layouts' line searches differ.
    """

    max_step_m: float = 10.0
    min_step_m: float = 0.01
    armijo: float = 1e-4

    def ascend(self, f: FbsObjective, bounds: FbsBounds, state: Ascent, max_steps: int, tol: float) -> Ascent:
        size = norm(state.grad)
        going = np.flatnonzero(size >= tol) if max_steps > 0 else np.arange(0)
        if len(going) == 0:
            return state
        go = _LineSearch(f, bounds, state, going, size[going], self.max_step_m)
        self._stop_short(go)  # a caller's first trial may already be too short
        while go.size:
            new = go.bounds.project(go.point + go.length[:, None] * go.direction)
            value = go.f.value(new)
            rise = value - go.value
            ok = (rise > 0) & (rise >= self.armijo * dot(go.grad, new - go.point))
            accepted = np.count_nonzero(ok)  # (``count_nonzero`` is cheaper than ``all``/``any`` on a few rows)
            if accepted == go.size:  # the common case (always, for one layout): every layout took a step
                size = go.accept(slice(None), new, value, np.minimum(2 * go.length, self.max_step_m))
                ahead = size >= tol
                if go.most + go.offset >= max_steps:  # some layout may have taken its last step
                    ahead &= go.steps + go.offset < max_steps
                if np.count_nonzero(ahead) == go.size:
                    go.begin(slice(None), size, self.max_step_m)
                    continue
            elif accepted == 0:
                go.length = 0.5 * go.length
                self._stop_short(go)
                continue
            else:
                won = np.flatnonzero(ok)
                size = go.accept(won, new[won], value[won], np.minimum(2 * go.length[won], self.max_step_m))
                ahead = (go.steps[won] + go.offset < max_steps) & (size >= tol)
            # A step begun after an accepted one is at least min(2 min_step_m, max_step_m) long,
            # so only the halved rows can run out of length.
            won = np.flatnonzero(ok)
            go.begin(won[ahead], size[ahead], self.max_step_m)
            go.length = np.where(ok, go.length, 0.5 * go.length)
            stop = ~(go.length >= self.min_step_m)
            go.trial_m[stop] = self.min_step_m
            stop[won[~ahead]] = True
            go.leave(stop)
        return state

    def _stop_short(self, go: _LineSearch) -> None:
        """Layouts whose trial length fell below ``min_step_m`` (or is NaN) have no improving step: they stop."""
        short = ~(go.length >= self.min_step_m)
        if np.count_nonzero(short):
            go.trial_m[short] = self.min_step_m
            go.leave(short)


class _LineSearch:
    """The layouts still ascending: row k is layout ``rows[k]`` of ``state``, its fields as there plus the step
    direction, current trial length [m] and steps taken; a layout that stops is written back and dropped."""

    def __init__(
        self, f: FbsObjective, bounds: FbsBounds, state: Ascent, rows: Rows, grad_norm: Array, max_step_m: float
    ):
        n = len(state.point)
        self.state, self.rows, self.f, self.bounds = state, rows, _rows(f, rows, n), _rows(bounds, rows, n)
        # With every layout going, the state's own arrays (changed in place or replaced, then written back).
        self.point, self.value, self.grad, self.trial_m = (
            x if len(rows) == n else x[rows] for x in (state.point, state.value, state.grad, state.trial_m)
        )
        # Steps taken: ``steps + offset`` (the steps every row took counted once in ``offset``); most >= max(steps).
        self.steps, self.offset, self.most = np.zeros(len(rows), dtype=np.intp), 0, 0
        self.begin(slice(None), grad_norm, max_step_m)

    @property
    def size(self) -> int:
        return len(self.rows)

    def begin(self, which: Rows | NDArray[np.bool_] | slice, grad_norm: Array, max_step_m: float) -> None:
        """Start a step of rows ``which`` (gradient norms ``grad_norm``): the last trial length, capped."""
        if isinstance(which, slice):  # every row: new arrays, without the copies into the old ones
            self.direction, self.length = self.grad / grad_norm[:, None], np.minimum(self.trial_m, max_step_m)
            return
        self.direction[which] = self.grad[which] / grad_norm[:, None]
        self.length[which] = np.minimum(self.trial_m[which], max_step_m)

    def accept(self, which: Rows | slice, new: Array, value: Array, trial_m: Array) -> Array:
        """Rows ``which`` move to ``new`` (objective ``value`` there); returns their new projected gradients' norms."""
        if isinstance(which, slice):  # every row, as in begin()
            _, grad = self.f.value_and_grad(new)
            self.grad = self.bounds.projected_gradient(new, grad)
            self.point, self.value, self.trial_m = new, value, trial_m
            self.offset += 1
            return norm(self.grad)
        _, grad = self.f.take(which).value_and_grad(new)
        grad = self.bounds.take(which).projected_gradient(new, grad)
        self.point[which], self.value[which], self.grad[which], self.trial_m[which] = new, value, grad, trial_m
        self.steps[which] += 1
        self.most += 1
        return norm(grad)

    def leave(self, stop: NDArray[np.bool_]) -> None:
        """Rows ``stop`` have stopped: write them back to the state and drop them."""
        if not np.count_nonzero(stop):
            return
        keep = np.flatnonzero(~stop)
        if len(keep) == 0 and len(self.rows) == len(self.state.point):  # all at once, never compacted
            self.state.point, self.state.value, self.state.grad = self.point, self.value, self.grad
            self.state.trial_m, self.rows = self.trial_m, keep
            return
        out = self.rows[stop]
        self.state.point[out], self.state.value[out] = self.point[stop], self.value[stop]
        self.state.grad[out], self.state.trial_m[out] = self.grad[stop], self.trial_m[stop]
        self.rows = self.rows[keep]
        if len(keep) == 0:
            return
        self.f, self.bounds = self.f.take(keep), self.bounds.take(keep)
        for name in ("point", "value", "grad", "trial_m", "direction", "length", "steps"):
            setattr(self, name, getattr(self, name)[keep])


@dataclass(frozen=True)
class FbsOutcome:
    """Result of :func:`optimise_fbs`: FBS position (3,) [m], the objective there (a float) and the next
    trial step length (a float) [m]; of L layouts (L, 3), (L,) and (L,)."""

    fbs: Array
    value: float | Array
    trial_m: float | Array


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
    trial_m: float | Array | None = None,
    objective: FbsObjective | None = None,
) -> FbsOutcome:
    """Maximise ``objective`` (P2's sum rate by default) over the FBS position from ``fbs``, of one layout or L.

    A layout stops when its projected gradient norm falls below ``tol``, when no step improves its
    objective, or after ``max_steps`` steps (T_F); row l of a batch is bit-for-bit layout l's answer alone.

    Parameters
    ----------
    fbs, uavs, gamma : ndarray (3,), (M, 3), (M,); or (L, 3), (L, M, 3), (L, M)
        Start FBS position [m], UAV positions [m] (they set the FBS floor) and power splits, of one layout or L.
    params : Params
    channel : ChannelModel
    max_steps : int
        T_F, the most steps per layout.
    tol : float
        Stop below this projected gradient norm (the objective's unit per metre: bit/s/m for R_t).
    rule : StepRule, optional
        :class:`BacktrackingStep` by default.
    trial_m : float or ndarray (L,), optional
        The first trial step length [m] (0 or omitted: no limit); a warm start passes back :attr:`FbsOutcome.trial_m`.
    objective : FbsObjective, optional
        Built from the same ``uavs`` (and ``gamma``); P2's :class:`SumRate` by default.

    Returns
    -------
    FbsOutcome
    """
    fbs = np.asarray(fbs, dtype=float)
    f = objective if objective is not None else SumRate(uavs, gamma, params, channel)
    one = fbs.ndim == 1
    if one:  # a batch of one
        fbs, uavs, f = fbs[None], uavs[None], OneLayout(f)
        trial_m = None if trial_m is None else np.array([trial_m], dtype=float)
    bounds = FbsBounds.for_uavs(uavs, params)
    trial = np.full(len(fbs), np.inf) if trial_m is None else np.asarray(trial_m, dtype=float)
    point = bounds.project(fbs)
    value, grad = f.value_and_grad(point)
    state = Ascent(point, value, bounds.projected_gradient(point, grad), np.where(trial == 0, np.inf, trial))
    state = (rule or BacktrackingStep()).ascend(f, bounds, state, max_steps, tol)
    if one:
        return FbsOutcome(state.point[0], float(state.value[0]), float(state.trial_m[0]))
    return FbsOutcome(state.point, state.value, state.trial_m)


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
    "FbsBounds",
    "FbsObjective",
    "FbsOutcome",
    "FixedStep",
    "LayoutRows",
    "OneLayout",
    "StepRule",
    "SumRate",
    "make_rule",
    "optimise_fbs",
]
