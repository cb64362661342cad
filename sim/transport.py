"""Byte transports with the connection strings ArduPilot SITL users know.

* ``tcp:HOST:PORT``   listen; every accepted client is its own link (own parser, rates).
* ``udpin:HOST:PORT`` listen for datagrams; replies go to whoever sent last (``udp:`` too).
* ``udpout:HOST:PORT`` send to a fixed address (a GCS listening there); replies are read
  but never change where we send.
* :class:`InProcessPeer` an in-process pair for fast tests that still carries encoded frames.

Port 0 picks a free port; :meth:`Endpoint.open` returns the bound connection string. The
emulator sees only :class:`Link` objects: ``write(bytes)`` out, and a callback for bytes in.
"""
from __future__ import annotations

import asyncio
import errno
from dataclasses import dataclass
from typing import Callable

from epsplus_agent.errors import UserError

_MAX_BACKLOG = 1 << 20  # bytes queued for a slow TCP client before frames are dropped


class Link:
    """One peer: the emulator writes frames to it and is told of bytes that arrive."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.closed = False
        self.on_data: Callable[["Link", bytes], None] = lambda link, data: None
        self.on_close: Callable[["Link"], None] = lambda link: None

    def write(self, data: bytes) -> None:  # pragma: no cover - overridden
        raise NotImplementedError

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.on_close(self)

    def __repr__(self) -> str:
        return f"<Link {self.name}>"


@dataclass(frozen=True)
class Address:
    kind: str  # tcp | udpin | udpout
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"


def parse_address(conn: str) -> Address:
    """``tcp:127.0.0.1:5760`` -> Address; ``udp:`` means ``udpin:``; a bare host means loopback."""
    parts = conn.split(":")
    if len(parts) == 2:
        parts = [parts[0], "127.0.0.1", parts[1]]
    if len(parts) != 3 or parts[0] not in ("tcp", "tcpin", "udp", "udpin", "udpout"):
        raise UserError(f"bad connection string {conn!r}: expected tcp:HOST:PORT, udpin:HOST:PORT "
                        "or udpout:HOST:PORT")
    kind = {"tcpin": "tcp", "udp": "udpin"}.get(parts[0], parts[0])
    try:
        port = int(parts[2])
    except ValueError:
        raise UserError(f"bad port in connection string {conn!r}") from None
    if not 0 <= port <= 65535 or (kind == "udpout" and port == 0):
        raise UserError(f"bad port {port} in connection string {conn!r}")
    return Address(kind, parts[1] or "127.0.0.1", port)


class Endpoint:
    """A listening or sending socket that produces links."""

    def __init__(self, addr: Address, on_link: Callable[[Link], None]) -> None:
        self.addr = addr
        self.on_link = on_link
        self.bound: str = str(addr)

    async def open(self) -> str:  # pragma: no cover - overridden
        raise NotImplementedError

    async def close(self) -> None:  # pragma: no cover - overridden
        raise NotImplementedError


def _bind_error(addr: Address, exc: OSError) -> UserError:
    if exc.errno == errno.EADDRINUSE:
        return UserError(f"cannot listen on {addr}: port {addr.port} is already in use")
    return UserError(f"cannot open {addr}: {exc.strerror or exc}")


class _TcpLink(Link):
    def __init__(self, name: str, transport: asyncio.Transport) -> None:
        super().__init__(name)
        self.transport = transport

    def write(self, data: bytes) -> None:
        if self.closed or self.transport.is_closing():
            return
        if self.transport.get_write_buffer_size() > _MAX_BACKLOG:
            return  # a client that does not read loses frames, as on a saturated radio
        self.transport.write(data)

    def close(self) -> None:
        self.transport.close()
        super().close()


class _TcpProtocol(asyncio.Protocol):
    def __init__(self, endpoint: "TcpServer") -> None:
        self.endpoint = endpoint
        self.link: _TcpLink | None = None

    def connection_made(self, transport) -> None:  # type: ignore[override]
        peer = transport.get_extra_info("peername")
        self.link = _TcpLink(f"tcp {peer[0]}:{peer[1]}", transport)
        self.endpoint.links.add(self.link)
        self.endpoint.on_link(self.link)

    def data_received(self, data: bytes) -> None:
        assert self.link is not None
        self.link.on_data(self.link, data)

    def connection_lost(self, exc) -> None:
        if self.link is not None:
            self.endpoint.links.discard(self.link)
            Link.close(self.link)


class TcpServer(Endpoint):
    def __init__(self, addr: Address, on_link: Callable[[Link], None]) -> None:
        super().__init__(addr, on_link)
        self.server: asyncio.base_events.Server | None = None
        self.links: set[_TcpLink] = set()

    async def open(self) -> str:
        loop = asyncio.get_running_loop()
        try:
            self.server = await loop.create_server(
                lambda: _TcpProtocol(self), self.addr.host, self.addr.port, reuse_address=True)
        except OSError as exc:
            raise _bind_error(self.addr, exc) from None
        host, port = self.server.sockets[0].getsockname()[:2]
        self.bound = f"tcp:{host}:{port}"
        return self.bound

    async def close(self) -> None:
        for link in list(self.links):
            link.close()
        if self.server is not None:
            self.server.close()
            await self.server.wait_closed()


class _UdpLink(Link):
    def __init__(self, name: str, remote: tuple[str, int] | None) -> None:
        super().__init__(name)
        self.transport: asyncio.DatagramTransport | None = None
        self.remote = remote

    def write(self, data: bytes) -> None:
        if self.closed or self.transport is None or self.remote is None:
            return
        self.transport.sendto(data, self.remote)


class _UdpProtocol(asyncio.DatagramProtocol):
    def __init__(self, link: _UdpLink, learn: bool) -> None:
        self.link = link
        self.learn = learn

    def datagram_received(self, data: bytes, addr) -> None:  # type: ignore[override]
        if self.learn:
            self.link.remote = addr[:2]
        self.link.on_data(self.link, data)

    def error_received(self, exc) -> None:
        pass  # nobody listening at a udpout target yet: keep sending, as SITL does


class UdpEndpoint(Endpoint):
    """``udpin`` (listen, reply to the last sender) or ``udpout`` (send to a fixed target)."""

    def __init__(self, addr: Address, on_link: Callable[[Link], None]) -> None:
        super().__init__(addr, on_link)
        outbound = addr.kind == "udpout"
        self.link = _UdpLink(str(addr), (addr.host, addr.port) if outbound else None)
        self.transport: asyncio.DatagramTransport | None = None

    async def open(self) -> str:
        loop = asyncio.get_running_loop()
        learn = self.addr.kind == "udpin"
        kwargs = ({"local_addr": (self.addr.host, self.addr.port)} if learn
                  else {"remote_addr": (self.addr.host, self.addr.port)})
        try:
            self.transport, _ = await loop.create_datagram_endpoint(
                lambda: _UdpProtocol(self.link, learn), **kwargs)
        except OSError as exc:
            raise _bind_error(self.addr, exc) from None
        self.link.transport = self.transport
        if learn:
            host, port = self.transport.get_extra_info("sockname")[:2]
            self.bound = f"udpin:{host}:{port}"
        self.on_link(self.link)
        return self.bound

    async def close(self) -> None:
        self.link.close()
        if self.transport is not None:
            self.transport.close()


def make_endpoint(conn: str, on_link: Callable[[Link], None]) -> Endpoint:
    addr = parse_address(conn)
    return TcpServer(addr, on_link) if addr.kind == "tcp" else UdpEndpoint(addr, on_link)


class InProcessPeer:
    """The client half of an in-process pair: raw MAVLink bytes both ways, no sockets.

    ``send(data)`` hands bytes to the emulator (on the next loop iteration, as a socket
    would); frames the emulator writes collect in :attr:`inbox` (an asyncio.Queue of bytes).
    """

    def __init__(self, name: str = "inprocess") -> None:
        self.inbox: asyncio.Queue[bytes] = asyncio.Queue()
        self.link = _InProcessLink(name, self)

    def send(self, data: bytes) -> None:
        if not self.link.closed:
            asyncio.get_running_loop().call_soon(self.link.on_data, self.link, data)

    async def read(self, timeout: float | None = None) -> bytes:
        return await asyncio.wait_for(self.inbox.get(), timeout)

    def drain(self) -> bytes:
        """Everything received so far, concatenated."""
        chunks = []
        while not self.inbox.empty():
            chunks.append(self.inbox.get_nowait())
        return b"".join(chunks)

    def close(self) -> None:
        self.link.close()


class _InProcessLink(Link):
    def __init__(self, name: str, peer: InProcessPeer) -> None:
        super().__init__(name)
        self.peer = peer

    def write(self, data: bytes) -> None:
        if not self.closed:
            self.peer.inbox.put_nowait(data)
