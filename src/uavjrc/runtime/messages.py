"""The runtime's wire format: small, versioned, authenticated JSON messages with a schema.

Every datagram is one JSON object followed by a 32-byte tag::

    {"v":2,"type":"report","src":"uav/3","inc":0,"seq":17,"dst":"fbs","dst_inc":0,"round":5,...}<tag>

``v`` is the protocol version, ``src`` the sender's agent name, ``inc`` its
incarnation (0, then one more for each restart of a UAV's agent), ``seq``
its message counter (from 0 per incarnation, one more per datagram put on
the wire), ``dst`` and ``dst_inc`` the receiver and the incarnation it is
meant for. The tag is HMAC-SHA256 under the run's key over every byte of
the JSON text, so it covers the message, the sender's identity, its
counter and the receiver.

A receiver (:class:`Verifier`) checks, in this order, and drops the datagram
at the first failure, counting the reason: size, tag, parse, schema, ranges,
receiver, role (which agent may send which type to whom) and counter (the
pair (``inc``, ``seq``) must increase strictly per sender). Nothing of a
datagram is used, and no counter moves, before its tag is verified; the
counter moves only once every check passed. See docs/runtime.md.

JSON writes Python floats with ``repr``, which reads back bit for bit, so a
position or a power crosses the wire unchanged; ``null`` stands for an
infinite distance (JSON has no infinity).
"""

from __future__ import annotations

import hashlib
import hmac
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from ..core.strictjson import loads

VERSION = 2
#: Most bytes of one datagram, tag included (the largest message, a ``nearby`` list, is a few KiB).
MAX_DATAGRAM = 16384
TAG_BYTES = 32
#: Longest decimal integer accepted on the wire (every counter, round and id fits in 2**53).
MAX_INT_DIGITS = 15
MAX_INT = 2**53
FBS, SKY = "fbs", "sky"

# Field kinds (ranges in :class:`Bounds`): "round", "phase", "keep", "boot", "bool", "pos" (a position
# in the area [m]), "xy" (a target in the area [m]), "gamma" in [0, 1], "rcs" [m^2] > 0,
# "weight" in [0, 1], "power" [W] >= 0, "length" [m] >= 0, "length?" (a length or null for
# infinity), "points" (a list of [id, x, y, z]: sensed UAVs and their positions [m]).
SCHEMA: dict[str, dict[str, str]] = {
    # FBS -> UAV: round r starts; FBS position [m] and total received power [W].
    "broadcast": {"round": "round", "fbs": "pos", "total_received_w": "power"},
    # UAV -> FBS: own state after acting on broadcast `round` (0: hello at start).
    "report": {
        "round": "round",
        "boot": "boot",
        "position": "pos",
        "gamma": "gamma",
        "target": "xy",
        "rcs_m2": "rcs",
        "weight": "weight",
        "acted": "bool",
        "stuck": "bool",
    },
    # UAV -> sensing service: clearance around `point` within `radius` [m].
    "query": {"round": "round", "point": "pos", "radius": "length"},
    # sensing service -> UAV: distance [m] to the nearest other UAV (null: none within the radius).
    "clearance": {"round": "round", "distance": "length?"},
    # UAV -> sensing service: what the UAV will do this round (a move and where to, or hold).
    "intent": {"round": "round", "move": "bool", "destination": "pos"},
    # sensing service -> mover: must it yield (C3 repair), or was its intent too late for the round.
    "verdict": {"round": "round", "yield": "bool", "late": "bool"},
    # UAV -> sensing service (djrc+): every UAV within `radius` [m] of `centre` in sensing phase `phase`.
    "sense": {"round": "round", "phase": "phase", "centre": "pos", "radius": "length"},
    # sensing service -> UAV: the UAVs there where the round began, and the movers that keep their move.
    "nearby": {"round": "round", "phase": "phase", "base": "points", "movers": "points"},
    # UAV whose move was undone -> sensing service (djrc+): its retry destination in phase `phase` >= 1.
    "reintent": {"round": "round", "phase": "phase", "destination": "pos"},
    # sensing service -> retrying UAV: must it yield again, or was it too late.
    "reverdict": {"round": "round", "phase": "phase", "yield": "bool", "late": "bool"},
    # UAV (re)starting -> sensing service: where am I (the UAV's own GPS fix).
    "locate": {},
    "position": {"position": "pos"},
    # FBS -> everyone: the run is over; go back to your state after round `keep` (-1: stay).
    "stop": {"keep": "keep"},
}

