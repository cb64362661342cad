"""Known-free cells as an 8-connected lattice with clearance, and exact octile distances on it.

Moves go to a 4-neighbour (1 cell) or to a diagonal neighbour (√2) when the two cells beside
the diagonal are known free too: the diagonal passes through their common corner, and a
segment touching a square the planner does not know free may scrape an obstacle (see
:mod:`segments`). Two 4-adjacent free cells are always joined, so everything 4-connected
to the dock is reachable.

Distances are exact: a length is n1 + n2·√2 (n1 straight moves, n2 diagonal ones) and is
always computed from the two counts, so equal lengths are equal floats whatever order they
were found in. A field and its rebuild from scratch therefore agree bit for bit, and so do
the paths read off it (ties go to a fixed neighbour order): a planner restored from a saved
state decides exactly as the one that saved it.

:class:`HomeField` keeps the distance from the dock to every known-free cell. Known-free
cells only ever get added (an obstacle found on a cell believed free is the exception, and
rebuilds the field), so distances only decrease and each addition is a small local
Dijkstra wave. Its ways home, and those pulled taut, share their tails: the way down from a
cell does not depend on where the walk started, so until the field next changes a way is
walked (and pulled taut) only as far as it takes to meet one found before. A trip's start
that re-checks a few dozen far targets, whose ways home merge, costs little more than one.
Searches from the vehicle over the lattice (the nearest goal, A*) are :mod:`search`'s.
"""
from __future__ import annotations

import heapq
import math
from array import array
from typing import Container

import numpy as np

from ..geometry import Cell
from .segments import pull_taut, walk

SQRT2 = math.sqrt(2.0)
_INF = math.inf
TOL = 1e-9  # distances closer than this are equal (searches over the lattice compare with it too)


class Lattice:
    """Free flags on a flat index with a one-cell blocked border (no bounds checks in loops)."""

    def __init__(self, shape: tuple[int, int]) -> None:
        rows, cols = shape
        self.shape = (rows, cols)
        self.width = w = cols + 2
        self.size = (rows + 2) * w
        self.free = bytearray(self.size)
        self.orth = (-w, w, -1, 1)
        # (diagonal offset, the two orthogonal offsets beside it)
        self.diag = ((-w - 1, -w, -1), (-w + 1, -w, 1), (w - 1, w, -1), (w + 1, w, 1))
        self.bbox = [rows, -1, cols, -1]  # known-free rows/cols: min, max, min, max

    def index(self, cell: Cell) -> int:
        return (cell[0] + 1) * self.width + cell[1] + 1

    def cell(self, i: int) -> Cell:
        return i // self.width - 1, i % self.width - 1

    def is_free(self, cell: Cell) -> bool:
        r, c = cell
        return 0 <= r < self.shape[0] and 0 <= c < self.shape[1] and bool(self.free[self.index(cell)])

    def set_free(self, cell: Cell, free: bool) -> None:
        self.free[self.index(cell)] = 1 if free else 0
        if free:
            b = self.bbox
            b[0], b[1], b[2], b[3] = min(b[0], cell[0]), max(b[1], cell[0]), min(b[2], cell[1]), max(b[3], cell[1])

    def clear(self, a: Cell, b: Cell) -> bool:
        """The straight segment between the two centres touches only known-free squares
        (:func:`segments.segment_clear` on the lattice's flags)."""
        free, w = self.free, self.width
        return all(free[(r + 1) * w + c + 1] for r, c in walk(a, b))

    def neighbours(self, i: int) -> list[tuple[int, bool]]:
        """Moves from flat index ``i``: (neighbour, diagonal?)."""
        f = self.free
        out = [(i + o, False) for o in self.orth if f[i + o]]
        out += [(i + o, True) for o, s1, s2 in self.diag if f[i + o] and f[i + s1] and f[i + s2]]
        return out

    def clone(self) -> "Lattice":
        new = Lattice.__new__(Lattice)
        new.__dict__.update(self.__dict__)
        new.free = bytearray(self.free)
        new.bbox = list(self.bbox)
        return new


def _length(n1: int, n2: int) -> float:
    return n1 + n2 * SQRT2


