"""The mission agent: runs ε*+ online and flies it as a sequence of short, safe missions.

This module is the supervisor; the work is done by parts, one job each, in the order the data
flows::

    perception.py   MAVLink in -> pose, track (coverage), sonar observations, battery readings
    gauge.py        battery readings -> the energy the planner may spend
    legs.py         planner -> the leg ahead, committed step by step as the track passes it
    takeover.py     how a changed plan takes over in flight: a join, or a hold point
    execution.py    leg -> mission out: upload, start, speed, arm and AUTO
    dock.py         at the dock: charge, wait for a believed full battery

How a coverage run goes::

    connect -> wait for the EKF's position, the battery and a first sonar sweep at the dock
    loop:
      plan a leg ahead on a copy of the planner, as far as the known map allows
      upload leg + fail-safe tail (the way home), arm, AUTO
      as the vehicle passes each planned cell, commit that step, re-plan, and
      re-upload when the plan changed or grew (new obstacles, new free cells, energy)
      at the dock after a retreat: charge until the battery is full, recharge, advance
    finished: disarm on the dock

The planner only ever sees validated readings, and it plans with the more pessimistic of
its own energy model and the battery (see :mod:`battery`). The vehicle always holds a
mission that ends on the dock, so if this process dies the vehicle goes home by itself.
"""
from __future__ import annotations

import asyncio
import math
from typing import Callable


from . import clock
from .battery import EnergyEstimator
from .dock import Dock
from .events import EventLog
from .execution import Execution
from .gauge import Gauge
from .geometry import Cell, GridFrame
from .legs import Legs, Progress
from .link.connection import MavConnection
from .mission import Mission, VehicleOptions
from .options import AgentError, AgentOptions, RunStats
from .perception import Perception, pose_list
from .planner.epsplus import EpsilonStarPlus
from .planner.grid import O, U
from .sonar import VirtualSonar
from .startup import Startup
from .replan import Replanner



