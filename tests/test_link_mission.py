"""The mission micro-service client against a scripted ArduSub-like vehicle over loopback sockets."""

from __future__ import annotations

import asyncio
import contextlib
import math
from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from epsplus_agent import lockstep
from epsplus_agent.errors import UserError
from epsplus_agent.link import MavConnection, MissionClient, MissionError, MissionItem, MissionTiming, mavlink
from epsplus_agent.link.ardupilot_items import stored as ardupilot_stored
from epsplus_agent.link.mission_items import as_sent, mission_difference
from test_link_peer import LossyUdpProxy, PeerConfig, ScriptedVehicle

# Fast tests compress time: every protocol timeout, re-request interval and jitter is multiplied
# by SCALE, so the ratios that matter (jitter vs. timeouts) are those of the real protocol.
SCALE = 0.04
FAST = MissionTiming().scaled(SCALE)
WAYPOINT, SPEED = mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_DO_CHANGE_SPEED
REL_INT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def mission(n: int, offset: int = 0) -> list[MissionItem]:
    """Home placeholder, then waypoints under water, with a speed change every tenth item."""
    items = [MissionItem(0, 0, WAYPOINT)]
    for seq in range(1, n):
        if seq % 10 == 5:
            items.append(MissionItem(seq, mavlink.MAV_FRAME_MISSION, SPEED, param1=1, param2=0.4 + seq / 1000,
                                     param3=-1))
        else:
            items.append(MissionItem(seq, REL_INT, WAYPOINT, x=473977420 + 17 * seq + offset,
                                     y=85455940 - 13 * seq, z=-2.0 - (seq % 3) / 2))
    return items


def peer_config(**kw) -> PeerConfig:
    base = dict(rerequest=1.0 * SCALE, cancel_after=8.0 * SCALE, heartbeat_period=0.2)
    base.update(kw)
    return PeerConfig(**base)


@contextlib.asynccontextmanager
async def tcp_link(config: PeerConfig | None = None, timing: MissionTiming = FAST, **client_kw):
    vehicle = ScriptedVehicle(config or peer_config())
    port = await vehicle.start_tcp()
    conn = await MavConnection.open(f"tcp:127.0.0.1:{port}")
    try:
        await conn.wait_heartbeat(3)
        yield vehicle, MissionClient(conn, timing=timing, **client_kw)
    finally:
        await conn.close()
        await vehicle.stop()


@contextlib.asynccontextmanager
async def lossy_link(loss: float, seed: int, dup: float = 0.05, jitter: float = 0.2 * SCALE):
    vehicle = ScriptedVehicle(peer_config())
    proxy = LossyUdpProxy(await vehicle.start_udp(), loss=loss, dup=dup, jitter=jitter, seed=seed)
    conn = await MavConnection.open(f"udpout:127.0.0.1:{await proxy.start()}")
    try:
        await conn.wait_heartbeat(5)
        yield vehicle, MissionClient(conn, timing=FAST), proxy
    finally:
        await conn.close()
        proxy.close()
        await vehicle.stop()


def stored(vehicle: ScriptedVehicle) -> list[MissionItem]:
    return [MissionItem(**item) for item in vehicle.mission]


def as_stored(items: list[MissionItem]) -> list[MissionItem]:
    """What an ArduPilot vehicle reads back for ``items`` (see ardupilot_items)."""
    return [ardupilot_stored(i) for i in items]


# ---------------------------------------------------------------- MissionItem


items_strategy = st.builds(
    MissionItem, seq=st.integers(0, 65535), frame=st.sampled_from([0, 2, 3, 5, 6, 1]),
    command=st.sampled_from([16, 178, 21]), current=st.integers(0, 1), autocontinue=st.integers(0, 1),
    param1=st.floats(-1e4, 1e4, width=32), param2=st.floats(-1e4, 1e4, width=32),
    param3=st.floats(width=32, allow_infinity=False), param4=st.floats(-360, 360, width=32),
    x=st.integers(-900000000, 900000000), y=st.integers(-1800000000, 1800000000),
    z=st.floats(-1e4, 1e4, width=32), mission_type=st.integers(0, 2))


