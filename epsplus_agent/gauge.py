"""Battery readings -> the energy the planner may spend: the agent's energy account.

The estimator (:mod:`battery`) judges each reading and keeps model and battery side by side;
this part feeds it, keeps what a run reports (lowest reading, energy measured from the drops),
and tells the planner what it may plan with, holding back what no step pays for (waiting for
uploads, holds). It also says when the battery on the dock is full by a gauge that is believed.
"""
from __future__ import annotations

from collections import deque

from .battery import EnergyEstimator
from .events import EventLog
from .options import RunStats
from .planner.epsplus import EpsilonStarPlus
from .telemetry import BatteryReading


class Gauge:
    def __init__(self, estimator: EnergyEstimator, stats: RunStats, events: EventLog) -> None:
        self.energy = estimator
        self.stats = stats
        self.events = events
        self.recent: deque[float] = deque(maxlen=3)  # the last readings (full means three in a row)
        self._last_pct: float | None = None
        self.release = 0.05 * estimator.model.capacity  # a rise smaller than this is noise (see _steady)
        self._trip = -1                              # the planner's trip the count below is for
        self._trip_start: tuple[float, float] = (0.0, 0.0)  # its energy, and the model's units used, at its start

    def on_reading(self, reading: BatteryReading) -> None:
        """One new battery reading, at the odometer of now."""
        pct = reading.remaining_pct
        if pct is not None:
            self.recent.append(pct)
            last = self.stats.min_battery_pct
            self.stats.min_battery_pct = pct if last is None else min(last, pct)
            if self._last_pct is not None and pct < self._last_pct:
                self.stats.energy_measured_used += self.energy.units(self._last_pct) - self.energy.units(pct)
            self._last_pct = pct
        flag = self.energy.observe(reading, self.stats.coverage_m, self.stats.travel_m, self.stats.turn_energy)
        if flag:
            self.events.emit("sensor_fault", sensor="battery", detail=flag)

    def plan_with(self, planner: EpsilonStarPlus, typical_upload_s: float, typical_hold_s: float) -> None:
        """The planner's energy: the estimator's, with a margin for the time spent talking.

        Before each waypoint the planner checks it can still get home; the retreat it calls then
        usually begins with a hold, which no step pays for: the vehicle flies on to its hold
        point, brakes, waits for the upload and sets off again, draining all the while. So the
        margin is the drain of a typical hold (vehicle seconds from the decision to the next
        mission flying), and at least that of two typical uploads. On a SITL-like vehicle (slow
        to brake, stopping at every waypoint) a hold took 9-10 s and 5 % of a small battery:
        with only the uploads held back, the retreat after it reached the dock with 2 %. The
        hold is paid at the model's own drain per second: a noisy gauge's learned rate is noisy
        too, and held back on every decision it made a 3-trip mission take 7.
        """
        planner.set_energy_left(self._steady(planner.energy_left, self.energy.energy_left(self._model_left(planner))))
        planner.margin = max(self.energy.drain_rate() * 2 * typical_upload_s, self.energy.drain_per_s * typical_hold_s)

    def _steady(self, carried: float, measured: float) -> float:
        """The planner's new energy: the measured figure when it is lower than what the planner
        carries (the last figure less the model's cost since), or higher by more than
        ``release``; else the carried one.

        A figure that follows every reading goes up and down by a percent's worth each time the
        gauge ticks, the retreat at the end of the planned leg moves with it, and the plan turns
        away from the uploaded mission: 31 holds on the paper run, not 12. Only a rise as big as
        a misjudged ratio (tens of units) is let through.
        """
        if measured < carried or measured > carried + self.release:
            return measured
        return carried

    def _model_left(self, planner: EpsilonStarPlus) -> float:
        """The trip's energy by the model alone: what it had at the trip's start less the
        model's cost of the steps flown since, not the figure the battery last set less them.

        Passing the planner's own energy back in made every estimate a ratchet: a moment when
        the battery looked low (a cost ratio still high from the dive) stayed for the rest of
        the trip, however the ratio settled, and the vehicles docked at a quarter to a third
        of the battery, not at the reserve.
        """
        if planner.trips != self._trip:  # recharged (or a new planner): the model starts again
            self._trip, self._trip_start = planner.trips, (planner.energy_left, self.stats.energy_model_used)
        energy, used = self._trip_start
        return energy - (self.stats.energy_model_used - used)

    def reset(self) -> None:
        """The gauge was set to full on purpose (MAV_CMD_BATTERY_RESET): believe it again, and
        count from the readings after it."""
        self.recent.clear()
        self.energy.reset_trust(self.stats.coverage_m, self.stats.travel_m)

    def full(self, full_pct: float) -> bool:
        """Three readings in a row at ``full_pct`` or more: one noisy reading is not a full battery."""
        return len(self.recent) == self.recent.maxlen and min(self.recent) >= full_pct

    def believed(self, pct: float, docked_pct: float | None, full_pct: float) -> bool:
        """Is a full reading believed? Not from a gauge that is flagged, or that still shows what
        it showed on arrival: a stuck one would send the vehicle out on whatever charge it has."""
        return self.energy.trusted and (pct != docked_pct or (docked_pct or 0) >= full_pct and not self.energy.flags)
