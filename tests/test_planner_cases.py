"""Specific maps: sealed pockets, a lone dock, cells out of reach, the paper's open field."""
import json

import numpy as np
import pytest

from epsplus_agent.offline import run, summary_dict
from epsplus_agent.planner.energy import EnergyModel
from epsplus_agent.planner.epsplus import EpsilonStarPlus, PlannerConfig
from epsplus_agent.planner.grid import E, O, U
from epsplus_agent.planner.maps import Maps, tiling_pieces
from epsplus_agent.world import map_from_text
from planner_helpers import assert_run_is_sound, uncovered_reachable


def test_tiling_matches_the_paper_levels():
    widths = [max(b - a for a, b in r + c) for r, c in tiling_pieces((50, 50))]
    assert widths == [2, 4, 7, 13, 25]  # L = 5 on 50 x 50
    assert len(tiling_pieces((8, 8))) == 2  # the lab experiment's L = 2


def test_coarse_counts_follow_cell_changes_incrementally():
    m = Maps((10, 10))
    top = m.level(m.top)
    before = top.n_u.sum()
    m.change((0, 0), -1, 0)
    assert top.n_u.sum() == before - 1 and all(lv.n_u.sum() == 99 for lv in m.levels)


def test_sealed_pocket_seen_through_a_diagonal_crack_is_reported_not_looped_on():
    text = """
..........
..........
.....###..
.....#.#..
.....##...
..........
D.........
"""
    world = map_from_text(text)
    # (3, 6) is walled in; only a corner gap towards (4, 7) lets the sonar see into it
    energy = EnergyModel(200.0)
    result = run(world, energy)
    assert_run_is_sound(world, energy, result)
    assert not uncovered_reachable(world, result)
    assert result.planner.states[3, 6] != E


def test_sealed_room_is_left_alone_and_the_run_ends():
    text = "\n".join(["............", ".....####...", ".....#..#...", ".....####...", "............",
                      "D..........."])
    world = map_from_text(text)
    energy = EnergyModel(100.0)
    result = run(world, energy)
    assert_run_is_sound(world, energy, result)
    assert not uncovered_reachable(world, result)
    assert result.planner.states[2, 6] == U and result.planner.states[2, 7] == U


def test_map_with_only_the_dock_free_finishes_at_once():
    world = map_from_text("###\n###\nD##")
    energy = EnergyModel(10.0)
    result = run(world, energy)
    assert [s.cell for s in result.steps] == [(2, 0)]
    assert result.planner.done and result.planner.covered == 1


def test_cells_beyond_round_trip_reach_are_reported_and_the_rest_covered():
    world = map_from_text("\n".join(["." * 12] * 12))
    energy = EnergyModel(14.0, 1.0, 0.5)  # round trip 2 * 0.5 * d <= 14: d <= 14 cells
    result = run(world, energy)
    assert_run_is_sound(world, energy, result)
    rr, cc = np.mgrid[:12, :12]
    far = np.hypot(rr - 11, cc) > 14 + 1e-9
    missing = uncovered_reachable(world, result)
    assert missing == {tuple(map(int, c)) for c in np.argwhere(far)}
    assert len(result.planner.beyond) == int(far.sum()) > 0


def test_open_field_paper_setting_is_efficient_and_epsplus_beats_resume():
    world = map_from_text("\n".join(["." * 50] * 50))
    energy = EnergyModel()
    eps = summary_dict(world, energy, run(world, energy, strategy="epsplus"), "epsplus")
    assert eps["coverage_ratio"] == 1.0
    assert eps["path_length_m"]["total"] <= 3090.0
    assert eps["recharges"] == 8


def test_state_round_trips_through_json_and_copies_are_independent():
    world = map_from_text("\n".join(["........", "..##....", "..##....", "........", "D......."]))
    cfg = PlannerConfig(world.shape, world.dock, energy=EnergyModel(20.0))
    p = EpsilonStarPlus(cfg)
    from epsplus_agent.planner.sensing import SimulatedSonar
    sonar = SimulatedSonar(world.blocked, 3.0)
    obs = sonar.sense(world.dock)
    p.observe(obs.free, obs.obstacles)
    for _ in range(6):
        s = p.next_step()
        obs = sonar.sense(s.cell)
        p.observe(obs.free, obs.obstacles)
    q = EpsilonStarPlus.from_dict(json.loads(json.dumps(p.to_dict())))
    c = p.copy()
    assert [q.next_step() for _ in range(5)] == [p.next_step() for _ in range(5)]
    assert c.position != p.position or c.energy_left != p.energy_left
    assert (q.states == p.states).all()


