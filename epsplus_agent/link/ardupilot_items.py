"""What ArduPilot gives back for a mission item it stored: the read-back a client must expect.

ArduPilot does not store MAVLink items, it stores its own compact commands (AP_Mission's
``Mission_Command``) and rebuilds items from them on download (``mission_cmd_to_mavlink_int``).
What survives, per ArduPilot's source (ArduPilot master, July 2025, ArduSub 4.7.0-dev) and
measured on ArduSub SITL:

* item 0 is home, rebuilt from the autopilot's own home: never what was sent;
* a command with a location (NAV_WAYPOINT, ...): frame 6 (GLOBAL_RELATIVE_ALT_INT) reads back
  as 3 (GLOBAL_RELATIVE_ALT), 5 as 0, 11 as 10; latitude and longitude as sent (1e-7 degrees);
  altitude in whole centimetres, truncated; NAV_WAYPOINT's hold time (param1) in whole seconds,
  truncated; its param2..param4 are not stored (read back 0);
* a command without a location (DO_CHANGE_SPEED, ...): frame 0 and x = y = z = 0, whatever was
  sent; DO_CHANGE_SPEED keeps the speed type (param1, a whole number), the speed (param2) and
  the throttle (param3), not param4;
* ``current`` and ``autocontinue`` are ArduPilot's own (autocontinue 1; current unreliable).

A read-back that differs from this in any other way is a mission the vehicle does not hold as
sent, and the upload is not believed.
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

if TYPE_CHECKING:
    from .mission_items import MissionItem

# Commands AP_Mission stores with a location (content.location), for the frames it accepts.
LOCATION_COMMANDS = frozenset({
    mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_UNLIM, mavlink.MAV_CMD_NAV_LOITER_TURNS,
    mavlink.MAV_CMD_NAV_LOITER_TIME, mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_CMD_NAV_TAKEOFF,
    mavlink.MAV_CMD_NAV_LOITER_TO_ALT, mavlink.MAV_CMD_NAV_SPLINE_WAYPOINT, mavlink.MAV_CMD_DO_SET_HOME,
    mavlink.MAV_CMD_DO_LAND_START, mavlink.MAV_CMD_DO_SET_ROI, mavlink.MAV_CMD_DO_SET_ROI_LOCATION,
})
# MISSION_ITEM_INT frame -> the frame ArduPilot reads back (it keeps only "relative altitude or not").
READ_BACK_FRAME = {0: 0, 3: 3, 5: 0, 6: 3, 10: 10, 11: 10, 2: 0}


def _trunc(value: float) -> int:
    """C's float-to-integer conversion, as ArduPilot's storage does it."""
    return int(math.trunc(value)) if math.isfinite(value) else 0


def _stored_alt(z: float) -> float:
    """``alt = packet.z * 100.0f`` (an int32 of cm), read back as ``alt * 0.01f``, all in float32:
    -4.85 survives (float32 -4.85 * 100 rounds to -485.0), -2.35 reads back -2.34."""
    f32 = np.float32
    cm = _trunc(float(f32(z) * f32(100.0)))
    return float(f32(cm) * f32(0.01))


def stored(item: "MissionItem") -> "MissionItem":
    """The item as ArduPilot will read it back (item 0 is home and is not compared)."""
    base = replace(item, current=0, autocontinue=1)
    if item.command in LOCATION_COMMANDS:
        x, y = item.encoded_xy()
        z = _stored_alt(item.z)
        out = replace(base, frame=READ_BACK_FRAME.get(item.frame, item.frame), x=x, y=y, z=z)
        if item.command == mavlink.MAV_CMD_NAV_WAYPOINT:
            out = replace(out, param1=float(_trunc(item.param1) & 0xFFFF), param2=0.0, param3=0.0, param4=0.0)
        return out
    out = replace(base, frame=0, x=0, y=0, z=0.0)
    if item.command == mavlink.MAV_CMD_DO_CHANGE_SPEED:
        out = replace(out, param1=float(_trunc(item.param1) & 0xFF), param4=0.0)
    return out
