"""An agent's link: the radio's faults, signing and checks, above a transport.

:class:`Endpoint` is what an agent uses: ``send(dest, type, **fields)`` and
``await receive(timeout)``. It injects the radio's faults (loss, delay with
jitter) on the FBS-UAV link *above* the transport, seals each message
(:class:`~uavjrc.runtime.messages.Signer`) when it goes on the wire, and lets
through only what :class:`~uavjrc.runtime.messages.Verifier` accepts. The
sensing service stands for the UAVs' own collision-avoidance sensors and is
reliable (see docs/runtime.md).
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .messages import FBS, Bounds, Message, Signer, Verifier

__all__ = ["Endpoint", "LinkFaults", "LinkStats"]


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
