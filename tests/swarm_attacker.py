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
import multiprocessing
import os
import random
import re
import socket
import struct
import time
import traceback
from collections import deque
from typing import Any

import psutil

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


#: what each kind of datagram the attacker sends must be rejected as (``network.rejected``'s reasons)
REASON = {
    "garbage": "tag",
    "forged": "tag",
    "oversized": "oversized",
    "replay": "replay",  # to its own receiver (UDP: with the sender's source address forged)
    "foreign_replay": "source",  # UDP: to its own receiver, from the attacker's socket
    "misdirected_replay": "receiver",  # Zenoh: to every other agent
}
FIRST_ROUND = 2  # by then every agent has spoken (round 1's broadcasts, reports and sensing)
SETTLE_ROUNDS = 10  # rounds the swarm must fly after the last datagram for the count to be complete
#: Zenoh: what the attacker listens to (what the FBS and the sensing service receive): enough to learn every
#: agent (the senders), the rounds (of the reports) and datagrams to replay; all of it (``**``) if not ``narrow``
EAVESDROP = ("fbs", "sky")
CAPTURE_RING = 512  # Zenoh: the newest datagrams kept between two reads (5 ms apart)
ROUND = re.compile(rb'^\{"v":2,"type":"(?:broadcast|report)",.*?"round":(\d+)')


def expected_rejections(sent: dict[str, int]) -> dict[str, int]:
    """``network.rejected`` that the datagrams ``sent`` (by kind) must give: each one, by its reason."""
    out: dict[str, int] = {}
    for kind, k in sent.items():
        if k:
            out[REASON[kind]] = out.get(REASON[kind], 0) + k
    return out


class Attacker:
    """A local attacker of a running swarm: its own process, which knows nothing but what it sniffs.

    ``start()`` spawns it and returns once it is ready to sniff; it then finds
    the swarm among the processes below this one, waits until every agent
    has spoken (round :data:`FIRST_ROUND`, and no new agent for two rounds;
    Zenoh: until its publisher to every agent matches that agent's
    subscriber), and sends ``bursts``
    bursts, one every ``gap`` rounds of the swarm (it reads the rounds of the
    broadcasts it captures). After the last one it watches the swarm fly
    :data:`SETTLE_ROUNDS` more rounds, so that every datagram it sent has
    been read before the agents stop. ``stop()`` ends it and fills
    :attr:`sent` (datagrams by kind), :attr:`bursts` (the rounds each burst
    began and ended in), :attr:`settled` (the round it saw after settling, or
    ``None``) and :attr:`error`.

    Parameters
    ----------
    transport : str
        ``udp`` or ``zenoh``.
    bursts, gap : int
        How many bursts, and the swarm rounds from one to the next.
    seed : int
        Seed of the garbage.
    families : set of str, optional
        Only these: ``garbage``, ``oversized``, ``replay`` and the forged families ``stop``,
        ``report``, ``broadcast``, ``intent_locate``, ``replies``, ``ranges``, ``bigint``
        (default: all).
    """

    def __init__(self, transport: str, bursts: int = 3, gap: int = 4, seed: int = 0, families: set[str] | None = None):
        self.transport, self.options = transport, (bursts, gap, seed, families)
        self.sent: dict[str, int] = {}
        self.bursts: list[tuple[int, int]] = []
        self.settled: int | None = None
        self.agents: list[str] = []
        self.error: str | None = None
        self._proc: Any = None
        self._conn: Any = None

    def start(self) -> Attacker:
        ctx = multiprocessing.get_context("spawn")  # a clean interpreter: no state (or Zenoh runtime) of this one
        self._conn, child = ctx.Pipe()
        args = (child, self.transport, os.getpid(), *self.options)
        self._proc = ctx.Process(target=_serve, args=args, name="attacker", daemon=True)
        self._proc.start()
        child.close()
        try:
            ready = self._conn.poll(60) and self._conn.recv() == "ready"
        except (OSError, EOFError):
            ready = False
        if not ready:
            self.stop()
            raise RuntimeError(f"the attacker did not start: {self.error}")
        return self

    def stop(self) -> Attacker:
        """Ask the attacker to end, and take its report."""
        try:
            self._conn.send("stop")
            report = self._conn.recv() if self._conn.poll(60) else {"error": "no report within 60 s"}
        except (OSError, EOFError) as exc:
            report = {"error": f"the attacker died: {exc!r}"}
        self._proc.join(10)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join()
        self._conn.close()
        self.sent, self.error = report.get("sent", {}), report.get("error")
        self.bursts, self.settled = report.get("bursts", []), report.get("settled")
        self.agents = report.get("agents", [])
        return self

    def __enter__(self) -> Attacker:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _serve(conn: Any, transport: str, swarm: int, bursts: int, gap: int, seed: int, families: Any) -> None:
    """The attacker process: attack, then wait for ``stop`` and send the report."""
    attack: _Attack | None = None
    try:
        attack = (_UdpAttack if transport == "udp" else _ZenohAttack)(swarm, bursts, gap, seed, families)
        conn.send("ready")
        attack.run(conn.poll)
        conn.recv()
        report: dict[str, Any] = attack.report()
    except BaseException:
        report = {**(attack.report() if attack else {}), "error": traceback.format_exc()}
        conn.poll(60)
    finally:
        if attack is not None:
            attack.close()
    conn.send(report)