#: Which kind of agent may send each type, and to which kind (the rest is refused as ``role``).
ROLES: dict[str, tuple[str, tuple[str, ...]]] = {
    "broadcast": (FBS, ("uav",)),
    "report": ("uav", (FBS,)),
    "query": ("uav", (SKY,)),
    "clearance": (SKY, ("uav",)),
    "intent": ("uav", (SKY,)),
    "verdict": (SKY, ("uav",)),
    "sense": ("uav", (SKY,)),
    "nearby": (SKY, ("uav",)),
    "reintent": ("uav", (SKY,)),
    "reverdict": (SKY, ("uav",)),
    "locate": ("uav", (SKY,)),
    "position": (SKY, ("uav",)),
    "stop": (FBS, ("uav", SKY)),
}

ENVELOPE = ("v", "type", "src", "inc", "seq", "dst", "dst_inc")

#: Reasons a datagram is rejected (the keys of ``network.rejected``).
REASONS = (
    "oversized",  # more than MAX_DATAGRAM bytes
    "source",  # from an address that is not the claimed sender's
    "tag",  # no valid HMAC tag under the run's key
    "malformed",  # authentic but not a valid message of this version (parse, fields, kinds)
    "range",  # a field outside its range (area, gamma, RCS, rounds, ids)
    "receiver",  # meant for another agent or another incarnation of this one
    "role",  # a type this sender may not send to this receiver
    "replay",  # a counter not above the last one accepted from this sender
    "round",  # a round outside the window of the receiver's current round
)


def uav_name(uav: int) -> str:
    """Agent name of UAV ``uav`` (its index in the scenario)."""
    return f"uav/{uav}"


def uav_index(name: str) -> int | None:
    """Index of a UAV agent name, ``None`` for another agent."""
    prefix, _, number = name.partition("/")
    if prefix != "uav" or not number.isascii() or not number.isdigit() or len(number) > MAX_INT_DIGITS:
        return None
    return int(number)


def role_of(name: str) -> str:
    """``fbs``, ``sky`` or ``uav``: the kind of an agent name."""
    return "uav" if uav_index(name) is not None else name


@dataclass(frozen=True)
class Bounds:
    """The ranges every field must lie in, from the area and the swarm.

    Attributes
    ----------
    low, high : tuple of float
        Corners of the box positions must lie in [m]: the area (ground to
        H_max) widened by ``margin_m`` on every side.
    n_uavs : int
        UAV ids are 0 .. n_uavs - 1.
    max_round : int
        Highest round any agent may speak of (T_m plus one).
    max_length_m : float
        Longest radius or distance that makes sense in the area [m].
    max_phase : int
        Highest sensing phase (DJRC+'s retry phases).
    """

    low: tuple[float, float, float]
    high: tuple[float, float, float]
    n_uavs: int
    max_round: int
    max_length_m: float
    max_phase: int = 3
    max_boot: int = 10**6

    @classmethod
    def for_area(
        cls, x: tuple[float, float], y: tuple[float, float], h_max: float, n_uavs: int, max_round: int, margin_m: float
    ) -> Bounds:
        low = (x[0] - margin_m, y[0] - margin_m, -margin_m)
        high = (x[1] + margin_m, y[1] + margin_m, h_max + margin_m)
        diagonal = math.dist(low, high)
        return cls(low, high, n_uavs, max_round, 4 * diagonal)

    def knows(self, name: str) -> bool:
        """Whether ``name`` is an agent of this swarm."""
        uav = uav_index(name)
        return name in (FBS, SKY) if uav is None else uav < self.n_uavs

    def check(self, kind: str, value: Any) -> bool:
        """Whether ``value`` is of field kind ``kind`` and within its range."""
        if kind == "bool":
            return isinstance(value, bool)
        if kind in ("round", "phase", "keep", "boot"):
            low, high = {
                "round": (0, self.max_round),
                "phase": (0, self.max_phase),
                "keep": (-1, self.max_round),
                "boot": (0, self.max_boot),
            }[kind]
            return _is_int(value) and low <= value <= high
        if kind == "pos":
            return _is_vector(value, 3) and all(
                lo <= v <= hi for v, lo, hi in zip(value, self.low, self.high, strict=False)
            )
        if kind == "xy":
            return _is_vector(value, 2) and all(
                lo <= v <= hi for v, lo, hi in zip(value, self.low, self.high, strict=False)
            )
        if kind == "points":
            return (
                isinstance(value, list)
                and len(value) <= self.n_uavs
                and all(
                    isinstance(row, list)
                    and len(row) == 4
                    and _is_int(row[0])
                    and 0 <= row[0] < self.n_uavs
                    and self.check("pos", row[1:])
                    for row in value
                )
            )
        if kind == "length?" and value is None:
            return True
        if not _is_number(value):
            return False
        if kind in ("gamma", "weight"):
            return 0.0 <= value <= 1.0
        if kind == "rcs":
            return 0.0 < value <= 1e6
        if kind in ("length", "length?"):
            return 0.0 <= value <= self.max_length_m
        if kind == "power":
            return 0.0 <= value <= 1e6
        raise ValueError(f"unknown field kind {kind!r}")


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and -MAX_INT <= value <= MAX_INT


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _is_vector(value: Any, size: int) -> bool:
    return isinstance(value, list) and len(value) == size and all(_is_number(v) for v in value)


