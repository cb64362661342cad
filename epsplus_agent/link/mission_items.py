"""Mission items as the agent holds them, and how two missions are compared.

One item compares equal to what the vehicle stores for it: coordinates as the wire carries them
(degrees times 1e7 in an INT frame), parameters as 32-bit floats. That is what makes "the mission
read back is the mission sent" a check that can pass.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

from epsplus_agent.link.ardupilot_items import stored as ardupilot_stored

GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})  # x, y are latitude / longitude
FRAME_MISSION = 2  # x, y are plain parameters

Normalise = Callable[["MissionItem"], "MissionItem"]  # what a vehicle stores for an item sent


def as_sent(item: "MissionItem") -> "MissionItem":
    """A vehicle that stores items exactly (for ``MissionClient(normalise=as_sent)``)."""
    return item


def xy_scale(frame: int) -> float:
    """Factor from the float encoding of x/y (degrees, metres) to MISSION_ITEM_INT's integers."""
    if frame in GLOBAL_FRAMES:
        return 1e7
    return 1.0 if frame == FRAME_MISSION else 1e4


def _close32(a: float, b: float) -> bool:
    """Equal as far as a float32 on the wire can tell (NaN, 'unused', equals NaN)."""
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-6)


def _xy_equal(a: int | float, b: int | float, scale: float) -> bool:
    """Integer-encoded coordinates compare exactly; a float one within float32 precision."""
    if isinstance(a, int) and isinstance(b, int):
        return a == b
    ea = a if isinstance(a, int) else a * scale
    eb = b if isinstance(b, int) else b * scale
    return abs(ea - eb) <= max(1.0, abs(ea) * 2.0 ** -23)


@dataclass(frozen=True, eq=False)
class MissionItem:
    """One mission item. ``x``/``y`` are ints when integer-encoded (degE7, or metres x 1e4 in a
    local frame, as MISSION_ITEM_INT carries them) and floats (degrees, metres) otherwise."""

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int | float = 0
    y: int | float = 0
    z: float = 0.0
    mission_type: int = 0

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, MissionItem):
            return NotImplemented
        ints = ("seq", "frame", "command", "current", "autocontinue", "mission_type")
        if any(getattr(self, n) != getattr(other, n) for n in ints):
            return False
        floats = ("param1", "param2", "param3", "param4", "z")
        if not all(_close32(getattr(self, n), getattr(other, n)) for n in floats):
            return False
        scale = xy_scale(self.frame)
        return _xy_equal(self.x, other.x, scale) and _xy_equal(self.y, other.y, scale)

    def __hash__(self) -> int:
        return hash((self.seq, self.frame, self.command))

    # ---- encodings

    def encoded_xy(self) -> tuple[int, int]:
        """x, y as MISSION_ITEM_INT integers."""
        scale = xy_scale(self.frame)
        return tuple(v if isinstance(v, int) else round(v * scale) for v in (self.x, self.y))

    def float_xy(self) -> tuple[float, float]:
        """x, y as MISSION_ITEM floats (degrees or metres)."""
        scale = xy_scale(self.frame)
        return tuple(v / scale if isinstance(v, int) else float(v) for v in (self.x, self.y))

    def to_int_msg(self, mav, target_system: int, target_component: int):
        x, y = self.encoded_xy()
        return mav.mission_item_int_encode(target_system, target_component, self.seq, self.frame, self.command,
                                           self.current, self.autocontinue, self.param1, self.param2,
                                           self.param3, self.param4, x, y, self.z, self.mission_type)

    def to_legacy_msg(self, mav, target_system: int, target_component: int):
        x, y = self.float_xy()
        return mav.mission_item_encode(target_system, target_component, self.seq, self.frame, self.command,
                                       self.current, self.autocontinue, self.param1, self.param2,
                                       self.param3, self.param4, x, y, self.z, self.mission_type)

    @classmethod
    def from_msg(cls, msg) -> "MissionItem":
        """From MISSION_ITEM_INT (integer x/y) or the legacy MISSION_ITEM (float x/y)."""
        is_int = msg.get_type() == "MISSION_ITEM_INT"
        x, y = (int(msg.x), int(msg.y)) if is_int else (float(msg.x), float(msg.y))
        return cls(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, float(msg.param1),
                   float(msg.param2), float(msg.param3), float(msg.param4), x, y, float(msg.z),
                   getattr(msg, "mission_type", 0))


def mission_difference(sent: Sequence[MissionItem], got: Sequence[MissionItem], *,
                       home_item: bool = True, normalise: Normalise | None = None) -> str | None:
    """Why a mission read back from a vehicle is not the one sent, or None if it is.

    Autopilots store what matters for flying, not the bits: ``normalise`` turns a sent item into
    what the vehicle will give back for it (default: ArduPilot's storage, see
    :mod:`ardupilot_items`), and ``home_item`` skips item 0, which ArduPilot replaces with home.
    Everything else must match exactly.
    """
    normalise = normalise or ardupilot_stored
    if len(sent) != len(got):
        return f"vehicle holds {len(got)} items, {len(sent)} were sent"
    for a, b in zip(sent, got):
        if home_item and a.seq == 0:
            continue
        why = _item_difference(normalise(a), b)
        if why:
            return f"item {a.seq}: {why}"
    return None


def _item_difference(a: MissionItem, b: MissionItem) -> str | None:
    """``a`` as the vehicle should hold it, ``b`` as it does."""
    if (a.seq, a.command, a.mission_type) != (b.seq, b.command, b.mission_type):
        return f"command {b.command} seq {b.seq}, expected {a.command} seq {a.seq}"
    if a.frame != b.frame:
        return f"frame {b.frame}, expected {a.frame}"
    scale = xy_scale(a.frame)
    if not (_xy_equal(a.x, b.x, scale) and _xy_equal(a.y, b.y, scale)):
        return f"position {b.encoded_xy()}, expected {a.encoded_xy()}"
    if not (_close32(a.z, b.z) or abs(a.z - b.z) <= 1e-4):
        return f"z {b.z}, expected {a.z}"
    for name in ("param1", "param2", "param3", "param4"):
        va, vb = getattr(a, name), getattr(b, name)
        if not _close32(va, vb):
            return f"{name} {vb}, expected {va}"
    return None
