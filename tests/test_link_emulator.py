"""The link layer against the real vehicle emulator (sim.Emulator) over TCP loopback."""

from __future__ import annotations

import contextlib

import pytest

from epsplus_agent.link import CommandError, MavConnection, MissionClient, MissionItem, mavlink, mission_difference
from epsplus_agent.world import map_from_text

sim = pytest.importorskip("sim")

MAP = """
......
......
......
"""


def waypoints(emu_home_lat: float, emu_home_lon: float, n: int) -> list[MissionItem]:
    lat0, lon0 = round(emu_home_lat * 1e7), round(emu_home_lon * 1e7)
    items = [MissionItem(0, 0, mavlink.MAV_CMD_NAV_WAYPOINT, x=lat0, y=lon0)]  # home placeholder
    for seq in range(1, n):
        items.append(MissionItem(seq, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_WAYPOINT,
                                 x=lat0 + 9 * seq, y=lon0 + 11 * (seq % 3), z=-2.0))
    return items


async def test_upload_download_set_current_mode_and_arm():
    cfg = sim.EmulatorConfig(world=map_from_text(MAP, dock=(1, 0)), speedup=1.0, boot=sim.BootConfig.instant())
    emu = sim.Emulator(cfg)
    [endpoint] = await emu.start(["tcp:127.0.0.1:0"])
    conn = await MavConnection.open(endpoint)
    try:
        hb = await conn.wait_heartbeat(5)
        assert (hb.type, hb.autopilot) == (mavlink.MAV_TYPE_SUBMARINE, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)
        client = MissionClient(conn)
        with pytest.raises(CommandError, match="MAV_RESULT_FAILED"):
            await conn.set_mode("AUTO")  # ArduSub refuses AUTO without a mission
        items = waypoints(cfg.home_lat, cfg.home_lon, 12)
        await client.upload(items)  # verified by read-back inside
        got = await client.download()
        assert mission_difference(items, got) is None
        await client.set_current(3)
        await conn.set_mode("ALT_HOLD")
        await conn.arm()
        assert conn.armed
        await conn.set_mode("AUTO")
        await conn.disarm(force=True)
        assert not conn.armed
        assert await conn.set_message_interval("LOCAL_POSITION_NED", 4) == mavlink.MAV_RESULT_ACCEPTED
        assert await conn.recv_match("LOCAL_POSITION_NED", timeout=3) is not None
        await client.clear()
        assert len(await client.download()) <= 1  # ArduPilot keeps home
        assert conn.stats.bad_frames == 0
    finally:
        await conn.close()
        await emu.stop()


@contextlib.asynccontextmanager
async def serial_link():
    """The emulator behind a 115,200-baud line with 2 ms each way, telemetry at 10 Hz sharing it."""
    faults = sim.FaultConfig(baud=115_200, latency_ms=2.0)
    cfg = sim.EmulatorConfig(world=map_from_text(MAP, dock=(1, 0)), speedup=1.0,
                             boot=sim.BootConfig.instant(), faults=faults)
    emu = sim.Emulator(cfg)
    [endpoint] = await emu.start(["tcp:127.0.0.1:0"])
    conn = await MavConnection.open(endpoint)
    try:
        await conn.wait_heartbeat(5)
        for name in ("ATTITUDE", "LOCAL_POSITION_NED", "OBSTACLE_DISTANCE"):
            await conn.set_message_interval(name, 10)  # the line is never quiet
        yield cfg, conn
    finally:
        await conn.close()
        await emu.stop()


def test_an_upload_over_a_serial_link_takes_a_round_trip_an_item_not_a_physics_step():
    """At 115,200 baud with 2 ms each way an item exchange (a 16-byte request, a 49-byte item) is
    about 10 ms of link time, 13 with telemetry at 10 Hz sharing the line. A request often waits behind a frame
    already queued; it must still go out when it is due, not at the next 50 ms physics step (one
    item in five did: this upload took 6.8 s instead of 1.6)."""
    from epsplus_agent import lockstep
    from epsplus_agent.clock import now

    async def main() -> float:
        async with serial_link() as (cfg, conn):
            items = waypoints(cfg.home_lat, cfg.home_lon, 60)
            start = now()
            await MissionClient(conn).upload(items)  # and its read-back: 120 exchanges
            return now() - start

    took = lockstep.run(main())
    assert took < 120 * 0.015, f"60 items up and back took {took:.3f} simulated s"


def test_a_read_back_asks_for_the_next_items_before_the_first_has_come():
    """Read one at a time, every item is a round trip; with a few requests out at once the line
    is kept busy instead, and the same items come back in well under two thirds of the link time
    (0.84 s one by one, 0.38 s four at once: ``MissionClient(download_window=4)``)."""
    from epsplus_agent import lockstep
    from epsplus_agent.clock import now
    from epsplus_agent.link.mission_transfer import Download

    async def main() -> dict[int, tuple[float, list]]:
        async with serial_link() as (cfg, conn):
            client = MissionClient(conn)
            await client.upload(waypoints(cfg.home_lat, cfg.home_lon, 60))
            runs = {}
            for window in (1, 4):
                start = now()
                _count, items = await Download(client.peer, window=window).run()
                runs[window] = (now() - start, items)
            return runs

    runs = lockstep.run(main())
    (one_s, one), (four_s, four) = runs[1], runs[4]
    assert four == one and len(four) == 60
    assert four_s < 0.6 * one_s, f"60 items read back in {four_s:.3f} s with 4 asked at once, {one_s:.3f} s one by one"


def test_a_write_in_place_is_read_back_over_the_items_written_only_yet_a_changed_one_is_caught():
    """A partial write replaces items first..last and leaves the rest: the read-back asks for the
    count and those items (the ones after were read back when they were written), and still
    refuses to believe a vehicle that stored something else among them."""
    from dataclasses import replace

    from epsplus_agent import lockstep
    from epsplus_agent.link import MissionError

    async def main() -> tuple[list[int], str]:
        cfg = sim.EmulatorConfig(world=map_from_text(MAP, dock=(1, 0)), speedup=1.0, boot=sim.BootConfig.instant())
        emu = sim.Emulator(cfg)
        [endpoint] = await emu.start(["tcp:127.0.0.1:0"])
        conn = await MavConnection.open(endpoint)
        asked: list[int] = []
        send = conn.send

        def recording(msg) -> None:
            if msg.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                asked.append(msg.seq)
            send(msg)
        try:
            await conn.wait_heartbeat(5)
            client = MissionClient(conn)
            items = waypoints(cfg.home_lat, cfg.home_lon, 12)
            await client.upload(items)
            moved = [replace(it, y=it.y + 500) if 4 <= it.seq <= 6 else it for it in items]
            conn.send = recording
            await client.upload(moved, verify_from=4, write=(4, 6))
            assert [(it.x, it.y) for it in emu.store.items()] == [(it.x, it.y) for it in moved[1:]]
            first_read_back = list(asked)

            async def tamper() -> None:  # the vehicle acknowledges, then holds item 5 elsewhere
                emu.store._cmds[5] = replace(emu.store._cmds[5], x=emu.store._cmds[5].x + 1000)
            again = [replace(it, y=it.y + 500) if 4 <= it.seq <= 6 else it for it in moved]
            try:
                await MissionClient(conn, timing=client.timing).upload(again, tamper, verify_from=4, write=(4, 6))
                why = "believed"
            except MissionError as exc:
                why = str(exc)
            return first_read_back, why
        finally:
            await conn.close()
            await emu.stop()

    asked, why = lockstep.run(main())
    assert asked == [4, 5, 6]
    assert "read-back differs: item 5: position" in why
