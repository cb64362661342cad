"""Energy left: the planner's model and the vehicle's battery, trusted whichever is worse.

The planner counts energy in model units (E0 = a full battery; so much per metre covered or
travelled). The vehicle reports a percentage (and on ArduPilot the energy consumed). This
module turns readings into model units, learns what a metre and a second really cost, and
hands the planner a figure it can plan with:

    battery  = last good reading - drain since              (battery units)
    planner energy = min(model estimate, reserve + (battery - reserve) / learned cost ratio)

Dividing by the cost ratio matters: if a metre costs 20 % more than the model says, the
energy above the reserve buys 20 % fewer model metres, and the retreat test must know that;
the reserve itself is what must be left on arrival, in battery units. A reading
that would let the vehicle go *further* than the model allows is never used; a reading that
freezes or jumps is flagged and the model carries on alone.

"The model" is not only the planner's cost per metre: a vehicle also drains while it holds,
turns and waits for uploads, which the planner never counts (on the emulator that is about a
third more than the metres). So a reading is taken as true when it first shows its value, and
everything since is paid from it: per metre at the learned cost, or per second at the learned
drain rate, whichever is more. A healthy gauge changes every percent, so this costs it nothing;
a frozen one is run down from the moment it froze, not from when the freeze was noticed.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .planner.energy import EnergyModel
from .telemetry import BatteryReading


@dataclass(frozen=True)
class CostFit:
    """Cost per metre learned from the battery, next to the model's figures."""

    coverage_per_m: float
    travel_per_m: float
    samples: int


@dataclass(frozen=True)
class _Mark:
    """A reading and the odometer (metres covered, in transit, the model's cost of the turns) and
    vehicle time it came at."""

    pct: float
    coverage_m: float
    travel_m: float
    t: float
    turn_energy: float = 0.0

    def cost_since(self, before: "_Mark", model: EnergyModel) -> float:
        """What the model says the flight from ``before`` to this mark cost."""
        return (model.cost(self.coverage_m - before.coverage_m, "coverage")
                + model.cost(self.travel_m - before.travel_m, "advance") + self.turn_energy - before.turn_energy)


@dataclass(frozen=True)
class _Span:
    """Flight between two readings: battery units used, model units the metres cost, seconds."""

    used: float = 0.0
    spent: float = 0.0
    seconds: float = 0.0

    def __add__(self, other: "_Span") -> "_Span":
        return _Span(self.used + other.used, self.spent + other.spent, self.seconds + other.seconds)


def drain_per_second(model: EnergyModel, coverage_speed: float, transit_speed: float) -> float:
    """What the model itself says a second of flight costs, at the slower of its two rates.

    The planner's costs per metre at the speeds the vehicle flies them: a prior for the drain
    rate before the battery has taught one, and a floor under it after (a held vehicle drains
    too; on a hotel-load-dominated vehicle nearly as fast as a flying one).
    """
    return min(model.coverage_per_m * coverage_speed, model.travel_per_m * transit_speed)


