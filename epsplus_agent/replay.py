"""Replay a mission from its tlog alone: track, sonar map, trips and segment kinds.

Why: the tlog is the one file every run leaves behind and the usual tools read, so the
paper-style figure must be recoverable from it without the planner's own files. Everything
comes from what the vehicle reported and what the agent uploaded:

* the track: the vehicle's positions through :class:`Telemetry` (dock = first position, so the
  local origin is the dock cell centre, as everywhere else);
* obstacles: every sonar sweep (OBSTACLE_DISTANCE; DISTANCE_SENSOR only in logs without it),
  placed at the pose and heading of its instant, through :func:`readings_to_cells`, counted per
  cell; repeats of one sweep from one spot (at rest) count once. Pose and yaw
  error and centimetre quantisation make a ray graze an obstacle's corner now and then (a free
  vote for an obstacle) or blame the free cell beside it (a stray hit), so a cell is an obstacle
  only if it was hit at least as often as it was seen free, and never if the vehicle was in it;
* coverage vs transit: the speed the active mission commands (the last ``DO_CHANGE_SPEED`` at or
  before ``MISSION_CURRENT``), else VFR_HUD groundspeed, else the reported track speed, split
  halfway between the coverage and transit speeds;
* trips: a trip ends at each stay at the dock (reached at transit speed, then at rest there).
  A transit stretch that ends at the dock is a retreat; other transit stretches are advances.

A tlog holding several runs (the writer appends) is replayed from its last run: vehicle boot
time going backwards marks a new one.
"""
from __future__ import annotations

import math
import os
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Iterable

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .errors import UserError
from .geometry import Cell, GridFrame
from .readiness import position_flags_ok
from .sonar import readings_to_cells
from .telemetry import RangeReading, Telemetry
from .tlog import read_tlog

DEFAULT_SPEEDS = (0.5, 1.0)   # coverage, transit (m/s): the agent's defaults
REST_MPS = 0.1                # slower than this counts as holding still
_K = 1 << 20                  # provisional dock index: every cell a run can see gets a positive index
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


@dataclass(frozen=True)
class Replay:
    """A run as the tlog tells it, on a grid just large enough for everything seen and flown."""

    shape: tuple[int, int]
    dock: Cell
    cell_m: float
    obstacles: np.ndarray      # bool (rows, cols)
    seen_free: np.ndarray      # bool: seen free by the sonar or flown through
    covered: np.ndarray        # bool: flown through at coverage speed
    track: list[TrackPoint]
    segments: list[str]        # per track point: coverage / advance / retreat
    steps: list[dict]          # one per cell entered, for plot.plot_trajectory
    trips: int
    path_length_m: float
    runs: int                  # runs found in the file (the last one is replayed)

    @property
    def coverage_ratio(self) -> float:
        return float((self.covered & self.seen_free).sum() / max(int(self.seen_free.sum()), 1))

    def title(self, name: str) -> str:
        return (f"{name}: {self.trips} trips, {self.path_length_m:.0f} m, "
                f"{100 * self.coverage_ratio:.0f}% of seen free cells covered")


# -- missions -----------------------------------------------------------------------------
@dataclass
class _Missions:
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
class _Run:
    """Everything gathered from one run, in the provisional frame (dock at (_K, _K))."""

    frame: GridFrame
    tolerance_m: float
    telemetry: Telemetry = field(default_factory=Telemetry)
    missions: _Missions = field(default_factory=_Missions)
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
        obs = readings_to_cells(readings, self.telemetry.place, self.frame, (2 * _K, 2 * _K), self.tolerance_m)
        self.free.update(obs.free)
        self.hits.update(obs.obstacles)

    def finish(self) -> None:
        while self._waiting:
            self._vote(self._waiting.popleft())


def _position_time(msg) -> float | None:
    return msg.time_boot_ms / 1000.0 if msg.get_type() in _POSITIONS else None


def collect(messages: Iterable, cell_m: float = 1.0, tolerance_m: float = 0.05) -> tuple[_Run, int]:
    """Feed messages in log order; returns the last run and how many runs there were."""
    frame = GridFrame((_K, _K), cell_m)
    messages = list(messages)
    # a log that reports the EKF is believed only once the EKF has a position; older logs, all along
    gated = any(m.get_type() == "EKF_STATUS_REPORT" for m in messages)
    run, runs, last_t = _Run(frame, tolerance_m, positioned=not gated), 0, None
    for msg in messages:
        t = _position_time(msg)
        if t is not None:
            if last_t is None:
                runs = 1
            elif t < last_t - _BACKWARDS_S:
                run, runs = _Run(frame, tolerance_m, positioned=not gated), runs + 1
            last_t = t
        run.feed(msg)
    run.finish()
    return run, runs


# -- interpretation -------------------------------------------------------------------------
def _threshold(speeds: set[float]) -> float:
    lo, hi = (min(speeds), max(speeds)) if len(speeds) >= 2 else DEFAULT_SPEEDS
    return 0.5 * (lo + hi)


def _is_coverage(p: TrackPoint, threshold: float) -> bool:
    speed = p.commanded if p.commanded is not None else p.groundspeed if p.groundspeed is not None else p.speed
    return speed < threshold


