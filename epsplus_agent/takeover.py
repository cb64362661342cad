"""Where a new plan takes over from a mission in flight: a join, or a hold point first.

Pure decisions over a snapshot of what the vehicle flies (:class:`InFlight`): no clock, no
link, so each can be tested with a made-up mission and pose.

ArduSub keeps the command it has loaded when a mission is replaced: flying to item N, it flies
on to the *old* N and only then takes N+1 from the new mission. So a plan that goes the same way
is **joined**: the new mission keeps the waypoint the vehicle flies to at the item number it has
now, and no MISSION_SET_CURRENT races the vehicle. A plan that turns away first puts the vehicle
on a **hold point** (:mod:`holds`).
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from .clearance import clearance
from .geometry import Cell, GridFrame, cell_centre
from .mission import Mission, VehicleOptions, Waypoint
from .options import AgentOptions
from .planner.epsplus import Step
from .planner.visibility import path_length
from .telemetry import Pose


@dataclass(frozen=True)
class Join:
    """Where a new plan takes over in flight: its leg index, and the item number it gets.

    ``lead_in``: the vehicle flies to a detour point (round a corner, no step of its own); the
    new mission keeps it at ``seq`` and the leg's step ``index`` comes next.
    """

    index: int
    seq: int
    lead_in: Cell | None = None


@dataclass(frozen=True)
class InFlight:
    """What the agent knows of the mission the vehicle is flying, at one instant."""

    mission: Mission | None
    seq: int | None            # MISSION_CURRENT: the item the vehicle flies to (it has it loaded)
    pose: Pose
    committed: Cell            # the planner's position: the last step passed
    leg: list[Step]            # the planned steps not passed yet
    frame: GridFrame
    blocked: np.ndarray        # the planner's blocked cells (obstacles and the unknown)
    opts: AgentOptions
    vehicle: VehicleOptions
    typical_upload_s: float    # vehicle seconds of a usual upload, and of the slowest recent one
    slowest_upload_s: float
    first_step: int = 0        # the run-wide number of leg[0] (Waypoint.step counts the same way)

    def leg_index(self, wp: Waypoint) -> int | None:
        """Where in ``leg`` the step a waypoint stands for is; None for a detour point, or one
        of a mission planned from another leg."""
        if wp.step is None:
            return None
        j = wp.step - self.first_step
        return j if 0 <= j < len(self.leg) and self.leg[j].cell == wp.cell else None

    # -- geometry ---------------------------------------------------------------------------
    def clear(self, here: tuple[float, float], cell: Cell, share: float = 1.0) -> bool:
        """Does the straight way from ``here`` (grid coordinates) to ``cell`` keep ``share`` of
        the clearance?"""
        margin = share * self.opts.clearance_m / self.frame.cell_m
        return clearance(self.blocked, here, cell_centre(cell), margin) >= margin

    def clear_from_here(self, cell: Cell) -> bool:
        """Is the way on from where the vehicle really is still clear? Half the clearance will do:
        the way was planned with all of it from the cell centres, and a vehicle a few centimetres
        off its line through a door is not in danger (with the whole margin asked again from its
        pose, 47 of the rooms map's 52 holds were GUIDED stops for nothing).

        A vehicle still flying to the committed cell's waypoint (its current item) goes there
        first: its way is here -> that cell -> ``cell``. The straight line from here, half a cell
        off the plan as it comes round a corner, grazed the wall beside the corner and stopped it
        for nothing (4 to 6 holds on each small map).
        """
        here = self.frame.local_to_grid(self.pose.north, self.pose.east)
        wps = self.mission.waypoints if self.mission is not None else {}
        current = wps.get(self.seq) if self.seq is not None else None
        if current is not None and current.cell == self.committed != cell:
            return self.clear(here, self.committed, share=0.5) and \
                self.clear(cell_centre(self.committed), cell, share=0.5)
        return self.clear(here, cell, share=0.5)

    def upload_reach(self, upload_s: float, segment: str) -> float:
        """Metres the vehicle may fly while an upload of ``upload_s`` vehicle seconds goes on:
        at the speed it was told to fly, or faster if it already does, and a quarter metre more.

        Every waypoint within it is locked in (:meth:`loadable`), and the planner decides what
        comes after on readings as old as the steps to it. With half as much again of the time
        and half a metre more, three or four steps were locked in at a time on random-64, and
        the planner alone with its readings that late flies a trip or two more than on time
        (docs/architecture.md). ``upload_s`` is the slowest of the recent uploads, which already
        holds a lost frame's retry; a vehicle that flies past the join all the same is stopped the
        moment the mission lands (:meth:`Execution.send_in_flight`).
        """
        speed = max(self.pose.speed, self.vehicle.speed_for(segment))
        return speed * upload_s + 0.25

    def ahead(self) -> list[int]:
        """Item numbers of the mission's waypoints still to fly, from the one the vehicle flies to.

        Waypoints at the committed cell are behind it (a mission started from a hold point
        begins with that point twice); MISSION_CURRENT may not have caught up with them yet.
        """
        seq, mission = self.seq, self.mission
        if mission is None or seq is None or seq < 2:
            return []
        later = [q for q in sorted(mission.waypoints) if q >= seq]
        return list(itertools.dropwhile(lambda q: mission.waypoints[q].cell == self.committed, later))

    def flying_to(self) -> int | None:
        """The item number of the waypoint the vehicle flies to, if the agent knows it.

        That is the current item, or the next waypoint if the current one is the committed cell
        (it is there, or just past it, before MISSION_CURRENT says so) or no waypoint of this
        mission: a join that landed while it flew to the committed cell starts after it, and
        that item number is padding in the new mission. (Taken for unknown there, the plan was
        made from the committed cell and turned before the waypoint the vehicle has loaded: 3 of
        the 6 holds on room-32, seed 1, once uploads were fast.)
        """
        ahead, seq = self.ahead(), self.seq
        wps = self.mission.waypoints if self.mission is not None else {}
        if not ahead or not (ahead[0] == seq or seq not in wps or wps[seq].cell == self.committed):
            return None
        return ahead[0]

    # -- joins ------------------------------------------------------------------------------
    def loadable(self) -> list[int]:
        """Item numbers of the waypoints the vehicle may have loaded by the time an upload lands:
        the one it flies to, and each next one while the way to the one before is shorter than
        it flies during the slowest recent upload. It flies those as they are, whatever is sent."""
        ahead = self.ahead()
        if not ahead:
            return []
        wps = self.mission.waypoints
        reach = self.upload_reach(self.slowest_upload_s, wps[ahead[0]].segment)
        here, out = (self.pose.north, self.pose.east), [ahead[0]]
        for q in ahead[1:]:
            prev = self.frame.cell_to_local(wps[out[-1]].cell)
            reach -= math.dist(here, prev)
            if reach <= 0:
                break
            out.append(q)
            here = prev
        return out

    def join(self, old: list[Step], new: list[Step]) -> Join | None:
        """Where a new plan can take over from the mission in flight, or None (hold first).

        That is the leg index of the waypoint the vehicle is flying to (it has that command
        loaded, and flies it to the end whatever the upload says), if the new plan goes the same
        way as the old one through every waypoint it may have loaded by the time the mission
        lands (:meth:`loadable`), the straight way there keeps the clearance, and the item number
        is low enough to pad the new mission up to it. (``old`` is ``self.leg``: the leg the
        mission in flight was made from.)
        """
        loadable = self.loadable()
        if not loadable or loadable[0] > self.opts.max_padding:
            return None
        wps = self.mission.waypoints
        target = wps[loadable[0]]
        if target.tail or not self.clear_from_here(target.cell):
            return None
        lead_in, steps = self._through_detour(loadable)
        indices = [self.leg_index(wps[q]) for q in steps]
        if not steps or any(j is None for j in indices) or any(wps[q].tail for q in steps):
            return None  # a detour point or the way home among them: it stands for no step of the plan
        until = indices[-1]
        if until >= len(new) or any(a.cell != b.cell for a, b in zip(old[:until + 1], new)):
            return None
        return Join(indices[0], loadable[0], lead_in)

    def _through_detour(self, loadable: list[int]) -> tuple[Cell | None, list[int]]:
        """(the detour point the vehicle flies to, or None; the item numbers that must be steps
        of the plan). A detour point (round a corner: no step of its own) can be kept when the
        waypoint after it is a planned step, which then counts as loaded too (the new mission
        must fly it next), and the straight way there keeps the whole clearance (routed again,
        it is the same single segment, so every item number after it stays what it was).
        Holding at every detour point instead was 7 of 15 holds in one run on the rooms map."""
        wps = self.mission.waypoints
        first = wps[loadable[0]]
        if first.step is not None:
            return None, loadable
        after = next((q for q in sorted(wps) if q > loadable[0]), None)
        if after is None or self.leg_index(wps[after]) is None or \
                not self.clear(cell_centre(first.cell), wps[after].cell):
            return None, loadable
        return first.cell, loadable[1:] or [after]

    # -- the way home -----------------------------------------------------------------------
    def keeps_way_home(self, new: list[Step]) -> bool:
        """Does a vehicle flying home fly on as it is, when the new plan is only another way home?

        That is when the leg in flight and the new one are both nothing but the way to the dock,
        the rest of the mission from where the vehicle is still keeps half the clearance of
        everything known, and it is no longer than going back to the committed cell to take the
        new way from there. A new way home is planned from the committed cell, the last planned
        cell passed, which on a long transit the vehicle has left far behind: held, then sent
        back to it, paper scenario 1 seed 14 flew 12 m back and 12 m home again and docked at
        7 % (7.5 % true) under a 10 % reserve, for a way home no shorter than the one it flew.
        """
        dock = self.frame.dock
        if not self.leg or not new or self.leg[-1].cell != dock or new[-1].cell != dock:
            return False
        if any(s.segment != "retreat" for s in self.leg + new):
            return False
        ahead = self.ahead()
        if not ahead:
            return False
        wps = self.mission.waypoints
        cells = [wps[q].cell for q in ahead]
        if cells[-1] != dock or not self.clear_from_here(cells[0]):
            return False
        if not all(self.clear(cell_centre(a), b, share=0.5) for a, b in zip(cells, cells[1:])):
            return False
        here = self.frame.local_to_grid(self.pose.north, self.pose.east)
        on = [here] + [cell_centre(c) for c in cells]
        back = [here] + [cell_centre(c) for c in [self.committed] + [s.cell for s in new]]
        return path_length(on) <= path_length(back)
