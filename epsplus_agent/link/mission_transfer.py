"""One mission transfer, each kind its own small step machine: an upload (the vehicle asks for
every item) and a download (we ask for every item).

Why apart from :mod:`mission_protocol`: a transfer is one exchange with its own timeouts, re-sends
and ways to fail, and nothing else; retrying a whole transfer, reading an upload back and deciding
what to believe is the client's. MAVSDK's mission transfer client is built the same way, a work item
per transfer. A transfer that fails in a way another attempt may cure raises
:class:`TransferFailed`; one the vehicle refused for good raises ``MissionError``.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, replace

from epsplus_agent import clock
from epsplus_agent.errors import UserError
from epsplus_agent.link.connection import MavConnection
from epsplus_agent.link.dialect import enum_name, mavlink
from epsplus_agent.link.mission_items import MissionItem
from epsplus_agent.link.queues import next_message

REQUEST_TYPES = ("MISSION_REQUEST", "MISSION_REQUEST_INT")
ITEM_TYPES = ("MISSION_ITEM", "MISSION_ITEM_INT")
# Results after which trying the whole transfer again can help; any other error is final.
TRANSIENT_RESULTS = frozenset({mavlink.MAV_MISSION_ERROR, mavlink.MAV_MISSION_DENIED,
                               mavlink.MAV_MISSION_OPERATION_CANCELLED})


class MissionError(UserError):
    """A mission transfer failed or the vehicle refused the mission."""


class TransferFailed(Exception):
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


@dataclass
class Peer:
    """The vehicle's end of every transfer: whom to address, what is ours, how patient to be."""

    conn: MavConnection
    timing: MissionTiming
    stats: TransferStats
    target_component: int = 1
    mission_type: int = 0
    int_requests: bool = True  # ask with MISSION_REQUEST_INT until the vehicle answers the legacy way

    def target(self) -> tuple[int, int]:
        return self.conn.target_system, self.target_component

    def for_us(self, msg) -> bool:
        """Mission messages addressed to us (or broadcast) and of our mission type."""
        if getattr(msg, "target_system", 0) not in (0, self.conn.source_system):
            return False
        if getattr(msg, "target_component", 0) not in (0, self.conn.source_component):
            return False
        return getattr(msg, "mission_type", 0) == self.mission_type


class Upload:
    """Items first..end sent as the vehicle asks for them: all of them after MISSION_COUNT, or a
    partial write (MISSION_WRITE_PARTIAL_LIST) over the mission it holds."""

    def __init__(self, peer: Peer, items: list[MissionItem], first: int, end: int, partial: bool,
                 speculative: bool, verify: bool) -> None:
        self.peer, self.items, self.first, self.end = peer, items, first, end
        self.partial, self.speculative, self.verify = partial, speculative, verify

    async def run(self) -> None:
        peer, t, first, end = self.peer, self.peer.timing, self.first, self.end
        mav = peer.conn.mav
        start = (mav.mission_write_partial_list_encode(*peer.target(), first, end, peer.mission_type)
                 if self.partial else mav.mission_count_encode(*peer.target(), len(self.items), peer.mission_type))
        with peer.conn.subscription(REQUEST_TYPES + ("MISSION_ACK",)) as queue:
            peer.conn.send(start)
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
                        raise TransferFailed(f"vehicle stopped requesting items (waiting on item {nxt} "
                                             f"after {misses} tries)")
                    peer.stats.resends += 1
                    if requested is None:
                        peer.conn.send(start)
                    else:
                        sent_last |= self._resend(requested) == end
                    continue
                if not peer.for_us(msg):
                    continue
                if msg.get_type() == "MISSION_ACK":
                    if self._finished(msg, sent_last):
                        return
                    continue
                if not first <= msg.seq <= end:
                    continue
                # Both request kinds are answered with MISSION_ITEM_INT (ArduSub asks with the
                # legacy MISSION_REQUEST and accepts the INT answer).
                self._send_item(msg.seq)
                sent_last |= msg.seq == end
                if msg.seq > highest:
                    highest = msg.seq
                    misses = 0
                requested = msg.seq

    def _send_item(self, seq: int) -> None:
        self.peer.conn.send(self.items[seq].to_int_msg(self.peer.conn.mav, *self.peer.target()))

    def _resend(self, requested: int) -> int:
        """Re-send the requested item and, if ``speculative``, the one after; returns the last seq sent.

        After a silence either our item or the vehicle's next request was lost. ArduPilot accepts the
        item it expects next whether or not its request arrived (any other seq gets an ignorable
        INVALID_SEQUENCE), so sending both recovers from either loss in one round trip instead of
        waiting for the vehicle's own re-request (about 1 s on ArduPilot).
        """
        self._send_item(requested)
        if self.speculative and requested + 1 <= self.end:
            self._send_item(requested + 1)
            return requested + 1
        return requested

    def _finished(self, ack, all_sent: bool) -> bool:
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
            raise TransferFailed(f"vehicle ended the upload: {name} (it holds fewer items, or is still booting)",
                                 pause=self.peer.timing.step_timeout * 2)
        if result in TRANSIENT_RESULTS:
            if all_sent and self.verify:
                return True  # maybe an answer to a re-sent last item after a lost ACK: read back to know
            raise TransferFailed(f"vehicle ended the upload: {name}")
        raise MissionError(f"vehicle refused mission: {name}")


