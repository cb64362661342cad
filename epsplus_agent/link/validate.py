"""Plausibility checks for the vehicle messages the agent acts on; installed in every MavConnection.

Why: a frame can pass its CRC and still carry nonsense — a buggy or hostile peer, a corrupted
frame whose CRC happens to match, a NaN from a failed estimator. The agent plans, steers and
decides when to go home from these messages, so a NaN position or a battery at -40 % must never
reach it. Each check returns a *reason* (a short, value-free category such as
``"LOCAL_POSITION_NED: non-finite x"``, so the per-reason counters stay small) or None.

What is deliberately allowed: the protocol's own "unknown" markers (battery_remaining -1,
current -1, UINT16_MAX cell voltages and headings, OBSTACLE_DISTANCE sectors at UINT16_MAX,
a range of ``max_distance + 1``) and NaN in mission-item param1..4, which MAVLink defines as
"unused / keep the default" (e.g. yaw of NAV_WAYPOINT); ±inf there is still refused.
"""

from __future__ import annotations

import math
from typing import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink  # the connection's dialect; no import cycle

UINT16_MAX = 65535
MAX_LOCAL_M = 100_000.0  # a local frame is centred on the dock; 100 km away is not a position
MAX_DEPTH_M = 12_000.0  # deeper than the deepest ocean, in either sign of z
MAX_SPEED_MS = 50.0  # an underwater vehicle at 50 m/s is a broken estimator
MAX_ANGLE_RAD = 2 * math.pi + 1e-3
MAX_RATE_RADS = 100.0
MAX_PACK_MV = 60_000  # 60 V: well above any ArduSub battery (4S..12S)
MAX_MISSION_ITEMS = 5_000  # far above ArduSub's storage (~700 items without an SD card)
MISSION_TYPES = frozenset({mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE,
                           mavlink.MAV_MISSION_TYPE_RALLY, mavlink.MAV_MISSION_TYPE_ALL})

Check = Callable[[object], "str | None"]


def _nonfinite(msg, name: str, fields: tuple[str, ...]) -> str | None:
    for f in fields:
        if not math.isfinite(getattr(msg, f)):
            return f"{name}: non-finite {f}"
    return None


def _local_position_ned(msg) -> str | None:
    name = "LOCAL_POSITION_NED"
    why = _nonfinite(msg, name, ("x", "y", "z", "vx", "vy", "vz"))
    if why:
        return why
    if abs(msg.x) > MAX_LOCAL_M or abs(msg.y) > MAX_LOCAL_M or abs(msg.z) > MAX_DEPTH_M:
        return f"{name}: position out of range"
    if max(abs(msg.vx), abs(msg.vy), abs(msg.vz)) > MAX_SPEED_MS:
        return f"{name}: velocity out of range"
    return None


def _global_position_int(msg) -> str | None:
    name = "GLOBAL_POSITION_INT"
    if not -900_000_000 <= msg.lat <= 900_000_000:
        return f"{name}: latitude out of range"
    if not -1_800_000_000 <= msg.lon <= 1_800_000_000:
        return f"{name}: longitude out of range"
    if abs(msg.relative_alt) > MAX_DEPTH_M * 1000:
        return f"{name}: relative_alt out of range"
    if msg.hdg >= 36000 and msg.hdg != UINT16_MAX:
        return f"{name}: heading out of range"
    if max(abs(msg.vx), abs(msg.vy), abs(msg.vz)) > MAX_SPEED_MS * 100:
        return f"{name}: velocity out of range"
    return None


def _attitude(msg) -> str | None:
    name = "ATTITUDE"
    why = _nonfinite(msg, name, ("roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed"))
    if why:
        return why
    if max(abs(msg.roll), abs(msg.pitch), abs(msg.yaw)) > MAX_ANGLE_RAD:
        return f"{name}: angle out of range"
    if max(abs(msg.rollspeed), abs(msg.pitchspeed), abs(msg.yawspeed)) > MAX_RATE_RADS:
        return f"{name}: rate out of range"
    return None


def _remaining(name: str, value: int) -> str | None:
    return None if -1 <= value <= 100 else f"{name}: battery_remaining outside -1..100"


