"""The planned leg: steps looked ahead on planner copies, committed as the vehicle's track passes them.

The agent never lets the planner run ahead of the vehicle. It plans a leg on copies (one per
step), flies it, and commits a step (adopts the copy made after it, with what the sonar has seen
since) only when the vehicle's reported track has passed the step's cell, in the plan's order.
A committed step that covers a cell the track never entered is a miss: the cell goes back to the
planner, in every state it adopts, until the track does enter it.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from .events import EventLog
from .geometry import Cell, GridFrame
from .options import AgentOptions, RunStats
from .perception import Perception, pose_list
from .planner.epsplus import EpsilonStarPlus, Step
from .planner.visibility import path_length


NEAR_MISS_M = 1.0  # a planned cell the track came this near is passed, if the vehicle went on along the plan


class Progress:
    """When the vehicle last made progress along its leg, for the stall watch.

    Progress is a committed step, or coming closer to the next planned cell than it has been
    since (by ``by_m``). A step can be a long transit: a jump to a pocket 40 cells away, round
    obstacles at coverage speed, takes longer than the stall timeout. Counted by commits alone,
    such a transit was a stall: the vehicle was stopped near its goal and sent back to the cell
    it had left (paper scenario 1, seed 19, with uploads counted to their ACK: 40 m back, docked
    at 6 %, true).
    """

    def __init__(self, now: float, by_m: float) -> None:
        self.since, self.by_m = now, by_m
        self._nearest = math.inf

    def made(self, now: float) -> None:
        """A step committed (or a new mission flown from here): progress now."""
        self.since, self._nearest = now, math.inf

    def closer(self, now: float, gap_m: float) -> None:
        """The vehicle is ``gap_m`` from the next planned cell."""
        if gap_m < self._nearest - self.by_m:
            self.since, self._nearest = now, gap_m

    def stalled_for(self, now: float) -> float:
        return now - self.since


class Legs:
    """The committed planner, the leg ahead of it, and what was flown.

    ``after_commit()`` runs after every committed step (the supervisor's: the energy account,
    the state file, the progress line).
    """

    def __init__(self, planner: EpsilonStarPlus, frame: GridFrame, opts: AgentOptions, senses: Perception,
                 stats: RunStats, events: EventLog) -> None:
        self.planner = planner
        self.frame, self.opts, self.senses, self.stats, self.events = frame, opts, senses, stats, events
        self.steps: list[Step] = []              # planned steps not yet passed
        self.states: list[EpsilonStarPlus] = []  # planner copies after each of those steps
        self.flown: list[Step] = [Step(planner.position, "coverage", planner.energy_left, False)]
        self.missed: set[Cell] = set()           # covered by a committed step, never entered: handed back
        self.rejoining = False                   # flying back to the committed cell before the leg starts
        self.odo_at_commit = 0.0                 # odometer where the last committed cell was passed
        self.after_commit: Callable[[], None] = lambda: None
        self.looked_ahead = 0

    # -- planning ahead -----------------------------------------------------------------------
    def look_ahead(self, start: EpsilonStarPlus | None = None) -> tuple[list[Step], list[EpsilonStarPlus]]:
        """Steps the planner would take from here (or from ``start``) while every target is known free."""
        base = self.planner if start is None else start
        sim = base.copy()
        steps: list[Step] = []
        states: list[EpsilonStarPlus] = []
        while len(steps) < self.opts.max_leg_steps and not sim.needs_recharge and not sim.done:
            probe = sim.copy()
            step = probe.next_step()
            if step is None:
                if not steps and start is None:  # nothing left to do from the committed state: it is finished
                    self.planner = probe
                break
            if not base.known_free(step.cell) and step.cell != self.frame.dock:
                break
            steps.append(step)
            states.append(probe)
            sim = probe
            if step.segment == "retreat" and step.cell == self.frame.dock:
                break
        return steps, states

    def plan(self) -> tuple[list[Step], list[EpsilonStarPlus]]:
        """Look ahead, committing zero-length steps (tasking the cell the vehicle is in).
        ``looked_ahead``: how many steps the look-ahead planned (what planning cost)."""
        leg, states = self.look_ahead()
        self.looked_ahead = len(leg)
        while leg and leg[0].cell == self.planner.position:
            self.steps, self.states = leg, states
            self.adopt()
            leg, states = self.steps, self.states
        return leg, states

    def plan_after(self, k: int) -> tuple[list[Step], list[EpsilonStarPlus]] | None:
        """The leg when the vehicle will fly the first ``k`` planned steps whatever the next
        mission says (ArduSub flies the command it has loaded to its end): those steps, then a
        look-ahead from the state after them, knowing all that has been seen since.

        That state's energy is what the committed one has now less the model's cost of the
        ``k`` steps, or what the state was planned with if that is less. The state was planned on
        an older figure and is planned from again on every commit, so in flight this keeps the
        lowest figure of the trip: a ratchet, and on purpose for now. Without it the retreats set
        off with what the battery says, and a way home interrupted by GUIDED stops (each a stop,
        an upload and a start, which the retreat test does not count) docked at 3.7 % (true) on
        paper scenario 2 seed 10 (docs/architecture.md). None if that would not take it home
        from there (then the vehicle must be stopped where it is).
        """
        base = self.states[k - 1].copy()
        seen = self.senses.pending
        base.observe(seen.free, seen.obstacles)
        for cell in self.missed:
            if cell not in self.senses.track_cells:
                base.uncover(cell)
        base.recheck_work()
        model, cost, prev = self.planner.config.energy, 0.0, self.planner.position
        for step in self.steps[:k]:
            cost += model.cost(math.dist(prev, step.cell) * self.frame.cell_m, step.segment)
            prev = step.cell
        cost += max(base.turn_energy - self.planner.turn_energy, 0.0)
        there = self.planner.energy_left - cost
        home = base.home_path(base.position)
        home_cost = (model.cost(path_length(home) * self.frame.cell_m, "retreat")
                     + model.turns(max(len(home) - 1, 0), "retreat"))
        if there < home_cost:
            return None
        base.set_energy_left(min(base.energy_left, there))
        base.margin = self.planner.margin
        ahead, states = self.look_ahead(base)
        self.looked_ahead = len(ahead)
        return self.steps[:k] + ahead, self.states[:k] + states

    @property
    def first_step(self) -> int:
        """The run-wide number of ``steps[0]`` (steps are numbered as they are flown: 0 is the start)."""
        return len(self.flown)

    def replace(self, steps: list[Step], states: list[EpsilonStarPlus]) -> None:
        self.steps, self.states = steps, states

    # -- committing ---------------------------------------------------------------------------
    def commit_reached(self) -> bool:
        """Commit every planned step up to the furthest one the vehicle has passed; True if any.

        Passed, not "is at": while a mission is being uploaded (slowly, on a lossy link) the
        vehicle keeps flying and may pass several planned cells before the agent looks again,
        so the track since the last commit is searched. In order: each planned cell must be
        passed after the one before it was (a leg that comes back near where the vehicle was
        must not be committed early), and steps further along the plan than the vehicle can
        have flown since then are not considered. A step it skipped on the way (it cut a corner)
        is committed with the rest, if it came within NEAR_MISS_M of it (a corner cut); if the
        cell was never entered it goes back to the planner. Past a cell it never came near,
        nothing is committed: on a detour round an obstacle the vehicle may cross cells the leg
        covers later, and committing them then handed back the cells before them as missed.
        """
        track = self.senses.track
        if not track or not self._back_on_plan():
            return False
        travelled = self.stats.odometer_m - self.odo_at_commit
        budget = travelled + self.opts.reach_m + 0.5 * self.frame.cell_m
        cells, along, prev = [], [], self.planner.position
        for step in self.steps:
            done = (along[-1] if along else 0.0) + math.dist(prev, step.cell) * self.frame.cell_m
            prev = step.cell
            if done > budget:  # the vehicle cannot have flown this far yet
                break
            cells.append(self.frame.cell_to_local(step.cell))
            along.append(done)
        if not cells:
            return False
        points, planned = np.asarray(track), np.asarray(cells)
        gaps = np.hypot(planned[:, None, 0] - points[None, :, 0], planned[:, None, 1] - points[None, :, 1])
        near = gaps <= self.opts.reach_m
        # between two planned cells it passed, the vehicle flew at least the planned way between
        # them (less the slack of passing each within reach): a leg that loops back through a cell
        # the vehicle hovers in is not flown by hovering
        odo, slack = points[:, 2], 2 * self.opts.reach_m
        last, at, odo_then, along_then = -1, 0, self.odo_at_commit, 0.0
        for k in range(len(cells)):
            hits = np.flatnonzero(near[k, at:] & (odo[at:] - odo_then >= along[k] - along_then - slack))
            if hits.size:
                last, at = k, at + int(hits[0])
                odo_then, along_then = float(odo[at]), along[k]
            elif not (gaps[k, at:] <= NEAR_MISS_M).any():
                break  # a cell it did not even come near is not passed: nothing after it is either
        if last < 0:
            return False
        for _ in range(last + 1):
            self.adopt()
        # the odometer counts on from where the vehicle passed that cell, not from now
        closest = at + int(gaps[last, at:].argmin())
        self.odo_at_commit = float(points[closest, 2])
        for _ in range(closest):
            track.popleft()
        return True

    def _back_on_plan(self) -> bool:
        """Has a vehicle sent back to the committed cell got there? Only then is it on the plan.

        On its way back it may well cross cells the leg covers later (the way back keeps the
        clearance, so it goes round): passing them then is not flying the leg.
        """
        if not self.rejoining:
            return True
        track = self.senses.track
        north, east = self.frame.cell_to_local(self.planner.position)
        gaps = [math.hypot(n - north, e - east) for n, e, _ in track]
        first = next((k for k, g in enumerate(gaps) if g <= self.opts.reach_m), None)
        if first is None:
            return False
        for _ in range(first):
            track.popleft()
        self.odo_at_commit = track[0][2]  # the way back is not the leg: count from the committed cell
        self.rejoining = False
        return True

    def forget_track(self) -> None:
        """Keep only the latest pose: what came before is accounted for."""
        track = self.senses.track
        last = track[-1] if track else None
        track.clear()
        if last is not None:
            track.append(last)
            self.odo_at_commit = last[2]

    def adopt(self) -> None:
        """Make the next planned step the committed state, with everything seen since."""
        step = self.steps.pop(0)
        passed, self.planner = self.planner, self.states.pop(0)
        self.planner.learn_from(passed)  # what was seen since the copy was made is not forgotten
        self.account(step, max(self.planner.turns - passed.turns, 0),
                     max(self.planner.turn_energy - passed.turn_energy, 0.0))
        self.senses.segment = step.segment
        seen = self.senses.pending
        self.planner.observe(seen.free, seen.obstacles)
        if step.covers and step.cell not in self.senses.track_cells:
            self.missed.add(step.cell)
            self.stats.missed += 1
            self.events.emit("missed", cell=list(step.cell), pose=pose_list(self.senses.pose),
                             why="the step that covers it is committed, but the track never entered it")
        self._hand_back_missed()
        self.planner.recheck_work()
        self.after_commit()

    def _hand_back_missed(self) -> None:
        """Cells the plan covered and the vehicle did not enter are not covered: the planner
        gets them back as targets (in every state it adopts, until the track enters them)."""
        for cell in list(self.missed):
            if cell in self.senses.track_cells:
                self.missed.discard(cell)
            else:
                self.planner.uncover(cell)

    def account(self, step: Step, turns: int = 0, turn_energy: float = 0.0) -> None:
        """A step flown (with the ``turns`` the planner made on it, and their cost): the log, the
        counters, the picture's path."""
        prev = self.flown[-1].cell
        metres = math.dist(prev, step.cell) * self.frame.cell_m
        model = self.planner.config.energy
        self.stats.energy_model_used += model.cost(metres, step.segment) + turn_energy
        self.stats.turns += turns
        self.stats.turn_energy += turn_energy
        self.stats.committed_m += metres
        self.stats.steps += 1
        self.flown.append(step)
        self.events.emit("step", cell=list(step.cell), segment=step.segment, covers=step.covers,
                         energy_left=round(step.energy_left, 2), vehicle_t=round(self.senses.vehicle_time(), 2))

    def retreat_now(self) -> None:
        """The vehicle went home by itself (its fail-safe tail): the planner's trip ends there."""
        for step in self.planner.retreat_now():
            self.account(step)
        self.steps, self.states = [], []
        self.senses.segment = "retreat"

    def on_tail(self, tail_start: int | None, seq: int | None) -> bool:
        """Has the vehicle started on the mission's fail-safe tail while the leg still has steps?"""
        return (tail_start is not None and seq is not None and seq >= tail_start
                and bool(self.steps) and self.steps[-1].cell != self.frame.dock)
