"""Load QGroundControl .plan files with MAVSDK's real importer and print what it found (JSON).

Run as ``python mavsdk_import.py PLAN...`` (a subprocess, so that a crash in the
native library cannot take the test process with it). A ground-station MAVSDK
instance is joined to an autopilot MAVSDK instance by a ``raw://`` connection on
both sides, bytes handed across in process; MAVSDK imports a plan for the
system it is connected to. Bytes cross through a queue and one pump thread:
handing them over inside a send callback would make each instance wait on
the other's lock. For a PX4 (generic) autopilot the importer checks the
planned home but keeps it out of the items; for ArduPilot it puts home first as
item 0, so a second system announces itself as ArduPilot with a real MAVLink
HEARTBEAT (encoded by pymavlink) and the plans are imported for it too.
"""

from __future__ import annotations

import json
import queue
import sys
import threading
import time

from mavsdk import Autopilot, ComponentType, Configuration, Mavsdk
from mavsdk.plugins.mission_raw import MissionRaw
from pymavlink.dialects.v20 import common as mavlink

ARDUPILOT_SYSTEM_ID = 2


def _items(items: list) -> list[dict]:
    keys = ("seq", "frame", "command", "param1", "param2", "x", "y", "z", "mission_type")
    return [{k: getattr(it, k) for k in keys} for it in items]


def _import(system: object, paths: list[str]) -> list[dict]:
    importer = MissionRaw(system)
    out = []
    for path in paths:
        data = importer.import_qgroundcontrol_mission(path)
        out.append(
            {
                "mission": _items(data.mission_items),
                "fence": _items(data.geofence_items),
                "rally": _items(data.rally_items),
            }
        )
    return out


def main(paths: list[str]) -> dict:
    ground = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    autopilot = Mavsdk(Configuration.create_with_component_type(ComponentType.AUTOPILOT))
    ground.add_any_connection("raw://")
    autopilot.add_any_connection("raw://")
    wire: queue.SimpleQueue = queue.SimpleQueue()
    to_ground = autopilot.subscribe_raw_bytes_to_be_sent(lambda data: wire.put((ground, data)))
    to_autopilot = ground.subscribe_raw_bytes_to_be_sent(lambda data: wire.put((autopilot, data)))
    encoder = mavlink.MAVLink(None, srcSystem=ARDUPILOT_SYSTEM_ID, srcComponent=1)
    heartbeat = encoder.heartbeat_encode(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, mavlink.MAV_STATE_STANDBY
    ).pack(encoder)
    stop = threading.Event()

    def pump() -> None:
        next_beat = 0.0
        while not stop.is_set():
            if time.monotonic() >= next_beat:  # the ArduPilot system's 20 Hz heartbeat
                wire.put((ground, heartbeat))
                next_beat = time.monotonic() + 0.05
            try:
                target, data = wire.get(timeout=0.01)
            except queue.Empty:
                continue
            target.pass_received_raw_bytes(data)

    pumper = threading.Thread(target=pump, daemon=True)
    pumper.start()
    try:
        # Both systems, each with its autopilot type known from a heartbeat; a loaded machine may take a while.
        deadline = time.monotonic() + 30.0
        systems: dict = {}
        while time.monotonic() < deadline:
            systems = {s.autopilot_type(): s for s in ground.get_systems()}
            if set(systems) == {Autopilot.GENERIC, Autopilot.ARDUPILOT}:
                break
            time.sleep(0.05)
        result = {"autopilots": sorted(int(k) for k in systems)}
        for kind, system in systems.items():
            result[str(int(kind))] = _import(system, paths)
        del systems, system
    finally:
        stop.set()
        pumper.join()
        autopilot.unsubscribe_raw_bytes_to_be_sent(to_ground)
        ground.unsubscribe_raw_bytes_to_be_sent(to_autopilot)
        ground.destroy()
        autopilot.destroy()
    return result


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1:])))
