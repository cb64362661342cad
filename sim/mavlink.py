"""The one place that imports pymavlink: MAVLink 2, ardupilotmega dialect."""
from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

SYSID = 1
COMPID = 1  # MAV_COMP_ID_AUTOPILOT1


def encoder() -> "mav.MAVLink":
    """A MAVLink 2 encoder speaking as the autopilot (one per link: own sequence numbers)."""
    m = mav.MAVLink(None, srcSystem=SYSID, srcComponent=COMPID)
    m.robust_parsing = True
    return m


def decoder() -> "mav.MAVLink":
    """A parser for one link's incoming byte stream (skips garbage, accepts v1 and v2)."""
    m = mav.MAVLink(None, srcSystem=SYSID, srcComponent=COMPID)
    m.robust_parsing = True
    return m


def pack(m: "mav.MAVLink", msg) -> bytes:
    data = msg.pack(m)
    m.seq = (m.seq + 1) % 256
    return data


def message_name(msg_id: int) -> str | None:
    cls = mav.mavlink_map.get(int(msg_id))
    return cls.msgname if cls is not None else None


def message_id(name: str) -> int:
    return getattr(mav, f"MAVLINK_MSG_ID_{name}")
