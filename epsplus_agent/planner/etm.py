"""The ε* supervisor (Exploratory Turing Machine): CP⁰ local choice, CP^ℓ escapes, FN.

These are pure functions of what the planner knows; the planner (epsplus.py) runs them once
per decision and keeps the ETM state name for reporting. Deterministic throughout: the
paper's random pick I(·) in CP^ℓ is replaced by the closest target (notes §7), and every tie
is broken by cost, then by the lowest (row, col).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..geometry import Cell
from .grid import Grid
from .maps import Maps
from .visibility import Visibility

ST, CP0, WT, FN = "ST", "CP0", "WT", "FN"


def cp_level(level: int) -> str:
    return f"CP{level}"


@dataclass(frozen=True)
class Choice:
    """A waypoint and whether the cell is tasked when the vehicle gets there."""

    cell: Cell
    tasks: bool
    state: str


def turn_deg(heading: tuple[float, float], frm: Cell, to: Cell) -> float:
    """|bearing to ``to`` - heading| in degrees (0..180); heading is a (drow, dcol) vector."""
    dr, dc = to[0] - frm[0], to[1] - frm[1]
    if dr == 0 and dc == 0:
        return 0.0
    a = math.atan2(dr, dc) - math.atan2(heading[0], heading[1])
    return abs(math.degrees((a + math.pi) % (2 * math.pi) - math.pi))


def move_cost(heading: tuple[float, float], frm: Cell, to: Cell, turn_weight: float) -> float:
    """Eq. 5: C_Tr * d + C_Tu * θ with C_Tr = 1 per cell width."""
    return math.hypot(to[0] - frm[0], to[1] - frm[1]) + turn_weight * turn_deg(heading, frm, to)


def tasks_on_arrival(grid: Grid, cell: Cell) -> bool:
    """ε* tasks a U cell unless both plateau neighbours are unexplored (go to the run's end first)."""
    up, down = (cell[0] - 1, cell[1]), (cell[0] + 1, cell[1])
    return not (grid.is_target(up) and grid.is_target(down))


def cp0(grid: Grid, field: np.ndarray, vis: Visibility, pos: Cell, heading: tuple[float, float],
        radius: int, turn_weight: float) -> Choice | None:
    """Level-0 decision (Algorithm 1, lines 1-12). None means D⁰ is empty."""
    if grid.is_target(pos):
        up, down = (pos[0] - 1, pos[1]), (pos[0] + 1, pos[1])
        if grid.is_target(up) and grid.is_target(down):
            best = min((up, down), key=lambda m: (move_cost(heading, pos, m, turn_weight), m))
            return Choice(best, tasks_on_arrival(grid, best), CP0)
        return Choice(pos, True, WT)
    rows, cols = grid.shape
    r0, r1 = max(pos[0] - radius, 0), min(pos[0] + radius + 1, rows)
    c0, c1 = max(pos[1] - radius, 0), min(pos[1] + radius + 1, cols)
    found = np.argwhere(grid.target[r0:r1, c0:c1])
    if len(found) == 0:
        return None
    found += (r0, c0)
    pot = field[found[:, 0], found[:, 1]]
    costs = [move_cost(heading, pos, (int(r), int(c)), turn_weight) for r, c in found]
    order = np.lexsort((found[:, 1], found[:, 0], costs, -pot))
    for i in order:
        cell = (int(found[i, 0]), int(found[i, 1]))
        if vis.visible(pos, cell):
            return Choice(cell, tasks_on_arrival(grid, cell), CP0)
    return None


def escape_target(grid: Grid, maps: Maps, frm: Cell, radius: int) -> tuple[int, Cell] | None:
    """CP^ℓ (Algorithm 1, lines 13-18): the closest target in the best coarse cell near ``frm``.

    Climbs from level 1; the top level is searched globally (it has at most 2 x 2 cells). A
    coarse cell qualifies if its potential is positive and it still holds a target. None
    means FN: nothing anywhere is left to task.
    """
    for number in range(1, maps.top + 1):
        lv = maps.level(number)
        i, j = lv.index(frm)
        nr, nc = lv.n_t.shape
        if number == maps.top:
            r0, r1, c0, c1 = 0, nr, 0, nc
        else:
            r0, r1 = max(i - radius, 0), min(i + radius + 1, nr)
            c0, c1 = max(j - radius, 0), min(j + radius + 1, nc)
        ok = (lv.n_t[r0:r1, c0:c1] > 0) & (lv.n_u[r0:r1, c0:c1] > 0)
        if not ok.any():
            continue
        pot = np.where(ok, lv.potential()[r0:r1, c0:c1], -np.inf)
        best = np.argwhere(pot == pot.max()) + (r0, c0)
        if len(best) > 1:
            dist = [abs(int(a) - i) + abs(int(b) - j) for a, b in best]
            best = best[np.lexsort((best[:, 1], best[:, 0], dist))]
        idx = (int(best[0, 0]), int(best[0, 1]))
        return number, closest_target(grid, lv.bounds(idx), frm)
    return None


def closest_target(grid: Grid, bounds: tuple[int, int, int, int], frm: Cell) -> Cell:
    r0, r1, c0, c1 = bounds
    found = np.argwhere(grid.target[r0:r1, c0:c1]) + (r0, c0)
    d2 = (found[:, 0] - frm[0]) ** 2 + (found[:, 1] - frm[1]) ** 2
    k = np.lexsort((found[:, 1], found[:, 0], d2))[0]
    return int(found[k, 0]), int(found[k, 1])


def plateau_target(grid: Grid, field: np.ndarray, frm: Cell, prefer: Cell | None = None) -> Cell | None:
    """Restart choice: a target on the highest unexplored plateau, the closest one to ``frm``.

    ``prefer`` (the cell next to where the last retreat began, along the plateau) wins when it
    is on that plateau, so an interrupted sweep is continued instead of restarted from its
    other end. Runs once per trip over the whole grid (numpy), never per decision.
    """
    pot = np.where(grid.target, field, 0)
    top = int(pot.max())
    if top <= 0:
        return None
    if prefer is not None and grid.is_target(prefer) and field[prefer] == top:
        return prefer
    cells = np.argwhere(pot == top)
    d2 = (cells[:, 0] - frm[0]) ** 2 + (cells[:, 1] - frm[1]) ** 2
    k = np.lexsort((cells[:, 1], cells[:, 0], d2))[0]
    return int(cells[k, 0]), int(cells[k, 1])
