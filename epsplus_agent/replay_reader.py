"""Reading one vehicle run out of a tlog's messages: its track, its sonar sweeps counted per cell,
and the mission in force at each moment (:mod:`replay` interprets them).

Everything is gathered in a provisional frame whose dock is cell (``PROVISIONAL``, ``PROVISIONAL``),
so that every cell a run can see has a positive index before the run's extent is known.
"""
from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Iterable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .geometry import GridFrame
from .readiness import position_flags_ok
from .sonar import readings_to_cells
from .telemetry import RangeReading, Telemetry

PROVISIONAL = 1 << 20         # provisional dock index: every cell a run can see gets a positive index
_BACKWARDS_S = 1.0            # boot time jumping back more than this = a new run in the same file
_POSITIONS = ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT")
# What a replay reads; everything else in the log is skipped.
TLOG_TYPES = {*_POSITIONS, "ATTITUDE", "OBSTACLE_DISTANCE", "DISTANCE_SENSOR", "VFR_HUD", "MISSION_COUNT",
              "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_ACK", "MISSION_WRITE_PARTIAL_LIST", "MISSION_CLEAR_ALL",
              "MISSION_CURRENT", "EKF_STATUS_REPORT"}


@dataclass(frozen=True)
class TrackPoint:
    t: float                   # vehicle time, s since boot
    north: float               # metres from the dock
    east: float
    speed: float               # horizontal speed the vehicle reported, m/s
    commanded: float | None    # speed the active mission item commands
    groundspeed: float | None  # latest VFR_HUD groundspeed


# -- missions -----------------------------------------------------------------------------
@dataclass
class Missions:
    """The mission the vehicle flies: uploads (or read-backs) take effect when accepted.

    A partial write (MISSION_WRITE_PARTIAL_LIST) replaces its items over the mission in force, and
    a read-back may start at any item (the agent reads back only what it wrote): both leave the
    items before their first one as they were. A read-back that stops short of the last item
    (the one after a partial write) changes nothing: the write's own ACK already did.
    """

    active: dict[int, object] = field(default_factory=dict)
    current: int | None = None
    speeds: set[float] = field(default_factory=set)
    _pending: dict[int, object] | None = None
    _count: int = 0                      # after MISSION_COUNT: the item count
    _span: tuple[int, int] | None = None  # after MISSION_WRITE_PARTIAL_LIST: the items it replaces

    def feed(self, msg) -> None:
        kind = msg.get_type()
        if getattr(msg, "mission_type", 0) != mavlink.MAV_MISSION_TYPE_MISSION:
            return
        if kind == "MISSION_COUNT":
            self._pending, self._count, self._span = {}, msg.count, None
        elif kind == "MISSION_WRITE_PARTIAL_LIST":
            self._pending, self._span = {}, (msg.start_index, msg.end_index)
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM") and self._pending is not None:
            self._pending[msg.seq] = msg
            if msg.command == mavlink.MAV_CMD_DO_CHANGE_SPEED and msg.param2 > 0:
                self.speeds.add(round(float(msg.param2), 3))
        elif kind == "MISSION_ACK" and msg.type == mavlink.MAV_MISSION_ACCEPTED:
            # Error acks (out-of-sequence re-sends, timeouts) do not end a transfer that later succeeds.
            self._take_pending()
        elif kind == "MISSION_CLEAR_ALL":
            self.active = {}
        elif kind == "MISSION_CURRENT":
            self.current = msg.seq

    def _take_pending(self) -> None:
        """A transfer ended: if none of its items is missing, they are in force now. A partial
        write replaces items start..end and keeps the rest; after MISSION_COUNT the transfer is
        items first..count-1 (an upload from 0, or a read-back from any item), and the items
        before its first one stay as they were."""
        got = self._pending
        if not got:
            if got is not None and self._span is None and self._count == 0:
                self.active, self._pending = {}, None  # an empty upload clears the mission
            return
        first, last = self._span or (min(got), self._count - 1)
        if set(got) != set(range(first, last + 1)):
            return
        after = {seq: item for seq, item in self.active.items() if seq > last} if self._span else {}
        kept = {seq: item for seq, item in self.active.items() if seq < first}
        self.active, self._pending = {**kept, **got, **after}, None

    def commanded_speed(self) -> float | None:
        if self.current is None:
            return None
        for seq in range(min(self.current, max(self.active, default=-1)), -1, -1):
            item = self.active.get(seq)
            if item is not None and item.command == mavlink.MAV_CMD_DO_CHANGE_SPEED and item.param2 > 0:
                return float(item.param2)
        return None


