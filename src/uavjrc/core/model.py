"""The system model of docs/reference.md §2 as vectorised numpy functions.

Arrays have an axis over UAVs: positions ``(M, 3)`` in metres,
power split factors ``gamma`` ``(M,)`` in [0, 1]. Any axes before it are
independent layouts (a batch, e.g. ``(L, M, 3)``): every sum over UAVs is
an ``axis=-1`` reduction and every product with a matrix a stacked
``matmul``, so each layout gets bit-for-bit the figures it gets alone.
Equation numbers are the paper's.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from .channel import ChannelModel, FixedProbabilityChannel, squared_norm
from .numeric import Array
from .params import Params

PAPER_CHANNEL = FixedProbabilityChannel()


_VECDOT = getattr(np, "vecdot", None)  # numpy >= 2.0
_VECMAT = getattr(np, "vecmat", None)  # numpy >= 2.2


def dot(a: Array, b: Array) -> Array:
    """``a @ b`` over the last axis, row by row for leading axes: the bits of the 1-D ``a @ b``.

    ``np.vecdot`` (or a stacked ``matmul`` of (1, k) by (k, 1) slices) runs the
    same BLAS dot on each row as the 1-D product.
    """
    if _VECDOT is not None:
        return _VECDOT(a, b)
    return (a[..., None, :] @ b[..., :, None])[..., 0, 0]


def vecmat(w: Array, a: Array) -> Array:
    """``w @ a`` for weights (..., M) and rows (..., M, k), row by row: the bits of the 1-D ``w @ a``."""
    if _VECMAT is not None:
        return _VECMAT(w, a)
    return (w[..., None, :] @ a)[..., 0, :]


def norm(v: Array) -> Array:
    """Euclidean norm over the last axis, the bits of ``np.linalg.norm`` of each 1-D row."""
    return np.sqrt(dot(v, v))


def row_norm(vectors: Array) -> Array:
    """Euclidean norm of each row of ``vectors`` (..., M, k)."""
    return np.sqrt(squared_norm(vectors))


def radar_power(gamma: ArrayLike, params: Params) -> Array:
    """Radar transmit power p^r = (1 - gamma) p_t [W]."""
    return (1.0 - np.asarray(gamma, dtype=float)) * params.p_total_w


def comm_power(gamma: ArrayLike, params: Params) -> Array:
    """Comms transmit power p^c = gamma p_t [W]."""
    return np.asarray(gamma, dtype=float) * params.p_total_w


def radar_constant(rcs: ArrayLike, params: Params) -> Array:
    """g^T g^R lambda^2 sigma / ((4 pi)^3 Gamma B^r) [m^4 / W], shared by eqs. (1) and (4)."""
    numerator = params.gain_uav_tx * params.gain_uav_rx * params.wavelength_m**2
    denominator = (4.0 * math.pi) ** 3 * params.radar_noise_j * params.bandwidth_radar_hz
    return numerator * np.asarray(rcs, dtype=float) / denominator


def target_distance(uavs: Array, targets: Array) -> Array:
    """d_mn of eq. (2): 3-D distance from each UAV to its ground target [m].

    ``targets`` may be ``(..., M, 2)`` ground coordinates or ``(..., M, 3)`` with z = 0.
    """
    offset = uavs.copy()
    offset[..., :2] -= targets[..., :2]
    return row_norm(offset)


def radar_snr(gamma: ArrayLike, distance: ArrayLike, rcs: ArrayLike, params: Params) -> Array:
    """Radar SNR eta_m of eq. (1) [linear] at UAV-target distance ``distance`` [m]."""
    d = np.asarray(distance, dtype=float)
    return radar_power(gamma, params) * radar_constant(rcs, params) / d**4


def radar_range(gamma: ArrayLike, rcs: ArrayLike, params: Params) -> Array:
    """Maximum detection range R_m of eq. (4) [m] at SNR eta_min."""
    return (radar_power(gamma, params) * radar_constant(rcs, params) / params.snr_min) ** 0.25


def channel_gain(uavs: Array, fbs: ArrayLike, params: Params, channel: ChannelModel = PAPER_CHANNEL) -> Array:
    """Average channel power gain h_m between each UAV (..., M, 3) and the FBS (..., 3), eq. (5)."""
    return channel.gain(uavs - np.asarray(fbs, dtype=float)[..., None, :], params)


def received_power(gamma: ArrayLike, gain: ArrayLike, params: Params) -> Array:
    """Power of each UAV's comms signal at the FBS: p^c g^T g_h^R h [W]."""
    return comm_power(gamma, params) * params.gain_uav_tx * params.gain_fbs_rx * np.asarray(gain)


