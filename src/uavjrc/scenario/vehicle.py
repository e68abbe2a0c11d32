"""Vehicle parameters and the rotary-wing power model (the ``[vehicle]`` and ``[fbs_vehicle]`` tables).

Level flight at horizontal speed V draws the power of Zeng, Xu and Zhang,
"Energy minimization for wireless communication with rotary-wing UAV",
IEEE Trans. Wireless Commun. 18(4), 2019, eq. (12)::

    P(V) = P0 (1 + 3 V^2 / U_tip^2) + Pi (sqrt(1 + V^4 / (4 v0^4)) - V^2 / (2 v0^2))^(1/2)
           + 1/2 d0 rho s A V^3

with their Table I values as defaults. Climbing adds ``mass_kg * 9.81 * climb rate``;
descending is charged the level power of its horizontal speed (no energy is
recovered), and hovering is ``P(0) = P0 + Pi``. See docs/mission.md.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ..core.errors import InputError
from ..core.numeric import Array, finite_float
from ..core.params import pydantic_problem

#: Standard gravity [m/s^2], as the climb-power term of docs/mission.md writes it.
GRAVITY_M_PER_S2 = 9.81
_POS = {"gt": 0.0}


class VehicleParams(BaseModel):
    """One airframe type: speed limits, separation, battery and the rotary-wing power model.

    Speeds in m/s, lengths in m, energies in Wh, powers in W, mass in kg, times in s.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", strict=True, allow_inf_nan=False)

    cruise_speed_m_per_s: float = Field(10.0, description="Horizontal speed limit [m/s]", **_POS)
    climb_speed_m_per_s: float = Field(3.0, description="Climb speed limit [m/s]", **_POS)
    descent_speed_m_per_s: float = Field(2.0, description="Descent speed limit [m/s]", **_POS)
    takeoff_height_m: float = Field(10.0, description="Height of the vertical takeoff and landing [m]", **_POS)
    separation_m: float = Field(10.0, description="Least 3-D distance between airborne vehicles [m]", **_POS)
    battery_wh: float = Field(100.0, description="Battery energy [Wh]", **_POS)
    reserve_fraction: float = Field(0.2, description="Share of the battery kept as reserve", ge=0.0, lt=1.0)
    mass_kg: float = Field(2.0, description="Take-off mass [kg]", **_POS)
    payload_power_w: float = Field(60.0, description="Radar and radio power on station [W]", ge=0.0)
    blade_power_w: float = Field(79.86, description="Blade profile power P0 [W]", **_POS)
    induced_power_w: float = Field(88.63, description="Induced power in hover Pi [W]", **_POS)
    tip_speed_m_per_s: float = Field(120.0, description="Rotor blade tip speed U_tip [m/s]", **_POS)
    induced_velocity_m_per_s: float = Field(4.03, description="Mean rotor induced velocity in hover v0 [m/s]", **_POS)
    fuselage_drag_ratio: float = Field(0.6, description="Fuselage drag ratio d0", **_POS)
    air_density_kg_per_m3: float = Field(1.225, description="Air density rho [kg/m^3]", **_POS)
    rotor_solidity: float = Field(0.05, description="Rotor solidity s", **_POS)
    rotor_disc_area_m2: float = Field(0.503, description="Rotor disc area A [m^2]", **_POS)
    turnaround_s: float = Field(300.0, description="Time a landed vehicle needs before its next sortie [s]", ge=0.0)

    def __init__(self, **values: Any) -> None:
        try:
            super().__init__(**values)
        except ValidationError as exc:
            err = exc.errors()[0]
            loc = ".".join(str(p) for p in err.get("loc", ()))
            raise InputError(pydantic_problem(err), None, loc or None) from None

    # --- power [W] ------------------------------------------------------------------
    def level_power_w(self, speed_m_per_s: ArrayLike) -> Array:
        """Level-flight power P(V) of Zeng-Xu-Zhang 2019 eq. (12) at horizontal speed V [m/s] -> [W]."""
        v = np.asarray(speed_m_per_s, dtype=float)
        v2 = v * v
        v0_2 = self.induced_velocity_m_per_s**2
        blade = self.blade_power_w * (1.0 + 3.0 * v2 / self.tip_speed_m_per_s**2)
        # sqrt(1 + x^2) - x with x = V^2 / (2 v0^2), written as 1 / (sqrt(1 + x^2) + x): no cancellation at speed
        x = v2 / (2.0 * v0_2)
        induced = self.induced_power_w * np.sqrt(1.0 / (np.sqrt(1.0 + x * x) + x))
        parasite = 0.5 * self.fuselage_drag_ratio * self.air_density_kg_per_m3
        parasite *= self.rotor_solidity * self.rotor_disc_area_m2 * v2 * v
        return blade + induced + parasite

    @property
    def hover_power_w(self) -> float:
        """P(0) = P0 + Pi [W]: hovering, holding and the vertical legs' level part."""
        return self.blade_power_w + self.induced_power_w

    @property
    def station_power_w(self) -> float:
        """Hover plus payload [W]: the draw while serving on station."""
        return self.hover_power_w + self.payload_power_w

    def flight_power_w(self, horizontal_m_per_s: ArrayLike, vertical_m_per_s: ArrayLike) -> Array:
        """Power of a constant-velocity leg [W]: P(V_h) plus ``mass * g * climb rate`` when climbing."""
        climb = np.maximum(np.asarray(vertical_m_per_s, dtype=float), 0.0)
        return self.level_power_w(horizontal_m_per_s) + self.mass_kg * GRAVITY_M_PER_S2 * climb

    # --- energy budget [Wh] -----------------------------------------------------------
    @property
    def usable_wh(self) -> float:
        """battery_wh * (1 - reserve_fraction) [Wh]: what a sortie may spend."""
        return self.battery_wh * (1.0 - self.reserve_fraction)

    @property
    def reserve_wh(self) -> float:
        """battery_wh * reserve_fraction [Wh]: what is left at touchdown."""
        return self.battery_wh * self.reserve_fraction

    # --- kinematics [s] ---------------------------------------------------------------
    def leg_time_s(self, dxy_m: ArrayLike, dz_m: ArrayLike) -> Array:
        """Shortest time of a straight constant-velocity leg [s]: both the horizontal and the vertical limit hold."""
        dz = np.asarray(dz_m, dtype=float)
        vertical = np.where(dz >= 0.0, dz / self.climb_speed_m_per_s, -dz / self.descent_speed_m_per_s)
        return np.maximum(np.asarray(dxy_m, dtype=float) / self.cruise_speed_m_per_s, vertical)

    def direct_time_s(self, dxy_m: ArrayLike, height_m: ArrayLike) -> Array:
        """Fastest flight from a pad to a point ``dxy_m`` away at ``height_m`` [s].

        Vertical takeoff to ``takeoff_height_m``, then one straight leg at the
        limits; no path is faster, since every path needs its horizontal
        distance over the cruise speed and its climb over the climb speed.
        """
        h0 = self.takeoff_height_m
        return h0 / self.climb_speed_m_per_s + self.leg_time_s(dxy_m, np.asarray(height_m, dtype=float) - h0)

    @property
    def pad_escape_s(self) -> float:
        """Least time after takeoff to be ``separation_m`` from the pad [s] (the pad's launch spacing).

        Straight up at the climb speed to ``takeoff_height_m``; beyond it, at best
        the cruise and climb speeds at once: (V tau)^2 + (h0 + w tau)^2 = sep^2.
        """
        sep, h0 = self.separation_m, self.takeoff_height_m
        w, v = self.climb_speed_m_per_s, self.cruise_speed_m_per_s
        if sep <= h0:
            return sep / w
        a, b, c = v * v + w * w, 2.0 * h0 * w, h0 * h0 - sep * sep
        return h0 / w + (-b + math.sqrt(b * b - 4.0 * a * c)) / (2.0 * a)

    def landing_s(self) -> float:
        """Duration of the vertical landing from ``takeoff_height_m`` [s]."""
        return self.takeoff_height_m / self.descent_speed_m_per_s