@dataclass(frozen=True)
class Message:
    """One verified message: its type, sender, the sender's incarnation and counter, and its fields."""

    type: str
    src: str
    seq: int
    fields: dict[str, Any]
    inc: int = 0

    def __getitem__(self, name: str) -> Any:
        return self.fields[name]


def _wire(kind: str, value: Any) -> Any:
    if kind == "length?":
        return None if math.isinf(value) else float(value)
    if kind in ("pos", "xy"):
        return [float(v) for v in value]
    if kind == "points":
        return [[int(row[0]), float(row[1]), float(row[2]), float(row[3])] for row in value]
    if kind in ("round", "phase", "keep", "boot"):
        return int(value)
    if kind == "bool":
        return bool(value)
    return float(value)


def _parse(data: bytes) -> Any:
    """Strict JSON: no NaN or Infinity, no integer of more than MAX_INT_DIGITS digits."""
    return loads(data, "message", max_digits=MAX_INT_DIGITS)


class Signer:
    """Seals an agent's messages: JSON text, then the HMAC-SHA256 tag under the run's key.

    Parameters
    ----------
    key : bytes or None
        The run's secret key; ``None`` only for the benchmark of the tag's
        cost (the tag is then 32 zero bytes and no receiver checks it).
    name : str
        This agent's name.
    inc : int
        Its incarnation.
    """

    def __init__(self, key: bytes | None, name: str, inc: int = 0):
        self.key, self.name, self.inc = key, name, inc
        self.seq = 0

    def seal(self, dst: str, dst_inc: int, kind: str, fields: dict[str, Any]) -> bytes:
        """The datagram of one message to ``dst`` (incarnation ``dst_inc``); the counter moves on."""
        spec = SCHEMA[kind]
        if set(fields) != set(spec):
            raise ValueError(f"{kind} needs fields {sorted(spec)}, got {sorted(fields)}")
        body = {"v": VERSION, "type": kind, "src": self.name, "inc": self.inc, "seq": self.seq}
        body.update(dst=dst, dst_inc=dst_inc)
        body.update({name: _wire(spec[name], value) for name, value in fields.items()})
        self.seq += 1
        text = json.dumps(body, separators=(",", ":"), allow_nan=False).encode()
        return text + tag(self.key, text)


def tag(key: bytes | None, text: bytes) -> bytes:
    """HMAC-SHA256 of ``text`` under ``key`` (32 zero bytes without a key)."""
    return bytes(TAG_BYTES) if key is None else hmac.digest(key, text, hashlib.sha256)


