"""Mission execution in AUTO: which item is current, where to steer, when an item is reached.

Like ArduPilot: the mission starts at item 1 (item 0 is home) or resumes at the current
item; a waypoint is reached within the acceptance radius (then waits its hold time,
param1); ``DO_CHANGE_SPEED`` (param2 m/s) takes effect when it becomes current; a
``NAV_LOITER_UNLIM`` holds forever; after the last item the vehicle holds there. A lat/lon of
0, 0 means "where the vehicle is when the item starts". On a straight continuation the
vehicle keeps its speed through a waypoint; where the path turns it slows to a crawl, so
it never cuts a corner.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from epsplus_agent.geometry import GeoFrame

from .mavlink import mav
from .mission_server import (MISSION_STATE_ACTIVE, MISSION_STATE_COMPLETE, MISSION_STATE_NO_MISSION,
                             MISSION_STATE_NOT_STARTED, MISSION_STATE_PAUSED, MissionItem)
from .vehicle import DynamicsConfig, Goal

Point = tuple[float, float]


@dataclass
class _Active:
    seq: int
    target: Point
    prev: Point
    reached_at: float | None = None


class Navigator:
    def __init__(self, dyn: DynamicsConfig, speed: float, geo: GeoFrame,
                 on_reached: Callable[[int], None]) -> None:
        self.dyn = dyn
        self.default_speed = speed
        self.speed = speed
        self.geo = geo
        self._on_reached = on_reached
        self.items: list[MissionItem] = []
        self.current_seq = 0
        self.started = False
        self.complete = False
        self._active: _Active | None = None
        self._hold: Point | None = None

    # ------------------------------------------------------------------ mission changes
    def set_mission(self, items: list[MissionItem], pos: Point, running: bool) -> None:
        """A new mission arrived. Keep the current item if it still exists (ArduPilot does)."""
        self.items = list(items)
        if not self.items:
            self.current_seq, self.complete, self._active = 0, False, None
            self._hold = pos
            return
        if not (1 <= self.current_seq <= len(self.items)):
            self.current_seq = 1 if not running else self.current_seq
        if running and 1 <= self.current_seq <= len(self.items):
            self.complete = False
            self._activate(self.current_seq, pos)
        elif running:
            self._finish(pos)

    def set_current(self, seq: int, pos: Point, running: bool) -> bool:
        if not self.items or not 0 <= seq <= len(self.items):
            return False
        self.current_seq = max(seq, 1)
        self.complete = False
        if running:
            self._activate(self.current_seq, pos)
        return True

    def start(self, pos: Point) -> None:
        """Entering AUTO: resume at the current item, or restart a finished mission."""
        if self.complete or not 1 <= self.current_seq <= len(self.items):
            self.current_seq = 1
        self.complete = False
        self.started = True
        self.speed = self.speed or self.default_speed
        self._activate(self.current_seq, pos)

    # ------------------------------------------------------------------ per step
    def goal(self, pos: Point) -> Goal | None:
        if self._active is None:
            hold = self._hold or pos
            return Goal(hold[0], hold[1], self.speed, 0.0)
        a = self._active
        return Goal(a.target[0], a.target[1], self.speed, self._arrive_speed(a))

    def update(self, pos: Point, now: float) -> None:
        """Advance past reached items."""
        a = self._active
        if a is None:
            return
        item = self.items[a.seq - 1]
        if item.command == mav.MAV_CMD_NAV_LOITER_UNLIM:
            return
        if a.reached_at is None:
            if math.dist(pos, a.target) > self.dyn.acceptance_m:
                return
            a.reached_at = now
        if now - a.reached_at < max(item.param1, 0.0):
            return
        self._on_reached(a.seq)
        self._advance(a.seq + 1, pos, a.target)

    def mission_state(self, auto: bool) -> int:
        if not self.items:
            return MISSION_STATE_NO_MISSION
        if self.complete:
            return MISSION_STATE_COMPLETE
        if not self.started:
            return MISSION_STATE_NOT_STARTED
        return MISSION_STATE_ACTIVE if auto else MISSION_STATE_PAUSED

    # ------------------------------------------------------------------ internals
    def _activate(self, seq: int, pos: Point) -> None:
        self._advance(seq, pos, pos)

    def _advance(self, seq: int, pos: Point, prev: Point) -> None:
        """Make ``seq`` current, running DO items on the way to the next NAV item."""
        while seq <= len(self.items) and not self.items[seq - 1].is_nav:
            self._run_do(self.items[seq - 1])
            seq += 1
        if seq > len(self.items):
            self._finish(prev)
            return
        self.current_seq = seq
        self._active = _Active(seq, self._position(self.items[seq - 1], pos), prev)

    def _finish(self, pos: Point) -> None:
        self.complete = True
        self.current_seq = len(self.items)
        self._active = None
        self._hold = pos

    def _run_do(self, item: MissionItem) -> None:
        if item.command == mav.MAV_CMD_DO_CHANGE_SPEED and item.param2 > 0:
            self.speed = min(item.param2, self.dyn.max_speed)

    def _position(self, item: MissionItem, here: Point) -> Point:
        if item.is_local:
            return item.x / 1e4, item.y / 1e4
        if item.x == 0 and item.y == 0:
            return here
        return self.geo.to_local(item.x / 1e7, item.y / 1e7)

    def _arrive_speed(self, a: _Active) -> float:
        """Keep cruising through a waypoint the path goes straight on from; crawl at a turn."""
        item = self.items[a.seq - 1]
        if item.command != mav.MAV_CMD_NAV_WAYPOINT or item.param1 > 0:
            return 0.0
        nxt = next((it for it in self.items[a.seq:] if it.is_nav), None)
        if nxt is None or nxt.command != mav.MAV_CMD_NAV_WAYPOINT:
            return 0.0
        if any(it.command == mav.MAV_CMD_DO_CHANGE_SPEED for it in self.items[a.seq:nxt.seq - 1]):
            return min(self.dyn.corner_speed, self.speed)
        nxt_pos = self._position(nxt, a.target)
        v1 = (a.target[0] - a.prev[0], a.target[1] - a.prev[1])
        v2 = (nxt_pos[0] - a.target[0], nxt_pos[1] - a.target[1])
        n1, n2 = math.hypot(*v1), math.hypot(*v2)
        if n1 < 1e-6 or n2 < 1e-6:
            return min(self.dyn.corner_speed, self.speed)
        cos = (v1[0] * v2[0] + v1[1] * v2[1]) / (n1 * n2)
        if cos >= math.cos(math.radians(self.dyn.straight_deg)):
            return self.speed
        return min(self.dyn.corner_speed, self.speed)
