"""Sonar evidence over a mission: one stray echo must not wall off a doorway for good."""
from collections import Counter

import numpy as np

from epsplus_agent.evidence import Evidence
from epsplus_agent.geometry import GridFrame
from epsplus_agent.sonar import sweep_counts
from epsplus_agent.sweep import cast_rays, sweep_evidence
from epsplus_agent.telemetry import Pose, RangeReading


def test_one_echo_is_not_yet_a_wall_and_never_a_way_through():
    ev = Evidence((5, 5))
    once = ev.add(Counter(), Counter({(2, 2): 1.0}))
    assert (2, 2) not in once.obstacles and (2, 2) not in once.free   # unknown: blocked, not a wall
    twice = ev.add(Counter(), Counter({(2, 2): 1.0}))
    assert (2, 2) in twice.obstacles


def test_a_stray_echo_among_many_beams_through_leaves_the_cell_free():
    ev = Evidence((5, 5))
    first = ev.add(Counter({(1, 1): 1}), Counter({(1, 1): 1.0}))        # a short echo, one beam through
    assert (1, 1) not in first.free and (1, 1) not in first.obstacles
    later = ev.add(Counter({(1, 1): 3}), Counter())                     # three more sweeps see through
    assert (1, 1) in later.free


def test_cells_off_the_grid_are_left_out():
    ev = Evidence((3, 3))
    obs = ev.add(Counter({(-1, 0): 5, (0, 0): 1}), Counter({(3, 3): 2.0}))
    assert obs.free == frozenset({(0, 0)}) and obs.obstacles == frozenset()


def _sweep(blocked: np.ndarray, frame: GridFrame, north: float, east: float, noise: np.random.Generator):
    """72 beams from (north, east), each echo's range off by 2 cm of noise, as the emulator's sonar."""
    origin = frame.local_to_grid(north, east)
    bearings = [i * 5.0 for i in range(72)]
    dist = cast_rays(blocked, origin, bearings, 5.0) + noise.normal(0, 0.02, 72)
    pose = Pose(0.0, north, east, 0.0, 0.0)
    readings = [RangeReading(0.0, b, float(d), 5.0, False) for b, d in zip(bearings, dist)]
    return sweep_counts(readings, lambda r: (pose, r.bearing_deg), frame, 0.05)


def test_a_doorway_swept_again_and_again_stays_open_and_its_posts_are_walls():
    """A wall across a 9 x 9 basin with a one-cell door, swept from twenty places with range
    noise: the door ends free (the vehicle can go through) and the wall's cells obstacles."""
    blocked = np.zeros((9, 9), dtype=bool)
    blocked[4, :] = True
    blocked[4, 4] = False                                   # the door
    frame = GridFrame((8, 0), 1.0)
    ev, noise = Evidence(blocked.shape), np.random.default_rng(7)
    free, walls = set(), set()
    for k in range(20):
        north, east = 0.5 + (k % 5) * 0.4, 1.0 + k * 0.3       # in the bottom half, moving about
        obs = ev.add(*_sweep(blocked, frame, north, east, noise))
        walls |= obs.obstacles
        free = (free | obs.free) - obs.obstacles
        walls -= obs.free
    assert (4, 4) in free and (4, 4) not in walls
    assert {(4, 3), (4, 5)} <= walls
    assert not walls - {tuple(c) for c in np.argwhere(blocked)}, "a free cell was called a wall"


def test_a_cell_tucked_between_two_diagonal_walls_is_not_walled_by_echoes_from_their_corner():
    """Walls west and south of a free cell, swept from across the corner where they meet: a
    beam that hits a wall a centimetre or two from that corner ends, with a little more range,
    just inside the free cell, and no beam from that side passes through it. Two such echoes
    (random-32 seed 1, moved here: vehicle, bearing, range as recorded) walled its cell (27, 3)
    for good. A beam that hits the middle of a face still blames that wall."""
    blocked = np.zeros((13, 13), dtype=bool)
    blocked[6, 5] = blocked[7, 6] = True                    # (6, 6) is free, walled west and south
    ev = Evidence(blocked.shape)
    grazing = [((5.488, 8.059), 26.2, 1.21), ((4.494, 8.386), 46.3, 2.06)]  # (x, y) grid units
    for origin, bearing, distance in grazing:
        sweep = sweep_evidence(origin, [bearing], [distance], 5.0, 0.05)
        assert (6, 6) not in sweep.blames
        assert (6, 6) not in ev.add(Counter(sweep.passes), Counter(sweep.blames)).obstacles
    face = sweep_evidence((5.488, 8.059), [60.0], [0.59], 5.0, 0.05)  # the wall south of it, mid-face
    assert face.blames == {(7, 6): 1.0}


def test_a_restarted_agent_keeps_the_missions_evidence_through_its_state_file(tmp_path):
    """Two stray echoes at a restart must not wall in a cell the mission saw through many times:
    the counts go into the state file and come back with the planner."""
    from epsplus_agent.planner.epsplus import EpsilonStarPlus, PlannerConfig
    from epsplus_agent.state import load_state, save_state

    before = Evidence((4, 6))
    before.add(Counter({(3, 4): 12, (1, 1): 2}), Counter({(1, 1): 0.5}))
    path = tmp_path / "agent.state"
    save_state(path, EpsilonStarPlus(PlannerConfig(shape=(4, 6), dock=(3, 0))), {"evidence": before.to_dict()})
    _, extra = load_state(path)
    after, fresh = Evidence((4, 6)), Evidence((4, 6))
    after.restore(extra["evidence"])
    assert np.array_equal(after.passes, before.passes) and np.array_equal(after.blames, before.blames)
    strays = Counter({(3, 4): 1.0})
    assert (3, 4) in fresh.add(Counter(), strays + strays).obstacles      # from nothing: a wall
    assert (3, 4) not in after.add(Counter(), strays + strays).obstacles  # after the mission's 12 beams: not


def test_evidence_from_another_grid_or_an_older_state_file_is_left_out_and_garbage_is_one_line():
    import pytest
    from epsplus_agent.errors import UserError

    ev = Evidence((3, 3))
    ev.restore(None)
    ev.restore(Evidence((4, 4)).to_dict())
    assert not ev.passes.any() and ev.passes.shape == (3, 3)
    with pytest.raises(UserError, match="sonar evidence is unreadable"):
        ev.restore({"shape": [3, 3], "passes": "bm90IGNvdW50cw==", "blames": ""})
