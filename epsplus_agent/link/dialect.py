"""MAVLink 2 with the ardupilotmega dialect, set up once, and the names it gives numbers.

pymavlink chooses MAVLink 1 or 2 and its dialect from the environment when it is first imported,
so every module of the link takes ``mavlink`` and ``mavutil`` from here. ArduSub's mode numbers,
enum entry names and message ids are looked up here too, each with a one-line error for a name
that does not exist.
"""
from __future__ import annotations

import os

from epsplus_agent.errors import UserError

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402  (the env var must be set first)

if not os.environ.get("MAVLINK20"):
    os.environ["MAVLINK20"] = "1"
mavutil.set_dialect("ardupilotmega")
mavlink = mavutil.mavlink

# ArduSub custom modes; pymavlink's table lacks the two newest.
SUB_MODES: dict[str, int] = {name: num for num, name in mavutil.mode_mapping_sub.items()}
SUB_MODES.update({"MOTOR_DETECT": 20, "SURFTRAK": 21})


def mode_number(mode: str | int) -> int:
    """ArduSub custom-mode number from a name (any case) or a number."""
    if isinstance(mode, int):
        return mode
    text = str(mode).strip().upper()
    if text.isdigit():
        return int(text)
    if text not in SUB_MODES:
        raise UserError(f"unknown ArduSub mode {mode!r} (known: {', '.join(sorted(SUB_MODES))})")
    return SUB_MODES[text]


def mode_name(number: int) -> str:
    for name, num in SUB_MODES.items():
        if num == number:
            return name
    return f"MODE_{number}"


def enum_name(enum: str, value: int) -> str:
    """The MAVLink enum entry name for a value, e.g. MAV_RESULT 4 -> 'MAV_RESULT_FAILED'."""
    entry = mavlink.enums.get(enum, {}).get(value)
    return entry.name if entry is not None else f"{enum}({value})"


def message_id(msg: str | int) -> int:
    if isinstance(msg, int):
        return msg
    msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{msg.upper()}", None)
    if msg_id is None:
        raise UserError(f"unknown MAVLink message {msg!r}")
    return msg_id
