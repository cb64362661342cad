"""MavConnection against a scripted vehicle over real loopback sockets."""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import socket

import pytest

from epsplus_agent.errors import UserError
from epsplus_agent.link import (CommandError, LinkError, MavConnection, SigningTimestampStore,
                                load_signing_key, mavlink, parse_connection_string)
from epsplus_agent.link.signing_keys import signing_now
from epsplus_agent.tlog import TlogWriter, read_tlog
from test_link_peer import PeerConfig, ScriptedVehicle


@contextlib.asynccontextmanager
async def linked(config: PeerConfig | None = None, **open_kw):
    vehicle = ScriptedVehicle(config or PeerConfig(heartbeat_period=0.1))
    port = await vehicle.start_tcp()
    conn = await MavConnection.open(f"tcp:127.0.0.1:{port}", **open_kw)
    try:
        await conn.wait_heartbeat(3.0)
        yield vehicle, conn
    finally:
        await conn.close()
        await vehicle.stop()


async def until(predicate, timeout: float = 3.0) -> bool:
    for _ in range(int(timeout / 0.01)):
        if predicate():
            return True
        await asyncio.sleep(0.01)
    return predicate()


# ---------------------------------------------------------------- connection strings


@pytest.mark.parametrize("text", ["tcp:127.0.0.1:5760", "tcpin:0.0.0.0:5760", "udpin:0.0.0.0:14550",
                                  "udpout:192.168.2.1:14550", "udp:127.0.0.1:14550"])
def test_network_connection_strings_are_accepted(text):
    assert parse_connection_string(text).device == text


def test_serial_device_with_baud():
    spec = parse_connection_string("/dev/ttyACM0,57600")
    assert (spec.device, spec.baud, spec.is_serial) == ("/dev/ttyACM0", 57600, True)
    assert parse_connection_string("/dev/ttyUSB1", baud=921600).baud == 921600


@pytest.mark.parametrize("text, named", [("serial:/dev/ttyACM0", "'serial:'"), ("tpc:1.2.3.4:5760", "'tpc:'"),
                                         ("localhost", "'localhost'")])
def test_unknown_scheme_is_one_line_naming_it(text, named):
    with pytest.raises(UserError) as err:
        parse_connection_string(text)
    assert named in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("text", ["tcp:127.0.0.1", "tcp:127.0.0.1:port", "udpin::14550", "tcp:h:70000",
                                  "/dev/ttyACM0,fast"])
def test_malformed_connection_strings(text):
    with pytest.raises(UserError):
        parse_connection_string(text)


def test_a_regular_file_is_not_a_serial_device(tmp_path):
    path = tmp_path / "x.tlog"
    path.write_bytes(b"")
    with pytest.raises(UserError, match="regular file"):
        parse_connection_string(str(path))


async def test_the_ground_station_system_id_is_refused():
    with pytest.raises(UserError, match="255"):
        await MavConnection.open("tcp:127.0.0.1:1", source_system=255)


async def test_connection_refused_is_a_clear_link_error():
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    sock.close()
    with pytest.raises(LinkError, match=f"cannot open tcp:127.0.0.1:{port}"):
        await MavConnection.open(f"tcp:127.0.0.1:{port}")


# ---------------------------------------------------------------- heartbeats and identity


async def test_heartbeat_both_ways_with_onboard_identity():
    async with linked() as (vehicle, conn):
        assert conn.last_heartbeat.type == mavlink.MAV_TYPE_SUBMARINE
        assert await until(lambda: vehicle.of_type("HEARTBEAT"))
        ours = vehicle.of_type("HEARTBEAT")[0]
        assert (ours.get_srcSystem(), ours.get_srcComponent()) == (240, 191)
        assert (ours.type, ours.autopilot) == (mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID)
        assert ours.get_msgbuf()[0] == 0xFD  # MAVLink 2
        assert conn.vehicle_alive


async def test_no_heartbeat_is_a_clear_error():
    vehicle = ScriptedVehicle(PeerConfig(heartbeat_period=3600))
    port = await vehicle.start_tcp()
    conn = await MavConnection.open(f"tcp:127.0.0.1:{port}", target_system=7)
    try:
        with pytest.raises(LinkError) as err:
            await conn.wait_heartbeat(0.3)
        assert str(err.value) == f"no heartbeat from the vehicle (system 7) on tcp:127.0.0.1:{port} after 0.3 s"
        assert not conn.vehicle_alive
    finally:
        await conn.close()
        await vehicle.stop()


async def test_vehicle_alive_goes_false_when_heartbeats_stop():
    async with linked(heartbeat_timeout=0.3) as (vehicle, conn):
        assert conn.vehicle_alive
        vehicle.config.heartbeat_period = 3600
        await asyncio.sleep(0.15)  # let the peer's current sleep end
        assert await until(lambda: not conn.vehicle_alive, 2.0)
        assert conn.seconds_since_heartbeat >= 0.3