class Download:
    """The vehicle's item count, and its items first..last (default: to its end).

    Up to ``window`` requests are out at once. ArduPilot answers each MISSION_REQUEST_INT on its
    own (it keeps no download state; real SITL answers every item of a mission asked for at
    once, ``tests/test_conformance_sitl.py``), so the next items may be asked for before the
    first has come. One at a time, every item is a round trip: about 10 ms on a 115,200-baud
    line with 2 ms each way, where four at once keep the line busy and take about half as long.
    """

    def __init__(self, peer: Peer, first: int = 0, last: int | None = None, window: int = 1) -> None:
        self.peer, self.first, self.last, self.window = peer, first, last, max(1, window)

    async def run(self) -> tuple[int, list[MissionItem]]:
        peer, t = self.peer, self.peer.timing
        with peer.conn.subscription(("MISSION_COUNT", "MISSION_ACK") + ITEM_TYPES) as queue:
            count = await self._count(queue)
            first = min(self.first, count)
            end = count if self.last is None else min(self.last + 1, count)
            got: dict[int, MissionItem] = {}
            nxt = asked = first  # the first item not received yet; every one before ``asked`` was asked for
            misses = 0
            while nxt < end:
                while asked < min(nxt + self.window, end):
                    if asked not in got:
                        self._request(asked)
                    asked += 1
                msg = await next_message(queue, clock.now() + t.item_timeout)
                if msg is None:
                    misses += 1
                    if misses > t.item_retries:
                        raise TransferFailed(f"vehicle did not send item {nxt} of {count} after {misses} tries")
                    if not got and misses % 2 == 0:
                        peer.int_requests = not peer.int_requests  # maybe it only knows one kind
                    peer.stats.resends += 1
                    asked = nxt  # ask again for every item of the window still missing
                    continue
                if not peer.for_us(msg):
                    continue
                mtype = msg.get_type()
                if mtype == "MISSION_ACK":
                    if msg.type != mavlink.MAV_MISSION_ACCEPTED:
                        raise TransferFailed(f"vehicle ended the download: "
                                             f"{enum_name('MAV_MISSION_RESULT', msg.type)}")
                    continue
                if mtype == "MISSION_COUNT":
                    if msg.count != count:
                        raise TransferFailed(f"vehicle's item count changed from {count} to {msg.count}")
                    continue
                if not nxt <= msg.seq < asked or msg.seq in got:
                    continue  # a late duplicate, or a stale item of an earlier transfer
                if mtype == "MISSION_ITEM":
                    peer.int_requests = False  # it answers in the legacy form: ask that way too
                got[msg.seq] = MissionItem.from_msg(msg)
                misses = 0
                while nxt in got:
                    nxt += 1
            peer.conn.send(peer.conn.mav.mission_ack_encode(*peer.target(), mavlink.MAV_MISSION_ACCEPTED,
                                                            peer.mission_type))
            return count, [got[seq] for seq in range(first, end)]

    async def _count(self, queue: asyncio.Queue) -> int:
        peer = self.peer
        msg_out = peer.conn.mav.mission_request_list_encode(*peer.target(), peer.mission_type)
        for _ in range(peer.timing.retries + 1):
            peer.conn.send(msg_out)
            deadline = clock.now() + peer.timing.step_timeout
            while (msg := await next_message(queue, deadline)) is not None:
                if not peer.for_us(msg):
                    continue
                if msg.get_type() == "MISSION_COUNT":
                    return msg.count
                if msg.get_type() == "MISSION_ACK" and msg.type != mavlink.MAV_MISSION_ACCEPTED:
                    raise TransferFailed(f"vehicle refused the download: "
                                         f"{enum_name('MAV_MISSION_RESULT', msg.type)}")
            peer.stats.resends += 1
        raise TransferFailed(f"no MISSION_COUNT after {peer.timing.retries + 1} requests")

    def _request(self, seq: int) -> None:
        peer = self.peer
        encode = peer.conn.mav.mission_request_int_encode if peer.int_requests else peer.conn.mav.mission_request_encode
        peer.conn.send(encode(*peer.target(), seq, peer.mission_type))
