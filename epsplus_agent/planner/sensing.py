"""Observations from range readings, and the simulated 360° sonar of the offline harness.

A range reading (origin, bearing, range, max range) becomes cells seen free and at most one
cell hit, through :func:`geometry.ray_cells`. The simulated sensor casts ``beams`` rays
evenly spaced from north (72 = every 5°, like the emulator's OBSTACLE_DISTANCE sectors) with
:func:`geometry.cast_ray` on the ground truth, so offline and online runs see alike.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..geometry import Cell, cast_ray, cell_centre, ray_cells


@dataclass
class Observation:
    free: set[Cell] = field(default_factory=set)
    obstacles: set[Cell] = field(default_factory=set)

    def add_reading(self, origin: tuple[float, float], bearing_deg: float, distance: float,
                    max_range: float) -> None:
        """Add one range reading (grid units) taken from ``origin`` (grid coordinates)."""
        free, hit = ray_cells(origin, bearing_deg, distance, max_range)
        self.free.update(free)
        if hit is not None:
            self.obstacles.add(hit)


def reading_cells(origin: tuple[float, float], bearing_deg: float, distance: float,
                  max_range: float) -> tuple[list[Cell], Cell | None]:
    """One range reading as (cells seen free, cell hit or None)."""
    return ray_cells(origin, bearing_deg, distance, max_range)


@dataclass(frozen=True)
class SimulatedSonar:
    """A 360° range sensor on a ground-truth map, for the offline harness."""

    truth: np.ndarray = field(repr=False)  # bool (rows, cols), True = obstacle
    range_cells: float = 5.0
    beams: int = 72

    def sense(self, cell: Cell) -> Observation:
        """Everything the sensor reports from the centre of ``cell`` (which is free)."""
        obs = Observation(free={cell})
        origin = cell_centre(cell)
        rows, cols = self.truth.shape
        for k in range(self.beams):
            bearing = 360.0 * k / self.beams
            distance = cast_ray(self.truth, origin, bearing, self.range_cells)
            obs.add_reading(origin, bearing, distance, self.range_cells)
        obs.free = {c for c in obs.free if 0 <= c[0] < rows and 0 <= c[1] < cols}
        obs.obstacles = {c for c in obs.obstacles if 0 <= c[0] < rows and 0 <= c[1] < cols}
        return obs
