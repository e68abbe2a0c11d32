"""FBS objectives beyond P2, registered by name for the option ``fbs_objective`` (docs/solvers.md, "FBS objectives").

Each is an :class:`~uavjrc.solvers.fbs.FbsObjective` built from an :class:`FbsView`; from a batched view,
one of L layouts whose row l is bit-for-bit layout l's alone.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Annotated

import numpy as np
from pydantic import AfterValidator

from ..core import model
from ..core.channel import ChannelModel, maps_batches
from ..core.model import dot, vecmat
from ..core.numeric import Array
from ..core.params import Params
from .fbs import FbsObjective, LayoutRows, OneLayout, SumRate


def _registered(name: str) -> str:
    if name not in OBJECTIVES:
        raise ValueError(f"is not a registered FBS objective; choose one of {', '.join(OBJECTIVES)}")
    return name


#: The ``fbs_objective=`` option: any name in :data:`OBJECTIVES` (see :func:`register_objective`).
FbsObjectiveName = Annotated[str, AfterValidator(_registered)]
#: Soft-min temperature of ``max_min_rate`` (per unit of rate margin r_m / R_min).
SOFTMIN_TEMPERATURE = 4.0
#: Weight of ``sensing``'s C1 barrier relative to the normalised radar objective (about the share it costs).
BARRIER_WEIGHT = 1e-3
#: Below this radar slack eta_m / eta_min - 1 the log barrier goes on as its quadratic Taylor form (no log(<0)).
BARRIER_KNEE = 1e-6
#: Factor of ``fbs_tol`` for the dimensionless objectives: its relative precision on R_t (about 1e6 bit/s).
DIMENSIONLESS_TOL = 1e-6


@dataclass(frozen=True)
class FbsView:
    """What the FBS knows when it places itself; row m is UAV m, and every array may lead with a layout axis (L,).

    Attributes
    ----------
    uavs, fbs : ndarray (M, 3), (3,)
        Reported UAV positions and where the FBS is now [m].
    gamma : ndarray (M,)
        Power splits (the FBS infers them from the received power it measures).
    targets, rcs, weights : ndarray (M, 2), (M,), (M,)
        The mission's targets [m], their RCS [m^2] and objective weights (summing to one).
    """

    uavs: Array
    gamma: Array
    fbs: Array
    targets: Array
    rcs: Array
    weights: Array


class MaxMinRate(SumRate):
    """Soft minimum of the rate margins r_m / R_min (dimensionless), maximised; P2's received powers."""

    def __init__(self, view: FbsView, params: Params, channel: ChannelModel):
        super().__init__(view.uavs, view.gamma, params, channel)
        self.scale = params.bandwidth_comm_hz / math.log(2.0) / (params.rate_min_bps or 1.0)

    def _margins(self, h: Array) -> tuple[Array, Array, Array]:
        s = self.received_unit * h
        total = s.sum(axis=-1, keepdims=True)
        denom = total - s + self.params.comm_noise_w
        return self.scale * np.log1p(s / denom), denom, total

    def _softmin(self, margins: Array) -> tuple[float | Array, Array]:
        low = margins.min(axis=-1, keepdims=True)
        expo = np.exp(-SOFTMIN_TEMPERATURE * (margins - low))
        esum = expo.sum(axis=-1, keepdims=True)
        log_sum = np.array([math.log(v) for v in esum.ravel()]).reshape(esum.shape)  # math.log: see docs/solvers.md
        return model.scalar((low - log_sum / SOFTMIN_TEMPERATURE)[..., 0]), expo / esum

    def value(self, fbs: Array) -> float | Array:
        margins, _, _ = self._margins(self.channel.gain(self.uavs - fbs[..., None, :], self.params))
        return self._softmin(margins)[0]

    def value_and_grad(self, fbs: Array) -> tuple[float | Array, Array]:
        h, dh_ddelta = self.channel.gain_grad(self.uavs - fbs[..., None, :], self.params)
        margins, denom, total = self._margins(h)
        value, share = self._softmin(margins)
        ds = -(self.received_unit[..., None] * dh_ddelta)  # d S_m / d L
        dtotal = ds.sum(axis=-2)
        weight = share / denom
        # r_m = scale [log(total + N) - log(denom_m)]: three O(M) reductions, as for P2.
        grad = share.sum(axis=-1, keepdims=True) * dtotal / (total + self.params.comm_noise_w)
        grad = grad - dtotal * weight.sum(axis=-1, keepdims=True) + vecmat(weight, ds)
        return value, self.scale * grad


