"""Energy left: model and battery together, the more pessimistic wins; faults fall back to the model."""
import numpy as np

from epsplus_agent.battery import EnergyEstimator
from epsplus_agent.planner.energy import EnergyModel
from epsplus_agent.telemetry import BatteryReading


def reading(pct, t=0.0):
    return BatteryReading(t, pct, None, 15.0, 2.0)


def feed(est, samples):
    flags = []
    for pct, cov, trav in samples:
        flag = est.observe(reading(pct), cov, trav)
        if flag:
            flags.append(flag)
    return flags


def test_measured_lower_than_model_wins_and_never_the_other_way():
    est = EnergyEstimator(EnergyModel(capacity=200.0))
    feed(est, [(100, 0, 0), (90, 20, 0)])
    assert est.energy_left(195.0) < 195.0            # battery says 180: use it
    assert est.energy_left(150.0) == 150.0           # battery would allow more than the model: ignored


def test_cost_per_metre_is_learned_and_scales_the_energy_down():
    est = EnergyEstimator(EnergyModel(capacity=100.0, coverage_per_m=1.0, travel_per_m=0.5))
    samples, cov, trav, pct = [(100, 0.0, 0.0)], 0.0, 0.0, 100
    for k in range(24):  # each % of battery pays for 0.8 m of coverage or 1.6 m of travel: 1.25x dearer
        if k % 2:
            cov += 0.8
        else:
            trav += 1.6
        pct -= 1
        samples.append((pct, cov, trav))
    feed(est, samples)
    fit = est.fit()
    assert abs(fit.coverage_per_m - 1.25) < 0.05 and abs(fit.travel_per_m - 0.625) < 0.05
    assert abs(est.cost_ratio() - 1.25) < 0.05
    assert est.energy_left(1000.0) == est.units(pct) / est.cost_ratio()


def test_frozen_reading_is_flagged_and_the_model_takes_over():
    est = EnergyEstimator(EnergyModel(capacity=100.0))
    flags = feed(est, [(80, 0, 0)] + [(80, float(m), 0) for m in range(0, 30, 2)])
    assert any("frozen" in f for f in flags)
    # the frozen 80 % held only when it first showed: the 28 m covered since are paid from it
    assert est.energy_left(95.0) == 80.0 - 28.0
    assert est.energy_left(40.0) == 40.0


def test_jump_up_in_flight_is_ignored_and_flagged():
    est = EnergyEstimator(EnergyModel(capacity=100.0))
    flags = feed(est, [(40, 0, 0), (39, 1, 0), (95, 2, 0)])
    assert any("jumped" in f for f in flags)
    assert est.energy_left(90.0) == 39.0 - 1.0  # the last good reading, less the metre since


def test_sudden_drop_is_believed():
    """After a link outage the battery really is lower than last heard: never ignore a drop."""
    est = EnergyEstimator(EnergyModel(capacity=100.0))
    feed(est, [(76, 0, 0), (75, 1, 0), (20, 40, 0), (19, 41, 0)])
    assert est.energy_left(70.0) <= 20.0


def test_a_noisy_gauge_does_not_make_metres_look_dearer():
    """Zero-mean noise on the percentage: learning only from the drops taught a 3x cost (8 trips, not 3)."""
    rng = np.random.default_rng(5)
    est = EnergyEstimator(EnergyModel(capacity=100.0, coverage_per_m=1.0, travel_per_m=0.5))
    for k in range(400):  # 0.5 m of coverage a reading, each costing 0.5 %, read with 3 % noise
        cov = 0.5 * k
        est.observe(reading(float(np.clip(round(100 - 0.5 * cov + rng.normal(0, 3)), 0, 100)), t=float(k)), cov, 0.0)
    assert est.cost_ratio() < 1.3


