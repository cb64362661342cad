"""Planner benchmarks: decision time and memory at 50x50, 200x200, 1000x1000; epsplus vs resume.

    python3 benchmarks/planner.py            # about a minute on a shared 2-core machine

Decision time is the wall time of one ``next_step()`` (sensing and observation excluded,
reported separately). Large grids are not covered to the end: a few thousand decisions of
a run in progress are timed. Memory is the tracemalloc peak while building and running.
"""
from __future__ import annotations

import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from epsplus_agent.offline import run, summary_dict  # noqa: E402
from epsplus_agent.planner.energy import EnergyModel  # noqa: E402
from epsplus_agent.world import GridMap, load_map, map_from_text  # noqa: E402


def islands(n: int, seed: int = 1) -> GridMap:
    """An n x n map with scattered rectangular islands (about 8 % blocked), dock bottom-left."""
    rng = np.random.default_rng(seed)
    blocked = np.zeros((n, n), dtype=bool)
    for _ in range(max(n * n // 300, 3)):
        r, c = rng.integers(0, n, 2)
        h, w = rng.integers(2, 7, 2)
        blocked[r:r + h, c:c + w] = True
    blocked[n - 6:, :6] = False
    return GridMap(blocked, (n - 1, 0), 1.0, f"islands-{n}")


def timed(world: GridMap, max_steps: int | None, energy: EnergyModel = EnergyModel()):
    """Decision times from an untraced run, then peak memory from a traced one (tracemalloc is slow)."""
    t0 = time.perf_counter()
    result = run(world, energy, max_steps=max_steps, partial=max_steps is not None)
    wall = time.perf_counter() - t0
    tracemalloc.start()
    run(world, energy, max_steps=min(max_steps or 10**9, 1000), partial=True)
    _cur, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return result, wall, peak


def report(name: str, result, wall: float, peak: int) -> None:
    d = np.array(result.decision_ms)
    o = np.array(result.observe_ms)
    print(f"{name:>24}: {len(d):6d} decisions  median {np.median(d):.3f} ms  p99 {np.percentile(d, 99):.3f} ms"
          f"  max {d.max():.1f} ms | observe median {np.median(o):.3f} ms | peak mem {peak / 2**20:.1f} MiB (first 1000 steps)"
          f" | {wall:.1f} s")


def main() -> None:
    print("== decision time and memory ==")
    open50 = map_from_text("\n".join(["." * 50] * 50), name="open-50")
    for world, steps in ((open50, None), (islands(50), None), (islands(200), 4000), (islands(1000), 3000)):
        result, wall, peak = timed(world, steps)
        report(f"{world.name} {world.shape[0]}x{world.shape[1]}", result, wall, peak)
        if world is open50:
            s = summary_dict(world, EnergyModel(), result, "epsplus")
            print(f"   open 50x50 total path {s['path_length_m']['total']:.1f} m (target <= 3090 m; offline "
                  f"reference 3087 m / 8 recharges), recharges {s['recharges']}, "
                  f"energy {s['energy_used']:.1f}, coverage {s['coverage_ratio']:.3f}")
    print("== paper scenarios: total energy epsplus vs resume ==")
    for cfg in ("scenario1", "scenario2"):
        world = load_map(ROOT / "configs" / "maps" / f"{cfg}.txt", (49, 0))
        out = {}
        for strategy in ("epsplus", "resume"):
            out[strategy] = summary_dict(world, EnergyModel(), run(world, strategy=strategy), strategy)
        e, r = out["epsplus"], out["resume"]
        print(f"{cfg}: epsplus energy {e['energy_used']:.1f} ({e['path_length_m']['total']:.1f} m, "
              f"{e['trips']} trips) vs resume {r['energy_used']:.1f} ({r['path_length_m']['total']:.1f} m, "
              f"{r['trips']} trips): ratio {e['energy_used'] / r['energy_used']:.3f}")


if __name__ == "__main__":
    main()
