"""Software we did not write talks to the emulator over real loopback sockets.

MAVSDK (its bundled C++ library), pymavlink's mavwp loader and MAVProxy each do their part
of a mission's life: connect, read telemetry, upload, download, fly and follow progress.
"""
from __future__ import annotations

import asyncio
import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest

from epsplus_agent.world import map_from_text
from sim import BootConfig, Emulator, EmulatorConfig
from sim.mission_store import MissionItem

MAP = "..........\n..........\n..........\nD.........\n"
pytestmark = pytest.mark.timeout(120)


async def running(speedup: float) -> Emulator:
    emu = Emulator(EmulatorConfig(world=map_from_text(MAP), speedup=speedup, boot=BootConfig.instant(), depth_m=2.0))
    await emu.start(["tcp:127.0.0.1:0"])
    return emu


def port_of(emu: Emulator) -> int:
    return int(emu.endpoints[0].rsplit(":", 1)[1])


def e7(v: float) -> int:
    return int(round(v * 1e7))


@pytest.mark.slow
async def test_mavsdk_reads_telemetry_uploads_downloads_and_follows_progress():
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.mission_raw import MissionItem as RawItem
    from pymavlink import mavutil

    emu = await running(speedup=10.0)
    try:
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(config) as sdk:
            await sdk.add_any_connection(f"tcpout://127.0.0.1:{port_of(emu)}")
            system = await sdk.first_autopilot(timeout_s=10.0)
            assert system is not None
            telemetry = TelemetryAsync(system)
            pos = await asyncio.wait_for(telemetry.subscribe_position().__anext__(), 10)
            assert pos.latitude_deg == pytest.approx(emu.cfg.home_lat, abs=1e-6)
            assert pos.relative_altitude_m == pytest.approx(-2.0, abs=0.01)
            batt = await asyncio.wait_for(telemetry.subscribe_battery().__anext__(), 10)
            assert 13.0 < batt.voltage_v < 17.5 and batt.remaining_percent > 90

            geo = emu.geo
            points = [(0.0, 0.0), (0.0, 3.0), (2.0, 3.0)]
            items = []
            for seq, (n, e) in enumerate(points):
                lat, lon = geo.to_global(n, e)
                frame = 0 if seq == 0 else 6
                items.append(RawItem(seq, frame, 16, 1 if seq == 0 else 0, 1, 0, 0, 0, 0, e7(lat), e7(lon),
                                     0.0 if seq == 0 else -2.0, 0))
            mission = MissionRawAsync(system)
            await mission.upload_mission(items)
            down = await mission.download_mission()
            assert [(i.seq, i.command, i.x, i.y) for i in down[1:]] == [(i.seq, i.command, i.x, i.y) for i in items[1:]]
            assert (down[0].x, down[0].y) == (e7(emu.cfg.home_lat), e7(emu.cfg.home_lon))  # home

            progress = mission.subscribe_mission_progress()
            # MAVSDK cannot map ArduSub's modes (nor can it on real ArduSub): arm and set AUTO with pymavlink.
            master = await asyncio.to_thread(mavutil.mavlink_connection,
                                             f"tcp:127.0.0.1:{port_of(emu)}", source_system=246)
            await asyncio.to_thread(master.wait_heartbeat, timeout=5)
            master.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            master.mav.command_long_send(1, 1, 176, 0, 1, 3, 0, 0, 0, 0, 0)
            seen = []
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline:
                p = await asyncio.wait_for(progress.__anext__(), 10)
                seen.append((p.current, p.total))
                if p.total and p.current == p.total:
                    break
            await progress.aclose()
            master.close()
            assert emu.truth.mission_complete and emu.truth.collisions == 0
            # MAVSDK counts home in the total and reports current == total once the mission is done.
            assert (1, 3) in seen and (2, 3) in seen and seen[-1] == (3, 3)
    finally:
        await emu.stop()


WPL = """QGC WPL 110
0\t1\t0\t16\t0\t0\t0\t0\t-35.363261\t149.165230\t0.000000\t1
1\t0\t6\t16\t0\t0\t0\t0\t-35.363261\t149.165263\t-2.000000\t1
2\t0\t2\t178\t0\t0.5\t0\t0\t0\t0\t0\t1
3\t0\t6\t16\t0\t0\t0\t0\t-35.363243\t149.165263\t-2.000000\t1
4\t0\t6\t17\t0\t0\t0\t0\t-35.363243\t149.165240\t-2.000000\t1
"""


