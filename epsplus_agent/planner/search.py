"""Searches over the known-free lattice from where the vehicle is: the nearest goal, and A*.

:func:`nearest` is a Dijkstra from the vehicle that stops at the first goal cell; beyond a
budget of expansions it picks the goal by a lower bound and runs an A* guided by the home
field (:class:`~.lattice.HomeField`), so no decision waits long. Distances are counted in
straight and diagonal steps, as the lattice's are, so equal lengths compare equal exactly.
"""
from __future__ import annotations

import heapq
import math
from typing import Callable

import numpy as np

from ..geometry import Cell
from .lattice import SQRT2, TOL, HomeField, Lattice, descend

_INF = math.inf


def nearest(lat: Lattice, start: Cell, goals: np.ndarray, rank: Callable[[int], float],
            home: "HomeField", homeward: bool = False, budget: int = 300) -> tuple[float, list[Cell]] | None:
    """The goal cell (``goals``: a bool grid) with the lowest cost from ``start``, and the lattice
    path there; None if no goal is reachable. ``start`` itself is never a goal.

    The cost is the octile distance, or with ``homeward`` the distance plus the goal's home
    distance (the detour a goal adds to the way home). A Dijkstra finds it exactly; one that
    would expand more than ``budget`` cells (the goals are far) stops, and the goal with the
    lowest lower bound of the cost (octile distance, or the difference of home distances when
    that is larger) is reached by A* instead: nearly the same goal at a fraction of the work.
    """
    width, hd = lat.width, home.d
    s = lat.index(start)
    flat_goals = goals.ravel()
    cols = lat.shape[1]
    dist = {s: 0.0}
    counts = {s: (0, 0)}
    heap = [((hd[s] if homeward else 0.0), rank(s), s)]
    done = set()
    while heap:
        _key, _rk, i = heapq.heappop(heap)
        if i in done:
            continue
        done.add(i)
        if i != s and flat_goals[(i // width - 1) * cols + i % width - 1]:
            return dist[i], [lat.cell(k) for k in reversed(descend(lat, dist, i, s))]
        if len(done) > budget:
            return _far_goal(lat, start, goals, home, homeward, rank)
        for j, v in _improved(lat, i, dist, counts, done):
            heapq.heappush(heap, ((v + hd[j]) if homeward else v, rank(j), j))
    return None


def _improved(lat: Lattice, i: int, dist: dict, counts: dict, done: set):
    """The neighbours of node ``i`` that a search (Dijkstra, A*) reaches more cheaply through it,
    with their new distance, recorded in ``dist`` and ``counts`` as they are yielded.

    Distances are counted as (straight steps, diagonal steps) and summed only at the end, so two
    ways of the same length compare equal exactly: the tie-breaks above depend on it.
    """
    free = lat.free
    a0, b0 = counts[i]
    for o in lat.orth:
        j = i + o
        if free[j] and j not in done:
            v = (a0 + 1) + b0 * SQRT2
            if v < dist.get(j, _INF) - TOL:
                dist[j], counts[j] = v, (a0 + 1, b0)
                yield j, v
    for o, s1, s2 in lat.diag:
        j = i + o
        if free[j] and free[i + s1] and free[i + s2] and j not in done:
            v = a0 + (b0 + 1) * SQRT2
            if v < dist.get(j, _INF) - TOL:
                dist[j], counts[j] = v, (a0, b0 + 1)
                yield j, v


def _far_goal(lat: Lattice, start: Cell, goals: np.ndarray, home: "HomeField", homeward: bool,
              rank) -> tuple[float, list[Cell]] | None:
    """:func:`nearest` for far goals: the best goal by a lower bound of the cost, then A*."""
    r0, c0, hd = home.window()
    h, w = hd.shape
    cand = np.argwhere(goals[r0:r0 + h, c0:c0 + w] & np.isfinite(hd))  # a way home: a way from here
    h_goal = hd[cand[:, 0], cand[:, 1]]
    cand = cand + (r0, c0)
    keep = (cand[:, 0] != start[0]) | (cand[:, 1] != start[1])
    cand, h_goal = cand[keep], h_goal[keep]
    if len(cand) == 0:
        return None
    dr, dc = np.abs(cand[:, 0] - start[0]), np.abs(cand[:, 1] - start[1])
    bound = np.maximum(np.maximum(dr, dc) + (SQRT2 - 1.0) * np.minimum(dr, dc), np.abs(h_goal - home.distance(start)))
    if homeward:
        bound = bound + h_goal
    flat = (cand[:, 0] + 1) * lat.width + cand[:, 1] + 1
    ranks = np.array([rank(int(i)) for i in flat])
    k = int(np.lexsort((ranks, bound))[0])
    goal = (int(cand[k, 0]), int(cand[k, 1]))
    path = astar(lat, start, goal, home)
    return None if path is None else (path[0], path[1])


def astar(lat: Lattice, start: Cell, goal: Cell, home: "HomeField") -> tuple[float, list[Cell]] | None:
    """Shortest lattice path ``start`` -> ``goal`` (length, cells), guided by the larger of the
    octile distance and the difference of home distances (neither overestimates); among equal
    estimates the node nearer the goal as the crow flies goes first."""
    width, hd = lat.width, home.d
    s, g = lat.index(start), lat.index(goal)
    hg, gr, gc = hd[g], goal[0] + 1, goal[1] + 1
    k = SQRT2 - 1.0

    def key(i: int, v: float) -> tuple[float, float, int]:
        dr, dc = abs(i // width - gr), abs(i % width - gc)
        o = dr + k * dc if dr > dc else dc + k * dr
        dh = abs(hd[i] - hg)
        return (v + (o if o > dh else dh), o, i)

    dist = {s: 0.0}
    counts = {s: (0, 0)}
    heap = [key(s, 0.0)]
    done = set()
    while heap:
        i = heapq.heappop(heap)[2]
        if i in done:
            continue
        if i == g:
            return dist[g], [lat.cell(k) for k in reversed(descend(lat, dist, g, s))]
        done.add(i)
        for j, v in _improved(lat, i, dist, counts, done):
            heapq.heappush(heap, key(j, v))
    return None