@dataclass
class Verifier:
    """Checks every datagram an agent receives; a message comes out only if every check passed.

    Parameters
    ----------
    key : bytes or None
        The run's key (``None``: tags are not checked; the benchmark's switch).
    name : str
        The receiving agent's name.
    inc : int
        Its incarnation: a message for another incarnation is refused.
    bounds : Bounds
        Field ranges.
    """

    key: bytes | None
    name: str
    inc: int
    bounds: Bounds
    #: per sender: the (incarnation, counter) of the last message accepted
    last: dict[str, tuple[int, int]] = field(default_factory=dict)
    rejected: dict[str, int] = field(default_factory=dict)

    def reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1

    def accept(self, data: bytes, source_ok: Callable[[str], bool] = lambda src: True) -> Message | None:
        """The verified message in ``data``, or ``None`` (the reason counted in :attr:`rejected`).

        ``source_ok(src)`` says whether the datagram came from the address agent ``src`` sends from.
        """
        reason, message = self._check(data, source_ok)
        if message is None:
            self.reject(reason)
            return None
        self.last[message.src] = (message.inc, message.seq)  # only now: the message passed every check
        return message

    def _check(self, data: bytes, source_ok: Callable[[str], bool]) -> tuple[str, Message | None]:
        if len(data) > MAX_DATAGRAM:
            return "oversized", None
        text, got = data[:-TAG_BYTES], data[-TAG_BYTES:]
        if len(data) <= TAG_BYTES or (self.key is not None and not hmac.compare_digest(got, tag(self.key, text))):
            return "tag", None
        try:
            body = _parse(text)
        except (ValueError, RecursionError):
            return "malformed", None
        message, reason = self._fields(body)
        if message is None:
            return reason, None
        if body["dst"] != self.name or body["dst_inc"] != self.inc:
            return "receiver", None
        sender, receivers = ROLES[message.type]
        if role_of(message.src) != sender or role_of(self.name) not in receivers:
            return "role", None
        if not source_ok(message.src):
            return "source", None  # authentic, but replayed from another socket
        if (message.inc, message.seq) <= self.last.get(message.src, (-1, -1)):
            return "replay", None
        return "", message

    def _fields(self, body: Any) -> tuple[Message | None, str]:
        """The message of a parsed body if it is well formed and every field is in range."""
        if not isinstance(body, dict) or body.get("v") != VERSION:
            return None, "malformed"
        kind, src = body.get("type"), body.get("src")
        spec = SCHEMA.get(kind) if isinstance(kind, str) else None
        if spec is None or not isinstance(src, str) or not isinstance(body.get("dst"), str):
            return None, "malformed"
        if set(body) != set(ENVELOPE) | set(spec):
            return None, "malformed"
        b = self.bounds
        envelope = (body["inc"], body["seq"], body["dst_inc"])
        if not all(_is_int(v) and v >= 0 for v in envelope):
            return None, "malformed"
        if not (b.knows(src) and body["inc"] <= b.max_boot and body["dst_inc"] <= b.max_boot):
            return None, "range"
        for name, kind_ in spec.items():
            if not b.check(kind_, body[name]):
                return None, "range"
        fields = {
            name: math.inf if kind_ == "length?" and body[name] is None else body[name] for name, kind_ in spec.items()
        }
        if kind == "report" and fields["boot"] != body["inc"]:
            return None, "malformed"  # a report's boot is its sender's incarnation
        return Message(kind, src, body["seq"], fields, body["inc"]), ""


def json_schema() -> dict[str, Any]:
    """The wire format's JSON text as a JSON Schema (draft 2020-12) document, for other implementations.

    The datagram is this JSON text followed by the 32-byte HMAC-SHA256 tag over it.
    """
    number = {"type": "number"}
    kinds = {
        "round": {"type": "integer", "minimum": 0},
        "phase": {"type": "integer", "minimum": 0},
        "keep": {"type": "integer", "minimum": -1},
        "boot": {"type": "integer", "minimum": 0},
        "bool": {"type": "boolean"},
        "pos": {"type": "array", "items": number, "minItems": 3, "maxItems": 3},
        "xy": {"type": "array", "items": number, "minItems": 2, "maxItems": 2},
        "gamma": {"type": "number", "minimum": 0, "maximum": 1},
        "weight": {"type": "number", "minimum": 0, "maximum": 1},
        "rcs": {"type": "number", "exclusiveMinimum": 0},
        "power": {"type": "number", "minimum": 0},
        "length": {"type": "number", "minimum": 0},
        "length?": {"type": ["number", "null"], "minimum": 0},
        "points": {
            "type": "array",
            "items": {"type": "array", "items": number, "minItems": 4, "maxItems": 4},
        },
    }
    counter = {"type": "integer", "minimum": 0}
    envelope = {
        "v": {"const": VERSION},
        "src": {"type": "string"},
        "inc": counter,
        "seq": counter,
        "dst": {"type": "string"},
        "dst_inc": counter,
    }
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
        "title": "uavjrc runtime message (the JSON text before the 32-byte tag)",
        "oneOf": variants,
    }
