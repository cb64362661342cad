"""Which cell to cover next: the two coverage rules of the planner.

A mixin of :class:`~epsplus_agent.planner.epsplus.EpsilonStarPlus`, which owns the state and asks
``_choose`` before every coverage move; the energy monitor there then decides whether the move
is paid for. Kept apart because the rules change (strategies come and go) while the monitor
and the trip loop around them do not:

* ``wavefront`` (:mod:`wavefront`): the nearest target by the wavefront's rank, a transit kept
  while its goal is still a target, homeward once the energy left says so;
* ``epsplus`` and ``resume``: ε*'s ETM, CP⁰ first, else the transit goal, else the escape
  through MAPS' coarse levels (:mod:`etm`).
"""
from __future__ import annotations

import numpy as np

from ..geometry import Cell
from . import etm, wavefront


def _orth(cell: Cell) -> list[Cell]:
    r, c = cell
    return [(r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)]


class CoverageRules:
    """The coverage choice of :class:`EpsilonStarPlus` (it owns the state and the energy model)."""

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

    def _rank(self):
        """Tie order of lattice indices for the wavefront: highest B first, then row-major."""
        field, width, size = self.maps.field, self.lattice.width, self.lattice.size
        return lambda i: -int(field[i // width - 1, i % width - 1]) * size + i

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
