"""Any-angle shortest paths over known-free cells: a visibility graph searched with A*.

Nodes are cell centres: the two endpoints plus the *corner vertices*, known-free cells that
sit diagonally next to a convex corner of the blocked set (an obstacle or an unknown cell
whose two neighbours sharing that corner are free). Taut paths bend only around such
corners, so these suffice in practice. An edge exists when the straight segment between
the two centres is clear by :func:`geometry.segment_blocked` on the planner's ``blocked``
array (unknown and obstacle cells block).

The vertex set is maintained incrementally: when a cell's blocked flag changes only its
3 x 3 neighbourhood is re-examined. Segments found clear are cached for good: cells only
ever go from blocked to free, except when an obstacle is found on a cell believed free,
and then the cache is dropped. A numpy pre-filter rejects most blocked candidate edges of
an A* expansion at once (a sample point strictly inside a blocked cell proves the segment
cuts it); survivors get the exact test.
"""
from __future__ import annotations

import heapq
import math

import numpy as np

from ..geometry import Cell, cell_centre, segment_blocked

_DIAGONALS = ((-1, -1), (-1, 1), (1, -1), (1, 1))
_SAMPLES_PER_CELL = 4


def _dist(a: Cell, b: Cell) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


def path_length(path: list[Cell]) -> float:
    """Length in cells of the polyline through the cell centres."""
    return sum(_dist(a, b) for a, b in zip(path, path[1:]))


