"""Air-to-air channel models between UAVs and the FBS (eq. 5 and alternatives).

A channel model is a strategy object: it maps the UAV-to-FBS offset vectors
``delta = q_m - L_h`` (shape ``(M, 3)``, metres) to the average channel power
gain ``h_m`` (linear, shape ``(M,)``) and its gradient with respect to
``delta``. Because the gain depends on the offset only, the gradient with
respect to the FBS position is the negative of the one returned here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from .params import Params

Array = NDArray[np.float64]


@runtime_checkable
class ChannelModel(Protocol):
    """Interface every channel model implements."""

    name: str

    def gain(self, delta: Array, params: Params) -> Array:
        """Average channel power gain h for offsets ``delta`` (M, 3) [m] -> (M,)."""
        ...

    def gain_grad(self, delta: Array, params: Params) -> tuple[Array, Array]:
        """Gain (M,) and its gradient d h / d delta (M, 3) [1/m]."""
        ...


@dataclass(frozen=True)
class FixedProbabilityChannel:
    """The paper's model, eq. (5): h = K0^-1 d^-2 [xi_LoS mu_LoS + xi_NLoS mu_NLoS]^-1.

    The LoS/NLoS probabilities are the fixed numbers ``los_prob`` and
    ``nlos_prob`` of :class:`~uavjrc.params.Params` (0.95 and 0.5 in Table I;
    they need not sum to one, as in the paper).
    """

    name: str = "fixed"

    @staticmethod
    def attenuation(params: Params) -> float:
        """Bracketed attenuation sum of eq. (5) (1.475 with the defaults)."""
        return params.los_prob * params.mu_los + params.nlos_prob * params.mu_nlos

    def _scale(self, params: Params) -> float:
        return 1.0 / (params.k0 * self.attenuation(params))

    def gain(self, delta: Array, params: Params) -> Array:
        return self._scale(params) / np.einsum("ij,ij->i", delta, delta)

    def gain_grad(self, delta: Array, params: Params) -> tuple[Array, Array]:
        d2 = np.einsum("ij,ij->i", delta, delta)
        h = self._scale(params) / d2
        return h, (-2.0 * h / d2)[:, None] * delta


@dataclass(frozen=True)
class ElevationAngleChannel:
    """Elevation-dependent LoS probability (Al-Hourani et al., 2014).

    xi_LoS(theta) = 1 / (1 + a exp(-b (theta - a))), theta the elevation angle
    in degrees between UAV and FBS, xi_NLoS = 1 - xi_LoS, and
    h = K0^-1 d^-2 [xi_LoS mu_LoS + xi_NLoS mu_NLoS]^-1. The defaults
    a = 9.61, b = 0.16 are the suburban S-curve.
    """

    a: float = 9.61
    b: float = 0.16
    name: str = "elevation"

    def _los(self, delta: Array) -> tuple[Array, Array, Array]:
        """LoS probability, d^2, and d(theta_deg)/d(delta)."""
        d2 = np.einsum("ij,ij->i", delta, delta)
        dz = np.abs(delta[:, 2])
        horiz = np.sqrt(np.maximum(d2 - dz * dz, 0.0))
        theta = np.degrees(np.arctan2(dz, horiz))
        xi = 1.0 / (1.0 + self.a * np.exp(-self.b * (theta - self.a)))
        # theta = atan2(|dz|, rho): d theta / d delta = (-dz * rho_hat, rho) / d^2 in the
        # horizontal and vertical directions; rho_hat undefined straight overhead (set 0).
        with np.errstate(invalid="ignore", divide="ignore"):
            rho_hat = np.where(horiz[:, None] > 0, delta[:, :2] / horiz[:, None], 0.0)
        dtheta = np.empty_like(delta)
        dtheta[:, :2] = -(dz / d2)[:, None] * rho_hat
        dtheta[:, 2] = np.sign(delta[:, 2]) * horiz / d2
        return xi, d2, np.degrees(1.0) * dtheta

    def gain(self, delta: Array, params: Params) -> Array:
        xi, d2, _ = self._los(delta)
        atten = xi * params.mu_los + (1.0 - xi) * params.mu_nlos
        return 1.0 / (params.k0 * d2 * atten)

    def gain_grad(self, delta: Array, params: Params) -> tuple[Array, Array]:
        xi, d2, dtheta = self._los(delta)
        atten = xi * params.mu_los + (1.0 - xi) * params.mu_nlos
        h = 1.0 / (params.k0 * d2 * atten)
        dxi = self.b * xi * (1.0 - xi)
        datten = (params.mu_los - params.mu_nlos) * dxi[:, None] * dtheta
        grad = -h[:, None] * (2.0 * delta / d2[:, None] + datten / atten[:, None])
        return h, grad


CHANNELS: dict[str, type] = {"fixed": FixedProbabilityChannel, "elevation": ElevationAngleChannel}


def make_channel(name_or_model: str | ChannelModel | None) -> ChannelModel:
    """Return a channel model from its name (``fixed``, ``elevation``) or pass one through."""
    if name_or_model is None:
        return FixedProbabilityChannel()
    if isinstance(name_or_model, str):
        try:
            return CHANNELS[name_or_model]()
        except KeyError:
            known = ", ".join(CHANNELS)
            raise ValueError(f"unknown channel {name_or_model!r}; choose one of {known}") from None
    if not callable(getattr(name_or_model, "gain", None)) or not isinstance(getattr(name_or_model, "name", None), str):
        raise TypeError(
            f"channel must be a channel name (fixed, elevation) or a ChannelModel, got {type(name_or_model).__name__}"
        )
    return name_or_model


__all__ = [
    "ChannelModel",
    "ElevationAngleChannel",
    "FixedProbabilityChannel",
    "make_channel",
]
