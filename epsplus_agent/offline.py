"""Offline harness: run the planner against a ground-truth map with the simulated sonar.

The vehicle follows every step exactly; the sonar senses at the dock before the first
decision and at every step's cell. Outputs are plain dicts (trajectory and summary) so the
command line, the tests and the benchmarks share them.
"""
from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from .planner.energy import EnergyModel, direction, turned
from .planner.epsplus import EpsilonStarPlus, PlannerConfig, Step
from .planner.grid import E
from .planner.sensing import SimulatedSonar
from .world import GridMap


@dataclass
class RunResult:
    steps: list[Step]
    planner: EpsilonStarPlus
    decision_ms: list[float] = field(default_factory=list)  # wall time of each next_step()
    decision_cpu_ms: list[float] = field(default_factory=list)  # its thread CPU time (a shared machine
    # preempts: wall time then includes other processes' turns)
    observe_ms: list[float] = field(default_factory=list)


def run(world: GridMap, energy: EnergyModel = EnergyModel(), sensor_range_m: float = 5.0,
        beams: int = 72, strategy: str | None = None, max_steps: int | None = None,
        partial: bool = False, late: int = 0, **planner_options) -> RunResult:
    """Cover ``world`` from its dock; stops at the planner's end.

    ``strategy`` None is the planner's default. ``max_steps`` is a safety net (an error when
    hit), or with ``partial`` a deliberate cut-off (benchmarks time a run in progress).

    ``late``: each step's reading reaches the planner only after ``late`` more steps are
    decided. A vehicle that flies on while the next mission is planned and uploaded decides a
    cell or two ahead of where it has sensed; this is what that costs the planner alone. Readings
    still pending are all taken when the planner has nothing left to do (and it looks for work
    again, as the agent's does after every commit), and on the dock.
    """
    if strategy is not None:
        planner_options["strategy"] = strategy
    cfg = PlannerConfig(shape=world.shape, dock=world.dock, cell_m=world.cell_m, energy=energy,
                        **planner_options)
    planner = EpsilonStarPlus(cfg)
    sonar = SimulatedSonar(world.blocked, sensor_range_m / world.cell_m, beams)
    limit = max_steps if max_steps is not None else 50 * world.blocked.size + 1000
    result = RunResult([], planner)
    _sense(planner, sonar, world.dock, result)
    pending: deque = deque()  # cells stepped on whose reading has not reached the planner yet
    while len(result.steps) < limit:
        t0, c0 = time.perf_counter(), time.thread_time()
        step = planner.next_step()
        result.decision_ms.append((time.perf_counter() - t0) * 1e3)
        result.decision_cpu_ms.append((time.thread_time() - c0) * 1e3)
        if step is None:
            if not pending:
                break
            _sense_pending(planner, sonar, pending, 0, result)
            planner.recheck_work()  # what the way home showed may be more to cover (as the agent does)
            if planner.needs_recharge:
                planner.recharge()
            continue
        result.steps.append(step)
        pending.append(step.cell)
        _sense_pending(planner, sonar, pending, late, result)
        if planner.needs_recharge:
            _sense_pending(planner, sonar, pending, 0, result)
            planner.recharge()
    else:
        if partial:
            return result
        raise RuntimeError(f"planner did not finish within {limit} steps")
    return result


def _sense_pending(planner: EpsilonStarPlus, sonar: SimulatedSonar, pending: deque, keep: int,
                   result: RunResult) -> None:
    """The oldest pending readings reach the planner, until ``keep`` are left."""
    while len(pending) > keep:
        _sense(planner, sonar, pending.popleft(), result)


def _sense(planner: EpsilonStarPlus, sonar: SimulatedSonar, cell, result: RunResult) -> None:
    """An exact reading where everything in range is known repeats what the planner has (most
    steps of a sweep): skipping it leaves the plan as it was and halves a run's time."""
    if planner.knows_all(*sonar.reach(cell)):
        return
    free, obstacles = sonar.sense_arrays(cell)
    t0 = time.perf_counter()
    planner.observe(free, obstacles)
    result.observe_ms.append((time.perf_counter() - t0) * 1e3)


def trajectory_dict(world: GridMap, energy: EnergyModel, result: RunResult) -> dict:
    return {
        "dock": list(world.dock),
        "cell_m": world.cell_m,
        "shape": list(world.shape),
        "energy": energy.to_dict(),
        "steps": [
            {"cell": list(s.cell), "segment": s.segment, "energy_left": round(s.energy_left, 6),
             "covers": s.covers}
            for s in result.steps
        ],
    }


def turns(cells: list[tuple[int, int]]) -> int:
    """Heading changes along the path (zero-length steps ignored; the first move is no turn)."""
    count, way = 0, None
    for a, b in zip(cells, cells[1:]):
        if way is not None and turned(way, a, b):
            count += 1
        way = direction(a, b) or way
    return count


def summary_dict(world: GridMap, energy: EnergyModel, result: RunResult, strategy: str | None = None) -> dict:
    p = result.planner
    reachable = world.reachable_from_dock()
    explored = p.states == E
    cells = [s.cell for s in result.steps]
    entered: dict = {}
    for a, b in zip(cells, cells[1:]):
        if a != b:
            entered[b] = entered.get(b, 0) + 1
    lengths = {k: round(v, 6) for k, v in p.lengths.items()}
    used = sum(energy.cost(v, k) for k, v in p.lengths.items()) + p.turn_energy
    dms = np.array(result.decision_ms or [0.0])
    return {
        "map": world.name,
        "shape": list(world.shape),
        "dock": list(world.dock),
        "strategy": strategy or p.config.strategy,
        "covered_cells": int(explored.sum()),
        "reachable_free_cells": int(reachable.sum()),
        "coverage_ratio": round(float((explored & reachable).sum() / max(reachable.sum(), 1)), 6),
        "unreachable_cells": {"sealed": len(p.deferred), "beyond_energy": len(p.beyond)},
        "trips": p.trips,
        "recharges": p.trips - 1,
        "path_length_m": {**lengths, "total": round(sum(p.lengths.values()), 6)},
        "energy_used": round(used, 6),
        "min_energy_left": round(min((s.energy_left for s in result.steps), default=energy.capacity), 6),
        "turns": turns(cells),
        "cells_entered_more_than_once": sum(1 for n in entered.values() if n > 1),
        "steps": len(result.steps),
        "decision_ms": {
            "median": round(float(np.median(dms)), 4),
            "p99": round(float(np.percentile(dms, 99)), 4),
            "max": round(float(dms.max()), 4),
        },
    }
