"""MAVLink in -> what the agent knows: the vehicle's pose and track, and the cells its sonar saw.

The first part of the agent's data flow (perception -> gauge -> legs -> takeover -> execution).
Every message the vehicle sends comes here. Nothing positional is believed before the EKF has a
position (:mod:`readiness`); after that, poses go to the odometer and the track (the cells the
vehicle entered: what coverage *is*, :mod:`track`), battery readings to the gauge, and sonar
sweeps, placed at the pose and heading of their own instant, add to the mission's evidence
(:mod:`evidence`), whose verdicts become planner observations.
"""
from __future__ import annotations

import asyncio
import math
from collections import deque
from typing import Callable

from . import clock
from .geometry import Cell, GridFrame
from .options import AgentError, AgentOptions, RunStats
from .readiness import WATCHED as READINESS_MESSAGES, Readiness
from .evidence import Evidence
from .sonar import Observation, VirtualSonar, sweep_counts
from .telemetry import BatteryReading, Pose, RangeReading, Telemetry
from .track import TrackCells

# What is taken in before the vehicle's position estimate is ready: nothing positional.
_BEFORE_READY = frozenset({"ATTITUDE", "MISSION_CURRENT", "MISSION_ITEM_REACHED"})
NOTHING = Observation(frozenset(), frozenset())


