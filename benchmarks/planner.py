"""Planner benchmarks: the issue-11 table map by map, decisions on large grids, map families.

    python3 benchmarks/planner.py             # everything: about 3 minutes on a shared 2-core machine
    python3 benchmarks/planner.py --no-cli    # without the `epsplus-agent plan` wall times
    python3 benchmarks/planner.py --only table|large|families

The table: total path and recharges of the default planner (paper costs 1.0 / 0.5 per m, E0 =
320, 1 m cells, 5 m sonar), its ratio to BWave's figure (an offline planner given the whole
map, ../shared/maps/README.md) or, for the paper's scenarios, to this project's figure before
the wavefront rule; decision time (one ``next_step()``, sensing and observing excluded) median /
p99 / max in thread CPU time, the wall-clock max in brackets (on a shared machine the wall clock
also counts other processes' turns); the in-process run; and the wall time of ``epsplus-agent
plan`` with and without the figure (a fresh process each, so start-up counts; CPU seconds in
brackets). "was" repeats the figures measured before this work. Targets are checked at the end.

Before each timed run what the benchmark process already holds (its imports, scipy's among them,
earlier results) is frozen out of the garbage collector's reach (``gc.freeze``): otherwise a full
collection scanning that heap lands on some decision (14 ms seen on den312d). The planner's own
garbage is still collected as usual.
"""
from __future__ import annotations

import argparse
import gc
import math
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from epsplus_agent.offline import run, summary_dict  # noqa: E402
from epsplus_agent.planner.energy import EnergyModel  # noqa: E402
from epsplus_agent.world import GridMap, load_map  # noqa: E402
from planner_maps import families, islands, open_field, random_field, to_text  # noqa: E402

SHARED = ROOT.parent / "shared" / "maps"
# name: (file, dock, reference path in m, what the reference is)
MAPS = {
    "room-32-32-4": (SHARED / "room-32-32-4.map", (31, 1), 1086.9, "BWave"),
    "random-32-32-20": (SHARED / "random-32-32-20.map", (31, 2), 1199.2, "BWave"),
    "random-64-64-20": (SHARED / "random-64-64-20.map", (63, 1), 5657.5, "BWave"),
    "den312d": (SHARED / "den312d.map", (78, 5), 4037.1, "BWave"),
    "scenario1": (ROOT / "configs/maps/scenario1.txt", (49, 0), 3076.4 * 0.9, "before-10%"),
    "scenario2": (ROOT / "configs/maps/scenario2.txt", (49, 0), 3350.3 * 0.9, "before-10%"),
}
# measured before this work (strategy epsplus, then the default): path m (recharges),
# decision p99 / max ms, `plan` wall s with the figure (issue 11's table and this session)
WAS = {
    "room-32-32-4": ("1360.0 (3)", "8.3 / 36", "4.5"),
    "random-32-32-20": ("1813.4 (5)", "24 / 69", "7.2"),
    "random-64-64-20": ("7695.1 (20)", "269 / 2374", "73.5"),
    "den312d": ("5042.1 (13)", "15 / 60", "21.6"),
    "scenario1": ("3076.4 (8)", "0.8 / 3.8", "9.0"),
    "scenario2": ("3350.3 (9)", "0.8 / 2.2", "9.0"),
    "open-50": ("3055.7 (8)", "0.8 / 6", "9.0"),
}


def timed_run(world: GridMap, *args, **kwargs):
    """:func:`offline.run` with the process's earlier objects frozen (see above)."""
    gc.collect()
    gc.freeze()
    try:
        return run(world, *args, **kwargs)
    finally:
        gc.unfreeze()


def decisions(result) -> tuple[float, float, float, float]:
    """Median, p99 and max of the decisions' CPU time, and the wall-clock max (ms)."""
    d = np.array(result.decision_cpu_ms or [0.0])
    wall = max(result.decision_ms or [0.0])
    return float(np.median(d)), float(np.percentile(d, 99)), float(d.max()), float(wall)


