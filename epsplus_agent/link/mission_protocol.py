"""The MAVLink mission micro-service, client side: upload, download, clear, set-current.

Why it is built like this: the vehicle drives an upload (it requests each item) and the link under
water is lossy, so every step has a timeout and re-sends, stale or duplicated messages are
recognised and ignored, and an upload is only believed once the mission read back from the
vehicle matches what was sent. A transfer that cannot finish raises ``MissionError`` — the agent
must never fly on a half mission it thinks is whole. One transfer is a step machine of
:mod:`mission_transfer`; this client tries them again, reads uploads back and decides.
"""

from __future__ import annotations

import asyncio
from typing import Awaitable, Callable, Sequence, TypeVar

from epsplus_agent import clock
from epsplus_agent.link.ardupilot_items import stored as ardupilot_stored
from epsplus_agent.link.connection import MavConnection
from epsplus_agent.link.dialect import enum_name, mavlink
from epsplus_agent.link.mission_items import MissionItem, Normalise, mission_difference
from epsplus_agent.link.mission_transfer import (Download, MissionError, MissionTiming, Peer, TransferFailed,
                                                 TransferStats, Upload)
from epsplus_agent.link.queues import next_message

__all__ = ["MissionClient", "MissionError", "MissionTiming", "TransferStats"]

T = TypeVar("T")


