"""Loopback UDP as the runtime's transport: one socket per agent, bound by the launcher before any agent starts."""

from __future__ import annotations

import asyncio
import socket
from typing import Any

from ..core.errors import InputError
from .transport import LOOPBACK, Mailbox

__all__ = ["UdpPlan", "UdpTransport", "bind_loopback"]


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
        self._mailbox = Mailbox()
        self._transport: asyncio.DatagramTransport | None = None

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        self._mailbox.bind(loop)
        await loop.create_datagram_endpoint(lambda: self, sock=self._sock.dup())

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self._transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self._mailbox.put((data, addr))

    def error_received(self, exc: Exception) -> None:  # e.g. ICMP port unreachable: a dead peer
        pass

    def send(self, dest: str, data: bytes) -> None:
        if self._transport is not None and not self._transport.is_closing():
            self._transport.sendto(data, self._book[dest])

    async def receive(self, timeout: float) -> tuple[bytes, Any] | None:
        return await self._mailbox.get(timeout)

    def check_source(self, src: str, origin: Any) -> bool:
        return tuple(origin[:2]) == tuple(self._book.get(src, ()))

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None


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
