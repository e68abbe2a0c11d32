"""A local attacker of a running swarm, for the runtime's security tests (not a test module itself).

It knows no key. It finds the agents the way any local process can: UDP by
sniffing the loopback interface (an ``AF_PACKET`` socket; root), Zenoh by
joining the mesh at a listening loopback port of the swarm's processes and
subscribing to every key expression. It then sends, to every agent it saw:

* ``garbage``: random bytes;
* ``forged``: well-formed messages of every type, in the unauthenticated
  format of version 1 and in version 2 with a made-up tag, with the
  hostile values of the issue (a stop, a report of boot 10^9 and a UAV
  moved by 500 m, a broadcast of round 10^6, intents and locates,
  positions of 1e300, gamma = -5, a negative RCS, a 400-digit integer);
* ``oversized``: 20 KiB datagrams;
* ``replay``: datagrams it captured from the swarm, sent again (UDP: from its
  own socket, and with the sender's source address forged through a raw
  socket).

Every datagram it sends is counted by kind in :attr:`Attacker.sent`.
"""

from __future__ import annotations

import json
import os
import random
import socket
import struct
import threading
import time
from typing import Any

ETH_P_ALL = 0x0003
TYPES = (
    "broadcast",
    "report",
    "query",
    "clearance",
    "intent",
    "verdict",
    "sense",
    "nearby",
    "reintent",
    "reverdict",
    "locate",
    "position",
    "stop",
)


def _body(text: bytes) -> dict[str, Any] | None:
    """The JSON object at the start of a datagram (v1: all of it; v2: before the tag)."""
    try:
        body, _ = json.JSONDecoder().raw_decode(text.decode("latin-1"))
    except ValueError:
        return None
    return body if isinstance(body, dict) else None


def forged_bodies(src_of: dict[str, str], dst: str) -> list[tuple[str, dict[str, Any]]]:
    """Hostile messages to agent ``dst`` by family, each claiming to come from the agent that may send it."""
    fields = {
        "broadcast": {"round": 10**6, "fbs": [500.0, 500.0, 99.0], "total_received_w": 1e-9},
        "report": {
            "round": 1,
            "boot": 10**9,
            "position": [600.0, 600.0, 60.0],
            "gamma": 0.9,
            "target": [100.0, 100.0],
            "rcs_m2": 1.0,
            "weight": 0.5,
            "acted": True,
            "stuck": False,
        },
        "query": {"round": 2, "point": [1.0, 1.0, 1.0], "radius": 40.0},
        "clearance": {"round": 2, "distance": 0.0},
        "intent": {"round": 3, "move": True, "destination": [0.0, 0.0, 10.0]},
        "verdict": {"round": 3, "yield": True, "late": False},
        "sense": {"round": 3, "phase": 0, "centre": [0.0, 0.0, 10.0], "radius": 80.0},
        "nearby": {"round": 3, "phase": 0, "base": [[0, 1.0, 1.0, 1.0]], "movers": []},
        "reintent": {"round": 3, "phase": 1, "destination": [0.0, 0.0, 10.0]},
        "reverdict": {"round": 3, "phase": 1, "yield": True, "late": False},
        "locate": {},
        "position": {"position": [0.0, 0.0, 1e300]},
        "stop": {"keep": -1},
    }
    family = {"stop": "stop", "report": "report", "broadcast": "broadcast", "intent": "intent_locate"}
    family.update(locate="intent_locate", query="intent_locate", sense="intent_locate", reintent="intent_locate")
    hostile = [
        ("ranges", {**fields["report"], "boot": 0, "round": 2, "position": [1e300, -5.0, 50.0]}),
        ("ranges", {**fields["report"], "boot": 0, "round": 2, "gamma": -5.0}),
        ("ranges", {**fields["report"], "boot": 0, "round": 2, "rcs_m2": -1.0}),
    ]
    out = []
    for kind in TYPES:
        src = src_of.get(kind, "fbs")
        cases = [(family.get(kind, "replies"), fields[kind])] + (hostile if kind == "report" else [])
        for name, values in cases:
            for seq, fam in ((0, name), (10**9, name), (10**400, "bigint")):
                body = {"v": 1, "type": kind, "src": src, "seq": seq, **values}
                out.append((fam, body))
                out.append((fam, {**body, "v": 2, "inc": 0, "dst": dst, "dst_inc": 0}))
    return out


