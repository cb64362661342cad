"""Re-planning in flight: a new leg from the committed state, and how the vehicle is made to fly it.

After every committed step (and when the sonar shows a new obstacle) the leg is planned again. If
it still goes the way of the mission in flight, nothing is sent; if it only grew, or turned away,
a new mission goes up: joined in flight where the vehicle can take it over without a race, else
after bringing the vehicle to rest at a hold point (:mod:`takeover`). A transfer cut by the link
is re-synchronised: what the vehicle holds is read back before anything is believed.
"""
from __future__ import annotations

import asyncio
from typing import Callable

from . import clock
from .events import EventLog
from .execution import AUTO, Execution
from .geometry import Cell, GridFrame
from .holds import HoldPoint, hold_mission, waiting_at
from .legs import Legs
from .link.connection import MavConnection
from .link.errors import CommandError, LinkError
from .link.mission_protocol import MissionError
from .mission import VehicleOptions
from .options import AgentError, AgentOptions, RunStats
from .perception import Perception, pose_list
from .planner.epsplus import EpsilonStarPlus, Step
from .takeover import InFlight


class Replanner:
    """``set_energy()`` is the supervisor's energy account, asked again after a hold (it drains)."""

    def __init__(self, link: MavConnection, frame: GridFrame, opts: AgentOptions, vehicle: VehicleOptions,
                 senses: Perception, legs: Legs, out: Execution, stats: RunStats, events: EventLog,
                 set_energy: Callable[[], None]) -> None:
        self.link, self.frame, self.opts, self.vehicle = link, frame, opts, vehicle
        self.senses, self.legs, self.out, self.stats, self.events = senses, legs, out, stats, events
        self._set_energy = set_energy
        self._held: HoldPoint | None = None  # the vehicle waits there for the next mission
        self._plan_ms = 0.0
        self._locked = 0  # steps of the last plan the vehicle flies whatever it is sent (its readings' lag)
        self._retreat_reason: str | None = None  # why the last plan turned home (energy, covered), if it did

    planner = property(lambda self: self.legs.planner)
    telemetry = property(lambda self: self.senses.telemetry)
    mission = property(lambda self: self.out.mission)

    def _plan(self) -> tuple[list[Step], list[EpsilonStarPlus]]:
        """The leg from the committed state. What the look-ahead costs is the model's
        (``plan_s_per_step`` a step planned), charged on the clock by the caller: measured, it
        would be this machine's load, not the agent's."""
        leg, states = self.legs.plan()
        self._plan_ms = 1000 * self.opts.plan_s_per_step * max(self.legs.looked_ahead, 1)
        self._locked = 0
        return leg, states

    async def _plan_in_flight(self) -> tuple[list[Step], list[EpsilonStarPlus]]:
        """The leg, given what the vehicle will fly whatever it is sent: the rest of the way to
        the waypoint it has loaded. Planning from the committed cell instead made a plan that
        turns before that waypoint, which the vehicle cannot follow (it finishes its leg): a hold
        there, and the way back to the turn flown twice. If the energy now would not take it
        home from that waypoint, it is stopped where it is first.
        """
        k = self._locked_in()
        if k:
            planned = self.legs.plan_after(k)
            if planned is not None:
                self._plan_ms = 1000 * self.opts.plan_s_per_step * max(self.legs.looked_ahead, 1)
                self._locked = k
                return planned
            await self.out.stop_guided("the energy left would not take it home from the end of its leg")
        return self._plan()

    def _locked_in(self) -> int:
        """How many planned steps the vehicle will fly whatever the next mission says: up to the
        last waypoint it may have loaded by the time an upload lands (the one it flies to, and
        the next ones it can reach meanwhile: :meth:`InFlight.loadable`), if the way to the first
        is still clear; 0 if none (at rest, or held)."""
        if not self.out.flying() or self.mission is None:
            return 0
        flight = self._in_flight()
        wps, seq = self.mission.waypoints, flight.flying_to()
        if seq is None:
            return 0
        target = wps[seq]
        if target.tail or flight.leg_index(target) is None or not flight.clear_from_here(target.cell):
            return 0
        j = 0
        for q in flight.loadable():  # it flies every waypoint it may have loaded when the upload lands
            index = flight.leg_index(wps[q])
            if wps[q].tail or index is None:
                break
            j = index
        return j + 1

    async def replan(self, force: bool = False) -> None:
        """Plan ahead from the committed state; upload if the plan changed or grew enough.

        A new plan that passes through the waypoint the vehicle is flying to is uploaded on
        the fly, joined at that waypoint. One that turns away before it (new obstacles, a
        retreat) is uploaded with the vehicle holding still: a moving vehicle would otherwise
        keep flying the old plan during the upload and start the new mission from a place the
        plan never saw.
        """
        self.senses.new_obstacle = False
        self._set_energy()
        old = self.legs.steps
        leg, states = await self._plan_in_flight()
        await clock.charge(self._plan_ms / 1000)  # the vehicle flies on while the agent plans
        if not leg:
            self.legs.replace([], [])
            return
        same_prefix = [s.cell for s in leg[: len(old)]] == [s.cell for s in old]
        # a longer plan goes up only when the mission in flight is running short: every upload in
        # flight is a chance to race the vehicle, and on the paper's scenario nine in ten were this
        grew = len(leg) - len(old) >= self.opts.extend_after_steps and len(old) < self.opts.extend_below_steps
        ends_home = leg[-1].cell == self.frame.dock and not (old and old[-1].cell == self.frame.dock)
        if old and same_prefix and not grew and not ends_home and not force:
            # the mission stands, but the planner states along it are the ones just made with
            # everything seen since (a state planned long ago may end its trip finished, at the
            # dock, because it did not know of the cells seen on the way)
            self.legs.replace(leg[:len(old)], states[:len(old)])
            return
        flight = self._in_flight() if self.out.flying() else None
        if flight is not None and flight.keeps_way_home(leg):
            return  # another way home, from a cell the vehicle has left behind (InFlight.keeps_way_home)
        join = flight.join(old, leg) if flight is not None else None
        hold_from = None
        try:
            if join is None and self.link.mode == AUTO and self.link.armed:
                # A vehicle flying a mission takes up a new one at the item number it has the moment
                # the upload lands: hold it still first. One whose mission is complete (on the dock)
                # is not flying; ArduSub starts a complete mission again only on entering AUTO, so it
                # goes to GUIDED, which it leaves for AUTO when the next mission is up.
                hold_from = self.senses.vehicle_time()
                await self._hold()
                self.legs.commit_reached()
                self._set_energy()  # the hold took a while: what it drained counts
                leg, states = self._plan()
                if not leg:
                    self.legs.replace([], [])
                    self._held = None
                    return
            self._log_decisions(old, leg, states)
            self.legs.replace(leg, states)
            self.senses.take_pending()
            await self._upload(leg, states[-1], join)
            if hold_from is not None:
                self.out.hold_s.append(self.senses.vehicle_time() - hold_from)
            if self.out.overrun:
                await self.replan(force=True)
        except (MissionError, LinkError, CommandError) as exc:
            if self.link.seconds_since_heartbeat < 2.0:
                raise  # the vehicle is there and said no: that is for the operator
            await self._resync(str(exc))

    def _in_flight(self) -> InFlight:
        out = self.out
        return InFlight(self.mission, self.telemetry.mission_seq, self.telemetry.pose, self.planner.position,
                        self.legs.steps, self.frame, self.planner.grid.blocked, self.opts, self.vehicle,
                        out.typical_upload_s(), out.slowest_upload_s(), self.legs.first_step)

    def _log_decisions(self, old: list[Step], leg: list[Step], states: list[EpsilonStarPlus]) -> None:
        self.stats.replans += 1
        kinds = {s.segment for s in leg}
        turn = next((i for i, s in enumerate(leg) if s.segment == "retreat"), None)
        reason = None if turn is None else "covered" if states[turn].retreat_why == "covered" else "energy"
        if turn is not None and (not any(s.segment == "retreat" for s in old) or reason != self._retreat_reason):
            self._log_retreat(leg, turn, reason)
        self._retreat_reason = reason
        self.events.emit("plan", steps=[list(s.cell) for s in leg], segments=sorted(kinds),
                         energy_left=round(self.planner.energy_left, 2), reason="replan" if old else "new leg",
                         plan_ms=round(self._plan_ms, 1), locked=self._locked)

    def _log_retreat(self, leg: list[Step], turn: int, reason: str) -> None:
        """A way home, planned ahead (often a whole leg before the vehicle gets there): where it
        turns home, why and with what, not only where the vehicle is now (on the dock, at the
        start). Logged again if its reason changes: a way home planned because nothing was known
        to cover is the one taken for energy once the sonar has shown more."""
        before = leg[turn - 1] if turn else None
        energy = reason == "energy"
        self.stats.retreats += 1
        self.stats.retreats_covered += int(not energy)
        self.events.emit("retreat", at=list(self.planner.position),
                         turns_at=list(before.cell if before else self.planner.position), steps_ahead=turn,
                         energy_left=before.energy_left if before else self.planner.energy_left,
                         energy_now=self.planner.energy_left, battery_pct=self.senses.battery_pct(), reason=reason,
                         why="energy left there would not cover the next waypoint and the way home" if energy
                         else "nothing known is left to cover: home, unless the sonar shows more on the way")

    async def _upload(self, leg: list[Step], end_state: EpsilonStarPlus, join) -> None:
        """Upload leg + fail-safe tail, and make the vehicle fly it (see Execution.leg_mission).

        A vehicle at rest is started with MISSION_SET_CURRENT; one joined in flight is not (it
        would race: the vehicle keeps its item number, which means the same waypoint in the new
        mission). A vehicle that was waiting at a hold point has taken the new mission up at the
        item it waited on, unless its autopilot finished the wait first: then it is started too.
        """
        held, self._held = self._held, None
        mission, tail, rejoining = self.out.leg_mission(self.planner, leg, end_state, join, held, self._vehicle_cell(),
                                                        self.legs.first_step, self._in_flight().clear_from_here)
        if join is None:
            self.legs.rejoining = rejoining
            self.legs.forget_track()  # it starts from where it is now (at rest: it moves once the upload lands)
            self.out.overrun = False
            sent = await self.out.send(mission)
        else:
            sent = await self.out.send_in_flight(mission)
            if self.out.overrun:
                return  # stopped in GUIDED: the caller plans again from where it is
        at_rest = join is None and (held is None or self._still_waiting(held))
        await self.out.start(mission, at_rest)
        self.events.emit("upload", leg_steps=len(leg), tail=tail, first_seq=min(mission.waypoints),
                         in_flight=join is not None, from_hold=held is not None, **sent)
        await self.out.ensure_auto_armed()

    def _vehicle_cell(self) -> Cell:
        """The cell the vehicle is in, if the planner knows it free; else the committed cell."""
        pose = self.telemetry.pose
        if pose is None:
            return self.planner.position
        cell = self.frame.local_to_cell(pose.north, pose.east)
        return cell if self.planner.known_free(cell) else self.planner.position

    async def _resync(self, why: str) -> None:
        """The link went down mid-transfer: wait for it, learn what the vehicle holds, re-plan.

        Meanwhile the vehicle flies the last mission it accepted, which ends on the dock.
        """
        self.events.emit("transfer_lost", why=why, at=list(self.planner.position))
        start = clock.now()
        while not self.link.vehicle_alive:
            if clock.now() - start > self.opts.outage_timeout_s:
                raise AgentError(f"the link has been down for {self.opts.outage_timeout_s:.0f} s")
            await asyncio.sleep(0.2)
        on_vehicle = await self.out.missions.download()
        mission = self.mission
        known = mission is not None and [i.seq for i in on_vehicle] == [i.seq for i in mission.items] \
            and all(a == b for a, b in zip(on_vehicle[1:], mission.items[1:]))
        self.events.emit("link_back", after_s=round(clock.now() - start, 1), mission_items=len(on_vehicle),
                         mission_is_ours=known)
        if not known:
            self.out.mission = None  # what flies is not what we think: plan as if from scratch
        await self.replan(force=True)

    # -- holds ------------------------------------------------------------------------------
    async def _hold(self) -> None:
        """Bring the vehicle to rest before a turn of plan, so the next mission starts where it is.

        In flight the hold is itself a mission (:func:`holds.hold_mission`): if the
        agent or the link dies meanwhile, the vehicle waits and flies on along the old leg and its
        fail-safe tail: home. GUIDED, which holds for ever, is kept for a vehicle whose mission is
        finished (it is on the dock) or whose way ahead is no longer clear, where stopping at once
        comes first.
        """
        if not self.out.flying():
            await self.out.stop_guided("the mission is complete: AUTO again starts the next one", event="restart")
            return
        mission, why_not = hold_mission(self._in_flight(), self.out.spec())
        if mission is None:
            await self.out.stop_guided(f"the plan turns away from the mission ({why_not})")
            return
        sent = await self.out.send(mission)
        holds = {seq: wp for seq, wp in mission.waypoints.items() if wp.hold_s}
        first = holds[min(holds)]
        self.events.emit("hold", at=pose_list(self.telemetry.pose), cell=list(first.cell), seq=min(holds),
                         wait_s=first.hold_s, why="the plan turns away from the mission", **sent)
        last = max(holds)

        def waiting() -> bool:
            self.legs.commit_reached()  # on its way there it flies the old leg: keep up with it
            seq = self.telemetry.mission_seq
            return self._waiting_at(holds) is not None or seq is None or seq > last

        await self.senses.wait_for(waiting, self.opts.outage_timeout_s, "the vehicle did not reach its hold point")
        self._held = self._waiting_at(holds)
        if self._held is not None:
            self.legs.commit_reached()  # it is at rest on the hold point: the steps up to it are passed
            self.legs.forget_track()
        if self._held is None:  # it went on without waiting (the upload was slow): stop it the hard way
            await self.out.stop_guided("the vehicle passed its hold point")
        elif self._held.seq > self.opts.max_padding:
            # the next mission cannot be padded up to that item: hold it in GUIDED for that upload
            self._held = None
            await self.out.stop_guided(f"waiting at item {self.telemetry.mission_seq}, beyond max_padding")

    def _waiting_at(self, holds) -> HoldPoint | None:
        return waiting_at(holds, self.telemetry.mission_seq,
                          lambda cell: not self.senses.moving() and self.senses.near(cell))

    def _still_waiting(self, held: HoldPoint) -> bool:
        return self.telemetry.mission_seq == held.seq and not self.senses.moving()
