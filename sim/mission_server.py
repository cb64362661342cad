"""The vehicle side of the MAVLink mission micro-service (mission type 0), as ArduPilot runs it.

Upload: ``MISSION_COUNT`` -> the vehicle requests each item (legacy ``MISSION_REQUEST`` by
default, as ArduSub does; ``MISSION_REQUEST_INT`` if configured), accepting ``MISSION_ITEM_INT``
or ``MISSION_ITEM`` answers; it re-requests after ``retry_s`` of silence and cancels after
``timeout_s``. An out-of-sequence item gets ``MAV_MISSION_INVALID_SEQUENCE`` and the transfer
stays open; an invalid item ends it with the matching ``MAV_MISSION_RESULT``; a second
uploader is denied. The stored mission is replaced only when the upload completes.
Download: ``MISSION_REQUEST_LIST`` -> ``MISSION_COUNT``; ``MISSION_REQUEST_INT`` is answered
with ``MISSION_ITEM_INT`` and legacy ``MISSION_REQUEST`` with ``MISSION_ITEM``. Item 0 is
always home.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable

from .mavlink import mav

GLOBAL_FRAMES = {mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                 mav.MAV_FRAME_GLOBAL_INT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
LOCAL_FRAMES = {mav.MAV_FRAME_LOCAL_NED}
NAV_COMMANDS = {mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_NAV_LOITER_UNLIM}
DO_COMMANDS = {mav.MAV_CMD_DO_CHANGE_SPEED}
MISSION_STATE_NO_MISSION, MISSION_STATE_NOT_STARTED = 1, 2
MISSION_STATE_ACTIVE, MISSION_STATE_PAUSED, MISSION_STATE_COMPLETE = 3, 4, 5


@dataclass(frozen=True)
class MissionItem:
    """A stored item in MISSION_ITEM_INT form: x, y are degE7 (global) or metres*1e4 (local)."""

    seq: int
    frame: int
    command: int
    x: int
    y: int
    z: float
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    autocontinue: int = 1

    @property
    def is_nav(self) -> bool:
        return self.command in NAV_COMMANDS

    @property
    def is_local(self) -> bool:
        return self.frame in LOCAL_FRAMES


def item_from_message(msg) -> MissionItem:
    """MISSION_ITEM_INT or MISSION_ITEM (float degrees / metres) -> MissionItem."""
    x, y = msg.x, msg.y
    if msg.get_type() == "MISSION_ITEM":
        scale = 1e4 if msg.frame in LOCAL_FRAMES else 1e7
        x, y = _to_int(x, scale), _to_int(y, scale)
    return MissionItem(msg.seq, msg.frame, msg.command, x, y, msg.z, msg.param1, msg.param2,
                       msg.param3, msg.param4, msg.autocontinue)


def _to_int(v: float, scale: float) -> int:
    if not math.isfinite(v):
        return 2 ** 31 - 1  # fails range validation below
    return max(min(round(v * scale), 2 ** 31 - 1), -(2 ** 31))


def validate(item: MissionItem) -> int:
    """MAV_MISSION_ACCEPTED or the MAV_MISSION_RESULT error that rejects this item."""
    if item.seq == 0:
        return mav.MAV_MISSION_ACCEPTED  # home: overwritten anyway
    if item.command not in NAV_COMMANDS | DO_COMMANDS:
        return mav.MAV_MISSION_UNSUPPORTED
    if item.command in DO_COMMANDS:
        return mav.MAV_MISSION_ACCEPTED
    if item.frame not in GLOBAL_FRAMES | LOCAL_FRAMES:
        return mav.MAV_MISSION_UNSUPPORTED_FRAME
    if item.frame in GLOBAL_FRAMES:
        if not -90e7 <= item.x <= 90e7:
            return mav.MAV_MISSION_INVALID_PARAM5_X
        if not -180e7 <= item.y <= 180e7:
            return mav.MAV_MISSION_INVALID_PARAM6_Y
    if not math.isfinite(item.z):
        return mav.MAV_MISSION_INVALID_PARAM7
    return mav.MAV_MISSION_ACCEPTED


@dataclass(frozen=True)
class MissionServerConfig:
    request_int: bool = False  # ArduSub asks with legacy MISSION_REQUEST
    capacity: int = 700  # items including home
    retry_s: float = 1.0
    timeout_s: float = 8.0
    wall_clock_timers: bool = False  # real-time mode only: retry/timeout on wall seconds


@dataclass
class _Upload:
    link: object
    sysid: int
    compid: int
    count: int
    items: list[MissionItem]
    last_rx: float
    last_tx: float

    @property
    def next_seq(self) -> int:
        return len(self.items)


Send = Callable[[object, object], None]


class MissionServer:
    """Protocol state and the stored mission. ``send(link, msg)`` replies on one link."""

    def __init__(self, cfg: MissionServerConfig, send: Send, home_item: Callable[[], MissionItem],
                 statustext: Callable[[int, str], None], on_replaced: Callable[[], None]) -> None:
        self.cfg = cfg
        self._send = send
        self._home_item = home_item
        self._statustext = statustext
        self._on_replaced = on_replaced
        self.items: list[MissionItem] = []  # without home; item k here is seq k + 1
        self.upload: _Upload | None = None
        self.uploads_completed = 0

    # ------------------------------------------------------------------ queries
    @property
    def count(self) -> int:
        """Items including home, as MISSION_COUNT reports them."""
        return len(self.items) + 1

    def item(self, seq: int) -> MissionItem:
        return self._home_item() if seq == 0 else self.items[seq - 1]

    # ------------------------------------------------------------------ dispatch
    def handle(self, link, msg, now: float) -> bool:
        """Handle a mission-protocol message; False if it is not one."""
        handler = self._handlers.get(msg.get_type())
        if handler is None:
            return False
        if getattr(msg, "target_system", 1) not in (0, 1):
            return True
        handler(self, link, msg, now)
        return True

    def _ack(self, link, msg, result: int, mission_type: int = 0) -> None:
        self._send(link, mav.MAVLink_mission_ack_message(
            msg.get_srcSystem(), msg.get_srcComponent(), result, mission_type))

    # ------------------------------------------------------------------ upload
    def _on_count(self, link, msg, now: float) -> None:
        mtype = getattr(msg, "mission_type", 0)
        if mtype != mav.MAV_MISSION_TYPE_MISSION:
            self._ack(link, msg, mav.MAV_MISSION_UNSUPPORTED, mtype)
            return
        up = self.upload
        if up is not None and not self._same_peer(up, link, msg):
            self._ack(link, msg, mav.MAV_MISSION_DENIED)
            return
        if msg.count > self.cfg.capacity:
            self.upload = None
            self._ack(link, msg, mav.MAV_MISSION_NO_SPACE)
            return
        if msg.count == 0:
            self.upload = None
            self._replace([])
            self._ack(link, msg, mav.MAV_MISSION_ACCEPTED)
            return
        self.upload = _Upload(link, msg.get_srcSystem(), msg.get_srcComponent(), msg.count, [], now, now)
        self._request_next(now)

    @staticmethod
    def _same_peer(up: _Upload, link, msg) -> bool:
        return up.link is link and up.sysid == msg.get_srcSystem() and up.compid == msg.get_srcComponent()

    def _request_next(self, now: float) -> None:
        up = self.upload
        assert up is not None
        cls = mav.MAVLink_mission_request_int_message if self.cfg.request_int else mav.MAVLink_mission_request_message
        self._send(up.link, cls(up.sysid, up.compid, up.next_seq, 0))
        up.last_tx = now

    def _on_item(self, link, msg, now: float) -> None:
        up = self.upload
        if up is None or not self._same_peer(up, link, msg) or getattr(msg, "mission_type", 0) != 0:
            return  # not part of a transfer we are running
        up.last_rx = now
        if msg.seq != up.next_seq:
            self._ack(link, msg, mav.MAV_MISSION_INVALID_SEQUENCE)
            return
        item = item_from_message(msg)
        result = validate(item)
        if result != mav.MAV_MISSION_ACCEPTED:
            self.upload = None
            self._ack(link, msg, result)
            return
        up.items.append(item)
        if up.next_seq < up.count:
            self._request_next(now)
            return
        self.upload = None
        self._ack(link, msg, mav.MAV_MISSION_ACCEPTED)
        self._replace(up.items[1:])
        self.uploads_completed += 1
        self._statustext(mav.MAV_SEVERITY_INFO, "Flight plan received")

    def _replace(self, items: list[MissionItem]) -> None:
        self.items = [replace(it, seq=i + 1) for i, it in enumerate(items)]
        self._on_replaced()

    def tick(self, now: float) -> None:
        """Re-request after ``retry_s`` of silence; cancel after ``timeout_s``."""
        up = self.upload
        if up is None:
            return
        if now - up.last_rx >= self.cfg.timeout_s:
            self.upload = None
            self._send(up.link, mav.MAVLink_mission_ack_message(
                up.sysid, up.compid, mav.MAV_MISSION_OPERATION_CANCELLED, 0))
            self._statustext(mav.MAV_SEVERITY_WARNING, "Mission upload timeout")
        elif now - up.last_tx >= self.cfg.retry_s:
            self._request_next(now)

    def link_closed(self, link) -> None:
        if self.upload is not None and self.upload.link is link:
            self.upload = None

    # ------------------------------------------------------------------ download
    def _on_request_list(self, link, msg, now: float) -> None:
        mtype = getattr(msg, "mission_type", 0)
        count = self.count if mtype == mav.MAV_MISSION_TYPE_MISSION else 0
        self._send(link, mav.MAVLink_mission_count_message(
            msg.get_srcSystem(), msg.get_srcComponent(), count, mtype))

    def _on_request(self, link, msg, now: float) -> None:
        mtype = getattr(msg, "mission_type", 0)
        if mtype != mav.MAV_MISSION_TYPE_MISSION:
            self._ack(link, msg, mav.MAV_MISSION_UNSUPPORTED, mtype)
            return
        if not 0 <= msg.seq < self.count:
            self._ack(link, msg, mav.MAV_MISSION_INVALID_SEQUENCE)
            return
        it = self.item(msg.seq)
        ts, tc = msg.get_srcSystem(), msg.get_srcComponent()
        if msg.get_type() == "MISSION_REQUEST_INT":
            out = mav.MAVLink_mission_item_int_message(
                ts, tc, it.seq, it.frame, it.command, 0, it.autocontinue, it.param1, it.param2,
                it.param3, it.param4, it.x, it.y, it.z, 0)
        else:
            scale = 1e4 if it.is_local else 1e7
            out = mav.MAVLink_mission_item_message(
                ts, tc, it.seq, it.frame, it.command, 0, it.autocontinue, it.param1, it.param2,
                it.param3, it.param4, it.x / scale, it.y / scale, it.z, 0)
        self._send(link, out)

    def _on_ack(self, link, msg, now: float) -> None:
        pass  # the end of a download: nothing to release

    # ------------------------------------------------------------------ clear
    def _on_clear_all(self, link, msg, now: float) -> None:
        mtype = getattr(msg, "mission_type", 0)
        if mtype not in (mav.MAV_MISSION_TYPE_MISSION, mav.MAV_MISSION_TYPE_ALL):
            self._ack(link, msg, mav.MAV_MISSION_UNSUPPORTED, mtype)
            return
        self.upload = None
        self._replace([])
        self._ack(link, msg, mav.MAV_MISSION_ACCEPTED, mtype)

    _handlers = {
        "MISSION_COUNT": _on_count,
        "MISSION_ITEM_INT": _on_item,
        "MISSION_ITEM": _on_item,
        "MISSION_REQUEST_LIST": _on_request_list,
        "MISSION_REQUEST_INT": _on_request,
        "MISSION_REQUEST": _on_request,
        "MISSION_ACK": _on_ack,
        "MISSION_CLEAR_ALL": _on_clear_all,
    }