def _stays(cells: list[Cell], covering: list[bool], track: list[TrackPoint], dock: Cell) -> list[tuple[int, int]]:
    """[start, end) index ranges of stays at the dock: the start, and every arrival at transit
    speed that comes to rest there (a coverage row passing through the dock cell is no stay)."""
    stays, i, n = [], 0, len(cells)
    while i < n:
        if cells[i] != dock:
            i += 1
            continue
        j = i
        while j < n and cells[j] == dock:
            j += 1
        rests = any(p.speed < REST_MPS for p in track[i:j])
        if i == 0 or (not covering[i] and rests):
            stays.append((i, j))
        i = j
    return stays


def _label(cells: list[Cell], covering: list[bool], track: list[TrackPoint], dock: Cell,
           stays: list[tuple[int, int]]) -> list[str]:
    """Segment kind per track point (see the module docstring)."""
    n = len(cells)
    starts = {a for a, _ in stays}
    in_stay = [False] * n
    for a, b in stays:
        for k in range(a + 1, b):
            in_stay[k] = True   # the first point of a stay still ends the stretch that led there
    labels = ["coverage" if c else "advance" for c in covering]
    i = 0
    while i < n:
        if in_stay[i]:
            labels[i] = labels[i - 1]
            i += 1
            continue
        j = i + 1
        while j < n and not in_stay[j] and covering[j] == covering[i] and j - 1 not in starts:
            j += 1
        if not covering[i] and cells[j - 1] == dock:
            start = i
            if i == 0 or in_stay[i - 1] or i - 1 in starts:
                # out from the dock and straight back: the way out is the advance
                start = max(range(i, j), key=lambda k: math.hypot(track[k].north, track[k].east))
            for k in range(start, j):
                labels[k] = "retreat"
        i = j
    return labels


def _trips(stays: list[tuple[int, int]], n: int) -> int:
    """Departures from a stay that the track follows out of it."""
    return sum(1 for _, b in stays if b < n)


@dataclass(frozen=True)
class _Maps:
    origin: Cell        # provisional index of the replay grid's (0, 0)
    shape: tuple[int, int]
    obstacles: np.ndarray
    seen_free: np.ndarray
    covered: np.ndarray

    def cell(self, provisional: Cell) -> Cell:
        return provisional[0] - self.origin[0], provisional[1] - self.origin[1]


def _maps(run: _Run, cells: list[Cell], covering: list[bool]) -> _Maps:
    """The grid just holding every cell seen or flown, and what each cell was found to be."""
    every = [*run.free, *run.hits, *cells]
    r0, c0 = min(c[0] for c in every), min(c[1] for c in every)
    shape = (max(c[0] for c in every) - r0 + 1, max(c[1] for c in every) - c0 + 1)
    maps = _Maps((r0, c0), shape, *(np.zeros(shape, dtype=bool) for _ in range(3)))
    flown = set(cells)
    for cell, hits in run.hits.items():
        if hits >= run.free.get(cell, 0) and cell not in flown:
            maps.obstacles[maps.cell(cell)] = True
    for cell in run.free:
        maps.seen_free[maps.cell(cell)] = not maps.obstacles[maps.cell(cell)]
    for cell, cov, p in zip(cells, covering, run.track):
        maps.seen_free[maps.cell(cell)] = True
        if cov and p.speed >= REST_MPS:  # holding still (before the first mission, say) covers nothing
            maps.covered[maps.cell(cell)] = True
    return maps


def _steps(cells: list[Cell], labels: list[str], maps: _Maps) -> list[dict]:
    """One step per cell entered (the track sampled at every cell change), for plot_trajectory."""
    out = []
    for k, cell in enumerate(cells):
        if k == 0 or cell != cells[k - 1]:
            c = maps.cell(cell)
            out.append({"cell": list(c), "segment": labels[k] if k else "advance", "covers": bool(maps.covered[c])})
    return out


def build(run: _Run, runs: int = 1) -> Replay:
    """Interpret one collected run: grid, obstacles, segments, trips and plot steps."""
    if not run.track:
        raise ValueError("no positions to replay")
    dock = run.frame.dock
    cells = [run.frame.local_to_cell(p.north, p.east) for p in run.track]
    threshold = _threshold(run.missions.speeds)
    covering = [_is_coverage(p, threshold) for p in run.track]
    stays = _stays(cells, covering, run.track, dock)
    labels = _label(cells, covering, run.track, dock, stays)
    maps = _maps(run, cells, covering)
    length = sum(math.hypot(b.north - a.north, b.east - a.east) for a, b in zip(run.track, run.track[1:]))
    return Replay(maps.shape, maps.cell(dock), run.frame.cell_m, maps.obstacles, maps.seen_free, maps.covered,
                  run.track, labels, _steps(cells, labels, maps), _trips(stays, len(cells)), length, runs)


def replay_messages(messages: Iterable, cell_m: float = 1.0, tolerance_m: float = 0.05) -> Replay:
    run, runs = collect(messages, cell_m, tolerance_m)
    return build(run, runs)


def replay_tlog(path: str | os.PathLike, cell_m: float = 1.0, tolerance_m: float = 0.05) -> Replay:
    """Replay a tlog; a missing file or one without vehicle positions is a :class:`UserError`."""
    try:
        run, runs = collect((msg for _t, msg in read_tlog(path, TLOG_TYPES)), cell_m, tolerance_m)
    except OSError as exc:
        raise UserError(f"cannot read tlog {path}: {exc.strerror}") from None
    if not run.track:
        raise UserError(f"{path} is not a tlog of a vehicle run: no LOCAL_POSITION_NED or "
                        f"GLOBAL_POSITION_INT in it")
    return build(run, runs)

