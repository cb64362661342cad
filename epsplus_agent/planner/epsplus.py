"""ε*+ trips (advance -> coverage -> retreat) with an energy monitor, and two coverage rules.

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

Pure and deterministic: no clocks, no randomness, no I/O.
"""
from __future__ import annotations

import base64
import math
from dataclasses import asdict, dataclass, field
from typing import Iterable

import numpy as np

from ..geometry import Cell
from . import etm, wavefront
from .energy import EnergyModel
from .grid import E, O, U, Grid
from .lattice import HomeField, Lattice, astar
from .maps import Maps
from .segments import pull_taut, segment_clear
from .visibility import Visibility, path_length

_EPS = 1e-9
STRATEGIES = ("epsplus", "resume", "wavefront")


@dataclass(frozen=True)
class PlannerConfig:
    shape: tuple[int, int]
    dock: Cell
    cell_m: float = 1.0
    energy: EnergyModel = field(default_factory=EnergyModel)
    strategy: str = "wavefront"  # see docs/algorithm.md: "epsplus" is the paper's ε*+
    level0_radius: int = 3
    coarse_radius: int = 1
    turn_weight: float = 1 / 90  # C_Tu per degree, with C_Tr = 1 per cell
    restart: str = "plateau"  # "plateau" (default) or "coarse" (paper-literal p_U*mean(B) climb)

    def __post_init__(self) -> None:
        rows, cols = self.shape
        if rows <= 0 or cols <= 0:
            raise ValueError(f"grid shape must be positive, got {self.shape}")
        if not (0 <= self.dock[0] < rows and 0 <= self.dock[1] < cols):
            raise ValueError(f"dock {self.dock} is outside the {rows} x {cols} grid")
        if not self.cell_m > 0:
            raise ValueError(f"cell size must be positive, got {self.cell_m}")
        if self.strategy not in STRATEGIES:
            raise ValueError(f"strategy must be one of {STRATEGIES}, got {self.strategy!r}")
        if self.restart not in ("plateau", "coarse"):
            raise ValueError(f"restart must be 'plateau' or 'coarse', got {self.restart!r}")
        if self.level0_radius < 1 or self.coarse_radius < 1:
            raise ValueError("neighbourhood radii must be >= 1")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["shape"], d["dock"] = list(self.shape), list(self.dock)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "PlannerConfig":
        d = dict(d)
        d["shape"], d["dock"] = tuple(d["shape"]), tuple(d["dock"])
        d["energy"] = EnergyModel(**d["energy"])
        return cls(**d)


@dataclass(frozen=True)
class Step:
    cell: Cell
    segment: str  # "coverage" | "advance" | "retreat"
    energy_left: float  # model energy left on arrival
    covers: bool  # the cell is tasked (marked explored) on arrival


def _orth(cell: Cell) -> list[Cell]:
    r, c = cell
    return [(r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)]


def _dist(a: Cell, b: Cell) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


