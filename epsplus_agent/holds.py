"""Hold points: how a vehicle flying a mission is brought to rest for the next one.

A plan that turns away before the waypoint the vehicle flies to cannot be joined in flight
(:mod:`takeover`). The vehicle is then put on a hold point first: the mission in flight, item for
item, with waits at two waypoints ahead (never the loaded one, which ArduSub flies to its end
whatever it is sent), so that if the agent dies the vehicle waits, then flies the old leg and its
fail-safe tail home. Pure decisions over an :class:`~takeover.InFlight` snapshot: no clock, no link.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from .geometry import Cell, cell_centre
from .mission import Mission, MissionSpec, Waypoint, with_holds
from .takeover import InFlight

FAR_HOLD_M = 2.0  # a wait more than this beyond the upload's reach is moved nearer, or becomes a stop


@dataclass(frozen=True)
class HoldPoint:
    """Where a vehicle waits for its next mission: the item it waits on, and the cell."""

    seq: int
    cell: Cell


def hold_mission(flight: InFlight, spec: MissionSpec) -> tuple[Mission | None, str]:
    """The mission in flight with waits at two waypoints ahead, or None and why (use GUIDED).

    The first wait is at the first waypoint the vehicle cannot reach before the upload
    lands (moved back along its segment to the planned cell where that distance runs out,
    if the way on from there is clear); the second, at the waypoint after it, catches a
    vehicle that got past the first while the upload was slow.

    Never at the waypoint the vehicle is flying to: ArduSub keeps the command it has
    loaded, so a wait or a move there would never happen. The earliest hold is the next
    item, moved back onto the loaded waypoint where the way on is clear: the vehicle then
    stops where its current leg ends.
    """
    ahead = flight.ahead()
    if not ahead:
        return None, "no waypoint ahead"
    wps = flight.mission.waypoints
    if not flight.clear_from_here(wps[ahead[0]].cell):
        return None, "the way ahead is no longer clear"
    reach = flight.upload_reach(flight.typical_upload_s, wps[ahead[0]].segment)
    prev, i, loaded = (flight.pose.north, flight.pose.east), 0, flight.seq
    while i + 1 < len(ahead) and (ahead[i] <= loaded
                                  or math.dist(prev, flight.frame.cell_to_local(wps[ahead[i]].cell)) < reach):
        reach -= math.dist(prev, flight.frame.cell_to_local(wps[ahead[i]].cell))
        prev, i = flight.frame.cell_to_local(wps[ahead[i]].cell), i + 1
    if ahead[i] <= loaded:
        return None, "only the waypoint the vehicle has loaded is ahead"
    moved = {}
    cell = _hold_cell(flight, prev, wps[ahead[i - 1]] if i else None, wps[ahead[i]], reach)
    if wps[ahead[i]].tail:
        # not on the way home: the vehicle would fly towards the dock, wait, and fly all the
        # way back. Where its loaded leg ends instead.
        cell = wps[ahead[i - 1]].cell if i else flight.committed
        if i + 1 >= len(ahead) or not flight.clear(cell_centre(cell), wps[ahead[i + 1]].cell):
            return None, "the first wait ahead would be on the way home"
    if cell != wps[ahead[i]].cell and i + 1 < len(ahead) and flight.clear(cell_centre(cell), wps[ahead[i + 1]].cell):
        moved[ahead[i]] = cell
    if ahead[i] not in moved and math.dist(prev, flight.frame.cell_to_local(wps[ahead[i]].cell)) > reach + FAR_HOLD_M:
        # a long way with no planned cell on it (a transit): where the reach runs out, or a stop
        # (den312d: a wait 33 cells on, flown there and back, docked at 2 %)
        cell = _cell_along(flight, prev, wps[ahead[i]].cell, reach)
        way_on = wps[ahead[i + 1]].cell if i + 1 < len(ahead) else wps[ahead[i]].cell
        if flight.blocked[cell] or not flight.clear(flight.frame.local_to_grid(*prev), cell) or \
                not flight.clear(cell_centre(cell), way_on):
            return None, "the first wait ahead is far down a long leg"
        moved[ahead[i]] = cell
    # whole seconds: ArduPilot keeps a waypoint's hold time as an integer
    wait = float(math.ceil(min(flight.opts.hold_max_s, max(flight.opts.hold_min_s, 3 * flight.slowest_upload_s))))
    return with_holds(spec, flight.mission, {q: wait for q in ahead[i:i + 2]}, moved), ""

def _cell_along(flight: InFlight, start: tuple[float, float], goal: Cell, metres: float) -> Cell:
    """The cell ``metres`` along the straight way from ``start`` (local metres) to ``goal``."""
    end = flight.frame.cell_to_local(goal)
    t = min(1.0, max(metres, 0.0) / max(math.dist(start, end), 1e-9))
    return flight.frame.local_to_cell(start[0] + t * (end[0] - start[0]), start[1] + t * (end[1] - start[1]))

def _hold_cell(flight: InFlight, start: tuple[float, float], start_wp: Waypoint | None, target_wp: Waypoint,
               reach: float) -> Cell:
    """The first planned cell at least ``reach`` metres along the straight way ``start`` -> ``target``.

    Only the planned steps of that very segment count: those between the waypoint it starts
    from and the target, in the leg's order (a leg that later comes back across the segment
    must not lend it a cell the vehicle would reach only at the end of the leg).
    """
    target = target_wp.cell
    last = flight.leg_index(target_wp)
    if last is None:
        return target  # a detour point: no planned cells on its way
    first = flight.leg_index(start_wp) if start_wp is not None else None
    goal = flight.frame.cell_to_local(target)
    straight = math.dist(start, goal)
    for step in flight.leg[(first or 0):last]:
        p = flight.frame.cell_to_local(step.cell)
        if math.dist(start, p) + math.dist(p, goal) <= straight + 0.1 and math.dist(start, p) >= reach:
            return step.cell
    return target


def waiting_at(holds: dict[int, Waypoint], seq: int | None, at_rest_near: Callable[[Cell], bool]) -> HoldPoint | None:
    """The hold point the vehicle waits on now (its item current, at rest on its cell), or None."""
    wp = holds.get(seq) if seq is not None else None
    if wp is None or not at_rest_near(wp.cell):
        return None
    return HoldPoint(seq, wp.cell)
