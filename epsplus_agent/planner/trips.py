"""The start of a trip: where the next trip begins after a recharge, and the advance there.

A mixin of :class:`~epsplus_agent.planner.epsplus.EpsilonStarPlus`. The strategy decides the
start target (the target closest to the dock, the highest unexplored plateau, the coarse-cell
climb, or where the last retreat began); targets with no known way or no affordable round
trip are given up here until the known map grows.
"""
from __future__ import annotations

import numpy as np

from ..geometry import Cell
from . import etm
from .config import _EPS
from .visibility import path_length


class Trips:
    """Trip starts of :class:`EpsilonStarPlus` (it owns the state and the energy model)."""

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
        if home is None or 2 * self._way_cost(home) > self.energy.usable + _EPS:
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
            elif 2 * self._way_cost(home) > self.energy.usable + _EPS:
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

    def _way_cost(self, path: list[Cell]) -> float:
        """Travel along ``path``: its metres, and a turn at each of its corners and onto it."""
        return self._travel(path_length(path)) + self.energy.turns(len(path) - 1, "advance")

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
