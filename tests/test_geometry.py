"""Exact segment traversal, ray casting and frame conversions shared by planner, agent and emulator."""
import math

import numpy as np
import pytest
from hypothesis import given, strategies as st

from epsplus_agent.geometry import (
    GeoFrame, GridFrame, cast_ray, cell_centre, ray_cells, segment_blocked, segment_pieces,
)


def grid(rows):
    return np.array([[ch == "#" for ch in row] for row in rows])


def test_cell_local_convention_origin_at_dock_north_up():
    f = GridFrame(dock=(49, 0), cell_m=2.0)
    assert f.cell_to_local((49, 0)) == (0.0, 0.0)
    assert f.cell_to_local((48, 0)) == (2.0, 0.0)   # one row up is north
    assert f.cell_to_local((49, 3)) == (0.0, 6.0)   # columns grow east
    assert f.local_to_cell(2.0, 6.0) == (48, 3)


@given(st.integers(0, 60), st.integers(0, 60), st.integers(0, 60), st.integers(0, 60))
def test_cell_local_round_trip(r, c, dr, dc):
    f = GridFrame(dock=(dr, dc), cell_m=0.7)
    assert f.local_to_cell(*f.cell_to_local((r, c))) == (r, c)


def test_geo_round_trip_and_scale():
    g = GeoFrame(-35.363261, 149.165230)
    lat, lon = g.to_global(100.0, -50.0)
    n, e = g.to_local(lat, lon)
    assert n == pytest.approx(100.0, abs=1e-6) and e == pytest.approx(-50.0, abs=1e-6)
    assert (lat - g.home_lat) * 111319.5 == pytest.approx(100.0, rel=1e-3)


def test_pieces_cover_the_segment_in_order():
    pieces = segment_pieces((0.5, 0.5), (3.5, 1.5))
    assert pieces[0][2] == (0, 0) and pieces[-1][2] == (1, 3)
    assert sum(t1 - t0 for t0, t1, _ in pieces) == pytest.approx(1.0)


def test_segment_through_obstacle_is_blocked_but_grazing_a_corner_is_not():
    g = grid(["...", ".#.", "..."])
    assert segment_blocked(g, cell_centre((1, 0)), cell_centre((1, 2)))
    assert segment_blocked(g, cell_centre((0, 0)), cell_centre((2, 2)))  # through its centre
    g2 = grid(["#.", ".."])
    assert not segment_blocked(g2, cell_centre((0, 1)), cell_centre((1, 0)))  # corner graze


def test_squeezing_between_diagonal_obstacles_is_blocked():
    g = grid([".#", "#."])
    assert segment_blocked(g, cell_centre((0, 0)), cell_centre((1, 1)))
    g = grid(["#.", ".#"])
    assert segment_blocked(g, cell_centre((0, 1)), cell_centre((1, 0)))
    g = grid(["..", ".#"])
    assert not segment_blocked(g, cell_centre((0, 1)), cell_centre((1, 0)))


def test_sliding_along_a_wall_is_fine_between_two_walls_is_not():
    g = grid(["###", "...", "###"])
    assert not segment_blocked(g, (0.0, 1.0), (3.0, 1.0))  # along the top wall's edge
    g = grid(["###", "###"])
    assert segment_blocked(g, (0.0, 1.0), (3.0, 1.0))


def test_cast_ray_distances_on_a_known_map():
    g = grid(["........", "........", "....#...", "........"])
    origin = cell_centre((2, 0))
    assert cast_ray(g, origin, 90.0, 10.0) == pytest.approx(3.5)   # east to the obstacle face
    assert cast_ray(g, origin, 0.0, 10.0) == pytest.approx(2.5)    # north to the map edge
    assert cast_ray(g, origin, 0.0, 1.0) == pytest.approx(1.0)     # nothing within range
    assert cast_ray(g, origin, 270.0, 10.0) == pytest.approx(0.5)  # west edge


def test_ray_cells_free_then_hit():
    g = grid(["........", "....#..."])
    origin = cell_centre((1, 0))
    d = cast_ray(g, origin, 90.0, 5.0)
    free, hit = ray_cells(origin, 90.0, d, 5.0)
    assert free == [(1, 0), (1, 1), (1, 2), (1, 3)] and hit == (1, 4)
    free, hit = ray_cells(origin, 0.0, 1.0, 1.0)  # max range: no hit
    assert hit is None and free == [(1, 0), (0, 0)]


@given(st.floats(0, 359.9), st.floats(0.2, 7.0), st.integers(0, 2**31 - 1))
def test_ray_never_reports_an_obstacle_as_free(bearing, max_range, seed):
    rng = np.random.default_rng(seed)
    g = rng.random((12, 12)) < 0.25
    g[6, 6] = False
    origin = cell_centre((6, 6))
    d = cast_ray(g, origin, bearing, max_range)
    free, hit = ray_cells(origin, bearing, d, max_range)
    assert all(not g[r, c] for r, c in free)
    if hit is not None and 0 <= hit[0] < 12 and 0 <= hit[1] < 12:
        assert g[hit]
    assert 0.0 <= d <= max_range and not math.isnan(d)


@given(st.floats(0, 359.9), st.integers(0, 2**31 - 1), st.floats(-0.005, 0.005))
def test_quantised_echo_still_blames_the_right_cell(bearing, seed, error):
    """A centimetre-rounded echo (as MAVLink carries it) must not mark a free cell blocked."""
    rng = np.random.default_rng(seed)
    g = rng.random((14, 14)) < 0.3
    g[7, 7] = False
    origin = cell_centre((7, 7))
    d = cast_ray(g, origin, bearing, 5.0)
    if d >= 5.0:
        return
    free, hit = ray_cells(origin, bearing, max(d + error, 0.0), 5.0, tolerance=0.02)
    assert all(not g[c] for c in free if 0 <= c[0] < 14 and 0 <= c[1] < 14)
    if hit is not None and 0 <= hit[0] < 14 and 0 <= hit[1] < 14:
        assert g[hit]
