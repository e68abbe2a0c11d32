"""FBS placement, problem P2: maximise the sum rate R_t over the FBS position.

Projected gradient ascent with the exact gradient of
:func:`uavjrc.model.sum_rate_and_grad`, on the box ``[X_min, X_max] x
[Y_min, Y_max] x [max_m H_m + d_h, H_max]``. The step-size rule is a
strategy object: :class:`FixedStep` is the paper's ``L += alpha grad f``;
:class:`BacktrackingStep` (the default) walks along the gradient direction a
distance capped in metres and halves it until R_t rises, which works at any
scale of the rate without tuning alpha.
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

    def __call__(self, fbs: Array) -> tuple[float, Array]:
        self.evaluations += 1
        return model.sum_rate_and_grad(self.received_unit, self.uavs - fbs, self.params, self.channel)


class StepRule(Protocol):
    """One ascent step: from ``point`` (with value and projected gradient) to the next point."""

    def step(
        self, f: SumRate, bounds: FbsBounds, point: Array, value: float, grad: Array
    ) -> tuple[Array, float, Array]: ...


@dataclass(frozen=True)
class FixedStep:
    """The paper's rule (20): L <- proj(L + alpha grad f), alpha in m^2 s/bit."""

    alpha: float = 1e-3

    def step(
        self, f: SumRate, bounds: FbsBounds, point: Array, value: float, grad: Array
    ) -> tuple[Array, float, Array]:
        new = bounds.project(point + self.alpha * grad)
        new_value, new_grad = f(new)
        return new, new_value, new_grad


@dataclass(frozen=True)
class BacktrackingStep:
    """Move at most ``max_step_m`` along the gradient; halve until R_t rises (Armijo).

    Returns the unchanged point when no step of at least ``min_step_m``
    improves R_t, which the caller treats as convergence.
    """

    max_step_m: float = 10.0
    min_step_m: float = 1e-3
    armijo: float = 1e-4

    def step(
        self, f: SumRate, bounds: FbsBounds, point: Array, value: float, grad: Array
    ) -> tuple[Array, float, Array]:
        direction = grad / np.linalg.norm(grad)
        length = self.max_step_m
        while length >= self.min_step_m:
            new = bounds.project(point + length * direction)
            new_value, new_grad = f(new)
            if new_value >= value + self.armijo * float(grad @ (new - point)) and new_value > value:
                return new, new_value, new_grad
            length *= 0.5
        return point, value, grad


@dataclass(frozen=True)
class FbsOutcome:
    """Result of :func:`optimise_fbs`: position [m], R_t [bit/s], projected-gradient norm, steps."""

    fbs: Array
    rate_total_bps: float
    grad_norm: float
    steps: int
    evaluations: int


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
) -> FbsOutcome:
    """Solve P2 from ``fbs`` by projected gradient ascent.

    Stops when the projected gradient norm falls below ``tol`` [bit/s/m],
    when a step no longer moves the FBS, or after ``max_steps`` steps (T_F).
    """
    rule = rule or BacktrackingStep()
    bounds = FbsBounds.for_uavs(uavs, params)
    f = SumRate(uavs, gamma, params, channel)
    point = bounds.project(np.asarray(fbs, dtype=float))
    value, grad = f(point)
    grad = bounds.projected_gradient(point, grad)
    steps = 0
    while steps < max_steps and np.linalg.norm(grad) >= tol:
        new, value, new_grad = rule.step(f, bounds, point, value, grad)
        steps += 1
        if np.array_equal(new, point):
            break
        point, grad = new, bounds.projected_gradient(new, new_grad)
    return FbsOutcome(point, value, float(np.linalg.norm(grad)), steps, f.evaluations)


def make_rule(name: str, lr: float, max_step_m: float) -> StepRule:
    """Step rule from its option name: ``backtracking`` (default) or ``fixed`` (the paper's)."""
    if name == "fixed":
        return FixedStep(alpha=lr)
    if name == "backtracking":
        return BacktrackingStep(max_step_m=max_step_m)
    raise ValueError(f"unknown fbs_rule {name!r}; choose 'backtracking' or 'fixed'")
