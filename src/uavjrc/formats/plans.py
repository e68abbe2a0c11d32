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

import csv
import io
import json
import os
import shutil
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import InputError
from ..core.escape import csv_text, file_stem, json_strings
from ..core.util import atomic_write_text
from .export import GeoMission, GeoVehicle, geo_mission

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
MAV_TYPE_QUADROTOR = 2
#: ``firmwareType`` of a QGroundControl plan (MAV_AUTOPILOT).
FIRMWARE = {"px4": 12, "ardupilot": 3}
#: QGroundControl's AltitudeMode for heights relative to home.
QGC_ALTITUDE_RELATIVE = 1
#: File name extension of each plan format.
PLAN_SUFFIX = {"qgc": ".plan", "wpl": ".waypoints"}
#: Speeds closer than this are the same speed [m/s]; positions closer than this are one point [m].
SPEED_TOL_M_PER_S = 1e-3
POINT_TOL_M = 1e-6
#: A wait shorter than this is no wait [s].
HOLD_TOL_S = 1e-6
MANIFEST_COLUMNS = (
    "vehicle",
    "role",
    "target_name",
    "launch",
    "pad",
    "takeoff_s",
    "on_station_s",
    "leave_station_s",
    "landed_s",
    "station_lat_deg",
    "station_lon_deg",
    "station_height_m",
    "energy_wh",
    "reserve_wh",
)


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


def qgc_plan(g: GeoMission, v: GeoVehicle, firmware: str = "px4") -> dict[str, Any]:
    """A QGroundControl plan (``fileType`` Plan, version 1) for one vehicle, with fence and rally points."""
    items = []
    for k, it in enumerate(mission_items(v, _victim(g, v))):
        entry: dict[str, Any] = {
            "type": "SimpleItem",
            "autoContinue": True,
            "command": it.command,
            "doJumpId": k + 1,
            "frame": it.frame,
            "params": [*it.params, it.lat, it.lon, it.alt],
        }
        if it.is_nav:
            entry |= {"Altitude": it.alt, "AltitudeMode": QGC_ALTITUDE_RELATIVE, "AMSLAltAboveTerrain": None}
        items.append(entry)
    home = v.track_deg[0].tolist()
    rally = [[s["lat_deg"], s["lon_deg"], g.takeoff_height_m[v.role]] for s in g.sites]
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "uavjrc",
        "mission": {
            "version": 2,
            "firmwareType": FIRMWARE[firmware],
            "vehicleType": MAV_TYPE_QUADROTOR,
            "cruiseSpeed": _max_speed(v),
            "hoverSpeed": _max_speed(v),
            "globalPlanAltitudeMode": QGC_ALTITUDE_RELATIVE,
            "plannedHomePosition": [*home, _site(g, v)["alt_amsl_m"]],
            "items": items,
        },
        "geoFence": {
            "version": 2,
            "circles": [],
            "polygons": [{"inclusion": True, "version": 1, "polygon": g.area_deg.tolist()}],
        },
        "rallyPoints": {"version": 2, "points": rally},
    }


def _max_speed(v: GeoVehicle) -> float:
    w = v.waypoints_m
    dt = np.diff(w[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        speed = np.where(dt > 0, np.hypot(*np.diff(w[:, 1:3], axis=0).T) / dt, 0.0)
    return float(np.max(speed, initial=0.0))


def wpl_text(g: GeoMission, v: GeoVehicle) -> str:
    """The ``QGC WPL 110`` file: home (item 0, absolute altitude AMSL), then the plan's items.

    Columns: seq, current, frame, command, param1-4, latitude, longitude, altitude, autocontinue.
    """
    lat, lon = v.track_deg[0].tolist()
    home = Item(MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL, (0.0, 0.0, 0.0, 0.0), lat, lon, _site(g, v)["alt_amsl_m"])
    lines = ["QGC WPL 110"]
    for seq, it in enumerate([home, *mission_items(v, _victim(g, v))]):
        params = "\t".join(f"{p:.6f}" for p in it.params)
        row = (
            f"{seq}\t{int(seq == 0)}\t{it.frame}\t{it.command}\t{params}\t{it.lat:.10f}\t{it.lon:.10f}\t{it.alt:.4f}\t1"
        )
        lines.append(row)
    return "\n".join(lines) + "\n"


def mission_plans(
    mission: Mapping[str, Any], format: str = "qgc", firmware: str = "px4", source: str | None = None
) -> dict[str, str]:
    """One plan per vehicle as ``{file name: text}``: ``uav-0.plan``, …, ``fbs.plan`` (or ``.waypoints``)."""
    if format not in PLAN_SUFFIX:
        raise InputError(f"unknown plan format {format!r}; choose qgc or wpl", "--format")
    if firmware not in FIRMWARE:
        raise InputError(f"unknown firmware {firmware!r}; choose {' or '.join(FIRMWARE)}", "--firmware")
    g = geo_mission(mission, source)
    files: dict[str, str] = {}
    for k, v in enumerate(g.vehicles):
        name = file_stem(v.name, source, f"vehicles[{k}].name") + PLAN_SUFFIX[format]
        if name in files:
            raise InputError(f"the name {v.name!r} is used twice; each vehicle needs its own", source, f"vehicles[{k}]")
        if format == "wpl":
            files[name] = wpl_text(g, v)
        else:
            plan = json_strings(qgc_plan(g, v, firmware))
            files[name] = json.dumps(plan, indent=2, ensure_ascii=False, allow_nan=False) + "\n"
    return files


def manifest_csv(mission: Mapping[str, Any], source: str | None = None) -> str:
    """The manifest: one CSV row per vehicle with :data:`MANIFEST_COLUMNS` (text cells through ``csv_text``)."""
    g = geo_mission(mission, source)
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(MANIFEST_COLUMNS)
    for v in g.vehicles:
        lat, lon = v.station_deg.tolist()
        text = [csv_text(str(x)) if x is not None else "" for x in (v.name, v.role, v.target_name, v.launch)]
        numbers = (v.times_s[0], v.on_station_s, v.leave_station_s, v.times_s[-1], lat, lon, v.station_height_m)
        writer.writerow([*text, v.pad, *(repr(float(x)) for x in numbers), repr(v.energy_wh), repr(v.reserve_wh)])
    return out.getvalue()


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
    foreign = [n for n in old if not (n.endswith(tuple(PLAN_SUFFIX.values())) and (folder / n).is_file())]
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


__all__ = [
    "FIRMWARE",
    "MANIFEST_COLUMNS",
    "PLAN_SUFFIX",
    "Item",
    "manifest_csv",
    "mission_items",
    "mission_plans",
    "qgc_plan",
    "wpl_text",
    "write_plan_set",
]