VEHICLE_KEYS: tuple[str, ...] = tuple(VehicleParams.model_fields)


def make_vehicle(
    values: Mapping[str, Any] | None,
    source: str | None = None,
    table: str = "vehicle",
    base: VehicleParams | None = None,
) -> VehicleParams:
    """Build :class:`VehicleParams` from a table, unset keys from ``base`` (default: the defaults).

    Raises
    ------
    InputError
        Naming ``source`` and ``table.key`` for an unknown key or a bad value.
    """
    if values is None:
        values = {}
    if not isinstance(values, Mapping):
        raise InputError(f"must be a table of {table} keys and values", source, table)
    merged = dict(base.model_dump()) if base is not None else {}
    for key, value in values.items():
        if key not in VehicleParams.model_fields:
            import difflib

            close = difflib.get_close_matches(str(key), VEHICLE_KEYS, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else f" (keys: {', '.join(VEHICLE_KEYS)})"
            raise InputError(f"unknown key{hint}", source, f"{table}.{key}")
        merged[key] = finite_float(value, source, f"{table}.{key}")
    try:
        return VehicleParams(**merged)
    except InputError as exc:
        raise InputError(exc.problem, source, f"{table}.{exc.field}" if exc.field else table) from None


def vehicle_changes(vehicle: VehicleParams, base: VehicleParams) -> dict[str, float]:
    """The keys where ``vehicle`` differs from ``base`` (what an ``[fbs_vehicle]`` table must say)."""
    return {k: v for k, v in vehicle.model_dump().items() if getattr(base, k) != v}


__all__ = ["GRAVITY_M_PER_S2", "VEHICLE_KEYS", "VehicleParams", "make_vehicle", "vehicle_changes"]
