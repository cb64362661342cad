"""Shared checks for the planner tests: replaying a run against the ground truth."""
from __future__ import annotations

import numpy as np

from epsplus_agent.geometry import cell_centre, segment_blocked
from epsplus_agent.planner.grid import E


def assert_run_is_sound(world, energy, result) -> None:
    steps, p = result.steps, result.planner
    dock = world.dock
    assert steps[0].cell == dock and steps[-1].cell == dock
    assert p.done and not p.needs_recharge
    # straight segments between consecutive steps never cut an obstacle or squeeze past one
    cells = [dock] + [s.cell for s in steps]
    for a, b in zip(cells, cells[1:]):
        assert not segment_blocked(world.blocked, cell_centre(a), cell_centre(b)), (a, b)
    # replay the energy model independently; every retreat ends at the dock, then a recharge
    left, prev = energy.capacity, dock
    for i, s in enumerate(steps):
        left -= energy.cost(np.hypot(s.cell[0] - prev[0], s.cell[1] - prev[1]) * world.cell_m, s.segment)
        assert abs(left - s.energy_left) < 1e-6
        assert left >= energy.reserve - 1e-9
        last_of_retreat = s.segment == "retreat" and (i + 1 == len(steps) or steps[i + 1].segment != "retreat")
        if last_of_retreat:
            assert s.cell == dock
            left = energy.capacity
        prev = s.cell
    assert steps[-1].segment == "retreat" or all(s.cell == dock for s in steps)
    # only free cells are tasked, each once
    tasked = [s.cell for s in steps if s.covers]
    assert len(tasked) == len(set(tasked))
    explored = p.states == E
    assert not (explored & world.blocked).any()
    assert explored.sum() == len(tasked)


def uncovered_reachable(world, result) -> set:
    explored = result.planner.states == E
    return {tuple(map(int, c)) for c in np.argwhere(world.reachable_from_dock() & ~explored)}
