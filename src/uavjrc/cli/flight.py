"""What the ``uavjrc mission`` command adds to :func:`plan_mission`: ``--launch`` and ``--set vehicle.KEY``."""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from typing import Any

from ..core.errors import InputError
from ..flight.mission import Mission
from ..flight.planner import plan_mission
from ..scenario.geo import parse_latlon
from ..scenario.sites import MAX_PADS, LaunchSite, parse_sites
from ..scenario.vehicle import make_vehicle

_PADS = re.compile(r"^(?P<where>.*?)(?:x(?P<pads>\d+))?$")


def parse_launch(text: str, k: int) -> dict[str, Any]:
    """``"LAT,LON"`` or ``"LAT,LONxPADS"`` as a ``[[launch]]`` table."""
    match = _PADS.match(text.strip())
    where, pads = match.group("where"), match.group("pads")
    lat, lon = parse_latlon(where, "--launch")
    count = int(pads) if pads is not None else 1
    if not 1 <= count <= MAX_PADS:
        raise InputError(f"pads must be from 1 to {MAX_PADS}, got {count}", "--launch")
    return {"name": f"launch-{k}", "lat_deg": lat, "lon_deg": lon, "pads": count}


def plan_from_cli(result: Any, launches: Sequence[str], settings: Mapping[str, Any], source: str) -> Mission:
    """Plan ``result``'s mission with the command line's sites and vehicle overrides."""
    sites: tuple[LaunchSite, ...] | None = None
    if launches:
        tables = [parse_launch(text, k) for k, text in enumerate(launches)]
        try:
            sites = parse_sites(tables, result.geo, "--launch")
        except InputError as exc:
            raise _blame_launch(exc, launches) from None
    changes: dict[str, dict[str, Any]] = {"vehicle": {}, "fbs_vehicle": {}}
    for key, value in settings.items():
        table, _, name = key.partition(".")
        changes[table][name] = value
    vehicle = make_vehicle(changes["vehicle"], "--set", "vehicle", result.vehicle)
    fbs_base = result.fbs_vehicle if result.fbs_vehicle is not None else result.vehicle
    if changes["vehicle"] and result.fbs_vehicle is not None and result.fbs_vehicle == result.vehicle:
        fbs_base = vehicle  # an FBS that took the UAVs' values keeps taking them
    fbs = make_vehicle(changes["fbs_vehicle"], "--set", "fbs_vehicle", fbs_base)
    try:
        return plan_mission(result, sites, vehicle, fbs, source)
    except InputError as exc:
        if sites is not None and (exc.field or "").startswith("launch"):
            raise _blame_launch(exc, launches) from None
        raise


def _blame_launch(exc: InputError, launches: Sequence[str]) -> InputError:
    """``exc`` about ``launch[k]`` re-addressed to the k-th ``--launch`` text."""
    match = re.match(r"launch\[(\d+)\]", exc.field or "")
    field = launches[int(match.group(1))] if match else exc.field
    return InputError(exc.problem, "--launch", field)
