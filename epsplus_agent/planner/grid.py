"""What the planner knows about each ε-cell: symbolic state U/E/O plus a "sensed free" flag.

The paper's symbolic state says whether a cell is tasked (E), an obstacle (O) or not yet
tasked (U). Seeing a cell free with the sonar does not task it, so it stays U, but the
project (notes §7) lets advance/retreat/transit paths cross it: ``passable`` is E or sensed
free. ``blocked`` (its negation) is what path segments are tested against, so unknown cells
block exactly like obstacles. ``target`` marks the cells ε* may choose as waypoints: U,
sensed free (so moving there is safe) and not excluded as unreachable.
"""
from __future__ import annotations

import numpy as np

from ..geometry import Cell

U, E, O = 0, 1, 2
STATE_NAMES = {U: "U", E: "E", O: "O"}


class Grid:
    """Plain numpy storage; the planner changes it through its own update methods."""

    def __init__(self, shape: tuple[int, int]) -> None:
        rows, cols = shape
        if rows <= 0 or cols <= 0:
            raise ValueError(f"grid shape must be positive, got {shape}")
        self.shape = (int(rows), int(cols))
        self.states = np.full(self.shape, U, dtype=np.int8)
        self.sensed = np.zeros(self.shape, dtype=bool)  # seen free by the sonar (or visited)
        self.blocked = np.ones(self.shape, dtype=bool)  # not known free: blocks path segments
        self.excluded = np.zeros(self.shape, dtype=bool)  # unreachable U cells, left out of coverage
        self.target = np.zeros(self.shape, dtype=bool)  # U & sensed & not excluded

    def inside(self, cell: Cell) -> bool:
        return 0 <= cell[0] < self.shape[0] and 0 <= cell[1] < self.shape[1]

    def known_free(self, cell: Cell) -> bool:
        return self.inside(cell) and not self.blocked[cell]

    def is_target(self, cell: Cell) -> bool:
        return self.inside(cell) and bool(self.target[cell])

    def copy(self) -> "Grid":
        new = Grid.__new__(Grid)
        new.shape = self.shape
        for name in ("states", "sensed", "blocked", "excluded", "target"):
            setattr(new, name, getattr(self, name).copy())
        return new
