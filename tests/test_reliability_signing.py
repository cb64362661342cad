"""MAVLink 2 signing between the agent's MavConnection and the emulator (sim), both ways.

The emulator signs everything it sends and, with ``require_signing``, refuses unsigned frames;
wrongly signed frames are always refused. Counts are in ``emu.signing_stats`` (vehicle side) and
``conn.stats`` (agent side). Real sockets, real time with a modest speed-up.
"""

from __future__ import annotations

import asyncio
import hashlib

import pytest
from pymavlink import mavutil

import sim
from epsplus_agent.link import LinkError, MavConnection, MissionClient, MissionError, MissionItem, MissionTiming, mavlink
from epsplus_agent.link.signing_keys import signing_now
from epsplus_agent.tlog import TlogWriter, read_tlog
from epsplus_agent.world import map_from_text

KEY = hashlib.sha256(b"reliability shared secret").digest()
WRONG = hashlib.sha256(b"not the secret").digest()
MAP = "......\n......\n......\n"


def emulator(**kw) -> sim.Emulator:
    # (the EKF's boot is not the subject: AUTO would be refused for its first 41 s)
    return sim.Emulator(sim.EmulatorConfig(world=map_from_text(MAP, dock=(1, 0)), speedup=5.0,
                                           boot=sim.BootConfig.instant(), **kw))


def mission(cfg, n: int = 8) -> list[MissionItem]:
    lat0, lon0 = round(cfg.home_lat * 1e7), round(cfg.home_lon * 1e7)
    return [MissionItem(0, 0, mavlink.MAV_CMD_NAV_WAYPOINT, x=lat0, y=lon0)] + [
        MissionItem(s, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_WAYPOINT,
                    x=lat0 + 9 * s, y=lon0 + 7 * (s % 2), z=-2.0) for s in range(1, n)]


FAST = MissionTiming(item_timeout=0.05, step_timeout=0.1, retries=2, item_retries=3, attempts=1)


async def test_a_signed_agent_arms_changes_mode_and_uploads_to_a_vehicle_requiring_signing(tmp_path):
    emu = emulator(signing_key=KEY, require_signing=True)
    [ep] = await emu.start(["tcp:127.0.0.1:0"])
    conn = await MavConnection.open(ep, signing_key=KEY, require_signing=True,
                                    signing_timestamp_file=tmp_path / "ts")
    try:
        await conn.wait_heartbeat(5)
        items = mission(emu.cfg)
        await MissionClient(conn).upload(items)  # verified by read-back
        await conn.set_mode("ALT_HOLD")
        await conn.arm()
        await conn.set_mode("AUTO")
        truth = emu.truth
        assert truth.armed and truth.mode == "AUTO" and len(truth.mission_items) == len(items) - 1  # home not stored
        assert emu.signing_stats.rejected == 0 and emu.signing_stats.accepted_unsigned == 0
        assert conn.stats.signature_rejected == 0 and conn.signing_counts["good"] > 10
    finally:
        await conn.close()
        await emu.stop()


async def _hostile_client(ep: str, key: bytes | None) -> None:
    """Try everything that changes the vehicle: arm, mode (both ways), a mission, raw items."""
    conn = await MavConnection.open(ep, signing_key=key, heartbeat_rate=20)
    try:
        with pytest.raises(LinkError):
            await conn.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=0.1, retries=2)
        with pytest.raises(LinkError):
            await conn.command_long(mavlink.MAV_CMD_DO_SET_MODE, 1, 2, timeout=0.1, retries=2)
        conn.send(conn.mav.set_mode_encode(1, 1, 2))
        with pytest.raises(MissionError):
            await MissionClient(conn, timing=FAST).upload(mission(sim.EmulatorConfig(world=map_from_text(MAP))))
        for seq in range(3):
            conn.send(mission(sim.EmulatorConfig(world=map_from_text(MAP)))[seq].to_int_msg(conn.mav, 1, 1))
        conn.send(conn.mav.mission_clear_all_encode(1, 1, 0))
        await asyncio.sleep(0.3)
    finally:
        await conn.close()