def plan_wall(map_path: Path, dock, picture: bool, runs: int = 3) -> tuple[float, float]:
    """Wall and CPU seconds of a fresh ``epsplus-agent plan`` process: the median of ``runs``
    (one run on a 2-core machine is off by a third whenever anything else wakes up)."""
    times = sorted(_plan_once(map_path, dock, picture) for _ in range(runs))
    return times[len(times) // 2]


def _plan_once(map_path: Path, dock, picture: bool) -> tuple[float, float]:
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-m", "epsplus_agent.cli", "plan", "--map", str(map_path), "--out", out]
        if dock is not None:
            cmd += ["--dock", f"{dock[0]},{dock[1]}"]
        if not picture:
            cmd.append("--no-picture")
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, cwd=ROOT)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def table(cli: bool) -> dict:
    worlds: list[tuple[str, GridMap, Path | None, float | None, str]] = []
    for name, (path, dock, ref, kind) in MAPS.items():
        if path.exists():
            worlds.append((name, load_map(path, dock), path, ref, kind))
        else:
            print(f"({name}: {path} not found, skipped)")
    tmp = Path(tempfile.mkdtemp(prefix="planner-bench-"))
    for world in (open_field(50), random_field(50)):
        path = tmp / f"{world.name}.txt"
        path.write_text(to_text(world))
        worlds.append((world.name, world, path, None, ""))
    head = (f"{'map':>16} {'path m (rech.)':>15} {'ref':>8} {'ratio':>6} {'dec. median/p99/max (wall) ms':>31} "
            f"{'run s':>5} {'plan s: fig':>13} {'no fig':>12} | was: path, p99/max, plan s")
    print(head)
    print("-" * len(head))
    rows = {}
    for name, world, path, ref, kind in worlds:
        energy = EnergyModel()
        t0 = time.perf_counter()
        result = timed_run(world, energy)
        wall = time.perf_counter() - t0
        s = summary_dict(world, energy, result)
        total = s["path_length_m"]["total"]
        med, p99, mx, wmx = decisions(result)
        fig = nofig = (math.nan, math.nan)
        if cli:
            dock = world.dock if path.suffix == ".map" or name.startswith("scenario") else None
            fig, nofig = plan_wall(path, dock, True), plan_wall(path, dock, False)
        ratio = f"{total / ref:.3f}" if ref else "-"
        was = WAS.get(name, ("-", "-", "-"))
        cover = "" if s["coverage_ratio"] == 1.0 else f" coverage {s['coverage_ratio']:.3f}!"
        print(f"{name:>16} {total:9.1f} ({s['recharges']:2d}) {(f'{ref:.1f}' if ref else '-'):>8} {ratio:>6} "
              f"{med:7.3f} / {p99:5.2f} / {mx:5.2f} ({wmx:5.2f}) {wall:5.2f} {fig[0]:5.2f} ({fig[1]:4.2f}) "
              f"{nofig[0]:5.2f} ({nofig[1]:4.2f}) | {was[0]}, {was[1]}, {was[2]}{cover}")
        rows[name] = dict(total=total, ref=ref, kind=kind, p99=p99, max=mx, wall_max=wmx, fig=fig[0],
                          nofig=nofig[0], shape=world.shape, coverage=s["coverage_ratio"])
    print("ref: BWave's figure, or 90 % of this project's figure before the change (the scenarios' target)")
    if cli:
        floor = startup()
        print(f"start-up alone: `epsplus-agent --help` {floor[0]:.2f} s ({floor[1]:.2f} s CPU; it imports every "
              f"subcommand); importing scipy.ndimage (world.reachable_from_dock, for the summary) "
              f"{floor[2]:.2f} s; matplotlib.pyplot (the figure) {floor[3]:.2f} s")
    return rows


