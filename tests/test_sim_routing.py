"""The emulator routes MAVLink as ArduPilot does: what an onboard agent sends on one port reaches a
ground station on another once that ground station has been heard from, and nobody else.

The same three-client script (``routing_support.route_check``) runs against the emulator and, marked
``sitl``, against real ArduSub SITL: the figures must agree.
"""
from __future__ import annotations

import pytest
from hypothesis import given, settings, strategies as st

from routing_support import AGENT, BROADCASTS, GCS, report, route_check
from epsplus_agent.world import map_from_text
from sim import BootConfig, EmulatorConfig
from sim.mavlink import decoder, encoder, mav, pack
from sim.process import EmulatorProcess
from sim.routing import Router

AUTOPILOT = (1, 1)


def arrived(source: tuple[int, int], msg):
    """``msg`` as the autopilot decodes it after ``source`` sent it: real MAVLink 2 bytes."""
    enc = encoder()
    enc.srcSystem, enc.srcComponent = source
    return decoder().parse_buffer(pack(enc, msg))[0]


def heartbeat(source=GCS):
    return arrived(source, mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))


def text(source=AGENT):
    return arrived(source, mav.MAVLink_statustext_message(6, b"hello"))


def command(target: tuple[int, int], source=GCS):
    return arrived(source, mav.MAVLink_command_long_message(*target, 512, 0, 0, 0, 0, 0, 0, 0, 0))


def test_a_link_is_routed_to_once_it_has_been_heard_from():
    r = Router(AUTOPILOT)
    assert r.heard("agent", text()) == []          # nobody else has spoken yet
    assert r.heard("gcs", heartbeat()) == ["agent"]  # the agent's link has: the heartbeat goes there
    assert r.heard("agent", text()) == ["gcs"]
    assert "silent" not in r.heard("agent", heartbeat(AGENT))


def test_nothing_goes_back_where_it_came_from_nor_to_the_senders_own_link():
    r = Router(AUTOPILOT)
    r.heard("a", heartbeat((240, 191)))
    r.heard("b", heartbeat((240, 191)))  # the same system seen on two links (a loop in the wiring)
    assert r.heard("a", heartbeat((240, 191))) == []


def test_addressed_messages_go_where_their_target_lives_and_never_elsewhere():
    r = Router(AUTOPILOT)
    r.heard("agent", heartbeat(AGENT))
    r.heard("gcs", heartbeat(GCS))
    r.heard("other", heartbeat((42, 1)))
    assert r.heard("gcs", command(AUTOPILOT)) == []                # for the autopilot alone
    assert r.heard("gcs", command(AGENT)) == ["agent"]             # for the agent: only its link
    assert r.heard("gcs", command((240, 0))) == ["agent"]          # any component of system 240
    assert r.heard("gcs", command((240, 99))) == ["agent"]         # another system: its link, whatever the component
    assert sorted(r.heard("gcs", command((0, 0)))) == ["agent", "other"]  # everyone
    manual = arrived(AGENT, mav.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0))
    assert r.heard("agent", manual) == []  # MANUAL_CONTROL's "target" is a target: not forwarded (as SITL)


def test_our_own_frames_coming_back_teach_nothing_and_a_closed_link_is_forgotten():
    r = Router(AUTOPILOT)
    r.heard("loop", heartbeat(AUTOPILOT))
    assert r.heard("agent", text()) == []
    r.heard("gcs", heartbeat())
    r.forget("gcs")
    assert r.heard("agent", text()) == []


_arrival = st.tuples(st.sampled_from("abcd"), st.sampled_from([AGENT, GCS, (42, 1), (0, 0), AUTOPILOT]),
                     st.sampled_from(["heartbeat", "text", "to_autopilot", "to_agent", "to_all"]))


@settings(max_examples=60, deadline=None)
@given(st.lists(_arrival, max_size=30))
def test_forwarding_never_reaches_the_incoming_link_nor_one_never_heard_from(arrivals):
    r = Router(AUTOPILOT)
    build = {"heartbeat": heartbeat, "text": text, "to_autopilot": lambda s: command(AUTOPILOT, s),
             "to_agent": lambda s: command(AGENT, s), "to_all": lambda s: command((0, 0), s)}
    heard: set[str] = set()
    for link, source, kind in arrivals:
        out = r.heard(link, build[kind](source))
        assert link not in out
        assert set(out) <= heard
        assert len(out) == len(set(out))
        if source == AUTOPILOT:
            assert out == []
        else:
            heard.add(link)
        if kind == "to_autopilot":
            assert out == []


def _assert_routed_like_ardupilot(clients) -> None:
    agent, gcs, silent = clients["agent"], clients["gcs"], clients["silent"]
    for kind in BROADCASTS:
        assert agent.sent[kind] == 18
        assert gcs.heard_from(AGENT)[kind] == agent.sent[kind], (kind, report(clients))
    assert gcs.heard_from(AGENT)["MANUAL_CONTROL"] == 0 and gcs.heard_from(AGENT)["COMMAND_LONG"] == 0
    assert gcs.first_text == "agent says k=0"  # from the first word after the hello: nothing lost at the start
    assert silent.heard_from(AGENT) == {}
    assert silent.heard_from(AUTOPILOT)["HEARTBEAT"] > 0  # it is connected: the vehicle's own it gets
    assert agent.heard_from(GCS)["HEARTBEAT"] >= 7  # and back: the ground station's heartbeats


@pytest.mark.slow
def test_the_emulator_forwards_the_agents_broadcasts_to_a_ground_station_on_its_second_port():
    emu = EmulatorProcess(EmulatorConfig(world=map_from_text("....\n....\n"), boot=BootConfig.instant()))
    first, second = emu.start(["tcp:127.0.0.1:0", "tcp:127.0.0.1:0"])
    try:
        clients = route_check(first, second, second)
    finally:
        emu.stop()
    print(report(clients))
    _assert_routed_like_ardupilot(clients)


@pytest.mark.sitl
def test_ardusub_sitl_forwards_them_the_same_way(sitl):
    # SITL's TCP ports take one client each: the silent one gets the third (SERIAL2)
    clients = route_check(sitl.conn, sitl.conn2, f"tcp:127.0.0.1:{sitl.port + 3}")
    print(report(clients))
    _assert_routed_like_ardupilot(clients)
