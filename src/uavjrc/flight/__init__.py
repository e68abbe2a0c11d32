"""Flyable missions: vehicles, launch sites, deconflicted 4-D paths, energy (docs/mission.md).

::

    from uavjrc import Scenario, solve
    from uavjrc.flight import plan_mission, check_separation
    mission = plan_mission(solve(Scenario.random(10, 0), "djrc+"))
    check_separation(mission).min_distance_m
"""

from ..scenario.sites import LaunchSite, check_sites, default_sites, parse_sites
from ..scenario.vehicle import VEHICLE_KEYS, VehicleParams, make_vehicle
from .mission import SCHEMA, Mission, VehiclePlan, load_mission, verify_mission
from .planner import leg_path, makespan_lower_bound, path_energy_wh, plan_mission
from .separation import Conflict, SeparationReport, check_separation

__all__ = [
    "SCHEMA",
    "VEHICLE_KEYS",
    "Conflict",
    "LaunchSite",
    "Mission",
    "SeparationReport",
    "VehicleParams",
    "VehiclePlan",
    "check_separation",
    "check_sites",
    "default_sites",
    "leg_path",
    "load_mission",
    "make_vehicle",
    "makespan_lower_bound",
    "parse_sites",
    "path_energy_wh",
    "plan_mission",
    "verify_mission",
]