class MissionClient:
    """Mission transfers with one vehicle over a ``MavConnection``."""

    def __init__(self, conn: MavConnection, *, timing: MissionTiming = MissionTiming(),
                 target_component: int = 1, mission_type: int = 0, home_item: bool = True,
                 verify: bool = True, speculative: bool = True, normalise: Normalise | None = None,
                 download_window: int = 1):
        self.conn = conn
        self.normalise = normalise or ardupilot_stored
        self.peer = Peer(conn, timing, TransferStats(), target_component, mission_type)
        self.home_item = home_item
        self.verify = verify
        self.speculative = speculative
        self.download_window = download_window  # item requests out at once in a download (see Download)

    @property
    def timing(self) -> MissionTiming:
        return self.peer.timing

    @property
    def stats(self) -> TransferStats:
        return self.peer.stats

    @property
    def mission_type(self) -> int:
        return self.peer.mission_type

    # ---- public operations

    async def upload(self, items: Sequence[MissionItem],
                     on_accepted: Callable[[], Awaitable[None]] | None = None, verify_from: int = 0,
                     write: tuple[int, int] | None = None) -> None:
        """Upload, then read back and compare; retried as a whole; MissionError if it cannot.

        ``on_accepted`` runs the moment the vehicle acknowledges (the mission is live from
        then on), before the read-back: a vehicle in flight may need looking at right away.
        ``verify_from``: the read-back checks the item count and the items from this one on. A
        mission that takes over in flight is padded up to the vehicle's item number with items
        it will never fly (over half of all items sent in a mission); reading those back too
        only made every upload longer.

        ``write`` (first, last): only items first..last are sent, with MISSION_WRITE_PARTIAL_LIST,
        over the mission the vehicle holds (``items`` is the whole mission it holds afterwards).
        ArduPilot replaces those items in place and appends at most one (``last`` may be its
        item count); it refuses more ("Flight plan update rejected", MAV_MISSION_ERROR), so the
        caller must know what the vehicle holds. The read-back then checks the count and the
        items from ``verify_from`` to ``last``: the items after them were read back when they
        were written, and a write in place leaves them be. (Reading them again was over half
        of every read-back, a sixth of all the frames on the link in a paper mission.)
        """
        items = list(items)
        self._check_numbering(items)
        first, end = write if write is not None else (0, len(items) - 1)
        if write is not None and not 0 < first <= end < len(items):
            raise ValueError(f"a partial write of items {first}..{end} of a {len(items)}-item mission")

        async def attempt() -> None:
            await Upload(self.peer, items, first, end, write is not None, self.speculative, self.verify).run()
            if on_accepted is not None:
                await on_accepted()
            if self.verify:
                why = await self._read_back_difference(items, verify_from, end)
                if why:
                    self.stats.verify_mismatches += 1
                    raise TransferFailed(f"read-back differs: {why}")
            self.stats.uploads += 1

        await self._retried(f"mission upload of {len(items)} items", "upload", attempt)

    async def download(self) -> list[MissionItem]:
        """The mission on the vehicle, item 0 (home on ArduPilot) included."""

        async def attempt() -> list[MissionItem]:
            _, items = await Download(self.peer, window=self.download_window).run()
            self.stats.downloads += 1
            return items

        return await self._retried("mission download", "download", attempt)

    async def clear(self) -> None:
        """MISSION_CLEAR_ALL until the vehicle acknowledges."""
        msg = self.conn.mav.mission_clear_all_encode(*self.peer.target(), self.mission_type)
        with self.conn.subscription("MISSION_ACK") as queue:
            for _ in range(self.timing.retries + 1):
                self.conn.send(msg)
                deadline = clock.now() + self.timing.step_timeout
                while (ack := await next_message(queue, deadline)) is not None:
                    if not self.peer.for_us(ack):
                        continue
                    if ack.type == mavlink.MAV_MISSION_ACCEPTED:
                        return
                    raise MissionError(f"vehicle refused to clear the mission: "
                                       f"{enum_name('MAV_MISSION_RESULT', ack.type)}")
        raise MissionError(f"vehicle did not acknowledge clearing the mission after {self.timing.retries + 1} tries")

    async def set_current(self, seq: int) -> None:
        """Make ``seq`` the current item; confirmed by MISSION_CURRENT. Alternates the legacy
        MISSION_SET_CURRENT message and MAV_CMD_DO_SET_MISSION_CURRENT, as autopilots differ."""
        with self.conn.subscription(("MISSION_CURRENT", "COMMAND_ACK")) as queue:
            for attempt in range(self.timing.retries + 1):
                if attempt % 2 == 0:
                    self.conn.send(self.conn.mav.mission_set_current_encode(*self.peer.target(), seq))
                else:
                    self.conn.send(self.conn.mav.command_long_encode(
                        *self.peer.target(), mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 0, seq, 0, 0, 0, 0, 0, 0))
                if await self._await_current(queue, seq):
                    return
        raise MissionError(f"vehicle did not confirm mission item {seq} as current "
                           f"after {self.timing.retries + 1} tries")

    # ---- read-back

    async def _read_back_difference(self, items: list[MissionItem], first: int, last: int) -> str | None:
        """Why the mission on the vehicle is not ``items`` (its count, and items first..last)."""
        count, got = await Download(self.peer, first, last, self.download_window).run()
        if count != len(items):
            return f"vehicle holds {count} items, {len(items)} were sent"
        return mission_difference(items[first:last + 1], got, home_item=self.home_item, normalise=self.normalise)

    # ---- helpers

    async def _retried(self, what: str, kind: str, attempt: Callable[[], Awaitable[T]]) -> T:
        """``attempt`` until it succeeds, ``timing.attempts`` times at most, pausing between (as
        long as the failure asks, else an item timeout); MissionError naming the last failure."""
        last = "no attempt made"
        for _ in range(self.timing.attempts):
            try:
                return await attempt()
            except TransferFailed as exc:
                self.stats.attempts_failed += 1
                last = str(exc)
                self._raise_if_link_dead(kind)
                await asyncio.sleep(exc.pause or self.timing.item_timeout)
        raise MissionError(f"{what} failed after {self.timing.attempts} attempts: {last}")

    async def _await_current(self, queue: asyncio.Queue, seq: int) -> bool:
        deadline = clock.now() + self.timing.step_timeout
        while (msg := await next_message(queue, deadline)) is not None:
            if msg.get_type() == "MISSION_CURRENT" and msg.seq == seq:
                return True
            if (msg.get_type() == "COMMAND_ACK" and msg.command == mavlink.MAV_CMD_DO_SET_MISSION_CURRENT
                    and msg.result not in (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_IN_PROGRESS,
                                           mavlink.MAV_RESULT_UNSUPPORTED)):
                raise MissionError(f"vehicle refused mission item {seq} as current: "
                                   f"{enum_name('MAV_RESULT', msg.result)}")
        return False

    def _check_numbering(self, items: list[MissionItem]) -> None:
        for index, item in enumerate(items):
            if item.seq != index:
                raise MissionError(f"mission items must be numbered 0..{len(items) - 1}: "
                                   f"item {index} has seq {item.seq}")
            if item.mission_type != self.mission_type:
                raise MissionError(f"item {index} has mission_type {item.mission_type}, "
                                   f"this client transfers type {self.mission_type}")

    def _raise_if_link_dead(self, what: str) -> None:
        if not self.conn.vehicle_alive:
            raise MissionError(f"mission {what} failed: no heartbeat from the vehicle for "
                               f"{self.conn.seconds_since_heartbeat:.1f} s")
