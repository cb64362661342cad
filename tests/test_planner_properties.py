"""Property tests of whole ε*+ runs on random maps against the ground truth."""
import numpy as np
from hypothesis import HealthCheck, given, settings, strategies as st

from epsplus_agent.offline import run
from epsplus_agent.planner.energy import EnergyModel
from epsplus_agent.planner.visibility import path_length
from epsplus_agent.world import GridMap, default_dock
from planner_helpers import assert_run_is_sound, uncovered_reachable

SETTINGS = settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def worlds(draw):
    rows, cols = draw(st.integers(6, 14)), draw(st.integers(6, 14))
    density = draw(st.sampled_from([0.0, 0.1, 0.2, 0.3]))
    seed = draw(st.integers(0, 2**31 - 1))
    blocked = np.random.default_rng(seed).random((rows, cols)) < density
    blocked[rows - 1, 0] = False
    return GridMap(blocked, default_dock(blocked), 1.0, f"random-{seed}")


@SETTINGS
@given(worlds(), st.sampled_from([30.0, 60.0, 320.0]), st.sampled_from(["epsplus", "resume"]),
       st.sampled_from([3.0, 5.0]))
def test_random_maps_are_covered_safely(world, capacity, strategy, sensor):
    energy = EnergyModel(capacity, 1.0, 0.5)
    result = run(world, energy, sensor, strategy=strategy)
    assert_run_is_sound(world, energy, result)
    missing = uncovered_reachable(world, result)
    # a reachable cell is left only if it was reported beyond round-trip reach of E0
    assert missing <= set(result.planner.beyond)
    for cell in missing:  # the planner's own best known way there and back exceeds E0
        home = result.planner.home_path(cell)
        assert not home or 2 * 0.5 * path_length(home) > capacity - 1e-9
    if capacity >= 2 * 0.5 * (world.shape[0] * world.shape[1]):
        assert not missing  # E0 above any possible round trip: everything reachable is covered


@settings(max_examples=15, deadline=None)
@given(worlds(), st.sampled_from(["epsplus", "resume"]))
def test_identical_input_gives_identical_output(world, strategy):
    energy = EnergyModel(40.0, 1.0, 0.5)
    a = run(world, energy, strategy=strategy).steps
    b = run(world, energy, strategy=strategy).steps
    assert a == b
