"""The wavefront coverage rule: clear the pocket you are next to, and come home covering.

ε*'s level-0 rule climbs the potential B inside a 7 x 7 window and jumps to the best cell it
can see; among scattered obstacles that leaves single cells and small pockets behind, and
each of them costs a detour, often a whole trip, later. This rule moves one cell at a time
and orders the 4-neighbour targets by:

1. the size of the pocket each one leads into: the targets 4-connected to it through
   targets, counted up to :data:`POCKET`. The cell the vehicle just covered may have split
   the targets in two; the smaller part is covered now, while the vehicle is next to it
   (every pocket the vehicle leaves behind touches the cell that cut it off, so this is the
   one moment it is cheap);
2. on the way out, Warnsdorff's rule: the fewest target neighbours of its own (a cell with
   one way in is covered now), then the farthest from the dock; on the way home
   (:func:`inward`: the energy left no longer pays for covering the whole way home) the
   closest to the dock first, then Warnsdorff, so the last part of each trip covers cells
   on the way home instead of flying home over covered ground;
3. straight on, then the lowest (row, col).

With no target next to the vehicle it goes to the closest target by the lattice's exact
octile distance over known-free cells (BWave's wavefront), on the way home it goes to the
one that adds the least to the way home (distance there + its home distance, an A* towards
the dock); ties go to the highest B, then row-major. The path there is pulled taut.

Pure functions of the planner's knowledge; the energy monitor is the planner's.
"""
from __future__ import annotations

from ..geometry import Cell
from .grid import Grid
from .lattice import HomeField, Lattice
from .search import nearest
from .segments import pull_taut

_ORTH = ((-1, 0), (1, 0), (0, -1), (0, 1))
POCKET = 24  # pockets up to this many targets are covered before the vehicle moves on
HOMEWARD_SLACK = 5.0  # cells of covering detour allowed for on the way home


def inward(energy_for_coverage: float, cover_cost_per_cell: float, home_cells: float) -> bool:
    """Is it time to head home covering? True once the energy left, beyond what the energy
    monitor holds back, no longer pays for covering the whole way home plus a small detour."""
    return energy_for_coverage <= cover_cost_per_cell * (home_cells + HOMEWARD_SLACK)


def pocket_size(grid: Grid, cell: Cell, cap: int = POCKET) -> int:
    """Targets 4-connected to ``cell`` through targets, counted up to ``cap``."""
    return _Window(grid, cell, cap).pocket(cell)


def degree(grid: Grid, cell: Cell, besides: Cell) -> int:
    """Target 4-neighbours of ``cell`` other than ``besides``."""
    return _Window(grid, cell, 1).degree(cell, besides)


class _Window:
    """The targets around a cell as nested lists: the rule reads a few hundred cells per
    decision, and numpy's per-element access costs more than the whole search."""

    def __init__(self, grid: Grid, centre: Cell, cap: int) -> None:
        rows, cols = grid.shape
        reach = cap + 1
        self.r0, self.c0 = max(centre[0] - reach, 0), max(centre[1] - reach, 0)
        self.r1, self.c1 = min(centre[0] + reach + 1, rows), min(centre[1] + reach + 1, cols)
        self.t = grid.target[self.r0:self.r1, self.c0:self.c1].tolist()
        self.edge = (self.r0 > 0, self.c0 > 0, self.r1 < rows, self.c1 < cols)
        self.cap = cap
        self.sizes: dict[tuple[int, int], int] = {}  # window cells whose pocket size is known

    def is_target(self, r: int, c: int) -> bool:
        r, c = r - self.r0, c - self.c0
        return 0 <= r < len(self.t) and 0 <= c < len(self.t[0]) and self.t[r][c]

    def degree(self, cell: Cell, besides: Cell) -> int:
        r, c = cell
        return sum(1 for dr, dc in _ORTH if (r + dr, c + dc) != besides and self.is_target(r + dr, c + dc))

    def pocket(self, cell: Cell) -> int:
        """Size of ``cell``'s target component, up to ``cap`` (a component reaching the edge of
        the window is as big as the cap)."""
        t, cap = self.t, self.cap
        h, w = len(t), len(t[0])
        start = (cell[0] - self.r0, cell[1] - self.c0)
        if start in self.sizes:
            return self.sizes[start]
        seen = {start}
        todo = [start]
        size = None
        while todo and len(seen) < cap:
            r, c = todo.pop()
            for dr, dc in _ORTH:
                rr, cc = r + dr, c + dc
                if (rr, cc) in seen or not (0 <= rr < h and 0 <= cc < w) or not t[rr][cc]:
                    continue
                if rr in (0, h - 1) and self.edge[0 if rr == 0 else 2] or cc in (0, w - 1) and self.edge[1 if cc == 0 else 3]:
                    size = cap
                    break
                seen.add((rr, cc))
                todo.append((rr, cc))
            if size is not None:
                break
        if size is None:
            size = min(len(seen), cap)
        for k in seen:  # the same component (or at least cap big, like this one)
            self.sizes[k] = size
        return size


def neighbour_target(grid: Grid, home: HomeField, pos: Cell, heading: tuple[float, float],
                     homeward: bool) -> Cell | None:
    """The 4-neighbour target to cover next (rules 1-3), or None."""
    win = _Window(grid, pos, POCKET)
    cands = [(pos[0] + dr, pos[1] + dc) for dr, dc in _ORTH if win.is_target(pos[0] + dr, pos[1] + dc)]
    if len(cands) <= 1:
        return cands[0] if cands else None
    hr, hc = round(heading[0], 9), round(heading[1], 9)

    def key(cell: Cell):
        straight = (float(cell[0] - pos[0]), float(cell[1] - pos[1])) == (hr, hc)
        deg, h = win.degree(cell, pos), home.distance(cell)
        order = (h, deg) if homeward else (deg, -h)
        return (win.pocket(cell),) + order + (not straight, cell)

    return min(cands, key=key)


def choose(grid: Grid, lattice: Lattice, home: HomeField, rank, pos: Cell, heading: tuple[float, float],
           homeward: bool) -> list[Cell] | None:
    """The waypoints from ``pos`` to the next cell to cover (that cell last), or None if no
    target is reachable from ``pos``. ``[pos]`` means: task the cell the vehicle is on."""
    if grid.is_target(pos):
        return [pos]
    cell = neighbour_target(grid, home, pos, heading, homeward)
    if cell is not None:
        return [cell]
    found = nearest(lattice, pos, grid.target, rank, home, homeward)
    if found is None:
        return None
    return pull_taut(lattice.clear, found[1])[1:]
