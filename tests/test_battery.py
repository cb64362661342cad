"""Energy left: model and battery together, the more pessimistic wins; faults fall back to the model."""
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
    assert est.energy_left(95.0) == 95.0  # the frozen 80 % is no longer trusted


def test_jump_up_in_flight_is_ignored_and_flagged():
    est = EnergyEstimator(EnergyModel(capacity=100.0))
    flags = feed(est, [(40, 0, 0), (39, 1, 0), (95, 2, 0)])
    assert any("jumped" in f for f in flags)
    assert est.energy_left(90.0) == 90.0  # the model carries on alone


def test_sudden_drop_is_believed():
    """After a link outage the battery really is lower than last heard: never ignore a drop."""
    est = EnergyEstimator(EnergyModel(capacity=100.0))
    feed(est, [(76, 0, 0), (75, 1, 0), (20, 40, 0), (19, 41, 0)])
    assert est.energy_left(70.0) <= 20.0
