"""``epsplus-agent plot``: redraw a run's coverage figure from its tlog alone."""
from __future__ import annotations

import argparse
import math
from pathlib import Path

from ..errors import UserError
from ..plot import plot_trajectory
from ..replay import replay_tlog


def register(sub) -> None:
    p = sub.add_parser("plot", help="redraw a run's coverage picture from its tlog",
                       description="Rebuild the track, the obstacles the sonar saw, the trips and the "
                                   "coverage / advance / retreat segments from a .tlog alone, and draw "
                                   "them like 'plan' and 'simulate' do. A file holding several runs is "
                                   "drawn from its last run.")
    p.add_argument("tlog", metavar="LOG.tlog", help="telemetry log written by the agent")
    p.add_argument("--out", metavar="PNG", help="picture to write (default: LOG.png next to the log)")
    p.add_argument("--cell", type=float, default=1.0, metavar="M", help="cell size in metres (default 1)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    if not (args.cell > 0 and math.isfinite(args.cell)):
        raise UserError(f"--cell must be a positive number, got {args.cell}")
    log = Path(args.tlog)
    out = Path(args.out) if args.out else log.with_suffix(".png")
    replay = replay_tlog(log, args.cell)
    try:
        plot_trajectory(out, replay.shape, replay.obstacles, replay.dock, replay.steps, replay.title(log.stem))
    except OSError as exc:
        raise UserError(f"cannot write {out}: {exc.strerror or exc}") from None
    runs = f" (last of {replay.runs} runs in the file)" if replay.runs > 1 else ""
    print(f"replayed {len(replay.track)} positions{runs}: {replay.trips} trips, {replay.path_length_m:.1f} m, "
          f"{100 * replay.coverage_ratio:.0f}% of {int(replay.seen_free.sum())} seen free cells covered at coverage "
          f"speed, {100 * replay.entered_ratio:.0f}% entered by the track, "
          f"{int(replay.obstacles.sum())} obstacle cells; wrote {out}")
    return 0
