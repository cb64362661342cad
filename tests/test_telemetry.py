"""Telemetry readers: sweeps placed at their own instant, refused while turning; bad fields dropped."""
import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from epsplus_agent.telemetry import Telemetry

MAV = mavlink.MAVLink(None)


def attitude(t_ms, yaw_deg, rate_dps=0.0):
    return mavlink.MAVLink_attitude_message(t_ms, 0, 0, math.radians(yaw_deg), 0, 0, math.radians(rate_dps))


def local(t_ms, north, east):
    return mavlink.MAVLink_local_position_ned_message(t_ms, north, east, 2.0, 0.0, 0.0, 0.0)


def sweep(t_s, dist_cm=300):
    return mavlink.MAVLink_obstacle_distance_message(int(t_s * 1e6), 0, [dist_cm] * 72, 5, 20, 500, 0, 0,
                                                     mavlink.MAV_FRAME_BODY_FRD)


def test_sweep_is_placed_at_the_pose_and_heading_of_its_instant():
    tel = Telemetry()
    for msg in (local(0, 0, 0), attitude(0, 90)):
        tel.ingest(msg)
    readings = tel.ingest(sweep(0.5))
    assert not tel.placeable(readings[0])  # its pose has not arrived yet
    for msg in (local(1000, 1.0, 0.0), attitude(1000, 90)):
        tel.ingest(msg)
    pose, bearing = tel.place(readings[0])
    assert abs(pose.north - 0.5) < 1e-9 and bearing == 90.0


def test_a_sweep_from_before_the_first_position_is_placed_only_if_the_vehicle_was_at_rest():
    """An agent restarted in flight hears a sweep older than the first position it is given:
    that position is where the vehicle is now, not where it swept."""
    for vn, placed in ((0.33, False), (0.0, True)):
        tel = Telemetry()
        tel.ingest(attitude(0, 90))
        readings = tel.ingest(sweep(1.0))
        for msg in (mavlink.MAVLink_local_position_ned_message(2000, 3.0, 0.0, 2.0, vn, 0.0, 0.0),
                    attitude(2000, 90), local(2250, 3.0 + vn / 4, 0.0), attitude(2250, 90)):
            tel.ingest(msg)
        assert tel.placeable(readings[0])
        assert (tel.place(readings[0]) is not None) == placed


def test_sweep_during_a_turn_is_refused():
    tel = Telemetry()
    for msg in (local(0, 0, 0), attitude(0, 0), local(1000, 0, 0), attitude(1000, 40)):
        tel.ingest(msg)  # a 40 degree turn between two samples that both report no yaw rate
    readings = tel.ingest(sweep(0.5))
    assert tel.place(readings[0]) is None
    assert tel.dropped["sweep taken while turning"] == 1


def test_a_sweep_in_a_steady_turn_is_placed_at_the_heading_between_the_samples():
    """A vehicle turning at a steady rate (both samples report it, and the heading moved by just
    that much) has a known heading between them: those sweeps are kept (on paper scenario 2,
    dropping them lost about one in six of all sweeps, the ones around every corner). A turn that
    starts or stops between the samples is not steady, and its sweeps are refused."""
    tel = Telemetry()
    for msg in (local(0, 0, 0), attitude(0, 10, 45), local(200, 0, 0), attitude(200, 19, 45)):
        tel.ingest(msg)
    readings = tel.ingest(sweep(0.1))
    _pose, bearing = tel.place(readings[0])
    assert abs(bearing - (14.5 + readings[0].bearing_deg) % 360) < 1e-6
    assert not tel.dropped["sweep taken while turning"]
    for start in (attitude(1000, 0, 0), attitude(1000, 0, 45)):
        tel = Telemetry()
        end = attitude(1200, 5, 45) if start.yawspeed == 0 else attitude(1200, 30, 45)
        for msg in (local(1000, 0, 0), start, local(1200, 0, 0), end):
            tel.ingest(msg)  # a turn begun between the samples; a heading that moved more than the rate says
        readings = tel.ingest(sweep(1.1))
        assert tel.place(readings[0]) is None
        assert tel.dropped["sweep taken while turning"] == 1


def test_non_finite_position_and_impossible_battery_are_dropped():
    tel = Telemetry()
    tel.ingest(local(0, float("nan"), 0.0))
    bad = mavlink.MAVLink_battery_status_message(0, 0, 0, 0, [15000] + [65535] * 9, 100, 10, 10, 140)
    tel.ingest(bad)
    assert tel.pose is None and tel.battery is None
    assert tel.dropped["local_position_ned: non-finite position"] == 1
    assert tel.dropped["battery_status: remaining outside 0..100 %"] == 1
