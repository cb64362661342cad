"""Sonar sweeps taken while real ArduSub turns: the ones the agent keeps are placed right.

A body-frame sweep needs the heading of its instant, interpolated between two ATTITUDE samples
at the 5 Hz the agent asks for. ``Telemetry.yaw_at`` keeps the sweeps of a steady turn and
refuses the rest; here SITL flies two corners with ATTITUDE at 50 Hz, the agent's telemetry is
fed one sample each fifth of a second, and each sample in between is the truth its
interpolation must meet.
"""
from __future__ import annotations

import math
import os

import pytest

from epsplus_agent.link import mavlink  # noqa: F401  (first: it makes pymavlink speak MAVLink 2)
from pymavlink import mavutil  # noqa: E402

from epsplus_agent.geometry import GeoFrame
from epsplus_agent.telemetry import Telemetry
from test_conformance_sitl import Client, Observations, _boot, _early_upload, _mission

CORNERS = [(6, 0), (6, 6), (0, 6)]  # north, east (m) from the start: two right-angle turns
TRUTH_HZ, AGENT_HZ = 50, 5          # ATTITUDE at 50 Hz as the truth; the agent asks for 5 Hz


def _fly(conn: str) -> list:
    """ATTITUDE messages of the vehicle flying CORNERS in AUTO, in order, from arming on."""
    c, obs = Client(conn), Observations()
    _early_upload(c, obs)
    _boot(c, obs)
    gp = c.wait(lambda m: m.get_type() == "GLOBAL_POSITION_INT", 5, "GLOBAL_POSITION_INT")
    mission = _mission(GeoFrame(gp.lat / 1e7, gp.lon / 1e7), (0.0, 0.0), (gp.lat, gp.lon), CORNERS)
    c.transfer(c.mav.mission_count_encode(1, 1, len(mission), 0), mission)
    c.command(mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 1e6 / TRUTH_HZ)
    c.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    start = len(c.log)
    c.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 3)
    c.wait(lambda m: m.get_type() == "MISSION_CURRENT" and m.mission_state == 5, 200, "mission complete")
    c.m.close()
    out = []
    for _t, m in c.log[start:]:
        if m.get_type() == "ATTITUDE" and (not out or m.time_boot_ms > out[-1].time_boot_ms):
            out.append(m)
    return out


def _agent_samples(attitude: list) -> list[int]:
    """Indices of the samples the agent would have had at its 5 Hz: the first at or after each
    fifth of a second (by the vehicle's clock, so a sample the link dropped moves nothing)."""
    picked, due = [], None
    for i, m in enumerate(attitude):
        if due is None or m.time_boot_ms >= due:
            picked.append(i)
            due = m.time_boot_ms + 1000 // AGENT_HZ
    return picked


@pytest.mark.sitl
def test_sweeps_kept_in_a_turn_on_real_ardusub_are_placed_within_a_degree(sitl_factory):
    attitude = _fly(sitl_factory().conn)
    gaps = sorted(b.time_boot_ms - a.time_boot_ms for a, b in zip(attitude, attitude[1:]))
    assert gaps and gaps[len(gaps) // 2] <= 1500 / TRUTH_HZ, "ATTITUDE did not come at the rate asked for"
    tel = Telemetry()
    placed = refused = 0
    errors = []
    picked = _agent_samples(attitude)
    for a, b in zip(picked, picked[1:]):
        tel.ingest(attitude[a])
        tel.ingest(attitude[b])  # the next of the agent's samples: the instants between can be placed
        for truth in attitude[a + 1:b]:
            if abs(math.degrees(truth.yawspeed)) <= tel.max_turn_rate_dps:
                continue  # not turning: placed before this change too
            yaw = tel.yaw_at(truth.time_boot_ms / 1000.0)
            if yaw is None:
                refused += 1
                continue
            placed += 1
            errors.append(abs((yaw - math.degrees(truth.yaw) + 180.0) % 360.0 - 180.0))
    assert placed + refused > 2 * TRUTH_HZ, "the vehicle hardly turned: nothing was measured"
    assert placed > (placed + refused) / 3, f"only {placed} of {placed + refused} turning instants placed"
    assert max(errors) < 1.0, f"a kept sweep's heading was {max(errors):.2f} deg off"
    if os.environ.get("SITL_REPORT"):
        print(f"turning instants placed {placed} of {placed + refused}; error max {max(errors):.2f}, "
              f"mean {sum(errors) / len(errors):.3f} deg")
