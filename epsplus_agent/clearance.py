"""Clearance: keep flown segments a safe distance from obstacles.

The planner's any-angle paths may graze an obstacle's corner: exact in the grid world, but a
real vehicle has a body and a controller that swings wide on turns, so a zero-clearance leg
is a collision waiting to happen. Before a mission goes to the vehicle, every segment whose
clearance from the known obstacles is below a margin is replaced by a path with that margin
(grid search over known-free cells, then string-pulled back to as few straight legs as the
margin allows). Segments that are already clear are left alone, so ordinary coverage runs are
flown exactly as planned.
"""
from __future__ import annotations

import heapq
import math

import numpy as np

from .geometry import Cell, cell_centre


def clearance(blocked: np.ndarray, a: tuple[float, float], b: tuple[float, float], limit: float) -> float:
    """Distance (grid units) from segment a->b to the nearest blocked cell, capped at ``limit``.

    ``blocked`` is True for cells that must not be approached (obstacles, and anything not
    known to be free); outside the array counts as blocked.
    """
    rows, cols = blocked.shape
    x0, x1 = min(a[0], b[0]) - limit, max(a[0], b[0]) + limit
    y0, y1 = min(a[1], b[1]) - limit, max(a[1], b[1]) + limit
    c0, c1 = math.floor(x0), math.floor(x1)
    r0, r1 = math.floor(y0), math.floor(y1)
    padded = np.ones((r1 - r0 + 1, c1 - c0 + 1), dtype=bool)
    rs, re, cs, ce = max(r0, 0), min(r1, rows - 1), max(c0, 0), min(c1, cols - 1)
    if rs <= re and cs <= ce:
        padded[rs - r0:re - r0 + 1, cs - c0:ce - c0 + 1] = blocked[rs:re + 1, cs:ce + 1]
    rr, cc = np.nonzero(padded)
    if rr.size == 0:
        return limit
    bx0, by0 = (cc + c0).astype(float), (rr + r0).astype(float)
    if _crosses_any(a, b, bx0, by0):
        return 0.0
    # Not crossing: the nearest points are an endpoint against a box, or a box corner against
    # the segment.
    d = np.minimum(_point_box(a, bx0, by0), _point_box(b, bx0, by0))
    for dx, dy in ((0, 0), (1, 0), (0, 1), (1, 1)):
        d = np.minimum(d, _point_segment(bx0 + dx, by0 + dy, a, b))
    return float(min(d.min(), limit))


def _crosses_any(a, b, bx0, by0) -> bool:
    """Does segment a->b meet any of the unit boxes (Liang-Barsky slab test, all boxes at once)?"""
    lo, hi = np.zeros_like(bx0), np.ones_like(bx0)
    for p, v, q0 in ((a[0], b[0] - a[0], bx0), (a[1], b[1] - a[1], by0)):
        if v == 0.0:
            outside = (p < q0) | (p > q0 + 1)
            lo = np.where(outside, np.inf, lo)
            continue
        t1, t2 = (q0 - p) / v, (q0 + 1 - p) / v
        lo = np.maximum(lo, np.minimum(t1, t2))
        hi = np.minimum(hi, np.maximum(t1, t2))
    return bool((lo <= hi).any())


def _point_box(p, bx0, by0):
    dx = np.maximum(np.maximum(bx0 - p[0], p[0] - (bx0 + 1)), 0.0)
    dy = np.maximum(np.maximum(by0 - p[1], p[1] - (by0 + 1)), 0.0)
    return np.hypot(dx, dy)


def _point_segment(px, py, a, b):
    ax, ay = a
    vx, vy = b[0] - ax, b[1] - ay
    n2 = vx * vx + vy * vy
    t = np.zeros_like(px) if n2 == 0 else np.clip(((px - ax) * vx + (py - ay) * vy) / n2, 0.0, 1.0)
    return np.hypot(px - (ax + t * vx), py - (ay + t * vy))


def safe_route(blocked: np.ndarray, cells: list[Cell], margin: float) -> list[Cell]:
    """The polyline ``cells`` with every too-close segment replaced by a clear detour.

    ``margin`` is in grid units. If no detour with the margin exists the segment is kept as
    planned (it is still obstacle-free; only its margin is thin), so this never makes a
    mission impossible.
    """
    if len(cells) < 2:
        return list(cells)
    out = [cells[0]]
    for a, b in zip(cells, cells[1:]):
        if a == b or clearance(blocked, cell_centre(a), cell_centre(b), margin) >= margin:
            out.append(b)
            continue
        detour = _grid_path(blocked, a, b)
        out.extend(_pull(blocked, detour, margin)[1:] if detour else [b])
    return out


def _grid_path(blocked: np.ndarray, a: Cell, b: Cell) -> list[Cell] | None:
    """8-connected A* over free cells, no corner cutting (keeps half a cell from walls)."""
    rows, cols = blocked.shape
    free = lambda r, c: 0 <= r < rows and 0 <= c < cols and not blocked[r, c]  # noqa: E731
    if not (free(*a) and free(*b)):
        return None
    h = lambda c: math.dist(c, b)  # noqa: E731
    best = {a: 0.0}
    parent: dict[Cell, Cell] = {}
    heap = [(h(a), 0.0, a)]
    limit = 4 * (abs(a[0] - b[0]) + abs(a[1] - b[1])) + 64
    while heap:
        _, g, cur = heapq.heappop(heap)
        if cur == b:
            path = [b]
            while path[-1] != a:
                path.append(parent[path[-1]])
            return path[::-1]
        if g > best.get(cur, math.inf) or g > limit:
            continue
        r, c = cur
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)):
            nr, nc = r + dr, c + dc
            if not free(nr, nc) or (dr and dc and not (free(r + dr, c) and free(r, c + dc))):
                continue
            ng = g + math.hypot(dr, dc)
            if ng < best.get((nr, nc), math.inf):
                best[(nr, nc)] = ng
                parent[(nr, nc)] = cur
                heapq.heappush(heap, (ng + h((nr, nc)), ng, (nr, nc)))
    return None


def _pull(blocked: np.ndarray, path: list[Cell], margin: float) -> list[Cell]:
    """String-pull a grid path: keep only the corners needed to hold the margin."""
    out = [path[0]]
    i = 0
    while i < len(path) - 1:
        j = len(path) - 1
        while j > i + 1 and clearance(blocked, cell_centre(path[i]), cell_centre(path[j]), margin) < margin:
            j -= 1
        out.append(path[j])
        i = j
    return out