@pytest.mark.parametrize("key, counter", [(None, "rejected_unsigned"), (WRONG, "rejected_bad_signature")])
async def test_unsigned_or_wrongly_signed_clients_change_nothing_and_are_counted(key, counter):
    emu = emulator(signing_key=KEY, require_signing=True)
    [ep] = await emu.start(["tcp:127.0.0.1:0"])
    good = await MavConnection.open(ep, signing_key=KEY, require_signing=True)
    try:
        await good.wait_heartbeat(5)
        items = mission(emu.cfg, 5)
        await MissionClient(good).upload(items)
        before = emu.truth
        await _hostile_client(ep, key)
        after = emu.truth
        assert (after.armed, after.mode, after.mission_items) == (False, "MANUAL", before.mission_items)
        refused = getattr(emu.signing_stats, counter)
        print(f"\nsigning: {counter}: {dict(refused)}")
        for mtype in ("COMMAND_LONG", "SET_MODE", "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_CLEAR_ALL",
                      "HEARTBEAT"):
            assert refused[mtype] >= 1, mtype
        assert refused["COMMAND_LONG"] >= 6  # 3 tries each of arm and mode
        assert good.stats.signature_rejected == 0  # the signed agent was never disturbed
        await good.set_mode("ALT_HOLD")  # and still commands the vehicle
    finally:
        await good.close()
        await emu.stop()


async def test_an_agent_requiring_signing_refuses_an_unsigned_vehicle():
    emu = emulator()  # no key: sends unsigned frames
    [ep] = await emu.start(["tcp:127.0.0.1:0"])
    conn = await MavConnection.open(ep, signing_key=KEY, require_signing=True)
    try:
        with pytest.raises(LinkError, match="no heartbeat"):
            await conn.wait_heartbeat(1.0)
        print(f"\nsigning: agent refused {conn.stats.signature_rejected} unsigned vehicle frames")
        assert conn.stats.signature_rejected > 10 and conn.stats.received == 0
        assert conn.stats.dropped_reasons["bad signature"] == conn.stats.signature_rejected
        assert conn.last_heartbeat is None
    finally:
        await conn.close()
        await emu.stop()


def _sent_timestamps(tlog_path) -> list[int]:
    """Signing timestamps of the frames our agent (system 240) sent, from its tlog."""
    out = []
    for _t, msg in read_tlog(tlog_path):
        buf = bytes(msg.get_msgbuf())
        if msg.get_srcSystem() == 240 and buf[0] == 0xFD and buf[2] & 1:
            out.append(int.from_bytes(buf[-12:-6], "little"))
    return out


async def test_a_restarted_agent_never_reuses_an_older_signing_timestamp(tmp_path):
    """Over UDP the vehicle keeps one parser for every restart, so it remembers the last timestamp
    of our stream (link id, system, component) and refuses anything not newer, as ArduPilot does.
    The first run's clock is far ahead (a companion computer whose clock is later set back):
    the restarted agent must still start above it, thanks to the persisted timestamp."""
    store = tmp_path / "signing.ts"
    store.write_text(f"{signing_now() + 10**9}\n")  # ~2.8 h ahead of the wall clock
    emu = emulator(signing_key=KEY, require_signing=True)
    [ep] = await emu.start(["udpin:127.0.0.1:0"])
    target = "udpout:" + ep.split(":", 1)[1]
    link_id = mavutil.global_link_id
    runs = []
    try:
        for run in range(2):
            mavutil.global_link_id = link_id  # a new process: the same link id, so the same stream
            tlog = TlogWriter(tmp_path / f"run{run}.tlog")
            conn = await MavConnection.open(target, signing_key=KEY, require_signing=True,
                                            signing_timestamp_file=store, tlog=tlog, heartbeat_rate=10)
            try:
                await conn.wait_heartbeat(5)
                await conn.set_mode(("ALT_HOLD", "STABILIZE")[run])
            finally:
                await conn.close()
                tlog.close()
            runs.append(_sent_timestamps(tmp_path / f"run{run}.tlog"))
        assert emu.truth.mode == "STABILIZE"
        assert min(runs[1]) > max(runs[0])
        assert emu.signing_stats.rejected == 0
        # Control: the same restart without the stored timestamp starts behind and is refused.
        mavutil.global_link_id = link_id
        conn = await MavConnection.open(target, signing_key=KEY, heartbeat_rate=10)
        try:
            await asyncio.sleep(0.3)
        finally:
            await conn.close()
        print(f"\nsigning: restart without a stored timestamp: {dict(emu.signing_stats.rejected_bad_signature)}")
        assert emu.signing_stats.rejected_bad_signature["HEARTBEAT"] >= 1
    finally:
        await emu.stop()