def _battery_status(msg) -> str | None:
    name = "BATTERY_STATUS"
    why = _remaining(name, msg.battery_remaining)
    if why:
        return why
    if msg.current_consumed < -1 or msg.energy_consumed < -1:
        return f"{name}: negative consumption"
    cells = [v for v in list(msg.voltages) + list(getattr(msg, "voltages_ext", []) or []) if v not in (0, UINT16_MAX)]
    if any(v > MAX_PACK_MV for v in cells) or sum(cells) > MAX_PACK_MV:
        return f"{name}: voltage out of range"
    if msg.time_remaining < 0:
        return f"{name}: negative time_remaining"
    return None


def _sys_status(msg) -> str | None:
    name = "SYS_STATUS"
    why = _remaining(name, msg.battery_remaining)
    if why:
        return why
    if MAX_PACK_MV < msg.voltage_battery < UINT16_MAX:
        return f"{name}: voltage out of range"
    return None


def _distance_sensor(msg) -> str | None:
    name = "DISTANCE_SENSOR"
    if msg.min_distance > msg.max_distance:
        return f"{name}: min_distance > max_distance"
    if msg.max_distance == 0:
        return f"{name}: max_distance is 0"
    if msg.orientation > mavlink.MAV_SENSOR_ROTATION_CUSTOM:
        return f"{name}: unknown orientation"
    return _nonfinite(msg, name, ("horizontal_fov", "vertical_fov"))


def _obstacle_distance(msg) -> str | None:
    name = "OBSTACLE_DISTANCE"
    if msg.min_distance > msg.max_distance:
        return f"{name}: min_distance > max_distance"
    why = _nonfinite(msg, name, ("increment_f", "angle_offset"))
    if why:
        return why
    if msg.increment_f < 0 or (msg.increment_f == 0 and msg.increment == 0):
        return f"{name}: increment <= 0"
    return None


def _mission_item(msg) -> str | None:
    name = msg.get_type()
    if any(math.isinf(getattr(msg, p)) for p in ("param1", "param2", "param3", "param4")):
        return f"{name}: infinite param"
    why = _nonfinite(msg, name, ("z",) if name == "MISSION_ITEM_INT" else ("x", "y", "z"))
    if why:
        return why
    if getattr(msg, "mission_type", 0) not in MISSION_TYPES:
        return f"{name}: unknown mission_type"
    if msg.seq >= MAX_MISSION_ITEMS:
        return f"{name}: seq beyond {MAX_MISSION_ITEMS}"
    return None


def _mission_count(msg) -> str | None:
    if msg.count > MAX_MISSION_ITEMS:
        return f"MISSION_COUNT: count beyond {MAX_MISSION_ITEMS}"
    if getattr(msg, "mission_type", 0) not in MISSION_TYPES:
        return "MISSION_COUNT: unknown mission_type"
    return None


def _heartbeat(msg) -> str | None:
    if msg.type >= mavlink.MAV_TYPE_ENUM_END:
        return "HEARTBEAT: unknown type"
    if msg.autopilot >= mavlink.MAV_AUTOPILOT_ENUM_END:
        return "HEARTBEAT: unknown autopilot"
    if msg.system_status >= mavlink.MAV_STATE_ENUM_END:
        return "HEARTBEAT: unknown system_status"
    return None


def _command_ack(msg) -> str | None:
    if msg.result >= mavlink.MAV_RESULT_ENUM_END:
        return "COMMAND_ACK: unknown result"
    return None


def _mission_current(msg) -> str | None:
    if getattr(msg, "mission_state", 0) >= mavlink.MISSION_STATE_ENUM_END:
        return "MISSION_CURRENT: unknown mission_state"
    if getattr(msg, "mission_mode", 0) > 2:
        return "MISSION_CURRENT: unknown mission_mode"
    return None


CHECKS: dict[str, Check] = {
    "LOCAL_POSITION_NED": _local_position_ned,
    "GLOBAL_POSITION_INT": _global_position_int,
    "ATTITUDE": _attitude,
    "BATTERY_STATUS": _battery_status,
    "SYS_STATUS": _sys_status,
    "DISTANCE_SENSOR": _distance_sensor,
    "OBSTACLE_DISTANCE": _obstacle_distance,
    "MISSION_ITEM_INT": _mission_item,
    "MISSION_ITEM": _mission_item,
    "MISSION_COUNT": _mission_count,
    "HEARTBEAT": _heartbeat,
    "COMMAND_ACK": _command_ack,
    "MISSION_CURRENT": _mission_current,
}


def invalid_reason(msg) -> str | None:
    """Why ``msg`` must not reach the agent, or None when it is plausible (or not a type we check)."""
    check = CHECKS.get(msg.get_type())
    return None if check is None else check(msg)