# ---------------------------------------------------------------- delivery and filtering


async def test_every_subscriber_gets_each_message():
    async with linked() as (vehicle, conn):
        a, b, everything = conn.subscribe("HEARTBEAT"), conn.subscribe("HEARTBEAT"), conn.subscribe(None)
        vehicle.send_heartbeat()
        got_a, got_b = await asyncio.wait_for(a.get(), 2), await asyncio.wait_for(b.get(), 2)
        assert got_a is got_b
        assert (await asyncio.wait_for(everything.get(), 2)).get_type() in ("HEARTBEAT", "MISSION_CURRENT")


async def test_messages_from_other_systems_are_dropped_and_counted():
    async with linked() as (vehicle, conn):
        before = conn.stats.dropped_foreign
        queue = conn.subscribe("STATUSTEXT")
        for sysid in (2, 255, 240):
            vehicle.send_as(sysid, vehicle.mav.statustext_encode(6, b"not from the vehicle"))
        vehicle.mav.statustext_send(6, b"from the vehicle")
        msg = await asyncio.wait_for(queue.get(), 2)
        assert msg.text == "from the vehicle"
        assert conn.stats.dropped_foreign - before == 3
        assert queue.empty()


async def test_garbage_and_bad_crc_are_counted_not_delivered():
    async with linked() as (vehicle, conn):
        queue = conn.subscribe("STATUSTEXT")
        frame = bytearray(vehicle.mav.statustext_encode(6, b"corrupted").pack(vehicle.mav))
        frame[-1] ^= 0xFF  # break the CRC
        vehicle.send_raw(b"\x00\x01garbage" + bytes(frame))
        vehicle.mav.statustext_send(6, b"fine")
        assert (await asyncio.wait_for(queue.get(), 2)).text == "fine"
        assert conn.stats.bad_frames >= 2
        assert queue.empty()


async def test_a_validator_can_refuse_a_message():
    async with linked() as (vehicle, conn):
        conn.validators.append(lambda m: "negative" if m.get_type() == "BATTERY_STATUS"
                               and m.battery_remaining < 0 else None)
        queue = conn.subscribe("BATTERY_STATUS")
        for remaining in (-5, 50):
            vehicle.mav.battery_status_send(0, 0, 0, 2000, [15000] + [65535] * 9, 100, 10, 10, remaining)
        assert (await asyncio.wait_for(queue.get(), 2)).battery_remaining == 50
        assert conn.stats.invalid_fields == 1


async def test_recv_match_with_condition_and_timeout():
    async with linked() as (vehicle, conn):
        waiter = asyncio.create_task(conn.recv_match("STATUSTEXT", lambda m: "two" in m.text, timeout=2))
        await asyncio.sleep(0.05)
        vehicle.mav.statustext_send(6, b"one")
        vehicle.mav.statustext_send(6, b"two")
        assert (await waiter).text == "two"
        assert await conn.recv_match("STATUSTEXT", timeout=0.05) is None


# ---------------------------------------------------------------- commands


async def test_command_is_retried_until_acknowledged():
    async with linked(PeerConfig(heartbeat_period=0.1, drop_command_acks=2)) as (vehicle, conn):
        result = await conn.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 32, 250000, timeout=0.1)
        assert result == mavlink.MAV_RESULT_ACCEPTED
        sent = vehicle.of_type("COMMAND_LONG")
        assert [m.confirmation for m in sent] == [0, 1, 2]


async def test_command_without_any_ack_is_a_link_error():
    async with linked(PeerConfig(heartbeat_period=0.1, drop_command_acks=99)) as (vehicle, conn):
        with pytest.raises(LinkError, match="no COMMAND_ACK for MAV_CMD_COMPONENT_ARM_DISARM .* after 3 tries"):
            await conn.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=0.05, retries=2)


async def test_set_mode_by_name_and_number():
    async with linked() as (vehicle, conn):
        await conn.set_mode("alt_hold")
        assert vehicle.custom_mode == 2 and conn.mode == 2
        await conn.set_mode(21)  # SURFTRAK, missing from pymavlink's table
        assert vehicle.custom_mode == 21
        sent = vehicle.of_type("COMMAND_LONG")[-1]
        assert (sent.command, sent.param1, sent.param2) == (mavlink.MAV_CMD_DO_SET_MODE, 1, 21)


async def test_auto_without_a_mission_is_refused_with_the_result_name():
    async with linked() as (vehicle, conn):
        with pytest.raises(CommandError, match="vehicle refused mode AUTO: MAV_RESULT_FAILED"):
            await conn.set_mode("AUTO")