def common_power_w(m: int, params: Params) -> float:
    """P* = Psi N / (1 - (M - 1) Psi) [W]: the equal received power that gives every UAV R_min (if
    (M - 1) Psi >= 1 none does: the noise-limited Psi N, only the shape of ``least_power`` matters then)."""
    psi, noise = params.sinr_min, params.comm_noise_w
    room = 1.0 - (m - 1) * psi
    return psi * noise / room if room > 0 else psi * noise


class LeastPower(LayoutRows):
    """Minus the mean gamma the UAVs need for R_min at the common received power P*."""

    per_layout = ("uavs",)

    def __init__(self, view: FbsView, params: Params, channel: ChannelModel):
        self.uavs = view.uavs
        self.need = common_power_w(view.uavs.shape[-2], params) / params.full_power_received_w
        self.params = params
        self.channel = channel

    def value(self, fbs: Array) -> float | Array:
        gain = self.channel.gain(self.uavs - fbs[..., None, :], self.params)
        return model.scalar(-self.need * np.mean(1.0 / gain, axis=-1))

    def value_and_grad(self, fbs: Array) -> tuple[float | Array, Array]:
        h, dh_ddelta = self.channel.gain_grad(self.uavs - fbs[..., None, :], self.params)
        # d(1/h)/dL = dh/d delta / h^2 (delta = q - L).
        grad = -self.need * np.mean(dh_ddelta / (h * h)[..., None], axis=-2)
        return model.scalar(-self.need * np.mean(1.0 / h, axis=-1)), grad


def barrier(slack: Array) -> tuple[Array, Array]:
    """log(slack) and its derivative, continued below :data:`BARRIER_KNEE` by the quadratic Taylor form."""
    k = BARRIER_KNEE
    below = slack < k
    if not below.any():  # the common case, at a fraction of the cost
        return np.log(slack), 1.0 / slack
    safe = np.where(below, k, slack)
    dx = slack - k
    value = np.where(below, math.log(k) + dx / k - dx * dx / (2 * k * k), np.log(safe))
    slope = np.where(below, 1.0 / k - dx / (k * k), 1.0 / safe)
    return value, slope


class Sensing(LayoutRows):
    """Weighted radar SNR at the least comms power for R_min, with a C1 barrier (dimensionless).

    UAV m keeps its position q_m and would transmit the received power
    ``need_m = Psi (I_m + N)`` that R_min needs at the interference I_m the
    FBS measures, so gamma_m(L) = need_m / (p_t g^T g_h^R h_m(L)) and
    eta_m(L) = (1 - gamma_m(L)) p_t K sigma_m / d_mn^4. The value is
    ``sum_m w_m eta_m(L) / F + (BARRIER_WEIGHT / M) sum_m B(eta_m(L) / eta_min - 1)``
    with F = sum_m w_m p_t K sigma_m / d_mn^4 (the value at gamma = 0) and B the
    extended log barrier of :func:`barrier`.
    """

    per_layout = ("uavs", "need", "full_snr", "scale", "weights")

    def __init__(
        self,
        view: FbsView,
        params: Params,
        channel: ChannelModel,
        *,
        uavs: Array | None = None,
        need_w: Array | float | None = None,
        scale: float | Array | None = None,
    ):
        """The objective of ``view``; or of UAVs at ``uavs`` [m] that need received power ``need_w`` [W],
        with F fixed at ``scale`` (one per layout for a batch)."""
        if need_w is None:
            gain = model.channel_gain(view.uavs, view.fbs, params, channel)
            received = model.received_power(view.gamma, gain, params)
            need_w = params.sinr_min * (received.sum(axis=-1, keepdims=True) - received + params.comm_noise_w)
        self.uavs = view.uavs if uavs is None else uavs
        self.need = np.asarray(need_w, dtype=float) / params.full_power_received_w
        dist = model.target_distance(self.uavs, view.targets)
        self.full_snr = model.radar_snr(np.zeros(dist.shape), dist, view.rcs, params)  # eta at gamma = 0
        self.scale = model.scalar(np.sum(view.weights * self.full_snr, axis=-1)) if scale is None else scale
        self.weights = view.weights / np.asarray(self.scale)[..., None]
        self.barrier_weight = BARRIER_WEIGHT / dist.shape[-1]
        self.snr_min = params.snr_min
        self.params = params
        self.channel = channel

    def _value(self, h: Array) -> tuple[float | Array, Array]:
        snr = (1.0 - self.need / h) * self.full_snr
        value, slope = barrier(snr / self.snr_min - 1.0)
        total = model.scalar(dot(self.weights, snr) + self.barrier_weight * value.sum(axis=-1))
        return total, self.weights + self.barrier_weight * slope / self.snr_min  # d value / d eta_m

    def value(self, fbs: Array) -> float | Array:
        return self._value(self.channel.gain(self.uavs - fbs[..., None, :], self.params))[0]

    def value_and_grad(self, fbs: Array) -> tuple[float | Array, Array]:
        h, dh_ddelta = self.channel.gain_grad(self.uavs - fbs[..., None, :], self.params)
        value, d_snr = self._value(h)
        # eta_m = (1 - need_m / h_m) eta0_m, so d eta_m / dL = -eta0_m need_m / h_m^2 dh_m/d delta (delta = q - L).
        d_snr_dl = -(self.full_snr * self.need / (h * h))[..., None] * dh_ddelta
        return value, vecmat(d_snr, d_snr_dl)


