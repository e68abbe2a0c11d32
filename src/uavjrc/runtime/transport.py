"""What carries an agent's datagrams: the :class:`Transport` protocol, and the :class:`Mailbox` transports share.

A transport moves opaque datagrams between agent names: ``send(dest, data)``,
``await receive(timeout)`` and ``close()``; it knows nothing of messages or
faults (those are :mod:`uavjrc.runtime.link`'s). Each implementation is one
module with a per-run plan class (:mod:`uavjrc.runtime.udp`,
:mod:`uavjrc.runtime.zenoh_transport`), named in
:data:`uavjrc.runtime.transports.TRANSPORTS`.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections import deque
from typing import Any, Protocol

LOOPBACK = "127.0.0.1"

__all__ = ["LOOPBACK", "Mailbox", "Plan", "Transport"]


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


class Plan(Protocol):
    """A transport for one run: built in the launcher, it makes each agent's :class:`Transport`.

    The class is built with ``(names, net, key)``: every agent's name, the run's
    ``NetworkOptions`` and its key; with ``--processes`` it is sent to the agent processes.
    """

    def transport(self, name: str) -> Transport:
        """Agent ``name``'s transport (built in the process that runs the agent)."""
        ...

    def describe(self) -> dict[str, Any]:
        """What ``network`` reports of it (host, endpoints)."""
        ...

    def close(self) -> None: ...


class Mailbox:
    """Datagrams waiting for an agent, filled by its transport and read by ``await get(timeout)``.

    A burst of datagrams is read without a task or timer per datagram, and a
    transport that receives on other threads (Zenoh's) wakes the agent's
    event loop once per batch, not once per datagram: that is what a flood of
    hostile datagrams would otherwise cost the agents.
    """

    def __init__(self) -> None:
        self._items: deque[tuple[bytes, Any]] = deque()
        self._waiter: asyncio.Future[None] | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._wake_due = False

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        """The event loop of the agent that reads this mailbox."""
        self._loop = loop

    def put(self, item: tuple[bytes, Any]) -> None:
        """Add a datagram (on the agent's event loop)."""
        self._items.append(item)
        self._wake()

    def put_threadsafe(self, *items: tuple[bytes, Any]) -> None:
        """Add datagrams from another thread."""
        self._items.extend(items)
        if not self._wake_due and self._loop is not None:
            self._wake_due = True
            with contextlib.suppress(RuntimeError):  # the agent's loop is closed: nobody listens any more
                self._loop.call_soon_threadsafe(self._wake)

    def _wake(self) -> None:
        self._wake_due = False  # first: a datagram added from now on schedules another wake-up
        if self._waiter is not None and not self._waiter.done():
            self._waiter.set_result(None)

    async def get(self, timeout: float) -> tuple[bytes, Any] | None:
        """The oldest datagram, or ``None`` if none came within ``timeout`` s."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + max(timeout, 0.0)
        while not self._items:  # a wake-up may be stale: its datagram was read already
            left = deadline - loop.time()
            if left <= 0:
                return None
            self._waiter = waiter = loop.create_future()
            timer = loop.call_later(left, _settle, waiter)
            try:
                await waiter
            finally:
                timer.cancel()
                self._waiter = None
        return self._items.popleft()


def _settle(waiter: asyncio.Future[None]) -> None:
    if not waiter.done():
        waiter.set_result(None)
