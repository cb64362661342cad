"""Lock-step simulated time: an asyncio event loop whose clock moves only when nothing can run.

Why: a simulated mission used to run the vehicle at 200x against the wall clock, so every
millisecond the agent spent (planning, an upload, the other process on the other core) was
200 ms of the vehicle's, and every figure and test depended on how busy the machine was. Here
the agent and the emulator share one event loop whose ``time()`` is virtual. The loop runs
whatever is ready; only when nothing is ready *and no byte is in flight on any socket* does it
jump the clock to the next timer. So a mission runs as fast as the code computes and no faster
than the vehicle can fly, and the same inputs give the same run, byte for byte, whatever else
the machine is doing:

* **Bytes in flight.** Agent and emulator talk real MAVLink over real loopback TCP sockets, both
  ends in this process. Before the clock may move, every TCP socket the loop watches must have
  had all it sent received by its peer (TCP_INFO ``bytes_sent`` = the peer's ``bytes_received``)
  and nothing left unread; otherwise the loop waits, in real time, for the kernel to deliver.
  Only a send puts bytes in flight, so while a virtual-time loop is open ``socket.socket``'s
  send methods count their calls, and the loop looks (two TCP_INFO reads a pair, on every turn:
  a tenth of a simulation's time) only when something was sent, or a descriptor came or went,
  since its last look found nothing in flight.
* **Order.** Ready sockets are served in file-descriptor order, not in whatever order epoll
  reports them, and nothing runs in a thread: ``run_in_executor`` runs its function at once.
* **Time is charged by a model, not measured.** Computing takes no simulated time; what the
  agent's work costs is charged explicitly (:meth:`epsplus_agent.clock.Clock.charge`) and the
  link's bandwidth and latency are the emulator's link model (``sim.FaultConfig``).

Real time stays real: ``run`` against a vehicle or SITL uses asyncio's own loop, whose clock is
the monotonic wall clock. Code reads time only through ``loop.time()`` (:mod:`clock`), so the
same code runs on both.
"""
from __future__ import annotations

import asyncio
import functools
import os
import selectors
import socket
import struct
import time
from typing import Any, Callable, NamedTuple

# struct tcp_info offsets (linux/tcp.h): tcpi_bytes_received (u64, Linux 4.1), tcpi_bytes_sent and
# tcpi_bytes_retrans (u64, 4.19): a segment the kernel dropped under load is sent twice
_BYTES_RECEIVED, _BYTES_SENT, _BYTES_RETRANS = 128, 200, 208
_COUNTS = struct.Struct("Q64xQQ")  # received at 128, sent at 200, retransmitted at 208
_SETTLE_POLL_S = 0.0002   # real seconds between looks while bytes are in flight
_SETTLE_LIMIT_S = 5.0     # a byte not delivered in this long is a bug, not load
EPOCH = 1_767_225_600.0   # 2026-01-01T00:00:00Z: "wall" time of simulated second 0 (tlog, events)


_sends = 0  # send calls on any socket.socket while a virtual-time loop is open (see _SendCount)


