"""Missions out: a leg becomes a mission, the vehicle holds it (verified) and flies it.

The last part of the agent's data flow. A leg plus the fail-safe tail (the known way home) is
routed with clearance, numbered so that a vehicle in flight keeps its item number, uploaded and
read back; then it is started (MISSION_SET_CURRENT, only for a vehicle at rest), its speed is
commanded for the segment the vehicle is on, and the vehicle is armed and put in AUTO.
"""
from __future__ import annotations

from collections import deque
from typing import Awaitable, Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from . import clock
from .clearance import safe_route
from .events import EventLog
from .geometry import Cell, GeoFrame, GridFrame
from .holds import HoldPoint
from .link.connection import MavConnection
from .link.mission_protocol import MissionClient, MissionError
from .mission import Mission, MissionSpec, VehicleOptions, Waypoint, build_mission, written_over
from .options import AgentError, AgentOptions, RunStats
from .perception import Perception, pose_list
from .planner.epsplus import EpsilonStarPlus, Step
from .takeover import Join

AUTO, GUIDED = 3, 4  # ArduSub custom mode numbers (pymavlink mode_mapping_sub)


def median(values) -> float | None:
    ordered = sorted(values)
    return ordered[len(ordered) // 2] if ordered else None


class Execution:
    """The mission the vehicle holds, and everything that sends it one or makes it fly."""

    def __init__(self, link: MavConnection, frame: GridFrame, opts: AgentOptions, vehicle: VehicleOptions,
                 senses: Perception, stats: RunStats, events: EventLog,
                 on_upload: Callable[[Mission], None] | None = None) -> None:
        self.link, self.frame, self.opts, self.vehicle = link, frame, opts, vehicle
        self.senses, self.stats, self.events, self.on_upload = senses, stats, events, on_upload
        self.missions = MissionClient(link)
        self.mission: Mission | None = None  # what the vehicle holds, as its last verified upload left it
        self._in_doubt = False  # a transfer failed since: only a whole upload is sure to be right
        self.overrun = False  # the last in-flight upload found the vehicle past its join point
        self.upload_s: deque[float] = deque(maxlen=8)  # vehicle seconds per upload, recent ones
        self.hold_s: deque[float] = deque(maxlen=4)    # vehicle seconds per hold, decision to flying again

    # -- what the vehicle is doing ------------------------------------------------------------
    def flying(self) -> bool:
        """Is the vehicle working through a mission (even if slowed to a stop at a corner)?

        Only a vehicle that is not (held in GUIDED, mission finished, disarmed) can take a new
        mission plus MISSION_SET_CURRENT without a race: one in AUTO picks up again at once.
        """
        if self.link.mode != AUTO or not self.link.armed:
            return False  # (a restarted agent may find the vehicle flying a mission it never saw)
        return self.senses.telemetry.mission_state != mavlink.MISSION_STATE_COMPLETE

    def typical_upload_s(self) -> float:
        typical = median(self.upload_s)
        return 2.0 if typical is None else typical

    def slowest_upload_s(self) -> float:
        """Vehicle seconds the slowest recent upload took (a slow link makes this large)."""
        return max(self.upload_s, default=2.0)

    def typical_hold_s(self) -> float:
        typical = median(self.hold_s)
        return 0.0 if typical is None else typical

    def geo(self) -> GeoFrame:
        if self.senses.telemetry.geo is None:
            raise AgentError("no global position from the vehicle: cannot place waypoints")
        return self.senses.telemetry.geo

    def spec(self) -> MissionSpec:
        return MissionSpec(self.frame, self.geo(), self.vehicle)

    # -- a leg becomes a mission ---------------------------------------------------------------
    def leg_mission(self, planner: EpsilonStarPlus, leg: list[Step], end_state: EpsilonStarPlus, join: Join | None,
                    held: HoldPoint | None, vehicle_cell: Cell, first_step: int,
                    clear_from_here: Callable[[Cell], bool]) -> tuple[Mission, int, bool]:
        """The mission for ``leg`` and its fail-safe tail; also the tail's length, and whether the
        vehicle must first fly back to the committed cell (it is not on it).

        ``join`` None: a vehicle at rest; the mission starts at item 2, from the committed cell
        (after a way back to it from ``vehicle_cell`` if the vehicle is elsewhere), or at the item
        a vehicle waits on at a hold point, with the hold point twice (whether it still waits when
        the upload lands or has just gone on, it starts from where it is). Otherwise the mission
        starts with the leg's waypoint ``join``, the one the vehicle flies to, at the item number
        it has now (or with the detour point it flies to, ``join.lead_in``, then that waypoint).
        Each waypoint knows the planned step it stands for (``first_step`` is the number of
        ``leg[0]``); a point of a detour round an obstacle stands for none.
        """
        blocked = planner.grid.blocked
        rejoining = False
        if join is None:
            start = planner.position
            points = [Waypoint(s.cell, s.segment, step=first_step + i) for i, s in enumerate(leg)]
            # back to the committed cell first unless the vehicle is on it and the straight way from
            # where it really is to the leg's first cell keeps the clearance
            rejoining = not self.senses.near(start, 0.1) or not clear_from_here(leg[0].cell)
            if rejoining:
                points.insert(0, Waypoint(start, leg[0].segment, step=first_step - 1))
                start = vehicle_cell  # the way back to the plan starts where the vehicle is
            route = self.with_clearance(blocked, [Waypoint(start, "coverage")] + points)[1:]
            first_seq = 2
            if held is not None:
                route = [Waypoint(held.cell, route[0].segment)] * 2 + route
                first_seq = held.seq
        else:
            points = [Waypoint(s.cell, s.segment, step=first_step + join.index + i)
                      for i, s in enumerate(leg[join.index:])]
            if join.lead_in is not None:  # the detour point it flies to, then the leg's next step
                points.insert(0, Waypoint(join.lead_in, leg[join.index].segment))
            route = points[:1] + self.with_clearance(blocked, points)[1:]
            first_seq = join.seq
        last = leg[-1].cell
        tail = [Waypoint(c, "retreat", True) for c in ([] if last == self.frame.dock else end_state.home_path(last)[1:])]
        mission = build_mission(self.spec(), route, self.with_clearance(blocked, [points[-1]] + tail)[1:], first_seq)
        return mission, len(tail), rejoining

    def with_clearance(self, blocked, points: list[Waypoint]) -> list[Waypoint]:
        """Replace legs that pass too close to an obstacle by detours that keep the margin."""
        margin = self.opts.clearance_m / self.frame.cell_m
        out = points[:1]
        for p, q in zip(points, points[1:]):
            way = safe_route(blocked, [p.cell, q.cell], margin)[1:]
            out.extend(Waypoint(c, q.segment, q.tail) for c in way[:-1])  # detour points: no step of their own
            out.append(q)
        return out

    # -- sending and starting --------------------------------------------------------------------
    async def send(self, mission: Mission, on_accepted: Callable[[], Awaitable[None]] | None = None) -> dict:
        """Send ``mission`` (verified by read-back from the first item written) and make it the one
        the agent believes in.

        Written in place over the mission the vehicle holds where that can be done (see
        :func:`~epsplus_agent.mission.written_over`): only the items that differ go over the link,
        not the padding up to the vehicle's item number nor the unchanged way home. If the
        vehicle refuses the partial write, the whole mission is uploaded.
        """
        t0, vt0, resends = clock.now(), self.senses.vehicle_time(), self.missions.stats.resends
        in_place = self.mission is not None and self.opts.partial_writes and not self._in_doubt
        over = written_over(self.mission, mission, self.spec()) if in_place else None
        self._in_doubt = True  # until this transfer is read back: one cut short leaves a mix of two
        written = len(mission.items)
        if over is not None:
            held, first, last = over
            try:
                await self.missions.upload(held.items, on_accepted, verify_from=first, write=(first, last))
                mission, written = held, last - first + 1
            except MissionError as exc:
                self.events.emit("partial_write_failed", why=str(exc))
                over = None
        if over is None:
            await self.missions.upload(mission.items, on_accepted, verify_from=mission.first_flown)
        self._in_doubt = False
        self.stats.uploads += 1
        vehicle_s = self.senses.vehicle_time() - vt0
        self.upload_s.append(vehicle_s)
        self.mission = mission
        if self.on_upload:
            self.on_upload(mission)
        return {"items": len(mission.items), "written": written, "ms": round((clock.now() - t0) * 1000, 1),
                "vehicle_s": round(vehicle_s, 2), "resends": self.missions.stats.resends - resends}

    async def send_in_flight(self, mission: Mission) -> dict:
        """Upload a mission that takes over in flight; stop the vehicle if it overran (``overrun``)."""
        self.overrun = False
        return await self.send(mission, lambda: self._check_overrun(mission))

    async def _check_overrun(self, mission: Mission) -> None:
        """Just landed in flight: is the vehicle still on the part both plans agree on?

        Item numbers beyond the new mission's second waypoint mean something else in the new
        mission than they did in the old: a vehicle that flew that far during the upload would
        head for the wrong waypoint from where it is. Stop it at once.
        """
        seq = self.senses.telemetry.mission_seq
        firsts = sorted(mission.waypoints)[:2]
        if seq is not None and seq > firsts[-1]:
            self.overrun = True
            self.events.emit("overrun", seq=seq, last_safe=firsts[-1], at=pose_list(self.senses.pose))
            await self.stop_guided("the vehicle flew past the join point during the upload")

    async def start(self, mission: Mission, at_rest: bool) -> None:
        """Make the vehicle fly ``mission``: from its first waypoint if at rest, at its speed, in AUTO."""
        if at_rest:
            await self.missions.set_current(min(mission.waypoints))
        await self.command_speed(mission)

    async def command_speed(self, mission: Mission) -> None:
        """Set the speed of the segment the vehicle is on now: a DO_CHANGE_SPEED item before
        the current one is skipped, and the vehicle may have run a speed item of the previous
        mission (its fail-safe tail's), so what was last commanded is no guide.

        "Now" is read again after the command: a vehicle that passed a speed item meanwhile
        (it flies on during an upload) would otherwise cruise home at coverage speed.
        """
        for _ in range(3):
            segment = self._current_segment(mission)
            await self.link.command_long(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, self.vehicle.speed_for(segment),
                                         -1, 0, 0, 0, 0)
            if self._current_segment(mission) == segment:
                return

    def _current_segment(self, mission: Mission) -> str:
        seq = self.senses.telemetry.mission_seq or 0
        later = [q for q in mission.waypoints if q >= seq]
        return mission.waypoints[min(later) if later else max(mission.waypoints)].segment

    async def ensure_auto_armed(self) -> None:
        """Arm first, then AUTO: ArduSub runs a mission in AUTO even disarmed, and a disarmed
        vehicle "reaches" every waypoint at once (SITL: "Reached command #2 ... #17" in the same
        instant, the mission done before it moved). Arming is refused in AUTO, so GUIDED first."""
        if not self.link.armed:
            if self.link.mode == AUTO:
                await self.link.set_mode(GUIDED)
            await self.link.arm()
        if self.link.mode != AUTO:
            await self.link.set_mode(AUTO)

    async def stop_guided(self, why: str, event: str = "hold") -> None:
        """Stop the vehicle where it is: GUIDED holds position on ArduSub (until told otherwise).
        (``event`` "restart": a vehicle at rest with its mission complete, not a stop.)"""
        await self.link.set_mode(GUIDED)
        self.events.emit(event, at=pose_list(self.senses.pose), how="guided", why=why)
        start = self.senses.vehicle_time()
        still = [start]

        def settled() -> bool:
            # at rest for a second: a vehicle braking into GUIDED's target overshoots, stops for an
            # instant and comes back, and a mission started at that instant drifted into an obstacle
            now = self.senses.vehicle_time()
            if self.senses.moving():
                still[0] = now
            return now - still[0] >= 1.0 or now - start > 8.0

        await self.senses.wait_for(settled, 30.0, "the vehicle did not stop")