class EpsilonStarPlus:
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
        self.trip_covered = 0
        self.covered = 0
        self.epoch = 0  # number of cells that became known free
        self.deferred: dict[Cell, int] = {}  # no known path: epoch when given up
        self.beyond: dict[Cell, int] = {}  # round trip over E0: epoch when given up
        self.lengths = {"coverage": 0.0, "advance": 0.0, "retreat": 0.0}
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

    # --- knowledge updates -------------------------------------------------------------
    def _set_known_free(self, cell: Cell) -> None:
        g = self.grid
        if g.states[cell] == O or g.sensed[cell]:
            return
        g.sensed[cell] = True
        if g.blocked[cell]:
            g.blocked[cell] = False
            self.epoch += 1
            self._changed.append(cell)
        if g.states[cell] == U and not g.excluded[cell]:
            g.target[cell] = True
            self.maps.change(cell, 0, +1)

    def _set_obstacle(self, cell: Cell) -> bool:
        g = self.grid
        if g.states[cell] != U:
            return False  # already O, or explored (the vehicle has been there: it is free)
        if g.target[cell]:
            g.target[cell] = False
            self.maps.change(cell, 0, -1)
        if not g.excluded[cell]:
            self.maps.change(cell, -1, 0)
        g.excluded[cell] = False
        g.states[cell] = O
        if g.sensed[cell]:
            self.vis.obstacle_on_free()
        g.sensed[cell] = False
        if not g.blocked[cell]:
            g.blocked[cell] = True
            self._changed.append(cell)
            self._lost_free = True
        return True

    def _set_explored(self, cell: Cell) -> None:
        g = self.grid
        self._set_known_free(cell)
        if g.states[cell] != U:
            return
        if g.target[cell]:
            g.target[cell] = False
            self.maps.change(cell, 0, -1)
        if not g.excluded[cell]:
            self.maps.change(cell, -1, 0)
        g.excluded[cell] = False
        self.deferred.pop(cell, None)
        self.beyond.pop(cell, None)
        g.states[cell] = E
        self.covered += 1
        self.trip_covered += 1

    def _fields(self) -> HomeField:
        """The home field, brought up to date with what the grid learnt since the last call."""
        if self._changed:
            if not self._own_fields:
                self.lattice = self.lattice.clone()
                self.home = self.home.clone(self.lattice)
                self._own_fields = True
            blocked = self.grid.blocked
            for cell in self._changed:
                self.lattice.set_free(cell, not blocked[cell])
            if self._lost_free:
                self.home.rebuild()
            else:
                self.home.added(self._changed)
            self._changed, self._lost_free = [], False
        return self.home

    def _taut_home(self, cell: Cell) -> list[Cell] | None:
        """The lattice's shortest way home from ``cell``, pulled taut (cell first, dock last).

        The home field shares the work between cells whose ways home merge: a trip's start
        re-checks every far target given up before (19 of them at once on a spiral, 13 ms when
        each way was walked and pulled taut from scratch)."""
        return self._fields().taut_path(cell)

    def _taut_way(self, a: Cell, b: Cell) -> list[Cell] | None:
        """The lattice's shortest way from ``a`` to ``b`` (A*), pulled taut; None if none is known."""
        home = self._fields()
        if not (self.lattice.is_free(a) and self.lattice.is_free(b)):
            return None
        if a == b:
            return [a]
        found = astar(self.lattice, a, b, home)
        return None if found is None else pull_taut(self.lattice.clear, found[1])

    def _rank(self):
        """Tie order of lattice indices for the wavefront: highest B first, then row-major."""
        field, width, size = self.maps.field, self.lattice.width, self.lattice.size
        return lambda i: -int(field[i // width - 1, i % width - 1]) * size + i

    def uncover(self, cell: Cell) -> bool:
        """The vehicle never entered ``cell``, which a step marked explored: make it a target again.

        The plan said the step would cover it; what the vehicle flew says otherwise. True if
        the cell was explored (it is unexplored, and a target, now).
        """
        g = self.grid
        if g.states[cell] != E:
            return False
        g.states[cell] = U
        self.maps.change(cell, +1, +1)
        g.target[cell] = True
        self.covered -= 1
        self.trip_covered = max(self.trip_covered - 1, 0)
        return True

    def _exclude(self, cell: Cell, book: dict[Cell, int]) -> None:
        g = self.grid
        if g.states[cell] != U or g.excluded[cell]:
            return
        if g.target[cell]:
            g.target[cell] = False
            self.maps.change(cell, 0, -1)
        self.maps.change(cell, -1, 0)
        g.excluded[cell] = True
        book[cell] = self.epoch

    def _revive(self, book: dict[Cell, int]) -> bool:
        """Give excluded cells another chance if the map grew since they were given up."""
        stale = [c for c, ep in book.items() if ep < self.epoch]
        for cell in stale:
            del book[cell]
            g = self.grid
            g.excluded[cell] = False
            self.maps.change(cell, +1, 0)
            if g.sensed[cell]:
                g.target[cell] = True
                self.maps.change(cell, 0, +1)
        return bool(stale)

    def observe(self, free: Iterable[Cell], obstacles: Iterable[Cell]) -> bool:
        """Cells seen free and cells seen as obstacles (iterables of (row, col), or (n, 2)
        arrays). True if an obstacle was new."""
        new = False
        for cell in self._unknown(obstacles):
            if cell != self.position:
                new |= self._set_obstacle(cell)
        for cell in self._unsensed(free):
            self._set_known_free(cell)
        self._fields()
        return new

    def _inside(self, cells: Iterable[Cell] | np.ndarray) -> np.ndarray:
        if not isinstance(cells, np.ndarray):
            cells = np.array(list(cells), dtype=np.int64)
        arr = cells.astype(np.int64, copy=False).reshape(-1, 2)
        rows, cols = self.grid.shape
        return arr[(arr[:, 0] >= 0) & (arr[:, 0] < rows) & (arr[:, 1] >= 0) & (arr[:, 1] < cols)]

    def _unsensed(self, cells: Iterable[Cell] | np.ndarray) -> list[Cell]:
        """The cells inside the grid not yet known free or obstacle (a sweep repeats most)."""
        arr, g = self._inside(cells), self.grid
        new = arr[~g.sensed[arr[:, 0], arr[:, 1]] & (g.states[arr[:, 0], arr[:, 1]] != O)]
        return [(int(r), int(c)) for r, c in new]

    def _unknown(self, cells: Iterable[Cell] | np.ndarray) -> list[Cell]:
        """The cells inside the grid still U, in order (a hit on a known cell changes nothing)."""
        arr, g = self._inside(cells), self.grid
        new = arr[g.states[arr[:, 0], arr[:, 1]] == U]
        return [(int(r), int(c)) for r, c in new]

    # --- public queries ----------------------------------------------------------------
    @property
    def states(self) -> np.ndarray:
        return self.grid.states

    @property
    def sensed(self) -> np.ndarray:
        return self.grid.sensed

    def known_free(self, cell: Cell) -> bool:
        return self.grid.known_free(cell)

    def knows_all(self, rows: np.ndarray, cols: np.ndarray) -> bool:
        """Whether every one of these cells is known free or obstacle."""
        g = self.grid
        return bool(np.all(g.sensed[rows, cols] | (g.states[rows, cols] == O)))

    @property
    def unreachable(self) -> int:
        """U cells given up: sealed off (no known path) or beyond round-trip reach of E0."""
        return len(self.deferred) + len(self.beyond)

    def home_path(self, cell: Cell) -> list[Cell]:
        """Shortest known-free polyline from ``cell`` to the dock, endpoints included ([] if none)."""
        return self._taut_home(cell) or []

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

    def _start_trip(self) -> bool:
        """Pick the trip's start and plan the advance. False if nothing is left to cover."""
        self.trip_covered = 0
        self._revive(self.deferred)  # cells seen before a way to them was known: try again
        start = self._resume_start() if self.config.strategy == "resume" else None
        if start is None:
            start = self._restart()
            if start is None:
                return False
        target, path = start
        self.plan, self.goal, self.phase = path[1:] or [self.dock], target, "advance"
        return True

    def _resume_start(self) -> tuple[Cell, list[Cell]] | None:
        cell = self.retreat_from
        if cell is None or cell == self.dock or not self.last_trip_progressed:
            return None
        home = self._taut_home(cell)
        if home is None or 2 * self._travel(path_length(home)) > self.energy.usable + _EPS:
            return None
        return cell, home[::-1]

    @property
    def last_trip_progressed(self) -> bool:
        return getattr(self, "_progress", True)

    def _restart(self) -> tuple[Cell, list[Cell]] | None:
        """The strategy's start target with the taut way there, affordable both ways.

        A candidate with no known way from the dock is deferred (sealed, or seen through a
        crack), one whose round trip exceeds E0 is beyond reach; both are given up until the
        known map has grown, and the next candidate is taken.
        """
        revived = False
        while True:
            cell = self._start_candidate()
            if cell is None:
                if not revived and (self._revive(self.deferred) | self._revive(self.beyond)):
                    revived = True
                    continue
                return None
            home = self._taut_home(cell)
            if home is None:
                self._exclude(cell, self.deferred)
            elif 2 * self._travel(path_length(home)) > self.energy.usable + _EPS:
                self._exclude(cell, self.beyond)
            else:
                return cell, home[::-1]

    def _start_candidate(self) -> Cell | None:
        if self._wave:
            self.etm_state = etm.CP0
            return self._closest_to_dock()
        if self.config.restart == "coarse":
            found = etm.escape_target(self.grid, self.maps, self.dock, self.config.coarse_radius)
            if found is None:
                return None
            self.etm_state = etm.cp_level(found[0])
            return found[1]
        prefer = None
        if self.retreat_from is not None:
            dr = -1 if self.retreat_heading[0] < 0 else 1
            prefer = (self.retreat_from[0] + dr, self.retreat_from[1])
        self.etm_state = etm.cp_level(0)
        return etm.plateau_target(self.grid, self.maps.field, self.dock, prefer)

    def _closest_to_dock(self) -> Cell | None:
        """The target with the shortest known way home (ties: highest B, then row-major); if no
        target has one, all are deferred and None is returned."""
        g = self.grid
        if not self.maps.level(self.maps.top).n_t.any():
            return None
        r0, c0, dist = self._fields().window()
        h, w = dist.shape
        targets = g.target[r0:r0 + h, c0:c0 + w]  # targets are known free: all inside the window
        open_ = targets & np.isfinite(dist)
        if not open_.any():  # seen free, but no known way there from the dock (yet)
            for r, c in np.argwhere(targets):
                self._exclude((int(r) + r0, int(c) + c0), self.deferred)
            return None
        cells = np.argwhere(open_)
        d = dist[cells[:, 0], cells[:, 1]]
        cells += (r0, c0)
        k = np.lexsort((cells[:, 1], cells[:, 0], -self.maps.field[cells[:, 0], cells[:, 1]], d))[0]
        return int(cells[k, 0]), int(cells[k, 1])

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
        if d > 0:
            self.heading = ((cell[0] - self.position[0]) / d, (cell[1] - self.position[1]) / d)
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
        does not is the taut path computed, and then kept for the retreat from ``cell``.
        """
        if self._affordable(move, self._fields().distance(cell)):
            return True
        path = self._taut_home(cell)
        if path is None or not self._affordable(move, path_length(path)):
            return False
        self._safe = (cell, path)
        return True

    def _affordable(self, move: float, home_cells: float) -> bool:
        need = move + self._travel(home_cells) + self.energy.reserve + self.margin
        return self.energy_left + _EPS >= need

    def _choose(self) -> etm.Choice | None:
        return self._choose_wave() if self._wave else self._choose_etm()

    def _choose_etm(self) -> etm.Choice | None:
        """CP⁰, else keep the transit goal, else escape through the coarse levels."""
        cfg = self.config
        choice = etm.cp0(self.grid, self.maps.field, self.vis, self.position, self.heading,
                         cfg.level0_radius, cfg.turn_weight)
        if choice is not None:
            self.plan, self.goal = [], None
            return choice
        if self.goal is not None and self.plan and self.grid.is_target(self.goal):
            nxt = self.plan[0]
            tasks = nxt == self.goal and etm.tasks_on_arrival(self.grid, nxt)
            return etm.Choice(nxt, tasks, self.etm_state)
        revived = False
        while True:
            found = etm.escape_target(self.grid, self.maps, self.position, cfg.coarse_radius)
            if found is None:
                if not revived and self._revive(self.deferred):
                    revived = True
                    continue
                self.plan, self.goal = [], None
                return None
            level, cell = found
            path = self._taut_way(self.position, cell)
            if path is None:
                self._exclude(cell, self.deferred)
                continue
            self.plan, self.goal = path[1:], cell
            nxt = self.plan[0]
            tasks = nxt == cell and etm.tasks_on_arrival(self.grid, nxt)
            return etm.Choice(nxt, tasks, etm.cp_level(level))

    def _choose_wave(self) -> etm.Choice | None:
        """The wavefront rule; a transit already under way is kept while its goal is a target
        and no target has turned up next to the vehicle."""
        g = self.grid
        if (self.plan and self.goal is not None and g.is_target(self.goal) and not g.is_target(self.position)
                and not any(g.is_target(n) for n in _orth(self.position))):
            nxt = self.plan[0]
            return etm.Choice(nxt, nxt == self.goal, etm.cp_level(1))
        revived = False
        homeward = self._homeward()
        while True:
            path = wavefront.choose(g, self.lattice, self.home, self._rank(), self.position,
                                    self.heading, homeward)
            if path is not None:
                self.plan, self.goal = list(path), path[-1]
                state = etm.CP0 if len(path) == 1 else etm.cp_level(1)
                return etm.Choice(path[0], len(path) == 1, state)
            for r, c in np.argwhere(g.target):  # left targets have no known way from here
                self._exclude((int(r), int(c)), self.deferred)
            if revived or not self._revive(self.deferred):
                self.plan, self.goal = [], None
                return None
            revived = True

    def _homeward(self) -> bool:
        """Is the trip on its way home (see :func:`wavefront.inward`)?"""
        spare = self.energy_left - self.energy.reserve - self.margin
        per_cell = self.energy.cost(self.config.cell_m, "coverage")
        return wavefront.inward(spare, per_cell, self._fields().distance(self.position))

    def _begin_retreat(self, final: bool) -> Step | None:
        """Head home from here on the shorter of the taut way and the one checked last."""
        self.plan, self.goal = [], None
        if not final:
            self.retreat_from, self.retreat_heading = self.position, self.heading
        self.phase = "retreat"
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

    # --- copies and saved state -----------------------------------------------------------------
    def copy(self) -> "EpsilonStarPlus":
        new = EpsilonStarPlus.__new__(EpsilonStarPlus)
        new.__dict__.update(self.__dict__)
        new.grid = self.grid.copy()
        new.maps = self.maps.copy()
        new.vis = self.vis.copy(new.grid.blocked)
        new._changed = list(self._changed)
        self._own_fields = new._own_fields = False
        new.plan = list(self.plan)
        new.deferred, new.beyond, new.lengths = dict(self.deferred), dict(self.beyond), dict(self.lengths)
        return new

    _ARRAYS = ("states", "sensed", "blocked", "excluded", "target")
    _SCALARS = ("energy_left", "trips", "done", "needs_recharge", "phase", "etm_state", "trip_covered",
                "covered", "epoch")

    def to_dict(self) -> dict:
        """Everything needed to carry on after a crash, as plain JSON types."""
        d = {"config": self.config.to_dict(), "position": list(self.position), "heading": list(self.heading)}
        d.update({k: getattr(self, k) for k in self._SCALARS})
        d["arrays"] = {k: _pack(getattr(self.grid, k)) for k in self._ARRAYS}
        d["plan"] = [list(c) for c in self.plan]
        d["goal"] = list(self.goal) if self.goal is not None else None
        d["retreat_from"] = list(self.retreat_from) if self.retreat_from is not None else None
        d["retreat_heading"] = list(self.retreat_heading)
        d["progress"] = self.last_trip_progressed
        d["deferred"] = [[r, c, ep] for (r, c), ep in sorted(self.deferred.items())]
        d["beyond"] = [[r, c, ep] for (r, c), ep in sorted(self.beyond.items())]
        d["lengths"] = dict(self.lengths)
        d["safe"] = None if self._safe is None else [list(self._safe[0]), [list(c) for c in self._safe[1]]]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "EpsilonStarPlus":
        p = cls(PlannerConfig.from_dict(d["config"]))
        for k in cls._ARRAYS:
            getattr(p.grid, k)[...] = _unpack(d["arrays"][k], p.grid.shape)
        for k in cls._SCALARS:
            setattr(p, k, d[k])
        p.position, p.heading = tuple(d["position"]), tuple(d["heading"])
        p.plan = [tuple(c) for c in d["plan"]]
        p.goal = tuple(d["goal"]) if d["goal"] is not None else None
        p.retreat_from = tuple(d["retreat_from"]) if d["retreat_from"] is not None else None
        p.retreat_heading = tuple(d["retreat_heading"])
        p._progress = d["progress"]
        p.deferred = {(r, c): ep for r, c, ep in d["deferred"]}
        p.beyond = {(r, c): ep for r, c, ep in d["beyond"]}
        p.lengths = dict(d["lengths"])
        safe = d.get("safe")
        p._safe = None if safe is None else (tuple(safe[0]), [tuple(c) for c in safe[1]])
        g = p.grid
        p.maps.recount((g.states == U) & ~g.excluded, g.target)
        p._changed, p._lost_free = [], False
        for r, c in np.argwhere(~g.blocked):
            p.lattice.set_free((int(r), int(c)), True)
        p.home.rebuild()
        return p


def _pack(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a).tobytes()).decode("ascii")


def _unpack(s: str, shape: tuple[int, int]) -> np.ndarray:
    raw = np.frombuffer(base64.b64decode(s), dtype=np.uint8)
    return raw.reshape(shape)
