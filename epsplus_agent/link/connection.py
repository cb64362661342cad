"""An asyncio MAVLink 2 connection to one vehicle, built on pymavlink.

Why this shape: pymavlink does the framing, CRC, signing and the many connection kinds
(tcp, tcpin, udpin, udpout, serial); this module adds what an unattended companion agent needs on
top — reading without blocking the event loop (``loop.add_reader`` on the link's file descriptor,
non-blocking ``recv_msg``), typed delivery to several subscribers, its own heartbeat from a system
id that is not the ground station's, commands with ACK and retries, per-reason counters for what
was dropped, and a tlog of every frame in and out. Connection strings are :mod:`endpoints`'s,
the dialect and names :mod:`dialect`'s, signing keys :mod:`signing_keys`'s.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
from typing import Callable

from epsplus_agent import clock
from epsplus_agent.errors import UserError
from epsplus_agent.link.commands import Commands
from epsplus_agent.link.dialect import mavlink
from epsplus_agent.link.endpoints import ConnSpec, open_master, parse_connection_string
from epsplus_agent.link.errors import LinkError
from epsplus_agent.link.inbound import Inbound
from epsplus_agent.link.signing_keys import SignedLink, SigningTimestampStore, load_signing_key
from epsplus_agent.link.stats import LinkStats
from epsplus_agent.link.stream import StreamLink
from epsplus_agent.link.subscriptions import Subscriptions
from epsplus_agent.link.validate import invalid_reason


GCS_SYSTEM_ID = 255
MAV_COMP_ID_ONBOARD_COMPUTER = 191


# ---------------------------------------------------------------- the connection

Validator = Callable[[object], "str | None"]


class MavConnection(Commands, Inbound, StreamLink, SignedLink, Subscriptions):
    """One MAVLink 2 link to one vehicle (system ``target_system``), driven by the event loop."""

    def __init__(self, master, spec: ConnSpec, *, source_system: int, source_component: int,
                 target_system: int, target_component: int, tlog, heartbeat_timeout: float,
                 require_signing: bool, signing_store: SigningTimestampStore | None,
                 validate: bool = True):
        self._master = master
        self.spec = spec
        self.source_system = source_system
        self.source_component = source_component
        self.target_system = target_system
        self.target_component = target_component
        self.tlog = tlog
        self.heartbeat_timeout = heartbeat_timeout
        self.require_signing = require_signing
        self.stats = LinkStats()
        # Default: the plausibility checks of link/validate.py (opt out with validate=False).
        self.validators: list[Validator] = [invalid_reason] if validate else []
        self.last_heartbeat = None  # the vehicle's last HEARTBEAT message
        self._last_heartbeat_at: float | None = None
        self._subs: dict[str | None, list[asyncio.Queue]] = {}
        self._loop = asyncio.get_running_loop()
        self._fd: int | None = None
        self._tasks: list[asyncio.Task] = []
        self._manual_control = False
        self._signing_store = signing_store
        self._badsig_seen = 0
        self._closed = False
        self._link_up = True

    # ---- opening and closing

    @classmethod
    async def open(cls, conn_str: str, *, source_system: int = 240,
                   source_component: int = MAV_COMP_ID_ONBOARD_COMPUTER, target_system: int = 1,
                   target_component: int = 1, tlog=None, signing_key: bytes | str | os.PathLike | None = None,
                   require_signing: bool = False, signing_timestamp_file: str | os.PathLike | None = None,
                   heartbeat_timeout: float = 5.0, baud: int | None = None,
                   manual_control: bool = False, heartbeat_rate: float = 1.0,
                   validate: bool = True) -> "MavConnection":
        """Open the link, start the reader and our 1 Hz heartbeat. Does not wait for the vehicle."""
        if not 1 <= source_system <= 254 or source_system == GCS_SYSTEM_ID:
            raise UserError(f"source system id {source_system} must be 1..254 (255 is the ground station's)")
        if source_system == target_system:
            raise UserError(f"source system id {source_system} equals the vehicle's system id")
        if require_signing and signing_key is None:
            raise UserError("require_signing is set but no signing key was given")
        key = load_signing_key(signing_key) if signing_key is not None else None
        spec = parse_connection_string(conn_str, baud)
        master = await asyncio.to_thread(open_master, spec, source_system, source_component)
        store = SigningTimestampStore(signing_timestamp_file) if signing_timestamp_file else None
        conn = cls(master, spec, source_system=source_system, source_component=source_component,
                   target_system=target_system, target_component=target_component, tlog=tlog,
                   heartbeat_timeout=heartbeat_timeout, require_signing=require_signing,
                   signing_store=store, validate=validate)
        if key is not None:
            conn._setup_signing(key)
        conn._start(heartbeat_rate)
        conn._manual_control = manual_control
        return conn

    def _start(self, heartbeat_rate: float) -> None:
        self._master.mav.set_send_callback(self._on_sent)
        self._patch_stream_eof()
        self._read_in_chunks()
        self._watch_fd()
        self._tasks.append(asyncio.create_task(self._heartbeat_loop(1.0 / heartbeat_rate)))
        self._tasks.append(asyncio.create_task(self._housekeeping_loop()))

    async def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        self._unwatch_fd()
        self._save_signing_timestamp()
        if self.tlog is not None:
            self.tlog.flush()
        with contextlib.suppress(Exception):
            self._master.close()

    async def __aenter__(self) -> "MavConnection":
        return self

    async def __aexit__(self, *exc) -> None:
        await self.close()

    # ---- public state

    @property
    def mav(self):
        """The pymavlink MAVLink object, for its ``*_encode`` message builders."""
        return self._master.mav

    @property
    def seconds_since_heartbeat(self) -> float:
        if self._last_heartbeat_at is None:
            return math.inf
        return clock.now() - self._last_heartbeat_at

    @property
    def vehicle_alive(self) -> bool:
        return self.seconds_since_heartbeat < self.heartbeat_timeout

    @property
    def armed(self) -> bool:
        hb = self.last_heartbeat
        return bool(hb and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self) -> int | None:
        return None if self.last_heartbeat is None else self.last_heartbeat.custom_mode

    @property
    def signing_counts(self) -> dict[str, int]:
        s = self._master.mav.signing
        return {"good": s.goodsig_count, "bad": s.badsig_count, "unsigned_accepted": s.unsigned_count,
                "rejected": s.reject_count}

    def set_manual_control(self, enabled: bool) -> None:
        """Send neutral MANUAL_CONTROL at the heartbeat rate (keeps FS_PILOT_INPUT quiet)."""
        self._manual_control = enabled

    async def wait_heartbeat(self, timeout: float = 10.0):
        """Wait for the vehicle's HEARTBEAT; a clear LinkError if none comes."""
        if self.vehicle_alive and self.last_heartbeat is not None:
            return self.last_heartbeat
        msg = await self.recv_match("HEARTBEAT", self._is_vehicle_heartbeat, timeout)
        if msg is None:
            raise LinkError(f"no heartbeat from the vehicle (system {self.target_system}) on "
                            f"{self.spec.device} after {timeout:g} s")
        return msg

    # ---- sending

    def send(self, msg) -> None:
        """Send a pymavlink message object (build it with ``conn.mav.<name>_encode``)."""
        if self._closed:
            raise LinkError(f"link {self.spec.device} is closed")
        self._master.mav.send(msg)

    # ---- reading (runs in event-loop callbacks; never blocks)

    def _watch_fd(self) -> None:
        fd = getattr(self._master, "fd", None)
        if fd == self._fd:
            return
        self._unwatch_fd()
        if fd is None:
            self._tasks.append(asyncio.create_task(self._poll_loop()))
            return
        self._fd = fd
        self._loop.add_reader(fd, self._on_readable)

    def _unwatch_fd(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(Exception):
                self._loop.remove_reader(self._fd)
            self._fd = None

    async def _poll_loop(self) -> None:
        """Fallback for links without a selectable descriptor (e.g. serial on Windows)."""
        while True:
            self._on_readable()
            await asyncio.sleep(0.005)

    def _on_readable(self) -> None:
        if self._closed:
            return
        self._fresh_read()
        for _ in range(512):  # bounded so a flood cannot starve the loop
            try:
                msg = self._master.recv_msg()
            except (OSError, ConnectionError) as exc:
                self._stream_lost(str(exc))
                return
            except Exception:  # hostile input must never take the reader down
                self._bad_frame()
                continue
            if msg is None:
                break
            try:
                self._handle(msg)
            except Exception:
                self._bad_frame()
        else:
            # The budget ran out with frames still parsed-but-unread in pymavlink's buffer; the
            # descriptor will not wake us for those if the peer falls silent, so come back.
            self._loop.call_soon(self._on_readable)
        self._check_stream_eof()
        self._watch_fd()

    def _on_sent(self, msg) -> None:
        self.stats.sent += 1
        if self.tlog is not None:
            self.tlog.write(bytes(msg.get_msgbuf()))

    # ---- periodic work

    async def _heartbeat_loop(self, period: float) -> None:
        while True:
            self.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID,
                                                0, 0, mavlink.MAV_STATE_ACTIVE))
            if self._manual_control:
                self.send(self.mav.manual_control_encode(self.target_system, 0, 0, 500, 0, 0))
            await asyncio.sleep(period)

    async def _housekeeping_loop(self) -> None:
        """Flush the tlog twice a second (a crash loses < 1 s) and persist the signing clock."""
        ticks = 0
        while True:
            await asyncio.sleep(0.5)
            ticks += 1
            if self.tlog is not None:
                self.tlog.flush()
            if ticks % 10 == 0:
                self._save_signing_timestamp()
