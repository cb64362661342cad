"""Shared geometry: grid cells, local metres, lat/lon, and exact segment/ray traversal.

Conventions used everywhere in the project (planner, agent and emulator):

* A cell is ``(row, col)``; row 0 is the north-most row and columns grow to the east.
* *Grid coordinates* ``(gx, gy)`` are continuous: cell ``(r, c)`` is the square
  ``c <= gx <= c + 1``, ``r <= gy <= r + 1``, so its centre is ``(c + 0.5, r + 0.5)``.
* *Local metres* ``(north, east)`` have their origin at the centre of the dock cell:
  ``north = (dock_row - row) * cell_m`` and ``east = (col - dock_col) * cell_m``.
* Bearings are in degrees clockwise from north, as a compass reads them.

Traversal is exact (no sampling): a segment is cut at every grid line it crosses, so a
segment touches a cell's interior if and only if one of its pieces lies inside that cell.
This is what lets tests demand that no path ever cuts through an obstacle cell.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterator

import numpy as np

Cell = tuple[int, int]

# ArduPilot's metres per 1e-7 degree of latitude (LOCATION_SCALING_FACTOR); using the same
# flat-earth conversion as the autopilot keeps our waypoints where the vehicle thinks they are.
_M_PER_E7 = 0.011131884502145034


@dataclass(frozen=True)
class GridFrame:
    """Links grid cells to local metres around the dock."""

    dock: Cell
    cell_m: float = 1.0

    def cell_to_local(self, cell: Cell) -> tuple[float, float]:
        """Centre of ``cell`` as (north, east) metres from the dock centre."""
        row, col = cell
        return ((self.dock[0] - row) * self.cell_m, (col - self.dock[1]) * self.cell_m)

    def local_to_grid(self, north: float, east: float) -> tuple[float, float]:
        """Local metres to continuous grid coordinates (gx, gy)."""
        gx = self.dock[1] + 0.5 + east / self.cell_m
        gy = self.dock[0] + 0.5 - north / self.cell_m
        return gx, gy

    def grid_to_local(self, gx: float, gy: float) -> tuple[float, float]:
        north = (self.dock[0] + 0.5 - gy) * self.cell_m
        east = (gx - self.dock[1] - 0.5) * self.cell_m
        return north, east

    def local_to_cell(self, north: float, east: float) -> Cell:
        """The cell containing a local point (points on a boundary go south/east)."""
        gx, gy = self.local_to_grid(north, east)
        return (math.floor(gy), math.floor(gx))


@dataclass(frozen=True)
class GeoFrame:
    """Flat-earth conversion between local (north, east) metres and lat/lon, as ArduPilot does."""

    home_lat: float
    home_lon: float

    def to_global(self, north: float, east: float) -> tuple[float, float]:
        lat = self.home_lat + north / _M_PER_E7 * 1e-7
        lon = self.home_lon + east / (_M_PER_E7 * self._lon_scale()) * 1e-7
        return lat, lon

    def to_local(self, lat: float, lon: float) -> tuple[float, float]:
        north = (lat - self.home_lat) * 1e7 * _M_PER_E7
        east = (lon - self.home_lon) * 1e7 * _M_PER_E7 * self._lon_scale()
        return north, east

    def _lon_scale(self) -> float:
        return max(math.cos(math.radians(self.home_lat)), 0.01)


def cell_centre(cell: Cell) -> tuple[float, float]:
    """Grid coordinates (gx, gy) of a cell's centre."""
    return cell[1] + 0.5, cell[0] + 0.5


def bearing_vector(bearing_deg: float) -> tuple[float, float]:
    """Unit step in grid coordinates for a compass bearing (north is -gy)."""
    rad = math.radians(bearing_deg)
    return math.sin(rad), -math.cos(rad)


def _crossings(p: float, d: float) -> Iterator[float]:
    """Parameters t in (0, 1) where p + t*d crosses an integer grid line."""
    if d == 0.0:
        return iter(())
    first = math.floor(p) + 1 if d > 0 else math.ceil(p) - 1
    last = p + d
    values = []
    k = first
    step = 1 if d > 0 else -1
    while (k < last) if d > 0 else (k > last):
        values.append((k - p) / d)
        k += step
    return iter(values)


def segment_pieces(a: tuple[float, float], b: tuple[float, float]) -> list[tuple[float, float, Cell]]:
    """Cut segment a->b (grid coordinates) at grid lines.

    Returns ``(t0, t1, cell)`` for each piece of positive length, in order from ``a``. A
    piece lying exactly on a grid line is reported for the cell on its +x / +y side;
    callers that care about grazing use :func:`segment_blocked`, which checks both sides.
    """
    (ax, ay), (bx, by) = a, b
    dx, dy = bx - ax, by - ay
    ts = sorted({0.0, 1.0, *_crossings(ax, dx), *_crossings(ay, dy)})
    pieces = []
    for t0, t1 in zip(ts, ts[1:]):
        if t1 - t0 <= 1e-12:
            continue
        tm = 0.5 * (t0 + t1)
        pieces.append((t0, t1, (math.floor(ay + tm * dy), math.floor(ax + tm * dx))))
    return pieces


