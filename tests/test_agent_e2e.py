"""The agent against the emulator over real MAVLink on loopback TCP: whole missions, end to end."""
from __future__ import annotations

import asyncio
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from epsplus_agent.config import parse_config
from epsplus_agent.events import read_events
from epsplus_agent.session import Outputs
from epsplus_agent.world import load_map

from e2e_support import E0, KILL_MAP, run_small_mission as run_simulation, scenario

@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    return run_simulation(tmp_path_factory.mktemp("e2e"))


def test_covers_everything_safely_and_ends_disarmed_on_the_dock(flown):
    summary, _ = flown
    assert summary["coverage_ratio"] == 1.0
    assert summary["trips"] >= 2, "the small battery must force recharges"
    assert summary["collisions"] == 0
    assert not summary["ran_flat"]
    assert summary["min_battery_pct"] > 0
    assert summary["final_cell"] == summary["dock"]
    assert summary["armed_at_end"] is False


def test_every_wall_the_sonar_made_is_logged_with_its_evidence_and_is_a_real_one(flown, tmp_path):
    """Walls are for good, so each is an `obstacle` event (cells, pose, echoes, beams through);
    with a noise-free sonar every one of them is an obstacle of the map."""
    from epsplus_agent.planner.grid import O
    from e2e_support import MAP

    summary, out = flown
    walls = [(tuple(c), b, p) for e in read_events(out.events) if e["event"] == "obstacle"
             for c, b, p in zip(e["cells"], e["blames"], e["passes"])]
    world = load_map(scenario(tmp_path, e0=E0, text=MAP)[0])
    assert walls and all(world.blocked[c] for c, _, _ in walls)
    assert all(b >= 2.0 and b > p for _, b, p in walls), "each wall's echoes outweigh the beams through it"
    assert len({c for c, _, _ in walls}) == len(walls), "a wall is logged once"


def test_the_plan_as_flown_is_reported_beside_the_track(flown):
    """summary.json gives the path of the committed cells (its step events, one after another)
    beside the track's: the track flies through each cell it was sent to, so it is not shorter
    by more than corner cutting, and not longer than overshoot and holds make it."""
    summary, out = flown
    cells = [tuple(e["cell"]) for e in read_events(out.events) if e["event"] == "step"]
    committed = sum(math.dist(a, b) for a, b in zip(cells, cells[1:]))  # 1 m cells
    assert summary["committed_path_m"] == pytest.approx(committed, abs=1e-2)
    assert 0.95 * committed <= summary["path_length_m"]["total"] <= 1.3 * committed


def test_tlog_reads_back_with_telemetry_rates_and_every_transfer(flown):
    summary, out = flown
    log = mavutil.mavlink_connection(str(out.tlog))
    local, battery, counts_out, acks_in = [], 0, 0, 0
    while (msg := log.recv_match()) is not None:
        kind, src = msg.get_type(), msg.get_srcSystem()
        if kind == "LOCAL_POSITION_NED" and src == 1:
            local.append(msg.time_boot_ms / 1000.0)
        elif kind == "BATTERY_STATUS" and src == 1:
            battery += 1
        elif kind in ("MISSION_COUNT", "MISSION_WRITE_PARTIAL_LIST") and src != 1:
            counts_out += 1  # a whole upload, or one written in place
        elif kind == "MISSION_ACK" and src == 1 and msg.type == mavutil.mavlink.MAV_MISSION_ACCEPTED:
            acks_in += 1
    sim_seconds = local[-1] - local[0]
    assert sim_seconds > 60
    assert len(local) / sim_seconds >= 4.0, "LOCAL_POSITION_NED at >= 4 Hz of simulated time"
    assert battery / sim_seconds >= 1.0, "BATTERY_STATUS at >= 1 Hz"
    assert counts_out >= summary["uploads"] and acks_in >= summary["uploads"]
    assert len(list((out.root / "missions").glob("*.plan"))) == summary["uploads"]
    assert len(list((out.root / "missions").glob("*.waypoints"))) == summary["uploads"]


def test_event_log_explains_the_run(flown):
    _, out = flown
    kinds = [e["event"] for e in read_events(out.events)]
    for needed in ("connected", "ready", "plan", "upload", "step", "retreat", "docked", "recharged", "finished"):
        assert needed in kinds


def test_the_summary_counts_retreats_by_their_reason_as_the_events_give_them(flown):
    """Heading home for energy and heading home with nothing left to cover are told apart in
    summary.json as in the events (a mission of several trips has both: the last is 'covered')."""
    summary, out = flown
    reasons = [e["reason"] for e in read_events(out.events) if e["event"] == "retreat"]
    assert summary["retreat_reasons"] == {"energy": reasons.count("energy"), "covered": reasons.count("covered")}
    assert summary["retreats"] == len(reasons)
    assert reasons.count("energy") >= 1 and reasons.count("covered") >= 1