# -- streaming collection -------------------------------------------------------------------
@dataclass
class Run:
    """Everything gathered from one run, in the provisional frame (dock at (PROVISIONAL, PROVISIONAL))."""

    frame: GridFrame
    tolerance_m: float
    telemetry: Telemetry = field(default_factory=Telemetry)
    missions: Missions = field(default_factory=Missions)
    track: list[TrackPoint] = field(default_factory=list)
    free: Counter = field(default_factory=Counter)
    hits: Counter = field(default_factory=Counter)
    groundspeed: float | None = None
    _waiting: deque[list[RangeReading]] = field(default_factory=deque)
    _last_sweep: int | None = None
    _sweep_source: str | None = None  # OBSTACLE_DISTANCE wins over DISTANCE_SENSOR once seen
    positioned: bool = True           # the EKF has a position (False until it says so, in logs that tell)

    def feed(self, msg) -> None:
        kind = msg.get_type()
        self.missions.feed(msg)
        if kind == "EKF_STATUS_REPORT":
            self.positioned = position_flags_ok(msg.flags)
        if not self.positioned and kind in (*_POSITIONS, "OBSTACLE_DISTANCE", "DISTANCE_SENSOR"):
            return  # before the EKF has a position, a position is not one (ArduSub: lat 0, lon 0)
        if kind == "VFR_HUD":
            self.groundspeed = float(msg.groundspeed)
        before = self.telemetry.pose
        readings = self.telemetry.ingest(msg)
        if readings:
            self._queue(kind, readings)
        pose = self.telemetry.pose
        if pose is not None and pose is not before:
            vx, vy = (msg.vx, msg.vy) if kind == "LOCAL_POSITION_NED" else (msg.vx / 100.0, msg.vy / 100.0)
            self.track.append(TrackPoint(pose.t, pose.north, pose.east, math.hypot(vx, vy),
                                         self.missions.commanded_speed(), self.groundspeed))
        while self._waiting and self._due(self._waiting[0][0]):
            self._vote(self._waiting.popleft())

    def _due(self, reading: RangeReading) -> bool:
        """Placeable now, or never will be (no heading came within the age limit): vote or drop."""
        pose = self.telemetry.pose
        return self.telemetry.placeable(reading) or (pose is not None and pose.t > reading.t + self.telemetry.max_age_s)

    def _queue(self, kind: str, readings: list[RangeReading]) -> None:
        if kind == "OBSTACLE_DISTANCE" and self._sweep_source != kind:
            self._sweep_source = kind
            self.free.clear()
            self.hits.clear()
            self._waiting.clear()
        elif kind == "DISTANCE_SENSOR" and self._sweep_source == "OBSTACLE_DISTANCE":
            return
        self._waiting.append(readings)

    def _vote(self, readings: list[RangeReading]) -> None:
        """Count one sweep, placed where the vehicle was and heading as it was at its instant."""
        placed = self.telemetry.place(readings[0])
        if placed is None:
            return
        pose, bearing = placed
        step = self.frame.cell_m / 10
        key = hash((round(pose.north / step), round(pose.east / step), round(bearing),
                    tuple([(r.bearing_deg, r.distance_m) for r in readings])))
        if key == self._last_sweep:
            return  # the same sweep from the same place (the vehicle at rest): no new evidence
        self._last_sweep = key
        obs = readings_to_cells(readings, self.telemetry.place, self.frame, (2 * PROVISIONAL, 2 * PROVISIONAL), self.tolerance_m)
        self.free.update(obs.free)
        self.hits.update(obs.obstacles)

    def finish(self) -> None:
        while self._waiting:
            self._vote(self._waiting.popleft())


def _position_time(msg) -> float | None:
    return msg.time_boot_ms / 1000.0 if msg.get_type() in _POSITIONS else None


def collect(messages: Iterable, cell_m: float = 1.0, tolerance_m: float = 0.05) -> tuple[Run, int]:
    """Feed messages in log order; returns the last run and how many runs there were."""
    frame = GridFrame((PROVISIONAL, PROVISIONAL), cell_m)
    messages = list(messages)
    # a log that reports the EKF is believed only once the EKF has a position; older logs, all along
    gated = any(m.get_type() == "EKF_STATUS_REPORT" for m in messages)
    run, runs, last_t = Run(frame, tolerance_m, positioned=not gated), 0, None
    for msg in messages:
        t = _position_time(msg)
        if t is not None:
            if last_t is None:
                runs = 1
            elif t < last_t - _BACKWARDS_S:
                run, runs = Run(frame, tolerance_m, positioned=not gated), runs + 1
            last_t = t
        run.feed(msg)
    run.finish()
    return run, runs
