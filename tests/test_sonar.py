"""Range readings to planner cells: beams that disagree are weighed, so noise cannot wall off free water."""
from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings, strategies as st

from epsplus_agent.geometry import GridFrame, ray_cells, segment_pieces
from epsplus_agent.sonar import readings_to_cells
from epsplus_agent.sweep import cast_rays, sweep_cells
from epsplus_agent.telemetry import Pose, RangeReading

BEARINGS = [5.0 * k for k in range(72)]


def observe(blocked: np.ndarray, dock, distances, north: float = 0.0, east: float = 0.0, max_m: float = 5.0):
    """One 72-beam sweep taken at (north, east) from the dock centre, through readings_to_cells."""
    frame = GridFrame(dock, 1.0)
    readings = [RangeReading(1.0, b, float(d), max_m) for b, d in zip(BEARINGS, distances)]
    place = lambda r: (Pose(r.t, north, east, 2.0), r.bearing_deg)  # noqa: E731
    return readings_to_cells(readings, place, frame, blocked.shape, 0.05)


def truth(blocked: np.ndarray, dock, north: float = 0.0, east: float = 0.0) -> np.ndarray:
    origin = GridFrame(dock, 1.0).local_to_grid(north, east)
    return cast_rays(blocked, origin, BEARINGS, 5.0)


def test_a_short_echo_does_not_wall_off_a_cell_the_other_beams_see_through():
    """The dock in a corner: one echo off the south edge, 12 cm short, used to make (6, 1) an obstacle."""
    blocked = np.zeros((7, 12), dtype=bool)
    dock = (6, 0)
    d = truth(blocked, dock)
    k = 25  # 125°: crosses (6, 1) and meets the map's south edge 1 m out
    assert abs(d[k] - 0.5 / np.cos(np.radians(55))) < 1e-6
    d[k] -= 0.12
    obs = observe(blocked, dock, d)
    assert (6, 1) not in obs.obstacles and (6, 1) not in obs.free  # disputed: left unknown this sweep
    assert not obs.obstacles  # the edge is off the grid: nothing on it is an obstacle


def test_an_obstacle_seen_by_a_single_beam_is_believed():
    blocked = np.zeros((13, 13), dtype=bool)
    blocked[2, 10] = True  # 4 cells north and east: the 45° beam meets its corner, its neighbours miss
    dock = (6, 6)
    d = truth(blocked, dock)
    open_water = truth(np.zeros_like(blocked), dock)
    assert sum(not np.isclose(a, b) for a, b in zip(d, open_water)) == 1, "only one beam meets it"
    assert (2, 10) in observe(blocked, dock, d).obstacles


def test_echoes_that_outnumber_the_beams_through_a_cell_make_it_an_obstacle():
    """A cell blamed by two echoes and passed by one beam (a missed echo) is an obstacle."""
    blocked = np.zeros((9, 9), dtype=bool)
    blocked[4, 6] = True
    dock = (4, 4)
    d = truth(blocked, dock)
    meeting = [k for k in range(72) if d[k] < 2.5]
    assert len(meeting) >= 3
    d[meeting[0]] = 5.0  # this beam missed the echo and "saw" straight through it
    obs = observe(blocked, dock, d)
    assert (4, 6) in obs.obstacles and (4, 6) not in obs.free


def clipped_corner(origin, bearing: float, distance: float, tolerance: float = 0.05) -> bool:
    """Did the beam cross the cell before the one its echo blames for less than two tolerances
    (not counting the vehicle's own cell)? Then either may have echoed: the agent blames neither."""
    u = (math.sin(math.radians(bearing)), -math.cos(math.radians(bearing)))
    reach = distance + tolerance
    pieces = segment_pieces(origin, (origin[0] + u[0] * reach, origin[1] + u[1] * reach))
    return len(pieces) > 2 and (pieces[-2][1] - pieces[-2][0]) * reach < 2 * tolerance


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(-0.45, 0.45), st.floats(-0.45, 0.45))
def test_exact_readings_give_what_the_offline_harness_sees(seed, north, east):
    """Readings that agree (the map's own) are taken as they are: obstacle wins never had to decide.
    Only an echo whose beam clipped the corner of the cell before blames nothing (see
    :func:`sweep._clipped_before`): from the readings alone, either cell may have echoed."""
    rng = np.random.default_rng(seed)
    blocked = rng.random((14, 14)) < 0.25
    dock = (7, 7)
    blocked[dock] = False
    d = truth(blocked, dock, north, east)
    obs = observe(blocked, dock, d, north, east)
    origin = GridFrame(dock, 1.0).local_to_grid(north, east)
    free, hits = sweep_cells(origin, BEARINGS, d, 5.0, 0.05)
    inside = {(r, c) for r in range(14) for c in range(14)}
    blamed = set()
    for b, dist in zip(BEARINGS, d):
        _seen, hit = ray_cells(origin, b, float(dist), 5.0, 0.05)
        if hit is not None and not clipped_corner(origin, b, float(dist)):
            blamed.add(hit)
    assert obs.obstacles == hits & blamed & inside and obs.free == free & inside
    assert all(blocked[c] for c in obs.obstacles) and not any(blocked[c] for c in obs.free)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_centimetre_noise_makes_far_fewer_phantoms_than_obstacle_wins(seed):
    """3 cm of range noise on 20 sweeps across a cluttered grid: obstacle-wins invented many
    obstacles in free water, weighing the beams hardly any, and both find the real ones."""
    rng = np.random.default_rng(seed)
    blocked = rng.random((14, 14)) < 0.15
    dock = (7, 7)
    blocked[dock] = False
    free_cells = [tuple(c) for c in np.argwhere(~blocked)]
    weighed = wins = real = 0
    for _ in range(20):
        r, c = free_cells[rng.integers(len(free_cells))]
        north, east = dock[0] - r + rng.uniform(-0.3, 0.3), c - dock[1] + rng.uniform(-0.3, 0.3)
        d = truth(blocked, dock, north, east)
        d = np.where(d < 5.0, np.clip(d + rng.normal(0, 0.03, 72), 0.0, 4.99), d)
        obs = observe(blocked, dock, d, north, east)
        _free, hits = sweep_cells(GridFrame(dock, 1.0).local_to_grid(north, east), BEARINGS, d, 5.0, 0.05)
        weighed += sum(not blocked[x] for x in obs.obstacles)
        wins += sum(not blocked[x] for x in hits if 0 <= x[0] < 14 and 0 <= x[1] < 14)
        real += sum(bool(blocked[x]) for x in obs.obstacles)
    # a fifth: beams that only clip a corner (geometry.MIN_CHORD) no longer count as passes, so
    # a few stray echoes go unanswered that a clip used to outweigh (seed 1: 5 against 41)
    assert weighed <= max(2, wins // 5)
    assert real > 0
