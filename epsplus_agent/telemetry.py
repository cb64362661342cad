"""Telemetry readers: MAVLink messages in, validated pose / range / battery readings out.

The vehicle's messages are checked before anything acts on them: a NaN position, a range
outside the sensor's limits or a negative battery percentage is dropped and counted, never
fed to the planner. Positions are kept relative to the dock (the planner's origin), and a
short pose history lets a sonar sweep be placed where the vehicle was when it was taken.
"""
from __future__ import annotations

import bisect
import math
from collections import Counter, deque
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .geometry import GeoFrame

# DISTANCE_SENSOR orientations that lie in the horizontal plane, as yaw offsets in degrees.
_HORIZONTAL = {getattr(mavlink, f"MAV_SENSOR_ROTATION_YAW_{a}"): float(a) for a in range(45, 360, 45)}
_HORIZONTAL[mavlink.MAV_SENSOR_ROTATION_NONE] = 0.0
_DOWNWARD = mavlink.MAV_SENSOR_ROTATION_PITCH_270
HELD_M = 0.05  # how far the vehicle may have moved for its first known pose to stand for an earlier reading
_HEADING_SLACK_DEG = 1.0  # a heading interpolated between two ATTITUDE samples is trusted to this


@dataclass(frozen=True)
class Pose:
    t: float          # vehicle time, s since boot
    north: float      # metres from the dock
    east: float
    depth: float      # metres below the surface (positive down)
    speed: float = 0.0  # horizontal, m/s


@dataclass(frozen=True)
class RangeReading:
    t: float
    bearing_deg: float  # compass bearing of the beam (relative to the heading if ``relative``)
    distance_m: float   # echo distance, or max_m when nothing was seen
    max_m: float
    relative: bool = False  # body-frame beam: add the vehicle's yaw at time ``t``


@dataclass(frozen=True)
class BatteryReading:
    t: float
    remaining_pct: float | None
    consumed_j: float | None
    voltage_v: float | None
    current_a: float | None


def _finite(*values: float) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)


