"""Bytes in flight between two sockets of this process on loopback TCP, as the kernel counts them.

Why: lock-step time (:mod:`lockstep`) may move only once every byte sent has been received, and
both ends of each connection are ours. TCP_INFO tells, per socket, the bytes it received and
sent (less those sent twice), so a pair is quiet when one end's bytes sent equal the other's
received. Only a send by this process puts bytes in flight, so send calls are counted too.
"""
from __future__ import annotations

import functools
import os
import socket
import struct
from typing import Any, Callable, Iterable, NamedTuple

# struct tcp_info offsets (linux/tcp.h): tcpi_bytes_received (u64, Linux 4.1), tcpi_bytes_sent and
# tcpi_bytes_retrans (u64, 4.19): a segment the kernel dropped under load is sent twice
_BYTES_RECEIVED, _BYTES_SENT, _BYTES_RETRANS = 128, 200, 208
_COUNTS = struct.Struct("Q64xQQ")  # received at 128, sent at 200, retransmitted at 208

_sends = 0  # send calls on any socket.socket while a virtual-time loop is open (see SendCount)


class SendCount:
    """Counts ``socket.socket`` send calls while at least one :class:`~epsplus_agent.lockstep.VirtualTimeLoop` is open.

    Bytes get in flight on loopback only through a send by this process (both ends of a watched
    pair are ours), so an unchanged count since a look that found nothing in flight means there
    is still nothing: the look need not be taken again. A send on any socket counts (a look too
    many is only time). The wrappers are put on the class while loops are open, then taken off.
    """

    NAMES = ("send", "sendall", "sendto", "sendmsg", "sendfile")
    _open = 0
    _own: dict[str, Any] = {}  # methods socket.socket defines itself (sendfile), to put back

    @classmethod
    def start(cls) -> None:
        if cls._open == 0:
            for name in cls.NAMES:
                if name in vars(socket.socket):
                    cls._own[name] = vars(socket.socket)[name]
                setattr(socket.socket, name, _counted(getattr(socket.socket, name)))
        cls._open += 1

    @classmethod
    def stop(cls) -> None:
        cls._open -= 1
        if cls._open == 0:
            for name in cls.NAMES:
                if name in cls._own:
                    setattr(socket.socket, name, cls._own.pop(name))
                else:
                    delattr(socket.socket, name)


def _counted(send: Callable[..., Any]) -> Callable[..., Any]:
    @functools.wraps(send)
    def counted(self, *args, **kwargs):
        global _sends
        _sends += 1
        return send(self, *args, **kwargs)
    return counted


def sends() -> int:
    """Send calls counted so far (unchanged since a look that found nothing in flight: nothing is)."""
    return _sends


class Socket:
    """One watched descriptor: its two ends and its counters, once it is a connected TCP socket.

    It holds its own duplicate of the descriptor (made once: wrapping the fd anew for every
    look was a fifth of a whole simulation's time), closed the moment the loop stops watching
    the fd, so the connection still closes when its owner closes it.
    """

    __slots__ = ("fd", "local", "peer", "_sock", "_never")

    def __init__(self, fd: int) -> None:
        self.fd, self.local, self.peer, self._sock, self._never = fd, None, None, None, False

    def ends(self) -> tuple | None:
        """(local, peer) addresses of a connected TCP socket, else None. Asked again next time
        while it may still connect; a listening socket or a pipe never will."""
        if self.peer is None and not self._never:
            try:
                s = socket.socket(fileno=self.fd)
            except OSError:
                self._never = True
                return None
            try:
                if s.family not in (socket.AF_INET, socket.AF_INET6) or s.type != socket.SOCK_STREAM \
                        or s.getsockopt(socket.SOL_SOCKET, socket.SO_ACCEPTCONN):
                    self._never = True
                else:
                    self.local, self.peer = s.getsockname(), s.getpeername()
                    self._sock = socket.socket(fileno=os.dup(self.fd))
            except OSError:  # not connected yet
                pass
            finally:
                s.detach()
        return None if self.peer is None else (self.local, self.peer)

    def settled(self) -> bool:
        """Will :meth:`ends` never change again (connected, or never a TCP connection)?"""
        return self._never or self.peer is not None

    def counts(self) -> tuple[int, int]:
        """(bytes received, bytes sent once) by this TCP socket."""
        raw = self._sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_INFO, 256)
        if len(raw) < _BYTES_RETRANS + 8:
            raise RuntimeError("this kernel's TCP_INFO has no tcpi_bytes_sent (Linux 4.19 or later is needed)")
        received, sent, again = _COUNTS.unpack_from(raw, _BYTES_RECEIVED)
        return received, sent - again

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


class Pairs(NamedTuple):
    """What :func:`in_flight` compares: the paired sockets, and index pairs
    (sender, receiver) into them."""

    sockets: tuple[Socket, ...]
    checks: tuple[tuple[int, int], ...]


def match(sockets: Iterable[Socket]) -> tuple[Pairs, bool]:
    """The sockets whose peer is among them too, and which of them (sender, receiver) to
    compare; and whether that can no longer change (no socket may still connect), so that the
    caller may keep it until a descriptor comes or goes: matching on every turn of the loop was
    a tenth of a whole simulation's time."""
    ends = {s: s.ends() for s in sockets}
    by_local = {e[0]: s for s, e in ends.items() if e is not None}
    pairs = [(s, by_local[e[1]]) for s, e in ends.items() if e is not None and e[1] in by_local]
    paired = list(dict.fromkeys(s for pair in pairs for s in pair))
    index = {s: i for i, s in enumerate(paired)}
    matched = Pairs(tuple(paired), tuple((index[s], index[other]) for s, other in pairs))
    return matched, all(e is not None or s.settled() for s, e in ends.items())


def in_flight(pairs: Pairs) -> bool:
    """Has a paired socket sent bytes its peer has not received? Each socket's TCP_INFO is read
    once a look, and a socket that cannot be read (closing) leaves its pairs out."""
    counts = []
    for sock in pairs.sockets:
        try:
            counts.append(sock.counts())
        except OSError:
            counts.append(None)
    for sender, receiver in pairs.checks:
        sent, got = counts[sender], counts[receiver]
        if sent is not None and got is not None and sent[1] > got[0]:
            return True
    return False
