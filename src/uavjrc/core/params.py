"""The parameter set of docs/reference.md §1: one validated, immutable object.

Every name here is used verbatim in scenario files, ``--set name=value``
overrides and result JSON. SI units; gains and probabilities are linear.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from .errors import InputError
from .numeric import MIN_LENGTH_M, check_coordinate, finite_float

_POS = {"gt": 0.0}
_NONNEG = {"ge": 0.0}
_PROB = {"ge": 0.0, "le": 1.0}


class Params(BaseModel):
    """System parameters with the paper's defaults (Table I) and the assumptions of docs/reference.md §1.

    Attributes are in SI units: metres, watts, hertz, kelvin, bit/s.
    ``snr_min_db`` and ``noise_figure_db`` are in dB; everything else linear.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", strict=True, allow_inf_nan=False)

    x_min_m: float = Field(0.0, description="Area lower x bound X_min [m]")
    x_max_m: float = Field(1000.0, description="Area upper x bound X_max [m]")
    y_min_m: float = Field(0.0, description="Area lower y bound Y_min [m]")
    y_max_m: float = Field(1000.0, description="Area upper y bound Y_max [m]")
    h_max_m: float = Field(100.0, description="Maximum flight height H_max [m]", **_POS)
    d_g_m: float = Field(40.0, description="UAV separation and start height d_g [m]", **_POS)
    d_h_m: float = Field(10.0, description="FBS height margin above the highest UAV d_h [m]", **_POS)
    p_total_w: float = Field(30.0, description="Total transmit power per UAV p_t [W]", **_POS)
    bandwidth_comm_hz: float = Field(40e6, description="Communication bandwidth B^c [Hz]", **_POS)
    bandwidth_radar_hz: float = Field(20e6, description="Radar bandwidth B^r [Hz]", **_POS)
    carrier_hz: float = Field(5e9, description="Carrier frequency f_c [Hz]", **_POS)
    light_speed_m_per_s: float = Field(3e8, description="Speed of light C [m/s]", **_POS)
    boltzmann_j_per_k: float = Field(1.38e-23, description="Boltzmann constant k [J/K]", **_POS)
    gain_uav_tx: float = Field(20.0, description="UAV transmit antenna gain g^T [linear]", **_POS)
    gain_uav_rx: float = Field(20.0, description="UAV radar receive antenna gain g^R [linear]", **_POS)
    gain_fbs_rx: float = Field(20.0, description="FBS receive antenna gain g_h^R [linear]", **_POS)
    noise_psd_w_per_hz: float = Field(0.5e-10, description="Comms noise PSD delta_0 [W/Hz]", **_POS)
    noise_temp_k: float = Field(290.0, description="Radar noise temperature T0 [K]", **_POS)
    noise_figure_db: float = Field(5.0, description="Radar noise figure F [dB]")
    probing_loss: float = Field(0.8, description="Radar probing loss l [linear]", **_POS)
    los_prob: float = Field(0.95, description="LoS probability xi^LoS", **_PROB)
    nlos_prob: float = Field(0.5, description="NLoS probability xi^NLoS", **_PROB)
    mu_los: float = Field(0.5, description="LoS attenuation factor mu^LoS", **_POS)
    mu_nlos: float = Field(2.0, description="NLoS attenuation factor mu^NLoS", **_POS)
    rate_min_bps: float = Field(0.1e6, description="Minimum UAV data rate R_min [bit/s]", **_NONNEG)
    snr_min_db: float = Field(0.0, description="Minimum radar SNR eta_min [dB]")
    rcs_m2: float = Field(1.0, description="Default target radar cross-section sigma [m^2]", **_POS)

    def __init__(self, **values: Any) -> None:
        # One line, as InputError, instead of pydantic's multi-line report.
        try:
            super().__init__(**values)
        except ValidationError as exc:
            raise params_error(exc) from None

    @field_validator("x_min_m", "x_max_m", "y_min_m", "y_max_m", "h_max_m", "d_g_m", "d_h_m")
    @classmethod
    def _check_coordinate(cls, value: float) -> float:
        try:
            check_coordinate(value, None, "")
        except InputError as exc:
            raise ValueError(exc.problem) from None
        return value

    @field_validator("h_max_m", "d_g_m", "d_h_m")
    @classmethod
    def _check_length(cls, value: float) -> float:
        if value < MIN_LENGTH_M:
            raise ValueError(f"must be at least {MIN_LENGTH_M:g} m, got {value!r} (the model is singular below)")
        return value

    @model_validator(mode="after")
    def _check_box(self) -> Params:
        if self.x_min_m >= self.x_max_m:
            raise ValueError(f"x_min_m ({self.x_min_m}) must be below x_max_m ({self.x_max_m})")
        if self.y_min_m >= self.y_max_m:
            raise ValueError(f"y_min_m ({self.y_min_m}) must be below y_max_m ({self.y_max_m})")
        if self.d_g_m + self.d_h_m > self.h_max_m:
            # UAVs start at d_g and the FBS must fly d_h above them, below H_max
            raise ValueError(
                f"d_g_m + d_h_m ({self.d_g_m + self.d_h_m:g}) must not exceed h_max_m ({self.h_max_m:g}): "
                "UAVs start at d_g and the FBS flies d_h above them"
            )
        if self.los_prob * self.mu_los + self.nlos_prob * self.mu_nlos <= 0:
            # eq. (5)'s bracket, the fixed channel's attenuation: zero would be an infinite channel gain
            raise ValueError(
                "los_prob and nlos_prob are both 0, so eq. (5)'s attenuation los_prob * mu_los + "
                "nlos_prob * mu_nlos is 0 (an infinite channel gain); give one of them a positive probability"
            )
        names = (
            "wavelength_m",
            "radar_noise_j",
            "k0",
            "snr_min",
            "comm_noise_w",
            "sinr_min",
            "full_power_range_m",
            "full_power_received_w",
        )
        for name in names:
            try:
                value = getattr(self, name)
            except (OverflowError, ZeroDivisionError):
                value = math.inf
            if not math.isfinite(value) or (value <= 0 and name != "sinr_min"):
                raise ValueError(f"these parameters give {name} = {value!r}; choose values of realistic magnitude")
        # The largest radar SNR a UAV can have (all power on radar, d_g above its target) must be a float too.
        try:
            peak_snr = (self.full_power_range_m / self.d_g_m) ** 4 * self.snr_min
        except OverflowError:
            peak_snr = math.inf
        if not math.isfinite(peak_snr):
            raise ValueError(
                "these parameters give an infinite radar SNR at d_g_m; choose values of realistic magnitude"
            )
        return self

    # --- derived constants (docs/reference.md §2) -------------------------------------------
    @property
    def wavelength_m(self) -> float:
        """Carrier wavelength lambda = C / f_c [m]."""
        return self.light_speed_m_per_s / self.carrier_hz

    @property
    def radar_noise_j(self) -> float:
        """Gamma = k T0 F l [J], the radar noise factor of eq. (1)."""
        noise_figure = 10.0 ** (self.noise_figure_db / 10.0)
        return self.boltzmann_j_per_k * self.noise_temp_k * noise_figure * self.probing_loss

    @property
    def k0(self) -> float:
        """K0 = (4 pi f_c / C)^2 [1/m^2], the free-space constant of eq. (5)."""
        return (4.0 * math.pi * self.carrier_hz / self.light_speed_m_per_s) ** 2

    @property
    def snr_min(self) -> float:
        """eta_min as a linear ratio."""
        return 10.0 ** (self.snr_min_db / 10.0)

    @property
    def comm_noise_w(self) -> float:
        """Comms noise power B^c delta_0 [W] in the SINR denominator of eq. (6)."""
        return self.bandwidth_comm_hz * self.noise_psd_w_per_hz

    @property
    def sinr_min(self) -> float:
        """SINR that gives exactly R_min through eq. (7): 2^(R_min/B^c) - 1."""
        return math.expm1(self.rate_min_bps / self.bandwidth_comm_hz * math.log(2.0))

    @property
    def full_power_range_m(self) -> float:
        """Radar range (4) with all of p_t on radar and the default RCS [m] (a magnitude check)."""
        c = self.gain_uav_tx * self.gain_uav_rx * self.wavelength_m**2 * self.rcs_m2
        c /= (4.0 * math.pi) ** 3 * self.radar_noise_j * self.bandwidth_radar_hz * self.snr_min
        return (self.p_total_w * c) ** 0.25

    @property
    def full_power_received_w(self) -> float:
        """p_t g^T g_h^R [W], the largest received power per unit channel gain (a magnitude check)."""
        return self.p_total_w * self.gain_uav_tx * self.gain_fbs_rx

    def replace(self, **changes: Any) -> Params:
        """Return a validated copy with ``changes`` applied."""
        return make_params({**self.model_dump(), **changes})