def test_plot_redraws_the_picture_from_the_tlog_alone(flown, tmp_path):
    _, out = flown
    png = tmp_path / "replayed.png"
    done = subprocess.run([sys.executable, "-m", "epsplus_agent.cli", "plot", str(out.tlog), "--out", str(png)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert png.stat().st_size > 10_000


def _events(run: Path, kind: str) -> int:
    """How many events of ``kind`` a run directory's events.jsonl holds so far (0 before it exists)."""
    try:
        return sum(1 for e in read_events(run / "events.jsonl") if e["event"] == kind)
    except (OSError, ValueError):
        return 0


def _realtime_vehicle(world, e0: float, speedup: float):
    """The emulator in a child process at ``speedup`` against the wall clock, for an agent ``run``
    (real time) to fly: its mission-protocol timers on the wall clock too, as `simulate --speedup`
    sets them (on simulated seconds a loaded machine's slow agent had its uploads cancelled).
    Returns the process and its endpoint."""
    from sim import BatteryConfig, EmulatorConfig
    from sim.mission_server import MissionServerConfig
    from sim.process import EmulatorProcess

    emu = EmulatorProcess(EmulatorConfig(world=world, speedup=speedup, mission=MissionServerConfig(wall_clock_timers=True),
                                         battery=BatteryConfig.for_planner_units(e0, charge_w=400.0)))
    return emu, emu.start(["tcp:127.0.0.1:0"])[0]


def _cli(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "epsplus_agent.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


def _holding(run: Path) -> bool:
    """Has the agent put the vehicle on a hold point (a hold that is a mission, not GUIDED)?"""
    try:
        return any(e["event"] == "hold" and "cell" in e for e in read_events(run / "events.jsonl"))
    except (OSError, ValueError):
        return False


@pytest.mark.parametrize("moment", ["mid-leg", "hold"])
def test_killed_agent_leaves_a_mission_that_brings_the_vehicle_home(tmp_path, moment):
    """SIGKILL the agent mid-leg, or the moment it has sent the vehicle to a hold point: the
    fail-safe tail (after the hold point's wait) flies the vehicle to the dock by itself."""
    # joins off (no mission may be padded past item 2): every re-plan in flight first puts the
    # vehicle on a hold point, which a re-plan that joins at the loaded waypoint seldom needs now
    mp, cfg = scenario(tmp_path, e0=E0, extra="[agent]\nmax_padding = 2\n" if moment == "hold" else "")
    world = load_map(mp)
    emu, endpoint = _realtime_vehicle(world, E0, 20.0)
    agent = subprocess.Popen([sys.executable, "-m", "epsplus_agent.cli", "run", "--connect", endpoint,
                              "--config", str(cfg), "--out", str(tmp_path / "run"), "--quiet"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not (_holding(tmp_path / "run") if moment == "hold" else emu.truth().distance_m > 6.0):
            assert agent.poll() is None, agent.communicate()[1]
            assert time.monotonic() < deadline, "the agent never got the vehicle moving"
            time.sleep(0.02)
        os.kill(agent.pid, signal.SIGKILL)
        agent.wait(10)
        away = emu.truth()
        assert away.cell != world.dock
        deadline = time.monotonic() + 60
        while not ((now := emu.truth()).cell == world.dock and now.speed < 0.05):
            assert time.monotonic() < deadline, f"vehicle did not come home: {now.cell}"
            time.sleep(0.05)
    finally:
        if agent.poll() is None:
            agent.kill()
        truth = emu.stop()
    assert truth.collisions == 0
    assert not truth.ran_flat and truth.battery_pct > 5.0
    events = list(read_events(tmp_path / "run" / "events.jsonl"))  # readable up to the kill
    assert any(e["event"] == "upload" for e in events)
    if moment == "mid-leg":  # (a kill in the first half second may come before the first tlog flush)
        assert mavutil.mavlink_connection(str(tmp_path / "run" / "mission.tlog")).recv_match(type="HEARTBEAT")


@pytest.mark.parametrize("connect, needle", [
    ("bogus:127.0.0.1:1", "bogus"),
    ("tcp:127.0.0.1:1", "cannot open tcp:127.0.0.1:1"),
])
def test_bad_connection_is_one_line_exit_2(tmp_path, connect, needle):
    _mp, cfg = scenario(tmp_path)
    done = _cli("run", "--connect", connect, "--config", str(cfg), "--out", str(tmp_path / "o"))
    assert done.returncode == 2
    assert needle in done.stderr and done.stderr.count("\n") == 1 and "Traceback" not in done.stderr


def test_no_heartbeat_is_one_line_and_logs_stay_readable(tmp_path):
    _mp, cfg = scenario(tmp_path, '[link]\nheartbeat_timeout_s = 1.0\n')
    done = _cli("run", "--connect", "udpin:127.0.0.1:0", "--config", str(cfg), "--out", str(tmp_path / "o"))
    assert done.returncode == 2 and "no heartbeat" in done.stderr and "Traceback" not in done.stderr
    mavutil.mavlink_connection(str(tmp_path / "o" / "mission.tlog")).recv_match()  # opens and parses


def test_vehicle_refusing_the_mission_is_one_line(tmp_path):
    from sim import EmulatorConfig
    from sim.mission_server import MissionServerConfig
    from sim.process import EmulatorProcess

    mp, cfg = scenario(tmp_path)
    emu = EmulatorProcess(EmulatorConfig(world=load_map(mp), speedup=20.0, mission=MissionServerConfig(capacity=3)))
    endpoint = emu.start(["tcp:127.0.0.1:0"])[0]
    try:
        done = _cli("run", "--connect", endpoint, "--config", str(cfg), "--out", str(tmp_path / "o"), "--quiet")
    finally:
        emu.stop()
    assert done.returncode == 2, done.stderr
    assert "MAV_MISSION_NO_SPACE" in done.stderr and "Traceback" not in done.stderr
    events = [e["event"] for e in read_events(tmp_path / "o" / "events.jsonl")]
    assert "connected" in events


@pytest.mark.parametrize("extra, needle", [
    ("[agent]\nfull_pct = 140\n", "[agent] full_pct must be between"),
    ("[agent]\nfulll_pct = 90\n", "unknown key 'fulll_pct' in [agent]"),
    ("[vehicl]\ndepth_m = 2\n", "unknown section [vehicl]"),
    ("[vehicle]\ndepth_m = \"deep\"\n", "[vehicle] depth_m must be a number"),
    ("[link]\nsource_system = 255\n", "[link] source_system must be between 1 and 254"),
])
def test_bad_config_is_one_line_naming_the_key(tmp_path, extra, needle):
    _mp, cfg = scenario(tmp_path, extra)
    done = _cli("run", "--config", str(cfg), "--out", str(tmp_path / "o"))
    assert done.returncode == 2
    assert needle in done.stderr, done.stderr
    assert done.stderr.count("\n") == 1


def test_virtual_sonar_meets_the_map_obstacles_on_an_empty_vehicle(tmp_path):
    """SITL has no obstacles: --virtual-sonar takes the readings from a map at the reported pose."""
    from sim import BatteryConfig, Emulator, EmulatorConfig

    from epsplus_agent import lockstep
    from epsplus_agent.planner.grid import O
    from epsplus_agent.session import fly
    from epsplus_agent.world import map_from_text

    mp, _cfg = scenario(tmp_path)
    virtual = load_map(mp)
    open_water = map_from_text("\n".join("." * virtual.shape[1] for _ in range(virtual.shape[0])), virtual.dock)
    cfg = parse_config({"map": {"file": str(mp)}, "energy": {"capacity": E0}}, "test")

    async def mission():  # in lock-step: at 60x against the wall clock it failed under load
        emu = Emulator(EmulatorConfig(world=open_water, battery=BatteryConfig.for_planner_units(E0, charge_w=400.0)))
        endpoint = (await emu.start(["tcp:127.0.0.1:0"]))[0]
        try:
            agent, _stats = await fly(cfg, endpoint, Outputs.create(tmp_path / "o"), virtual, virtual_sonar=True)
        finally:
            await emu.stop()
        return agent, emu.truth

    agent, truth = lockstep.run(mission())
    known_obstacles = agent.planner.states == O
    assert (known_obstacles & virtual.blocked).sum() >= 4          # it met the map's obstacles
    assert not (known_obstacles & ~virtual.blocked).any()           # and invented none
    flown = {open_water.frame.local_to_cell(n, e) for _t, n, e in truth.path}
    assert not any(virtual.blocked[c] for c in flown), "the vehicle never entered a virtual obstacle"
    assert truth.cell == virtual.dock


def test_agent_killed_at_ten_random_moments_resumes_from_its_state_file(tmp_path):
    """SIGKILL, restart with the same state file, ten times: full coverage, nothing re-covered twice."""
    import random

    # A restart costs the vehicle ~1.5 s of wall time hovering (more on a loaded machine): keep the
    # speed-up modest so ten of them cost tens of simulated seconds, as they would a real vehicle.
    # A killed agent leaves the vehicle flying its mission (a hold point waits, then flies on), and
    # what the restarted agent plans again before it has heard where the vehicle went is covered
    # twice: 4-6 cells in ten kills, each a few steps into a run (measured, 2 to 4 processes on
    # 2 cores), so at most one a kill.
    e0 = 200.0
    mp, cfg = scenario(tmp_path, e0=e0, text=KILL_MAP)
    world = load_map(mp)
    emu, endpoint = _realtime_vehicle(world, e0, 15.0)
    rng = random.Random(7)
    state, out = tmp_path / "agent.state", tmp_path / "run"
    args = [sys.executable, "-m", "epsplus_agent.cli", "run", "--connect", endpoint, "--config", str(cfg),
            "--out", str(out), "--state", str(state), "--quiet"]
    kills = 0
    try:
        for _ in range(10):
            # killed a random number of flown steps into its run, not a random wall time: on a
            # loaded machine start-up alone took longer than the time allowed, and too few kills
            # came after a state file was written
            steps = _events(out, "step") + rng.randint(1, 8)
            agent = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            deadline = time.monotonic() + 120
            while agent.poll() is None and _events(out, "step") < steps:
                assert time.monotonic() < deadline, "the restarted agent flew no step in 120 s"
                time.sleep(0.02)
            if agent.poll() is not None:
                break  # finished before the kill
            os.kill(agent.pid, signal.SIGKILL)
            agent.wait(10)
            kills += 1
        final = subprocess.run(args, capture_output=True, text=True, timeout=180)
        assert final.returncode == 0, final.stderr
    finally:
        truth = emu.stop()
    assert kills >= 5, "most restarts must have been killed mid-mission"
    assert truth.collisions == 0 and not truth.ran_flat
    assert truth.cell == world.dock
    covered: dict = {}
    resumed = connected = 0
    saved = False  # the state file is written once a run is ready (the EKF has a position)
    for e in read_events(out / "events.jsonl"):
        resumed += e["event"] == "resumed"
        connected += saved and e["event"] == "connected"
        saved |= e["event"] == "ready"
        if e["event"] == "step" and e["covers"]:
            covered[tuple(e["cell"])] = covered.get(tuple(e["cell"]), 0) + 1
    reachable = int(world.reachable_from_dock().sum())
    # every run that connected after a state file was first written found it
    assert resumed >= connected >= 6
    # coverage is what the track entered (carried across restarts in the state file): a cell the
    # vehicle crossed while no agent ran is covered without a covering step of its own
    summary = json.loads((out / "summary.json").read_text())
    assert summary["covered_cells"] == summary["reachable_free_cells"] == reachable, summary["never_entered_cells"]
    assert len(covered) >= reachable - kills, "nearly every cell covered by a step of its own"
    twice = sum(1 for n in covered.values() if n > 1)
    assert twice <= kills, f"{twice} cells covered more than once in {kills} kills"


def test_corrupt_state_file_is_one_line_and_left_as_it_is(tmp_path):
    _mp, cfg = scenario(tmp_path)
    state = tmp_path / "agent.state"
    state.write_text('{"version": 1, "planner": {"config": ')  # cut mid-write by a crash
    done = _cli("run", "--connect", "tcp:127.0.0.1:1", "--config", str(cfg), "--state", str(state),
                "--out", str(tmp_path / "o"))
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert "state file" in done.stderr and "unreadable" in done.stderr and done.stderr.count("\n") == 1
    assert state.read_text() == '{"version": 1, "planner": {"config": '


def test_link_outage_mid_coverage_is_survived(tmp_path):
    """Nothing gets through for 60 simulated seconds (2 s of wall time): the vehicle flies on with
    the last mission it accepted, the agent notices, re-synchronises and finishes the coverage.

    In flight a re-plan holds the vehicle with a mission (a wait at a hold point, then the old leg
    and its way home), so an outage then costs a wait, not a hover; GUIDED is left for a vehicle on
    the dock or one whose way ahead is no longer clear (docs/reliability.md).
    """
    from sim import FaultConfig

    summary, out = run_simulation(tmp_path, e0=120.0, link={"heartbeat_timeout_s": 1.0},
                                  faults=FaultConfig(outages=((60.0, 120.0),)))
    kinds = [e["event"] for e in read_events(out.events)]
    assert "link_lost" in kinds or "transfer_lost" in kinds, "the agent noticed the silence"
    log = mavutil.mavlink_connection(str(out.tlog))
    stamps = [m.time_boot_ms / 1000 for m in iter(lambda: log.recv_match(type="LOCAL_POSITION_NED"), None)]
    assert max(b - a for a, b in zip(stamps, stamps[1:])) >= 50.0, "the outage really happened"
    assert summary["coverage_ratio"] == 1.0
    assert summary["collisions"] == 0 and not summary["ran_flat"]
    assert summary["final_cell"] == summary["dock"]
