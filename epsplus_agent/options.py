"""The agent's knobs (``[agent]``), its counters, and the one error that ends a run.

Plain data shared by the agent's parts (perception, gauge, legs, takeover, execution, dock and
the supervisor in ``agent.py``), kept apart so that each part can be built and tested alone.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

COVERAGE = "coverage"
PARAM_NAME = re.compile(r"^[A-Z][A-Z0-9_]{0,15}$")  # ArduPilot's parameter names: at most 16 characters

# How the battery is charged on the dock. "wait": a charger fills it, the agent waits for the gauge.
# "battery_reset": there is none (ArduSub SITL; a battery swapped by hand): MAV_CMD_BATTERY_RESET
# tells the autopilot's coulomb counter the battery is full, then the gauge is waited for as usual.
CHARGE_MODES = ("wait", "battery_reset")


@dataclass(frozen=True)
class VehicleOptions:
    """How the vehicle flies the plan (the ``[vehicle]`` config section)."""

    depth_m: float = 2.0
    coverage_speed: float = 0.5  # m/s: slow, so the task sensor covers each cell
    transit_speed: float = 1.0   # m/s: advances, retreats and the fail-safe tail

    def speed_for(self, segment: str) -> float:
        return self.coverage_speed if segment == COVERAGE else self.transit_speed


@dataclass(frozen=True)
class AgentOptions:
    """Knobs of the agent loop (the ``[agent]`` config section)."""

    max_leg_steps: int = 40          # how far ahead one mission plans
    extend_after_steps: int = 2      # a plan that grew by this many steps is worth uploading ...
    extend_below_steps: int = 10     # ... once the mission in flight has fewer planned steps left than this
    reach_m: float = 0.45            # a planned cell counts as visited within this distance
    full_pct: float = 99.0           # recharge until the battery reads this much
    reserve_pct: float = 10.0        # never plan to use the last this-many % of E0
    sonar_tolerance_m: float = 0.05
    resweep_m: float = 0.3           # use a new sonar sweep once the vehicle has moved this far
    clearance_m: float = 0.3         # keep flown legs this far from obstacles and unknown cells
    max_padding: int = 200           # highest item number a mission's first waypoint may take
    partial_writes: bool = True      # send only the items that changed (MISSION_WRITE_PARTIAL_LIST)
    ready_timeout_s: float = 120.0   # wait this long for a position estimate
    charge: str = "wait"             # at the dock: "wait" for the charger, or "battery_reset" (no charger)
    charge_timeout_s: float = 7200.0  # vehicle seconds to wait at the dock for a full battery
    stall_timeout_s: float = 120.0   # vehicle seconds without progress before re-synchronising
    max_recoveries: int = 5          # re-synchronisations before the run is given up
    outage_timeout_s: float = 600.0  # seconds to wait for a lost link before giving up
    hold_min_s: float = 15.0         # vehicle seconds a hold point waits for the next mission, at least
    hold_max_s: float = 30.0         # ... and at most: if the agent is gone, the vehicle goes on after it
    plan_s_per_step: float = 0.002   # simulated seconds a planned step costs (lock-step only: a model of the
                                     # companion computer; on a real clock planning takes its real time)


@dataclass
class RunStats:
    uploads: int = 0
    replans: int = 0
    retreats: int = 0          # plans that turned home: for energy, or with nothing known left to cover
    retreats_covered: int = 0  # of which the second kind
    advances: int = 0
    steps: int = 0
    tail_entries: int = 0
    missed: int = 0   # covering steps committed whose cell the track never entered (handed back)
    recoveries: int = 0
    outages: int = 0
    wall_s: float = 0.0
    coverage_m: float = 0.0
    travel_m: float = 0.0
    committed_m: float = 0.0  # straight lines between the cells committed to (the track is the two above)
    turns: int = 0  # changes of direction of the steps committed to ...
    turn_energy: float = 0.0  # ... and what the model priced them at
    energy_model_used: float = 0.0     # model units, from the steps flown
    energy_measured_used: float = 0.0  # model units, from the battery's drops
    min_battery_pct: float | None = None

    @property
    def odometer_m(self) -> float:
        return self.coverage_m + self.travel_m


class AgentError(RuntimeError):
    """The run could not go on (the vehicle refused, stalled or the link is gone)."""