def sinr_from_received(received: Array, total_received: float | Array, params: Params) -> Array:
    """SINR of eq. (6) given own received power and the total at the FBS.

    All UAVs share one comms channel, so the interference to UAV m is the
    total received power minus its own.
    """
    interference = np.maximum(total_received - received, 0.0)
    return received / (interference + params.comm_noise_w)


def sinr(received: Array, params: Params) -> Array:
    """SINR of eq. (6) for every UAV from the vector of received powers (..., M) [W]."""
    return sinr_from_received(received, received.sum(axis=-1, keepdims=True), params)


def rate_from_sinr(sinr_values: ArrayLike, params: Params) -> Array:
    """Shannon rate r_m = B^c log2(1 + Psi_m) of eq. (7) [bit/s]."""
    return params.bandwidth_comm_hz * np.log1p(np.asarray(sinr_values)) / math.log(2.0)


def rates(
    uavs: Array,
    gamma: ArrayLike,
    fbs: ArrayLike,
    params: Params,
    channel: ChannelModel = PAPER_CHANNEL,
) -> Array:
    """Data rate of every UAV to the FBS [bit/s] (eqs. 5-7)."""
    received = received_power(gamma, channel_gain(uavs, fbs, params, channel), params)
    return rate_from_sinr(sinr(received, params), params)


def sum_rate_and_grad(
    received_unit: Array, delta: Array, params: Params, channel: ChannelModel = PAPER_CHANNEL
) -> tuple[float | Array, Array]:
    """Sum rate R_t [bit/s] and its exact gradient with respect to the FBS position [bit/s/m].

    Parameters
    ----------
    received_unit : ndarray (..., M)
        ``p^c g^T g_h^R`` per UAV [W], the received power per unit channel gain.
    delta : ndarray (..., M, 3)
        UAV minus FBS positions [m].
    params : Params
    channel : ChannelModel

    Returns
    -------
    float or ndarray (...)
        R_t (a float for one layout).
    ndarray (..., 3)
        Its gradient.
    """
    h, dh_ddelta = channel.gain_grad(delta, params)
    s = received_unit * h
    total = s.sum(axis=-1, keepdims=True)
    denom = total - s + params.comm_noise_w  # interference + noise, per UAV
    scale = params.bandwidth_comm_hz / math.log(2.0)
    # d S_u / d L = -received_unit_u dh_u/d delta_u (the gain depends on q - L only).
    ds = -(received_unit[..., None] * dh_ddelta)
    dtotal = ds.sum(axis=-2)
    inv_denom = 1.0 / denom
    # r_m = scale [log(total + N) - log(denom_m)], so the sum's gradient needs only
    # three O(M) reductions: M dtotal / (total + N) - sum_m (dtotal - ds_m) / denom_m.
    m = s.shape[-1]
    grad = m * dtotal / (total + params.comm_noise_w) - dtotal * inv_denom.sum(axis=-1, keepdims=True)
    grad = grad + vecmat(inv_denom, ds)
    return scalar(scale * np.log1p(s * inv_denom).sum(axis=-1)), scale * grad


def sum_rate(
    received_unit: Array, delta: Array, params: Params, channel: ChannelModel = PAPER_CHANNEL
) -> float | Array:
    """Sum rate R_t [bit/s] for UAV-minus-FBS offsets ``delta`` (..., M, 3) (value only, for line searches)."""
    s = received_unit * channel.gain(delta, params)
    total = s.sum(axis=-1, keepdims=True)
    denom = total - s + params.comm_noise_w
    scale = params.bandwidth_comm_hz / math.log(2.0)
    return scalar(scale * np.log1p(s / denom).sum(axis=-1))


def scalar(x: Array) -> float | Array:
    """A float for one layout (0-d), the array for a batch."""
    return float(x) if x.ndim == 0 else x
