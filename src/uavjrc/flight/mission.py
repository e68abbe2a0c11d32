"""The mission data model and its JSON (``"schema": "uavjrc.mission/1"``).

A :class:`Mission` holds one :class:`VehiclePlan` per UAV and one for the FBS,
each with its 4-D path (waypoints ``[t_s, x_m, y_m, z_m]`` flown at constant
velocity between consecutive points, from takeoff on its pad at z = 0 to
touchdown), plus everything the exporters need (vehicles, sites, origin,
geofence, targets), so that no result JSON is needed beside it. Waypoints are
local east-north-up metres around the origin; z is the height above the
ground of the launch site (flat ground). See docs/mission.md.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import InputError
from ..core.numeric import MAX_INTEGER_DIGITS, Array
from ..core.util import atomic_write_text, read_text
from ..core.validation import as_number_array
from ..scenario.sites import LaunchSite, parse_sites
from ..scenario.vehicle import VehicleParams, make_vehicle

SCHEMA = "uavjrc.mission/1"
ROLES = ("uav", "fbs")
_SUMMARY_KEYS = (
    "time_to_full_service_s",
    "makespan_lower_bound_s",
    "min_separation_m",
    "service_until_s",
    "fleet",
)


@dataclass
class VehiclePlan:
    """One vehicle's sortie.

    Attributes
    ----------
    name : str
        ``uav-K`` for the UAV of target K, ``fbs`` for the FBS.
    role : {'uav', 'fbs'}
    target : int or None
        Index of the UAV's target; ``None`` for the FBS.
    target_name : str or None
        The target's name (``target-K`` when the scenario names none); ``None`` for the FBS.
    launch : str
        Name of the launch site; ``pad`` the pad index there.
    station : ndarray (3,)
        Hover point [m], the result's position.
    waypoints : ndarray (K, 4)
        ``[t_s, x_m, y_m, z_m]`` rows, times strictly increasing, from takeoff
        (z = 0 on the pad) to touchdown.
    on_station_s, leave_station_s : float
        Arrival at the station and start of the return [s]; the vehicle serves in between.
    energy_wh, reserve_wh : float
        Energy used by the sortie and left at touchdown [Wh].
    """

    name: str
    role: str
    target: int | None
    target_name: str | None
    launch: str
    pad: int
    station: Array
    waypoints: Array
    on_station_s: float
    leave_station_s: float
    energy_wh: float
    reserve_wh: float

    @property
    def takeoff_s(self) -> float:
        """Takeoff time [s] (the first waypoint)."""
        return float(self.waypoints[0, 0])

    @property
    def landed_s(self) -> float:
        """Touchdown time [s] (the last waypoint)."""
        return float(self.waypoints[-1, 0])

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "role": self.role,
            "target": self.target,
            "target_name": self.target_name,
            "launch": self.launch,
            "pad": self.pad,
            "station": [float(v) for v in self.station],
            "waypoints": self.waypoints.tolist(),
            "on_station_s": self.on_station_s,
            "leave_station_s": self.leave_station_s,
            "energy_wh": self.energy_wh,
            "reserve_wh": self.reserve_wh,
        }


@dataclass
class Mission:
    """A planned mission: every vehicle's sortie plus what the exporters need.

    Attributes
    ----------
    vehicles : list of VehiclePlan
        UAVs in target order, then the FBS.
    summary : dict
        ``time_to_full_service_s``, ``makespan_lower_bound_s``, ``min_separation_m``,
        ``service_until_s``, ``fleet`` and further figures (docs/mission.md).
    vehicle, fbs_vehicle : VehicleParams
        The UAVs' and the FBS's airframe.
    launch : tuple of LaunchSite
    origin : dict or None
        ``{"lat_deg", "lon_deg"}`` of the local frame, when geographic.
    geofence : dict
        ``box_m`` [x_min, x_max, y_min, y_max], ``polygon_m`` [[x, y], ...] or None,
        ``polygon_deg`` [[lat, lon], ...] or None.
    targets : ndarray (N, 3)
        Victims [x, y, 0] [m]; ``target_names`` their labels.
    params : dict
        The result's parameters (``h_max_m`` etc.).
    """

    vehicles: list[VehiclePlan]
    summary: dict[str, Any]
    vehicle: VehicleParams
    fbs_vehicle: VehicleParams
    launch: tuple[LaunchSite, ...]
    origin: dict[str, float] | None
    geofence: dict[str, Any]
    targets: Array
    target_names: list[str]
    params: dict[str, float]
    extra: dict[str, Any] = field(default_factory=dict)

    def by_name(self, name: str) -> VehiclePlan:
        """The plan of the vehicle called ``name``."""
        for v in self.vehicles:
            if v.name == name:
                return v
        raise KeyError(name)

    def site(self, name: str) -> LaunchSite:
        """The launch site called ``name``."""
        for s in self.launch:
            if s.name == name:
                return s
        raise KeyError(name)

    def summary_line(self) -> str:
        """One line: the fleet, time to full service against its bound, least separation, service end."""
        s = self.summary
        return (
            f"{s['fleet']} vehicles, full service at {s['time_to_full_service_s']:.1f} s "
            f"(lower bound {s['makespan_lower_bound_s']:.1f} s), least separation {s['min_separation_m']:.2f} m, "
            f"first leaves its station at {s['service_until_s']:.1f} s"
        )

    def to_dict(self) -> dict[str, Any]:
        """The mission JSON (docs/mission.md)."""
        return {
            "schema": SCHEMA,
            "vehicles": [v.to_dict() for v in self.vehicles],
            "summary": dict(self.summary),
            "vehicle": self.vehicle.model_dump(),
            "fbs_vehicle": self.fbs_vehicle.model_dump(),
            "launch": [s.to_dict() for s in self.launch],
            "origin": self.origin,
            "geofence": self.geofence,
            "targets": self.targets.tolist(),
            "target_names": list(self.target_names),
            "params": dict(self.params),
            **self.extra,
        }

    def to_json(self, path: str | Path | None = None) -> str:
        """The mission JSON text; with ``path``, also written atomically."""
        text = json.dumps(self.to_dict(), indent=1, allow_nan=False)
        if path is not None:
            atomic_write_text(Path(path), text + "\n")
        return text

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str | None = None, verify: bool = True) -> Mission:
        """Rebuild a mission from its JSON dictionary, strictly.

        With ``verify`` (the default) the paths are checked again: speeds within
        the limits and the continuous separation check, so a hand-edited file
        cannot pass for a planned one.

        Raises
        ------
        InputError
            Naming ``source`` and the field for anything missing or wrong.
        """
        if not isinstance(data, Mapping):
            raise InputError("must be a JSON object", source)
        if data.get("schema") != SCHEMA:
            raise InputError(f"must be {SCHEMA!r}, got {data.get('schema')!r}", source, "schema")
        for key in ("vehicles", "summary", "vehicle", "fbs_vehicle", "launch"):
            if key not in data:
                raise InputError("missing", source, key)
        vehicle = make_vehicle(data["vehicle"], source, "vehicle")
        fbs_vehicle = make_vehicle(data["fbs_vehicle"], source, "fbs_vehicle")
        origin = data.get("origin")
        frame = None
        if origin is not None:
            from ..scenario.geo import GeoFrame

            frame = GeoFrame.from_parts(origin, None, source, "geofence")
            origin = {"lat_deg": frame.lat_deg, "lon_deg": frame.lon_deg}
        launch = parse_sites(data["launch"], frame, source)
        raw = data["vehicles"]
        if not isinstance(raw, list) or not raw:
            raise InputError("must be a non-empty list of vehicles", source, "vehicles")
        vehicles = [_vehicle_from(entry, k, source) for k, entry in enumerate(raw)]
        names = [v.name for v in vehicles]
        sites = {s.name: s for s in launch}
        for k, v in enumerate(vehicles):
            if v.name in names[:k]:
                raise InputError(f"the name {v.name!r} is used twice", source, f"vehicles[{k}].name")
            if v.launch not in sites:
                raise InputError(f"names no launch site (sites: {', '.join(sites)})", source, f"vehicles[{k}].launch")
            if not 0 <= v.pad < sites[v.launch].pads:
                raise InputError(f"site {v.launch!r} has {sites[v.launch].pads} pads", source, f"vehicles[{k}].pad")
        summary = data["summary"]
        if not isinstance(summary, Mapping):
            raise InputError("must be an object", source, "summary")
        for key in _SUMMARY_KEYS:
            if key not in summary:
                raise InputError("missing", source, f"summary.{key}")
        targets = as_number_array(data.get("targets", []), "targets", source).reshape(-1, 3)
        names_t = data.get("target_names") or [f"target-{k}" for k in range(len(targets))]
        if not isinstance(names_t, list) or not all(isinstance(n, str) for n in names_t):
            raise InputError("must be a list of strings", source, "target_names")
        geofence = data.get("geofence") or {}
        if not isinstance(geofence, Mapping):
            raise InputError("must be an object with box_m, polygon_m, polygon_deg", source, "geofence")
        params = data.get("params") or {}
        if not isinstance(params, Mapping):
            raise InputError("must be an object", source, "params")
        known = {
            "schema",
            "vehicles",
            "summary",
            "vehicle",
            "fbs_vehicle",
            "launch",
            "origin",
            "geofence",
            "targets",
            "target_names",
            "params",
        }
        mission = cls(
            vehicles,
            dict(summary),
            vehicle,
            fbs_vehicle,
            launch,
            origin,
            dict(geofence),
            targets,
            list(names_t),
            dict(params),
            {k: v for k, v in data.items() if k not in known},
        )
        if verify:
            verify_mission(mission, source)
        return mission


def _vehicle_from(entry: Any, k: int, source: str | None) -> VehiclePlan:
    where = f"vehicles[{k}]"
    if not isinstance(entry, Mapping):
        raise InputError("must be an object", source, where)
    for key in ("name", "role", "launch", "pad", "station", "waypoints", "on_station_s", "leave_station_s"):
        if key not in entry:
            raise InputError("missing", source, f"{where}.{key}")
    name, role, launch = entry["name"], entry["role"], entry["launch"]
    for key, value in (("name", name), ("launch", launch)):
        if not isinstance(value, str) or not value:
            raise InputError(f"must be a non-empty string, got {value!r}", source, f"{where}.{key}")
    if role not in ROLES:
        raise InputError(f"must be one of {', '.join(ROLES)}, got {role!r}", source, f"{where}.role")
    target = entry.get("target")
    if role == "uav" and (isinstance(target, bool) or not isinstance(target, int) or target < 0):
        raise InputError(f"must be a target index, got {target!r}", source, f"{where}.target")
    if role == "fbs":
        target = None
    target_name = entry.get("target_name")
    if target_name is not None and not isinstance(target_name, str):
        raise InputError(f"must be a string or null, got {target_name!r}", source, f"{where}.target_name")
    pad = entry["pad"]
    if isinstance(pad, bool) or not isinstance(pad, int):
        raise InputError(f"must be a pad index, got {pad!r}", source, f"{where}.pad")
    station = as_number_array(entry["station"], f"{where}.station", source)
    if station.shape != (3,):
        raise InputError(f"must be [x, y, z], got shape {station.shape}", source, f"{where}.station")
    wp = as_number_array(entry["waypoints"], f"{where}.waypoints", source)
    if wp.ndim != 2 or wp.shape[1] != 4 or len(wp) < 2:
        raise InputError(
            f"must be two or more [t_s, x_m, y_m, z_m], got shape {wp.shape}", source, f"{where}.waypoints"
        )
    if not np.all(np.diff(wp[:, 0]) > 0):
        i = int(np.flatnonzero(np.diff(wp[:, 0]) <= 0)[0]) + 1
        raise InputError("times must increase strictly", source, f"{where}.waypoints[{i}][0]")
    if wp[0, 3] != 0 or wp[-1, 3] != 0:
        raise InputError("must start and end on the pad (z = 0)", source, f"{where}.waypoints")
    numbers = {}
    for key in ("on_station_s", "leave_station_s", "energy_wh", "reserve_wh"):
        value = entry.get(key, 0.0)
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise InputError(f"must be a finite number, got {value!r}", source, f"{where}.{key}")
        numbers[key] = float(value)
    if not wp[0, 0] <= numbers["on_station_s"] <= numbers["leave_station_s"] <= wp[-1, 0]:
        raise InputError("needs takeoff <= on_station_s <= leave_station_s <= touchdown", source, where)
    return VehiclePlan(
        name,
        role,
        target,
        target_name,
        launch,
        pad,
        station,
        wp,
        numbers["on_station_s"],
        numbers["leave_station_s"],
        numbers["energy_wh"],
        numbers["reserve_wh"],
    )


#: Rounding allowed on speed limits [relative].
SPEED_TOL = 1e-9


def speed_excess(waypoints: Array, vp: VehicleParams) -> tuple[int, str] | None:
    """The first leg (index) whose speed exceeds a limit of ``vp``, with what; ``None`` if all hold."""
    d = np.diff(waypoints, axis=0)
    dt = d[:, 0]
    horizontal = np.hypot(d[:, 1], d[:, 2]) / dt
    vertical = d[:, 3] / dt
    limits = (
        (horizontal, vp.cruise_speed_m_per_s, "horizontal speed"),
        (vertical, vp.climb_speed_m_per_s, "climb speed"),
        (-vertical, vp.descent_speed_m_per_s, "descent speed"),
    )
    for values, limit, what in limits:
        bad = np.flatnonzero(values > limit * (1 + SPEED_TOL))
        if bad.size:
            i = int(bad[0])
            return i, f"{what} {values[i]:.3f} m/s exceeds {limit:g} m/s"
    return None


def verify_mission(mission: Mission, source: str | None = None) -> None:
    """Refuse a mission whose legs break a speed limit or whose vehicles come closer than separation_m."""
    from .separation import check_separation

    for k, v in enumerate(mission.vehicles):
        vp = mission.fbs_vehicle if v.role == "fbs" else mission.vehicle
        bad = speed_excess(v.waypoints, vp)
        if bad is not None:
            raise InputError(f"leg {bad[0]}: {bad[1]}", source, f"vehicles[{k}].waypoints")
    report = check_separation(mission)
    if not report.ok:
        c = report.conflicts[0]
        a, b = mission.vehicles[c.first].name, mission.vehicles[c.second].name
        raise InputError(
            f"{a} and {b} come {c.distance_m:.3f} m apart at t = {c.time_s:.2f} s "
            f"(less than separation_m = {report.separation_m:g})",
            source,
            "vehicles",
        )


def load_mission(path: str | Path, verify: bool = True) -> Mission:
    """Read a mission JSON file strictly (:class:`InputError` naming the file and the field)."""
    source = str(path)
    text = read_text(path)

    def refuse(name: str) -> float:
        raise ValueError(f"{name} is not a valid JSON number")

    def parse_int(text: str) -> int:
        if len(text.lstrip("-")) > MAX_INTEGER_DIGITS:
            raise ValueError(f"a {len(text.lstrip('-'))}-digit integer is too large for a 64-bit float")
        return int(text)

    try:
        data = json.loads(text, parse_constant=refuse, parse_int=parse_int)
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})", source) from None
    except (RecursionError, ValueError) as exc:
        raise InputError(f"invalid JSON ({exc})", source) from None
    return Mission.from_dict(data, source, verify)


__all__ = ["ROLES", "SCHEMA", "Mission", "VehiclePlan", "load_mission", "speed_excess", "verify_mission"]
