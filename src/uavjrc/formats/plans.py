"""Flight plans of a mission: QGroundControl ``.plan``, ``QGC WPL 110`` and the manifest CSV.

Each vehicle gets one plan, named after it (``uav-0.plan``, ``fbs.waypoints``),
with the mission items in this order (MAVLink common.xml numbers):

1. ``NAV_TAKEOFF`` (22) above its pad to the takeoff height;
2. for each waypoint of the outbound path: ``DO_CHANGE_SPEED`` (178, ground
   speed) where the leg's horizontal speed differs from the last one set, then
   ``NAV_WAYPOINT`` (16), with ``param1`` the hold time [s] where the path
   waits there;
3. ``DO_SET_ROI_LOCATION`` (195) at the victim (UAVs only), then
   ``NAV_LOITER_TIME`` (19) at the station for ``leave_station_s −
   on_station_s`` seconds, then, where the vehicle holds on station with its
   payload off until its landing slot (``hold_s``), a ``NAV_WAYPOINT`` there
   with that hold;
4. the return waypoints as in 2, down to the point above the pad;
5. ``NAV_LAND`` (21) at the pad.

Vertical legs (takeoff, landing) set no speed: the autopilot climbs and
descends at its own limits, which the planner's limits must not exceed
(docs/formats.md). Heights are ``MAV_FRAME_GLOBAL_RELATIVE_ALT`` (3), relative
to home, which is the vehicle's pad at its site's ``alt_amsl_m``. The ``.plan``
also holds the geofence (an inclusion polygon) and every launch site as a
rally point; WPL has no section for either.

:func:`write_plan_set` writes a folder of plans as a set: all or nothing, and
never mixed with plans of an earlier export.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import InputError
from ..core.escape import file_stem
from ..core.util import atomic_write_text
from ..flight import plan_mission
from ..scenario.result import SolveResult, register_output
from .georef import GeoMission, GeoVehicle, geo_mission
from .registry import FORMATS, export_format, format_names

# MAVLink numbers (common.xml)
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LOITER_TIME = 19
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_CMD_DO_SET_ROI_LOCATION = 195
MAV_FRAME_GLOBAL = 0
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
SPEED_TYPE_GROUND = 1
#: ``firmwareType`` of a QGroundControl plan (MAV_AUTOPILOT).
FIRMWARE = {"px4": 12, "ardupilot": 3}
#: Speeds closer than this are the same speed [m/s]; positions closer than this are one point [m].
SPEED_TOL_M_PER_S = 1e-3
POINT_TOL_M = 1e-6
#: A wait shorter than this is no wait [s].
HOLD_TOL_S = 1e-6


@dataclass(frozen=True)
class Item:
    """One mission item: MAVLink command, frame, param1-4, latitude, longitude [deg] and altitude [m]."""

    command: int
    frame: int
    params: tuple[float, float, float, float]
    lat: float
    lon: float
    alt: float

    @property
    def is_nav(self) -> bool:
        """Whether the item has a position the vehicle flies to (NAV commands, and the ROI's location)."""
        return self.frame != MAV_FRAME_MISSION


def mission_items(v: GeoVehicle, victim_deg: tuple[float, float] | None) -> list[Item]:
    """The items of one vehicle's plan (module docstring), from its waypoints.

    Consecutive waypoints at one position are one point where the path waits;
    the wait is the waypoint's hold time (the loiter time at the station).
    """
    w = v.waypoints_m
    step = np.linalg.norm(np.diff(w[:, 1:4], axis=0), axis=1)
    starts = np.concatenate([[0], np.flatnonzero(step > POINT_TOL_M) + 1])  # first waypoint of each point
    ends = np.concatenate([starts[1:] - 1, [len(w) - 1]])  # last waypoint of each point (leaves from it)
    arrive, leave = w[starts, 0], w[ends, 0]
    station = int(np.argmin(np.abs(arrive - v.on_station_s)))  # the point reached at on_station_s
    horizontal = np.hypot(*np.diff(w[starts, 1:3], axis=0).T)
    duration = arrive[1:] - leave[:-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        speeds = np.where(horizontal > POINT_TOL_M, horizontal / duration, np.nan)
    lat, lon = v.track_deg[starts].T
    z = w[starts, 3]
    rel = MAV_FRAME_GLOBAL_RELATIVE_ALT
    items = [Item(MAV_CMD_NAV_TAKEOFF, rel, (0.0, 0.0, 0.0, 0.0), lat[0], lon[0], float(z[1]))]
    current = None
    last = len(starts) - 1
    for i in range(1, last):
        if np.isfinite(speeds[i - 1]) and (current is None or abs(speeds[i - 1] - current) > SPEED_TOL_M_PER_S):
            current = float(speeds[i - 1])
            items.append(
                Item(MAV_CMD_DO_CHANGE_SPEED, MAV_FRAME_MISSION, (SPEED_TYPE_GROUND, current, -1.0, 0.0), 0, 0, 0)
            )
        hold = float(leave[i] - arrive[i])
        if i == station:
            if victim_deg is not None:
                items.append(Item(MAV_CMD_DO_SET_ROI_LOCATION, rel, (0.0, 0.0, 0.0, 0.0), *victim_deg, 0.0))
            loiter = v.leave_station_s - v.on_station_s
            items.append(Item(MAV_CMD_NAV_LOITER_TIME, rel, (loiter, 0.0, 0.0, 0.0), lat[i], lon[i], float(z[i])))
            if hold - loiter > HOLD_TOL_S:  # payload off, waiting for its landing slot
                extra = (hold - loiter, 0.0, 0.0, 0.0)
                items.append(Item(MAV_CMD_NAV_WAYPOINT, rel, extra, lat[i], lon[i], float(z[i])))
        elif i > 1 or hold > HOLD_TOL_S or horizontal[0] > POINT_TOL_M:
            # the point straight above the pad is the takeoff itself, unless the path waits there
            items.append(Item(MAV_CMD_NAV_WAYPOINT, rel, (hold, 0.0, 0.0, 0.0), lat[i], lon[i], float(z[i])))
    items.append(Item(MAV_CMD_NAV_LAND, rel, (0.0, 0.0, 0.0, 0.0), lat[last], lon[last], 0.0))
    return items


def _victim(g: GeoMission, v: GeoVehicle) -> tuple[float, float] | None:
    if v.role == "fbs" or v.target is None or not 0 <= v.target < len(g.targets_deg):
        return None
    lat, lon = g.targets_deg[v.target].tolist()
    return lat, lon


def _site(g: GeoMission, v: GeoVehicle) -> dict[str, Any]:
    return next(s for s in g.sites if s["name"] == v.launch)


def mission_plans(
    mission: Mapping[str, Any], format: str = "qgc", firmware: str = "px4", source: str | None = None
) -> dict[str, str]:
    """One plan per vehicle as ``{file name: text}``: ``uav-0.plan``, …, ``fbs.plan`` (or ``.waypoints``).

    ``format`` is a registered ``plans`` format (:mod:`uavjrc.formats.registry`).
    """
    fmt = export_format(format, "plans")
    if firmware not in FIRMWARE:
        raise InputError(f"unknown firmware {firmware!r}; choose {' or '.join(FIRMWARE)}", "--firmware")
    g = geo_mission(mission, source)
    files: dict[str, str] = {}
    for k, v in enumerate(g.vehicles):
        name = file_stem(v.name, source, f"vehicles[{k}].name") + fmt.suffix
        if name in files:
            raise InputError(f"the name {v.name!r} is used twice; each vehicle needs its own", source, f"vehicles[{k}]")
        files[name] = fmt.write(g, v, firmware=firmware)
    return files


def result_plans(result: SolveResult, format: str = "qgc", launch: Any = None, firmware: str = "px4") -> dict[str, str]:
    """:meth:`SolveResult.to_mission`: the plans of the mission planned from ``result`` (and ``launch``)."""
    return mission_plans(plan_mission(result, launch).to_dict(), format, firmware)


register_output("to_mission", result_plans)
register_output("plan_mission", plan_mission)


# --- a folder of plans, written as a set -----------------------------------------------


def write_plan_set(folder: str | Path, files: Mapping[str, str]) -> list[str]:
    """Write ``files`` as the whole content of the plan folder ``folder``; return the stale plans removed.

    All or nothing: the plans are written into a fresh temporary folder beside
    ``folder`` first, then that folder replaces ``folder`` by rename, so a
    reader sees the old set or the new one, and a failed export leaves
    ``folder`` as it was. A reused folder may only hold plans (``*.plan``,
    ``*.waypoints``): plans of an earlier export that the new set lacks are
    removed (and returned, so the caller can say so); any other file makes the
    export refuse, since it is not ours to delete.
    """
    folder = Path(folder)
    out = str(folder)
    if folder.exists() and not folder.is_dir():
        raise InputError("exists and is not a folder; plans are written into a folder", out, "--out")
    old = sorted(p.name for p in folder.iterdir()) if folder.is_dir() else []
    foreign = [n for n in old if not (n.endswith(_plan_suffixes()) and (folder / n).is_file())]
    if foreign:
        raise InputError(
            f"holds {foreign[0]!r}, which is not a plan; give an empty folder or one holding only plans",
            out,
            "--out",
        )
    stale = [n for n in old if n not in files]
    parent = folder.parent
    staging = None
    try:
        parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(dir=parent, prefix=f".{folder.name[:100]}.", suffix=".new"))
        for name, text in files.items():
            atomic_write_text(staging / name, text, sync=False)
        _fsync_dir(staging)
        os.chmod(staging, 0o777 & ~_umask())
        if folder.is_dir():
            retired = Path(tempfile.mkdtemp(dir=parent, prefix=f".{folder.name[:100]}.", suffix=".old"))
            os.replace(folder, retired / "plans")
            try:
                os.replace(staging, folder)
            except OSError:
                os.replace(retired / "plans", folder)  # put the old set back
                os.rmdir(retired)
                raise
            shutil.rmtree(retired, ignore_errors=True)
        else:
            os.replace(staging, folder)
        staging = None
        _fsync_dir(parent)
    except OSError as exc:
        raise InputError(f"cannot write the plans ({exc.strerror or exc})", out, "--out") from None
    finally:
        if staging is not None:
            shutil.rmtree(staging, ignore_errors=True)
    return stale


def _plan_suffixes() -> tuple[str, ...]:
    return tuple(FORMATS[name].suffix for name in format_names("plans"))


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


__all__ = ["FIRMWARE", "Item", "mission_items", "mission_plans", "result_plans", "write_plan_set"]
