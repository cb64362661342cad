"""Typed delivery of a link's accepted messages to any number of asyncio queues.

Why queues per subscriber: the agent's readers (telemetry, a mission transfer, a command waiting
for its ACK) each take the messages they want at their own pace; a slow one loses its oldest
message (counted in ``queue_overflows``), never the link's reader its place.
"""

from __future__ import annotations

import asyncio
import contextlib
from typing import Callable, Iterable, Iterator

from epsplus_agent import clock
from epsplus_agent.link.queues import next_message
from epsplus_agent.link.stats import LinkStats


class Subscriptions:
    """Mixin of :class:`~epsplus_agent.link.connection.MavConnection`: who gets which messages."""

    stats: LinkStats
    _subs: dict[str | None, list[asyncio.Queue]]

    def subscribe(self, msg_type: str | Iterable[str] | None = None, maxsize: int = 1000) -> asyncio.Queue:
        """A queue that receives every accepted message of these types (None: every type)."""
        queue: asyncio.Queue = asyncio.Queue(maxsize)
        for key in _type_keys(msg_type):
            self._subs.setdefault(key, []).append(queue)
        return queue

    def unsubscribe(self, queue: asyncio.Queue) -> None:
        for key in list(self._subs):
            self._subs[key] = [q for q in self._subs[key] if q is not queue]
            if not self._subs[key]:
                del self._subs[key]

    @contextlib.contextmanager
    def subscription(self, msg_type: str | Iterable[str] | None = None) -> Iterator[asyncio.Queue]:
        queue = self.subscribe(msg_type)
        try:
            yield queue
        finally:
            self.unsubscribe(queue)

    async def recv_match(self, msg_type: str | Iterable[str] | None = None,
                         condition: Callable[[object], bool] | None = None,
                         timeout: float | None = None):
        """The next message of these types satisfying ``condition``, or None after ``timeout``."""
        with self.subscription(msg_type) as queue:
            deadline = None if timeout is None else clock.now() + timeout
            while True:
                msg = await next_message(queue, deadline)
                if msg is None or condition is None or condition(msg):
                    return msg

    def _deliver(self, mtype: str, msg) -> None:
        for key in (mtype, None):
            for queue in self._subs.get(key, ()):
                if queue.full():
                    queue.get_nowait()
                    self.stats.queue_overflows += 1
                queue.put_nowait(msg)


def _type_keys(msg_type: str | Iterable[str] | None) -> list[str | None]:
    if msg_type is None or isinstance(msg_type, str):
        return [msg_type]
    return list(msg_type)
