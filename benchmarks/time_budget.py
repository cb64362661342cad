"""Where a flown mission's seconds went: cruising, slowing for waypoints, standing still.

On the emulator (and by the paper's cost model) a vehicle's battery drains with time far more
than with distance: its hotel load is 20 W, its thrusters a few hundredths of a watt at coverage
speed, and the planner's 1.0 / 0.5 units a metre for coverage / transit are the same energy a
second at either speed (a unit every three seconds at 0.33 and 0.66 m/s). So the cost ratio the agent learns (what a metre cost over what the model says) is
flight time over the time the metres would take at cruise speed, and any second spent below
cruise speed is energy the plan never counted. This reads a run's own records (the vehicle's
reported velocity in ``mission.tlog``, the agent's ``events.jsonl``) and prints, per run:

* flight seconds (armed, off the charger, from ``ready`` on) by speed band;
* seconds at rest in flight (below 0.05 m/s for over half a second), and what the agent was doing
  then (uploading, holding, starting a trip);
* waypoints reached (MISSION_ITEM_REACHED: ArduSub stops at every one) and the seconds lost to
  them: a second at speed ``v`` below the coverage cruise speed ``c`` (the commonest speed) loses
  ``1 - v / c`` of a second against cruising;
* the cost ratio those seconds explain, ``flight s / (flight s - seconds lost)``, beside the one
  the agent learned from the battery (``summary.json``). Transit is faster than coverage and
  loses nothing here, so its own braking is missed: the explained ratio is a floor.

    python3 benchmarks/simulate.py --only room --keep /tmp/kept
    python3 benchmarks/time_budget.py /tmp/kept/*/
"""
from __future__ import annotations

import argparse
import bisect
import json
import math
import sys
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink import mavutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from epsplus_agent.events import read_events  # noqa: E402

BANDS = (0.05, 0.1, 0.2, 0.3, 0.5, 0.8)  # m/s: upper edges; the last band is open
AT_REST = 0.05                              # m/s
MIN_REST_S = 0.5                            # shorter pauses are a waypoint's turn, counted in the bands
EXPLAINED = ("upload", "hold", "plan", "restart", "recharged", "retreat", "transfer_lost")


@dataclass
class Budget:
    flight_s: float = 0.0
    bands: Counter = field(default_factory=Counter)      # band index -> seconds
    rests: list[tuple[float, float]] = field(default_factory=list)
    reached: int = 0
    samples: list[tuple[float, float]] = field(default_factory=list)  # (seconds, speed) in flight

    @property
    def cruise_mps(self) -> float:
        """The commonest flight speed, to a centimetre a second: coverage cruise."""
        seconds: Counter = Counter()
        for dt, v in self.samples:
            seconds[round(v, 2)] += dt
        return max(seconds, key=seconds.__getitem__) if seconds else 0.0

    def lost_s(self) -> float:
        """Seconds lost against flying every metre at coverage cruise speed."""
        c = self.cruise_mps
        return sum(dt * (1.0 - v / c) for dt, v in self.samples if v < c) if c > 0 else 0.0


def _off_charger(events: list[dict]) -> list[tuple[float, float]]:
    """Windows (wall stamps) in which the vehicle flies: from ``ready`` or ``recharged`` to ``docked``."""
    windows, start = [], None
    for e in events:
        if e["event"] in ("ready", "recharged"):
            start = e["t"]
        elif e["event"] in ("docked", "finished") and start is not None:
            windows.append((start, e["t"]))
            start = None
    if start is not None:
        windows.append((start, math.inf))
    return windows


def _inside(windows: list[tuple[float, float]], t: float) -> bool:
    i = bisect.bisect(windows, (t, math.inf)) - 1
    return i >= 0 and windows[i][0] <= t <= windows[i][1]


def budget(run: Path, events: list[dict]) -> Budget:
    windows = _off_charger(events)
    log = mavutil.mavlink_connection(str(run / "mission.tlog"))
    b, armed, prev, rest = Budget(), False, None, None
    while (msg := log.recv_match(type=["LOCAL_POSITION_NED", "HEARTBEAT", "MISSION_ITEM_REACHED"])) is not None:
        kind, t = msg.get_type(), msg._timestamp
        if kind == "HEARTBEAT":
            if msg.get_srcComponent() == 1:
                armed = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            continue
        if kind == "MISSION_ITEM_REACHED":
            b.reached += _inside(windows, t)
            continue
        flying = armed and _inside(windows, t)
        speed = math.hypot(msg.vx, msg.vy)
        if flying and prev is not None and 0 < t - prev < 2.0:
            dt = t - prev
            b.flight_s += dt
            b.bands[bisect.bisect(BANDS, speed)] += dt
            b.samples.append((dt, speed))
        if flying and speed < AT_REST:
            rest = (rest[0], t) if rest else (t, t)
        else:
            if rest and rest[1] - rest[0] > MIN_REST_S:
                b.rests.append(rest)
            rest = None
        prev = t
    return b


def _doing(events: list[dict], start: float, end: float) -> str:
    kinds = sorted({e["event"] for e in events if start - 3.0 <= e["t"] <= end and e["event"] in EXPLAINED})
    return "+".join(kinds) or "nothing logged"


def report(run: Path) -> None:
    events = list(read_events(run / "events.jsonl"))
    b = budget(run, events)
    summary = json.loads((run / "summary.json").read_text()) if (run / "summary.json").exists() else {}
    print(f"{run}: {b.flight_s:.0f} s of flight, {b.reached} waypoints reached, coverage cruise {b.cruise_mps:.2f} m/s")
    edges = ("0",) + tuple(f"{v:g}" for v in BANDS)
    for i in range(len(BANDS) + 1):
        label = f"{edges[i]}-{BANDS[i]:g}" if i < len(BANDS) else f">{BANDS[-1]:g}"
        print(f"  {label:>9s} m/s {b.bands[i]:8.0f} s {100 * b.bands[i] / max(b.flight_s, 1e-9):5.1f} %")
    by_kind: Counter = Counter()
    for start, end in b.rests:
        by_kind[_doing(events, start, end)] += end - start
    rest_s = sum(by_kind.values())
    print(f"  at rest in flight: {rest_s:.0f} s in {len(b.rests)} pauses"
          + "".join(f"; {k} {v:.0f} s" for k, v in by_kind.most_common()))
    lost = b.lost_s()
    print(f"  lost against cruising: {lost:.0f} s ({rest_s:.0f} at rest, {(lost - rest_s) / max(b.reached, 1):.2f} s "
          f"a waypoint braking and speeding up); cost ratio they explain {b.flight_s / max(b.flight_s - lost, 1e-9):.2f}, "
          f"learned from the battery {_metres_only_ratio(summary):.2f}")
    if summary.get("energy_used_turns"):
        print(f"  the model priced {summary['turns']} turns at {summary['energy_used_turns']:.0f} units: the agent's "
              f"ratio over metres and turns was {summary['cost_ratio']:.2f}")


def _metres_only_ratio(summary: dict) -> float:
    """The learned cost ratio over the metres alone (the agent's own figure is over the metres and
    the turns its model priced): comparable with the seconds lost, which count every stop."""
    ratio, model = summary.get("cost_ratio", float("nan")), summary.get("energy_used_model", 0.0)
    turns = summary.get("energy_used_turns", 0.0)
    return ratio * model / (model - turns) if model > turns else ratio


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path, help="run directories (events.jsonl, mission.tlog, summary.json)")
    for run in ap.parse_args().runs:
        report(run)


if __name__ == "__main__":
    main()
