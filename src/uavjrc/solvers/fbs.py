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

The function ascended is a strategy object too: any :class:`FbsObjective`
(``value`` and ``value_and_grad`` of the FBS position, built from the UAVs'
state). :class:`SumRate` is P2 and the default; the fair objectives live in
:mod:`uavjrc.solvers.fbs_objectives`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from .. import model
from ..channel import ChannelModel
from ..params import Params
from ..system import fbs_floor

Array = NDArray[np.float64]


@dataclass(frozen=True)
class FbsBounds:
    """Box of allowed FBS positions [m]; ``lo[2]`` is max UAV height + d_h (capped at H_max)."""

    lo: Array
    hi: Array

    @classmethod
    def for_uavs(cls, uavs: Array, params: Params) -> FbsBounds:
        floor = fbs_floor(uavs[:, 2], params)
        return cls(
            np.array([params.x_min_m, params.y_min_m, floor]),
            np.array([params.x_max_m, params.y_max_m, params.h_max_m]),
        )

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


class SumRate:
    """P2: the sum rate R_t [bit/s] and its gradient [bit/s/m] as a function of the FBS position.

    Parameters
    ----------
    uavs : ndarray (M, 3)
        UAV positions [m].
    gamma : ndarray (M,)
        Power split factors.
    params : Params
    channel : ChannelModel
    """

    def __init__(self, uavs: Array, gamma: Array, params: Params, channel: ChannelModel):
        self.uavs = uavs
        self.received_unit = model.comm_power(gamma, params) * params.gain_uav_tx * params.gain_fbs_rx
        self.params = params
        self.channel = channel

    def value(self, fbs: Array) -> float:
        """R_t [bit/s] with the FBS at ``fbs``."""
        return model.sum_rate(self.received_unit, self.uavs - fbs, self.params, self.channel)

    def value_and_grad(self, fbs: Array) -> tuple[float, Array]:
        """R_t [bit/s] and its gradient [bit/s/m]."""
        return model.sum_rate_and_grad(self.received_unit, self.uavs - fbs, self.params, self.channel)


@dataclass
class Ascent:
    """State of the ascent, passed from step to step: point [m], objective, projected gradient, trial length [m]."""

    point: Array
    value: float
    grad: Array
    trial_m: float


class StepRule(Protocol):
    """One ascent step ``state -> state`` of any objective; returning the same point means no step improves it."""

    def step(self, f: FbsObjective, bounds: FbsBounds, state: Ascent) -> Ascent: ...


@dataclass(frozen=True)
class FixedStep:
    """The paper's rule (20): L <- proj(L + alpha grad f), alpha in m^2 s/bit."""

    alpha: float = 1e-3

    def step(self, f: FbsObjective, bounds: FbsBounds, state: Ascent) -> Ascent:
        new = bounds.project(state.point + self.alpha * state.grad)
        value, grad = f.value_and_grad(new)
        return Ascent(new, value, bounds.projected_gradient(new, grad), state.trial_m)


@dataclass(frozen=True)
class BacktrackingStep:
    """Move along the gradient at most ``max_step_m``; halve until the objective rises (Armijo).

    The trial length starts at twice the last accepted one (capped), so a
    warm-started FBS near its optimum spends few evaluations. Returns the
    unchanged point when no step of at least ``min_step_m`` improves the objective.
    """

    max_step_m: float = 10.0
    min_step_m: float = 0.01
    armijo: float = 1e-4

    def step(self, f: FbsObjective, bounds: FbsBounds, state: Ascent) -> Ascent:
        direction = state.grad / np.linalg.norm(state.grad)
        length = min(state.trial_m, self.max_step_m)
        while length >= self.min_step_m:
            new = bounds.project(state.point + length * direction)
            value = f.value(new)
            rise = value - state.value
            if rise > 0 and rise >= self.armijo * float(state.grad @ (new - state.point)):
                _, grad = f.value_and_grad(new)
                return Ascent(new, value, bounds.projected_gradient(new, grad), min(2 * length, self.max_step_m))
            length *= 0.5
        return Ascent(state.point, state.value, state.grad, self.min_step_m)


@dataclass(frozen=True)
class FbsOutcome:
    """Result of :func:`optimise_fbs`: FBS position [m], the objective there and the next trial step length [m]."""

    fbs: Array
    value: float
    trial_m: float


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
    """
    rule = rule or BacktrackingStep()
    bounds = FbsBounds.for_uavs(uavs, params)
    f = objective if objective is not None else SumRate(uavs, gamma, params, channel)
    point = bounds.project(np.asarray(fbs, dtype=float))
    value, grad = f.value_and_grad(point)
    state = Ascent(point, value, bounds.projected_gradient(point, grad), trial_m or np.inf)
    steps = 0
    while steps < max_steps and np.linalg.norm(state.grad) >= tol:
        new = rule.step(f, bounds, state)
        steps += 1
        moved = not np.array_equal(new.point, state.point)
        state = new
        if not moved:
            break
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
    "StepRule",
    "SumRate",
    "make_rule",
    "optimise_fbs",
]
