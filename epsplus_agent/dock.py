"""At the dock: charge, and wait for a full battery by a gauge that is believed.

With a charger (``[agent] charge = "wait"``) the agent only waits; without one (ArduSub SITL, a
battery swapped by hand: ``"battery_reset"``) it tells the autopilot's battery monitor that the
battery is full with MAV_CMD_BATTERY_RESET. Either way the trip starts only when three readings
in a row are full and the gauge is believed: a stuck one (flagged, or still showing what it
showed on arrival) would send the vehicle out on whatever charge it has.
"""
from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .events import EventLog
from .gauge import Gauge
from .link.connection import MavConnection
from .link.dialect import enum_name
from .options import AgentError, AgentOptions
from .perception import Perception


class Dock:
    def __init__(self, link: MavConnection, opts: AgentOptions, senses: Perception, gauge: Gauge,
                 events: EventLog) -> None:
        self.link, self.opts, self.senses, self.gauge, self.events = link, opts, senses, gauge, events

    async def charge(self, trip: int) -> None:
        """Returns once the battery is full (AgentError after ``charge_timeout_s`` of vehicle time)."""
        docked_pct = self.senses.battery_pct()
        self.events.emit("docked", battery_pct=docked_pct, trip=trip)
        start = self.senses.vehicle_time()
        doubted = False

        def charged() -> bool:
            nonlocal doubted
            if self.senses.vehicle_time() - start > self.opts.charge_timeout_s:
                raise AgentError(f"the battery did not charge at the dock in {self.opts.charge_timeout_s:.0f} s"
                                 f" (gauge {'not trusted' if doubted else 'below full'})")
            pct = self.senses.battery_pct()
            if pct is None or not self.gauge.full(self.opts.full_pct):
                return False
            believed = reset or self.gauge.believed(pct, docked_pct, self.opts.full_pct)
            if not believed and not doubted:
                doubted = True
                self.events.emit("charge_wait", battery_pct=pct,
                                 why="the gauge reads full but is not trusted (flagged, or unmoved since "
                                     "docking): waiting for it to move")
            return believed

        reset = await self._start(docked_pct)
        await self.senses.wait_for(charged, 1e9, "battery full")

    async def _start(self, docked_pct: float | None) -> bool:
        """Start the dock's charge: a charger does it by itself; without one, reset the gauge.

        True if the gauge was reset: then the autopilot's own counter says full because we told
        it so, and its next readings are believed whatever it showed before (a gauge that
        barely moved in a short trip would otherwise look stuck, and never be believed again).
        """
        if self.opts.charge == "wait":
            self.events.emit("charge", how="wait", battery_pct=docked_pct, why="waiting for the dock's charger")
            return False
        await self.senses.wait_for(lambda: not self.senses.moving(), 30.0, "the vehicle did not settle on the dock")
        result = await self.link.command_long(mavlink.MAV_CMD_BATTERY_RESET, 1, 100)
        self.events.emit("charge", how="battery_reset", battery_pct=docked_pct,
                         result=enum_name("MAV_RESULT", result),
                         why="no charger: MAV_CMD_BATTERY_RESET tells the autopilot the battery is full")
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise AgentError(f"vehicle refused MAV_CMD_BATTERY_RESET: {enum_name('MAV_RESULT', result)}")
        self.gauge.reset()
        return True
