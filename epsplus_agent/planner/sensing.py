"""Observations from range readings, and the simulated 360° sonar of the offline harness.

A range reading (origin, bearing, range, max range) becomes cells seen free and at most one
cell hit, through :func:`geometry.ray_cells`. The simulated sensor casts ``beams`` rays
evenly spaced from north (72 = every 5°, like the emulator's OBSTACLE_DISTANCE sectors) with
:func:`sweep.cast_rays` on the ground truth, so offline and online runs see alike.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..geometry import Cell, cell_centre
from ..sweep import cast_rays, sweep_cells


@dataclass
class Observation:
    free: set[Cell] = field(default_factory=set)
    obstacles: set[Cell] = field(default_factory=set)


@dataclass(frozen=True)
class SimulatedSonar:
    """A 360° range sensor on a ground-truth map, for the offline harness."""

    truth: np.ndarray = field(repr=False)  # bool (rows, cols), True = obstacle
    range_cells: float = 5.0
    beams: int = 72

    def sense(self, cell: Cell) -> Observation:
        """Everything the sensor reports from the centre of ``cell`` (which is free)."""
        origin = cell_centre(cell)
        rows, cols = self.truth.shape
        bearings = [360.0 * k / self.beams for k in range(self.beams)]
        free, hits = sweep_cells(origin, bearings, cast_rays(self.truth, origin, bearings, self.range_cells),
                                 self.range_cells)
        inside = lambda c: 0 <= c[0] < rows and 0 <= c[1] < cols  # noqa: E731
        return Observation({cell} | {c for c in free if inside(c)}, {c for c in hits if inside(c)})
