"""Air-to-air channel models between UAVs and the FBS (eq. 5 and alternatives).

A channel model is a strategy object: it maps the UAV-to-FBS offset vectors
``delta = q_m - L_h`` (shape ``(M, 3)``, metres) to the average channel power
gain ``h_m`` (linear, shape ``(M,)``) and its gradient with respect to
``delta``. Because the gain depends on the offset only, the gradient with
respect to the FBS position is the negative of the one returned here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, is_dataclass
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from .errors import InputError
from .numeric import Array
from .params import Params


def squared_norm(delta: Array) -> Array:
    """Squared Euclidean norm of each row of ``delta`` (..., 3) -> (...); leading axes are layouts.

    ``einsum`` over the last axis gives each row the bits of the one-layout call.
    """
    return np.einsum("...j,...j->...", delta, delta)


@runtime_checkable
class ChannelModel(Protocol):
    """Interface every channel model implements.

    A model that sets the class attribute ``batched = True`` also maps offsets
    with leading axes (a batch of layouts, (L, M, 3)) row by row, each layout's
    gains bit-for-bit its own; batched solves batch only such models (the
    built-in ones) and run any other layout by layout. The flag is read from
    the model's own class (:func:`maps_batches`), never inherited: a subclass
    that redefines ``gain`` for (M, 3) offsets only must not be fed batches.
    """

    name: str

    def gain(self, delta: Array, params: Params) -> Array:
        """Average channel power gain h for offsets ``delta`` (M, 3) [m] -> (M,)."""
        ...

    def gain_grad(self, delta: Array, params: Params) -> tuple[Array, Array]:
        """Gain (M,) and its gradient d h / d delta (M, 3) [1/m]."""
        ...


def maps_batches(channel: ChannelModel) -> bool:
    """Whether ``channel``'s own class declares ``batched = True`` (inherited flags do not count)."""
    return bool(vars(type(channel)).get("batched", False))


@dataclass(frozen=True)
class FixedProbabilityChannel:
    """The paper's model, eq. (5): h = K0^-1 d^-2 [xi_LoS mu_LoS + xi_NLoS mu_NLoS]^-1.

    The LoS/NLoS probabilities are the fixed numbers ``los_prob`` and
    ``nlos_prob`` of :class:`~uavjrc.core.params.Params` (0.95 and 0.5 in Table I;
    they need not sum to one, as in the paper).
    """

    batched: ClassVar[bool] = True  # maps (L, M, 3) offsets row by row
    name: str = "fixed"

    @staticmethod
    def attenuation(params: Params) -> float:
        """Bracketed attenuation sum of eq. (5) (1.475 with the defaults)."""
        return params.los_prob * params.mu_los + params.nlos_prob * params.mu_nlos

    def _scale(self, params: Params) -> float:
        return 1.0 / (params.k0 * self.attenuation(params))

    def gain(self, delta: Array, params: Params) -> Array:
        return self._scale(params) / squared_norm(delta)

    def gain_grad(self, delta: Array, params: Params) -> tuple[Array, Array]:
        d2 = squared_norm(delta)
        h = self._scale(params) / d2
        return h, (-2.0 * h / d2)[..., None] * delta


@dataclass(frozen=True)
class ElevationAngleChannel:
    """Elevation-dependent LoS probability (Al-Hourani et al., 2014).

    xi_LoS(theta) = 1 / (1 + a exp(-b (theta - a))), theta the elevation angle
    in degrees between UAV and FBS, xi_NLoS = 1 - xi_LoS, and
    h = K0^-1 d^-2 [xi_LoS mu_LoS + xi_NLoS mu_NLoS]^-1. The defaults
    a = 9.61, b = 0.16 are the S-curve of the *urban* environment; the four
    environments of Al-Hourani et al. are in :data:`ENVIRONMENTS` and
    :meth:`for_environment` builds one.

    The S-curve was fitted for air-to-ground links (a low-altitude platform
    seen from the ground). On the UAV-FBS link both ends fly, so the link
    clears more obstacles than the fit assumes: the model is a conservative
    stand-in there (it under-estimates the LoS probability).
    """

    a: float = 9.61
    b: float = 0.16
    batched: ClassVar[bool] = True  # maps (L, M, 3) offsets row by row
    name: str = "elevation"
    #: Allowed (low, high] of each parameter. Both are positive in every fitted environment
    #: (a 4.88-27.23, b 0.08-0.43): a <= 0 or b <= 0 makes xi_LoS fall with elevation or leave
    #: [0, 1] (negative gains and rates). The upper ends keep exp(b (a - theta)) finite for
    #: theta in [0, 90] degrees: b * max(a, 90) <= 500 < 709.
    RANGES: ClassVar[dict[str, tuple[float, float]]] = {"a": (0.0, 100.0), "b": (0.0, 5.0)}

    def __post_init__(self) -> None:
        check_parameters(self)

    @classmethod
    def for_environment(cls, environment: str) -> ElevationAngleChannel:
        """The S-curve of a named environment: ``urban``, ``suburban``, ``dense_urban`` or ``high_rise_urban``."""
        try:
            a, b = ENVIRONMENTS[environment]
        except KeyError:
            known = ", ".join(ENVIRONMENTS)
            raise ValueError(f"unknown environment {environment!r}; choose one of {known}") from None
        return cls(a=a, b=b)

    def _los(self, delta: Array) -> tuple[Array, Array, Array]:
        """LoS probability, d^2, and d(theta_deg)/d(delta)."""
        d2 = squared_norm(delta)
        dz = np.abs(delta[..., 2])
        horiz = np.sqrt(np.maximum(d2 - dz * dz, 0.0))
        theta = np.degrees(np.arctan2(dz, horiz))
        xi = 1.0 / (1.0 + self.a * np.exp(-self.b * (theta - self.a)))
        # theta = atan2(|dz|, rho): d theta / d delta = (-dz * rho_hat, rho) / d^2 in the
        # horizontal and vertical directions; rho_hat undefined straight overhead (set 0).
        with np.errstate(invalid="ignore", divide="ignore"):
            rho_hat = np.where(horiz[..., None] > 0, delta[..., :2] / horiz[..., None], 0.0)
        dtheta = np.empty_like(delta)
        dtheta[..., :2] = -(dz / d2)[..., None] * rho_hat
        dtheta[..., 2] = np.sign(delta[..., 2]) * horiz / d2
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
        datten = (params.mu_los - params.mu_nlos) * dxi[..., None] * dtheta
        grad = -h[..., None] * (2.0 * delta / d2[..., None] + datten / atten[..., None])
        return h, grad


