"""Straight segments between cell centres that keep a vehicle's clearance, and taut paths.

A vehicle has a width: a segment that touches an obstacle's square, even only at its corner,
scrapes it. So a segment is *clear* only if the closed segment between the two cell centres
meets no square of a cell the planner does not know to be free (unknown cells may be
obstacles). That is stricter than :func:`geometry.segment_blocked`, which lets a segment
slide along a wall or pass through a corner with one side free.

The test is exact: the segment is walked in integer arithmetic from one centre to the other;
when it passes through a grid vertex, the two cells beside the vertex are checked too.
"""
from __future__ import annotations

import math
from typing import Callable, Iterator

import numpy as np

from ..geometry import Cell


def _blocked_at(blocked: np.ndarray, r: int, c: int) -> bool:
    rows, cols = blocked.shape
    return not (0 <= r < rows and 0 <= c < cols) or bool(blocked[r, c])


def touched_cells(a: Cell, b: Cell) -> list[Cell]:
    """Every cell whose closed square meets the segment between the centres of ``a`` and ``b``."""
    return list(walk(a, b))


def walk(a: Cell, b: Cell) -> Iterator[Cell]:
    """:func:`touched_cells` one by one, from ``a`` (stop early when one is blocked)."""
    (r, c), (r1, c1) = a, b
    dr, dc = r1 - r, c1 - c
    sr, sc = (dr > 0) - (dr < 0), (dc > 0) - (dc < 0)
    adr, adc = abs(dr), abs(dc)
    yield r, c
    if adr == 0 or adc == 0:  # along a row or column: only the cells it runs through
        for k in range(1, adr + adc + 1):
            yield (r + sr * k, c) if adc == 0 else (r, c + sc * k)
        return
    # crossings of column lines at t = (2i+1)/(2 adc), of row lines at (2j+1)/(2 adr);
    # scaled by 2 adr adc they are the integers (2i+1) adr and (2j+1) adc
    i = j = 0
    while i < adc or j < adr:
        kx = (2 * i + 1) * adr if i < adc else math.inf
        ky = (2 * j + 1) * adc if j < adr else math.inf
        if kx < ky:
            c += sc
            i += 1
        elif ky < kx:
            r += sr
            j += 1
        else:  # through a grid vertex: the two cells beside it are touched at their corner
            yield r + sr, c
            yield r, c + sc
            r, c = r + sr, c + sc
            i, j = i + 1, j + 1
        yield r, c


def segment_clear(blocked: np.ndarray, a: Cell, b: Cell) -> bool:
    """True if the segment between the centres touches no blocked square (outside is blocked)."""
    return not any(_blocked_at(blocked, r, c) for r, c in walk(a, b))


def pull_taut(blocked: np.ndarray | Callable[[Cell, Cell], bool], cells: list[Cell],
              tails: dict[Cell, tuple[list[Cell], int]] | None = None) -> list[Cell]:
    """Drop the vertices of a clear polyline that a clear straight shortcut can skip.

    From each kept vertex the line runs straight on as far as it can: to the last vertex if
    that is in sight, else as far as doubling steps and then halving them find a vertex in
    sight. Each shortcut replaces a sub-path by a straight segment, so the result is never
    longer, and it keeps the same clearance. Consecutive vertices must already be joined
    by clear segments (lattice moves are). ``blocked`` is a bool grid, or the test itself
    (:meth:`lattice.Lattice.clear` reads the lattice's own flags, several times faster).

    ``tails`` shares work between polylines that, from any vertex they have in common, go on
    alike (the ways down one distance field): what happens after a kept vertex depends only
    on the polyline from there, so once a kept vertex has been pulled taut before, the rest
    is that earlier result. It maps a kept vertex to (an earlier result, its position there)
    and is filled in here; it is only valid for one field and one set of clear segments.
    """
    clear = blocked if callable(blocked) else (lambda p, q: segment_clear(blocked, p, q))
    n = len(cells)
    if n <= 2:
        return list(cells)
    out = [cells[0]]
    i = 0
    while i < n - 1:
        if tails is not None and cells[i] in tails:
            done, k = tails[cells[i]]
            out.extend(done[k + 1:])
            break
        if clear(cells[i], cells[-1]):
            out.append(cells[-1])
            break
        ok, step = i + 1, 1  # ok: furthest vertex known in sight
        while ok + step < n - 1 and clear(cells[i], cells[ok + step]):
            ok += step
            step *= 2
        bad = min(ok + step, n - 1)  # not in sight (or the last one, which is not)
        while bad - ok > 1:
            mid = (ok + bad) // 2
            if clear(cells[i], cells[mid]):
                ok = mid
            else:
                bad = mid
        out.append(cells[ok])
        i = ok
    if tails is not None:
        for k, cell in enumerate(out):
            tails.setdefault(cell, (out, k))
        return list(out)  # the caller's own copy: ``out`` is now shared through ``tails``
    return out