@settings(max_examples=200, deadline=None)
@given(items_strategy)
def test_item_survives_mission_item_int_encoding(item):
    mav = mavlink.MAVLink(None, 240, 191)
    wire = mav.decode(bytearray(item.to_int_msg(mav, 1, 1).pack(mav)))
    assert MissionItem.from_msg(wire) == item


@settings(max_examples=200, deadline=None)
@given(items_strategy)
def test_item_survives_legacy_mission_item_within_float_precision(item):
    mav = mavlink.MAVLink(None, 240, 191)
    wire = mav.decode(bytearray(item.to_legacy_msg(mav, 1, 1).pack(mav)))
    back = MissionItem.from_msg(wire)
    assert isinstance(back.x, float)
    assert back == item  # floats compare with float32 tolerance against the exact ints


def test_integer_coordinates_compare_exactly_floats_with_tolerance():
    a = MissionItem(1, REL_INT, WAYPOINT, x=473977420, y=85455940, z=-2.0)
    assert a != MissionItem(1, REL_INT, WAYPOINT, x=473977421, y=85455940, z=-2.0)  # 1 cm off: different
    assert a == MissionItem(1, REL_INT, WAYPOINT, x=47.397742, y=8.545594, z=-2.0)
    assert a != MissionItem(1, REL_INT, WAYPOINT, x=47.3978, y=8.545594, z=-2.0)
    assert MissionItem(1, 2, SPEED, param3=math.nan) == MissionItem(1, 2, SPEED, param3=math.nan)


def test_read_back_accepts_exactly_what_ardupilot_stores():
    """Frame 6 -> 3, a DO item's frame 0 and x = y = 0, altitude in whole cm, hold in whole s."""
    sent = mission(7)
    sent[2] = replace(sent[2], param1=2.7, param2=1.5, z=-2.345)
    stored = [MissionItem(0, 0, WAYPOINT, x=1, y=2, z=3)] + [ardupilot_stored(i) for i in sent[1:]]
    assert mission_difference(sent, stored) is None
    assert (stored[2].frame, stored[2].param1, stored[2].param2) == (3, 2.0, 0.0)
    # altitudes as SITL read them back (float32 arithmetic, whole cm, truncated)
    for sent_z, back in ((-2.345, -2.34), (-4.85, -4.85), (-2.11, -2.10), (-2.35, -2.34), (-2.0, -2.0)):
        assert abs(ardupilot_stored(replace(sent[2], z=sent_z)).z - back) < 1e-6
    assert (stored[5].frame, stored[5].x, stored[5].y, stored[5].param2) == (0, 0, 0, sent[5].param2)
    assert "item 0" in mission_difference(sent, stored, home_item=False)
    assert mission_difference(sent, stored[:3]) == "vehicle holds 3 items, 7 were sent"
    # anything else is a mission the vehicle does not hold as sent
    verbatim = stored[:5] + [sent[5]] + stored[6:]
    assert mission_difference(sent, verbatim) == "item 5: frame 2, expected 0"
    moved = stored[:2] + [replace(stored[2], x=stored[2].x + 1)] + stored[3:]
    assert mission_difference(sent, moved).startswith("item 2: position")
    deeper = stored[:3] + [replace(stored[3], z=stored[3].z - 0.01)] + stored[4:]
    assert mission_difference(sent, deeper).startswith("item 3: z")
    slower = stored[:5] + [replace(stored[5], param2=stored[5].param2 + 0.1)] + stored[6:]
    assert mission_difference(sent, slower).startswith("item 5: param2")
    assert mission_difference(sent, sent, normalise=as_sent) is None


# ---------------------------------------------------------------- transfers


