"""The planner's geometry: exact lattice distances, clearance of segments, taut paths, searches."""
from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings, strategies as st

from epsplus_agent.clearance import clearance
from epsplus_agent.geometry import cell_centre
from epsplus_agent.planner.lattice import SQRT2, HomeField, Lattice
from epsplus_agent.planner.search import astar, nearest
from epsplus_agent.planner.segments import pull_taut, segment_clear, touched_cells
from epsplus_agent.planner.visibility import path_length


@st.composite
def grids(draw, lo=3, hi=12):
    rows, cols = draw(st.integers(lo, hi)), draw(st.integers(lo, hi))
    seed = draw(st.integers(0, 2**31 - 1))
    density = draw(st.sampled_from([0.0, 0.15, 0.3, 0.45]))
    return np.random.default_rng(seed).random((rows, cols)) < density, seed


def _lattice(blocked: np.ndarray) -> Lattice:
    lat = Lattice(blocked.shape)
    for r, c in np.argwhere(~blocked):
        lat.set_free((int(r), int(c)), True)
    return lat


def _reference_distances(blocked: np.ndarray, source) -> np.ndarray:
    """Dijkstra by scipy on the same moves: 4-neighbours, diagonals beside two free cells."""
    from scipy.sparse import lil_matrix
    from scipy.sparse.csgraph import dijkstra

    rows, cols = blocked.shape
    g = lil_matrix((rows * cols, rows * cols))
    free = ~blocked
    for r in range(rows):
        for c in range(cols):
            if not free[r, c]:
                continue
            for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
                rr, cc = r + dr, c + dc
                if not (0 <= rr < rows and 0 <= cc < cols and free[rr, cc]):
                    continue
                if dr and dc and not (free[r + dr, c] and free[r, c + dc]):
                    continue
                g[r * cols + c, rr * cols + cc] = SQRT2 if dr and dc else 1.0
    d = dijkstra(g.tocsr(), directed=False, indices=source[0] * cols + source[1])
    return d.reshape(rows, cols)


def _grown_in_batches(lat, home, free, rng, max_batch):
    """Free the cells in a random order, a random batch of 1 to ``max_batch - 1`` at a time, and
    tell the field each batch; yields the cells freed so far after each batch."""
    order = [free[i] for i in rng.permutation(len(free))]
    k = 0
    while k < len(order):
        batch = order[k:k + int(rng.integers(1, max_batch))]
        for cell in batch:
            lat.set_free(cell, True)
        home.added(batch)
        k += len(batch)
        yield order[:k]


@settings(max_examples=60, deadline=None)
@given(grids(), st.integers(0, 2**31 - 1))
def test_home_field_grown_cell_by_cell_is_exact_and_equals_its_rebuild(grid, seed):
    """Cells added in any order and in batches give the exact shortest lattice distances, bit for
    bit the same as a field rebuilt from scratch (a restored planner decides alike)."""
    blocked, _ = grid
    free = [tuple(int(v) for v in rc) for rc in np.argwhere(~blocked)]
    if not free:
        return
    rng = np.random.default_rng(seed)
    source = free[int(rng.integers(len(free)))]
    lat = _lattice(np.ones_like(blocked))
    grown = HomeField(lat, source)
    for _ in _grown_in_batches(lat, grown, free, rng, 6):
        pass
    fresh = HomeField(lat, source)
    fresh.rebuild()
    ref = _reference_distances(blocked, source)
    for cell in free:
        assert grown.distance(cell) == fresh.distance(cell)
        assert math.isclose(grown.distance(cell), ref[cell], abs_tol=1e-9) or (
            math.isinf(grown.distance(cell)) and math.isinf(ref[cell]))
        path = grown.path(cell)
        if path is not None:
            assert path[0] == cell and path[-1] == source
            assert math.isclose(path_length(path), grown.distance(cell), abs_tol=1e-9)


@settings(max_examples=200, deadline=None)
@given(grids(2, 9), st.data())
def test_a_clear_segment_keeps_a_positive_distance_from_every_blocked_square(grid, data):
    """Checked against the agent's clearance module (an independent geometry): a segment between
    centres is clear exactly when its distance to the blocked squares is positive."""
    blocked, _ = grid
    rows, cols = blocked.shape
    cell = st.tuples(st.integers(0, rows - 1), st.integers(0, cols - 1))
    a, b = data.draw(cell), data.draw(cell)
    if blocked[a] or blocked[b] or a == b:
        return
    gap = clearance(blocked, cell_centre(a), cell_centre(b), 1.0)
    assert segment_clear(blocked, a, b) == (gap > 1e-9), (a, b, gap)


