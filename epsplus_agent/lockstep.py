"""Lock-step simulated time: an asyncio event loop whose clock moves only when nothing can run.

Why: a simulated mission used to run the vehicle at 200x against the wall clock, so every
millisecond the agent spent (planning, an upload, the other process on the other core) was
200 ms of the vehicle's, and every figure and test depended on how busy the machine was. Here
the agent and the emulator share one event loop whose ``time()`` is virtual. The loop runs
whatever is ready; only when nothing is ready *and no byte is in flight on any socket* does it
jump the clock to the next timer. So a mission runs as fast as the code computes and no faster
than the vehicle can fly, and the same inputs give the same run, byte for byte, whatever else
the machine is doing:

* **Bytes in flight** (:mod:`loopback`). Agent and emulator talk real MAVLink over real loopback
  TCP sockets, both ends in this process. Before the clock may move, every TCP socket the loop
  watches must have had all it sent received by its peer (TCP_INFO ``bytes_sent`` = the peer's
  ``bytes_received``) and nothing left unread; otherwise the loop waits, in real time, for the
  kernel to deliver.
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
import selectors
import time
from typing import Any, Callable

from . import loopback

_SETTLE_POLL_S = 0.0002   # real seconds between looks while bytes are in flight
_SETTLE_LIMIT_S = 5.0     # a byte not delivered in this long is a bug, not load
EPOCH = 1_767_225_600.0   # 2026-01-01T00:00:00Z: "wall" time of simulated second 0 (tlog, events)


class Stalled(RuntimeError):
    """Nothing is scheduled and nothing can arrive: the simulation would wait for ever."""


class _LockstepSelector(selectors.BaseSelector):
    """The loop's selector: serves what is ready now, else moves virtual time to the next timer."""

    def __init__(self, loop: "VirtualTimeLoop") -> None:
        self._real = selectors.DefaultSelector()
        self._loop = loop
        self._sockets: dict[int, loopback.Socket] = {}
        self._pairs: loopback.Pairs | None = None  # see _in_flight
        self._settled_at: int | None = None  # loopback.sends() when a look last found nothing in flight

    # -- the BaseSelector interface, delegated ------------------------------------------------
    def register(self, fileobj, events, data=None):
        key = self._real.register(fileobj, events, data)
        self._sockets[key.fd] = loopback.Socket(key.fd)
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
        if self._settled_at == loopback.sends() and self._pairs is not None:
            return
        sends = loopback.sends()
        deadline = None
        while self._in_flight():
            deadline = deadline or time.monotonic() + _SETTLE_LIMIT_S
            if time.monotonic() > deadline:
                raise RuntimeError("bytes stayed in flight on loopback for 5 s")
            time.sleep(_SETTLE_POLL_S)
        self._settled_at = sends

    def _in_flight(self) -> bool:
        """Asked on a turn after a send (see :meth:`_settle`): the pairs are matched again only
        while a watched socket may still connect, or after a descriptor came or went."""
        pairs = self._pairs
        if pairs is None:
            pairs, complete = loopback.match(self._sockets.values())
            if complete:
                self._pairs = pairs
        return loopback.in_flight(pairs)


def _fd_of(event: tuple) -> int:
    return event[0].fd


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """An event loop on simulated time; see the module docstring."""

    def __init__(self) -> None:
        self._now = 0.0
        super().__init__(_LockstepSelector(self))
        loopback.SendCount.start()
        self._counting = True

    def close(self) -> None:
        super().close()
        if self._counting:
            self._counting = False
            loopback.SendCount.stop()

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
