"""The problem instance: the scenario, its geographic frame, airframes, launch sites, layouts, and the result.

The names below are importable from this package as they were from the old module of the same
name; their definitions are in scenario.py.
"""

from .scenario import Scenario, blame_override, load_scenario, scenario_from_mapping

__all__ = ["Scenario", "blame_override", "load_scenario", "scenario_from_mapping"]
