"""Eclipse Zenoh as the runtime's transport: peer to peer, loopback endpoints unless told otherwise.

A datagram to agent ``d`` is published on ``uavjrc/<run>/<d>``; a process's
session subscribes to the keys of its agents (``uavjrc/<run>/**`` when it
runs them all, ``uavjrc/<run>/<d>`` for one agent's process). ``<run>`` is
derived from the run's key (its HMAC over a fixed label), so that launchers
on two machines that share the key meet on the same expressions, and two
runs on one Zenoh network do not hear each other.

Sessions are in peer mode with multicast scouting off. One session serves
every agent of a process: in one process, that session listens on
``tcp/127.0.0.1`` (a free port); with ``--processes`` each agent process has
its own session listening on a port of 127.0.0.1 that the launcher chose,
connected to the FBS's session, and Zenoh's gossip connects the peers to
each other. ``listen`` and ``connect`` endpoints (e.g. ``tcp/0.0.0.0:7447``,
``tcp/10.0.0.2:7447``) let agents on other machines join (docs/runtime.md).
Zenoh gives no source address: a datagram's sender is known from its tag.
"""

from __future__ import annotations

import asyncio
import hashlib
import hmac
import json
import os
import secrets
import socket
import threading
from typing import Any

import zenoh

from .messages import FBS
from .transport import LOOPBACK, Mailbox


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((LOOPBACK, 0))
        return int(s.getsockname()[1])


def run_prefix(key: bytes | None) -> str:
    """The key-expression prefix of a run: ``uavjrc/<16 hex digits from the run's key>``."""
    label = hmac.digest(key or b"unsigned", b"uavjrc zenoh run", hashlib.sha256)
    return f"uavjrc/{label[:8].hex()}"


def session_config(listen: list[str], connect: list[str]) -> zenoh.Config:
    """A peer-mode configuration with multicast scouting off and the given endpoints."""
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps(listen))
    config.insert_json5("connect/endpoints", json.dumps(connect))
    return config


#: Datagrams a process's subscription holds before the oldest is dropped (a flood costs memory no further)
RING = 1 << 15
#: Most datagrams handed over at once
BATCH = 1024


def _pump(sub: Any, boxes: dict[str, Mailbox], cut: int, end: bytes) -> None:
    """Move a session's samples into its agents' mailboxes, a batch at a time, until the datagram ``end``."""
    while True:
        batch = [sub.recv()]  # the interpreter is free while this waits
        while len(batch) < BATCH and (more := sub.try_recv()) is not None:
            batch.append(more)
        got: dict[str, list[tuple[bytes, Any]]] = {}
        stop = False
        for sample in batch:
            data = bytes(sample.payload.to_bytes())
            stop = stop or data == end
            got.setdefault(str(sample.key_expr)[cut:], []).append((data, None))
        for name, items in got.items():
            box = boxes.get(name)
            if box is not None:  # (none: an agent of another process, or one that has ended)
                box.put_threadsafe(*(item for item in items if item[0] != end))
        if stop:
            return


class ZenohTransport:
    """One agent's publishers on its process's Zenoh session, and its mailbox there."""

    def __init__(self, name: str, plan: ZenohPlan):
        self.name, self._plan = name, plan
        self._session: Any = None
        self._pubs: dict[str, Any] = {}
        self._mailbox = Mailbox()

    async def open(self) -> None:
        self._mailbox.bind(asyncio.get_running_loop())
        self._session = self._plan.attach(self.name, self._mailbox)

    def send(self, dest: str, data: bytes) -> None:
        if self._session is None:
            return
        pub = self._pubs.get(dest)
        if pub is None:
            pub = self._session.declare_publisher(
                self._plan.expression(dest), congestion_control=zenoh.CongestionControl.BLOCK, express=True
            )
            self._pubs[dest] = pub
        pub.put(data)

    async def receive(self, timeout: float) -> tuple[bytes, Any] | None:
        return await self._mailbox.get(timeout)

    def check_source(self, src: str, origin: Any) -> bool:
        return True  # Zenoh names no source address; the tag names the sender

    def close(self) -> None:
        if self._session is None:
            return
        for pub in self._pubs.values():
            pub.undeclare()
        self._pubs, self._session = {}, None
        self._plan.detach(self.name)