def test_a_frozen_gauge_is_run_down_from_when_it_froze_by_the_clock_too():
    """Holding still drains the battery (hotel load) though no metre is flown: a frozen gauge must not hide it."""
    est = EnergyEstimator(EnergyModel(capacity=100.0), drain_per_s=0.2)
    for k in range(80):  # 0.5 m/s of coverage at the model's 1 unit a metre: 0.5 units a second
        est.observe(reading(100.0 - 0.5 * k, t=float(k)), 0.5 * k, 0.0)
    assert abs(est.drain_rate() - 0.5) < 0.01 and est.cost_ratio() == 1.0
    for k in range(80, 120):  # then the gauge sticks at 60.5 % while the vehicle holds still for 40 s
        est.observe(reading(60.5, t=float(k)), 39.5, 0.0)
    assert abs(est.energy_left(90.0) - (60.5 - 40 * 0.5)) < 0.6
    assert abs(est.drain_rate() - 0.5) < 0.01, "a stuck gauge teaches no rate"


def test_resting_full_on_the_charger_costs_nothing():
    est = EnergyEstimator(EnergyModel(capacity=100.0), full_pct=99.0, drain_per_s=0.5)
    for k in range(600):  # ten minutes on the dock, kept at full
        est.observe(reading(100.0, t=float(k)), 0.0, 0.0)
    assert est.energy_left(100.0) == 100.0


def test_turns_the_model_prices_are_not_taken_for_a_dearer_metre():
    """A vehicle that pays per metre and per turn exactly what the model says costs it ratio 1;
    the same readings under a metres-only model make every metre look dearer."""
    turning, metres_only = (EnergyEstimator(EnergyModel(capacity=100.0, coverage_per_m=1.0, per_turn=pt))
                            for pt in (0.5, 0.0))
    for m in range(1, 41):  # a turn every metre: each metre and its turn cost 1.5 units
        for est in (turning, metres_only):
            est.observe(reading(100 if m == 1 else 100 - 1.5 * (m - 1)), float(m - 1), 0.0,
                        est.model.turns(m - 1, "coverage"))
    assert abs(turning.cost_ratio() - 1.0) < 1e-9
    assert abs(metres_only.cost_ratio() - 1.5) < 1e-9
    assert abs(turning.energy_left(1000.0) - turning.units(41.5)) < 1e-9


def test_the_reserve_stays_in_battery_units_when_metres_cost_more():
    """Only what lies above the reserve buys metres at the learned cost: dividing the reserve by
    the ratio too sent the vehicle home with the reserve times the ratio."""
    est = EnergyEstimator(EnergyModel(capacity=100.0, coverage_per_m=1.0, reserve=10.0))
    feed(est, [(100, 0, 0)] + [(100 - 1.25 * m, float(m), 0) for m in range(1, 41)])  # 1.25 units a metre
    assert abs(est.cost_ratio() - 1.25) < 1e-9
    assert abs(est.energy_left(1000.0) - (10.0 + (50.0 - 10.0) / 1.25)) < 1e-9
    feed(est, [(8, 45.0, 0)])                      # below the reserve: what is left is all there is
    assert est.energy_left(1000.0) == 8.0


def test_a_noisy_gauge_at_rest_teaches_the_real_drain_rate():
    """A vehicle holding still, its gauge read with noise: taken change by change, the drops at rest
    counted and the rises (charging?) did not, and the rate came out several times too high."""
    rng = np.random.default_rng(3)
    est = EnergyEstimator(EnergyModel(capacity=100.0), drain_per_s=0.01)
    est.observe(reading(100.0, t=0.0), 0.0, 0.0)
    for k in range(1, 600):  # ten minutes holding at 0.1 units (0.1 %) a second, read with 1 % noise
        est.observe(reading(float(np.clip(round(100 - 0.1 * k + rng.normal(0, 1)), 0, 99)), t=float(k)), 0.0, 0.0)
    assert 0.09 < est.drain_rate() < 0.12


def test_whole_trips_teach_the_cost_not_a_noisy_reading_on_the_charger():
    """Each trip counts from its full reading to its lowest, and all trips count together: a noisy
    drop at rest on the charger once made a whole trip look as if it had cost 19 units."""
    rng = np.random.default_rng(4)
    est = EnergyEstimator(EnergyModel(capacity=100.0, coverage_per_m=1.0))
    for trip in range(2):
        base = 100.0 * trip
        est.observe(reading(100.0), base, 0.0)
        for m in range(1, 61):  # 60 m of coverage at 1.2 units a metre
            est.observe(reading(float(round(100 - 1.2 * m + rng.normal(0, 1)))), base + m, 0.0)
        for pct in (30, 45, 44, 60, 58, 75, 90, 89, 99):  # on the charger: up, with noisy dips
            est.observe(reading(float(pct)), base + 60.0, 0.0)
    est.observe(reading(100.0), 200.0, 0.0)
    assert 1.15 < est.cost_ratio() < 1.3


