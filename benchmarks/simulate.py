"""Whole missions in lock-step: the flown mission against the plan it flies, map by map.

For each scenario: `epsplus-agent plan` (the planner alone, sensing at every cell centre, with the
agent's flight reserve) against `epsplus-agent simulate` (emulator + agent over loopback MAVLink,
lock-step time, sensor noise on). Coverage and path come from the vehicle's reported track;
holds and uploads from the agent's events. Prints one row a map and the ratios the targets are on:

    flown path <= 1.05 x planned path, trips <= planned + 1, holds <= 1 per trip, coverage 100 %.

Two plans are shown: by the scenario's model ("plan"), and at what a metre cost the vehicle by
its battery in the flown run ("@cost": the model's costs times that ratio), which is the plan the
agent really flies (it plans with the battery's figure).

Where a flown mission is longer than its plan, two columns say which part of the agent it comes
from: "steps m" is the path of the cells the agent committed to, one after another
(``committed_path_m`` in ``summary.json``), so "track/steps" is what flying them cost over their straight lines
(execution: overshoot, holds, rejoins) and "steps" over "@cost m" is what its decisions cost over
the planner's own (sensing between cells and with noise, planning ahead of the vehicle, the
energy it believed it had). flown / @cost = track/steps x steps/@cost. "late" is how many steps
of each uploaded plan the vehicle flew whatever it was sent (the median): the steps its planner
decided on readings that old (``benchmarks/late_readings.py`` prices that lag for the planner alone).

    python3 benchmarks/simulate.py                 # the paper's two scenarios and the four public maps
    python3 benchmarks/simulate.py --only paper    # names containing "paper"
    python3 benchmarks/simulate.py --seeds 20 --only paper   # collisions / flat batteries over 20 seeds
"""
from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from epsplus_agent import lockstep
from epsplus_agent.commands.simulate import LINK_BAUD, LINK_LATENCY_MS, simulate
from epsplus_agent.config import load_config, parse_config
from epsplus_agent.events import read_events
from epsplus_agent.offline import run, summary_dict
from epsplus_agent.session import Outputs, flight_energy
from epsplus_agent.world import load_map
from sim import FaultConfig

ROOT = Path(__file__).resolve().parents[1]
MAPS = ROOT.parent / "shared" / "maps"
# E0 = 320 everywhere (the paper's, and what ../shared/maps/README.md's BWave figures use)
SCENARIOS = [("paper scenario 1", ROOT / "configs" / "paper.toml", None),
             ("paper scenario 2", ROOT / "configs" / "scenario2.toml", None),
             *((name, None, MAPS / f"{name}.map") for name in
               ("room-32-32-4", "random-32-32-20", "random-64-64-20", "den312d"))]


def noise(seed: int) -> FaultConfig:
    """Sonar range noise and drop-outs, a noisy gauge, a little loss, on simulate's link model
    (115,200 baud, 2 ms each way): what a real vehicle has."""
    return FaultConfig(range_noise_m=0.02, sensor_dropout=0.02, battery_noise=0.005, loss_in=0.01,
                       loss_out=0.01, baud=LINK_BAUD, latency_ms=LINK_LATENCY_MS, seed=seed)


def config_for(cfg_path: Path | None, map_path: Path | None):
    if cfg_path is not None:
        return load_config(cfg_path)
    base = load_config(ROOT / "configs" / "paper.toml")
    sc = base.scenario
    return replace(base, scenario=replace(sc, map=replace(sc.map, file=str(map_path), dock=None)))


def scenarios(only: str = ""):
    """(name, config, map) of each scenario whose name contains ``only``."""
    for name, cfg_path, map_path in SCENARIOS:
        if only in name:
            cfg = config_for(cfg_path, map_path)
            sc = cfg.scenario
            yield name, cfg, load_map(sc.map.file, sc.map.dock, sc.map.cell_m)


def flown(cfg, world, seed: int, keep: Path | None = None) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Outputs.create(keep or tmp, fresh=True)
        t0 = time.perf_counter()
        summary = lockstep.run(simulate(cfg, world, out, None, emulator_options={"faults": noise(seed)}))
        summary["wall_s"] = time.perf_counter() - t0
        events = list(read_events(out.events))
        kinds = [e["event"] for e in events]
        summary["holds"] = kinds.count("hold")
        # steps of each uploaded plan the vehicle flew whatever it was sent: how late its readings were
        summary["locked_median"] = statistics.median([e.get("locked", 0) for e in events if e["event"] == "plan"] or [0])
        summary["docked"] = kinds.count("docked")
    return summary