class _Attack:
    """What every attack does: watch the swarm's rounds, send bursts on schedule, account for each datagram."""

    def __init__(self, swarm: int, bursts: int, gap: int, seed: int, families: set[str] | None):
        self.swarm, self.n_bursts, self.gap, self.families = swarm, bursts, gap, families
        self.rng = random.Random(seed)
        self.round = -1  # the newest round of a broadcast or report seen
        self.agents: dict[str, Any] = {}  # agent name -> where to send to it
        self.captured: deque[tuple[bytes, Any, Any]] = deque(maxlen=20)  # (data, source, receiver) last seen
        self.sent = dict.fromkeys(REASON, 0)
        self.bursts: list[tuple[int, int]] = []
        self.settled: int | None = None
        self._pids_at, self._pids = -1.0, [swarm]

    def pids(self) -> list[int]:
        """The swarm's processes: the test's process and every one below it but this one (read now and then)."""
        now = time.monotonic()
        if now - self._pids_at > 0.2:
            mine = os.getpid()
            try:
                below = psutil.Process(self.swarm).children(recursive=True)
            except psutil.Error:
                below = []
            self._pids, self._pids_at = [self.swarm, *(p.pid for p in below if p.pid != mine)], now
        return self._pids

    def seen(self, data: bytes) -> None:
        """Note the round of a broadcast or a report."""
        m = ROUND.match(data)
        if m is not None and len(m.group(1)) < 9:
            self.round = max(self.round, int(m.group(1)))

    def run(self, halted: Any) -> None:
        next_round, known, grown = FIRST_ROUND, 0, 0
        while not halted():
            self.observe()
            if len(self.agents) > known:  # it attacks once no new agent has spoken for two rounds
                known, grown = len(self.agents), self.round
            if len(self.bursts) < self.n_bursts:
                if self.round >= max(next_round, grown + 2) and self.ready():
                    began = self.round
                    self.burst()
                    self.catch_up()
                    self.bursts.append((began, self.round))
                    next_round = self.round + self.gap
            elif self.round >= self.bursts[-1][1] + SETTLE_ROUNDS:
                self.settled = self.round
                return

    def payloads(self, dst: str) -> list[tuple[str, bytes]]:
        """The garbage, forged and oversized datagrams of one burst to agent ``dst``."""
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

    def replays(self) -> list[tuple[bytes, Any, Any]]:
        out = list(self.captured) if self.families is None or "replay" in self.families else []
        self.captured.clear()
        return out

    def report(self) -> dict[str, Any]:
        return {"sent": self.sent, "bursts": self.bursts, "settled": self.settled, "agents": sorted(self.agents)}

    def observe(self) -> None:
        """Capture the swarm's datagrams for a moment."""

    def catch_up(self) -> None:
        """Read what the swarm sent while a burst went out (so :attr:`round` is the swarm's round now)."""

    def ready(self) -> bool:
        return True

    def burst(self) -> None:
        """Send one burst to every agent seen."""

    def close(self) -> None: ...


