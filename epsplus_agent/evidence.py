"""Sonar evidence over a whole mission: what the planner is told is an obstacle, and what free.

The planner's obstacles are permanent (ε* never un-blocks a cell), so what it is told must be
what the sonar has agreed on, not what one sweep happened to say. One sweep's verdict let a
single short echo (2 cm of range noise at a cell's edge, a beam grazing a door post) close a
doorway for good: on the rooms map with noise the agent finished with two whole rooms, 4 % of
the cells, never entered. Here every sweep's counts add up, cell by cell, and a cell is

- an obstacle once its echoes weigh at least ``min_blames`` (two echoes, or four stray ones) and
  outweigh the beams that passed through it;
- free once the beams through it outnumber its echoes more than ``free_ratio`` to one;
- else still unknown, which the planner treats as blocked: an obstacle seen once is never a
  way through, only not yet a wall.

The counts go into the state file with the planner, so that a restarted agent judges its first
sweeps against the whole mission's, as an uninterrupted one would, not against none.
"""
from __future__ import annotations

from collections import Counter

import numpy as np

from .errors import UserError
from .geometry import Cell
from .planner.state import pack, unpack
from .sonar import Observation


class Evidence:
    """Beams through and echoes from each cell of the grid, summed over every sweep taken."""

    def __init__(self, shape: tuple[int, int], min_blames: float = 2.0, free_ratio: float = 2.0) -> None:
        self.shape = shape
        self.passes = np.zeros(shape)
        self.blames = np.zeros(shape)
        self.min_blames, self.free_ratio = min_blames, free_ratio

    def add(self, passes: Counter, blames: Counter) -> Observation:
        """One batch of counts in; the verdicts on the cells it touched out."""
        touched = self._add(self.passes, passes) | self._add(self.blames, blames)
        if not touched:
            return Observation(frozenset(), frozenset())
        cells = np.array(sorted(touched))
        p, b = self.passes[cells[:, 0], cells[:, 1]], self.blames[cells[:, 0], cells[:, 1]]
        wall = (b >= self.min_blames) & (b > p)
        free = (p > 0) & (p > self.free_ratio * b)
        as_cells = lambda mask: frozenset((int(r), int(c)) for r, c in cells[mask])  # noqa: E731
        return Observation(as_cells(free), as_cells(wall))

    def to_dict(self) -> dict:
        """The counts, for the state file (float32: they are whole or half numbers)."""
        return {"shape": list(self.shape), "passes": pack(self.passes.astype(np.float32)),
                "blames": pack(self.blames.astype(np.float32))}

    def restore(self, saved: dict | None) -> None:
        """Carry on from a state file's counts; none there (an older file), or for another
        grid, leaves them as they are."""
        if not saved or tuple(saved.get("shape", ())) != tuple(self.shape):
            return
        try:
            passes, blames = (unpack(saved[k], self.shape, np.float32).astype(float) for k in ("passes", "blames"))
        except (KeyError, TypeError, ValueError) as exc:
            raise UserError(f"the state file's sonar evidence is unreadable ({type(exc).__name__}: {exc})") from None
        self.passes, self.blames = passes, blames

    def _add(self, into: np.ndarray, counts: Counter) -> set[Cell]:
        rows, cols = self.shape
        cells = {c for c in counts if 0 <= c[0] < rows and 0 <= c[1] < cols}
        for c in cells:
            into[c] += counts[c]
        return cells