class ZenohPlan:
    """Zenoh for one run: the endpoints of every process's session, and the sessions of this process.

    Parameters
    ----------
    names : list of str
        Every agent of the run.
    net : NetworkOptions
        ``listen`` / ``connect`` endpoints for agents on other machines, and
        ``processes`` (one session per agent process).
    key : bytes or None
        The run's key, from which the key-expression prefix is derived.
    """

    def __init__(self, names: list[str], net: Any, key: bytes | None = None):
        self.processes = net.processes
        self.listen, self.connect = list(net.listen), list(net.connect)
        self.prefix = run_prefix(key)
        # with processes, the FBS's session listens on a loopback port chosen here, every other agent's on
        # a free loopback port, and connects to the FBS's; gossip connects the others to each other
        self.fbs_port = _free_port() if self.processes else 0
        self._lock = threading.Lock()
        self._session: Any = None
        self._pid = 0

    def __getstate__(self) -> dict[str, Any]:  # sent to agent processes: the endpoints, not this process's session
        state = dict(self.__dict__)
        state.update(_lock=None, _session=None, _pid=0)
        for name in ("_boxes", "_end", "_sub", "_pump"):
            state.pop(name, None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()

    def expression(self, name: str) -> str:
        return f"{self.prefix}/{name}"

    def _endpoints(self, name: str) -> tuple[list[str], list[str]]:
        if not self.processes:
            return self.listen or [f"tcp/{LOOPBACK}:0"], self.connect
        hub = f"tcp/{LOOPBACK}:{self.fbs_port}"
        if name == FBS:
            return [hub, *self.listen], self.connect
        return [f"tcp/{LOOPBACK}:0"], [hub, *self.connect]

    def transport(self, name: str) -> ZenohTransport:
        """Agent ``name``'s transport (its session opens in the process that runs the agent)."""
        return ZenohTransport(name, self)

    def attach(self, name: str, mailbox: Mailbox) -> Any:
        """This process's session for agent ``name``, opened on first use (a forked child opens its own).

        A session has one subscription and one thread that hands its samples to the agents' mailboxes:
        in one process, to every agent's key; with processes, to its one agent's. Samples wait in a
        ring of Zenoh's meanwhile: no Python runs on Zenoh's threads, so a burst of datagrams, hostile or
        not, costs the agents' interpreter one hand-over per batch, not one per datagram.
        """
        with self._lock:
            if self._session is None or self._pid != os.getpid():
                listen, connect = self._endpoints(name)
                self._session, self._pid = zenoh.open(session_config(listen, connect)), os.getpid()
                self._boxes: dict[str, Mailbox] = {}
                self._end = secrets.token_bytes(16)  # where the thread stops: a datagram no other process knows
                keys = self.expression(name) if self.processes else self.expression("**")
                self._sub = self._session.declare_subscriber(keys, zenoh.handlers.RingChannel(RING))
                cut = len(self.prefix) + 1
                self._pump = threading.Thread(target=_pump, args=(self._sub, self._boxes, cut, self._end), daemon=True)
                self._pump.start()
            self._boxes[name] = mailbox
            return self._session

    def detach(self, name: str) -> None:
        """Agent ``name`` of this process is done; the last one closes the session."""
        with self._lock:
            self._boxes.pop(name, None)
            if not self._boxes:
                self._shut(name)

    def _shut(self, name: str) -> None:
        if self._session is None or self._pid != os.getpid():
            return
        # the thread must leave the subscription's channel before it is undeclared
        self._session.put(self.expression(name), self._end, allowed_destination=zenoh.Locality.SESSION_LOCAL)
        self._pump.join(5)
        self._sub.undeclare()
        self._session.close()
        self._session = None

    def describe(self) -> dict[str, Any]:
        return {"host": LOOPBACK, "listen": self.listen, "connect": self.connect, "key_expr": self.prefix + "/*"}

    def close(self) -> None:
        with self._lock:
            self._shut(FBS)
            self._session = None