class Perception:
    """Fed every message; keeps pose, odometer, track and what the sonar saw since it was taken.

    ``observe(free, obstacles)`` hands cells to the committed planner (True if an obstacle was
    new); ``on_battery(reading)`` hands battery readings on; ``segment`` is the kind of the step
    last committed, which tells the odometer whether a metre was covering or travelling.
    """

    def __init__(self, frame: GridFrame, shape: tuple[int, int], opts: AgentOptions, stats: RunStats,
                 observe: Callable[[frozenset, frozenset], bool], virtual_sonar: VirtualSonar | None = None) -> None:
        self.frame, self.shape, self.opts, self.stats = frame, shape, opts, stats
        self.observe = observe
        self.virtual_sonar = virtual_sonar
        self.on_battery: Callable[[BatteryReading], None] = lambda reading: None
        self.telemetry = Telemetry()
        self.readiness = Readiness()
        self.track_cells = TrackCells(frame, shape)
        self.evidence = Evidence(shape)   # every sweep's echoes and passes, cell by cell
        self.track: deque[tuple[float, float, float]] = deque(maxlen=4096)  # north, east, odometer
        self.segment = "coverage"
        self.pending = NOTHING     # seen since it was last taken (a new leg was planned)
        self.new_obstacle = False  # an obstacle the planner did not know: re-plan
        self.swept = False         # a sweep was used since expect_sweep()
        self.pose_event = asyncio.Event()
        self._last_pose: Pose | None = None
        self._last_battery: BatteryReading | None = None
        self._unplaced: deque[list[RangeReading]] = deque(maxlen=50)
        self._swept_at: tuple[float, float, float] | None = None

    # -- in -----------------------------------------------------------------------------------
    def on_message(self, msg) -> None:
        kind = msg.get_type()
        if kind in READINESS_MESSAGES and self.readiness.feed(msg):
            self.pose_event.set()
        if not self.readiness.ready and kind not in _BEFORE_READY:
            self.telemetry.dropped["before the position estimate"] += 1
            return  # dock, odometer and battery model learn nothing from before it
        readings = self.telemetry.ingest(msg)
        if kind == "BATTERY_STATUS" or kind == "SYS_STATUS":
            self._battery()
        if kind in ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"):
            self._on_pose()
            if self.virtual_sonar is not None and self.telemetry.pose is not None:
                readings = self.virtual_sonar.sweep(self.telemetry.pose)
        if readings and (self.virtual_sonar is None or kind != "OBSTACLE_DISTANCE"):
            self._unplaced.append(readings)
        while self._unplaced and self.telemetry.placeable(self._unplaced[0][0]):
            self._use_sweep(self._unplaced.popleft())

    def _battery(self) -> None:
        reading = self.telemetry.battery
        if reading is None or reading is self._last_battery:
            return  # (SYS_STATUS repeats the battery only when there is no BATTERY_STATUS)
        self._last_battery = reading
        self.on_battery(reading)

    def _use_sweep(self, sweep: list[RangeReading]) -> None:
        """Map one sweep, placed at the pose and heading of its own instant.

        A sweep often arrives before the pose of the same instant; placing it at the older pose
        would put every echo a sample's worth of travel off, and echoes a few centimetres off
        mark free cells as obstacles. Sweeps from (nearly) the same place and heading as the
        last one used teach nothing new and are skipped: that is most of the sensing cost.
        """
        placed = self.telemetry.place(sweep[0])
        if placed is None:
            return
        pose, bearing = placed
        if len(sweep) == 1:  # one beam (DISTANCE_SENSOR): cheap, and no stand-in for a sweep
            self._on_readings(sweep)
            return
        if self._swept_at is not None:
            n, e, b = self._swept_at
            if math.hypot(pose.north - n, pose.east - e) < self.opts.resweep_m and abs((bearing - b + 180) % 360 - 180) < 10:
                return
        self._swept_at = (pose.north, pose.east, bearing)
        self._on_readings(sweep)

    def _on_readings(self, readings: list[RangeReading]) -> None:
        obs = self.evidence.add(*sweep_counts(readings, self.telemetry.place, self.frame, self.opts.sonar_tolerance_m))
        if not obs.free and not obs.obstacles:
            return
        if self.observe(obs.free, obs.obstacles):
            self.new_obstacle = True
        self.pending = Observation(self.pending.free | obs.free, self.pending.obstacles | obs.obstacles)
        self.swept = True

    def _on_pose(self) -> None:
        pose = self.telemetry.pose
        if pose is None:
            return
        if self._last_pose is not None:
            d = math.hypot(pose.north - self._last_pose.north, pose.east - self._last_pose.east)
            if self.segment == "coverage":
                self.stats.coverage_m += d
            else:
                self.stats.travel_m += d
        self._last_pose = pose
        self.track_cells.add(pose.north, pose.east)
        self.track.append((pose.north, pose.east, self.stats.odometer_m))
        self.pose_event.set()

    # -- what it knows --------------------------------------------------------------------------
    @property
    def pose(self) -> Pose | None:
        return self.telemetry.pose

    def vehicle_time(self) -> float:
        """The vehicle's own clock (boot time of its latest pose): what stalls and holds count in."""
        pose = self.telemetry.pose
        return pose.t if pose else 0.0

    def moving(self) -> bool:
        pose = self.telemetry.pose
        return pose is not None and pose.speed > 0.05

    def near(self, cell: Cell, within: float | None = None) -> bool:
        """Is the vehicle within ``within`` (default: ``reach_m``) of ``cell``'s centre?"""
        pose = self.telemetry.pose
        if pose is None:
            return False
        north, east = self.frame.cell_to_local(cell)
        return math.hypot(pose.north - north, pose.east - east) <= (within or self.opts.reach_m)

    def battery_pct(self) -> float | None:
        b = self.telemetry.battery
        return None if b is None else b.remaining_pct

    def take_pending(self) -> Observation:
        """What the sonar saw since the last call (a new leg starts from the committed state)."""
        seen, self.pending = self.pending, NOTHING
        return seen

    def expect_sweep(self) -> None:
        """Take the next sweep even if the vehicle has not moved, and note when it is used."""
        self.swept = False
        self._swept_at = None

    # -- waiting ----------------------------------------------------------------------------------
    async def wait_for(self, cond: Callable[[], bool], timeout_s: float, what: str, quiet: bool = False) -> None:
        """Wait until ``cond()``, looking again at every new pose (and at least every 0.5 s);
        after ``timeout_s`` seconds AgentError(what), or just return if ``quiet``."""
        deadline = clock.now() + timeout_s
        while not cond():
            if clock.now() > deadline:
                if quiet:
                    return
                raise AgentError(f"{what} after {timeout_s:.0f} s")
            self.pose_event.clear()
            try:
                await asyncio.wait_for(self.pose_event.wait(), timeout=0.5)
            except asyncio.TimeoutError:
                pass

    async def next_pose(self, timeout_s: float = 0.5) -> bool:
        """Wait for the next pose; False if none came within ``timeout_s``."""
        self.pose_event.clear()
        try:
            await asyncio.wait_for(self.pose_event.wait(), timeout=timeout_s)
        except asyncio.TimeoutError:
            return False
        return True


def pose_list(pose: Pose | None) -> list[float] | None:
    """A pose for the event log: north, east to the centimetre."""
    return None if pose is None else [round(pose.north, 2), round(pose.east, 2)]