def segment_blocked(blocked: np.ndarray, a: tuple[float, float], b: tuple[float, float]) -> bool:
    """True if segment a->b cuts the interior of a blocked cell, or squeezes between two.

    ``blocked`` is a boolean (rows, cols) array; outside the array counts as blocked.
    A segment running along a grid line is blocked only if the cells on *both* sides are
    blocked (sliding along a wall is fine); a segment passing exactly through a grid vertex
    is blocked if the two cells it passes between (diagonally) are both blocked.
    """
    rows, cols = blocked.shape

    def bad(r: int, c: int) -> bool:
        return not (0 <= r < rows and 0 <= c < cols) or bool(blocked[r, c])

    (ax, ay), (bx, by) = a, b
    dx, dy = bx - ax, by - ay
    for t0, t1, (r, c) in segment_pieces(a, b):
        tm = 0.5 * (t0 + t1)
        mx, my = ax + tm * dx, ay + tm * dy
        on_v = dx == 0.0 and mx == math.floor(mx)
        on_h = dy == 0.0 and my == math.floor(my)
        if on_v:
            if bad(r, c) and bad(r, c - 1):
                return True
        elif on_h:
            if bad(r, c) and bad(r - 1, c):
                return True
        elif bad(r, c):
            return True
    return _squeezes(bad, a, b)


def _squeezes(bad, a: tuple[float, float], b: tuple[float, float]) -> bool:
    """Does the segment pass through a grid vertex between two diagonal blocked cells?"""
    (ax, ay), (bx, by) = a, b
    dx, dy = bx - ax, by - ay
    if dx == 0.0 or dy == 0.0:
        return False
    for t in _crossings(ax, dx):
        y = ay + t * dy
        if abs(y - round(y)) > 1e-9 or not 0.0 < t < 1.0:
            continue
        vx, vy = round(ax + t * dx), round(y)
        # Cells around vertex (vx, vy): NW=(vy-1,vx-1) NE=(vy-1,vx) SW=(vy,vx-1) SE=(vy,vx).
        # Moving with dx*dy > 0 (down-right or up-left) the segment passes between NE and SW.
        if dx * dy > 0:
            if bad(vy - 1, vx) and bad(vy, vx - 1):
                return True
        elif bad(vy - 1, vx - 1) and bad(vy, vx):
            return True
    return False


def cast_ray(
    blocked: np.ndarray,
    origin: tuple[float, float],
    bearing_deg: float,
    max_range: float,
) -> float:
    """Distance (grid units) from ``origin`` along ``bearing_deg`` to the first blocked cell.

    Returns ``max_range`` if nothing blocks the ray within it. Outside the array counts as
    blocked, so the map's edge behaves like a wall. The emulator's sonar and the agent's
    virtual sonar both use this one function.
    """
    rows, cols = blocked.shape
    for t0, _t1, (r, c) in segment_pieces(origin, _along(origin, bearing_deg, max_range)):
        if not (0 <= r < rows and 0 <= c < cols) or blocked[r, c]:
            return t0 * max_range
    return max_range


def ray_cells(
    origin: tuple[float, float],
    bearing_deg: float,
    distance: float,
    max_range: float,
    tolerance: float = 1e-6,
) -> tuple[list[Cell], Cell | None]:
    """Turn one range reading into cells: those seen free, and the cell hit (if any).

    Obstacles fill whole cells, so an echo comes from the boundary where the ray enters an
    obstacle cell, and every cell the ray entered clearly before the echo is free.
    ``tolerance`` (grid units) absorbs range quantisation and pose error:

    * free: cells entered more than ``tolerance`` before the echo;
    * hit: the cell entered at the one boundary crossing within ``tolerance`` of the echo
      (the cell at ``distance + tolerance`` if none is that close). Where two crossings are
      that close (the ray passes near a corner) the reading cannot say which cell echoed, so
      it claims no obstacle: the cells stay unknown and other rays settle them.

    A reading at max range saw nothing, so every cell it crossed is free. A cell whose corner
    the ray only clips (less than :data:`MIN_CHORD` of it) is not seen free, except the
    vehicle's own.
    """
    if distance >= max_range - 1e-9:
        pieces = segment_pieces(origin, _along(origin, bearing_deg, max_range))
        return _distinct(cell for i, (t0, t1, cell) in enumerate(pieces)
                         if (t1 - t0) * max_range > 1e-6 and _crossed(i, t0, t1, max_range)), None
    reach = distance + tolerance
    pieces = segment_pieces(origin, _along(origin, bearing_deg, reach))
    free = _distinct(cell for i, (t0, t1, cell) in enumerate(pieces)
                     if t0 * reach < distance - tolerance and _crossed(i, t0, t1, reach))
    near = [i for i in range(1, len(pieces)) if abs(pieces[i][0] * reach - distance) <= tolerance]
    if len(near) > 1:
        return free, None
    hit = pieces[near[0] if near else -1][2]
    return [c for c in free if c != hit], hit


# A beam clips the corner of a cell for a few centimetres: with the heading a degree off, the
# beam that really ended on an obstacle's face is placed through its corner. Such clips say
# nothing about the cell (an obstacle taken for free water is a collision): only a beam that
# crosses this much of a cell (grid units) sees it free.
MIN_CHORD = 0.3


def _crossed(index: int, t0: float, t1: float, length: float) -> bool:
    return index == 0 or (t1 - t0) * length >= MIN_CHORD


def _along(origin: tuple[float, float], bearing_deg: float, length: float) -> tuple[float, float]:
    ux, uy = bearing_vector(bearing_deg)
    return origin[0] + ux * length, origin[1] + uy * length


def _distinct(cells) -> list[Cell]:
    out: list[Cell] = []
    for cell in cells:
        if not out or out[-1] != cell:
            out.append(cell)
    return out