def test_a_gauge_that_hovers_at_full_as_the_vehicle_sets_off_is_one_trip():
    """Full is 99 %: a gauge that reads 98, 99, 98, 99 ... over the first metres of a trip is
    noise, not six charges. Taken for trips, each "cost" a percent for a third of a metre, and
    the ratio came out 1.69 where the flight's was 1.1 (den312d: the first trip docked at 42 %)."""
    est = EnergyEstimator(EnergyModel(capacity=320.0, coverage_per_m=1.0), full_pct=99.0)
    percent = 320.0 / 99.0  # model units in a percent of the battery (full is 99 %)
    est.observe(reading(99.0, t=0.0), 0.0, 0.0)
    for k in range(1, 13):  # a third of a metre a reading, the gauge toggling between 98 and 99
        est.observe(reading(98.0 if k % 2 else 99.0, t=float(k)), k / 3, 0.0)
    for m in range(5, 121):  # then 115 m more, each metre costing 1.1 units
        est.observe(reading(float(round(99.0 - 1.1 * m / percent)), t=float(m + 10)), float(m), 0.0)
    assert abs(est.cost_ratio() - 1.1) < 0.05


def test_a_truncating_gauge_does_not_make_the_first_metres_look_dearer():
    """ArduPilot truncates the percentage: a reading that first shows 81 % has just left 82 %.
    Counted from 81, forty metres at exactly the model's cost looked 8 % dearer."""
    est = EnergyEstimator(EnergyModel(capacity=320.0, coverage_per_m=1.0), full_pct=99.0, reading_step_pct=1.0)
    percent = 320.0 / 99.0  # model units in a percent of the battery (full is 99 %)
    for k in range(401):  # 40 m in tenths, each metre costing exactly a unit, read truncated
        m = k / 10
        est.observe(reading(float(int(100.0 - m / percent)), t=float(k)), m, 0.0)
    assert abs(est.cost_ratio() - 1.0) < 0.03


class _Planner:
    """What the gauge sees of the planner: its trip, its energy, its margin."""

    def __init__(self, energy: float) -> None:
        self.trips, self.energy_left, self.margin = 1, energy, 0.0

    def set_energy_left(self, e: float) -> None:
        self.energy_left = e


def test_the_planners_energy_rises_again_when_the_battery_says_it_was_too_low():
    """A moment when the battery looked low (the dive made the first metres dear) must not stay for
    the whole trip: the planner's energy is the battery's figure now, under this trip's model count
    (a rise within ``release`` of what it carries is noise, and kept out: see Gauge._steady)."""
    from epsplus_agent.events import EventLog
    from epsplus_agent.gauge import Gauge
    from epsplus_agent.options import RunStats

    stats = RunStats()
    gauge = Gauge(EnergyEstimator(EnergyModel(capacity=100.0, coverage_per_m=1.0)), stats, EventLog(None))
    planner = _Planner(100.0)
    gauge.on_reading(reading(100.0))
    gauge.plan_with(planner, 0.0, 0.0)
    pct, seen = 100.0, {}
    for m in range(1, 81):
        stats.coverage_m += 1.0
        stats.energy_model_used += 1.0
        planner.energy_left -= 1.0   # the planner pays each step by the model
        pct -= 2.0 if m <= 10 else 0.75   # the first ten metres cost double, then less than the model
        gauge.on_reading(reading(pct))
        gauge.plan_with(planner, 0.0, 0.0)
        seen[m] = planner.energy_left
    assert seen[10] == 40.0                       # 80 units left at twice the model's cost a metre
    measured = 57.5 / (42.5 / 40)                  # then the battery's figure, to within a rise
    assert measured - gauge.release <= seen[40] <= measured   # too small to pass for news (not 40 less 30 m)
    assert 20.0 - gauge.release <= seen[80] <= 20.0   # and never more than the model allows
