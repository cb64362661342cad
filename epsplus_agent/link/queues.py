"""Waiting on a subscription queue until a deadline on the agent's clock."""
from __future__ import annotations

import asyncio

from epsplus_agent import clock


async def next_message(queue: asyncio.Queue, deadline: float | None):
    """The next item of ``queue``, or None once the monotonic ``deadline`` has passed."""
    if deadline is None:
        return await queue.get()
    remaining = deadline - clock.now()
    if remaining <= 0:
        return queue.get_nowait() if not queue.empty() else None
    try:
        return await asyncio.wait_for(queue.get(), remaining)
    except asyncio.TimeoutError:
        return None