PARAM_NAMES: tuple[str, ...] = tuple(Params.model_fields)
_BOXES = (("x_min_m", "x_max_m"), ("y_min_m", "y_max_m"))


def pydantic_problem(err: Mapping[str, Any]) -> str:
    """One short line from one pydantic error: ``must be greater than 0, got -1.0``.

    Parameters
    ----------
    err : mapping
        One entry of :meth:`pydantic.ValidationError.errors`.
    """
    msg = str(err.get("msg", "invalid value")).removeprefix("Value error, ")
    if msg.startswith("Input should be "):
        msg = "must be " + msg.removeprefix("Input should be ")
    value = err.get("input")
    if err.get("loc") and not isinstance(value, Mapping | list | tuple) and "got" not in msg:
        msg += f", got {value!r}"
    return " ".join(msg.split())


def _unknown_name(name: str) -> str:
    close = difflib.get_close_matches(name, PARAM_NAMES, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else " (see the parameter table in docs/parameters.md)"
    return f"unknown parameter name{hint}"


def make_params(values: Mapping[str, Any] | None = None, source: str | None = None) -> Params:
    """Build :class:`Params` from a mapping, raising :class:`InputError` on bad input.

    Integers are accepted for float fields; strings, booleans, NaN and
    infinities are not. The error names ``source``, the field
    (``params.<name>``) and the problem on one line.

    Parameters
    ----------
    values : mapping, optional
        Any subset of :data:`PARAM_NAMES`; the rest keep their defaults.
    source : str, optional
        Name of the file the values came from, for error messages.

    Returns
    -------
    Params
        The validated parameters.
    """
    if values is not None and not isinstance(values, Mapping):
        raise InputError("must be a table of parameter names and values", source, "params")
    values = dict(values or {})
    for name, value in values.items():
        if name not in Params.model_fields:
            raise InputError(_unknown_name(str(name)), source, f"params.{name}")
        values[name] = finite_float(value, source, f"params.{name}")
    defaults = Params.model_fields
    for lo_name, hi_name in _BOXES:
        lo = values.get(lo_name, defaults[lo_name].default)
        hi = values.get(hi_name, defaults[hi_name].default)
        if lo >= hi:
            # Name the field the user set (the upper bound if both or neither were given).
            field = lo_name if lo_name in values and hi_name not in values else hi_name
            raise InputError(f"{lo_name} ({lo:g}) must be below {hi_name} ({hi:g})", source, f"params.{field}")
    try:
        return Params(**values)
    except InputError as exc:
        raise exc.with_source(source) if source else exc from None


def params_error(exc: ValidationError, source: str | None = None) -> InputError:
    """The first error of a :class:`Params` validation as one :class:`InputError` (field ``params.<name>``)."""
    err = exc.errors()[0]
    loc = ".".join(str(p) for p in err.get("loc", ()))
    return InputError(pydantic_problem(err), source, f"params.{loc}" if loc else "params")
