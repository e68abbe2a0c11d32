"""The runtime's wire format: small, versioned JSON messages with a schema.

Every datagram is one JSON object::

    {"v": 1, "type": "report", "src": "uav/3", "seq": 17, "round": 5, ...}

``v`` is the protocol version, ``src`` the sender's agent name, ``seq`` the
sender's message counter (from 0, per incarnation of the agent). The other
fields depend on ``type`` and are listed in :data:`SCHEMA`. A datagram of
another version, an unknown type or a field of the wrong kind is dropped by
the receiver (and counted as ``invalid``), never half-used.

JSON writes Python floats with ``repr``, which reads back bit for bit, so a
position or a power crosses the wire unchanged; ``null`` stands for an
infinite distance (JSON has no infinity).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

VERSION = 1
#: Most bytes of one datagram (the largest message, a report, is about 250).
MAX_DATAGRAM = 16384

# Field kinds: "int", "float", "bool", "vec3", "vec2", "float?" (a float or null for infinity),
# "points" (a list of [id, x, y, z]: sensed UAVs and their positions [m]).
SCHEMA: dict[str, dict[str, str]] = {
    # FBS -> UAV: round r starts; FBS position [m] and total received power [W].
    "broadcast": {"round": "int", "fbs": "vec3", "total_received_w": "float"},
    # UAV -> FBS: own state after acting on broadcast `round` (0: hello at start).
    "report": {
        "round": "int",
        "boot": "int",
        "position": "vec3",
        "gamma": "float",
        "target": "vec2",
        "rcs_m2": "float",
        "acted": "bool",
        "stuck": "bool",
    },
    # UAV -> sensing service: clearance around `point` within `radius` [m].
    "query": {"round": "int", "point": "vec3", "radius": "float"},
    # sensing service -> UAV: distance [m] to the nearest other UAV (null: none within the radius).
    "clearance": {"round": "int", "distance": "float?"},
    # UAV -> sensing service: what the UAV will do this round (a move and where to, or hold).
    "intent": {"round": "int", "move": "bool", "destination": "vec3"},
    # sensing service -> mover: must it yield (C3 repair), or was its intent too late for the round.
    "verdict": {"round": "int", "yield": "bool", "late": "bool"},
    # UAV -> sensing service (djrc+): every UAV within `radius` [m] of `centre` in sensing phase `phase`.
    "sense": {"round": "int", "phase": "int", "centre": "vec3", "radius": "float"},
    # sensing service -> UAV: the UAVs there where the round began, and the movers that keep their move.
    "nearby": {"round": "int", "phase": "int", "base": "points", "movers": "points"},
    # UAV whose move was undone -> sensing service (djrc+): its retry destination in phase `phase` >= 1.
    "reintent": {"round": "int", "phase": "int", "destination": "vec3"},
    # sensing service -> retrying UAV: must it yield again, or was it too late.
    "reverdict": {"round": "int", "phase": "int", "yield": "bool", "late": "bool"},
    # UAV (re)starting -> sensing service: where am I (the UAV's own GPS fix).
    "locate": {},
    "position": {"position": "vec3"},
    # FBS -> everyone: the run is over; go back to your state after round `keep` (-1: stay).
    "stop": {"keep": "int"},
}


@dataclass(frozen=True)
class Message:
    """One decoded message: its type, sender, sequence number and fields."""

    type: str
    src: str
    seq: int
    fields: dict[str, Any]

    def __getitem__(self, name: str) -> Any:
        return self.fields[name]


def _wire(kind: str, value: Any) -> Any:
    if kind == "float?":
        return None if math.isinf(value) else float(value)
    if kind in ("vec3", "vec2"):
        return [float(v) for v in value]
    if kind == "points":
        return [[int(row[0]), float(row[1]), float(row[2]), float(row[3])] for row in value]
    if kind == "float":
        return float(value)
    if kind == "int":
        return int(value)
    return bool(value)


def encode(kind: str, src: str, seq: int, **fields: Any) -> bytes:
    """Serialise one message (fields are checked against :data:`SCHEMA`)."""
    spec = SCHEMA[kind]
    if set(fields) != set(spec):
        raise ValueError(f"{kind} needs fields {sorted(spec)}, got {sorted(fields)}")
    body = {"v": VERSION, "type": kind, "src": src, "seq": seq}
    body.update({name: _wire(spec[name], value) for name, value in fields.items()})
    return json.dumps(body, separators=(",", ":"), allow_nan=False).encode()


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _valid(kind: str, value: Any) -> bool:
    if kind == "int":
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == "float":
        return _is_number(value)
    if kind == "float?":
        return value is None or _is_number(value)
    if kind == "bool":
        return isinstance(value, bool)
    if kind == "points":
        return isinstance(value, list) and all(
            isinstance(row, list) and len(row) == 4 and _valid("int", row[0]) and all(_is_number(v) for v in row[1:])
            for row in value
        )
    size = 3 if kind == "vec3" else 2
    return isinstance(value, list) and len(value) == size and all(_is_number(v) for v in value)


def decode(data: bytes) -> Message | None:
    """Parse and validate a datagram; ``None`` if it is not a valid message of this version."""
    try:
        body = json.loads(data)
    except (ValueError, RecursionError):
        return None
    if not isinstance(body, dict) or body.get("v") != VERSION:
        return None
    kind, src, seq = body.get("type"), body.get("src"), body.get("seq")
    spec = SCHEMA.get(kind) if isinstance(kind, str) else None
    if spec is None or not isinstance(src, str) or not _valid("int", seq):
        return None
    if set(body) - {"v", "type", "src", "seq"} != set(spec):
        return None
    fields = {}
    for name, field_kind in spec.items():
        value = body[name]
        if not _valid(field_kind, value):
            return None
        fields[name] = math.inf if field_kind == "float?" and value is None else value
    return Message(kind, src, seq, fields)


def json_schema() -> dict[str, Any]:
    """The wire format as a JSON Schema (draft 2020-12) document, for other implementations."""
    kinds = {
        "int": {"type": "integer"},
        "float": {"type": "number"},
        "float?": {"type": ["number", "null"]},
        "bool": {"type": "boolean"},
        "vec3": {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3},
        "vec2": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2},
        "points": {
            "type": "array",
            "items": {"type": "array", "items": {"type": "number"}, "minItems": 4, "maxItems": 4},
        },
    }
    envelope = {"v": {"const": VERSION}, "src": {"type": "string"}, "seq": {"type": "integer", "minimum": 0}}
    variants = []
    for kind, spec in SCHEMA.items():
        properties = {**envelope, "type": {"const": kind}, **{k: kinds[v] for k, v in spec.items()}}
        variants.append(
            {
                "type": "object",
                "properties": properties,
                "required": sorted(properties),
                "additionalProperties": False,
            }
        )
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "uavjrc runtime message",
        "oneOf": variants,
    }
