"""``epsplus-sim``: run the emulated ArduSub vehicle on a map, for an agent or a ground station."""
from __future__ import annotations

import argparse
import asyncio
import signal
import sys

from epsplus_agent.errors import UserError
from epsplus_agent.world import load_map, parse_cell

from .battery import BatteryConfig
from .config import EmulatorConfig
from .ekf import BootConfig
from .emulator import Emulator
from .faults import FaultConfig

EPILOG = """\
examples:
  epsplus-sim --map maps/lake.map                       # ArduSub-like vehicle on tcp:127.0.0.1:5760
  mavproxy.py --master tcp:127.0.0.1:5760               # ... then: wp list, mode AUTO, arm throttle
  epsplus-sim --map lake.map --listen tcp:127.0.0.1:5760 --listen tcp:127.0.0.1:5762
                                                        # agent on 5760, a ground station on 5762
  epsplus-sim --map lake.map --listen udpout:127.0.0.1:14550
                                                        # QGroundControl listens on UDP 14550
  epsplus-sim --map lake.map --speedup 50 --tlog out/vehicle.tlog
                                                        # 50x real time; mavlogdump.py out/vehicle.tlog

The map is a MovingAI .map or a text grid ('.' free, '#' obstacle, 'D' dock). The local frame
has its origin at the dock cell's centre, north up the map; --home is the dock's lat/lon.
The vehicle boots in MANUAL, disarmed, at the dock. Ctrl-C stops it.
"""


def _pair(text: str, what: str) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in text.split(","))
    except ValueError:
        raise UserError(f"expected {what} as two numbers A,B, got {text!r}") from None
    return a, b


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="epsplus-sim", formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EPILOG,
        description="An emulated ArduSub vehicle that speaks MAVLink 2 (ardupilotmega dialect): modes, "
                    "arming, the mission protocol, AUTO/GUIDED flight, sonar ray-cast against the map, "
                    "and a battery that drains with speed (and recharges at the dock with --charge-w).")
    p.add_argument("--map", required=True, help="ground-truth map file (MovingAI .map or text grid)")
    p.add_argument("--dock", help="dock cell ROW,COL (default: the map's D, else the south-west free cell)")
    p.add_argument("--cell-m", type=float, default=1.0, help="cell size in metres (default 1)")
    p.add_argument("--listen", action="append", metavar="CONN",
                   help="tcp:HOST:PORT (server), udpin:HOST:PORT or udpout:HOST:PORT; repeatable "
                        "(default tcp:127.0.0.1:5760)")
    p.add_argument("--speedup", type=float, default=1.0, help="simulated seconds per wall second (default 1)")
    p.add_argument("--tlog", help="write every frame the vehicle sends to this tlog file")
    p.add_argument("--home", help="dock latitude,longitude in degrees (default -35.363261,149.165230)")
    p.add_argument("--depth", type=float, default=0.0, help="depth at boot in metres (default 0: at the surface, as SITL)")
    p.add_argument("--water-depth", type=float, default=10.0, help="surface to bottom in metres (default 10)")
    p.add_argument("--sonar-range", type=float, default=5.0, help="horizontal sonar range in metres (default 5)")
    p.add_argument("--capacity-wh", type=float, help="battery capacity in Wh (default 48.84 = 3300 mAh at 14.8 V)")
    p.add_argument("--charge-w", type=float, help="charging power at the dock in W (default: no charger, as on SITL)")
    p.add_argument("--ekf-delay", type=float,
                   help="simulated seconds until the position estimate is good, SITL's boot sequence scaled to it "
                        "(default: SITL's own, 41 s; 0 = ready at once)")
    p.add_argument("--request-int", action="store_true",
                   help="ask for mission items with MISSION_REQUEST_INT (ArduSub uses legacy MISSION_REQUEST)")
    p.add_argument("--loss", type=float, default=0.0, help="frame loss probability, each direction")
    p.add_argument("--latency-ms", type=float, default=0.0, help="one-way latency in simulated ms")
    p.add_argument("--seed", type=int, default=0, help="random seed for faults")
    p.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing key: a file with 32 raw bytes or 64 hex digits (or the hex digits, "
                        "or a passphrase hashed with SHA-256 as MAVProxy's 'signing setup'); every frame sent is signed")
    p.add_argument("--require-signing", action="store_true",
                   help="refuse unsigned frames (commands, mode changes, mission items); needs --signing-key")
    return p


def config_from_args(args: argparse.Namespace) -> EmulatorConfig:
    dock = parse_cell(args.dock) if args.dock else None
    world = load_map(args.map, dock, args.cell_m)
    if args.speedup <= 0:
        raise UserError(f"--speedup must be positive, got {args.speedup}")
    batt = {}
    if args.capacity_wh is not None:
        if args.capacity_wh <= 0:
            raise UserError(f"--capacity-wh must be positive, got {args.capacity_wh}")
        batt["capacity_wh"] = args.capacity_wh
    if args.charge_w is not None:
        batt["charge_w"] = args.charge_w
    extra = {}
    if args.ekf_delay is not None:
        if args.ekf_delay < 0:
            raise UserError(f"--ekf-delay must not be negative, got {args.ekf_delay}")
        extra["boot"] = BootConfig.position_after(args.ekf_delay) if args.ekf_delay else BootConfig.instant()
    if args.home:
        lat, lon = _pair(args.home, "--home LAT,LON")
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise UserError(f"--home {args.home!r} is not a valid latitude,longitude")
        extra.update(home_lat=lat, home_lon=lon)
    if not 0.0 <= args.loss <= 1.0:
        raise UserError(f"--loss must be a probability in [0, 1], got {args.loss}")
    from .mission_server import MissionServerConfig

    if args.require_signing and not args.signing_key:
        raise UserError("--require-signing needs --signing-key FILE")
    if args.signing_key:
        import os

        from epsplus_agent.link.signing_keys import load_signing_key

        if os.sep in args.signing_key and not os.path.isfile(args.signing_key):
            raise UserError(f"--signing-key {args.signing_key}: no such file")  # not a passphrase typo
        extra["signing_key"] = load_signing_key(args.signing_key)
        extra["require_signing"] = args.require_signing

    return EmulatorConfig(
        world=world, depth_m=args.depth, water_depth_m=args.water_depth, sonar_range_m=args.sonar_range,
        speedup=args.speedup, battery=BatteryConfig(**batt),
        faults=FaultConfig(loss_in=args.loss, loss_out=args.loss, latency_ms=args.latency_ms, seed=args.seed),
        mission=MissionServerConfig(request_int=args.request_int), tlog=args.tlog, **extra)


async def _serve(cfg: EmulatorConfig, listen: list[str]) -> None:
    emu = Emulator(cfg)
    endpoints = await emu.start(listen)
    print(f"epsplus-sim: {cfg.world.name} {cfg.world.shape[0]}x{cfg.world.shape[1]}, dock {cfg.world.dock}, "
          f"speed-up {cfg.speedup:g}; serving {' '.join(endpoints)}", flush=True)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            loop.add_signal_handler(sig, stop.set)
        except (NotImplementedError, RuntimeError):
            pass
    try:
        await stop.wait()
    finally:
        await emu.stop()


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = config_from_args(args)
        asyncio.run(_serve(cfg, args.listen or ["tcp:127.0.0.1:5760"]))
    except UserError as exc:
        print(f"epsplus-sim: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:  # a config value out of range
        print(f"epsplus-sim: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
