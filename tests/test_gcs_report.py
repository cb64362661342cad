"""The agent's progress reaches a ground station as a ground station shows it: STATUSTEXT for the
decisions, NAMED_VALUE_FLOAT at 1 Hz, from the agent's own 240/191, routed by the vehicle."""
from __future__ import annotations

from types import SimpleNamespace

import pytest

from operator_support import fly_watched
from epsplus_agent import gcs_report
from epsplus_agent.decisions import CRITICAL, INFO, NOTICE, WARNING, _WORDING, Decision, describe, statustext
from epsplus_agent.events import EventLog
from epsplus_agent.gcs_report import NAMES, GcsReporter, RateLimit
from epsplus_agent.geometry import GridFrame
from epsplus_agent.status import area_mask
from epsplus_agent.planner.epsplus import EpsilonStarPlus, PlannerConfig
from epsplus_agent.track import TrackCells
from sim.mavlink import decoder, encoder

# an event of every kind worded for the operator, with the longest fields a run produces
EVENTS = {
    "ready": {"battery": 99.0}, "plan": {"steps": [[0, 0]] * 40, "segments": ["advance", "coverage", "retreat"],
                                         "energy_left": 319.99, "reason": "new leg"},
    "retreat": {"energy_left": 103.9, "battery_pct": 55.0, "why": "energy left would not cover the next waypoint"},
    "coming_home": {}, "docked": {"trip": 12, "battery_pct": 38.0}, "charge": {"how": "battery_reset"},
    "charge_wait": {"battery_pct": 100.0}, "recharged": {"battery_pct": 100.0, "trip": 13},
    "sensor_fault": {"sensor": "battery", "detail": "gauge stuck at 55 % for 120 s while moving"},
    "missed": {"cell": [49, 49]}, "stalled": {}, "overrun": {}, "link_lost": {"since_s": 12.3},
    "link_back": {}, "transfer_lost": {}, "finished": {"trips": 12},
    "aborted": {"why": "vehicle refused MAV_CMD_BATTERY_RESET: MAV_RESULT_DENIED"},
}


def test_every_decision_fits_a_statustext_in_ascii_with_ardupilots_severities():
    assert set(EVENTS) == set(_WORDING)
    for kind, fields in EVENTS.items():
        d = describe({"event": kind, "t": 0.0, **fields})
        payload = statustext(d)
        assert 0 < len(payload) <= 50 and payload.isascii(), (kind, payload)
    assert describe({"event": "aborted", "why": "x"}).severity == CRITICAL
    assert describe({"event": "sensor_fault", "sensor": "battery"}).severity == WARNING
    assert describe({"event": "retreat"}).severity == NOTICE
    assert describe({"event": "docked", "trip": 1}).severity == INFO
    assert describe({"event": "aborted", "why": "no heartbeat"}).text == "Aborted: no heartbeat"
    # a leg that ends at home because all that is known is covered is not a retreat for energy
    assert describe({"event": "retreat", "reason": "covered", "steps_ahead": 216}).text == \
        "Home in 216 steps: all known cells covered"
    assert describe({"event": "retreat", "reason": "energy", "steps_ahead": 4, "energy_left": 9.6,
                     "battery_pct": 31.0}).text.startswith("Retreat in 4 steps: E 10 then")


def test_the_routine_of_every_leg_is_not_sent():
    for kind in ("step", "upload", "hold", "param_set", "position_ready"):
        assert describe({"event": kind}) is None
    assert describe({"event": "plan", "reason": "replan", "steps": [[0, 0]], "segments": ["coverage"]}) is None
    assert describe({"event": "plan", "reason": "new leg", "steps": [[0, 0]], "segments": ["coverage"]}) is not None


def test_info_texts_are_rate_limited_and_warnings_are_not():
    limit = RateLimit(burst=5, per_s=1.0, repeat_s=2.0)
    info = [Decision("plan", INFO, f"Leg planned {i}") for i in range(20)]
    assert sum(limit.allow(d, 0.0) for d in info) == 5          # a burst of five
    assert sum(limit.allow(d, 3.0) for d in info) == 3          # then one a second
    warnings = [Decision("sensor_fault", WARNING, f"fault {i}") for i in range(20)]
    assert all(limit.allow(d, 3.0) for d in warnings)           # always, however many
    assert not limit.allow(warnings[0], 4.0)                    # but the same one not twice within 2 s
    assert limit.allow(warnings[0], 5.5)


def test_value_names_fit_named_value_float():
    assert all(len(n) <= 10 for n in NAMES)


