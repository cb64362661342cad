"""ε*+ trips (advance -> coverage -> retreat) with an energy monitor; the coverage rules it asks.

Each trip starts and ends at the dock. Before every coverage move the monitor checks that the
energy left after the move still pays for the way home from the new cell; if not, the vehicle
retreats from where it is (the previous check proved that affordable). After a recharge the
next trip starts at a target chosen by the strategy:

* ``wavefront`` (default): the target closest to the dock; coverage by the wavefront rule
  (:mod:`wavefront`: pockets first, Warnsdorff, home covering at the end of a trip);
* ``epsplus``: the paper's ε*+: ε*'s ETM (:mod:`etm`) for coverage, the restart on the highest
  unexplored plateau (or the coarse-cell climb, ``restart="coarse"``);
* ``resume``: ε*+ that goes back to where the retreat began (the autopilot baseline).

Ways home, advances and transits are lattice paths (:mod:`lattice`: exact octile distances
over known-free cells, the home field kept up to date incrementally) pulled taut with the
vehicle's clearance (:mod:`segments`). The home field's distance bounds the taut way home, so
most checks are one lookup; only when the bound is not good enough is the taut path built.

The planner is split by job: :mod:`config` (the configuration and the steps), :mod:`knowledge`
(what the planner knows, and the ways home on it), :mod:`trips` (where a trip starts),
:mod:`coverage` (which cell to cover next) and :mod:`state` (copies and saved state) are mixed
into the class here, which keeps the decision loop and the energy monitor.

Pure and deterministic: no clocks, no randomness, no I/O.
"""
from __future__ import annotations

import math

from ..geometry import Cell
from . import etm
from .config import _EPS, STRATEGIES, PlannerConfig, Step
from .coverage import CoverageRules
from .energy import direction, turned
from .grid import U, Grid
from .knowledge import Knowledge
from .lattice import HomeField, Lattice
from .maps import Maps
from .segments import segment_clear
from .state import SavedState
from .trips import Trips
from .visibility import Visibility, path_length

__all__ = ["STRATEGIES", "EpsilonStarPlus", "PlannerConfig", "Step"]


def _dist(a: Cell, b: Cell) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


