"""``epsplus-agent simulate``: the emulator in-process, the agent against it over loopback MAVLink."""
from __future__ import annotations

import argparse
import asyncio
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

from ..config import Config, load_config, parse_config
from .. import lockstep
from ..errors import UserError
from ..scenario import MapSection, SensorSection
from ..session import Outputs, Progress, fly, summarise, write_outputs
from ..world import GridMap, load_map, parse_cell

DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "paper.toml"


def register(sub) -> None:
    p = sub.add_parser(
        "simulate", help="fly a full coverage mission on the embedded ArduSub emulator",
        description=(
            "Start the vehicle emulator (in a child process, on its own core, as SITL runs) and the "
            "agent against it over real MAVLink on loopback TCP, fly the whole coverage (retreats, recharges, advances) and write "
            "DIR/mission.tlog, events.jsonl, missions/, summary.json and trajectory.png. "
            "With no --map and no --config it runs the paper scenario (configs/paper.toml)."),
        epilog=(
            "examples:\n"
            "  epsplus-agent simulate --out out/demo\n"
            "  epsplus-agent simulate --map ../shared/maps/room-32-32-4.map --energy 200 --out out/room\n"
            "  epsplus-agent simulate --config configs/scenario2.toml --speedup 100 --out out/s2\n"
            "  mavlogdump.py --types MISSION_ITEM_INT out/demo/mission.tlog   # inspect the log\n"),
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", metavar="FILE", help="scenario/agent TOML (default: configs/paper.toml)")
    p.add_argument("--map", help="ground-truth map (overrides the config's [map] file)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--dock", type=parse_cell, metavar="ROW,COL", help="dock cell")
    p.add_argument("--energy", type=float, metavar="E0", help="battery capacity in planner units")
    p.add_argument("--sensor-range", type=float, metavar="R", help="sonar range in metres")
    p.add_argument("--speedup", type=float, default=None, metavar="N",
                   help="run against the wall clock at N simulated seconds per wall second, the emulator in "
                        "a child process (default: lock-step, as fast as the code computes; the same inputs "
                        "give the same run)")
    p.add_argument("--charge-w", type=float, default=100.0, metavar="W", help="dock charging power (default 100 W)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    from ..operator_view import add_arguments
    add_arguments(p)  # --web HOST:PORT, --no-gcs-report (docs/operator.md)
    p.set_defaults(func=main)


def _scenario_config(args) -> Config:
    path = Path(args.config) if args.config else DEFAULT_CONFIG
    if args.config or (args.map is None and path.exists()):
        cfg = load_config(path)
    else:
        cfg = parse_config({}, "defaults")
    sc = cfg.scenario
    if args.map:
        sc = replace(sc, map=MapSection(args.map, sc.map.cell_m, None))
    if args.dock:
        sc = replace(sc, map=replace(sc.map, dock=args.dock))
    if args.energy is not None:
        _positive("--energy", args.energy)
        sc = replace(sc, energy=replace(sc.energy, capacity=args.energy))
    if args.sensor_range is not None:
        _positive("--sensor-range", args.sensor_range)
        sc = replace(sc, sensor=SensorSection(args.sensor_range, sc.sensor.beams))
    if sc.map.file is None:
        raise UserError("no map: give --map MAP or a --config whose [map] names a file")
    return replace(cfg, scenario=sc)


def _positive(name: str, value: float) -> None:
    if not (value > 0 and math.isfinite(value)):
        raise UserError(f"{name} must be a positive number, got {value}")


def main(args: argparse.Namespace) -> int:
    if args.speedup is not None:
        _positive("--speedup", args.speedup)
    _positive("--charge-w", args.charge_w)
    cfg = _scenario_config(args)
    world = load_map(cfg.scenario.map.file, cfg.scenario.map.dock, cfg.scenario.map.cell_m)
    out = Outputs.create(args.out, fresh=True)
    from ..operator_view import observers
    job = simulate(cfg, world, out, args.speedup, args.charge_w, quiet=args.quiet, attach=observers(args, world))
    summary = lockstep.run(job) if args.speedup is None else asyncio.run(job)
    print(f"covered {summary['covered_cells']}/{summary['reachable_free_cells']} reachable cells "
          f"({100 * summary['coverage_ratio']:.1f} %) in {summary['trips']} trips, "
          f"{summary['path_length_m']['total']:.0f} m, energy {summary['energy_used_model']:.0f} (model) / "
          f"{summary['energy_used_measured']:.0f} (battery), collisions {summary['collisions']}, "
          f"{summary['wall_s']:.1f} s wall; wrote {out.root}/")
    return 0


def _wall_clock_protocol(speedup: float):
    """Mission-protocol timers of 1 s / 8 s of *wall* time, whatever the speed-up.

    The vehicle's clock runs fast, but the link and the agent at its other end run in real
    time: a re-request after 1 simulated second would be 5 ms of wall time at 200x. (In
    lock-step both run on one simulated clock, and the vehicle's timers are its own again.)
    """
    from sim.mission_server import MissionServerConfig

    return MissionServerConfig(retry_s=1.0 * speedup, timeout_s=8.0 * speedup)


class _Vehicle:
    """The emulator: on this event loop (lock-step: it runs on the loop's simulated clock, step
    for step with the agent), or in a child process at a speed-up against the wall clock."""

    def __init__(self, cfg, speedup: float | None) -> None:
        from dataclasses import replace as _replace

        from sim import Emulator
        from sim.process import EmulatorProcess

        if speedup is None:
            self._emu, self._process = Emulator(_replace(cfg, speedup=1.0)), None
        else:
            self._emu = None
            self._process = EmulatorProcess(_replace(cfg, speedup=speedup, mission=_wall_clock_protocol(speedup)))

    async def start(self) -> str:
        if self._emu is not None:
            return (await self._emu.start(["tcp:127.0.0.1:0"]))[0]
        return self._process.start(["tcp:127.0.0.1:0"])[0]

    async def stop(self):
        if self._emu is not None:
            await self._emu.stop()
            return self._emu.truth
        return self._process.stop()


# The link between agent and autopilot, in simulated time: a companion computer on the
# autopilot's serial port at 115,200 baud (10 bits a byte, frames back to back), 2 ms each way.
# A 30-item mission upload and its read-back then take about a second, sharing the line with the
# vehicle's telemetry, as on a real vehicle.
LINK_BAUD, LINK_LATENCY_MS = 115_200.0, 2.0


async def simulate(cfg: Config, world: GridMap, out: Outputs, speedup: float | None = None,
                   charge_w: float = 100.0, quiet: bool = True, emulator_options: dict | None = None,
                   attach: list | None = None, link: tuple[float, float] = (LINK_BAUD, LINK_LATENCY_MS)) -> dict:
    """Run the whole mission; returns the summary (also written to ``out``).

    ``speedup`` None: lock-step (run this on :func:`epsplus_agent.lockstep.run`); a number: the
    emulator in a child process at that many simulated seconds per wall second. ``link``: the
    link model (baud, one-way latency in ms), unless ``emulator_options`` gives its own faults.
    """
    from sim import BatteryConfig, EmulatorConfig, FaultConfig

    options = dict(emulator_options or {})
    options.setdefault("faults", FaultConfig(baud=link[0], latency_ms=link[1]))
    energy = cfg.scenario.energy
    battery = BatteryConfig.for_planner_units(energy.capacity, cfg.vehicle.coverage_speed,
                                              energy.coverage_per_m, charge_w=charge_w)
    vehicle = _Vehicle(EmulatorConfig(world=world, sonar_range_m=cfg.scenario.sensor.range_m, battery=battery,
                                      tlog=str(out.root / "vehicle.tlog"), **options), speedup)
    endpoint = await vehicle.start()
    progress = None if quiet else Progress(int(world.reachable_from_dock().sum()), sys.stderr)
    t0 = time.perf_counter()
    try:
        agent, stats = await fly(cfg, endpoint, out, world, progress=progress, attach=attach)
    finally:
        truth = await vehicle.stop()
    summary = summarise(agent, stats, world, {
        "collisions": truth.collisions, "ran_flat": truth.ran_flat,
        "final_cell": list(truth.cell), "final_battery_pct": round(truth.battery_pct, 2),
        "true_min_battery_pct": round(truth.min_battery_pct, 2),
        "armed_at_end": truth.armed, "sim_time_s": round(truth.sim_time, 1),
        "time": "lock-step" if speedup is None else f"real time x{speedup:g}",
        "wall_s": round(time.perf_counter() - t0, 3),
    })
    write_outputs(out, agent, summary, world.blocked)
    return summary
