"""Property tests of whole runs on random maps against the ground truth, for every strategy."""
import numpy as np
from hypothesis import HealthCheck, given, settings, strategies as st

from epsplus_agent.offline import run
from epsplus_agent.planner.energy import EnergyModel
from epsplus_agent.planner.epsplus import STRATEGIES
from epsplus_agent.world import GridMap, default_dock
from planner_helpers import assert_clearance, assert_left_only_beyond_reach, assert_run_is_sound

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def worlds(draw):
    rows, cols = draw(st.integers(6, 14)), draw(st.integers(6, 14))
    density = draw(st.sampled_from([0.0, 0.1, 0.2, 0.3]))
    seed = draw(st.integers(0, 2**31 - 1))
    blocked = np.random.default_rng(seed).random((rows, cols)) < density
    blocked[rows - 1, 0] = False
    return GridMap(blocked, default_dock(blocked), 1.0, f"random-{seed}")


@SETTINGS
@given(worlds(), st.sampled_from([14.0, 30.0, 60.0, 320.0]), st.sampled_from(STRATEGIES),
       st.sampled_from([3.0, 5.0]), st.sampled_from([(0.0, None), (0.33, None), (0.35, 0.72), (1.5, 0.2)]))
def test_random_maps_are_covered_safely(world, capacity, strategy, sensor, turns):
    """Complete coverage of what E0 can reach, never below the reserve (turns paid for too),
    every segment clear of obstacles (not even touching a corner), each cell tasked once."""
    energy = EnergyModel(capacity, 1.0, 0.5, per_turn=turns[0], travel_per_turn=turns[1])
    result = run(world, energy, sensor, strategy=strategy)
    assert_run_is_sound(world, energy, result)
    assert_clearance(world, result)
    assert_left_only_beyond_reach(world, result, capacity, per_turn=energy.turn("advance"))


@settings(max_examples=15, deadline=None)
@given(worlds(), st.sampled_from(STRATEGIES))
def test_identical_input_gives_identical_output(world, strategy):
    energy = EnergyModel(40.0, 1.0, 0.5)
    a = run(world, energy, strategy=strategy).steps
    b = run(world, energy, strategy=strategy).steps
    assert a == b


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(worlds(), st.sampled_from([30.0, 60.0, 320.0]), st.sampled_from(STRATEGIES), st.integers(1, 3),
       st.sampled_from([0.0, 0.35]))
def test_readings_that_come_late_still_give_a_safe_complete_run(world, capacity, strategy, late, per_turn):
    """The agent decides a cell or two ahead of where the vehicle has sensed: a planner told of
    each reading only ``late`` steps on must still cover all it can reach, keep its reserve and
    keep clear of obstacles it had not seen when it chose the step."""
    energy = EnergyModel(capacity, 1.0, 0.5, per_turn=per_turn, travel_per_turn=2 * per_turn)
    result = run(world, energy, 5.0, strategy=strategy, late=late)
    assert_run_is_sound(world, energy, result)
    assert_clearance(world, result)
    assert_left_only_beyond_reach(world, result, capacity, per_turn=energy.turn("advance"))