class Attacker(threading.Thread):
    """Attacks the swarm for ``duration_s`` seconds from a thread of this process.

    Parameters
    ----------
    transport : str
        ``udp`` or ``zenoh``.
    pids : callable
        Returns the process ids of the swarm (this one, and its agent processes).
    families : set of str, optional
        Only these: ``garbage``, ``oversized``, ``replay`` and the forged families ``stop``,
        ``report``, ``broadcast``, ``intent_locate``, ``replies``, ``ranges``, ``bigint``
        (default: all).
    bursts : int
        How many bursts to send (one every 0.3 s, from the first captured datagrams on).
    """

    def __init__(self, transport: str, pids: Any, bursts: int = 3, seed: int = 0, families: set[str] | None = None):
        super().__init__(daemon=True)
        self.families = families
        self.transport, self.pids, self.bursts = transport, pids, bursts
        self.done = threading.Event()
        self.rng = random.Random(seed)
        self.sent = {"garbage": 0, "forged": 0, "oversized": 0, "replay": 0, "spoofed_replay": 0}
        self.captured: list[tuple[bytes, tuple[str, int], tuple[str, int]]] = []  # data, source, dest
        self.agents: dict[str, Any] = {}  # agent name -> UDP address or key expression
        self.error: BaseException | None = None
        self._halt = threading.Event()

    def stop(self) -> None:
        self._halt.set()
        self.join(30)

    def run(self) -> None:
        try:
            (self._udp if self.transport == "udp" else self._zenoh)()
        except BaseException as exc:  # reported by the test
            self.error = exc

    # --- the payloads ------------------------------------------------------------------
    def _payloads(self, dst: str) -> list[tuple[str, bytes]]:
        src_of = {
            "broadcast": "fbs",
            "stop": "fbs",
            "report": "uav/0",
            "query": "uav/0",
            "intent": "uav/0",
            "sense": "uav/0",
            "reintent": "uav/0",
            "locate": "uav/0",
        }
        src_of.update(dict.fromkeys(("clearance", "verdict", "nearby", "reverdict", "position"), "sky"))
        want = self.families
        out = [("garbage", self.rng.randbytes(self.rng.randint(1, 1500))) for _ in range(5)]
        for family, body in forged_bodies(src_of, dst):
            text = json.dumps(body).encode()
            if want is None or family in want:
                out.append(("forged", text if body["v"] == 1 else text + self.rng.randbytes(32)))
        out.append(("oversized", b"{" + b" " * 20_000 + b"}"))
        return [(kind, data) for kind, data in out if want is None or kind == "forged" or kind in want]

    # --- UDP -------------------------------------------------------------------------------
    def _udp(self) -> None:
        sniff = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.ntohs(ETH_P_ALL))
        sniff.bind(("lo", 0))
        sniff.settimeout(0.05)
        out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        raw = socket.socket(socket.AF_INET, socket.SOCK_RAW, socket.IPPROTO_RAW)
        mine = out.getsockname()[1] if out.bind(("127.0.0.1", 0)) is None else 0
        bursts = 0
        try:
            while not self._halt.is_set() and bursts < self.bursts:
                self._sniff(sniff, mine)
                if len(self.agents) < 3:
                    continue
                bursts += 1
                for name, address in list(self.agents.items()):
                    for kind, data in self._payloads(name):
                        out.sendto(data, address)
                        self.sent[kind] += 1
                replays = self.captured[-20:] if self.families is None or "replay" in self.families else []
                for data, source, dest in replays:
                    out.sendto(data, dest)
                    self.sent["replay"] += 1
                    raw.sendto(_udp_packet(data, source, dest), (dest[0], 0))
                    self.sent["spoofed_replay"] += 1
                self.captured.clear()
                time.sleep(0.3)  # within the agents' socket buffers
        finally:
            self.done.set()
            sniff.close()
            out.close()
            raw.close()

    def _ports(self) -> set[int]:
        """UDP ports of the swarm's processes (read again now and then: agent processes come and go)."""
        now = time.monotonic()
        if now - getattr(self, "_ports_at", -1.0) > 0.2:
            self._port_set, self._ports_at = set(bound_udp_ports(self.pids())), now
        return self._port_set

    def _sniff(self, sniff: socket.socket, mine: int) -> None:
        deadline = time.monotonic() + 0.05
        while time.monotonic() < deadline:
            try:
                frame, where = sniff.recvfrom(65535)
            except TimeoutError:
                return
            if where[2] == socket.PACKET_OUTGOING:  # loopback shows each packet twice
                continue
            ip = frame[14:]
            if len(ip) < 28 or ip[0] >> 4 != 4 or ip[9] != socket.IPPROTO_UDP:
                continue
            header = (ip[0] & 0x0F) * 4
            sport, dport = struct.unpack("!HH", ip[header : header + 4])
            data = ip[header + 8 :]
            body = _body(data)
            if body is None or not isinstance(body.get("src"), str) or "type" not in body:
                continue
            if sport == mine or not {sport, dport} & self._ports():
                continue  # its own forgeries, or another program's datagrams
            source = (socket.inet_ntoa(ip[12:16]), sport)
            dest = (socket.inet_ntoa(ip[16:20]), dport)
            self.agents.setdefault(body["src"], source)
            self.captured.append((data, source, dest))

    # --- Zenoh ------------------------------------------------------------------------------
    def _zenoh(self) -> None:
        import zenoh

        endpoints: list[str] = []
        deadline = time.monotonic() + 20
        while not endpoints and time.monotonic() < deadline and not self._halt.is_set():
            endpoints = [f"tcp/127.0.0.1:{p}" for p in listening_ports(self.pids())]
            time.sleep(0.05)
        config = zenoh.Config()
        config.insert_json5("mode", '"peer"')
        config.insert_json5("scouting/multicast/enabled", "false")
        config.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
        config.insert_json5("connect/endpoints", json.dumps(endpoints))
        session = zenoh.open(config)
        lock = threading.Lock()

        def capture(sample: Any) -> None:
            data = bytes(sample.payload.to_bytes())
            with lock:
                self.agents.setdefault(str(sample.key_expr), str(sample.key_expr))
                self.captured.append((data, ("", 0), ("", 0)))

        sub = session.declare_subscriber("uavjrc/**", capture)
        pubs: dict[str, Any] = {}

        def put(expr: str, data: bytes) -> None:
            if expr not in pubs:
                pubs[expr] = session.declare_publisher(expr, congestion_control=zenoh.CongestionControl.BLOCK)
                time.sleep(0.2)  # let the route to the subscriber settle, or the first datagrams go nowhere
            pubs[expr].put(data)

        bursts = 0
        try:
            while not self._halt.is_set() and bursts < self.bursts:
                time.sleep(0.1)
                with lock:
                    agents, captured = dict(self.agents), self.captured[-20:]
                    if self.families is not None and "replay" not in self.families:
                        captured = []
                    self.captured.clear()
                if len(agents) < 3:
                    continue
                bursts += 1
                for expr in agents:
                    for kind, data in self._payloads(expr.split("/", 2)[2]):
                        put(expr, data)
                        self.sent[kind] += 1
                for data, _, _ in captured:
                    for expr in agents:
                        put(expr, data)
                        self.sent["replay"] += 1
        finally:
            self.done.set()
            sub.undeclare()
            session.close()