class Agent:
    def __init__(self, link: MavConnection, planner: EpsilonStarPlus, frame: GridFrame, options: AgentOptions,
                 events: EventLog, energy: EnergyEstimator, virtual_sonar: VirtualSonar | None = None,
                 vehicle: VehicleOptions = VehicleOptions(), on_progress: Callable[["Agent"], None] | None = None,
                 on_upload: Callable[[Mission], None] | None = None, params: dict[str, float] | None = None) -> None:
        self.link, self.frame, self.opts, self.vehicle, self.events = link, frame, options, vehicle, events
        self.on_progress = on_progress
        self.stats = RunStats()
        self.senses = Perception(frame, planner.config.shape, options, self.stats, self._observe, virtual_sonar)
        self.gauge = Gauge(energy, self.stats, events)
        self.senses.on_battery = self.gauge.on_reading
        self.legs = Legs(planner, frame, options, self.senses, self.stats, events)
        self.legs.after_commit = self._after_commit
        self.out = Execution(link, frame, options, vehicle, self.senses, self.stats, events, on_upload)
        self.dock = Dock(link, options, self.senses, self.gauge, events)
        self.replanner = Replanner(link, frame, options, vehicle, self.senses, self.legs, self.out, self.stats,
                                   events, self._set_energy)
        self.startup = Startup(link, frame, options, self.senses, events, params or {})
        self._link_down = False

    # -- what observers may read (the state file, the ground-station reporter, the web page) ----
    planner = property(lambda self: self.legs.planner, doc="The committed planner.")
    telemetry = property(lambda self: self.senses.telemetry)
    readiness = property(lambda self: self.senses.readiness)
    track_cells = property(lambda self: self.senses.track_cells, doc="Cells the track entered: coverage.")
    energy = property(lambda self: self.gauge.energy)
    mission = property(lambda self: self.out.mission, doc="The mission the vehicle holds, as uploaded.")
    flown = property(lambda self: self.legs.flown, doc="The committed steps, in order.")
    segment = property(lambda self: self.senses.segment, doc="Kind of the step last committed.")

    @property
    def leg(self) -> list[Cell]:
        """The cells of the planned leg the vehicle has not reached yet, in order."""
        return [s.cell for s in self.legs.steps]

    # -- the run ------------------------------------------------------------------------------
    async def run(self) -> RunStats:
        start = clock.now()
        reader = asyncio.create_task(self._read_loop())
        watchdog = asyncio.create_task(self._watch_link())
        try:
            await self.startup.prepare()
            if self.on_progress:
                # saved before the first step: an agent killed now and started again must not take
                # wherever the vehicle has flown to by then for the dock
                self.on_progress(self)
            await self._cover()
            await self._finish()
        finally:
            await self.startup.restore_params()
            reader.cancel()
            watchdog.cancel()
            self.stats.wall_s = clock.now() - start
        return self.stats

    async def _read_loop(self) -> None:
        queue = self.link.subscribe(None)
        while True:
            self.senses.on_message(await queue.get())

    async def _watch_link(self) -> None:
        while True:
            await asyncio.sleep(0.25)
            self._check_link()

    def _check_link(self) -> None:
        """Note a silent vehicle once per outage (it flies on with the last mission it accepted)."""
        alive = self.link.vehicle_alive
        if not alive and not self._link_down:
            self.stats.outages += 1
            self.events.emit("link_lost", since_s=round(self.link.seconds_since_heartbeat, 1),
                             at=list(self.planner.position))
        elif alive and self._link_down:
            self.events.emit("link_back")
        self._link_down = not alive

    def _observe(self, free: frozenset, obstacles: frozenset) -> bool:
        """Sonar verdicts to the committed planner. A wall is for good (ε* never opens a cell
        again), so each new one goes in the event log with the evidence behind it."""
        states = self.planner.states
        unknown = [c for c in obstacles if states[c] == U]
        new = self.planner.observe(free, obstacles)
        walls = sorted(c for c in unknown if states[c] == O)
        if walls:
            ev = self.senses.evidence
            self.events.emit("obstacle", cells=[list(c) for c in walls], pose=pose_list(self.telemetry.pose),
                             blames=[float(ev.blames[c]) for c in walls], passes=[float(ev.passes[c]) for c in walls])
        return new

    def _after_commit(self) -> None:
        self._set_energy()
        if self.on_progress:  # after every step, whoever commits it (the state file, the progress line)
            self.on_progress(self)

    def _set_energy(self) -> None:
        self.gauge.plan_with(self.planner, self.out.typical_upload_s(), self.out.typical_hold_s())

    # -- the coverage loop ------------------------------------------------------------------
    async def _cover(self) -> None:
        while not self.planner.done:
            if self.planner.needs_recharge:
                await self._recharge()
                continue
            await self.replanner.replan()
            if not self.legs.steps:
                if self.planner.done:
                    break
                raise AgentError("the planner produced no step to fly")
            await self._fly_leg()

    async def _fly_leg(self) -> None:
        """Follow the uploaded mission, committing steps and re-planning until the leg ends."""
        progress = Progress(self.senses.vehicle_time(), self.frame.cell_m)
        while self.legs.steps:
            if not await self.senses.next_pose():
                continue
            moved = self.legs.commit_reached()
            if moved:
                progress.made(self.senses.vehicle_time())
            else:  # (the steps are as the loop found them: not empty)
                progress.closer(self.senses.vehicle_time(), self._gap_to_next_step())
            on_tail = self._on_tail()
            if on_tail and self._homebound():
                await self._come_home()
                return
            if on_tail:
                # the leg ran out before the next upload landed: the vehicle has started home on
                # the fail-safe tail. Stop it and carry on from the last committed cell.
                self.stats.tail_entries += 1
                self.events.emit("tail_entered", seq=self.telemetry.mission_seq, at=list(self.planner.position))
                await self.replanner.replan(force=True)
                progress.made(self.senses.vehicle_time())  # (a hold may have taken a while)
            elif moved or self.senses.new_obstacle:
                await self.replanner.replan()
                progress.made(self.senses.vehicle_time())
            elif progress.stalled_for(self.senses.vehicle_time()) > self.opts.stall_timeout_s:
                self.events.emit("stalled", **self._situation())
                if self.stats.recoveries >= self.opts.max_recoveries:
                    raise AgentError(f"the vehicle made no progress for {self.opts.stall_timeout_s:.0f} s "
                                     f"({self.stats.recoveries} recoveries already)")
                # the vehicle and the plan have drifted apart (it flew on while an upload was under
                # way, or took the fail-safe tail): stop it and fly from where it is to the plan
                self.stats.recoveries += 1
                progress.made(self.senses.vehicle_time())
                await self.replanner.replan(force=True)

    def _gap_to_next_step(self) -> float:
        """Metres from the vehicle to the next planned cell."""
        pose = self.telemetry.pose
        return math.dist((pose.north, pose.east), self.frame.cell_to_local(self.legs.steps[0].cell))

    def _on_tail(self) -> bool:
        mission = self.mission
        return self.legs.on_tail(None if mission is None else mission.tail_start, self.telemetry.mission_seq)

    def _homebound(self) -> bool:
        """Is the vehicle, on its fail-safe tail, nearer the dock than the plan it left?"""
        pose = self.telemetry.pose
        here = (pose.north, pose.east)
        return math.dist(here, self.frame.cell_to_local(self.frame.dock)) < \
            math.dist(here, self.frame.cell_to_local(self.planner.position))

    async def _come_home(self) -> None:
        """Let a vehicle that is well on its way home finish it, then end the trip there.

        Turning it back would spend the way home twice; the planner retreats from where it
        stopped counting instead, as if its energy monitor had called the retreat.
        """
        self.stats.tail_entries += 1
        self.events.emit("coming_home", seq=self.telemetry.mission_seq, at=list(self.planner.position),
                         pose=pose_list(self.telemetry.pose),
                         why="the fail-safe tail took the vehicle past halfway home; letting it finish")
        await self.senses.wait_for(lambda: self.senses.near(self.frame.dock) and not self.senses.moving(),
                                   self.opts.outage_timeout_s, "the vehicle did not come home")
        self.legs.retreat_now()
        if self.on_progress:
            self.on_progress(self)
        self.legs.forget_track()

    def _situation(self) -> dict:
        """What the agent believes, for the event log when something goes wrong."""
        return {"at": list(self.planner.position), "pose": pose_list(self.telemetry.pose),
                "moving": self.senses.moving(), "leg": [list(c) for c in self.leg[:8]],
                "seq": self.telemetry.mission_seq,
                "tail_start": None if self.mission is None else self.mission.tail_start,
                "mode": self.link.mode, "armed": self.link.armed, "battery_pct": self.senses.battery_pct()}

    # -- recharge and finish ----------------------------------------------------------------
    async def _recharge(self) -> None:
        await self.dock.charge(self.planner.trips)
        self.legs.forget_track()
        self.planner.recharge()
        self._set_energy()
        if self.on_progress:
            self.on_progress(self)
        self.stats.advances += 1
        self.events.emit("recharged", battery_pct=self.senses.battery_pct(), trip=self.planner.trips,
                         why="battery full; advancing to the nearest unexplored cell")

    async def _finish(self) -> None:
        await self.link.disarm()
        self.events.emit("finished", steps=self.stats.steps, uploads=self.stats.uploads,
                         trips=self.planner.trips, battery_pct=self.senses.battery_pct())