def check_parameters(channel: Any) -> None:
    """Refuse a channel parameter that is not a finite number in its class's ``RANGES`` (low, high].

    Raises
    ------
    InputError
        Field ``channel.<name>`` (an :class:`InputError` is a ``ValueError``).
    """
    ranges = getattr(type(channel), "RANGES", {})
    for f in fields(channel):
        if f.name == "name":
            continue
        value = getattr(channel, f.name)
        where = f"channel.{f.name}"
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise InputError(f"must be a finite number, got {value!r}", None, where)
        if f.name in ranges:
            low, high = ranges[f.name]
            if not low < value <= high:
                raise InputError(f"must be greater than {low:g} and at most {high:g}, got {value!r}", None, where)


#: S-curve parameters (a, b) per environment, Al-Hourani, Kandeepan and Lardner (2014), Table I.
ENVIRONMENTS: dict[str, tuple[float, float]] = {
    "suburban": (4.88, 0.43),
    "urban": (9.61, 0.16),
    "dense_urban": (12.08, 0.11),
    "high_rise_urban": (27.23, 0.08),
}

#: Registered channel models by name; :func:`register_channel` adds more.
CHANNELS: dict[str, type] = {"fixed": FixedProbabilityChannel, "elevation": ElevationAngleChannel}


def register_channel(cls: type) -> type:
    """Class decorator adding a channel model under its default ``name``.

    The class must be a dataclass whose fields other than ``name`` are its
    parameters (floats); they are what the scenario's ``[channel]`` table
    and the result JSON's ``channel`` object hold.
    """
    CHANNELS[cls.name] = cls
    return cls


def channel_to_dict(channel: ChannelModel) -> dict[str, Any]:
    """``{"name": ..., **parameters}``: the ``[channel]`` table and the result JSON's ``channel``."""
    params = (
        {f.name: getattr(channel, f.name) for f in fields(channel) if f.name != "name"} if is_dataclass(channel) else {}
    )
    return {"name": channel.name, **params}


def _from_table(table: Mapping[str, Any]) -> ChannelModel:
    name = table.get("name", "fixed")
    if not isinstance(name, str):
        raise ValueError(f"channel name must be a string, got {name!r}")
    cls = _channel_class(name)
    values = {k: v for k, v in table.items() if k != "name"}
    environment = values.pop("environment", None)
    if environment is not None:
        if not hasattr(cls, "for_environment"):
            raise ValueError(f"channel {name!r} has no environments")
        if values:
            raise ValueError("give either environment or the parameters, not both")
        if not isinstance(environment, str):
            raise ValueError(f"environment must be a string, got {environment!r}")
        return cls.for_environment(environment)
    known = {f.name for f in fields(cls) if f.name != "name"}
    for key, value in values.items():
        if key not in known:
            allowed = ", ".join(sorted(known)) or "none"
            raise ValueError(f"unknown parameter {key!r} of channel {name!r} (parameters: {allowed})")
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise InputError(f"must be a finite number, got {value!r}", None, f"channel.{key}")
    model = cls(**{k: float(v) for k, v in values.items()})
    check_parameters(model)  # also for registered models without a __post_init__ of their own
    return model


def _channel_class(name: str) -> type:
    try:
        return CHANNELS[name]
    except KeyError:
        known = ", ".join(CHANNELS)
        raise ValueError(f"unknown channel {name!r}; choose one of {known}") from None


def make_channel(spec: str | Mapping[str, Any] | ChannelModel | None) -> ChannelModel:
    """A channel model from its name, a ``[channel]`` table (name and parameters, or
    ``environment``), or a model passed through; ``None`` is the paper's.

    Raises
    ------
    ValueError
        For an unknown name, environment or parameter, or a parameter that is not a finite number.
    """
    if spec is None:
        return FixedProbabilityChannel()
    if isinstance(spec, str):
        return _channel_class(spec)()
    if isinstance(spec, Mapping):
        return _from_table(spec)
    if not callable(getattr(spec, "gain", None)) or not isinstance(getattr(spec, "name", None), str):
        raise TypeError(
            f"channel must be a channel name (fixed, elevation), a [channel] table or a ChannelModel, "
            f"got {type(spec).__name__}"
        )
    return spec


__all__ = [
    "CHANNELS",
    "ENVIRONMENTS",
    "ChannelModel",
    "ElevationAngleChannel",
    "FixedProbabilityChannel",
    "channel_to_dict",
    "make_channel",
    "register_channel",
]
