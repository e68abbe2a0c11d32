"""An agent's link: faults of the radio, signing and checks, over a pluggable transport.

Layers, from the agent down:

* :class:`Endpoint` -- what an agent uses: ``send(dest, type, **fields)`` and
  ``await receive(timeout)``. It injects the radio's faults (loss, delay
  with jitter) on the FBS-UAV link *above* the transport, seals each message
  (:class:`~uavjrc.runtime.messages.Signer`) when it goes on the wire, and
  lets through only what :class:`~uavjrc.runtime.messages.Verifier` accepts.
  The sensing service stands for the UAVs' own collision-avoidance sensors
  and is reliable (see docs/runtime.md).
* :class:`Transport` -- moves opaque datagrams between agent names:
  ``send(dest, data)``, ``await receive(timeout)`` and ``close()``.
  :class:`UdpTransport` (loopback UDP, one socket per agent) is here; the
  Zenoh one is :mod:`uavjrc.runtime.zenoh_transport`. A transport is chosen
  by name through :func:`register_transport`.
"""

from __future__ import annotations

import asyncio
import socket
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from .messages import FBS, SKY, Bounds, Message, Signer, Verifier, uav_index, uav_name

LOOPBACK = "127.0.0.1"

__all__ = [
    "FBS",
    "SKY",
    "Endpoint",
    "LinkFaults",
    "LinkStats",
    "Transport",
    "UdpPlan",
    "UdpTransport",
    "bind_loopback",
    "register_transport",
    "uav_index",
    "uav_name",
]


class Transport(Protocol):
    """Moves datagrams between agents, by agent name. Knows nothing of messages or faults."""

    name: str

    async def open(self) -> None:
        """Start receiving (called in the agent's event loop)."""
        ...

    def send(self, dest: str, data: bytes) -> None:
        """Send one datagram to agent ``dest`` (best effort, never blocks)."""
        ...

    async def receive(self, timeout: float) -> tuple[bytes, Any] | None:
        """The next datagram and where it came from (``(data, origin)``), or ``None`` after ``timeout`` s."""
        ...

    def check_source(self, src: str, origin: Any) -> bool:
        """Whether a datagram from ``origin`` may come from agent ``src`` (True where origins are not known)."""
        ...

    def close(self) -> None: ...


_TRANSPORTS: dict[str, Any] = {}


def register_transport(name: str) -> Callable[[Any], Any]:
    """Decorator: register a factory of per-run transport plans under ``name`` (``--transport NAME``)."""

    def put(factory: Any) -> Any:
        _TRANSPORTS[name] = factory
        return factory

    return put


def transport_plan(name: str) -> Any:
    """The plan class of transport ``name``; importing the built-in ones on first use."""
    if name == "zenoh" and name not in _TRANSPORTS:
        from . import zenoh_transport  # noqa: F401  (registers itself)
    return _TRANSPORTS[name]


def bind_loopback() -> socket.socket:
    """A UDP socket bound to 127.0.0.1 on a free port, with room for a burst of reports."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    sock.bind((LOOPBACK, 0))
    sock.setblocking(False)
    return sock


class UdpTransport(asyncio.DatagramProtocol):
    """One agent's UDP socket on the loopback (bound by the launcher, so every agent has the address book).

    Parameters
    ----------
    name : str
        The agent's name.
    sock : socket.socket
        Its socket from :func:`bind_loopback` (duplicated: the launcher keeps its own).
    book : dict
        Agent name -> (host, port); also how a datagram's source is checked.
    """

    def __init__(self, name: str, sock: socket.socket, book: dict[str, tuple[str, int]]):
        self.name, self._sock, self._book = name, sock, book
        self._queue: asyncio.Queue[tuple[bytes, Any]] = asyncio.Queue()
        self._transport: asyncio.DatagramTransport | None = None

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        await loop.create_datagram_endpoint(lambda: self, sock=self._sock.dup())

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self._transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self._queue.put_nowait((data, addr))

    def error_received(self, exc: Exception) -> None:  # e.g. ICMP port unreachable: a dead peer
        pass

    def send(self, dest: str, data: bytes) -> None:
        if self._transport is not None and not self._transport.is_closing():
            self._transport.sendto(data, self._book[dest])

    async def receive(self, timeout: float) -> tuple[bytes, Any] | None:
        try:
            return await asyncio.wait_for(self._queue.get(), max(timeout, 0.0))
        except TimeoutError:
            return None

    def check_source(self, src: str, origin: Any) -> bool:
        return tuple(origin[:2]) == tuple(self._book.get(src, ()))

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None


@dataclass(frozen=True)
class LinkFaults:
    """Faults injected on the FBS-UAV radio link.

    Attributes
    ----------
    loss : float
        Probability that a message is dropped.
    delay_ms : float
        Mean one-way delay [ms].
    jitter_ms : float
        Each delay is uniform in [delay_ms - jitter_ms, delay_ms + jitter_ms] [ms].
    seed : int
        Seed of every agent's fault generator (each agent draws its own stream).
    """

    loss: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    seed: int = 0


@dataclass
class LinkStats:
    """What one agent's endpoint counted: messages sent, dropped by the loss model, received, rejected."""

    sent: int = 0
    lost: int = 0
    received: int = 0
    late: int = 0
    by_type: dict[str, int] = field(default_factory=dict)
    rejected: dict[str, int] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            "sent": self.sent,
            "lost": self.lost,
            "received": self.received,
            "late": self.late,
            "rejected": dict(self.rejected),
        }