def startup() -> tuple[float, float, float, float]:
    """What `plan` pays before planning: the CLI's imports, scipy.ndimage, matplotlib (wall s)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "epsplus_agent.cli", "--help"], check=True, capture_output=True, cwd=ROOT)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)

    def import_cost(module: str) -> float:
        code = f"import time, numpy; t = time.perf_counter(); import {module}; print(time.perf_counter() - t)"
        return float(subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                                    text=True).stdout)

    return wall, cpu, import_cost("scipy.ndimage"), import_cost("matplotlib.pyplot")


def paper_strategies() -> None:
    print("\n== the paper's scenarios by strategy: total path m (recharges), energy, decision p99 / max ms ==")
    for name in ("scenario1", "scenario2"):
        path, dock, _ref, _kind = MAPS[name]
        world = load_map(path, dock)
        cells = []
        for strategy in ("wavefront", "epsplus", "resume"):
            result = timed_run(world, EnergyModel(), strategy=strategy)
            s = summary_dict(world, EnergyModel(), result)
            _m, p99, mx, _w = decisions(result)
            cells.append(f"{strategy} {s['path_length_m']['total']:.1f} ({s['recharges']}), {s['energy_used']:.0f}, "
                         f"{p99:.2f} / {mx:.2f}")
        print(f"{name}: " + " | ".join(cells))


def large() -> dict:
    print("\n== decisions on large grids (runs in progress; memory: tracemalloc peak of the first 1000 steps) ==")
    out = {}
    for world, steps in ((islands(200), 4000), (random_field(1000), 3000), (islands(1000), 3000)):
        t0 = time.perf_counter()
        result = timed_run(world, EnergyModel(), max_steps=steps, partial=True)
        wall = time.perf_counter() - t0
        tracemalloc.start()
        run(world, EnergyModel(), max_steps=1000, partial=True)
        _cur, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        med, p99, mx, wmx = decisions(result)
        o = np.array(result.observe_ms)
        print(f"{world.name + ' ' + 'x'.join(map(str, world.shape)):>22}: {len(result.decision_ms):5d} decisions, "
              f"median {med:.3f} ms, p99 {p99:.2f} ms, max {mx:.2f} ms (wall {wmx:.2f}) | observe median "
              f"{np.median(o):.3f} ms"
              f" | peak {peak / 2**20:.0f} MiB | {wall:.1f} s")
        out[world.name] = med
    return out


def family_table() -> dict:
    print("\n== map families (generated; 30x30 and 50x50, dock bottom-left): total path m (recharges) ==")
    print(f"{'map':>12} {'wavefront':>14} {'epsplus':>14} {'ratio':>6} {'dec. p99/max ms':>16}")
    ratios, worst = [], {}
    for world in families():
        wave = timed_run(world, EnergyModel())
        paper = timed_run(world, EnergyModel(), strategy="epsplus")
        sw, sp = summary_dict(world, EnergyModel(), wave), summary_dict(world, EnergyModel(), paper)
        tw, tp = sw["path_length_m"]["total"], sp["path_length_m"]["total"]
        ratios.append(tw / tp)
        _m, p99, mx, wmx = decisions(wave)
        worst[world.name] = (p99, mx, wmx, world.shape)
        note = "" if sw["coverage_ratio"] == 1.0 else f"  (covered {sw['covered_cells']} of {sw['reachable_free_cells']}: " \
            f"{sw['unreachable_cells']['sealed']} sealed, {sw['unreachable_cells']['beyond_energy']} beyond E0)"
        print(f"{world.name:>12} {tw:9.1f} ({sw['recharges']:2d}) {tp:9.1f} ({sp['recharges']:2d}) {tw / tp:6.3f} "
              f"{p99:7.2f} / {mx:5.2f}{note}")
    geo = math.exp(sum(map(math.log, ratios)) / len(ratios))
    print(f"wavefront / epsplus: geometric mean {geo:.3f}, range {min(ratios):.3f}-{max(ratios):.3f}")
    return worst


def check(rows: dict, big: dict, worst: dict) -> None:
    print("\n== targets ==")

    def line(what: str, ok: bool, got: str) -> None:
        print(f"  [{'met' if ok else 'MISSED'}] {what}: {got}")

    for name, r in rows.items():
        if r["ref"]:
            line(f"{name} total path <= {r['ref']:.1f} ({r['kind']})", r["total"] <= r["ref"] and r["coverage"] == 1.0,
                 f"{r['total']:.1f}")
    at50 = {k: (v["p99"], v["max"], v["wall_max"]) for k, v in rows.items()
            if v["shape"] == (50, 50) or k == "random-64-64-20"}
    at50.update({k: (p, m, w) for k, (p, m, w, shape) in worst.items() if shape == (50, 50)})
    if at50:
        p99 = max(v[0] for v in at50.values())
        mx = max(v[1] for v in at50.values())
        wmx = max(v[2] for v in at50.values())
        line("decision p99 <= 2 ms at 50x50 and random-64-64-20 (CPU)", p99 <= 2.0,
             f"worst p99 {p99:.2f} ms over {len(at50)} maps")
        line("decision max <= 5 ms there (CPU; wall clock in brackets)", mx <= 5.0,
             f"worst max {mx:.2f} ms ({wmx:.2f} ms)")
    if "random-1000-20" in big:
        line("decision median <= 0.5 ms at 1000x1000, 20 % obstacles", big["random-1000-20"] <= 0.5,
             f"{big['random-1000-20']:.3f} ms")
    if "open-50" in rows and not math.isnan(rows["open-50"]["fig"]):
        fig = max(rows[k]["fig"] for k in rows if rows[k]["shape"] == (50, 50))
        nofig = max(rows[k]["nofig"] for k in rows if rows[k]["shape"] == (50, 50))
        line("plan of a 50x50 map with the figure <= 1.5 s wall", fig <= 1.5, f"worst {fig:.2f} s")
        line("plan of a 50x50 map without the figure <= 0.5 s wall", nofig <= 0.5, f"worst {nofig:.2f} s")
    if "random-64-64-20" in rows and not math.isnan(rows["random-64-64-20"]["fig"]):
        fig = rows["random-64-64-20"]["fig"]
        line("plan of random-64-64-20 with the figure <= 3 s wall", fig <= 3.0, f"{fig:.2f} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-cli", action="store_true", help="skip the epsplus-agent plan wall times")
    ap.add_argument("--only", choices=("table", "large", "families"))
    args = ap.parse_args()
    rows, big, worst = {}, {}, {}
    if args.only in (None, "table"):
        print("== the default planner map by map ==")
        rows = table(not args.no_cli)
        paper_strategies()
    if args.only in (None, "large"):
        big = large()
    if args.only in (None, "families"):
        worst = family_table()
    check(rows, big, worst)


if __name__ == "__main__":
    main()