class HomeField:
    """Exact octile distance from one source cell to every known-free cell, kept up to date."""

    def __init__(self, lattice: Lattice, source: Cell) -> None:
        self.lat = lattice
        self.source = lattice.index(source)
        self._reset()

    def _reset(self) -> None:
        # flat arrays, not lists: the garbage collector walks every element of a list, and at a
        # million cells each of its passes stalled a decision by over 10 ms
        size = self.lat.size
        self.n1, self.n2 = array("q", bytes(8 * size)), array("q", bytes(8 * size))
        self.d = array("d", [_INF]) * size
        self._forget()

    def _forget(self) -> None:
        """Drop the ways home found so far: the field (or the lattice under it) has changed."""
        # index on a way home -> (that way as cells, the index's position on it)
        self._ways: dict[int, tuple[list[Cell], int]] = {}
        # kept vertex of a taut way home -> (that taut way, the vertex's position on it)
        self._tails: dict[Cell, tuple[list[Cell], int]] = {}

    def rebuild(self) -> None:
        """From scratch (a cell believed free turned out blocked, or a restored state)."""
        self._reset()
        if self.lat.free[self.source]:
            self.d[self.source] = 0.0
            self._wave([(0.0, self.source)])

    def added(self, cells: list[Cell]) -> None:
        """Cells that became known free (already set in the lattice): lower what they shorten."""
        self._forget()
        lat, d = self.lat, self.d
        heap: list[tuple[float, int]] = []
        if d[self.source] == _INF and lat.free[self.source]:
            d[self.source] = 0.0
            heap.append((0.0, self.source))
        touched = set()
        for cell in cells:
            i = lat.index(cell)
            touched.add(i)
            touched.update(i + o for o in lat.orth)  # a new cell also opens diagonals beside it
        for i in sorted(touched):
            if lat.free[i] and self._pull(i):
                heapq.heappush(heap, (d[i], i))
        self._wave(heap)

    def _pull(self, i: int) -> bool:
        """Lower d[i] through its neighbours; True if it fell."""
        d, n1, n2, free = self.d, self.n1, self.n2, self.lat.free
        best, a_best, b_best = d[i] - TOL, 0, 0
        found = False
        for o in self.lat.orth:
            j = i + o
            if free[j] and d[j] != _INF:
                v = (n1[j] + 1) + n2[j] * SQRT2
                if v < best:
                    best, a_best, b_best, found = v, n1[j] + 1, n2[j], True
        for o, s1, s2 in self.lat.diag:
            j = i + o
            if free[j] and free[i + s1] and free[i + s2] and d[j] != _INF:
                v = n1[j] + (n2[j] + 1) * SQRT2
                if v < best:
                    best, a_best, b_best, found = v, n1[j], n2[j] + 1, True
        if not found:
            return False
        d[i], n1[i], n2[i] = a_best + b_best * SQRT2, a_best, b_best
        return True

    def _wave(self, heap: list[tuple[float, int]]) -> None:
        d, n1, n2, free = self.d, self.n1, self.n2, self.lat.free
        orth, diag = self.lat.orth, self.lat.diag
        push, pop = heapq.heappush, heapq.heappop
        heapq.heapify(heap)
        while heap:
            di, i = pop(heap)
            if di > d[i] + TOL:
                continue
            a0, b0 = n1[i], n2[i]
            v = (a0 + 1) + b0 * SQRT2
            for o in orth:
                j = i + o
                if free[j] and v < d[j] - TOL:
                    d[j], n1[j], n2[j] = v, a0 + 1, b0
                    push(heap, (v, j))
            v = a0 + (b0 + 1) * SQRT2
            for o, s1, s2 in diag:
                j = i + o
                if free[j] and v < d[j] - TOL and free[i + s1] and free[i + s2]:
                    d[j], n1[j], n2[j] = v, a0, b0 + 1
                    push(heap, (v, j))

    def window(self) -> tuple[int, int, np.ndarray]:
        """(row0, col0, distances) over the bounding box of the known-free cells (every cell
        with a finite distance is inside it), for whole-area choices made with numpy."""
        r0, r1, c0, c1 = self.lat.bbox
        if r1 < r0:
            return 0, 0, np.full((0, 0), _INF)
        grid = np.frombuffer(self.d, dtype=float).reshape(self.lat.shape[0] + 2, self.lat.width)
        return r0, c0, grid[r0 + 1:r1 + 2, c0 + 1:c1 + 2].copy()

    def distance(self, cell: Cell) -> float:
        """Octile length (cells) of the shortest known-free way from ``cell`` to the source."""
        if not self.lat.is_free(cell):
            return _INF
        return self.d[self.lat.index(cell)]

    def path(self, cell: Cell) -> list[Cell] | None:
        """The lattice path ``cell`` -> source along falling distances (canonical ties), or None.

        Walked down only until it meets a way found before (from there it is that way's tail).
        """
        if self.distance(cell) == _INF:
            return None
        lat, ways = self.lat, self._ways
        head = descend(lat, self.d, lat.index(cell), self.source, stop=ways)
        way = [lat.cell(i) for i in head]
        if head[-1] in ways:
            known, k = ways[head[-1]]
            way += known[k + 1:]
        for k, i in enumerate(head):
            ways.setdefault(i, (way, k))
        return list(way)  # the caller's own copy: ``way`` is shared through ``ways``

    def taut_path(self, cell: Cell) -> list[Cell] | None:
        """:meth:`path` pulled taut on the lattice's clearance (:func:`segments.pull_taut`), or None;
        the taut tails are shared like the ways themselves."""
        path = self.path(cell)
        return None if path is None else pull_taut(self.lat.clear, path, self._tails)

    def clone(self, lattice: Lattice) -> "HomeField":
        new = HomeField.__new__(HomeField)
        new.lat, new.source = lattice, self.source
        new.n1, new.n2, new.d = array("q", self.n1), array("q", self.n2), array("d", self.d)
        new._forget()  # the copy is about to change (a planner clones the field it will update)
        return new


def descend(lat: Lattice, dist, start: int, goal: int, stop: Container[int] = ()) -> list[int]:
    """Indices from ``start`` to ``goal`` stepping to the neighbour the distance says is next.

    ``dist`` maps index -> distance to ``goal`` (a list, an array or a dict); the first
    neighbour in :meth:`Lattice.neighbours` order whose distance plus the move equals ours is
    taken. The walk ends early at the first index in ``stop`` (``start`` included).
    """
    free, orth, diag = lat.free, lat.orth, lat.diag
    get = (lambda k: dist.get(k, _INF)) if isinstance(dist, dict) else dist.__getitem__
    out = [start]
    i = start
    while i != goal and i not in stop:
        di = get(i)
        tol = 1e-6 * max(1.0, di)
        nxt = -1
        for o in orth:
            j = i + o
            if free[j] and abs(get(j) + 1.0 - di) <= tol:
                nxt = j
                break
        if nxt < 0:
            for o, s1, s2 in diag:
                j = i + o
                if free[j] and free[i + s1] and free[i + s2] and abs(get(j) + SQRT2 - di) <= tol:
                    nxt = j
                    break
        if nxt < 0:
            raise RuntimeError("distance field inconsistent with the lattice")
        i = nxt
        out.append(i)
    return out
