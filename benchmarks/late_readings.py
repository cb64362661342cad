"""What deciding ahead of the vehicle costs: the planner alone, each reading a few steps late.

A flying vehicle does not wait at each cell for the next mission: the agent plans the cell after
the one the vehicle flies to, and uploads it, before the vehicle gets there and senses. So its
decisions are made on readings a cell or two old. This runs the planner alone (sensing at cell
centres, as ``epsplus-agent plan``) with every reading reaching it ``k`` steps late, map by map,
at the scenario's costs or at a cost factor (``--cost 1.27``: what a metre cost the emulated
vehicle on the public maps), and prints path, trips, and the path over the path at the first ``k`` (0 by default).

    python3 benchmarks/late_readings.py               # the six maps of benchmarks/simulate.py, k = 0..3
    python3 benchmarks/late_readings.py --only room --cost 1.27 --late 0 1 2

Compare ``steps m`` in ``benchmarks/simulate.py`` (the cells the agent committed to in flight)
with these rows at the flown run's learned cost.
"""
from __future__ import annotations

import argparse
import time

from simulate import planned, scenarios


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="", help="run only scenarios whose name contains this")
    ap.add_argument("--cost", type=float, default=1.0, help="times the model's cost per metre (default 1)")
    ap.add_argument("--late", type=int, nargs="+", default=[0, 1, 2, 3], metavar="K",
                    help="steps each reading comes late (default 0 1 2 3)")
    args = ap.parse_args()
    print(f"{'scenario':18s}{'cost':>6s}" + "".join(f"{f'k={k} m (trips)':>18s}{f'x k={args.late[0]}':>7s}" for k in args.late)
          + f"{'cov %':>7s}{'s':>6s}")
    for name, cfg, world in scenarios(args.only):
        t0 = time.perf_counter()
        line, base, worst = f"{name:18s}{args.cost:6.2f}", None, 100.0
        for k in args.late:
            s = planned(cfg, world, args.cost, late=k)
            total = s["path_length_m"]["total"]
            base = base or total
            worst = min(worst, 100 * s["coverage_ratio"])
            cell = f"{total:.0f} ({s['trips']})"
            line += f"{cell:>18s}{total / base:7.3f}"
        print(line + f"{worst:7.1f}{time.perf_counter() - t0:6.0f}", flush=True)


if __name__ == "__main__":
    main()