class Visibility:
    """Corner vertices, a clear-segment cache and A* over them, on a shared ``blocked`` array."""

    def __init__(self, blocked: np.ndarray) -> None:
        self.blocked = blocked
        self.vertices: set[Cell] = set()
        self.clear: set[tuple[Cell, Cell]] = set()
        self._array: np.ndarray | None = None

    # --- incremental vertex set -------------------------------------------------------
    def _is_vertex(self, r: int, c: int) -> bool:
        b = self.blocked
        rows, cols = b.shape
        if b[r, c]:
            return False
        for dr, dc in _DIAGONALS:
            rr, cc = r + dr, c + dc
            if 0 <= rr < rows and 0 <= cc < cols and b[rr, cc] and not b[rr, c] and not b[r, cc]:
                return True
        return False

    def cell_changed(self, cell: Cell) -> None:
        """Re-examine the 3 x 3 block around a cell whose blocked flag flipped."""
        rows, cols = self.blocked.shape
        r0, c0 = cell
        for r in range(max(r0 - 1, 0), min(r0 + 2, rows)):
            for c in range(max(c0 - 1, 0), min(c0 + 2, cols)):
                if self._is_vertex(r, c):
                    if (r, c) not in self.vertices:
                        self.vertices.add((r, c))
                        self._array = None
                elif (r, c) in self.vertices:
                    self.vertices.discard((r, c))
                    self._array = None

    def obstacle_on_free(self) -> None:
        """A cell believed free is an obstacle after all: cached clear segments may be wrong."""
        self.clear.clear()

    def rebuild(self) -> None:
        """Recompute every vertex (only used when restoring a saved state)."""
        self.vertices = {(int(r), int(c)) for r, c in np.argwhere(~self.blocked) if self._is_vertex(r, c)}
        self._array = None

    def vertex_array(self) -> np.ndarray:
        if self._array is None:
            self._array = np.array(sorted(self.vertices), dtype=np.int64).reshape(-1, 2)
        return self._array

    # --- segments -----------------------------------------------------------------------
    def visible(self, a: Cell, b: Cell) -> bool:
        """True if the straight segment between the two cell centres crosses only known-free cells."""
        if a == b:
            return not self.blocked[a]
        key = (a, b) if a <= b else (b, a)
        if key in self.clear:
            return True
        if segment_blocked(self.blocked, cell_centre(a), cell_centre(b)):
            return False
        self.clear.add(key)
        return True

    def _surely_blocked(self, a: Cell, others: np.ndarray) -> np.ndarray:
        """For each row of ``others``: does a sample point fall strictly inside a blocked cell?"""
        if len(others) == 0:
            return np.zeros(0, dtype=bool)
        ay, ax = a[0] + 0.5, a[1] + 0.5
        oy, ox = others[:, 0] + 0.5, others[:, 1] + 0.5
        length = np.hypot(oy - ay, ox - ax)
        n = max(int(length.max() * _SAMPLES_PER_CELL) + 2, 2)
        t = (np.arange(1, n) / n)[None, :]
        ys = ay + (oy - ay)[:, None] * t
        xs = ax + (ox - ax)[:, None] * t
        ri, ci = np.floor(ys).astype(np.int64), np.floor(xs).astype(np.int64)
        inner = (np.abs(ys - np.round(ys)) > 1e-6) & (np.abs(xs - np.round(xs)) > 1e-6)
        rows, cols = self.blocked.shape
        ri, ci = np.clip(ri, 0, rows - 1), np.clip(ci, 0, cols - 1)
        return (self.blocked[ri, ci] & inner).any(axis=1)

    # --- search -------------------------------------------------------------------------
    def shortest_path(self, start: Cell, goal: Cell, limit: float = math.inf) -> list[Cell] | None:
        """Shortest polyline start -> goal through known-free cells, or None.

        ``limit`` (cells) prunes nodes that cannot lie on a path shorter than it (the caller
        usually knows a valid path already). Deterministic: ties go to the lowest index.
        """
        if self.blocked[start] or self.blocked[goal]:
            return None
        if self.visible(start, goal):
            return [start, goal]
        verts = self.vertex_array()
        pts = np.vstack([verts, np.array([start, goal], dtype=np.int64)]).astype(float)
        s, g_idx = len(verts), len(verts) + 1
        h = np.hypot(pts[:, 0] - goal[0], pts[:, 1] - goal[1])
        hs = np.hypot(pts[:, 0] - start[0], pts[:, 1] - start[1])
        useful = hs + h <= limit + 1e-9  # ellipse pruning
        useful[s] = useful[g_idx] = True
        gcost = np.full(len(pts), np.inf)
        parent = np.full(len(pts), -1, dtype=np.int64)
        closed = ~useful
        gcost[s] = 0.0
        heap = [(h[s], s)]
        cells = [tuple(int(v) for v in p) for p in pts.astype(np.int64)]
        while heap:
            _f, u = heapq.heappop(heap)
            if closed[u]:
                continue
            if u == g_idx:
                return self._unwind(parent, g_idx, cells)
            closed[u] = True
            d = np.hypot(pts[:, 0] - pts[u, 0], pts[:, 1] - pts[u, 1])
            ng = gcost[u] + d
            cand = np.nonzero(~closed & (ng < gcost - 1e-12) & (ng + h < min(gcost[g_idx], limit) + 1e-9))[0]
            if len(cand) == 0:
                continue
            cand = cand[~self._surely_blocked(cells[u], pts[cand].astype(np.int64))]
            for v in cand[np.argsort(ng[cand] + h[cand], kind="stable")]:
                if ng[v] + h[v] >= gcost[g_idx] - 1e-12:
                    break
                if self.visible(cells[u], cells[v]):
                    gcost[v] = ng[v]
                    parent[v] = u
                    heapq.heappush(heap, (ng[v] + h[v], int(v)))
        return None

    @staticmethod
    def _unwind(parent: np.ndarray, goal: int, cells: list[Cell]) -> list[Cell]:
        path = [cells[goal]]
        node = goal
        while parent[node] >= 0:
            node = int(parent[node])
            path.append(cells[node])
        return path[::-1]

    def copy(self, blocked: np.ndarray) -> "Visibility":
        new = Visibility(blocked)
        new.vertices = set(self.vertices)
        # The clear-segment cache is shared, not copied: a copy knows no more obstacles than the
        # planner it came from, so what it finds clear stays clear there, and an obstacle on a
        # cell believed free empties the one shared set. Copying it made every look-ahead copy
        # carry (and the garbage collector walk) the whole cache.
        new.clear = self.clear
        new._array = self._array
        return new
