"""The MAVLink mission micro-service, client side: upload, download, clear, set-current.

Why it is built like this: the vehicle drives an upload (it requests each item) and the link under
water is lossy, so every step has a timeout and re-sends, stale or duplicated messages are
recognised and ignored, and an upload is only believed once the mission read back from the
vehicle matches what was sent. A transfer that cannot finish raises ``MissionError`` — the agent
must never fly on a half mission it thinks is whole.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, replace
from typing import Awaitable, Callable, Sequence

from epsplus_agent import clock
from epsplus_agent.errors import UserError
from epsplus_agent.link.ardupilot_items import stored as ardupilot_stored
from epsplus_agent.link.connection import MavConnection
from epsplus_agent.link.dialect import enum_name, mavlink
from epsplus_agent.link.mission_items import MissionItem, Normalise, mission_difference
from epsplus_agent.link.queues import next_message

REQUEST_TYPES = ("MISSION_REQUEST", "MISSION_REQUEST_INT")
ITEM_TYPES = ("MISSION_ITEM", "MISSION_ITEM_INT")
# Results after which trying the whole transfer again can help; any other error is final.
TRANSIENT_RESULTS = frozenset({mavlink.MAV_MISSION_ERROR, mavlink.MAV_MISSION_DENIED,
                               mavlink.MAV_MISSION_OPERATION_CANCELLED})




class MissionError(UserError):
    """A mission transfer failed or the vehicle refused the mission."""


class _TransferFailed(Exception):
    """One attempt failed in a way another attempt may cure (timeouts, cancellation, mismatch)."""

    def __init__(self, why: str, pause: float | None = None) -> None:
        super().__init__(why)
        self.pause = pause  # wait this long before the next attempt (default: one item timeout)


@dataclass(frozen=True)
class MissionTiming:
    """Timeouts and retry budgets (seconds, counts).

    ``item_timeout`` / ``step_timeout`` are the protocol's 250 ms (item exchange) and 1500 ms (other
    steps). ``retries`` bounds re-sends for a step (COUNT, REQUEST_LIST, CLEAR, SET_CURRENT);
    ``item_retries`` bounds *consecutive* unanswered re-sends of one item — larger, because at 30 %
    loss each way an exchange only succeeds about half the time and 5 would lose ~2 % of items,
    failing most 100-item uploads. ``attempts`` bounds whole transfers (upload + read-back).
    """

    item_timeout: float = 0.25
    step_timeout: float = 1.5
    retries: int = 5
    item_retries: int = 15
    attempts: int = 3

    def scaled(self, factor: float) -> "MissionTiming":
        """The same protocol with every timeout multiplied (fast tests keep the ratios)."""
        return replace(self, item_timeout=self.item_timeout * factor, step_timeout=self.step_timeout * factor)


@dataclass
class TransferStats:
    uploads: int = 0
    downloads: int = 0
    attempts_failed: int = 0
    verify_mismatches: int = 0
    resends: int = 0


class MissionClient:
    """Mission transfers with one vehicle over a ``MavConnection``."""

    def __init__(self, conn: MavConnection, *, timing: MissionTiming = MissionTiming(),
                 target_component: int = 1, mission_type: int = 0, home_item: bool = True,
                 verify: bool = True, speculative: bool = True, normalise: Normalise | None = None):
        self.conn = conn
        self.normalise = normalise or ardupilot_stored
        self.timing = timing
        self.target_component = target_component
        self.mission_type = mission_type
        self.home_item = home_item
        self.verify = verify
        self.speculative = speculative
        self.stats = TransferStats()
        self._use_int_requests = True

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
        last = "no attempt made"
        for _ in range(self.timing.attempts):
            try:
                await self._upload_once(items, first, end, partial=write is not None)
                if on_accepted is not None:
                    await on_accepted()
                if self.verify:
                    why = await self._read_back_difference(items, verify_from, end)
                    if why:
                        self.stats.verify_mismatches += 1
                        raise _TransferFailed(f"read-back differs: {why}")
                self.stats.uploads += 1
                return
            except _TransferFailed as exc:
                self.stats.attempts_failed += 1
                last = str(exc)
                self._raise_if_link_dead("upload")
                await asyncio.sleep(exc.pause or self.timing.item_timeout)
        raise MissionError(f"mission upload of {len(items)} items failed after "
                           f"{self.timing.attempts} attempts: {last}")

    async def download(self) -> list[MissionItem]:
        """The mission on the vehicle, item 0 (home on ArduPilot) included."""
        last = "no attempt made"
        for _ in range(self.timing.attempts):
            try:
                _, items = await self._download_once()
                self.stats.downloads += 1
                return items
            except _TransferFailed as exc:
                self.stats.attempts_failed += 1
                last = str(exc)
                self._raise_if_link_dead("download")
                await asyncio.sleep(self.timing.item_timeout)
        raise MissionError(f"mission download failed after {self.timing.attempts} attempts: {last}")

    async def clear(self) -> None:
        """MISSION_CLEAR_ALL until the vehicle acknowledges."""
        msg = self.conn.mav.mission_clear_all_encode(*self._target(), self.mission_type)
        with self.conn.subscription("MISSION_ACK") as queue:
            for _ in range(self.timing.retries + 1):
                self.conn.send(msg)
                deadline = clock.now() + self.timing.step_timeout
                while (ack := await next_message(queue, deadline)) is not None:
                    if not self._for_us(ack):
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
                    self.conn.send(self.conn.mav.mission_set_current_encode(*self._target(), seq))
                else:
                    self.conn.send(self.conn.mav.command_long_encode(
                        *self._target(), mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 0, seq, 0, 0, 0, 0, 0, 0))
                if await self._await_current(queue, seq):
                    return
        raise MissionError(f"vehicle did not confirm mission item {seq} as current "
                           f"after {self.timing.retries + 1} tries")

    # ---- upload

    async def _upload_once(self, items: list[MissionItem], first: int, end: int, partial: bool) -> None:
        """One transfer of items first..end (all of them: MISSION_COUNT; else a partial write)."""
        t = self.timing
        start = (self.conn.mav.mission_write_partial_list_encode(*self._target(), first, end, self.mission_type)
                 if partial else self.conn.mav.mission_count_encode(*self._target(), len(items), self.mission_type))
        with self.conn.subscription(REQUEST_TYPES + ("MISSION_ACK",)) as queue:
            self.conn.send(start)
            requested: int | None = None  # the seq the vehicle asked for last
            highest = -1
            sent_last = end < first  # the last item has gone out at least once (nothing to send)
            misses = 0
            while True:
                timeout = t.step_timeout if requested is None else t.item_timeout
                msg = await next_message(queue, clock.now() + timeout)
                if msg is None:
                    misses += 1
                    budget = t.retries if requested is None else t.item_retries
                    if misses > budget:
                        if sent_last:
                            return  # everything was sent; only the ACK is missing: the read-back decides
                        nxt = first if requested is None else requested
                        raise _TransferFailed(f"vehicle stopped requesting items (waiting on item {nxt} "
                                              f"after {misses} tries)")
                    self.stats.resends += 1
                    if requested is None:
                        self.conn.send(start)
                    else:
                        sent_last |= self._resend_items(items, requested, end) == end
                    continue
                if not self._for_us(msg):
                    continue
                if msg.get_type() == "MISSION_ACK":
                    if self._upload_ack(msg, sent_last):
                        return
                    continue
                if not first <= msg.seq <= end:
                    continue
                # Both request kinds are answered with MISSION_ITEM_INT (ArduSub asks with the
                # legacy MISSION_REQUEST and accepts the INT answer).
                self.conn.send(items[msg.seq].to_int_msg(self.conn.mav, *self._target()))
                sent_last |= msg.seq == end
                if msg.seq > highest:
                    highest = msg.seq
                    misses = 0
                requested = msg.seq

    def _resend_items(self, items: list[MissionItem], requested: int, end: int) -> int:
        """Re-send the requested item and, if ``speculative``, the one after; returns the last seq sent.

        After a silence either our item or the vehicle's next request was lost. ArduPilot accepts the
        item it expects next whether or not its request arrived (any other seq gets an ignorable
        INVALID_SEQUENCE), so sending both recovers from either loss in one round trip instead of
        waiting for the vehicle's own re-request (about 1 s on ArduPilot).
        """
        self.conn.send(items[requested].to_int_msg(self.conn.mav, *self._target()))
        if self.speculative and requested + 1 <= end:
            self.conn.send(items[requested + 1].to_int_msg(self.conn.mav, *self._target()))
            return requested + 1
        return requested

    def _upload_ack(self, ack, all_sent: bool) -> bool:
        """True when the upload is complete; raises on a refusal; False for acks to ignore."""
        result = ack.type
        if result == mavlink.MAV_MISSION_ACCEPTED:
            return all_sent  # an ACCEPTED before the last item is a stale one from an earlier transfer
        if result == mavlink.MAV_MISSION_INVALID_SEQUENCE:
            return False  # answer to a duplicate; ArduPilot keeps the transfer open
        name = enum_name("MAV_MISSION_RESULT", result)
        if result == mavlink.MAV_MISSION_NO_SPACE and not all_sent:
            # ArduPilot's mission storage is not sized until its boot is over ("Only 0 items are
            # supported"): the same mission a few seconds later is accepted. A mission that is
            # really too long gets the same answer on every attempt.
            raise _TransferFailed(f"vehicle ended the upload: {name} (it holds fewer items, or is still booting)",
                                  pause=self.timing.step_timeout * 2)
        if result in TRANSIENT_RESULTS:
            if all_sent and self.verify:
                return True  # maybe an answer to a re-sent last item after a lost ACK: read back to know
            raise _TransferFailed(f"vehicle ended the upload: {name}")
        raise MissionError(f"vehicle refused mission: {name}")

    # ---- download

    async def _read_back_difference(self, items: list[MissionItem], first: int, last: int) -> str | None:
        """Why the mission on the vehicle is not ``items`` (its count, and items first..last)."""
        count, got = await self._download_once(first, last)
        if count != len(items):
            return f"vehicle holds {count} items, {len(items)} were sent"
        return mission_difference(items[first:last + 1], got, home_item=self.home_item, normalise=self.normalise)

    async def _download_once(self, first: int = 0, last: int | None = None) -> tuple[int, list[MissionItem]]:
        """The vehicle's item count, and its items first..last (default: to its end; ArduPilot
        serves any item asked for once the count is out)."""
        with self.conn.subscription(("MISSION_COUNT", "MISSION_ACK") + ITEM_TYPES) as queue:
            count = await self._request_count(queue)
            first = min(first, count)
            end = count if last is None else min(last + 1, count)
            items: list[MissionItem] = []
            misses = 0
            if end > first:
                self._request_item(first)
            while first + len(items) < end:
                nxt = first + len(items)
                msg = await next_message(queue, clock.now() + self.timing.item_timeout)
                if msg is None:
                    misses += 1
                    if misses > self.timing.item_retries:
                        raise _TransferFailed(f"vehicle did not send item {nxt} of {count} after {misses} tries")
                    if nxt == first and misses % 2 == 0:
                        self._use_int_requests = not self._use_int_requests  # maybe it only knows one kind
                    self.stats.resends += 1
                    self._request_item(nxt)
                    continue
                if not self._for_us(msg):
                    continue
                mtype = msg.get_type()
                if mtype == "MISSION_ACK":
                    if msg.type != mavlink.MAV_MISSION_ACCEPTED:
                        raise _TransferFailed(f"vehicle ended the download: "
                                              f"{enum_name('MAV_MISSION_RESULT', msg.type)}")
                    continue
                if mtype == "MISSION_COUNT":
                    if msg.count != count:
                        raise _TransferFailed(f"vehicle's item count changed from {count} to {msg.count}")
                    continue
                if msg.seq != nxt:
                    continue  # a late duplicate of an earlier item, or a stale one
                if mtype == "MISSION_ITEM":
                    self._use_int_requests = False  # it answers in the legacy form: ask that way too
                items.append(MissionItem.from_msg(msg))
                misses = 0
                if first + len(items) < end:
                    self._request_item(first + len(items))
            self.conn.send(self.conn.mav.mission_ack_encode(*self._target(), mavlink.MAV_MISSION_ACCEPTED,
                                                            self.mission_type))
            return count, items

    async def _request_count(self, queue: asyncio.Queue) -> int:
        msg_out = self.conn.mav.mission_request_list_encode(*self._target(), self.mission_type)
        for _ in range(self.timing.retries + 1):
            self.conn.send(msg_out)
            deadline = clock.now() + self.timing.step_timeout
            while (msg := await next_message(queue, deadline)) is not None:
                if not self._for_us(msg):
                    continue
                if msg.get_type() == "MISSION_COUNT":
                    return msg.count
                if msg.get_type() == "MISSION_ACK" and msg.type != mavlink.MAV_MISSION_ACCEPTED:
                    raise _TransferFailed(f"vehicle refused the download: "
                                          f"{enum_name('MAV_MISSION_RESULT', msg.type)}")
            self.stats.resends += 1
        raise _TransferFailed(f"no MISSION_COUNT after {self.timing.retries + 1} requests")

    def _request_item(self, seq: int) -> None:
        encode = (self.conn.mav.mission_request_int_encode if self._use_int_requests
                  else self.conn.mav.mission_request_encode)
        self.conn.send(encode(*self._target(), seq, self.mission_type))

    # ---- helpers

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

    def _target(self) -> tuple[int, int]:
        return self.conn.target_system, self.target_component

    def _for_us(self, msg) -> bool:
        """Mission messages addressed to us (or broadcast) and of our mission type."""
        if getattr(msg, "target_system", 0) not in (0, self.conn.source_system):
            return False
        if getattr(msg, "target_component", 0) not in (0, self.conn.source_component):
            return False
        return getattr(msg, "mission_type", 0) == self.mission_type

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