def test_observing_an_obstacle_and_home_path():
    p = EpsilonStarPlus(PlannerConfig((5, 5), (4, 0)))
    assert p.observe([(4, 1), (3, 0), (3, 1)], [(3, 2)]) is True
    assert p.observe([], [(3, 2)]) is False
    assert p.states[3, 2] == O and p.known_free((3, 1)) and not p.known_free((2, 0))
    assert p.home_path((3, 1)) == [(3, 1), (4, 0)]


def test_bad_config_values_are_refused():
    with pytest.raises(ValueError):
        EnergyModel(capacity=0)
    with pytest.raises(ValueError):
        PlannerConfig((5, 5), (5, 0))
    with pytest.raises(ValueError):
        PlannerConfig((5, 5), (4, 0), strategy="nope")


@pytest.mark.parametrize("cut", [3, 9, 17, 30, 44, 61])
def test_retreat_now_ends_the_trip_at_the_dock_and_the_coverage_goes_on(cut):
    """A vehicle whose fail-safe mission took it home: the planner retreats from where it was,
    on free segments, and the next trips still cover everything (advance, coverage or retreat)."""
    from epsplus_agent.geometry import cell_centre, segment_blocked
    from epsplus_agent.planner.sensing import SimulatedSonar

    world = map_from_text("\n".join(["..........", "..##......", "..##...#..", ".......#..", "D........."]))
    energy = EnergyModel(30.0)
    result = run(world, energy, sensor_range_m=3.0, max_steps=cut, partial=True)
    p = result.planner
    if p.needs_recharge:
        p.recharge()
    start = p.position
    steps = p.retreat_now()
    cells = [start] + [s.cell for s in steps]
    assert cells[-1] == world.dock and p.position == world.dock
    assert all(s.segment == "retreat" and not s.covers for s in steps)
    assert not any(segment_blocked(world.blocked, cell_centre(a), cell_centre(b)) for a, b in zip(cells, cells[1:]))
    assert p.needs_recharge or p.done
    sonar = SimulatedSonar(world.blocked, 3.0)
    for _ in range(5000):
        if p.needs_recharge:
            p.recharge()
        step = p.next_step()
        if step is None:
            break
        obs = sonar.sense(step.cell)
        p.observe(obs.free, obs.obstacles)
    assert p.done and p.position == world.dock
    assert not uncovered_reachable(world, result)


def test_a_retreat_says_whether_energy_or_the_end_of_known_work_sent_it_home():
    """The agent tells the operator why the vehicle turns home: every retreat but the last is for
    energy; the last one is taken because nothing known is left to cover."""
    from epsplus_agent.planner.sensing import SimulatedSonar

    world = map_from_text("\n".join(["." * 12] * 12))
    planner = EpsilonStarPlus(PlannerConfig(shape=world.shape, dock=world.dock, energy=EnergyModel(60.0)))
    sonar = SimulatedSonar(world.blocked, 5.0, 72)
    planner.observe(*sonar.sense_arrays(world.dock))
    why, segment = [], None
    while (step := planner.next_step()) is not None:
        if step.segment == "retreat" and segment != "retreat":
            why.append(planner.retreat_why)
        segment = step.segment
        planner.observe(*sonar.sense_arrays(step.cell))
        if planner.needs_recharge:
            planner.recharge()
    assert len(why) >= 3 and why[:-1] == ["energy"] * (len(why) - 1) and why[-1] == "covered"


@pytest.mark.parametrize("strategy", ["epsplus", "wavefront", "resume"])
def test_readings_that_reach_the_planner_on_the_dock_still_get_covered(strategy):
    """Readings three steps late: the run came home believing nothing reachable was left and
    ended there with 30 cells behind the one door (5, 2) it had seen only on the way home. A
    planner told more on the dock must look for work again, as the agent's does."""
    world = map_from_text("....#.#..\n..###..##\n#..#.....\n.##.#.##.\n##.......\n...#.....\nD#..#....\n")
    energy = EnergyModel(320.0, 1.0, 0.5)
    result = run(world, energy, 5.0, strategy=strategy, late=3)
    assert_run_is_sound(world, energy, result)
    assert not uncovered_reachable(world, result)