class _UdpAttack(_Attack):
    """Sniffs the loopback (an ``AF_PACKET`` socket: root), sends from its own socket and through a raw one."""

    def __init__(self, *args: Any):
        super().__init__(*args)
        self.sniff = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.ntohs(ETH_P_ALL))
        self.sniff.bind(("lo", 0))
        self.sniff.settimeout(0.01)
        self.out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.out.bind(("127.0.0.1", 0))
        self.mine = self.out.getsockname()[1]
        self.raw = socket.socket(socket.AF_INET, socket.SOCK_RAW, socket.IPPROTO_RAW)
        self._ports_at, self._ports = -1.0, set()

    def ports(self) -> set[int]:
        """UDP ports of the swarm's processes."""
        now = time.monotonic()
        if now - self._ports_at > 0.2:
            self._ports, self._ports_at = set(bound_udp_ports(self.pids())), now
        return self._ports

    def observe(self, for_s: float = 0.01, drain: bool = False) -> None:
        deadline = time.monotonic() + for_s
        while time.monotonic() < deadline:
            try:
                frame, where = self.sniff.recvfrom(65535, socket.MSG_DONTWAIT if drain else 0)
            except (TimeoutError, BlockingIOError):
                return
            if where[2] == socket.PACKET_OUTGOING:  # loopback shows each packet twice
                continue
            ip = frame[14:]
            if len(ip) < 28 or ip[0] >> 4 != 4 or ip[9] != socket.IPPROTO_UDP:
                continue
            header = (ip[0] & 0x0F) * 4
            sport, dport = struct.unpack("!HH", ip[header : header + 4])
            data = ip[header + 8 :]
            if sport == self.mine or not {sport, dport} & self.ports():
                continue  # its own forgeries, or another program's datagrams
            body = _body(data)
            if body is None or not isinstance(body.get("src"), str) or "type" not in body:
                continue
            self.seen(data)
            source = (socket.inet_ntoa(ip[12:16]), sport)
            self.agents.setdefault(body["src"], source)
            self.captured.append((data, source, (socket.inet_ntoa(ip[16:20]), dport)))

    def catch_up(self) -> None:
        # the sniffer's backlog, briefly: a round read late only makes the schedule later (safe), while a long
        # drain on a busy wire would spend the whole run (88 rounds of ~14 ms) in three bursts
        self.observe(0.05, drain=True)

    def burst(self) -> None:
        replays = self.replays()
        for name, address in list(self.agents.items()):
            for kind, data in self.payloads(name):
                self.out.sendto(data, address)
                self.sent[kind] += 1
        for data, source, dest in replays:
            self.out.sendto(data, dest)
            self.sent["foreign_replay"] += 1
            self.raw.sendto(_udp_packet(data, source, dest), (dest[0], 0))
            self.sent["replay"] += 1

    def close(self) -> None:
        for s in (self.sniff, self.out, self.raw):
            s.close()


class _ZenohAttack(_Attack):
    """Joins the mesh at every loopback port the swarm listens on and subscribes to ``uavjrc/**``."""

    def __init__(self, *args: Any):
        super().__init__(*args)
        import zenoh

        self.zenoh = zenoh
        self.narrow = True
        self.session: Any = None
        self.pubs: dict[str, Any] = {}

    def join(self) -> None:
        zenoh = self.zenoh
        ports = listening_ports(self.pids())
        if not ports:
            time.sleep(0.01)
            return
        config = zenoh.Config()
        config.insert_json5("mode", '"peer"')
        config.insert_json5("scouting/multicast/enabled", "false")
        config.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
        config.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{p}" for p in ports]))
        self.session = zenoh.open(config)
        # captured into a ring of Zenoh's and read in this thread (no Python callback per datagram); remote
        # only: its own forgeries are not captured, and a publisher matches only the swarm's subscribers
        self.subs = [
            self.session.declare_subscriber(
                f"uavjrc/*/{name}", zenoh.handlers.RingChannel(CAPTURE_RING), allowed_origin=zenoh.Locality.REMOTE
            )
            for name in (EAVESDROP if self.narrow else ("**",))
        ]

    def observe(self) -> None:
        if self.session is None:
            self.join()
            return
        time.sleep(0.005)
        for sub in self.subs:
            for _ in range(CAPTURE_RING):
                sample = sub.try_recv()
                if sample is None:
                    break
                data, expr = bytes(sample.payload.to_bytes()), str(sample.key_expr)
                self.seen(data)
                prefix, name = expr.split("/", 2)[:2], expr.split("/", 2)[2]
                self.agents.setdefault(name, expr)
                body = _body(data)  # the sender is an agent too
                if body is not None and isinstance(body.get("src"), str) and "/" not in body["src"][4:]:
                    self.agents.setdefault(body["src"], "/".join([*prefix, body["src"]]))
                self.captured.append((data, None, expr))

    def catch_up(self) -> None:
        self.observe()

    def ready(self) -> bool:
        """Whether a publisher to every agent seen matches that agent's subscriber (declared here, once)."""
        zenoh = self.zenoh
        for expr in list(self.agents.values()):
            if expr not in self.pubs:
                self.pubs[expr] = self.session.declare_publisher(
                    expr, congestion_control=zenoh.CongestionControl.BLOCK, allowed_destination=zenoh.Locality.REMOTE
                )
        return all(pub.matching_status.matching for pub in self.pubs.values())

    def burst(self) -> None:
        replays = self.replays()
        for name, expr in list(self.agents.items()):
            for kind, data in self.payloads(name):
                self.pubs[expr].put(data)
                self.sent[kind] += 1
        for data, _, receiver in replays:
            for expr, pub in self.pubs.items():
                pub.put(data)
                self.sent["replay" if expr == receiver else "misdirected_replay"] += 1

    def close(self) -> None:
        if self.session is not None:
            self.session.close()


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
