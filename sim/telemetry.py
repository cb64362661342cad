"""Builds the telemetry messages from the emulator's state, in ArduSub's units and conventions.

Range readings follow MAVLink: centimetres; ``max_distance + 1`` when nothing was seen
within range; ``UINT16_MAX`` in an OBSTACLE_DISTANCE sector whose reading dropped out.
Sensor and battery faults (noise, drop-outs, a frozen gauge) are applied here, to what is
reported, never to the truth.
"""
from __future__ import annotations

import math
import random
from typing import TYPE_CHECKING

from .ekf import GPS_FIX_NONE, GPS_FIX_RTK, Stage
from .mavlink import mav
from .modes import base_mode
from .sensors import horizontal_ranges

if TYPE_CHECKING:  # pragma: no cover
    from .emulator import Emulator

UINT16_MAX = 65535
OD_SECTORS = 72
OD_INCREMENT = 5
DS_ORIENTATIONS = list(range(8))  # MAV_SENSOR_ROTATION_NONE .. YAW_315, 45 degrees apart
MIN_RANGE_CM = 10
DOWN_MAX_CM = 3000
FLIGHT_SW_VERSION = (4 << 24) | (7 << 16) | (0 << 8) | 0  # 4.7.0-dev, as observed

_SENSORS = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mav.MAV_SYS_STATUS_SENSOR_3D_MAG | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | mav.MAV_SYS_STATUS_SENSOR_GPS | mav.MAV_SYS_STATUS_SENSOR_BATTERY
            | mav.MAV_SYS_STATUS_SENSOR_PROXIMITY)
CAPABILITIES = (mav.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2)


def _percent(pct: float) -> int:
    """ArduPilot truncates: 36.99 % reads 36."""
    return int(min(max(pct, 0.0), 100.0))