@dataclass
class EnergyEstimator:
    model: EnergyModel
    full_pct: float = 100.0
    freeze_after_m: float = 15.0   # metres moved with no change in a reading -> frozen
    max_jump_pct: float = 10.0     # a change bigger than this between readings is a glitch
    min_sample_m: float = 0.5      # a battery drop over less motion than this teaches no cost per metre
    min_fit_m: float = 20.0        # metres of samples before the learned cost is used
    drain_per_s: float = 0.0       # model units per second the vehicle drains at least (a prior)
    min_rate_s: float = 30.0       # seconds of flight before the learned drain rate is used
    min_ratio_share: float = 0.1   # share of E0 the model must have spent this trip before the cost ratio counts
    trip_drop_pct: float = 5.0     # a trip ends at a full reading only after the battery fell further than this
    reading_step_pct: float = 0.0  # a truncating gauge's step: a new low X means the charge just left X + step
    _last: BatteryReading | None = None
    _last_odo: tuple[float, float] = (0.0, 0.0)
    _unchanged_since: tuple[float, float] = (0.0, 0.0)
    _samples: list[tuple[float, float, float]] = field(default_factory=list)
    _prev: _Mark | None = None     # the last reading taken, with its odometer and time
    _onset: _Mark | None = None    # the last good reading, when it first showed its value
    _full: _Mark | None = None     # the last full reading: a trip's cost is counted from there
    _span: _Span = _Span()         # this trip, from full to the last drop of the reading in flight
    _banked: _Span = _Span()       # the trips before it
    _low: float = 100.0            # the trip's lowest reading so far
    flags: list[str] = field(default_factory=list)
    trusted: bool = True

    def reset_trust(self, coverage_m: float, travel_m: float) -> None:
        """The gauge was set to full on purpose (MAV_CMD_BATTERY_RESET): believe it again, and
        count metres without a change from here, not from before the reset."""
        self.trusted = True
        self._unchanged_since = (coverage_m, travel_m)

    def units(self, pct: float) -> float:
        """A battery percentage in model units (a full battery is E0)."""
        return self.model.capacity * min(pct, self.full_pct) / self.full_pct

    def observe(self, reading: BatteryReading, coverage_m: float, travel_m: float,
                turn_energy: float = 0.0) -> str | None:
        """Take a battery reading with the odometer (metres covered, metres in transit, the model
        units of the turns flown) at that time.

        Returns a flag message when the reading is judged untrustworthy, else None.
        """
        if reading.remaining_pct is None:
            return None
        prev = self._last
        flag = None
        if prev is not None and prev.remaining_pct is not None:
            flag = self._check(prev.remaining_pct, reading.remaining_pct, coverage_m, travel_m)
        mark = _Mark(reading.remaining_pct, coverage_m, travel_m, reading.t, turn_energy)
        if flag:
            self.flags.append(flag)
            self.trusted = False
            if "jump" in flag:  # keep the last good reading, at this odometer and time
                self._prev = _Mark(prev.remaining_pct, coverage_m, travel_m, reading.t, turn_energy)
                return flag
        elif prev is not None and reading.remaining_pct != prev.remaining_pct:
            self.trusted = True
        if self._onset is None or reading.remaining_pct != self._onset.pct:
            self._learn_span(mark)
            self._onset = mark
        if reading.remaining_pct >= self.full_pct:
            self._new_trip(mark)
        self._learn(reading, coverage_m, travel_m)
        self._last = reading
        self._prev = mark
        return flag

    def _check(self, before: float, now: float, coverage_m: float, travel_m: float) -> str | None:
        # Only a jump *up* is suspect: a drop, however sudden, is the pessimistic side and is
        # believed (after a link outage the battery really is much lower than last heard).
        if now - before > self.max_jump_pct and not self._charging_plausible(coverage_m, travel_m):
            return f"battery reading jumped {before:.0f}% -> {now:.0f}%: ignored, using the energy model"
        if now != before:
            self._unchanged_since = (coverage_m, travel_m)
            return None
        moved = coverage_m + travel_m - sum(self._unchanged_since)
        if moved > self.freeze_after_m and self.trusted:
            return f"battery reading frozen at {now:.0f}% over {moved:.0f} m: using the energy model"
        return None

    def _charging_plausible(self, coverage_m: float, travel_m: float) -> bool:
        """A rise is charging if the vehicle has not moved since the last reading (on the dock)."""
        prev = self._prev
        if prev is None:
            return True
        return abs(coverage_m + travel_m - prev.coverage_m - prev.travel_m) < 0.5

    def _learn(self, reading: BatteryReading, coverage_m: float, travel_m: float) -> None:
        """Cost per metre: a sample per change of reading over real motion.

        Rises in flight are samples too (negative ones): a noisy gauge goes up as often as down,
        and learning only from the drops would teach that a metre costs several times what it
        does. Only a rise at rest is charging, which teaches nothing per metre.
        """
        prev = self._last
        if prev is None or prev.remaining_pct is None or not self.trusted:
            self._last_odo = (coverage_m, travel_m)
            return
        used = self.units(prev.remaining_pct) - self.units(reading.remaining_pct)
        if used == 0:
            return
        dc, dt = coverage_m - self._last_odo[0], travel_m - self._last_odo[1]
        # A change while (nearly) standing still is hotel load or charging, not a cost per metre:
        # waiting on the dock would otherwise teach that a metre costs the earth.
        if dc + dt >= self.min_sample_m:
            self._samples.append((dc, dt, used))
        self._last_odo = (coverage_m, travel_m)

    def _learn_span(self, mark: _Mark) -> None:
        """The trip so far, up to a new lowest reading: what a metre and a second cost.

        Counted from the last full reading, not from one change of reading to the next: between
        two readings the vehicle flies a metre or two and holds a few seconds, and a noisy
        reading is worth as much. Rate by rate, the drops at rest counted and the rises at rest
        did not (they look like charging), and a gauge read with 1 % noise taught a drain three
        times the real one. Only a new low counts: a rise is noise or the charger, and a noisy
        drop on the charger once made a whole trip's cost look like 19 units. A gauge stuck at
        one value teaches nothing (it would teach that holding costs nothing).

        A new low is taken as the moment the charge fell below it plus ``reading_step_pct``:
        ArduPilot's gauge truncates, so a reading that first shows 81 % has just left 82 %.
        Counted as 81, every span was a percent dearer than it was: 3 units over the 30 to 60
        a trip has spent when its ratio starts to count (1.16 where the flight's was about 1.05
        on paper scenario 2's first trip, kept by the leg lock-in: it docked at 21 %).
        """
        full = self._full
        if full is None or not self.trusted or mark.pct >= self._low:
            return
        self._low = mark.pct
        spent = mark.cost_since(full, self.model)
        used = self.units(full.pct) - self.units(mark.pct + self.reading_step_pct)  # full.pct is full: >= 0
        self._span = _Span(used, spent, max(mark.t - full.t, 0.0))

    def _new_trip(self, mark: _Mark) -> None:
        """A full reading: after a flight that drew the battery down, it starts a new trip, and
        the last is banked.

        Back at full after a drop no bigger than ``trip_drop_pct`` is the gauge's noise, not a
        charge: the trip goes on from its first full reading. On den312d a gauge hovering at
        98-99 % (full is 99) while the vehicle left the dock banked six "trips" of a percent each
        over a third of a metre: a cost ratio of 1.69 where the flight's was about 1.1, which
        took a hundred units off the planner at once, and the first trip docked at 42 %. (A trip
        home from less than that, charged, runs on into the next: its metres are set against the
        next one's drop, which errs cheap, and the ratio is never taken below 1.)
        """
        full = self._full
        if full is not None and abs(mark.coverage_m + mark.travel_m - full.coverage_m - full.travel_m) >= 0.5:
            if self._low > self.full_pct - self.trip_drop_pct:
                return
            self._banked = self._banked + self._span
            self._span = _Span()
        self._full, self._low = mark, mark.pct

    def fit(self) -> CostFit | None:
        """Least-squares cost per metre (coverage, travel) over the drain intervals seen."""
        if len(self._samples) < 3 or sum(c + t for c, t, _ in self._samples) < self.min_fit_m:
            return None
        a = np.array([(c, t) for c, t, _ in self._samples])
        b = np.array([u for _, _, u in self._samples])
        if np.linalg.matrix_rank(a) < 2:
            rate = float(b.sum() / max(a.sum(), 1e-9))
            cov, trav = (rate, rate * self.model.travel_per_m / self.model.coverage_per_m)
        else:
            (cov, trav), *_ = np.linalg.lstsq(a, b, rcond=None)
        return CostFit(float(cov), float(trav), len(self._samples))

    def cost_ratio(self) -> float:
        """How much dearer a metre is than the model says (never below 1, at most 3).

        What the battery gave over what the model says the metres flown cost, over every trip
        so far (each from its full reading), not fitted reading by reading: a least-squares fit
        of the first twenty metres (a coverage and a travel cost, from samples nearly all of one
        kind) once made a metre look three times dearer, and the paper run's first two trips came
        home with 70 % of the battery left. A trip alone is no better at its start: the dive and
        the first upload made the first tenth of every trip look 1.4 times dearer on the
        emulator, where whole trips cost 0.9 times the model. The fit is kept for the summary.
        """
        total = self._banked + self._span
        if total.spent < self.min_ratio_share * self.model.capacity:
            return 1.0
        return float(min(max(1.0, total.used / total.spent), 3.0))

    def drain_rate(self) -> float:
        """Model units per second the vehicle drains in flight: learned, never below the prior."""
        total = self._banked + self._span
        learned = total.used / total.seconds if total.seconds >= self.min_rate_s else 0.0
        return max(self.drain_per_s, learned)

    def energy_left(self, model_left: float) -> float:
        """The figure the planner should plan with (model units): what the battery says, in
        model units, unless the model alone (``model_left``, this trip's own count) says less."""
        onset, now = self._onset, self._prev
        if onset is None or now is None:
            return model_left
        ratio = self.cost_ratio()
        per_metre = now.cost_since(onset, self.model) * ratio
        per_second = self.drain_rate() * max(now.t - onset.t, 0.0)
        if onset.pct >= self.full_pct and per_metre == 0:
            per_second = 0.0  # resting on the charger: the gauge is right to stay at full
        left = max(self.units(onset.pct) - max(per_metre, per_second), 0.0)
        return min(model_left, self._in_model_units(left, ratio))

    def _in_model_units(self, left: float, ratio: float) -> float:
        """Battery units left -> the model units they buy, the reserve kept in battery units.

        The planner goes home when what it has, less the way home, would touch the reserve;
        only what lies above the reserve buys metres at the learned cost. Dividing the reserve by
        the ratio too made the vehicle come home with the reserve times the ratio (a third more
        on the emulator), and a trip's ratio, still high from the dive and the first upload,
        took 85 units off the planner at once two hundred seconds into every trip.
        """
        reserve = self.model.reserve
        return left if left <= reserve else reserve + (left - reserve) / ratio

    def full(self) -> bool:
        """Is the battery charged (as far as the reading can tell)?"""
        last = self._last
        return last is not None and last.remaining_pct is not None and last.remaining_pct >= self.full_pct