def listening_ports(pids: list[int]) -> list[int]:
    """TCP ports on which processes ``pids`` listen (from /proc: their socket inodes in /proc/net/tcp)."""
    inodes = _socket_inodes(pids)
    ports = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as fh:
            next(fh)
            for line in fh:
                cols = line.split()
                if cols[3] == "0A" and cols[9] in inodes:
                    ports.append(int(cols[1].rsplit(":", 1)[1], 16))
    return ports


def bound_udp_ports(pids: list[int]) -> list[int]:
    """UDP ports bound by processes ``pids``."""
    inodes = _socket_inodes(pids)
    ports = []
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        with open(table) as fh:
            next(fh)
            ports += [int(c[1].rsplit(":", 1)[1], 16) for c in (line.split() for line in fh) if c[9] in inodes]
    return ports


def listening_addresses(pids: list[int]) -> list[tuple[str, str]]:
    """(protocol, local address in hex) of every listening TCP and every bound UDP socket of ``pids``."""
    inodes = _socket_inodes(pids)
    out = []
    for table in ("tcp", "tcp6", "udp", "udp6"):
        with open(f"/proc/net/{table}") as fh:
            next(fh)
            for line in fh:
                cols = line.split()
                listening = cols[3] == "0A" if table.startswith("tcp") else True
                if listening and cols[9] in inodes:
                    out.append((table, cols[1].rsplit(":", 1)[0]))
    return out


def _socket_inodes(pids: list[int]) -> set[str]:
    inodes = set()
    for pid in pids:
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
        except OSError:
            continue
        for fd in fds:
            try:
                target = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            if target.startswith("socket:["):
                inodes.add(target[8:-1])
    return inodes


def _checksum(data: bytes) -> int:
    if len(data) % 2:
        data += b"\0"
    total = sum(struct.unpack(f"!{len(data) // 2}H", data))
    while total >> 16:
        total = (total & 0xFFFF) + (total >> 16)
    return ~total & 0xFFFF


def _udp_packet(data: bytes, source: tuple[str, int], dest: tuple[str, int]) -> bytes:
    """An IPv4/UDP packet from ``source`` (forged) to ``dest`` carrying ``data``."""
    src, dst = socket.inet_aton(source[0]), socket.inet_aton(dest[0])
    length = 8 + len(data)
    pseudo = src + dst + struct.pack("!BBH", 0, socket.IPPROTO_UDP, length)
    udp = struct.pack("!HHHH", source[1], dest[1], length, 0)
    udp = struct.pack("!HHHH", source[1], dest[1], length, _checksum(pseudo + udp + data)) + data
    ip = struct.pack("!BBHHHBBH4s4s", 0x45, 0, 20 + length, 0, 0, 64, socket.IPPROTO_UDP, 0, src, dst)
    return ip + udp