class Endpoint:
    """An agent's link: ``send(dest, type, **fields)`` and ``await receive(timeout)``.

    Parameters
    ----------
    name : str
        This agent's name (``fbs``, ``sky`` or ``uav/<m>``).
    transport : Transport
        Carries the datagrams.
    faults : LinkFaults
    stream : int
        Index of this agent's fault generator stream (distinct per agent and incarnation).
    key : bytes or None
        The run's key (``None`` only for the benchmark of the tag's cost).
    bounds : Bounds
        Field ranges every received message must respect.
    inc : int
        This agent's incarnation.
    """

    def __init__(
        self,
        name: str,
        transport: Any,
        faults: LinkFaults,
        stream: int,
        key: bytes | None,
        bounds: Bounds,
        inc: int = 0,
    ):
        self.name = name
        self.transport = transport
        self._faults = faults
        self._rng = np.random.default_rng([faults.seed, stream])
        self.signer = Signer(key, name, inc)
        self.stats = LinkStats()
        self.verifier = Verifier(key, name, inc, bounds, rejected=self.stats.rejected)
        self.peer_inc: dict[str, int] = {}  # each peer's newest incarnation heard (authenticated)
        self._open = False

    async def open(self) -> Endpoint:
        await self.transport.open()
        self._open = True
        return self

    def send(self, dest: str, kind: str, **fields: object) -> None:
        """Send one message to agent ``dest``; on the radio link it may be dropped or delayed."""
        assert self._open, "open() the endpoint first"
        self.stats.sent += 1
        self.stats.by_type[kind] = self.stats.by_type.get(kind, 0) + 1
        if FBS not in (self.name, dest):
            self._put(dest, kind, fields)
            return
        f = self._faults
        if f.loss > 0 and self._rng.random() < f.loss:
            self.stats.lost += 1
            return
        delay_s = (f.delay_ms + f.jitter_ms * (2 * self._rng.random() - 1)) / 1e3 if f.delay_ms > 0 else 0.0
        if delay_s > 0:
            asyncio.get_running_loop().call_later(delay_s, self._put, dest, kind, fields)
        else:
            self._put(dest, kind, fields)

    def _put(self, dest: str, kind: str, fields: dict[str, Any]) -> None:
        # Sealed when it goes on the wire (after a simulated delay), so the counters a receiver sees
        # increase in wire order, and a delayed message is not mistaken for a replay.
        if self._open:
            self.transport.send(dest, self.signer.seal(dest, self.peer_inc.get(dest, 0), kind, fields))

    def longest_delay_s(self) -> float:
        """The longest delay a message sent now may take [s]."""
        return (self._faults.delay_ms + self._faults.jitter_ms) / 1e3

    def reject(self, reason: str) -> None:
        """Count a verified message the agent refuses for its content (e.g. a round out of the window)."""
        self.verifier.reject(reason)

    async def receive(self, timeout: float) -> Message | None:
        """The next verified message, or ``None`` after ``timeout`` seconds without one."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + max(timeout, 0.0)
        while True:
            got = await self.transport.receive(deadline - loop.time())
            if got is None:
                return None
            data, origin = got
            message = self._verified(data, origin)
            if message is not None:
                return message

    def _verified(self, data: bytes, origin: Any) -> Message | None:
        message = self.verifier.accept(data, lambda src: self.transport.check_source(src, origin))
        if message is None:
            return None
        self.stats.received += 1
        self.peer_inc[message.src] = max(self.peer_inc.get(message.src, 0), message.inc)
        return message

    def close(self) -> None:
        self._open = False
        self.transport.close()


@register_transport("udp")
class UdpPlan:
    """Loopback UDP for one run: one socket per agent, bound before any agent starts.

    Parameters
    ----------
    names : list of str
        Every agent of the run.
    net : NetworkOptions
        The run's options (UDP takes no endpoints: it is loopback only).
    """

    def __init__(self, names: list[str], net: Any, key: bytes | None = None):
        if net.listen or net.connect:
            from ..core.errors import InputError

            raise InputError("endpoints are for --transport zenoh; udp is loopback only", "--listen/--connect")
        self.socks = {name: bind_loopback() for name in names}
        self.book = {name: s.getsockname() for name, s in self.socks.items()}

    def transport(self, name: str) -> UdpTransport:
        """Agent ``name``'s transport (built in the process that runs the agent)."""
        return UdpTransport(name, self.socks[name], self.book)

    def describe(self) -> dict[str, Any]:
        return {"host": LOOPBACK}

    def close(self) -> None:
        for s in self.socks.values():
            s.close()