async def test_unknown_mode_name():
    async with linked() as (vehicle, conn):
        with pytest.raises(UserError, match="unknown ArduSub mode 'HOVER'"):
            await conn.set_mode("HOVER")


async def test_arm_and_force_disarm():
    async with linked() as (vehicle, conn):
        await conn.arm()
        assert vehicle.armed and conn.armed
        await conn.disarm(force=True)
        assert not vehicle.armed and not conn.armed
        assert vehicle.of_type("COMMAND_LONG")[-1].param2 == 21196


async def test_message_interval_request():
    async with linked() as (vehicle, conn):
        assert await conn.set_message_interval("LOCAL_POSITION_NED", 4) == mavlink.MAV_RESULT_ACCEPTED
        assert vehicle.intervals[mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED] == 250000


async def test_neutral_manual_control_when_enabled():
    async with linked(manual_control=True, heartbeat_rate=20) as (vehicle, conn):
        assert await until(lambda: vehicle.of_type("MANUAL_CONTROL"))
        m = vehicle.of_type("MANUAL_CONTROL")[0]
        assert (m.target, m.x, m.y, m.z, m.r) == (1, 0, 0, 500, 0)


# ---------------------------------------------------------------- stream sockets


async def test_tcp_link_reconnects_after_the_vehicle_drops_it():
    async with linked() as (vehicle, conn):
        vehicle._transport.close()  # the vehicle hangs up
        await asyncio.sleep(0.2)
        beats = conn.stats.vehicle_heartbeats
        assert await until(lambda: conn.stats.vehicle_heartbeats > beats + 2, 4.0)


async def test_tcpin_accepts_a_vehicle_again_after_it_hung_up():
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    sock.close()
    conn = await MavConnection.open(f"tcpin:127.0.0.1:{port}")
    try:
        for _ in range(2):
            vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
            reader, writer = await asyncio.open_connection("127.0.0.1", port)
            hb = vehicle.heartbeat_encode(12, 3, 0x51, 19, 3)
            writer.write(hb.pack(vehicle))
            assert await conn.recv_match("HEARTBEAT", timeout=2) is not None
            writer.close()
            await asyncio.sleep(0.1)
    finally:
        await conn.close()


# ---------------------------------------------------------------- tlog hook


async def test_every_frame_in_and_out_goes_to_the_tlog(tmp_path):
    path = tmp_path / "link.tlog"
    with TlogWriter(path) as tlog:
        async with linked(tlog=tlog) as (vehicle, conn):
            await conn.set_mode("POSHOLD")
    messages = [m for _, m in read_tlog(path)]
    kinds = {(m.get_type(), m.get_srcSystem()) for m in messages}
    assert {("HEARTBEAT", 240), ("HEARTBEAT", 1), ("COMMAND_LONG", 240), ("COMMAND_ACK", 1)} <= kinds


# ---------------------------------------------------------------- signing


KEY = hashlib.sha256(b"shared secret").digest()


async def test_signed_link_works_both_ways(tmp_path):
    config = PeerConfig(heartbeat_period=0.1, signing_key=KEY, require_signing=True)
    async with linked(config, signing_key=KEY, require_signing=True,
                      signing_timestamp_file=tmp_path / "ts") as (vehicle, conn):
        await conn.set_mode("ALT_HOLD")
        assert vehicle.custom_mode == 2
        assert vehicle.rejected == 0
        assert conn.signing_counts["good"] > 0
        assert vehicle.of_type("COMMAND_LONG")[0].get_signed()
    assert int((tmp_path / "ts").read_text()) > 0


async def test_required_signing_rejects_and_counts_unsigned_frames():
    async with linked(PeerConfig(heartbeat_period=0.1, signing_key=KEY), signing_key=KEY,
                      require_signing=True) as (vehicle, conn):
        queue = conn.subscribe("STATUSTEXT")
        unsigned = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        vehicle.send_raw(unsigned.statustext_encode(6, b"unsigned").pack(unsigned))
        vehicle.mav.statustext_send(6, b"signed")
        assert (await asyncio.wait_for(queue.get(), 2)).text == "signed"
        assert conn.stats.signature_rejected == 1 and queue.empty()


async def test_wrongly_signed_frames_are_rejected_even_without_require():
    async with linked(PeerConfig(heartbeat_period=0.1, signing_key=KEY), signing_key=KEY) as (vehicle, conn):
        queue = conn.subscribe("STATUSTEXT")
        forger = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        forger.signing.secret_key, forger.signing.sign_outgoing = b"\x01" * 32, True
        forger.signing.timestamp = signing_now()
        vehicle.send_raw(forger.statustext_encode(6, b"forged").pack(forger))
        plain = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        vehicle.send_raw(plain.statustext_encode(6, b"unsigned ok").pack(plain))
        assert (await asyncio.wait_for(queue.get(), 2)).text == "unsigned ok"
        assert conn.stats.signature_rejected == 1