@pytest.mark.parametrize("request_kind", ["legacy", "int"])
async def test_upload_answers_both_request_kinds_with_mission_item_int(request_kind):
    async with tcp_link(peer_config(request_kind=request_kind)) as (vehicle, client):
        await client.upload(mission(20))
        assert stored(vehicle) == as_stored(mission(20))
        assert not vehicle.of_type("MISSION_ITEM")
        assert {m.seq for m in vehicle.of_type("MISSION_ITEM_INT")} == set(range(20))


async def test_download_returns_the_mission():
    async with tcp_link() as (vehicle, client):
        await client.upload(mission(12))
        assert await client.download() == as_stored(mission(12))


async def test_download_accepts_legacy_items_and_switches_to_legacy_requests():
    async with tcp_link(peer_config(legacy_items=True)) as (vehicle, client):
        await client.upload(mission(8))
        got = await client.download()
        assert got == as_stored(mission(8)) and all(isinstance(i.x, float) for i in got)
        assert vehicle.of_type("MISSION_REQUEST")  # it asked the legacy way once it saw legacy answers


async def test_download_falls_back_to_legacy_requests_when_int_ones_go_unanswered():
    async with tcp_link(peer_config(ignore_int_requests=True)) as (vehicle, client):
        vehicle.mission = [dict(vars(i)) for i in mission(5)]
        assert await client.download() == mission(5)


async def test_vehicle_replacing_item_zero_with_home_still_verifies():
    async with tcp_link(peer_config(home=(473977000, 85455000, 0.0))) as (vehicle, client):
        await client.upload(mission(6))
        assert (await client.download())[0].x == 473977000


async def test_refusal_names_the_mission_result():
    config = peer_config(refuse=mavlink.MAV_MISSION_UNSUPPORTED_FRAME)
    async with tcp_link(config) as (vehicle, client):
        with pytest.raises(MissionError) as err:
            await client.upload(mission(5))
        assert str(err.value) == "vehicle refused mission: MAV_MISSION_UNSUPPORTED_FRAME"
        assert isinstance(err.value, UserError)
        assert len(vehicle.of_type("MISSION_COUNT")) == 1  # a refusal is final, not retried


async def test_a_silent_partial_upload_is_never_believed():
    async with tcp_link(peer_config(keep_only=7)) as (vehicle, client):
        with pytest.raises(MissionError, match="failed after 3 attempts: read-back differs: "
                                               "vehicle holds 7 items, 10 were sent"):
            await client.upload(mission(10))
        assert client.stats.verify_mismatches == 3


async def test_a_read_back_from_an_item_on_asks_only_for_those_yet_catches_what_differs():
    # a mission taking over in flight is padded up to the vehicle's item number: the padding is
    # never flown, so only the count and the items from the first flown one are read back
    async with tcp_link() as (vehicle, client):
        await client.upload(mission(30), verify_from=20)
        assert stored(vehicle) == as_stored(mission(30))
        asked = [m.seq for m in vehicle.of_type("MISSION_REQUEST_INT")]
        assert asked == list(range(20, 30))

        async def tamper():  # the vehicle stores something else than it acknowledged
            vehicle.mission[25] = dict(vehicle.mission[25], x=vehicle.mission[25]["x"] + 1000)

        with pytest.raises(MissionError, match="read-back differs: item 25: position"):
            await client.upload(mission(30), tamper, verify_from=20)
    async with tcp_link(peer_config(keep_only=25)) as (vehicle, client):
        with pytest.raises(MissionError, match="vehicle holds 25 items, 30 were sent"):
            await client.upload(mission(30), verify_from=20)


async def test_a_vehicle_that_stops_answering_ends_with_a_clear_error():
    async with tcp_link() as (vehicle, client):
        vehicle._on_mission_count = lambda msg: None
        with pytest.raises(MissionError, match="vehicle stopped requesting items"):
            await client.upload(mission(3))