class Telemetry:
    """Message factory over an :class:`~sim.emulator.Emulator` (read-only use of its state)."""

    def __init__(self, emu: "Emulator") -> None:
        self.emu = emu
        self.rng = random.Random(emu.cfg.faults.seed * 7919 + 17)
        self._range_key: tuple | None = None
        self._ranges: dict[float, float] = {}
        self._frozen_batt: tuple[float, float, float] | None = None
        self.builders = {
            "HEARTBEAT": self.heartbeat, "SYS_STATUS": self.sys_status,
            "BATTERY_STATUS": self.battery_status, "GLOBAL_POSITION_INT": self.global_position_int,
            "LOCAL_POSITION_NED": self.local_position_ned, "ATTITUDE": self.attitude,
            "VFR_HUD": self.vfr_hud, "MISSION_CURRENT": self.mission_current,
            "RANGEFINDER": self.rangefinder, "DISTANCE_SENSOR": self.distance_sensors,
            "OBSTACLE_DISTANCE": self.obstacle_distance, "HOME_POSITION": self.home_position,
            "EKF_STATUS_REPORT": self.ekf_status_report, "SYSTEM_TIME": self.system_time,
            "GPS_RAW_INT": self.gps_raw_int, "AUTOPILOT_VERSION": self.autopilot_version,
            "GPS_GLOBAL_ORIGIN": self.gps_global_origin,
        }

    def build(self, name: str) -> list:
        builder = self.builders.get(name)
        return builder() if builder is not None else []

    # ------------------------------------------------------------------ helpers
    @property
    def ms(self) -> int:
        return self.emu.clock.time_boot_ms(self.emu.sim_time)

    def _bearing_ranges(self, bearings: list[float]) -> list[float]:
        """True ranges (m), cached while the vehicle stays put: one cast_ray per bearing."""
        e, s = self.emu, self.emu.state
        key = (s.north, s.east, s.heading_deg)
        if key != self._range_key:
            self._range_key, self._ranges = key, {}
        missing = [b for b in bearings if b not in self._ranges]
        if missing:
            got = horizontal_ranges(e.world.blocked, e.world.frame, s.north, s.east, s.heading_deg,
                                    missing, e.cfg.sonar_range_m)
            self._ranges.update(zip(missing, got))
        return [self._ranges[b] for b in bearings]

    def _readings_cm(self, true_ms: list[float]) -> list[int | None]:
        """Reported horizontal ranges: drop-out (None), spike, noise, or max+1 for nothing seen.

        A drop-out is "unknown" (None: UINT16_MAX in OBSTACLE_DISTANCE, no DISTANCE_SENSOR),
        never "nothing within range". A spike is either a phantom echo (anywhere short of the
        truth: a fish, a bubble, a multipath return) or a missed obstacle (max+1 where there is
        one), half and half. A noisy echo stays an echo: it never reads max range or beyond.
        A whole sweep at once (72 readings, several times a second): the settings are read once.
        """
        f, max_m = self.emu.cfg.faults, self.emu.cfg.sonar_range_m
        max_cm = int(round(max_m * 100))
        dropout, spike, noise = f.sensor_dropout, f.range_spike, f.range_noise_m
        rng = self.rng
        out: list[int | None] = []
        for true_m in true_ms:
            if dropout and rng.random() < dropout:
                out.append(None)
            elif spike and rng.random() < spike:
                out.append(max_cm + 1 if rng.random() < 0.5 else
                           int(round(rng.uniform(MIN_RANGE_CM / 100, min(true_m, max_m)) * 100)))
            elif true_m >= max_m - 1e-9:
                out.append(max_cm + 1)
            else:
                if noise:
                    true_m = min(max(true_m + rng.gauss(0.0, noise), 0.0), max_m - 0.01)
                out.append(int(round(true_m * 100)))
        return out

    def _battery_reading(self) -> tuple[float, float, float]:
        """(volts, amps, percent) as the gauge reports them."""
        e, f = self.emu, self.emu.cfg.faults
        b = e.battery
        if f.battery_frozen(e.sim_time):
            if self._frozen_batt is None:
                self._frozen_batt = (b.voltage, b.current_a, b.percent)
            return self._frozen_batt
        self._frozen_batt = None
        v, i, pct = b.voltage, b.current_a, b.percent
        if f.battery_noise:
            g = self.rng.gauss
            v, i, pct = (v * (1 + g(0, f.battery_noise)), i * (1 + g(0, f.battery_noise)),
                         min(max(pct + 100 * g(0, f.battery_noise), 0.0), 100.0))
        return v, i, pct

    # ------------------------------------------------------------------ messages
    def heartbeat(self) -> list:
        e = self.emu
        base = base_mode(e.mode_name, e.armed)
        status = (mav.MAV_STATE_CRITICAL if e.ran_flat or not e.estimate.streaming else  # SITL: 5 while booting
                  mav.MAV_STATE_ACTIVE if e.armed else mav.MAV_STATE_STANDBY)
        return [mav.MAVLink_heartbeat_message(mav.MAV_TYPE_SUBMARINE, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                              base, e.custom_mode, status, 3)]

    def sys_status(self) -> list:
        v, i, pct = self._battery_reading()
        fence = mav.MAV_SYS_STATUS_GEOFENCE  # present and healthy (no breach), not enabled: as ArduPilot
        return [mav.MAVLink_sys_status_message(_SENSORS | fence, _SENSORS, _SENSORS | fence, 0, int(v * 1000),
                                               int(i * 100), _percent(pct), 0, 0, 0, 0, 0, 0)]

    def battery_status(self) -> list:
        e, b = self.emu, self.emu.battery
        v, i, pct = self._battery_reading()
        cells = [min(int(v * 1000), UINT16_MAX - 1)] + [UINT16_MAX] * 9
        state = (mav.MAV_BATTERY_CHARGE_STATE_CHARGING if b.charging else
                 mav.MAV_BATTERY_CHARGE_STATE_FAILED if b.flat else
                 mav.MAV_BATTERY_CHARGE_STATE_CRITICAL if pct < 10 else
                 mav.MAV_BATTERY_CHARGE_STATE_LOW if pct < 20 else mav.MAV_BATTERY_CHARGE_STATE_OK)
        p = max(b.cfg.power_w(e.state.speed) if e.armed else b.cfg.hotel_w, 1e-6)
        remaining_s = int(min(max(b.energy_j, 0.0) / p, 2 ** 31 - 1))
        return [mav.MAVLink_battery_status_message(
            0, mav.MAV_BATTERY_FUNCTION_ALL, mav.MAV_BATTERY_TYPE_LIPO, 32767, cells, int(i * 100),
            int(b.consumed_mah), int(b.consumed_j / 100.0), _percent(pct), remaining_s, state)]

    def global_position_int(self) -> list:
        """Before a GPS fix lat/lon are 0, before an origin alt is 0: SITL sends them so, not a position."""
        e, s = self.emu, self.emu.state
        est = e.estimate
        lat, lon = e.geo.to_global(s.north, s.east) if est.gps_fix else (0.0, 0.0)
        alt_mm = int((e.cfg.home_alt_m - e.depth) * 1000) if est.has_origin else 0
        return [mav.MAVLink_global_position_int_message(
            self.ms, int(round(lat * 1e7)), int(round(lon * 1e7)), alt_mm, int(-e.depth * 1000),
            int(round(s.vn * 100)), int(round(s.ve * 100)), int(round(e.climb * -100)),
            int(round(s.heading_deg * 100)) % 36000)]

    def local_position_ned(self) -> list:
        """Only once the EKF has a horizontal position (SITL sends none before, even when asked)."""
        e, s = self.emu, self.emu.state
        if not e.estimate.position_ok:
            return []
        return [mav.MAVLink_local_position_ned_message(self.ms, s.north, s.east, e.depth,
                                                       s.vn, s.ve, -e.climb)]

    def attitude(self) -> list:
        s = self.emu.state
        yaw = math.radians((s.heading_deg + 180.0) % 360.0 - 180.0)
        return [mav.MAVLink_attitude_message(self.ms, 0.0, 0.0, yaw, 0.0, 0.0, math.radians(s.yaw_rate_deg))]

    def vfr_hud(self) -> list:
        e, s = self.emu, self.emu.state
        throttle = int(min(100.0, 100.0 * s.speed / max(e.dyn.max_speed, 1e-6)))
        return [mav.MAVLink_vfr_hud_message(s.speed, s.speed, int(round(s.heading_deg)) % 360, throttle,
                                            e.cfg.home_alt_m - e.depth, e.climb)]

    def mission_current(self) -> list:
        seq, total, state = self.emu.navigator.mission_current()
        return [mav.MAVLink_mission_current_message(seq, total, state, 0)]  # mission_mode: 0 on Sub

    def rangefinder(self) -> list:
        return [mav.MAVLink_rangefinder_message(self.emu.bottom_distance, 0.0)]

    def distance_sensors(self) -> list:
        e = self.emu
        ranges = self._bearing_ranges([45.0 * k for k in DS_ORIENTATIONS])
        max_cm = int(round(e.cfg.sonar_range_m * 100))
        out = [mav.MAVLink_distance_sensor_message(
            self.ms, 20, DOWN_MAX_CM, min(int(e.bottom_distance * 100), DOWN_MAX_CM + 1),
            mav.MAV_DISTANCE_SENSOR_ULTRASOUND, 0, mav.MAV_SENSOR_ROTATION_PITCH_270, 0)]
        for orient, cm in zip(DS_ORIENTATIONS, self._readings_cm(ranges)):
            if cm is None:
                continue
            out.append(mav.MAVLink_distance_sensor_message(
                self.ms, MIN_RANGE_CM, max_cm, cm, mav.MAV_DISTANCE_SENSOR_ULTRASOUND, orient + 1,
                orient, 0, math.radians(OD_INCREMENT), math.radians(OD_INCREMENT)))
        return out

    def obstacle_distance(self) -> list:
        e = self.emu
        ranges = self._bearing_ranges([float(OD_INCREMENT * k) for k in range(OD_SECTORS)])
        distances = [UINT16_MAX if cm is None else cm for cm in self._readings_cm(ranges)]
        return [mav.MAVLink_obstacle_distance_message(
            int(e.sim_time * 1e6), mav.MAV_DISTANCE_SENSOR_ULTRASOUND, distances, OD_INCREMENT,
            MIN_RANGE_CM, int(round(e.cfg.sonar_range_m * 100)), 0.0, 0.0, mav.MAV_FRAME_BODY_FRD)]

    def home_position(self) -> list:
        e = self.emu
        if e.home is None:
            return []
        lat, lon = e.home
        hn, he = e.geo.to_local(lat, lon)
        return [mav.MAVLink_home_position_message(
            int(round(lat * 1e7)), int(round(lon * 1e7)), int(e.cfg.home_alt_m * 1000), hn, he, 0.0,
            [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(e.sim_time * 1e6))]

    def gps_global_origin(self) -> list:
        e = self.emu
        if not e.estimate.has_origin:
            return []
        return [mav.MAVLink_gps_global_origin_message(int(round(e.cfg.home_lat * 1e7)), int(round(e.cfg.home_lon * 1e7)),
                                                      int(e.cfg.home_alt_m * 1000), int(e.sim_time * 1e6))]

    def ekf_status_report(self) -> list:
        est = self.emu.estimate
        var = 0.01 if est.stage >= Stage.ALIGNED else 0.0
        return [mav.MAVLink_ekf_status_report_message(est.ekf_flags, var, var, var, var, 0.0, 0.0)]

    def system_time(self) -> list:
        e = self.emu
        return [mav.MAVLink_system_time_message(int((e.epoch0 + e.sim_time) * 1e6), self.ms)]

    def gps_raw_int(self) -> list:
        e, s = self.emu, self.emu.state
        lat, lon = e.geo.to_global(s.north, s.east)
        cog = int(round(math.degrees(math.atan2(s.ve, s.vn)) % 360 * 100)) if s.speed > 0.05 else 0
        if not e.estimate.gps_fix:  # SITL: no fix, all zeros, unknown accuracy
            return [mav.MAVLink_gps_raw_int_message(0, GPS_FIX_NONE, 0, 0, 0, 65535, 65535, 0, 0, 0)]
        return [mav.MAVLink_gps_raw_int_message(
            int(e.sim_time * 1e6), GPS_FIX_RTK, int(round(lat * 1e7)), int(round(lon * 1e7)),
            int((e.cfg.home_alt_m - e.depth) * 1000), 121, 200, int(s.speed * 100), cog, 10)]

    def autopilot_version(self) -> list:
        return [mav.MAVLink_autopilot_version_message(
            CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0)]
