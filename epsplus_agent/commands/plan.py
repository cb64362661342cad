"""``epsplus-agent plan``: run the planner offline on a map with a simulated sonar and write the results."""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from ..errors import UserError
from ..offline import run, summary_dict, trajectory_dict
from ..planner.energy import EnergyModel
from ..planner.epsplus import STRATEGIES, PlannerConfig
from ..plot import plot_trajectory
from ..world import load_map, parse_cell

_DEFAULT_STRATEGY = PlannerConfig.__dataclass_fields__["strategy"].default


def register(sub) -> None:
    p = sub.add_parser("plan", help="plan a coverage offline on a map with a simulated sonar",
                       description="Run the coverage planner against a ground-truth map with a simulated 360° "
                                   "sonar; write trajectory.json, summary.json and trajectory.png to DIR.")
    p.add_argument("--map", required=True, help="MovingAI .map or plain text grid ('.' free, '#' obstacle, 'D' dock)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--dock", type=parse_cell, metavar="ROW,COL", help="dock cell (default: 'D' mark, else SW corner)")
    p.add_argument("--energy", type=float, default=320.0, metavar="E0", help="battery capacity (default 320)")
    p.add_argument("--cov-cost", type=float, default=1.0, metavar="C", help="energy per metre covering (default 1.0)")
    p.add_argument("--travel-cost", type=float, default=0.5, metavar="T",
                   help="energy per metre advancing/retreating (default 0.5)")
    p.add_argument("--turn-cost", type=float, default=0.0, metavar="U",
                   help="energy per change of direction while covering, on top of the metres (default 0: the "
                        "paper's model; the vehicle stops at every corner, and configs/paper.toml prices that)")
    p.add_argument("--travel-turn-cost", type=float, default=None, metavar="U",
                   help="energy per change of direction advancing/retreating (default: --turn-cost)")
    p.add_argument("--sensor-range", type=float, default=5.0, metavar="R", help="sonar range in metres (default 5)")
    p.add_argument("--cell", type=float, default=1.0, metavar="M", help="cell size in metres (default 1)")
    p.add_argument("--strategy", choices=STRATEGIES, default=_DEFAULT_STRATEGY,
                   help=f"planner (default {_DEFAULT_STRATEGY}): wavefront = ε*+ trips with the wavefront "
                        "coverage rule; epsplus = the paper's ε*+ (restart near the dock after a recharge); "
                        "resume = ε*+ that resumes where the retreat began")
    p.add_argument("--no-picture", action="store_true", help="do not draw trajectory.png (faster)")
    p.set_defaults(func=main)


def _positive(name: str, value: float) -> None:
    if not (value > 0 and math.isfinite(value)):
        raise UserError(f"{name} must be a positive number, got {value}")


def _has_free_neighbour(world) -> bool:
    r, c = world.dock
    rows, cols = world.shape
    return any(0 <= r + dr < rows and 0 <= c + dc < cols and not world.blocked[r + dr, c + dc]
               for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)))


def main(args: argparse.Namespace) -> int:
    for name in ("energy", "cov_cost", "travel_cost", "sensor_range", "cell"):
        _positive("--" + name.replace("_", "-"), getattr(args, name))
    world = load_map(args.map, args.dock, args.cell)
    for name in ("turn_cost", "travel_turn_cost"):
        value = getattr(args, name)
        if value is not None and not (value >= 0 and math.isfinite(value)):
            raise UserError(f"--{name.replace('_', '-')} must be a number >= 0, got {value}")
    energy = EnergyModel(args.energy, args.cov_cost, args.travel_cost, per_turn=args.turn_cost,
                         travel_per_turn=args.travel_turn_cost)
    if _has_free_neighbour(world) and energy.cost(2 * world.cell_m, "advance") > energy.usable:
        raise UserError(f"--energy {args.energy} is too small: reaching the nearest cell and coming back "
                        f"needs {energy.cost(2 * world.cell_m, 'advance'):g}")
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create output directory {out}: {exc}") from None
    result = run(world, energy, args.sensor_range, strategy=args.strategy)
    traj = trajectory_dict(world, energy, result)
    summary = summary_dict(world, energy, result, args.strategy)
    (out / "trajectory.json").write_text(json.dumps(traj) + "\n")
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    written = "trajectory.json, summary.json"
    if not args.no_picture:
        plot_trajectory(out / "trajectory.png", world.shape, world.blocked, world.dock, traj["steps"],
                        f"{world.name}: {summary['strategy']}, {summary['trips']} trips, "
                        f"{summary['path_length_m']['total']:.0f} m")
        written += ", trajectory.png"
    print(f"covered {summary['covered_cells']}/{summary['reachable_free_cells']} reachable cells in "
          f"{summary['trips']} trips, {summary['path_length_m']['total']:.1f} m, "
          f"energy {summary['energy_used']:.1f}; wrote {out}/{written}")
    return 0
