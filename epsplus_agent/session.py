"""One agent run, wired up: link with tlog, planner, energy, event log, outputs.

Shared by ``epsplus-agent run`` (a real vehicle or ArduSub SITL) and ``epsplus-agent
simulate`` (the embedded emulator over loopback). Everything the run writes goes into one
directory::

    mission.tlog      every MAVLink message in and out (pymavlink's tlog format)
    events.jsonl      the agent's decisions, one JSON object per line
    missions/NNNN.plan, NNNN.waypoints   each uploaded mission (QGC .plan and QGC WPL 110)
    summary.json      what was covered, trips, distances, energy, timings
    trajectory.png    the paper-style figure
"""
from __future__ import annotations

import json
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Awaitable, Callable

import numpy as np

from .agent import Agent, AgentError, RunStats
from .battery import EnergyEstimator, drain_per_second
from .config import Config
from .errors import UserError
from .events import EventLog
from .geometry import GridFrame
from .link.connection import MavConnection
from .mission import Mission
from .planner.energy import EnergyModel
from .planner.epsplus import EpsilonStarPlus, PlannerConfig
from .planner.grid import E, O
from .plot import plot_trajectory
from .sonar import VirtualSonar
from .state import load_state, save_state
from .tlog import TlogWriter
from .world import GridMap


@dataclass(frozen=True)
class Outputs:
    root: Path

    @classmethod
    def create(cls, root: str | Path, fresh: bool = False) -> "Outputs":
        """The output folder; ``fresh`` clears a previous run's files from it first."""
        root = Path(root)
        try:
            (root / "missions").mkdir(parents=True, exist_ok=True)
            if fresh:
                for old in [*(root / "missions").glob("*.plan"), *(root / "missions").glob("*.waypoints"),
                            root / "mission.tlog", root / "events.jsonl", root / "vehicle.tlog"]:
                    old.unlink(missing_ok=True)
        except OSError as exc:
            raise UserError(f"cannot create output directory {root}: {exc}") from None
        return cls(root)

    tlog = property(lambda self: self.root / "mission.tlog")
    events = property(lambda self: self.root / "events.jsonl")
    summary = property(lambda self: self.root / "summary.json")
    picture = property(lambda self: self.root / "trajectory.png")


def flight_energy(cfg: Config) -> EnergyModel:
    """The scenario's energy model with the agent's safety reserve.

    A real battery is read to the percent and also drains while the vehicle turns, holds or
    waits for an upload; the reserve (``[agent] reserve_pct`` of E0, unless the scenario asks
    for more) is what keeps those from ever running it flat.
    """
    e = cfg.scenario.energy
    return replace(e, reserve=max(e.reserve, e.capacity * cfg.agent.reserve_pct / 100.0))


def make_planner(cfg: Config, shape: tuple[int, int], dock) -> EpsilonStarPlus:
    sc = cfg.scenario
    return EpsilonStarPlus(PlannerConfig(
        shape=shape, dock=dock, cell_m=sc.map.cell_m, energy=flight_energy(cfg), strategy=sc.planner.strategy,
        level0_radius=sc.planner.level0_radius, coarse_radius=sc.planner.coarse_radius,
        turn_weight=sc.planner.turn_weight, restart=sc.planner.restart))


def estimator(cfg: Config) -> EnergyEstimator:
    """The battery's reader, with the model's own drain per second as the floor of its clock
    and the agent's reserve (kept in battery units, not scaled by the learned cost)."""
    e, v = flight_energy(cfg), cfg.vehicle
    return EnergyEstimator(e, full_pct=cfg.agent.full_pct,
                           drain_per_s=drain_per_second(e, v.coverage_speed, v.transit_speed),
                           reading_step_pct=1.0)  # BATTERY_STATUS is a whole percent, and ArduPilot truncates


