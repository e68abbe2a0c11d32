"""Load QGroundControl .plan files with MAVSDK's real importer and print what it found (JSON).

Run as ``python mavsdk_import.py PLAN...`` (a subprocess, so that a crash in the
native library cannot take the test process with it). A ground-station MAVSDK
instance is joined to an autopilot MAVSDK instance by a ``raw://`` connection on
both sides, bytes handed across in process; MAVSDK imports a plan for the
system it is connected to. For a PX4 (generic) autopilot the importer checks the
planned home but keeps it out of the items; for ArduPilot it puts home first as
item 0, so a second system announces itself as ArduPilot with a real MAVLink
HEARTBEAT (encoded by pymavlink) and the plans are imported for it too.
"""

from __future__ import annotations

import json
import sys
import threading
import time

from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.mission_raw import MissionRaw
from pymavlink.dialects.v20 import common as mavlink

ARDUPILOT_SYSTEM_ID = 2


def _items(items: list) -> list[dict]:
    return [{k: getattr(it, k) for k in ("seq", "frame", "command", "x", "y", "z", "mission_type")} for it in items]


def _import(system: object, paths: list[str]) -> list[dict]:
    importer = MissionRaw(system)
    out = []
    for path in paths:
        data = importer.import_qgroundcontrol_mission(path)
        out.append({"mission": _items(data.mission_items), "fence": _items(data.geofence_items)})
    return out


def main(paths: list[str]) -> dict:
    ground = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    autopilot = Mavsdk(Configuration.create_with_component_type(ComponentType.AUTOPILOT))
    ground.add_any_connection("raw://")
    autopilot.add_any_connection("raw://")
    to_ground = autopilot.subscribe_raw_bytes_to_be_sent(ground.pass_received_raw_bytes)
    to_autopilot = ground.subscribe_raw_bytes_to_be_sent(autopilot.pass_received_raw_bytes)
    encoder = mavlink.MAVLink(None, srcSystem=ARDUPILOT_SYSTEM_ID, srcComponent=1)
    heartbeat = encoder.heartbeat_encode(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, mavlink.MAV_STATE_STANDBY
    ).pack(encoder)
    stop = threading.Event()

    def beat() -> None:
        while not stop.is_set():
            ground.pass_received_raw_bytes(heartbeat)
            time.sleep(0.05)

    beater = threading.Thread(target=beat, daemon=True)
    beater.start()
    try:
        deadline = time.monotonic() + 10.0
        while ground.system_count() < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        systems = {s.autopilot_type(): s for s in ground.get_systems()}
        result = {"autopilots": sorted(int(k) for k in systems)}
        for kind, system in systems.items():
            result[str(int(kind))] = _import(system, paths)
        del systems, system
    finally:
        stop.set()
        beater.join()
        autopilot.unsubscribe_raw_bytes_to_be_sent(to_ground)
        ground.unsubscribe_raw_bytes_to_be_sent(to_autopilot)
        ground.destroy()
        autopilot.destroy()
    return result


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1:])))
