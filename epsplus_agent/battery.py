"""Energy left: the planner's model and the vehicle's battery, trusted whichever is worse.

The planner counts energy in model units (E0 = a full battery; so much per metre covered or
travelled). The vehicle reports a percentage (and on ArduPilot the energy consumed). This
module turns readings into model units, learns what a metre really costs, and hands the
planner a figure it can plan with:

    planner energy = min(model estimate, measured units / learned cost ratio)

Dividing by the cost ratio matters: if a metre costs 20 % more than the model says, the
energy left buys 20 % fewer model metres, and the retreat test must know that. A reading
that would let the vehicle go *further* than the model allows is never used; a reading that
freezes or jumps is flagged and the model carries on alone.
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


@dataclass
class EnergyEstimator:
    model: EnergyModel
    full_pct: float = 100.0
    freeze_after_m: float = 15.0   # metres moved with no change in a reading -> frozen
    max_jump_pct: float = 10.0     # a change bigger than this between readings is a glitch
    min_sample_m: float = 0.5      # a battery drop over less motion than this teaches no cost per metre
    min_fit_m: float = 20.0        # metres of samples before the learned cost is used
    _last: BatteryReading | None = None
    _last_odo: tuple[float, float] = (0.0, 0.0)
    _unchanged_since: tuple[float, float] = (0.0, 0.0)
    _samples: list[tuple[float, float, float]] = field(default_factory=list)
    flags: list[str] = field(default_factory=list)
    trusted: bool = True

    def units(self, pct: float) -> float:
        """A battery percentage in model units (a full battery is E0)."""
        return self.model.capacity * min(pct, self.full_pct) / self.full_pct

    def observe(self, reading: BatteryReading, coverage_m: float, travel_m: float) -> str | None:
        """Take a battery reading with the odometer (metres covered, metres in transit) at that time.

        Returns a flag message when the reading is judged untrustworthy, else None.
        """
        if reading.remaining_pct is None:
            return None
        prev = self._last
        flag = None
        if prev is not None and prev.remaining_pct is not None:
            flag = self._check(prev.remaining_pct, reading.remaining_pct, coverage_m, travel_m)
        if flag:
            self.flags.append(flag)
            self.trusted = False
            if "jump" in flag:
                return flag  # keep the last good reading
        elif prev is not None and reading.remaining_pct != prev.remaining_pct:
            self.trusted = True
        self._learn(reading, coverage_m, travel_m)
        self._last = reading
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
        return abs(coverage_m + travel_m - sum(self._last_odo)) < 0.5

    def _learn(self, reading: BatteryReading, coverage_m: float, travel_m: float) -> None:
        prev = self._last
        if prev is None or prev.remaining_pct is None or not self.trusted:
            self._last_odo = (coverage_m, travel_m)
            return
        used = self.units(prev.remaining_pct) - self.units(reading.remaining_pct)
        dc, dt = coverage_m - self._last_odo[0], travel_m - self._last_odo[1]
        if used < 0:  # charging teaches nothing per metre
            self._last_odo = (coverage_m, travel_m)
        elif used > 0:
            # A drop while (nearly) standing still is hotel load, not a cost per metre: waiting
            # on the dock would otherwise teach that a metre costs the earth.
            if dc + dt >= self.min_sample_m:
                self._samples.append((dc, dt, used))
            self._last_odo = (coverage_m, travel_m)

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
        """How much dearer a metre is than the model says (never below 1)."""
        fit = self.fit()
        if fit is None:
            return 1.0
        ratios = [fit.coverage_per_m / self.model.coverage_per_m, fit.travel_per_m / self.model.travel_per_m]
        return float(min(max(1.0, *ratios), 3.0))

    def energy_left(self, model_left: float) -> float:
        """The figure the planner should plan with (model units)."""
        if not self.trusted or self._last is None or self._last.remaining_pct is None:
            return model_left
        return min(model_left, self.units(self._last.remaining_pct) / self.cost_ratio())

    def full(self) -> bool:
        """Is the battery charged (as far as the reading can tell)?"""
        last = self._last
        return last is not None and last.remaining_pct is not None and last.remaining_pct >= self.full_pct
