"""What a stop at a waypoint costs the emulated vehicle, in planner units: the figure behind
``[energy] per_turn`` (covering) and ``travel_per_turn`` (advancing, retreating).

ArduSub's S-curve navigator stops at every corner of a mission (real SITL, 90° corners), and the
emulator, fitted to it, stops at every waypoint. This flies the emulator's own guidance
(``sim.vehicle.guide``, 20 Hz) from rest to rest over legs of a few lengths, at the config's two
speeds, integrates the emulated battery's power over each, and compares it with the same metres
at the held cruise speed. The difference does not depend on the leg's length: it is the stop.
It is printed in seconds and in planner units (one unit is a metre of coverage at the held
coverage speed, as ``sim.battery.BatteryConfig.for_planner_units`` defines it), beside what the
config prices a turn at.

    python3 benchmarks/stop_cost.py                          # configs/paper.toml
    python3 benchmarks/stop_cost.py --config configs/sitl.toml
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path

from epsplus_agent.config import load_config
from sim.battery import BatteryConfig
from sim.vehicle import DynamicsConfig, Goal, VehicleState, guide

ROOT = Path(__file__).resolve().parents[1]
DT = 0.05  # the emulator's physics step
LEGS_M = (3.0, 5.0, 10.0, 20.0)


def leg(length_m: float, commanded: float, dyn: DynamicsConfig, battery: BatteryConfig) -> tuple[float, float]:
    """Seconds and joules from rest to rest over ``length_m`` (arrived as the emulator judges it)."""
    state, goal = VehicleState(), Goal(length_m, 0.0, commanded)
    t = joules = 0.0
    while True:
        state.north, state.east = guide(state, goal, dyn, DT)
        t += DT
        joules += battery.power_w(state.speed) * DT
        if math.hypot(length_m - state.north, state.east) < dyn.acceptance_m and state.speed < dyn.arrive_speed:
            return t, joules
        if t > 100 * length_m / max(commanded, 1e-3):
            raise RuntimeError(f"the emulated vehicle never arrived over {length_m} m at {commanded} m/s")


def stop_cost(commanded: float, dyn: DynamicsConfig, battery: BatteryConfig, unit_j: float) -> tuple[float, float]:
    """(seconds, units) a stop loses against cruising at the speed held when ``commanded``: the
    largest over the legs (they agree to a few hundredths)."""
    cruise = commanded * dyn.speed_fraction
    worst_s = worst_u = 0.0
    for length in LEGS_M:
        t, joules = leg(length, commanded, dyn, battery)
        at_cruise_s = length / cruise
        worst_s = max(worst_s, t - at_cruise_s)
        worst_u = max(worst_u, (joules - battery.power_w(cruise) * at_cruise_s) / unit_j)
    return worst_s, worst_u


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "paper.toml"), help="run configuration (TOML)")
    args = ap.parse_args()
    cfg = load_config(Path(args.config))
    energy, vehicle, dyn = cfg.scenario.energy, cfg.vehicle, DynamicsConfig()
    battery = BatteryConfig()
    held = vehicle.coverage_speed * dyn.speed_fraction
    unit_j = battery.energy_per_metre(held) / energy.coverage_per_m
    print(f"{args.config}: a unit is {unit_j:.1f} J, {unit_j / battery.power_w(held):.2f} s of coverage flight")
    for name, commanded, segment in (("coverage", vehicle.coverage_speed, "coverage"),
                                     ("transit", vehicle.transit_speed, "advance")):
        seconds, units = stop_cost(commanded, dyn, battery, unit_j)
        print(f"  {name:8s} {commanded:.2f} m/s commanded, {commanded * dyn.speed_fraction:.2f} held: a stop loses "
              f"{seconds:.2f} s = {units:.2f} units; the config prices a turn at {energy.turn(segment):.2f}")


if __name__ == "__main__":
    main()
