"""The agent's progress in the ground station, the way companion programs report to one.

* **STATUSTEXT** for each decision a person should see (:mod:`decisions`: leg planned, retreat and
  why, docked, charging, charged and advancing, a sensor fault, finished, aborted and why), with
  ArduPilot's severities. QGroundControl, Cockpit and MAVProxy show them in their message panes.
* **NAMED_VALUE_FLOAT** once a second (:data:`NAMES`), which every ground station can graph
  (MAVProxy: ``graph NAMED_VALUE_FLOAT[COV_PCT].value``).

Both go out on the agent's own link, so from its own system and component (240/191, an onboard
computer): a ground station tells them from the autopilot's (1/1). The autopilot forwards them to
its other links, as ArduPilot routes (and the emulator, :mod:`sim.routing`); a ground station that
sends heartbeats on another port gets them.

Rate limits, so that a fast-forwarded simulation or a stream of re-plans cannot flood a radio link:
INFO texts share a bucket of ``burst`` texts refilled at ``per_s`` a second (the rest are counted,
not sent: the page and ``events.jsonl`` keep them all); NOTICE and worse always go, but one text is
not repeated within ``repeat_s``. Read-only: it sends nothing the vehicle acts on.
"""
from __future__ import annotations

import asyncio
import contextlib
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from . import clock as loop_clock
from .decisions import INFO, Decision, describe, statustext
from .link.errors import LinkError
from .status import figures

NAMES = ("COV_PCT", "TRIP", "ENERGY", "CELLS_LEFT", "BATT_PCT")  # NAMED_VALUE_FLOAT names, <= 10 characters


@dataclass
class RateLimit:
    """A token bucket for INFO texts, and a repeat filter for the rest."""

    burst: float = 5.0
    per_s: float = 1.0
    repeat_s: float = 2.0
    tokens: float = field(init=False)
    last: float | None = field(default=None, init=False)
    recent: dict = field(default_factory=dict, init=False)  # text -> when it was last sent

    def __post_init__(self) -> None:
        self.tokens = self.burst

    def allow(self, decision: Decision, now: float) -> bool:
        if self.last is not None:
            self.tokens = min(self.burst, self.tokens + (now - self.last) * self.per_s)
        self.last = now
        if now - self.recent.get(decision.text, -1e9) < self.repeat_s:
            return False
        if decision.severity >= INFO:  # (MAV_SEVERITY: larger is milder)
            if self.tokens < 1.0:
                return False
            self.tokens -= 1.0
        self.recent[decision.text] = now
        return True


def values(fig: dict) -> dict[str, float]:
    """The NAMED_VALUE_FLOATs from :func:`status.figures` (NaN where a figure is not known yet)."""
    battery = fig["battery_pct"]
    return {"COV_PCT": fig["coverage_pct"], "TRIP": float(fig["trip"]), "ENERGY": fig["energy_left"],
            "CELLS_LEFT": float(fig["cells"]["left"]), "BATT_PCT": float("nan") if battery is None else battery}


class GcsReporter:
    """Listens to the agent's events and sends its texts; sends its values every ``period_s``.

    Times are the agent's own clock (the event loop's: simulated in a lock-step simulation, so
    the rate limit and the 1 Hz are the vehicle's seconds there too).
    """

    def __init__(self, agent, area: np.ndarray | None = None, period_s: float = 1.0,
                 limit: RateLimit | None = None, clock: Callable[[], float] = loop_clock.now) -> None:
        self.agent = agent
        self.area = area
        self.period_s = period_s
        self.limit = limit or RateLimit()
        self.clock = clock
        self.t0 = clock()
        self.sent_texts = 0
        self.suppressed = 0
        self.sent_values = 0
        self.send_failures = 0
        self._task: asyncio.Task | None = None

    def start(self) -> None:
        self.agent.events.listeners.append(self.on_event)
        self._task = asyncio.get_running_loop().create_task(self._value_loop())

    async def close(self) -> None:
        """Stop, after one last set of values (the finished run's figures)."""
        if self.on_event in self.agent.events.listeners:
            self.agent.events.listeners.remove(self.on_event)
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        self.send_values()

    def on_event(self, event: dict) -> None:
        decision = describe(event)
        if decision is None:
            return
        if not self.limit.allow(decision, self.clock()):
            self.suppressed += 1
            return
        link = self.agent.link
        if self._send(link.mav.statustext_encode(decision.severity, statustext(decision))):
            self.sent_texts += 1

    def send_values(self) -> None:
        link = self.agent.link
        ms = int((self.clock() - self.t0) * 1000) & 0xFFFFFFFF
        for name, value in values(figures(self.agent, self.area)).items():
            if self._send(link.mav.named_value_float_encode(ms, name.encode(), float(value))):
                self.sent_values += 1

    async def _value_loop(self) -> None:
        while True:
            await asyncio.sleep(self.period_s)
            self.send_values()

    def _send(self, msg) -> bool:
        """One message on the agent's link; a link that is down loses it (the next second resends)."""
        try:
            self.agent.link.send(msg)
        except (LinkError, OSError):
            self.send_failures += 1
            return False
        return True


def attach(agent, area: np.ndarray | None = None, period_s: float = 1.0):
    """For ``fly(..., attach=[...])``: start reporting on ``agent``; returns the async ``close``."""
    reporter = GcsReporter(agent, area, period_s)
    reporter.start()
    return reporter.close