@dataclass
class Telemetry:
    """Latest validated state of the vehicle, fed one MAVLink message at a time."""

    geo: GeoFrame | None = None             # the dock's lat/lon, for GLOBAL_POSITION_INT
    dock_ned: tuple[float, float] | None = None  # LOCAL_POSITION_NED of the dock
    max_age_s: float = 2.0
    max_turn_rate_dps: float = 3.0  # body-frame sweeps taken while turning faster are not used
    yaw_deg: float | None = None
    battery: BatteryReading | None = None
    altitude_m: float | None = None         # downward rangefinder: height above the bottom
    mission_seq: int | None = None          # MISSION_CURRENT: the item the vehicle is flying
    mission_state: int | None = None        # MISSION_CURRENT: MISSION_STATE_* (MAVLink 2 extension)
    dropped: Counter = field(default_factory=Counter)
    _poses: deque = field(default_factory=lambda: deque(maxlen=64))
    _yaws: deque = field(default_factory=lambda: deque(maxlen=64))
    _local_seen: bool = False

    # -- ingest ---------------------------------------------------------------------------
    def ingest(self, msg) -> list[RangeReading]:
        """Update state from one message; returns any range readings it carried."""
        handler = getattr(self, f"_on_{msg.get_type().lower()}", None)
        return handler(msg) or [] if handler else []

    def _drop(self, why: str) -> None:
        self.dropped[why] += 1

    def _on_attitude(self, msg) -> None:
        if not _finite(msg.yaw):
            return self._drop("attitude: non-finite yaw")
        self.yaw_deg = math.degrees(msg.yaw) % 360.0
        t = msg.time_boot_ms / 1000.0
        rate = math.degrees(msg.yawspeed) if _finite(msg.yawspeed) else 0.0
        if not self._yaws or t > self._yaws[-1][0]:
            self._yaws.append((t, self.yaw_deg, rate))

    def _on_local_position_ned(self, msg) -> None:
        if not _finite(msg.x, msg.y, msg.z):
            return self._drop("local_position_ned: non-finite position")
        if self.dock_ned is None:
            self.dock_ned = (msg.x, msg.y)
        self._local_seen = True
        speed = math.hypot(msg.vx, msg.vy) if _finite(msg.vx, msg.vy) else 0.0
        self._add_pose(Pose(msg.time_boot_ms / 1000.0, msg.x - self.dock_ned[0], msg.y - self.dock_ned[1], msg.z, speed))

    def _on_global_position_int(self, msg) -> None:
        lat, lon = msg.lat * 1e-7, msg.lon * 1e-7
        if not (_finite(lat, lon) and -90 <= lat <= 90 and -180 <= lon <= 180):
            return self._drop("global_position_int: position out of range")
        if self.geo is None:
            self.geo = GeoFrame(lat, lon)
        if self._local_seen:
            return None  # LOCAL_POSITION_NED is finer and arrives faster; use it once we have it
        north, east = self.geo.to_local(lat, lon)
        speed = math.hypot(msg.vx, msg.vy) / 100.0
        self._add_pose(Pose(msg.time_boot_ms / 1000.0, north, east, -msg.relative_alt / 1000.0, speed))
        return None

    def _on_battery_status(self, msg) -> None:
        pct = None if msg.battery_remaining == -1 else float(msg.battery_remaining)
        if pct is not None and not 0.0 <= pct <= 100.0:
            return self._drop("battery_status: remaining outside 0..100 %")
        consumed = None if msg.energy_consumed == -1 else msg.energy_consumed * 100.0  # hJ -> J
        if consumed is not None and consumed < 0:
            return self._drop("battery_status: negative energy consumed")
        volts = None if msg.voltages[0] == 65535 else msg.voltages[0] / 1000.0
        amps = None if msg.current_battery == -1 else msg.current_battery / 100.0
        self.battery = BatteryReading(self._now(), pct, consumed, volts, amps)
        return None

    def _on_sys_status(self, msg) -> None:
        if self.battery is not None and self.battery.consumed_j is not None:
            return None  # BATTERY_STATUS is richer; SYS_STATUS is only the fallback
        pct = None if msg.battery_remaining == -1 else float(msg.battery_remaining)
        if pct is not None and not 0.0 <= pct <= 100.0:
            return self._drop("sys_status: remaining outside 0..100 %")
        volts = None if msg.voltage_battery == 65535 else msg.voltage_battery / 1000.0
        amps = None if msg.current_battery == -1 else msg.current_battery / 100.0
        self.battery = BatteryReading(self._now(), pct, None, volts, amps)
        return None

    def _on_mission_current(self, msg) -> None:
        self.mission_seq = int(msg.seq)
        self.mission_state = getattr(msg, "mission_state", None) or None

    def _on_mission_item_reached(self, msg) -> None:
        # the vehicle moves on at once; MISSION_CURRENT says so only at its next report
        if self.mission_seq is None or msg.seq >= self.mission_seq:
            self.mission_seq = int(msg.seq) + 1

    def _on_rangefinder(self, msg) -> None:
        if not _finite(msg.distance) or msg.distance < 0:
            return self._drop("rangefinder: bad distance")
        self.altitude_m = float(msg.distance)
        return None

    def _on_distance_sensor(self, msg) -> list[RangeReading] | None:
        if msg.orientation == _DOWNWARD:
            self.altitude_m = msg.current_distance / 100.0
            return None
        offset = _HORIZONTAL.get(msg.orientation)
        if offset is None:
            return None
        lo, hi, d = msg.min_distance, msg.max_distance, msg.current_distance
        if not 0 <= lo <= d or hi == 0:
            return self._drop("distance_sensor: distance outside its own limits")
        dist = hi / 100.0 if d >= hi else d / 100.0
        return [RangeReading(msg.time_boot_ms / 1000.0, offset, dist, hi / 100.0, relative=True)]

    def _on_obstacle_distance(self, msg) -> list[RangeReading] | None:
        increment = msg.increment_f or float(msg.increment)
        if not _finite(increment, msg.angle_offset) or increment <= 0 or msg.max_distance == 0:
            return self._drop("obstacle_distance: bad geometry")
        frame = getattr(msg, "frame", mavlink.MAV_FRAME_BODY_FRD)
        relative = frame != mavlink.MAV_FRAME_LOCAL_NED
        lo, hi, t = msg.min_distance, msg.max_distance, msg.time_usec / 1e6
        if t > 1e8:  # a UNIX-epoch stamp: we cannot match it to boot time, use the latest pose
            t = self._now()
        out: list[RangeReading] = []
        for i, d in enumerate(msg.distances):
            if d == 65535 or d < lo:
                continue  # unknown sector, or echo closer than the sensor can measure
            dist = hi / 100.0 if d > hi else d / 100.0
            out.append(RangeReading(t, (msg.angle_offset + i * increment) % 360.0, dist, hi / 100.0, relative))
        return out

    # -- the dock anchor ----------------------------------------------------------------------
    def anchor(self) -> dict:
        """Where the dock is in the vehicle's frames (the first position seen): for state files."""
        out: dict = {}
        if self.dock_ned is not None:
            out["dock_ned"] = list(self.dock_ned)
        if self.geo is not None:
            out["dock_latlon"] = [self.geo.home_lat, self.geo.home_lon]
        return out

    def restore_anchor(self, saved: dict) -> None:
        if "dock_ned" in saved:
            self.dock_ned = (float(saved["dock_ned"][0]), float(saved["dock_ned"][1]))
        if "dock_latlon" in saved:
            self.geo = GeoFrame(float(saved["dock_latlon"][0]), float(saved["dock_latlon"][1]))

    # -- poses ----------------------------------------------------------------------------
    def _add_pose(self, pose: Pose) -> None:
        if self._poses and pose.t < self._poses[-1].t:
            return self._drop("pose: out of order")
        self._poses.append(pose)
        return None

    def _now(self) -> float:
        return self._poses[-1].t if self._poses else 0.0

    @property
    def pose(self) -> Pose | None:
        return self._poses[-1] if self._poses else None

    def yaw_at(self, t: float) -> float | None:
        """Heading at vehicle time ``t``, interpolated the short way round.

        None if unknown, or if the vehicle was turning faster than ``max_turn_rate_dps`` unless
        it turned steadily: at 5 Hz attitude a turn that starts, stops or changes pace between
        two samples cannot be interpolated to better than several degrees, and a beam 5 m long
        that is 10° off lands a whole cell to the side. A steady turn (both samples report the
        same rate, within a degree over the interval, and the heading moved by what that rate
        says) is a straight line in time, so the interpolation is good to that degree; dropping
        those sweeps too had lost one in six, the ones round every corner, where the next lane
        is chosen.
        """
        ys = self._yaws
        times = [y[0] for y in ys]
        i = bisect.bisect_left(times, t)
        if i == len(ys) or not ys:
            return None
        if times[i] == t:
            lo = hi = ys[i]
        elif i == 0:
            return None
        else:
            lo, hi = ys[i - 1], ys[i]
        dt = hi[0] - lo[0]
        signed = (hi[1] - lo[1] + 180.0) % 360.0 - 180.0
        turned = abs(signed)
        steady = (abs(hi[2] - lo[2]) * dt <= _HEADING_SLACK_DEG
                  and abs(signed - 0.5 * (lo[2] + hi[2]) * dt) <= _HEADING_SLACK_DEG)
        if not steady and (max(abs(lo[2]), abs(hi[2])) > self.max_turn_rate_dps or
                           turned > self.max_turn_rate_dps * dt + _HEADING_SLACK_DEG):
            # turning at either sample, or a turn begun and ended between them
            self.dropped["sweep taken while turning"] += 1
            return None
        w = 0.0 if dt == 0 else (t - lo[0]) / dt
        return (lo[1] + w * signed) % 360.0

    def placeable(self, reading: RangeReading) -> bool:
        """Has the pose (and heading) of the reading's instant arrived, so it can be interpolated?"""
        if not self._poses or self._poses[-1].t < reading.t:
            return False
        return not reading.relative or bool(self._yaws and self._yaws[-1][0] >= reading.t)

    def place(self, reading: RangeReading) -> tuple[Pose, float] | None:
        """Where a reading was taken and its compass bearing, or None if that is not known."""
        pose = self.pose_at(reading.t)
        if pose is None:
            return None
        if not reading.relative:
            return pose, reading.bearing_deg
        yaw = self.yaw_at(reading.t)
        return None if yaw is None else (pose, (yaw + reading.bearing_deg) % 360.0)

    def pose_at(self, t: float) -> Pose | None:
        """Pose interpolated at vehicle time ``t`` (None if too far from any sample).

        Before the first pose there is nothing to interpolate from: the first one stands for it
        only if the vehicle cannot have moved more than ``HELD_M`` in between. An agent restarted
        in flight hears a sweep taken before the first position it is given; placed a second
        earlier at that position (at 15x, under load), a wall beside the way came out half a cell
        nearer and closed a free cell for good (the ten-kill test, 145 of 146 cells).
        """
        if not self._poses:
            return None
        times = [p.t for p in self._poses]
        i = bisect.bisect_left(times, t)
        if i == 0 or i == len(times):
            p = self._poses[0] if i == 0 else self._poses[-1]
            if i == 0 and p.speed * (p.t - t) > HELD_M:
                return None
            return p if abs(p.t - t) <= self.max_age_s else None
        a, b = self._poses[i - 1], self._poses[i]
        w = 0.0 if b.t == a.t else (t - a.t) / (b.t - a.t)
        return Pose(t, a.north + w * (b.north - a.north), a.east + w * (b.east - a.east),
                    a.depth + w * (b.depth - a.depth), b.speed)
