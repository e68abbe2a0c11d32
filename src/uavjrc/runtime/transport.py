"""One agent's UDP endpoint on the loopback, with the injected faults of the radio link.

The launcher binds every agent's socket to ``127.0.0.1`` (port chosen by the
kernel) before any agent starts, so each agent is handed the whole address
book. Faults (loss, delay with jitter) apply to the radio link between the
FBS and the UAVs only; the sensing service stands for the UAVs' own
collision-avoidance sensors and is reliable (see docs/runtime.md).
"""

from __future__ import annotations

import asyncio
import socket
from dataclasses import dataclass, field

import numpy as np

from .messages import MAX_DATAGRAM, Message, decode, encode

LOOPBACK = "127.0.0.1"
FBS, SKY = "fbs", "sky"


def uav_name(uav: int) -> str:
    """Agent name of UAV ``uav`` (its index in the scenario)."""
    return f"uav/{uav}"


def uav_index(name: str) -> int | None:
    """Index of a UAV agent name, ``None`` for another agent."""
    prefix, _, number = name.partition("/")
    return int(number) if prefix == "uav" and number.isdigit() else None


def bind_loopback() -> socket.socket:
    """A UDP socket bound to 127.0.0.1 on a free port, with room for a burst of reports."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    sock.bind((LOOPBACK, 0))
    sock.setblocking(False)
    return sock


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
    """What one agent's endpoint counted: messages sent, dropped by the loss model, received, invalid."""

    sent: int = 0
    lost: int = 0
    received: int = 0
    invalid: int = 0
    late: int = 0
    by_type: dict[str, int] = field(default_factory=dict)

    def as_dict(self) -> dict[str, int]:
        return {
            "sent": self.sent,
            "lost": self.lost,
            "received": self.received,
            "invalid": self.invalid,
            "late": self.late,
        }


class Endpoint(asyncio.DatagramProtocol):
    """An agent's socket: ``send(dest, type, **fields)`` and ``await receive(timeout)``.

    Parameters
    ----------
    name : str
        This agent's name (``fbs``, ``sky`` or ``uav/<m>``).
    sock : socket.socket
        A socket bound by :func:`bind_loopback` (duplicated, so the launcher keeps its own).
    book : dict
        Agent name -> (host, port).
    faults : LinkFaults
    stream : int
        Index of this agent's fault generator stream (distinct per agent and incarnation).
    """

    def __init__(
        self, name: str, sock: socket.socket, book: dict[str, tuple[str, int]], faults: LinkFaults, stream: int
    ):
        self.name = name
        self._sock = sock
        self._book = book
        self._faults = faults
        self._rng = np.random.default_rng([faults.seed, stream])
        self._queue: asyncio.Queue[Message] = asyncio.Queue()
        self._transport: asyncio.DatagramTransport | None = None
        self._seq = 0
        self.stats = LinkStats()

    async def open(self) -> Endpoint:
        loop = asyncio.get_running_loop()
        await loop.create_datagram_endpoint(lambda: self, sock=self._sock.dup())
        return self

    # asyncio.DatagramProtocol
    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self._transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        message = decode(data) if len(data) <= MAX_DATAGRAM else None
        if message is None:
            self.stats.invalid += 1
            return
        self.stats.received += 1
        self._queue.put_nowait(message)

    def error_received(self, exc: Exception) -> None:  # e.g. ICMP port unreachable: a dead peer
        pass

    def send(self, dest: str, kind: str, **fields: object) -> None:
        """Send one message to agent ``dest``; on the radio link it may be dropped or delayed."""
        assert self._transport is not None, "open() the endpoint first"
        data = encode(kind, self.name, self._seq, **fields)
        self._seq += 1
        self.stats.sent += 1
        self.stats.by_type[kind] = self.stats.by_type.get(kind, 0) + 1
        address = self._book[dest]
        if FBS not in (self.name, dest):
            self._transport.sendto(data, address)
            return
        f = self._faults
        if f.loss > 0 and self._rng.random() < f.loss:
            self.stats.lost += 1
            return
        delay_s = (f.delay_ms + f.jitter_ms * (2 * self._rng.random() - 1)) / 1e3 if f.delay_ms > 0 else 0.0
        if delay_s > 0:
            asyncio.get_running_loop().call_later(delay_s, self._send_later, data, address)
        else:
            self._transport.sendto(data, address)

    def longest_delay_s(self) -> float:
        """The longest delay a message sent now may take [s]."""
        return (self._faults.delay_ms + self._faults.jitter_ms) / 1e3

    def _send_later(self, data: bytes, address: tuple[str, int]) -> None:
        if self._transport is not None and not self._transport.is_closing():
            self._transport.sendto(data, address)

    async def receive(self, timeout: float) -> Message | None:
        """The next message, or ``None`` after ``timeout`` seconds without one."""
        try:
            return await asyncio.wait_for(self._queue.get(), max(timeout, 0.0))
        except TimeoutError:
            return None

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None
