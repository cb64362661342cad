"""What the planner knows: cells seen free, obstacles, explored cells, and the ways home on them.

A mixin of :class:`~epsplus_agent.planner.epsplus.EpsilonStarPlus`. Every change to the grid
goes through here so that the counts in the maps, the known-free lattice and the home field
stay in step with it; the decision loop only reads them.
"""
from __future__ import annotations

from typing import Iterable

import numpy as np

from ..geometry import Cell
from .grid import E, O, U
from .lattice import HomeField
from .search import astar
from .segments import pull_taut


class Knowledge:
    """Knowledge updates and queries of :class:`EpsilonStarPlus` (it owns the state)."""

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
        self._leave_unknown(cell)
        g.states[cell] = O
        if g.sensed[cell]:
            self.vis.obstacle_on_free()
        g.sensed[cell] = False
        if not g.blocked[cell]:
            g.blocked[cell] = True
            self._changed.append(cell)
            self._lost_free = True
        return True

    def _leave_unknown(self, cell: Cell) -> None:
        """A U cell becomes O or E: it is no target and no longer counts in MAPS' unknown cells."""
        g = self.grid
        if g.target[cell]:
            g.target[cell] = False
            self.maps.change(cell, 0, -1)
        if not g.excluded[cell]:
            self.maps.change(cell, -1, 0)
        g.excluded[cell] = False

    def _set_explored(self, cell: Cell) -> None:
        g = self.grid
        self._set_known_free(cell)
        if g.states[cell] != U:
            return
        self._leave_unknown(cell)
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

    def learn_from(self, other: "Knowledge") -> bool:
        """Take up what ``other`` (a state of the same map) knows and this one does not.

        A planner copy made when a leg was planned knows the map as it was then; by the time
        the vehicle passes its step, the committed state may know more. Without this, adopting
        the copy forgot every cell seen in between (a waypoint the mission flies to was then
        "not known free" and the vehicle was stopped for nothing). True if an obstacle was new.
        """
        mine, theirs = self.grid, other.grid
        free = np.argwhere(theirs.sensed & ~mine.sensed)
        obstacles = np.argwhere((theirs.states == O) & (mine.states == U))
        if not len(free) and not len(obstacles):
            return False
        return self.observe(free, obstacles)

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
