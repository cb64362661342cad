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
from dataclasses import dataclass
from typing import Iterable

import numpy as np

from .errors import UserError
from .geometry import Cell
from .replay_reader import TLOG_TYPES, Run, TrackPoint, collect
from .tlog import read_tlog

DEFAULT_SPEEDS = (0.5, 1.0)   # coverage, transit (m/s): the agent's defaults
REST_MPS = 0.1                # slower than this counts as holding still


@dataclass(frozen=True)
class Replay:
    """A run as the tlog tells it, on a grid just large enough for everything seen and flown."""

    shape: tuple[int, int]
    dock: Cell
    cell_m: float
    obstacles: np.ndarray      # bool (rows, cols)
    seen_free: np.ndarray      # bool: seen free by the sonar or flown through
    covered: np.ndarray        # bool: flown through at coverage speed
    entered: np.ndarray        # bool: a reported position in it, at any speed (as summary.json counts)
    track: list[TrackPoint]
    segments: list[str]        # per track point: coverage / advance / retreat
    steps: list[dict]          # one per cell entered, for plot.plot_trajectory
    trips: int
    path_length_m: float
    runs: int                  # runs found in the file (the last one is replayed)

    @property
    def coverage_ratio(self) -> float:
        return float((self.covered & self.seen_free).sum() / max(int(self.seen_free.sum()), 1))

    @property
    def entered_ratio(self) -> float:
        """Seen free cells the track entered at all: coverage as the agent's summary counts it. A
        cell crossed only on the way out or home is entered but not covered at coverage speed."""
        return float((self.entered & self.seen_free).sum() / max(int(self.seen_free.sum()), 1))

    def title(self, name: str) -> str:
        return (f"{name}: {self.trips} trips, {self.path_length_m:.0f} m, "
                f"{100 * self.coverage_ratio:.0f}% of seen free cells covered")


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
    entered: np.ndarray

    def cell(self, provisional: Cell) -> Cell:
        return provisional[0] - self.origin[0], provisional[1] - self.origin[1]


def _maps(run: Run, cells: list[Cell], covering: list[bool]) -> _Maps:
    """The grid just holding every cell seen or flown, and what each cell was found to be."""
    every = [*run.free, *run.hits, *cells]
    r0, c0 = min(c[0] for c in every), min(c[1] for c in every)
    shape = (max(c[0] for c in every) - r0 + 1, max(c[1] for c in every) - c0 + 1)
    maps = _Maps((r0, c0), shape, *(np.zeros(shape, dtype=bool) for _ in range(4)))
    flown = set(cells)
    for cell, hits in run.hits.items():
        if hits >= run.free.get(cell, 0) and cell not in flown:
            maps.obstacles[maps.cell(cell)] = True
    for cell in run.free:
        maps.seen_free[maps.cell(cell)] = not maps.obstacles[maps.cell(cell)]
    for cell, cov, p in zip(cells, covering, run.track):
        maps.seen_free[maps.cell(cell)] = maps.entered[maps.cell(cell)] = True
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


def build(run: Run, runs: int = 1) -> Replay:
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
                  maps.entered, run.track, labels, _steps(cells, labels, maps), _trips(stays, len(cells)), length, runs)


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
