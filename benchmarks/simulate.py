"""A whole mission: `epsplus-agent plan` against `epsplus-agent simulate` on the same scenario.

Prints wall time, coverage, trips, path length and energy of both, and their ratios:
the online agent (emulator, MAVLink over loopback, real uploads) against the offline planner
that senses at every cell centre and moves instantly.

    python3 benchmarks/simulate.py [--config configs/paper.toml] [--speedup 200]
"""
from __future__ import annotations

import argparse
import asyncio
import tempfile
import time
from pathlib import Path

from epsplus_agent.commands.simulate import simulate
from epsplus_agent.config import load_config
from epsplus_agent.offline import run, summary_dict
from epsplus_agent.session import Outputs, flight_energy
from epsplus_agent.world import load_map

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "paper.toml"))
    ap.add_argument("--speedup", type=float, default=200.0)
    args = ap.parse_args()
    cfg = load_config(args.config)
    sc = cfg.scenario
    world = load_map(sc.map.file, sc.map.dock, sc.map.cell_m)

    t0 = time.perf_counter()
    offline = summary_dict(world, sc.energy, run(world, sc.energy, sc.sensor.range_m, sc.sensor.beams,
                                                 sc.planner.strategy), sc.planner.strategy)
    plan_s = time.perf_counter() - t0
    flight = flight_energy(cfg)  # the agent keeps a reserve: plan with it too, for a like-for-like figure
    reserved = summary_dict(world, flight, run(world, flight, sc.sensor.range_m, sc.sensor.beams,
                                               sc.planner.strategy), sc.planner.strategy)

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        online = asyncio.run(simulate(cfg, world, Outputs.create(tmp), args.speedup))
        sim_s = time.perf_counter() - t0

    rows = [
        ("wall time (s)", plan_s, float("nan"), sim_s),
        ("coverage ratio", offline["coverage_ratio"], reserved["coverage_ratio"], online["coverage_ratio"]),
        ("trips", offline["trips"], reserved["trips"], online["trips"]),
        ("path length (m)", offline["path_length_m"]["total"], reserved["path_length_m"]["total"],
         online["path_length_m"]["total"]),
        ("energy used, model units", offline["energy_used"], reserved["energy_used"], online["energy_used_model"]),
        ("energy used, from the battery", float("nan"), float("nan"), online["energy_used_measured"]),
    ]
    print(f"scenario {Path(args.config).name}: {world.shape[0]} x {world.shape[1]}, E0 {sc.energy.capacity:g}, "
          f"speed-up {args.speedup:g}; plan+reserve = plan with the agent's flight reserve ({flight.reserve:g})")
    print(f"{'':32s}{'plan':>12s}{'plan+reserve':>14s}{'simulate':>12s}{'sim/plan+r':>12s}")
    for name, a, r, b in rows:
        ratio = b / r if r and r == r else float("nan")
        print(f"{name:32s}{a:12.3f}{r:14.3f}{b:12.3f}{ratio:12.3f}")
    print(f"simulated time {online['sim_time_s']:.0f} s at {args.speedup:g}x; collisions {online['collisions']}, "
          f"ran flat {online['ran_flat']}, lowest battery {online['min_battery_pct']} %, uploads {online['uploads']}, "
          f"re-synchronisations {online['recoveries']}")


if __name__ == "__main__":
    main()
