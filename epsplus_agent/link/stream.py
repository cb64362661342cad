"""TCP links: large reads, a vehicle that hangs up, and dialling it again.

A mixin of :class:`~epsplus_agent.link.connection.MavConnection`. pymavlink reads a TCP stream
frame by frame and only prints when the peer hangs up; an unattended agent needs the hang-up as
an event, and the link back without blocking the event loop.
"""
from __future__ import annotations

import asyncio
import contextlib
import socket


class StreamLink:
    def _read_in_chunks(self) -> None:
        """Read a TCP stream in large chunks instead of pymavlink's bytes-needed reads.

        pymavlink asks the socket for exactly the bytes of the next frame: two system calls per
        message. At telemetry rates of a sped-up simulation that is most of the reader's time.
        The parser keeps whatever extra bytes arrive and hands out one message per call.

        pymavlink still asks the socket before every message it hands out; once the socket has
        said it has nothing more (EAGAIN), it is not asked again until the reader is woken anew
        (:meth:`_fresh_read`): in one wake-up nothing else runs that could send to it, and the
        refused call, an exception inside pymavlink, was most of what a message cost to read.
        """
        self._drained = False
        if not self.spec.device.startswith(("tcp:", "tcpin:")):
            return
        recv = self._master.recv

        def chunk(n=None):
            if self._drained:
                return b""
            data = recv(65536)
            self._drained = not data
            return data
        self._master.recv = chunk

    def _fresh_read(self) -> None:
        """The reader is woken: the socket may have bytes again."""
        self._drained = False

    def _patch_stream_eof(self) -> None:
        """pymavlink only prints on a TCP EOF; make it an exception the reader can act on."""
        if self.spec.device.startswith("tcp:"):
            def eof():
                raise ConnectionResetError("connection closed by the vehicle")
            self._master.handle_eof = eof
            self._master.handle_disconnect = eof

    def _check_stream_eof(self) -> None:
        """A tcpin peer that hung up leaves the socket readable with no data; notice it."""
        if not self.spec.device.startswith("tcpin:") or self._master.port is None:
            return
        try:
            data = self._master.port.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if data == b"":
            self._master.port.close()
            self._master.port = None
            self._master.fd = self._master.listen.fileno()

    def _stream_lost(self, why: str) -> None:
        self._unwatch_fd()
        if self._link_up and self.spec.device.startswith("tcp:") and not self._closed:
            self._link_up = False
            self._tasks.append(asyncio.create_task(self._reconnect_loop()))

    async def _reconnect_loop(self) -> None:
        """Re-dial a TCP vehicle that dropped us, once a second, without blocking the loop."""
        host, port = self._master.destination_addr
        while not self._closed:
            await asyncio.sleep(1.0)
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.setblocking(False)
            try:
                await self._loop.sock_connect(sock, (host, port))
            except OSError:
                sock.close()
                continue
            sock.setsockopt(socket.SOL_TCP, socket.TCP_NODELAY, 1)
            with contextlib.suppress(OSError):
                self._master.port.close()
            self._master.port = sock
            self._master.fd = sock.fileno()
            self._master.mav.buf = bytearray()
            self._master.mav.buf_index = 0
            self._link_up = True
            self._watch_fd()
            return