Factory = Callable[[FbsView, Params, ChannelModel], FbsObjective]
#: name -> (factory, factor from ``fbs_tol`` [bit/s/m] to the objective's gradient unit).
OBJECTIVES: dict[str, tuple[Factory, Callable[[Params], float]]] = {
    "sum_rate": (lambda v, p, c: SumRate(v.uavs, v.gamma, p, c), lambda p: 1.0),
    "max_min_rate": (MaxMinRate, lambda p: 1.0 / (p.rate_min_bps or 1.0)),
    "least_power": (LeastPower, lambda p: DIMENSIONLESS_TOL),
    "sensing": (Sensing, lambda p: DIMENSIONLESS_TOL),
}


#: The objectives whose factories also take a batched :class:`FbsView`; solves run any other layout by layout.
BATCHED: set[str] = set(OBJECTIVES)


def batch_capable(objective: str, channel: ChannelModel) -> bool:
    """Whether layouts may share one batched FBS ascent (a batch-capable objective and channel), or run one by one."""
    return objective in BATCHED and maps_batches(channel)


def register_objective(
    name: str, factory: Factory, tol_factor: Callable[[Params], float] = lambda p: 1.0, *, batched: bool = False
) -> None:
    """Make ``fbs_objective=name`` available to every method that places the FBS.

    ``factory(view, params, channel)`` gives the :class:`~uavjrc.solvers.fbs.FbsObjective` of the UAVs in
    ``view``; ``tol_factor(params)`` turns ``fbs_tol`` [bit/s/m] into its gradient unit (1 for bit/s);
    ``batched``: ``factory`` also takes a batched view (rows bit-for-bit the one-layout objectives), so
    batched solves batch it.
    """
    OBJECTIVES[name] = (factory, tol_factor)
    if batched:
        BATCHED.add(name)
    else:
        BATCHED.discard(name)


def make_objective(
    name: str, view: FbsView, params: Params, channel: ChannelModel, tol: float
) -> tuple[FbsObjective, float]:
    """The objective registered as ``name`` for ``view``, and ``tol`` [bit/s/m] in its gradient unit (a batch of
    one for an objective not registered ``batched``, whose batched ``view`` holds one layout: :func:`batch_capable`)."""
    factory, tol_factor = OBJECTIVES[_registered(name)]
    if view.fbs.ndim == 2 and name not in BATCHED:
        view = FbsView(*(np.asarray(getattr(view, f.name))[0] for f in fields(view)))
        return OneLayout(factory(view, params, channel)), tol * tol_factor(params)
    return factory(view, params, channel), tol * tol_factor(params)


__all__ = [
    "BATCHED",
    "OBJECTIVES",
    "FbsObjectiveName",
    "FbsView",
    "LeastPower",
    "MaxMinRate",
    "Sensing",
    "barrier",
    "batch_capable",
    "common_power_w",
    "make_objective",
    "register_objective",
]
