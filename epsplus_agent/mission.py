"""Turn planner steps into an autopilot mission: home, speed changes, waypoints, fail-safe tail.

Every mission the agent uploads has the same shape::

    0  home placeholder (ArduPilot overwrites it)
    1  DO_CHANGE_SPEED  (coverage or transit speed)
    2… NAV_WAYPOINT     (the planned leg, collinear runs merged into one waypoint)
    …  DO_CHANGE_SPEED  (transit speed)
    …  NAV_WAYPOINT     (the way home: the fail-safe tail, ending on the dock)

The tail is what makes the mission safe if the agent dies or the link drops: the vehicle
finishes the leg, flies home by itself and holds on the dock, where it recharges. The agent
replaces the mission before the vehicle reaches the tail while all is well.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Iterable, Sequence

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .geometry import Cell, GeoFrame, GridFrame
from .link.mission_items import MissionItem
from .options import VehicleOptions  # noqa: F401  (part of this module's interface)



@dataclass(frozen=True)
class Waypoint:
    """One mission waypoint: a cell and the segment kind that leads to it."""

    cell: Cell
    segment: str
    tail: bool = False  # part of the fail-safe way home, not of the planned leg
    hold_s: float = 0.0  # wait this long on arrival (NAV_WAYPOINT param1): a hold point
    step: int | None = None  # the planned step it stands for (numbered over the run); None: a detour point


@dataclass(frozen=True)
class MissionSpec:
    """How the local plan maps onto the vehicle: frames, depth and speeds."""

    grid: GridFrame
    geo: GeoFrame
    vehicle: VehicleOptions = VehicleOptions()


def merge_collinear(points: Sequence[Waypoint]) -> list[Waypoint]:
    """Drop interior points of straight runs of the same segment kind.

    A straight run of coverage cells becomes one leg, so the vehicle does not slow down at
    every cell. The end of each run is kept: it is where the vehicle turns.
    """
    out: list[Waypoint] = []
    for p in points:
        if len(out) >= 2 and _collinear(out[-2], out[-1], p) and out[-1].segment == p.segment \
                and not out[-1].hold_s:
            out[-1] = p
        else:
            out.append(p)
    return out


def _collinear(a: Waypoint, b: Waypoint, c: Waypoint) -> bool:
    (r0, c0), (r1, c1), (r2, c2) = a.cell, b.cell, c.cell
    d1, d2 = (r1 - r0, c1 - c0), (r2 - r1, c2 - c1)
    same_direction = d1[0] * d2[0] + d1[1] * d2[1] > 0
    return d1[0] * d2[1] - d1[1] * d2[0] == 0 and same_direction


@dataclass(frozen=True)
class Mission:
    """Items as uploaded, and which waypoint each NAV_WAYPOINT seq stands for."""

    items: list[MissionItem]
    waypoints: dict[int, Waypoint]

    @property
    def tail_start(self) -> int:
        """First seq of the fail-safe tail (len(items) if the leg itself ends at the dock)."""
        tail = [seq for seq, wp in self.waypoints.items() if wp.tail]
        return min(tail) if tail else len(self.items)

    @property
    def first_flown(self) -> int:
        """The first item a vehicle can fly: the speed item before the first waypoint. Those
        before it only pad the mission up to the item number a vehicle in flight keeps."""
        return max(min(self.waypoints, default=1) - 1, 0)


def build_mission(spec: MissionSpec, leg: Iterable[Waypoint], tail: Iterable[Waypoint],
                  first_seq: int = 2) -> Mission:
    """Mission for a leg followed by the fail-safe way home (``tail``, ending at the dock).

    The first waypoint is placed at ``first_seq`` (padding with speed items before it). When a
    mission is replaced in flight, ArduPilot keeps its current item number (it finishes the
    command it was flying, then carries on from that number in the new mission), so putting
    the new first waypoint at the number the vehicle is on makes the switch seamless whatever
    the autopilot does in the moment before MISSION_SET_CURRENT lands.
    """
    points = merge_collinear(list(leg)) + merge_collinear(list(tail))
    items = [_home_item(spec)]
    first_speed = spec.vehicle.speed_for(points[0].segment if points else "retreat")
    while len(items) < max(first_seq, 2) - 1:
        items.append(_speed_item(len(items), first_speed))
    waypoints: dict[int, Waypoint] = {}
    speed = None
    for p in points:
        wanted = spec.vehicle.speed_for(p.segment)
        if wanted != speed:
            items.append(_speed_item(len(items), wanted))
            speed = wanted
        waypoints[len(items)] = p
        items.append(_waypoint_item(spec, len(items), p.cell, p.hold_s))
    return Mission(items, waypoints)


def written_over(held: Mission, new: Mission, spec: MissionSpec) -> tuple[Mission, int, int] | None:
    """``new`` written in place over ``held``, the mission the vehicle holds: what it holds then,
    and the first and last item to write; None if only a whole upload will do.

    ArduPilot's partial write (MISSION_WRITE_PARTIAL_LIST) replaces items in place and appends at
    most one, so ``new`` may have at most one item more than ``held``. The vehicle keeps
    ``held``'s items before ``new``'s first waypoint (in place of the padding and the speed item
    before that waypoint: a vehicle in flight is past them, one at rest is started at the
    waypoint), and where ``new`` is shorter, the items after its end become speed items: after
    the last waypoint (the dock) they change nothing. Only the items that differ are sent; a
    mission the vehicle holds already is sent as its first waypoint, so that every new mission
    is acknowledged by the vehicle.
    """
    start, n_held = min(new.waypoints, default=0), len(held.items)
    if start < 1 or len(new.items) > n_held + 1:
        return None
    speed = spec.vehicle.speed_for("retreat")
    items = held.items[:start] + new.items[start:] + \
        [_speed_item(seq, speed) for seq in range(len(new.items), n_held)]
    changed = [seq for seq in range(start, len(items)) if seq >= n_held or items[seq] != held.items[seq]]
    first, last = (changed[0], changed[-1]) if changed else (start, start)
    return Mission(items, dict(new.waypoints)), first, last


def with_holds(spec: MissionSpec, mission: Mission, waits: dict[int, float],
               moved: dict[int, Cell] | None = None) -> Mission:
    """The same mission item for item, with waits at some waypoints and some waypoints moved.

    Keeping every item number is the point: a vehicle that takes it up in flight keeps its
    own item number, and whatever that number is (MISSION_CURRENT may lag a step behind),
    the item still means the waypoint it was flying to.
    """
    items, waypoints = list(mission.items), dict(mission.waypoints)
    for seq, cell in (moved or {}).items():
        waypoints[seq] = replace(waypoints[seq], cell=cell)
        items[seq] = _waypoint_item(spec, seq, cell, items[seq].param1)
    for seq, wait in waits.items():
        waypoints[seq] = replace(waypoints[seq], hold_s=wait)
        items[seq] = replace(items[seq], param1=float(wait))
    return Mission(items, waypoints)


def _home_item(spec: MissionSpec) -> MissionItem:
    lat, lon = spec.geo.to_global(*spec.grid.cell_to_local(spec.grid.dock))
    return _item(0, mavlink.MAV_CMD_NAV_WAYPOINT, x=_e7(lat), y=_e7(lon), z=0.0, frame=mavlink.MAV_FRAME_GLOBAL_INT)


def _speed_item(seq: int, speed: float) -> MissionItem:
    # param1 speed type 1 = ground speed (ArduPilot treats 0 and 1 alike for Sub); param3 -1 = no throttle change.
    return _item(seq, mavlink.MAV_CMD_DO_CHANGE_SPEED, p1=1.0, p2=float(speed), p3=-1.0,
                 frame=mavlink.MAV_FRAME_MISSION)


def _waypoint_item(spec: MissionSpec, seq: int, cell: Cell, hold_s: float = 0.0) -> MissionItem:
    lat, lon = spec.geo.to_global(*spec.grid.cell_to_local(cell))
    return _item(seq, mavlink.MAV_CMD_NAV_WAYPOINT, x=_e7(lat), y=_e7(lon), z=-abs(spec.vehicle.depth_m),
                 frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, p1=float(hold_s))


def _item(seq: int, command: int, *, frame: int, p1: float = 0.0, p2: float = 0.0, p3: float = 0.0,
          x: int = 0, y: int = 0, z: float = 0.0) -> MissionItem:
    return MissionItem(seq=seq, frame=frame, command=command, current=0, autocontinue=1,
                       param1=p1, param2=p2, param3=p3, param4=0.0, x=x, y=y, z=z)


def _e7(deg: float) -> int:
    return int(round(deg * 1e7))