class _SendCount:
    """Counts ``socket.socket`` send calls while at least one :class:`VirtualTimeLoop` is open.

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


class Stalled(RuntimeError):
    """Nothing is scheduled and nothing can arrive: the simulation would wait for ever."""


class _Socket:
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


class _LockstepSelector(selectors.BaseSelector):
    """The loop's selector: serves what is ready now, else moves virtual time to the next timer."""

    def __init__(self, loop: "VirtualTimeLoop") -> None:
        self._real = selectors.DefaultSelector()
        self._loop = loop
        self._sockets: dict[int, _Socket] = {}
        self._pairs: _Pairs | None = None  # see _match
        self._settled_at: int | None = None  # _sends when a look last found nothing in flight

    # -- the BaseSelector interface, delegated ------------------------------------------------
    def register(self, fileobj, events, data=None):
        key = self._real.register(fileobj, events, data)
        self._sockets[key.fd] = _Socket(key.fd)
        self._pairs = None
        return key

    def unregister(self, fileobj):
        key = self._real.unregister(fileobj)
        gone = self._sockets.pop(key.fd, None)
        self._pairs = None
        if gone is not None:
            gone.close()
        return key

    def modify(self, fileobj, events, data=None):
        return self._real.modify(fileobj, events, data)

    def get_map(self):
        return self._real.get_map()

    def close(self) -> None:
        for s in self._sockets.values():
            s.close()
        self._real.close()

    # -- time ----------------------------------------------------------------------------------
    def select(self, timeout: float | None = None):
        self._settle()
        events = sorted(self._real.select(0), key=_fd_of)
        if events or timeout == 0:
            return events
        self._loop._jump(timeout)
        return []

    def _settle(self) -> None:
        """Wait (in real time) until every byte sent on a watched socket pair has arrived.

        Nothing to look at if nothing was sent since the last look found all delivered and the
        pairs are the same (``_pairs`` is dropped when a descriptor comes or goes, and kept
        unset while a watched socket may still connect)."""
        if self._settled_at == _sends and self._pairs is not None:
            return
        sends = _sends
        deadline = None
        while self._in_flight():
            deadline = deadline or time.monotonic() + _SETTLE_LIMIT_S
            if time.monotonic() > deadline:
                raise RuntimeError("bytes stayed in flight on loopback for 5 s")
            time.sleep(_SETTLE_POLL_S)
        self._settled_at = sends

    def _in_flight(self) -> bool:
        """Has a watched TCP socket sent bytes its peer (also watched, also ours) has not received?

        Asked on a turn after a send (see :meth:`_settle`): each paired socket's TCP_INFO is
        read once a look, and a socket that cannot be read (closing) leaves its pairs out.
        """
        sockets, checks = self._pairs if self._pairs is not None else self._match()
        counts = []
        for sock in sockets:
            try:
                counts.append(sock.counts())
            except OSError:
                counts.append(None)
        for sender, receiver in checks:
            sent, got = counts[sender], counts[receiver]
            if sent is not None and got is not None and sent[1] > got[0]:
                return True
        return False

    def _match(self) -> "_Pairs":
        """The watched sockets whose peer is watched too, and which of them (sender, receiver)
        to compare. Kept until a descriptor comes or goes, once no watched socket may still
        connect: matching them on every turn of the loop was a tenth of a whole simulation's time."""
        ends = {s: s.ends() for s in self._sockets.values()}
        by_local = {e[0]: s for s, e in ends.items() if e is not None}
        pairs = [(s, by_local[e[1]]) for s, e in ends.items() if e is not None and e[1] in by_local]
        sockets = list(dict.fromkeys(s for pair in pairs for s in pair))
        index = {s: i for i, s in enumerate(sockets)}
        matched = _Pairs(tuple(sockets), tuple((index[s], index[other]) for s, other in pairs))
        if all(e is not None or s.settled() for s, e in ends.items()):
            self._pairs = matched
        return matched


class _Pairs(NamedTuple):
    """What :meth:`_LockstepSelector._in_flight` compares: the paired sockets, and index pairs
    (sender, receiver) into them."""

    sockets: tuple[_Socket, ...]
    checks: tuple[tuple[int, int], ...]


def _fd_of(event: tuple) -> int:
    return event[0].fd


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """An event loop on simulated time; see the module docstring."""

    def __init__(self) -> None:
        self._now = 0.0
        super().__init__(_LockstepSelector(self))
        _SendCount.start()
        self._counting = True

    def close(self) -> None:
        super().close()
        if self._counting:
            self._counting = False
            _SendCount.stop()

    def time(self) -> float:
        return self._now

    def wall_time(self) -> float:
        """Stamps for logs: a fixed epoch plus simulated seconds, the same on every run."""
        return EPOCH + self._now

    def _jump(self, timeout: float | None) -> None:
        if self._scheduled:
            self._now = max(self._now, self._scheduled[0].when())
        elif timeout is None:
            raise Stalled("simulated time has nothing left to wait for: every task is blocked")
        else:
            self._now += timeout

    def run_in_executor(self, executor, func: Callable[..., Any], *args) -> asyncio.Future:
        """At once, in this thread: a thread would run on wall time, unseen by the clock."""
        fut = self.create_future()
        try:
            fut.set_result(func(*args))
        except BaseException as exc:  # noqa: BLE001 - handed to the awaiting task
            fut.set_exception(exc)
        return fut


def run(main, *, debug: bool = False):
    """``asyncio.run`` on simulated time."""
    loop = VirtualTimeLoop()
    try:
        asyncio.set_event_loop(loop)
        loop.set_debug(debug)
        return loop.run_until_complete(main)
    finally:
        try:
            _cancel_all(loop)
            loop.run_until_complete(loop.shutdown_asyncgens())
        finally:
            asyncio.set_event_loop(None)
            loop.close()


def _cancel_all(loop: asyncio.AbstractEventLoop) -> None:
    tasks = [t for t in asyncio.all_tasks(loop) if not t.done()]
    for t in tasks:
        t.cancel()
    if tasks:
        loop.run_until_complete(asyncio.gather(*tasks, return_exceptions=True))
