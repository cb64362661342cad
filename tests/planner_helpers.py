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
    # replay the energy model independently (metres, and a turn wherever the direction changes,
    # the vehicle setting off facing north); every retreat ends at the dock, then a recharge
    left, prev, heading = energy.capacity, dock, (-1.0, 0.0)
    for i, s in enumerate(steps):
        d = float(np.hypot(s.cell[0] - prev[0], s.cell[1] - prev[1]))
        left -= energy.cost(d * world.cell_m, s.segment)
        if d > 0:
            way = ((s.cell[0] - prev[0]) / d, (s.cell[1] - prev[1]) / d)
            if not np.allclose(way, heading, atol=1e-9):
                left -= energy.turn(s.segment)
            heading = way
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


def cut_off_by(world, cells: set) -> set:
    """Reachable cells that every 4-connected way from the dock passes through ``cells``."""
    from scipy import ndimage

    reach = world.reachable_from_dock()
    open_ = reach.copy()
    for c in cells:
        open_[c] = False
    if not open_[world.dock]:
        return {tuple(map(int, c)) for c in np.argwhere(reach)} - set(cells)
    labels, _n = ndimage.label(open_)
    return {tuple(map(int, c)) for c in np.argwhere(reach & (labels != labels[world.dock]))} - set(cells)


def assert_left_only_beyond_reach(world, result, capacity: float, travel_per_m: float = 0.5,
                                  per_turn: float = 0.0) -> None:
    """A reachable cell is left only if the planner's own best known way there and back (its
    metres, and a turn at each corner and onto it, ``per_turn`` each) exceeds E0, or if every way to it passes such
    a cell (the sonar never saw past them)."""
    from epsplus_agent.planner.visibility import path_length

    p = result.planner
    beyond = set(p.beyond)
    missing = uncovered_reachable(world, result)
    assert missing <= beyond | cut_off_by(world, beyond), sorted(missing - beyond)[:5]
    for cell in missing & beyond:
        home = p.home_path(cell)
        way = travel_per_m * path_length(home) * world.cell_m + per_turn * (len(home) - 1)
        assert not home or 2 * way > capacity - 1e-9, cell
    if capacity >= 2 * (travel_per_m + per_turn) * world.blocked.size * world.cell_m:
        assert not missing  # E0 above any possible round trip: everything reachable is covered


def assert_clearance(world, result) -> None:
    """No segment of the plan touches an obstacle's square, not even at a corner."""
    from epsplus_agent.planner.segments import segment_clear

    cells = [world.dock] + [s.cell for s in result.steps]
    for a, b in zip(cells, cells[1:]):
        assert segment_clear(world.blocked, a, b), (a, b)