class EpsilonStarPlus(Knowledge, Trips, CoverageRules, SavedState):
    """The online planner. Feed it observations, ask it for steps, recharge it at the dock."""

    def __init__(self, config: PlannerConfig) -> None:
        self.config = config
        self.energy = config.energy
        self.grid = Grid(config.shape)
        self.maps = Maps(config.shape)
        self.vis = Visibility(self.grid.blocked)
        self.dock: Cell = (int(config.dock[0]), int(config.dock[1]))
        self.position: Cell = self.dock
        self.heading: tuple[float, float] = (-1.0, 0.0)  # north
        self.energy_left = self.energy.capacity
        self.trips = 1
        self.done = False
        self.needs_recharge = False
        self.phase = "start"  # start | advance | coverage | retreat
        self.etm_state = etm.ST
        self.plan: list[Cell] = []  # remaining polyline of the current advance/retreat/transit
        self.goal: Cell | None = None  # transit goal during coverage
        self.retreat_from: Cell | None = None
        self.retreat_heading: tuple[float, float] = self.heading
        # why the last retreat began: "energy" (the way home would not be paid for after the next
        # move) or "covered" (nothing known is left to cover); for the agent's log, not saved
        self.retreat_why = ""
        self.trip_covered = 0
        self.covered = 0
        self.epoch = 0  # number of cells that became known free
        self.deferred: dict[Cell, int] = {}  # no known path: epoch when given up
        self.beyond: dict[Cell, int] = {}  # round trip over E0: epoch when given up
        self.lengths = {"coverage": 0.0, "advance": 0.0, "retreat": 0.0}
        self.turns = 0  # changes of direction ...
        self.turn_energy = 0.0  # ... and what they cost (``energy.turn`` of the segment each began)
        self.moving: tuple[float, float] = self.heading  # the last move's direction (the ETM's heading may differ)
        # energy held back on top of the reserve for costs no step shows: a vehicle that waits
        # while its next mission is uploaded drains as it waits (set by the agent, not saved)
        self.margin = 0.0
        # known-free cells as a lattice, and exact octile distances home on it (shared by copies
        # until one of them learns something: look-ahead copies never do)
        self.lattice = Lattice(config.shape)
        self.home = HomeField(self.lattice, self.dock)
        self._changed: list[Cell] = []  # cells whose known-free flag flipped since the last flush
        self._lost_free = False  # one of them went from free to blocked
        self._own_fields = True
        self._safe: tuple[Cell, list[Cell]] | None = None  # a checked way home from a cell
        self._set_known_free(self.dock)

    @property
    def _wave(self) -> bool:
        return self.config.strategy == "wavefront"

    def set_energy_left(self, e: float) -> None:
        """Take a (more pessimistic) measured energy; the model carries on from it."""
        self.energy_left = float(e)

    def recharge(self) -> None:
        if self.position != self.dock:
            raise RuntimeError(f"recharge away from the dock (at {self.position})")
        self.energy_left = self.energy.capacity
        self.trips += 1
        self.needs_recharge = False
        self.phase = "start"

    # --- the decision loop ---------------------------------------------------------------
    def next_step(self) -> Step | None:
        """Decide and commit the next move. None once the mission has finished at the dock."""
        if self.needs_recharge:
            raise RuntimeError("the vehicle is at the dock waiting for a recharge")
        if self.done:
            return None
        if self.phase == "start":
            if not self._start_trip():
                self.done, self.etm_state = True, etm.FN
                return None
        if self.phase == "coverage":
            step = self._coverage_step()
            if step is not None or self.done:
                return step
        if self.phase in ("advance", "retreat"):
            return self._travel_step()
        self.done, self.etm_state = True, etm.FN  # coverage finished at the dock
        return None

    # --- advances, retreats and arrivals ------------------------------------------------
    def _travel(self, cells: float) -> float:
        return self.energy.cost(cells * self.config.cell_m, "advance")

    def _travel_step(self) -> Step:
        cell = self.plan.pop(0)
        segment = self.phase
        self._move(cell, segment)
        covers = False
        if not self.plan:
            if segment == "advance":
                covers = bool(self.grid.states[cell] == U)
                if covers:
                    self._set_explored(cell)
                self._arrive_for_coverage()
            else:
                self._arrive_home()
        return Step(cell, segment, self.energy_left, covers)

    def _arrive_for_coverage(self) -> None:
        self.phase, self.goal = "coverage", None
        if self.config.strategy == "resume" and self.position == self.retreat_from:
            self.heading = self.retreat_heading

    def _arrive_home(self) -> None:
        self._progress = self.trip_covered > 0
        if self._has_work():
            self.needs_recharge = True
            self.phase = "start"
        else:
            self.done, self.etm_state = True, etm.FN

    def _has_work(self) -> bool:
        if bool(self.maps.level(self.maps.top).n_t.any()):
            return True
        return self._revive(self.deferred) | self._revive(self.beyond)

    def _move(self, cell: Cell, segment: str) -> None:
        d = _dist(self.position, cell)
        if turned(self.moving, self.position, cell):
            cost = self.energy.turn(segment)
            self.turns, self.turn_energy = self.turns + 1, self.turn_energy + cost
            self.energy_left -= cost
        way = direction(self.position, cell)
        if way is not None:
            self.heading = self.moving = way
        metres = d * self.config.cell_m
        self.energy_left -= self.energy.cost(metres, segment)
        self.lengths[segment] += metres
        self.position = cell

    # --- coverage with the energy monitor --------------------------------------------------
    def _coverage_step(self) -> Step | None:
        choice = self._choose()
        if choice is None:
            return self._begin_retreat(final=True)
        cell = choice.cell
        move = self.energy.cost(_dist(self.position, cell) * self.config.cell_m, "coverage")
        if turned(self.moving, self.position, cell):
            move += self.energy.turn("coverage")
        if not self._home_affordable(cell, move):
            return self._begin_retreat(final=False)
        self._move(cell, "coverage")
        self.etm_state = choice.state
        if self.plan and self.plan[0] == cell:
            self.plan.pop(0)
        covers = bool(choice.tasks and self.grid.states[cell] == U)
        if covers:
            self._set_explored(cell)
        return Step(cell, "coverage", self.energy_left, covers)

    def _home_affordable(self, cell: Cell, move: float) -> bool:
        """After the move to ``cell``, is the way home from there still paid for?

        The lattice distance (an upper bound of the taut way) usually says so; only when it
        does not is the taut path computed, and then kept for the retreat from ``cell``. The
        way home turns at each of its corners and once onto it; with no path at hand, a corner
        a cell is the bound (a taut path's corners are distinct lattice points).
        """
        home_cells = self._fields().distance(cell)
        if self._affordable(move, home_cells, home_cells + 1):
            return True
        path = self._taut_home(cell)
        if path is None or not self._affordable(move, path_length(path), len(path) - 1):
            return False
        self._safe = (cell, path)
        return True

    def _affordable(self, move: float, home_cells: float, home_turns: float) -> bool:
        need = (move + self._travel(home_cells) + self.energy.turns(home_turns, "retreat") + self.energy.reserve
                + self.margin)
        return self.energy_left + _EPS >= need

    def _begin_retreat(self, final: bool) -> Step | None:
        """Head home from here on the shorter of the taut way and the one checked last."""
        self.plan, self.goal = [], None
        if not final:
            self.retreat_from, self.retreat_heading = self.position, self.heading
        self.phase, self.retreat_why = "retreat", "covered" if final else "energy"
        if self.position == self.dock:
            self._arrive_home()
            if final and self.done:
                return None
            return Step(self.dock, "retreat", self.energy_left, False)
        self.plan = self._way_home()[1:]
        return self._travel_step()

    def _way_home(self) -> list[Cell]:
        """The shorter of the taut way home and the one checked when moving here."""
        path = self._taut_home(self.position) or [self.position, self.dock]
        safe = self._safe
        if safe is not None and safe[0] == self.position and path_length(safe[1]) < path_length(path) - _EPS:
            if all(segment_clear(self.grid.blocked, a, b) for a, b in zip(safe[1], safe[1][1:])):
                path = safe[1]
        return path

    def recheck_work(self) -> None:
        """Finished at the dock, then told of cells seen on the way home: is there work again?

        A state decided ahead of time (the agent plans legs in advance) may have ended the
        mission on what it knew then.
        """
        if self.done and self.position == self.dock and self._has_work():
            self.done, self.needs_recharge, self.phase = False, True, "start"

    def retreat_now(self) -> list[Step]:
        """Go home from here at once, on the shortest known way: the steps of the way home.

        For a vehicle that is already on its way (its fail-safe mission took it home while
        the planner was not told): the trip ends as if the energy monitor had called it.
        """
        if self.needs_recharge or self.done:
            return []
        if self.phase == "coverage":
            self.retreat_from, self.retreat_heading = self.position, self.heading
        path = self._way_home()
        self.phase, self.goal, self.plan = "retreat", None, path[1:]
        if not self.plan:
            self._arrive_home()
            return [Step(self.dock, "retreat", self.energy_left, False)]
        return [self._travel_step() for _ in range(len(self.plan))]
