"""Range sensors: horizontal readings are rays cast against the hidden map (:func:`cast_rays`).

Readings come from the vehicle's true position; bearings are body-relative (0 = the
vehicle's heading, clockwise), converted to compass bearings for the ray-caster. Distances
leave here in metres; telemetry turns them into centimetres and MAVLink's conventions.
"""
from __future__ import annotations

import numpy as np

from epsplus_agent.geometry import GridFrame
from epsplus_agent.sweep import cast_rays


def horizontal_ranges(blocked: np.ndarray, frame: GridFrame, north: float, east: float,
                      heading_deg: float, relative_bearings: list[float], max_range_m: float) -> list[float]:
    """Distance in metres to the first obstacle along each body-relative bearing (max if none)."""
    origin = frame.local_to_grid(north, east)
    bearings = [(heading_deg + rel) % 360.0 for rel in relative_bearings]
    return (cast_rays(blocked, origin, bearings, max_range_m / frame.cell_m) * frame.cell_m).tolist()


def outside_map(blocked: np.ndarray, frame: GridFrame, north: float, east: float) -> bool:
    r, c = frame.local_to_cell(north, east)
    rows, cols = blocked.shape
    return not (0 <= r < rows and 0 <= c < cols)
