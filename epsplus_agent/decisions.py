"""The agent's decisions as a person reads them: one line and a severity per event worth seeing.

Worded once, here, for both places an operator looks: the ground station (STATUSTEXT, at most 50
characters, :mod:`gcs_report`) and the live web page (the line and the full reason). Severities are
chosen as ArduPilot chooses its own: INFO for the normal course of a mission ("Mission: 3 WP",
"Reached command #3", "Flight plan received"), NOTICE for a normal but significant turn (here: going
home because the energy says so), WARNING for something degraded that the vehicle copes with (a
suspect gauge, a lost link, a stall), CRITICAL for what ends the job, as ArduPilot's failsafes and
"PreArm:" texts are ("Lost manual control"). Steps, uploads, holds and the re-plans along a leg
(about one every 12 s on the paper's scenario) are the routine of every leg: they are not decisions
a person needs told one by one (the page shows their counts); a new leg is.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

INFO, NOTICE, WARNING, CRITICAL = (mavlink.MAV_SEVERITY_INFO, mavlink.MAV_SEVERITY_NOTICE,
                                   mavlink.MAV_SEVERITY_WARNING, mavlink.MAV_SEVERITY_CRITICAL)
SEVERITY_NAMES = {INFO: "info", NOTICE: "notice", WARNING: "warning", CRITICAL: "critical"}
STATUSTEXT_LEN = 50  # MAVLink's STATUSTEXT.text; ArduPilot sends no longer texts either


@dataclass(frozen=True)
class Decision:
    kind: str       # the event's name
    severity: int   # MAV_SEVERITY_*
    text: str       # one line; its first 50 characters go to the ground station
    why: str = ""   # the reason in full, for the page


def _pct(value) -> str:
    return "?" if value is None else f"{value:.0f}%"


def _cells(steps) -> str:
    n = len(steps or [])
    return f"{n} cell" if n == 1 else f"{n} cells"


_SHORT = {"coverage": "cover", "advance": "advance", "retreat": "home"}


def _plan(e: dict) -> str:
    """E.g. "Leg planned: 27 cells advance+cover+home, E 47" (segments in the planner's order)."""
    order = [s for s in ("advance", "coverage", "retreat") if s in (e.get("segments") or [])]
    return (f"Leg planned: {_cells(e.get('steps'))} {'+'.join(_SHORT[s] for s in order)}, "
            f"E {e.get('energy_left', 0):.0f}")


_WORDING: dict[str, tuple[int, Callable[[dict], str]]] = {
    "ready": (INFO, lambda e: f"Agent ready at dock, batt {_pct(e.get('battery'))}"),
    "plan": (INFO, _plan),
    "retreat": (NOTICE, lambda e: (f"Retreat in {e.get('steps_ahead', 0)} steps: E "
                                   f"{e.get('energy_left', 0):.0f} then, batt {_pct(e.get('battery_pct'))}")
                if e.get("reason") != "covered" else
                f"Home in {e.get('steps_ahead', 0)} steps: all known cells covered"),
    "coming_home": (NOTICE, lambda e: "Coming home on the fail-safe tail"),
    "docked": (INFO, lambda e: f"Docked: trip {e.get('trip')}, batt {_pct(e.get('battery_pct'))}"),
    "charge": (INFO, lambda e: "Charging: battery reset" if e.get("how") == "battery_reset"
               else "Charging: waiting for the charger"),
    "charge_wait": (WARNING, lambda e: f"Gauge reads {_pct(e.get('battery_pct'))}, not trusted yet"),
    "recharged": (INFO, lambda e: f"Charged {_pct(e.get('battery_pct'))}: advance, trip {e.get('trip')}"),
    "sensor_fault": (WARNING, lambda e: f"Sensor fault: {e.get('detail') or e.get('sensor')}"),
    "missed": (WARNING, lambda e: f"Cell {_cell(e.get('cell'))} missed by the track: redo"),
    "stalled": (WARNING, lambda e: "Stalled: re-planning from here"),
    "overrun": (WARNING, lambda e: "Overran the join point: stopped"),
    "link_lost": (WARNING, lambda e: f"Link lost {e.get('since_s', 0):.0f}s: vehicle flies on"),
    "link_back": (INFO, lambda e: "Link back"),
    "transfer_lost": (WARNING, lambda e: "Upload cut by the link: re-syncing"),
    "finished": (INFO, lambda e: f"Coverage finished: {e.get('trips')} trips, on dock"),
    "aborted": (CRITICAL, lambda e: f"Aborted: {e.get('why', '')}"),
}


def _cell(cell) -> str:
    return "?" if not cell else f"{cell[0]},{cell[1]}"


def describe(event: dict) -> Decision | None:
    """The decision in ``event`` (an EventLog record), or None for the routine ones."""
    wording = _WORDING.get(event.get("event", ""))
    if wording is None or (event.get("event") == "plan" and event.get("reason") == "replan"):
        return None
    severity, line = wording
    return Decision(event["event"], severity, line(event), str(event.get("why") or event.get("reason") or ""))


def statustext(decision: Decision) -> bytes:
    """The STATUSTEXT payload: ASCII (ground stations differ on anything else), at most 50 bytes."""
    return decision.text.encode("ascii", "replace")[:STATUSTEXT_LEN]