def test_a_diagonal_past_a_corner_touches_both_cells_beside_it():
    assert set(touched_cells((1, 1), (0, 2))) == {(1, 1), (0, 2), (0, 1), (1, 2)}
    corner = np.zeros((3, 3), dtype=bool)
    corner[0, 1] = True
    assert not segment_clear(corner, (1, 1), (0, 2))  # would scrape the obstacle's corner
    assert segment_clear(corner, (1, 0), (1, 2))  # along the row below it: half a cell away


@settings(max_examples=80, deadline=None)
@given(grids(4, 14), st.data())
def test_taut_paths_are_clear_never_longer_and_keep_their_ends(grid, data):
    blocked, _ = grid
    free = [tuple(int(v) for v in rc) for rc in np.argwhere(~blocked)]
    if len(free) < 2:
        return
    a, b = data.draw(st.sampled_from(free)), data.draw(st.sampled_from(free))
    lat = _lattice(blocked)
    home = HomeField(lat, b)
    home.rebuild()
    path = home.path(a)
    if path is None:
        assert astar(lat, a, b, home) is None
        return
    taut = pull_taut(blocked, path)
    assert taut[0] == a and taut[-1] == b
    assert all(segment_clear(blocked, p, q) for p, q in zip(taut, taut[1:]))
    assert path_length(taut) <= path_length(path) + 1e-9
    length, cells = astar(lat, a, b, home)
    assert math.isclose(length, home.distance(a), abs_tol=1e-9) and cells[0] == a and cells[-1] == b


@settings(max_examples=80, deadline=None)
@given(grids(4, 14), st.integers(0, 2**31 - 1))
def test_shared_ways_home_equal_each_way_found_alone_as_the_field_grows(grid, seed):
    """Ways home (and their taut versions) that reuse the tails of earlier ones are exactly the
    ones walked and pulled taut from scratch, in any order of asking, and a field that has
    grown forgets the old ones."""
    blocked, _ = grid
    free = [tuple(int(v) for v in rc) for rc in np.argwhere(~blocked)]
    if len(free) < 2:
        return
    rng = np.random.default_rng(seed)
    source = free[int(rng.integers(len(free)))]
    lat = _lattice(np.ones_like(blocked))
    home = HomeField(lat, source)
    for known in _grown_in_batches(lat, home, free, rng, 8):
        for cell in (known[i] for i in rng.permutation(len(known))):
            alone = HomeField(lat, source)  # nothing shared: a fresh field for every question
            alone.rebuild()
            path = alone.path(cell)
            assert home.path(cell) == path
            assert home.taut_path(cell) == (None if path is None else pull_taut(lat.clear, path))


@settings(max_examples=80, deadline=None)
@given(grids(4, 14), st.data())
def test_nearest_goal_is_the_closest_and_a_cut_short_search_still_finds_one(grid, data):
    blocked, _ = grid
    free = [tuple(int(v) for v in rc) for rc in np.argwhere(~blocked)]
    if len(free) < 2:
        return
    start = data.draw(st.sampled_from(free))
    goals = np.zeros_like(blocked)
    for cell in data.draw(st.lists(st.sampled_from(free), min_size=1, max_size=5)):
        goals[cell] = True
    lat = _lattice(blocked)
    home = HomeField(lat, start)
    home.rebuild()
    rank = list(range(lat.size)).__getitem__
    reachable = [c for c in map(tuple, np.argwhere(goals)) if c != start and math.isfinite(home.distance(c))]
    exact = nearest(lat, start, goals, rank, home, budget=10**6)
    short = nearest(lat, start, goals, rank, home, budget=2)
    if not reachable:
        assert exact is None and short is None
        return
    best = min(home.distance(c) for c in reachable)
    assert math.isclose(exact[0], best, abs_tol=1e-9) and goals[exact[1][-1]]
    assert goals[short[1][-1]] and short[1][0] == start  # some goal, by a real lattice path
    assert math.isclose(short[0], home.distance(short[1][-1]), abs_tol=1e-9)