class Progress:
    """A terminal line per step of progress: coverage %, trip, battery."""

    def __init__(self, total_cells: int, stream=sys.stderr, every_pct: float = 5.0) -> None:
        self.total = max(total_cells, 1)
        self.stream = stream
        self.every = every_pct
        self._next = 0.0

    def __call__(self, agent: Agent) -> None:
        covered = int((agent.planner.states == E).sum())
        pct = 100.0 * covered / self.total
        if pct + 1e-9 < self._next:
            return
        self._next = (pct // self.every + 1) * self.every
        b = agent.telemetry.battery
        battery = "?" if b is None or b.remaining_pct is None else f"{b.remaining_pct:.0f} %"
        print(f"  coverage {pct:5.1f} %  trip {agent.planner.trips:2d}  battery {battery:>5}"
              f"  uploads {agent.stats.uploads}", file=self.stream, flush=True)


Attach = Callable[["Agent"], Callable[[], Awaitable[None]] | None]


async def fly(cfg: Config, conn_str: str, out: Outputs, world: GridMap, *, virtual_sonar: bool = False,
              progress: Callable | None = None, state_file: str | Path | None = None,
              attach: list[Attach] | None = None) -> tuple[Agent, RunStats]:
    """Connect, cover, come home. ``world`` gives the grid's shape and dock (its obstacles are
    used only by the virtual sonar).

    ``attach``: observers of the run (the ground-station reporter, the web page), each called
    with the agent before it starts; one may return an async ``close`` run when the run ends.
    They read the agent and its events (``agent.events.listeners``) and must change nothing.
    """
    events = EventLog(out.events)
    tlog = TlogWriter(out.tlog)
    link = None
    try:
        planner = make_planner(cfg, world.shape, world.dock)
        anchor: dict = {}
        if state_file is not None:
            loaded = load_state(state_file)
            if loaded is not None:
                restored, anchor = loaded
                if restored.config.shape != world.shape or restored.config.dock != world.dock:
                    raise UserError(f"state file {state_file} is for a {restored.config.shape} grid with dock "
                                    f"{restored.config.dock}, not this area")
                planner = restored
                events.emit("resumed", state_file=str(state_file), at=list(planner.position), trips=planner.trips,
                            covered=int((planner.states == E).sum()))
        link = await MavConnection.open(
            conn_str, source_system=cfg.link.source_system, target_system=cfg.link.target_system,
            tlog=tlog, signing_key=cfg.link.signing_key_file, require_signing=cfg.link.require_signing,
            heartbeat_timeout=cfg.link.heartbeat_timeout_s, manual_control=cfg.link.manual_control)
        await link.wait_heartbeat(cfg.link.heartbeat_timeout_s)
        events.emit("connected", connect=conn_str)
        sonar = VirtualSonar(world, cfg.scenario.sensor.range_m, cfg.scenario.sensor.beams) if virtual_sonar else None
        def on_commit(agent: Agent) -> None:
            if state_file is not None:
                save_state(state_file, agent.planner, {**agent.telemetry.anchor(), "entered": agent.track_cells.cells(),
                                                       "evidence": agent.senses.evidence.to_dict()})
            if progress:
                progress(agent)

        agent = Agent(link, planner, GridFrame(world.dock, world.cell_m), cfg.agent, events,
                      estimator(cfg), sonar, cfg.vehicle,
                      on_progress=on_commit, on_upload=MissionArchive(out.root / "missions"), params=cfg.params)
        agent.telemetry.restore_anchor(anchor)  # a resumed agent must not take "here" for the dock
        agent.track_cells.restore(anchor.get("entered", []))
        agent.senses.evidence.restore(anchor.get("evidence"))
        closers = [c for c in (a(agent) for a in attach or []) if c is not None]
        try:
            stats = await agent.run()
        except AgentError as exc:
            events.emit("aborted", why=str(exc))
            raise UserError(str(exc)) from None
        except UserError as exc:  # the vehicle said no (a mission, a parameter): for the operator
            events.emit("aborted", why=str(exc))
            raise
        finally:
            for close in closers:
                await close()
        return agent, stats
    finally:
        if link is not None:
            await link.close()
        tlog.close()
        events.close()


class MissionArchive:
    """Saves every uploaded mission as QGC .plan and QGC WPL 110 files, numbered in order.

    A record, not a resume point: written atomically, not fsynced, the .plan on one line (a
    mission is archived at every upload, hundreds a mission)."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.count = 0

    def __call__(self, mission: Mission) -> None:
        from .missionfile import save_plan, save_wpl

        self.count += 1
        stem = self.folder / f"{self.count:04d}"
        save_plan(stem.with_suffix(".plan"), mission.items, durable=False, compact=True)
        save_wpl(stem.with_suffix(".waypoints"), mission.items, durable=False)


def summarise(agent: Agent, stats: RunStats, world: GridMap, extra: dict | None = None) -> dict:
    """The run's figures, in the same terms as ``epsplus-agent plan``'s summary."""
    planner = agent.planner
    explored = planner.states == E
    reachable = world.reachable_from_dock()
    entered = agent.track_cells.entered
    fit = agent.energy.fit()
    n_reachable = max(int(reachable.sum()), 1)
    summary = {
        "map": world.name,
        "shape": list(world.shape),
        "dock": list(world.dock),
        # coverage is what the vehicle's reported track entered, not what the plan said
        "covered_cells": int((entered & reachable).sum()),
        "reachable_free_cells": int(reachable.sum()),
        "coverage_ratio": round(float((entered & reachable).sum() / n_reachable), 6),
        "never_entered_cells": [[int(r), int(c)] for r, c in np.argwhere(reachable & ~entered)][:200],
        "missed_steps": stats.missed,
        "trips": planner.trips,
        "path_length_m": {"coverage": round(stats.coverage_m, 3), "travel": round(stats.travel_m, 3),
                          "total": round(stats.coverage_m + stats.travel_m, 3)},
        # the plan as flown: the cells committed to, straight lines between them (the track is above)
        "committed_path_m": round(stats.committed_m, 3),
        "energy_used_model": round(stats.energy_model_used, 3),  # metres and turns, by the planner's model
        "turns": stats.turns,
        "energy_used_turns": round(stats.turn_energy, 3),
        "energy_used_measured": round(stats.energy_measured_used, 3),
        "cost_ratio": round(agent.energy.cost_ratio(), 4),  # flight by the battery / by the model, over all trips
        "learned_cost_per_m": None if fit is None else {"coverage": round(fit.coverage_per_m, 4),
                                                         "travel": round(fit.travel_per_m, 4),
                                                         "samples": fit.samples},
        "min_battery_pct": stats.min_battery_pct,
        "uploads": stats.uploads,
        "replans": stats.replans,
        "retreats": stats.retreats,
        "retreat_reasons": {"energy": stats.retreats - stats.retreats_covered, "covered": stats.retreats_covered},
        "steps": stats.steps,
        "tail_entries": stats.tail_entries,
        "recoveries": stats.recoveries,
        "outages": stats.outages,
        "sensor_faults": list(agent.energy.flags),
        "dropped_messages": dict(agent.telemetry.dropped),
        "link": agent.link.stats.__dict__ if hasattr(agent.link.stats, "__dict__") else {},
        "wall_s": round(stats.wall_s, 3),
    }
    if int((explored & reachable).sum()) != summary["covered_cells"] or (explored & ~entered).any():
        summary["plan_covered_cells"] = int((explored & reachable).sum())  # what the plan claims, where it differs
        summary["plan_covered_not_entered"] = [[int(r), int(c)] for r, c in np.argwhere(explored & ~entered)][:200]
    summary.update(extra or {})
    return summary


def write_outputs(out: Outputs, agent: Agent, summary: dict, truth_obstacles: np.ndarray | None) -> None:
    out.summary.write_text(json.dumps(summary, indent=2, default=str) + "\n")
    planner = agent.planner
    obstacles = truth_obstacles if truth_obstacles is not None else planner.states == O
    steps = [{"cell": list(s.cell), "segment": s.segment, "covers": s.covers} for s in agent.flown]
    missed = np.zeros(planner.config.shape, dtype=bool)
    for r, c in summary["never_entered_cells"]:
        missed[r, c] = True
    plot_trajectory(out.picture, planner.config.shape, obstacles, planner.config.dock, steps,
                    f"{summary['map']}: {summary['trips']} trips, coverage {100 * summary['coverage_ratio']:.1f} %"
                    " (track)", missed=missed)