def planned(cfg, world, cost: float = 1.0, late: int = 0) -> dict:
    """The planner alone, with the agent's reserve; ``cost`` scales what a metre costs.

    At ``cost`` = 1 it is the plan by the scenario's model. A vehicle's metre costs what its
    battery says (on the emulator about a quarter more than the model: it slows at every
    waypoint and draws its hotel load while it does), and the agent plans with that; the plan at
    the flown run's learned cost is the one the flown mission can be held to.
    """
    sc = cfg.scenario
    energy = flight_energy(cfg)  # the agent keeps a reserve: the plan it is held to keeps it too
    energy = energy.scaled(cost)
    return summary_dict(world, energy, run(world, energy, sc.sensor.range_m, sc.sensor.beams, sc.planner.strategy,
                                           late=late), sc.planner.strategy)


def learned_cost(summary: dict) -> float:
    """What the battery gave over what the model says the flown metres cost, trip by trip from
    each full reading (the agent's own figure; at least 1)."""
    return summary["cost_ratio"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="", help="run only scenarios whose name contains this")
    ap.add_argument("--seeds", type=int, default=1, help="seeded runs per scenario (noise and loss seeds)")
    ap.add_argument("--json", metavar="FILE", help="also write the rows as JSON")
    ap.add_argument("--keep", metavar="DIR", help="keep each run's outputs in DIR/<scenario>-<seed>/")
    args = ap.parse_args()
    rows = []
    print(f"{'scenario':18s}{'cells':>6s}{'cov %':>7s}{'flown m':>9s}{'plan m':>8s}{'ratio':>7s}{'trips':>6s}"
          f"{'plan':>5s}{'cost':>6s}{'@cost m':>8s}{'ratio':>6s}{'trips':>6s}{'steps m':>8s}{'track/steps':>12s}"
          f"{'late':>5s}{'holds':>6s}{'/trip':>6s}{'uploads':>8s}{'coll':>5s}{'flat':>5s}{'min %':>6s}{'wall s':>8s}")
    for name, cfg, world in scenarios(args.only):
        plan = planned(cfg, world)
        for seed in range(args.seeds):
            keep = Path(args.keep) / f"{name.replace(' ', '-')}-{seed + 1}" if args.keep else None
            s = flown(cfg, world, seed + 1, keep)
            path, plan_path = s["path_length_m"]["total"], plan["path_length_m"]["total"]
            cost = learned_cost(s)
            at_cost = planned(cfg, world, cost)
            row = {"scenario": name, "seed": seed + 1, "cells": s["reachable_free_cells"],
                   "coverage_pct": 100 * s["coverage_ratio"], "flown_m": path, "plan_m": plan_path,
                   "ratio": path / plan_path, "trips": s["trips"], "plan_trips": plan["trips"],
                   "learned_cost": cost, "plan_at_cost_m": at_cost["path_length_m"]["total"],
                   "ratio_at_cost": path / at_cost["path_length_m"]["total"], "plan_at_cost_trips": at_cost["trips"],
                   "steps_m": s["committed_path_m"], "track_over_steps": path / s["committed_path_m"],
                   "locked_median": s["locked_median"], "holds": s["holds"], "holds_per_trip": s["holds"] / max(s["trips"], 1), "uploads": s["uploads"],
                   "collisions": s["collisions"], "ran_flat": s["ran_flat"], "true_min_pct": s["true_min_battery_pct"],
                   "wall_s": s["wall_s"], "sim_time_s": s["sim_time_s"]}
            rows.append(row)
            print(f"{name:18s}{row['cells']:6d}{row['coverage_pct']:7.1f}{path:9.0f}{plan_path:8.0f}{row['ratio']:7.2f}"
                  f"{row['trips']:6d}{row['plan_trips']:5d}{cost:6.2f}{row['plan_at_cost_m']:8.0f}"
                  f"{row['ratio_at_cost']:6.2f}{row['plan_at_cost_trips']:6d}{row['steps_m']:8.0f}"
                  f"{row['track_over_steps']:12.3f}{row['locked_median']:5.1f}{row['holds']:6d}{row['holds_per_trip']:6.1f}"
                  f"{row['uploads']:8d}{row['collisions']:5d}{int(row['ran_flat']):5d}{row['true_min_pct']:6.1f}"
                  f"{row['wall_s']:8.1f}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
