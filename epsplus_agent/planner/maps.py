"""MAPS: the multiscale tiling and its potentials, updated incrementally.

Level 0 is the ε-cell grid with potential -1 (obstacle or excluded), 0 (explored) or B
(unexplored), where B is constant along a column and rises by one per column from east (1)
to west (number of columns). Coarse levels 1..L come from recursive ceil/floor bisection of
the row and column index ranges (notes §1): the tiling is the product of one partition per
axis, so a cell's ancestor at a level is found from two small lookup tables.

A coarse cell's potential is p_U * mean(B) (Eq. 3 as written), p_U counted over all ε-cells
of the coarse cell. Each changed ε-cell updates one ancestor per level (O(L) per change); the
pyramid is never rebuilt. Besides U cells we count *targets* (U cells seen free and not
excluded): a coarse cell is only worth escaping to if it holds a target, since unseen U cells
may be obstacles (see docs/algorithm.md).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import Cell

Piece = tuple[int, int]


def column_field(shape: tuple[int, int]) -> np.ndarray:
    """The paper's exogenous field B: column plateaus, 1 in the east column up to ``cols`` in the west."""
    rows, cols = shape
    return np.tile(np.arange(cols, 0, -1, dtype=np.int32), (rows, 1))


def _split(pieces: list[Piece]) -> list[Piece]:
    out: list[Piece] = []
    for a, b in pieces:
        if b - a >= 2:
            m = a + (b - a + 1) // 2
            out += [(a, m), (m, b)]
        else:
            out.append((a, b))
    return out


def tiling_pieces(shape: tuple[int, int]) -> list[tuple[list[Piece], list[Piece]]]:
    """(row pieces, column pieces) for levels 1..L, finest coarse level first.

    Top-down: split the whole area in two per axis, and keep splitting while the largest
    piece is at least 4 wide (so no split yields a piece narrower than 2 from it). A
    50 x 50 grid gives widths 25, 13, 7, 4, 2 (L = 5); 8 x 8 gives 4, 2 (L = 2). A grid too
    small to split gets one coarse level holding the whole area, so escapes still work.
    """
    rows, cols = [(0, shape[0])], [(0, shape[1])]
    levels = []
    while max(b - a for a, b in rows + cols) >= 4:
        rows, cols = _split(rows), _split(cols)
        levels.append((rows, cols))
    if not levels:
        levels.append((rows, cols))
    return levels[::-1]


@dataclass
class Level:
    """One coarse level: its partition, per-cell sizes, mean B and live counts."""

    row_pieces: list[Piece]
    col_pieces: list[Piece]
    row_of: np.ndarray  # ε-row -> coarse row index
    col_of: np.ndarray
    size: np.ndarray  # ε-cells per coarse cell
    bmean: np.ndarray  # mean B per coarse cell
    n_u: np.ndarray  # U cells not excluded
    n_t: np.ndarray  # targets

    def index(self, cell: Cell) -> tuple[int, int]:
        return int(self.row_of[cell[0]]), int(self.col_of[cell[1]])

    def bounds(self, idx: tuple[int, int]) -> tuple[int, int, int, int]:
        (r0, r1), (c0, c1) = self.row_pieces[idx[0]], self.col_pieces[idx[1]]
        return r0, r1, c0, c1

    def potential(self) -> np.ndarray:
        return self.n_u / self.size * self.bmean


def _lookup(pieces: list[Piece], n: int) -> np.ndarray:
    out = np.empty(n, dtype=np.int32)
    for i, (a, b) in enumerate(pieces):
        out[a:b] = i
    return out


def _block_sum(values: np.ndarray, rp: list[Piece], cp: list[Piece]) -> np.ndarray:
    rstarts = [a for a, _ in rp]
    cstarts = [a for a, _ in cp]
    return np.add.reduceat(np.add.reduceat(values, rstarts, axis=0), cstarts, axis=1)


class Maps:
    """Level-0 potentials plus the coarse pyramid of counts."""

    def __init__(self, shape: tuple[int, int], field: np.ndarray | None = None) -> None:
        self.shape = shape
        self.field = column_field(shape) if field is None else np.asarray(field, dtype=np.int32)
        if self.field.shape != tuple(shape) or (self.field < 1).any():
            raise ValueError("the field B must match the grid and be >= 1 everywhere")
        self.levels: list[Level] = []
        ones = np.ones(shape, dtype=np.int64)
        for rp, cp in tiling_pieces(shape):
            size = _block_sum(ones, rp, cp)
            bsum = _block_sum(self.field.astype(np.int64), rp, cp)
            self.levels.append(
                Level(rp, cp, _lookup(rp, shape[0]), _lookup(cp, shape[1]), size,
                      bsum / size, size.astype(np.int32).copy(), np.zeros_like(size, dtype=np.int32))
            )

    @property
    def top(self) -> int:
        """L, the coarsest level number (levels are numbered 1..L)."""
        return len(self.levels)

    def level(self, number: int) -> Level:
        return self.levels[number - 1]

    def change(self, cell: Cell, d_u: int, d_t: int) -> None:
        """A cell left/joined the U or target sets: one ancestor per level."""
        r, c = cell
        for lv in self.levels:
            idx = (lv.row_of[r], lv.col_of[c])
            if d_u:
                lv.n_u[idx] += d_u
            if d_t:
                lv.n_t[idx] += d_t

    def recount(self, u_mask: np.ndarray, t_mask: np.ndarray) -> None:
        """Rebuild counts from masks (only when restoring a saved state)."""
        for lv in self.levels:
            lv.n_u = _block_sum(u_mask.astype(np.int64), lv.row_pieces, lv.col_pieces).astype(np.int32)
            lv.n_t = _block_sum(t_mask.astype(np.int64), lv.row_pieces, lv.col_pieces).astype(np.int32)

    def copy(self) -> "Maps":
        new = Maps.__new__(Maps)
        new.shape, new.field = self.shape, self.field
        new.levels = [
            Level(lv.row_pieces, lv.col_pieces, lv.row_of, lv.col_of, lv.size, lv.bmean,
                  lv.n_u.copy(), lv.n_t.copy())
            for lv in self.levels
        ]
        return new
