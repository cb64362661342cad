"""A whole coverage mission on the real ArduSub autopilot (SITL), and the same one on the emulator.

Judged from the tlog alone by ``tlog_judge`` (it trusts nothing the agent says): every reachable
cell entered by the vehicle's own LOCAL_POSITION_NED track, no obstacle of the true map entered,
the battery never at 0, at least one retreat, one dock charge and one advance, and the vehicle
disarmed within 1 m of the dock at the end. SITL has no obstacles and no charger: the agent
takes its range readings from the map (virtual sonar) and charges with MAV_CMD_BATTERY_RESET.
"""
from __future__ import annotations

import asyncio
import json

import pytest

from epsplus_agent.config import parse_config
from epsplus_agent.events import read_events
from epsplus_agent.session import Outputs, fly, summarise
from epsplus_agent.world import load_map
from tlog_judge import judge

AREA = """\
........
........
..##....
..##....
........
........
"""
E0 = 36.0  # three trips or so over 44 cells


def _world(tmp_path):
    mp = tmp_path / "area.txt"
    mp.write_text(AREA)
    return mp, load_map(mp)


def _config(tmp_path, connect: str):
    mp, world = _world(tmp_path)
    cfg = parse_config({
        "map": {"file": str(mp)}, "energy": {"capacity": E0},
        "link": {"connect": connect, "manual_control": True},
        "agent": {"charge": "battery_reset", "ready_timeout_s": 120.0},
        "params": {"FS_PILOT_INPUT": 1, "WPNAV_SPEED": 100},
    }, "test")
    return cfg, world


def _fly(tmp_path, connect: str) -> tuple[dict, Outputs]:
    cfg, world = _config(tmp_path, connect)
    out = Outputs.create(tmp_path / "out", fresh=True)
    agent, stats = asyncio.run(fly(cfg, connect, out, world, virtual_sonar=True))
    summary = summarise(agent, stats, world)
    out.summary.write_text(json.dumps(summary, indent=2, default=str))
    return summary, out


def _check(tmp_path, out: Outputs, summary: dict) -> None:
    _mp, world = _world(tmp_path)
    verdict = judge(str(out.tlog), world)
    print(verdict.report())
    assert verdict.missed == [], verdict.report()
    assert verdict.obstacles_entered == [] and verdict.outside_m < 0.5, verdict.report()
    assert not verdict.battery_zero and verdict.min_battery_pct > 0
    assert verdict.trips >= 2 and verdict.charges >= 1 and verdict.advances >= 1, verdict.report()
    assert not verdict.armed_at_end and verdict.end_from_dock_m <= 1.0, verdict.report()
    # the agent's own account agrees with the judge's (coverage is the track's there too)
    assert summary["covered_cells"] == int((verdict.entered & verdict.reachable).sum())
    events = [e["event"] for e in read_events(out.events)]
    assert {"retreat", "charge", "recharged", "param_set", "param_restored"} <= set(events)
    # missions are written in place (MISSION_WRITE_PARTIAL_LIST), and the vehicle takes them
    uploads = [e for e in read_events(out.events) if e["event"] == "upload"]
    print(f"{len(uploads)} uploads, {sum(u['written'] < u['items'] for u in uploads)} written in place; "
          f"{sum(u['written'] for u in uploads)} of {sum(u['items'] for u in uploads)} items sent")
    assert any(u["written"] < u["items"] for u in uploads) and "partial_write_failed" not in events


@pytest.mark.sitl
def test_a_whole_coverage_mission_on_real_ardusub_sitl(sitl, tmp_path):
    summary, out = _fly(tmp_path, sitl.conn)
    _check(tmp_path, out, summary)


def test_the_same_mission_on_the_emulator(tmp_path):
    from sim import BatteryConfig, EmulatorConfig
    from sim.process import EmulatorProcess

    _mp, world = _world(tmp_path)
    # SITL's simulated battery drains about 0.04 %/s on this mission (100 -> 87 % in 300 s)
    battery = BatteryConfig(hotel_w=75.0)
    emu = EmulatorProcess(EmulatorConfig(world=world, speedup=30.0, battery=battery))
    endpoint = emu.start(["tcp:127.0.0.1:0"])[0]
    try:
        summary, out = _fly(tmp_path, endpoint)
    finally:
        truth = emu.stop()
    _check(tmp_path, out, summary)
    assert truth.collisions == 0 and not truth.ran_flat


@pytest.mark.sitl
def test_a_parameter_the_vehicle_does_not_have_is_one_line_before_arming(sitl, tmp_path):
    import subprocess
    import sys

    from pymavlink import mavutil

    mp, _world_ = _world(tmp_path)
    cfg = tmp_path / "run.toml"
    cfg.write_text(f'[map]\nfile = "{mp.name}"\n[energy]\ncapacity = {E0}\n[link]\nmanual_control = true\n'
                   '[params]\nWPNAV_SPEED = 90\nNO_SUCH_PARAM = 1\n')
    done = subprocess.run([sys.executable, "-m", "epsplus_agent.cli", "run", "--connect", sitl.conn, "--config",
                           str(cfg), "--virtual-sonar", str(mp), "--out", str(tmp_path / "out"), "--quiet"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.count("\n") == 1 and "NO_SUCH_PARAM" in done.stderr, done.stderr
    log = mavutil.mavlink_connection(str(tmp_path / "out" / "mission.tlog"))
    commands = []
    while (msg := log.recv_match(type=["COMMAND_LONG", "MISSION_COUNT", "PARAM_SET"])) is not None:
        commands.append(msg.get_type() if msg.get_type() != "COMMAND_LONG" else msg.command)
    assert mavlink_arm not in commands and "MISSION_COUNT" not in commands  # nothing armed, nothing uploaded
    assert commands.count("PARAM_SET") == 2
    events = list(read_events(tmp_path / "out" / "events.jsonl"))
    # WPNAV_SPEED was set, and put back when the run stopped (the vehicle is on the dock, disarmed)
    assert {(e["name"], e["old"], e["new"]) for e in events if e["event"] == "param_set"} == {("WPNAV_SPEED", 100, 90)}
    assert [(e["name"], e["value"], e["kept"]) for e in events if e["event"] == "param_restored"] == \
        [("WPNAV_SPEED", 100, True)]
    assert events[-1]["event"] == "aborted" and "NO_SUCH_PARAM" in events[-1]["why"]


mavlink_arm = 400  # MAV_CMD_COMPONENT_ARM_DISARM