def _mavwp_roundtrip(port: int, src: Path, dst: Path) -> int:
    from pymavlink import mavutil, mavwp

    loader = mavwp.MAVWPLoader()
    n = loader.load(str(src))
    m = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=247)
    m.wait_heartbeat(timeout=5)
    m.waypoint_count_send(loader.count())
    while True:
        msg = m.recv_match(type=["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True, timeout=5)
        assert msg is not None, "no mission request"
        if msg.get_type() == "MISSION_ACK":
            assert msg.type == 0, f"upload refused: {msg}"
            break
        w = loader.wp(msg.seq)  # a MISSION_ITEM (float): send it as MISSION_ITEM_INT, as GCSs do for precision
        m.mav.mission_item_int_send(1, 1, w.seq, w.frame, w.command, w.current, w.autocontinue, w.param1,
                                    w.param2, w.param3, w.param4, e7(w.x), e7(w.y), w.z)
    m.waypoint_request_list_send()
    count = m.recv_match(type="MISSION_COUNT", blocking=True, timeout=5).count
    back = mavwp.MAVWPLoader()
    for seq in range(count):
        m.mav.mission_request_int_send(1, 1, seq)
        it = m.recv_match(type="MISSION_ITEM_INT", blocking=True, timeout=5)
        back.add(mavutil.mavlink.MAVLink_mission_item_message(
            1, 1, it.seq, it.frame, it.command, it.current, it.autocontinue, it.param1, it.param2,
            it.param3, it.param4, it.x / 1e7, it.y / 1e7, it.z))
    m.mav.mission_ack_send(1, 1, 0)
    back.save(str(dst))
    m.close()
    return n


@pytest.mark.slow
async def test_mavwp_round_trips_a_mission_file(tmp_path):
    emu = await running(speedup=1.0)
    try:
        src, dst = tmp_path / "in.waypoints", tmp_path / "out.waypoints"
        src.write_text(WPL)
        n = await asyncio.to_thread(_mavwp_roundtrip, port_of(emu), src, dst)
        assert n == 5 and len(emu.truth.mission_items) == 4
        rows_in = [ln.split("\t") for ln in src.read_text().splitlines()[1:]]
        rows_out = [ln.split("\t") for ln in dst.read_text().splitlines()[1:]]
        assert len(rows_out) == 5
        # item 0 is home; frames come back as ArduPilot stores them (6 -> 3; a DO item: 0, no position)
        frames = {"6": 3, "2": 0}
        for a, b in zip(rows_in[1:], rows_out[1:]):
            assert [int(a[0]), frames[a[2]], int(a[3])] == [int(x) for x in (b[0], b[2], b[3])]
            assert [float(x) for x in a[4:11]] == pytest.approx([float(x) for x in b[4:11]], abs=1e-6)
    finally:
        await emu.stop()


async def _read_until(stream: asyncio.StreamReader, marker: bytes, out: bytearray) -> None:
    """Read lines into ``out`` until one contains ``marker``."""
    while marker not in out:
        line = await stream.readline()
        if not line:
            raise AssertionError(f"MAVProxy ended before saying {marker!r}: {bytes(out[-400:])!r}")
        out.extend(line)


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("mavproxy.py") is None, reason="MAVProxy not installed")
async def test_mavproxy_connects_and_lists_the_mission(tmp_path):
    emu = await running(speedup=1.0)
    try:
        points = [(0, 3), (2, 3)]
        items = []
        for seq, (n, e) in enumerate(points, start=1):
            lat, lon = emu.geo.to_global(n, e)
            items.append(MissionItem(seq, 6, 16, e7(lat), e7(lon), -2.0))
        emu.store.replace_all(items)
        way = tmp_path / "way.txt"
        # As a person would: start MAVProxy, wait until it has found the vehicle, then type
        # "wp list". Given with --cmd, the command ran before MAVProxy had taken in the vehicle's
        # heartbeat, so its request went to system 0 and the emulator's instant answer was
        # dropped; on an idle machine that lost all three tries about one run in three.
        proc = await asyncio.create_subprocess_exec(
            "mavproxy.py", "--master", emu.endpoints[0], "--state-basedir", str(tmp_path),
            "--logfile", str(tmp_path / "mav.tlog"), cwd=tmp_path, env={**os.environ, "PYTHONUNBUFFERED": "1"},
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        out = bytearray()
        try:
            # its start-up (Python importing its modules) takes seconds on a busy machine
            await asyncio.wait_for(_read_until(proc.stdout, b"online system 1", out), 90)
            proc.stdin.write(b"wp list\n")
            await proc.stdin.drain()
            await asyncio.wait_for(_read_until(proc.stdout, b"Saved waypoints to", out), 60)
        finally:
            proc.terminate()
            try:  # read on to its end (its goodbyes fill the pipe and block it); at a console it may not stop
                out.extend(await asyncio.wait_for(proc.stdout.read(), 5))
            except asyncio.TimeoutError:
                proc.kill()
            await proc.wait()
            (tmp_path / "mavproxy.out").write_bytes(bytes(out))
        assert b"Requesting 3 waypoints" in out
        lines = way.read_text().splitlines()
        assert lines[0] == "QGC WPL 110" and len(lines) == 4
        last = lines[3].split("\t")
        lat, lon = emu.geo.to_global(2, 3)
        assert (int(last[3]), float(last[8]), float(last[9])) == (16, pytest.approx(lat, abs=1e-6),
                                                                  pytest.approx(lon, abs=1e-6))
    finally:
        await emu.stop()
