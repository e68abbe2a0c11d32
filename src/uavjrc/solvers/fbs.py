"""FBS placement, problem P2: maximise the sum rate R_t over the FBS position.

Projected gradient ascent with the exact gradient of
:func:`uavjrc.model.sum_rate_and_grad`, on the box ``[X_min, X_max] x
[Y_min, Y_max] x [max_m H_m + d_h, H_max]``. The step-size rule is a
strategy object: :class:`FixedStep` is the paper's ``L += alpha grad f``;
:class:`BacktrackingStep` (the default) walks along the gradient direction a
distance capped in metres and halves it until R_t rises, which works at any
scale of the rate without tuning alpha.

The function ascended is a strategy object too: any :class:`FbsObjective`
(``value`` and ``value_and_grad`` of the FBS position, built from the UAVs'
state). :class:`SumRate` is P2 and the default; the fair objectives live in
:mod:`uavjrc.solvers.fbs_objectives`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from .. import model
from ..channel import ChannelModel
from ..params import Params

Array = NDArray[np.float64]


@dataclass(frozen=True)
class FbsBounds:
    """Box of allowed FBS positions [m]; ``lo[2]`` is max UAV height + d_h (capped at H_max)."""

    lo: Array
    hi: Array

    @classmethod
    def for_uavs(cls, uavs: Array, params: Params) -> FbsBounds:
        floor = min(float(uavs[:, 2].max()) + params.d_h_m, params.h_max_m)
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


class FbsObjective(Protocol):
    """A smooth function of the FBS position to maximise, for fixed UAVs."""

    def value(self, fbs: Array) -> float:
        """The objective with the FBS at ``fbs`` [m]."""
        ...

    def value_and_grad(self, fbs: Array) -> tuple[float, Array]:
        """The objective and its gradient with respect to the FBS position (per metre)."""
        ...


class SumRate:
    """R_t and its gradient as a function of the FBS position, for fixed UAVs.

    Parameters
    ----------
    uavs : ndarray (M, 3)
        UAV positions [m].
    gamma : ndarray (M,)
        Power split factors.
    """

    def __init__(self, uavs: Array, gamma: Array, params: Params, channel: ChannelModel):
        self.uavs = uavs
        self.received_unit = model.comm_power(gamma, params) * params.gain_uav_tx * params.gain_fbs_rx
        self.params = params
        self.channel = channel
        self.evaluations = 0

    def value(self, fbs: Array) -> float:
        """R_t [bit/s] with the FBS at ``fbs``."""
        self.evaluations += 1
        return model.sum_rate(self.received_unit, self.uavs - fbs, self.params, self.channel)

    def value_and_grad(self, fbs: Array) -> tuple[float, Array]:
        """R_t [bit/s] and its gradient [bit/s/m]."""
        self.evaluations += 1
        return model.sum_rate_and_grad(self.received_unit, self.uavs - fbs, self.params, self.channel)


@dataclass
class Ascent:
    """State of the ascent, passed from step to step: point [m], R_t, projected gradient, trial length [m]."""

    point: Array
    value: float
    grad: Array
    trial_m: float


class StepRule(Protocol):
    """One ascent step ``state -> state``; returning the same point means no step improves R_t."""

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
    """Move along the gradient at most ``max_step_m``; halve until R_t rises (Armijo).

    The trial length starts at twice the last accepted one (capped), so a
    warm-started FBS near its optimum spends few evaluations. Returns the
    unchanged point when no step of at least ``min_step_m`` improves R_t.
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
    """Result of :func:`optimise_fbs`: position [m], objective value (R_t [bit/s] for P2),
    projected-gradient norm, steps, objective evaluations and the next trial step length [m]."""

    fbs: Array
    rate_total_bps: float
    grad_norm: float
    steps: int
    evaluations: int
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
    """Solve P2 (or maximise ``objective``) from ``fbs`` by projected gradient ascent.

    Stops when the projected gradient norm falls below ``tol`` (in the
    objective's unit per metre; bit/s/m for P2), when no step improves the
    objective, or after ``max_steps`` steps (T_F). ``trial_m`` is the first
    trial step length of the backtracking rule (callers that warm-start pass
    back :attr:`FbsOutcome.trial_m`). ``objective`` defaults to
    :class:`SumRate` of ``uavs`` and ``gamma`` (P2).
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
    return FbsOutcome(
        state.point, state.value, float(np.linalg.norm(state.grad)), steps, getattr(f, "evaluations", 0), state.trial_m
    )


def make_rule(name: str, lr: float, max_step_m: float) -> StepRule:
    """Step rule from its option name: ``backtracking`` (default) or ``fixed`` (the paper's)."""
    if name == "fixed":
        return FixedStep(alpha=lr)
    if name == "backtracking":
        return BacktrackingStep(max_step_m=max_step_m)
    raise ValueError(f"unknown fbs_rule {name!r}; choose 'backtracking' or 'fixed'")