async def test_upload_recovers_when_the_vehicle_cancels_midway():
    async with tcp_link() as (vehicle, client):
        original = vehicle._receive_item
        cancelled = []

        def cancel_once(msg, x, y):
            if msg.seq == 4 and not cancelled:
                cancelled.append(msg.seq)
                rx, vehicle._rx = vehicle._rx, None
                vehicle._ack(rx["msg"], mavlink.MAV_MISSION_OPERATION_CANCELLED)
                return
            original(msg, x, y)

        vehicle._receive_item = cancel_once
        await client.upload(mission(10))
        assert cancelled and stored(vehicle) == as_stored(mission(10))


async def test_items_must_be_numbered_in_order():
    async with tcp_link() as (vehicle, client):
        items = mission(3)
        with pytest.raises(MissionError, match="item 1 has seq 2"):
            await client.upload([items[0], items[2]])


async def test_clear_and_set_current():
    async with tcp_link() as (vehicle, client):
        await client.upload(mission(6))
        await client.set_current(3)
        assert vehicle.current == 3
        vehicle._on_mission_set_current = lambda msg: None  # an autopilot that only knows the command
        await client.set_current(4)
        assert vehicle.current == 4
        assert vehicle.of_type("COMMAND_LONG")[-1].command == mavlink.MAV_CMD_DO_SET_MISSION_CURRENT
        await client.clear()
        assert vehicle.mission == []


async def test_empty_upload_clears():
    async with tcp_link() as (vehicle, client):
        await client.upload(mission(4))
        await client.upload([])
        assert vehicle.mission == []


# ---------------------------------------------------------------- lossy links


async def _transfers(loss: float, seed: int, rounds: int, n_items: int, window: int = 1) -> tuple[int, int]:
    """Upload (verified by read-back) and download again, `rounds` times; returns (tried, good)."""
    tried = good = 0
    async with lossy_link(loss, seed) as (vehicle, client, proxy):
        client.download_window = window
        for r in range(rounds):
            items = mission(n_items, offset=1000 * (seed * rounds + r))
            tried += 2
            try:
                await client.upload(items)
                good += stored(vehicle) == as_stored(items)
                good += await client.download() == as_stored(items)
            except MissionError:
                pass
    return tried, good


LOSSY_RESULTS: dict[float, tuple[int, int]] = {}


@pytest.mark.parametrize("loss, links, rounds", [(0.1, 3, 1), (0.3, 10, 1)])
def test_transfers_survive_loss_duplicates_reordering_and_jitter(loss, links, rounds):
    """Each link: 30 % (or 10 %) loss each way, 5 % duplicates, 0..200 ms (scaled) jitter that
    reorders. Each round is an upload (itself verified by the client's read-back) and a download,
    both checked here against the original: 2 transfers per round. Ten links run concurrently, in
    lock-step time: on the wall clock, with the timeouts scaled down, the event loop's own latency
    under load exhausted a transfer's retries now and then (18/20 once in a clean-clone CI run).
    The 50-transfer figure at 30 % is tests/test_reliability_lossy.py's."""

    async def all_links():
        return await asyncio.gather(*(_transfers(loss, seed, rounds, 100) for seed in range(links)))

    results = lockstep.run(all_links())
    tried, good = sum(r[0] for r in results), sum(r[1] for r in results)
    LOSSY_RESULTS[loss] = (tried, good)
    print(f"loss {loss:.0%}: {good}/{tried} transfers of 100 items verified")
    assert good == tried
    assert tried >= (20 if loss >= 0.3 else 6)


def test_downloads_with_four_requests_out_at_once_survive_the_same_links():
    """Items that come out of order, twice, or not at all, while four requests are out at once
    (``MissionClient(download_window=4)``): 30 % loss each way, five links, every read-back and
    download checked against the original."""

    async def all_links():
        return await asyncio.gather(*(_transfers(0.3, seed, 1, 100, window=4) for seed in range(5)))

    results = lockstep.run(all_links())
    assert [r[1] for r in results] == [r[0] for r in results] == [2] * 5