async def test_vehicle_requiring_signing_ignores_an_unsigned_agent():
    config = PeerConfig(heartbeat_period=0.1, signing_key=KEY, require_signing=True)
    async with linked(config) as (vehicle, conn):  # the agent has no key: vehicle frames still parse
        with pytest.raises(LinkError):
            await conn.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=0.05, retries=1)
        assert vehicle.rejected >= 2 and not vehicle.armed


def test_signing_timestamp_never_goes_backwards(tmp_path):
    store = SigningTimestampStore(tmp_path / "ts")
    before = signing_now()  # read first: the clock ticks (10 us) between two reads on a slow machine
    assert store.initial() >= before
    future = signing_now() + 10**9  # as if the clock had been set back after a run
    store.save(future)
    assert store.initial() > future


def test_corrupt_signing_timestamp_file(tmp_path):
    (tmp_path / "ts").write_text("garbage")
    with pytest.raises(UserError, match="expected a number"):
        SigningTimestampStore(tmp_path / "ts").initial()


def test_signing_key_sources(tmp_path):
    raw = bytes(range(32))
    (tmp_path / "raw.key").write_bytes(raw)
    (tmp_path / "hex.key").write_text(raw.hex() + "\n")
    assert load_signing_key(tmp_path / "raw.key") == raw
    assert load_signing_key(str(tmp_path / "hex.key")) == raw
    assert load_signing_key(raw.hex()) == raw
    assert load_signing_key("my passphrase") == hashlib.sha256(b"my passphrase").digest()
    (tmp_path / "short.key").write_bytes(b"abc")
    with pytest.raises(UserError, match="short.key: needs 32 raw bytes or 64 hex digits"):
        load_signing_key(tmp_path / "short.key")


async def test_require_signing_without_a_key_is_a_user_error():
    vehicle = ScriptedVehicle()
    port = await vehicle.start_tcp()
    try:
        with pytest.raises(UserError, match="no signing key"):
            await MavConnection.open(f"tcp:127.0.0.1:{port}", require_signing=True)
    finally:
        await vehicle.stop()


# ---------------------------------------------------------------- hostile input


async def test_random_and_mutated_frames_never_break_the_reader():
    import random

    rng = random.Random(5)
    async with linked() as (vehicle, conn):
        good = [bytes(m.pack(vehicle.mav)) for m in (
            vehicle.mav.heartbeat_encode(12, 3, 0x51, 19, 3),
            vehicle.mav.global_position_int_encode(1, 473977420, 85455940, 0, -2000, 0, 0, 0, 0),
            vehicle.mav.mission_request_encode(240, 191, 3, 0),
            vehicle.mav.statustext_encode(6, b"EKF3 IMU0 is using GPS"))]
        for i in range(5000):
            frame = bytearray(rng.choice(good))
            kind = i % 4
            if kind == 0:
                frame[rng.randrange(len(frame))] = rng.randrange(256)  # flip a byte
            elif kind == 1:
                frame = frame[: rng.randrange(1, len(frame))]  # cut short
            elif kind == 2:
                frame[1] = rng.randrange(256)  # wrong length
            else:
                frame = bytearray(rng.randbytes(rng.randrange(1, 60)))  # noise
            vehicle.send_raw(bytes(frame))
            if i % 200 == 0:
                await asyncio.sleep(0)
        queue = conn.subscribe("STATUSTEXT")
        vehicle.send_raw(bytes(300))  # complete any half frame a bogus length left pending
        for _ in range(3):
            vehicle.mav.statustext_send(6, b"still here")
        msg = await asyncio.wait_for(queue.get(), 3)
        assert msg.text == "still here"
        assert conn.stats.bad_frames > 1000


async def test_udpin_answers_the_vehicle_at_the_address_it_came_from():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    sock.close()
    conn = await MavConnection.open(f"udpin:127.0.0.1:{port}", heartbeat_rate=20)
    vehicle = ScriptedVehicle(PeerConfig(heartbeat_period=0.05))
    vehicle_port = await vehicle.start_udp()
    try:
        vehicle._addr = ("127.0.0.1", port)  # the vehicle sends first, as udpout does
        await conn.wait_heartbeat(2)
        assert await until(lambda: vehicle.of_type("HEARTBEAT"))
        await conn.set_mode("STABILIZE")
        assert vehicle.custom_mode == 0 and vehicle_port
    finally:
        await conn.close()
        await vehicle.stop()
