"""Ground stations and an onboard agent as plain pymavlink clients, to see what an autopilot routes.

:func:`route_check` connects three clients to a vehicle, each in its own thread:

* ``agent`` (240/191, an onboard computer) on the first port: a NAMED_VALUE_INT hello every half
  second until the ground station hears one (so the autopilot has learnt both links; under load that
  can take seconds), then ``rounds`` half-second rounds of heartbeats, STATUSTEXT and
  NAMED_VALUE_FLOAT (broadcasts), plus MANUAL_CONTROL and a COMMAND_LONG addressed to the autopilot
  (1/1) every other round;
* ``gcs`` (255/190) on the second port: a ground station that sends its heartbeat at 1 Hz;
* ``silent`` (254/190) on ``third`` (the second port again on the emulator, whose TCP ports take
  any number of clients; SITL's take one each, so there its third port): connected, reading, never
  sending.

All three stop talking when the agent has said its last word and listen ``DRAIN_S`` more.
It returns what each sent and what each received from each other (counts by message type), so a
test can say, for SITL and for the emulator alike, what was forwarded where.
"""
from __future__ import annotations

import os
import threading
import time
from collections import Counter
from dataclasses import dataclass, field

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

AGENT, GCS, SILENT = (240, 191), (255, 190), (254, 190)
BROADCASTS = ("HEARTBEAT", "STATUSTEXT", "NAMED_VALUE_FLOAT")
DRAIN_S = 3.0  # listening after the last word: generous against a loaded machine, cheap otherwise
GIVE_UP_S = 60.0  # a vehicle that never routes: the test fails on the counts instead of hanging


@dataclass
class Client:
    ids: tuple[int, int]
    conn: str
    sent: Counter = field(default_factory=Counter)
    heard: dict = field(default_factory=dict)  # (sysid, compid) -> Counter of message types
    first_text: str = ""
    turns: int = 0  # half-second turns taken so far

    def heard_from(self, ids: tuple[int, int]) -> Counter:
        return self.heard.get(ids, Counter())


def _open(conn: str, ids: tuple[int, int]):
    m = mavutil.mavlink_connection(conn, source_system=ids[0], source_component=ids[1], autoreconnect=False)
    m.mav.robust_parsing = True
    return m


@dataclass
class _Session:
    """What the three threads agree on instead of the wall clock: under load the autopilot may take
    seconds to read a link, so "one second in" is no proof that it has learnt where the ground station is."""
    rounds: int
    routed: threading.Event = field(default_factory=threading.Event)  # the gcs has heard the agent
    done: threading.Event = field(default_factory=threading.Event)  # the agent has said its last word


def _read(m, client: Client, until: float, session: _Session) -> None:
    while time.monotonic() < until:
        msg = m.recv_match(blocking=True, timeout=0.05)
        if msg is None or msg.get_type() == "BAD_DATA":
            continue
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        client.heard.setdefault(src, Counter())[msg.get_type()] += 1
        if src == AGENT and client.ids == GCS:
            session.routed.set()
        if src == AGENT and msg.get_type() == "STATUSTEXT" and not client.first_text:
            client.first_text = msg.text


def _run(client: Client, session: _Session, start: threading.Barrier, talk) -> None:
    """Talk every half second until the agent is done, then only listen for ``DRAIN_S`` more: what
    was sent last is still on its way through the autopilot when the talking stops."""
    m = _open(client.conn, client.ids)
    try:
        start.wait(30)
        give_up = time.monotonic() + GIVE_UP_S
        next_talk = time.monotonic()
        while not session.done.is_set() and time.monotonic() < give_up:
            if time.monotonic() >= next_talk:
                if talk is not None:
                    talk(m, client, session)
                next_talk += 0.5
            _read(m, client, next_talk, session)
        _read(m, client, time.monotonic() + DRAIN_S, session)
    finally:
        m.close()


def _send(m, client: Client, msg) -> None:
    m.mav.send(msg)
    client.sent[msg.get_type()] += 1


def _agent_talk(m, client: Client, session: _Session) -> None:
    """A NAMED_VALUE_INT hello until the ground station hears one, then ``rounds`` of 2 Hz broadcasts
    and 1 Hz addressed messages, counted."""
    mav = m.mav
    if not session.routed.is_set():
        _send(m, client, mav.named_value_int_encode(0, b"HELLO", 0))
        return
    k = client.sent["HEARTBEAT"]
    _send(m, client, mav.heartbeat_encode(mavutil.mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                          mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavutil.mavlink.MAV_STATE_ACTIVE))
    _send(m, client, mav.statustext_encode(mavutil.mavlink.MAV_SEVERITY_INFO, f"agent says k={k}".encode()))
    _send(m, client, mav.named_value_float_encode(k * 500, b"COV_PCT", float(k)))
    if k % 2 == 0:
        _send(m, client, mav.manual_control_encode(1, 0, 0, 500, 0, 0))
        _send(m, client, mav.command_long_encode(1, 1, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                                 mavutil.mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, 0, 0, 0, 0, 0, 0))
    if k + 1 >= session.rounds:
        session.done.set()


def _gcs_talk(m, client: Client, session: _Session) -> None:
    client.turns += 1
    if client.turns % 2 == 1:
        _send(m, client, m.mav.heartbeat_encode(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID,
                                                0, 0, mavutil.mavlink.MAV_STATE_ACTIVE))


def route_check(first: str, second: str, third: str | None = None, rounds: int = 18) -> dict[str, Client]:
    """Run the three clients at once; returns them by name with what they sent and heard."""
    clients = {"agent": Client(AGENT, first), "gcs": Client(GCS, second), "silent": Client(SILENT, third or second)}
    talks = {"agent": _agent_talk, "gcs": _gcs_talk, "silent": None}
    session, start = _Session(rounds), threading.Barrier(len(clients))
    threads = [threading.Thread(target=_run, args=(c, session, start, talks[name]), daemon=True)
               for name, c in clients.items()]
    for t in threads:
        t.start()
    for t in threads:
        t.join(GIVE_UP_S + DRAIN_S + 40)
    return clients


def report(clients: dict[str, Client]) -> str:
    """The lines a person reads: who sent what, who heard what from whom."""
    lines = [f"agent 240/191 sent {dict(clients['agent'].sent)}"]
    for name in ("gcs", "silent"):
        c = clients[name]
        lines.append(f"{name} {c.ids[0]}/{c.ids[1]} heard from 240/191: {dict(c.heard_from(AGENT))}"
                     f"  (first text {c.first_text!r}); from the autopilot 1/1: "
                     f"{c.heard_from((1, 1)).get('HEARTBEAT', 0)} heartbeats")
    lines.append(f"agent heard from the ground station 255/190: {dict(clients['agent'].heard_from(GCS))}"
                 f" (it sent {dict(clients['gcs'].sent)})")
    return "\n".join(lines)


if __name__ == "__main__":  # python3 tests/routing_support.py tcp:127.0.0.1:5760 tcp:127.0.0.1:5762 [THIRD]
    import sys

    print(report(route_check(*sys.argv[1:4])))