class _Link:
    """The agent's link as the reporter uses it: a real encoder from 240/191, frames kept."""

    def __init__(self) -> None:
        self.mav = encoder()
        self.mav.srcSystem, self.mav.srcComponent = 240, 191
        self.frames: list[bytes] = []

    def send(self, msg) -> None:
        self.frames.append(msg.pack(self.mav))

    def decoded(self):
        dec = decoder()
        return [m for f in self.frames for m in dec.parse_buffer(f) or []]


def _agent():
    planner = EpsilonStarPlus(PlannerConfig(shape=(3, 4), dock=(2, 0)))
    track = TrackCells(GridFrame((2, 0), 1.0), (3, 4))
    track.add(0.0, 0.0)
    track.add(0.0, 1.0)
    return SimpleNamespace(planner=planner, track_cells=track, telemetry=SimpleNamespace(battery=None),
                           events=EventLog(None), link=_Link())


async def test_a_decision_goes_out_once_as_statustext_from_the_agents_component():
    agent = _agent()
    reporter = GcsReporter(agent, period_s=3600.0)
    reporter.start()
    agent.events.emit("docked", battery_pct=41.0, trip=2)
    agent.events.emit("step", cell=[2, 1], segment="coverage")  # routine: nothing
    await reporter.close()
    msgs = agent.link.decoded()
    texts = [m for m in msgs if m.get_type() == "STATUSTEXT"]
    assert [(m.severity, m.text) for m in texts] == [(INFO, "Docked: trip 2, batt 41%")]
    assert {(m.get_srcSystem(), m.get_srcComponent()) for m in msgs} == {(240, 191)}
    values = {m.name: m.value for m in msgs if m.get_type() == "NAMED_VALUE_FLOAT"}  # the last set, at close
    assert set(values) == set(NAMES)
    assert values["TRIP"] == 1 and values["COV_PCT"] == pytest.approx(100.0)  # 2 of the 2 cells known free
    assert agent.events.listeners == []  # it let go of the log


@pytest.mark.slow
def test_a_ground_station_on_the_emulators_second_port_follows_the_mission(tmp_path):
    summary, gcs = fly_watched(tmp_path, lambda world: [lambda agent: gcs_report.attach(agent, area_mask(world))])
    print("\n".join(gcs.lines()))
    texts = [t for _, _, t in gcs.texts]
    assert texts[0].startswith("Agent ready at dock")
    assert texts[-1] == f"Coverage finished: {summary['trips']} trips, on dock"
    assert sum(t.startswith("Docked: trip") for t in texts) == summary["trips"] - 1
    assert any(t.startswith("Leg planned") for t in texts) and any(t.startswith("Retreat in ") for t in texts)
    assert any(t.startswith("Charged") for t in texts)
    coverage = gcs.series("COV_PCT")
    assert coverage == sorted(coverage) and coverage[-1] == pytest.approx(100.0)  # the track's, never falling
    assert gcs.series("TRIP")[-1] == summary["trips"] and gcs.series("CELLS_LEFT")[-1] == 0
    mission_s = summary["wall_s"]  # the agent's clock: simulated seconds in lock-step
    assert abs(len(coverage) - mission_s) <= 0.05 * mission_s + 3  # about 1 Hz of the vehicle's time


@pytest.mark.sitl
def test_a_ground_station_on_sitls_second_port_follows_the_mission(sitl, tmp_path):
    """The same on ArduSub SITL: the agent on its first port, MAVProxy's place on SERIAL1 (its
    heartbeats at 2 Hz of SITL's time: a ground station heard once must keep being heard, or
    ArduSub's GCS failsafe disarms the vehicle)."""
    import asyncio

    from operator_support import GroundStation
    from epsplus_agent.session import Outputs, fly
    from test_sitl_mission import _config

    cfg, world = _config(tmp_path, sitl.conn)
    out = Outputs.create(tmp_path / "out", fresh=True)
    gcs = GroundStation(sitl.conn2, beat_hz=2.0 * sitl.speedup).start()
    try:
        agent, stats = asyncio.run(fly(cfg, sitl.conn, out, world, virtual_sonar=True,
                                       attach=[lambda a: gcs_report.attach(a, area_mask(world))]))
    finally:
        gcs.stop()
    print("\n".join(gcs.lines()))
    texts = [t for _, _, t in gcs.texts]
    assert texts[0].startswith("Agent ready at dock") and texts[-1].startswith("Coverage finished")
    assert any(t.startswith("Charging: battery reset") for t in texts)
    assert gcs.series("COV_PCT")[-1] == pytest.approx(100.0) and gcs.series("TRIP")[-1] == agent.planner.trips
    assert len(gcs.series("COV_PCT")) >= 0.8 * stats.wall_s  # 1 Hz (real time here)
