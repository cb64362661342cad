"""Range readings to planner cells, and the virtual sonar for vehicles that have none.

ArduSub SITL has no obstacles, so ``--virtual-sonar MAP`` makes the agent take its range
readings from a map at the vehicle's reported position instead of from the vehicle. It uses
:func:`geometry.cast_ray`, the very function the emulator's sonar uses, so a SITL run meets
the same obstacles an emulator run does.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterable

from .geometry import Cell, GridFrame, cast_ray, ray_cells
from .telemetry import Pose, RangeReading
from .world import GridMap


@dataclass(frozen=True)
class Observation:
    free: frozenset[Cell]
    obstacles: frozenset[Cell]


def readings_to_cells(
    readings: Iterable[RangeReading],
    place: Callable[[RangeReading], tuple[Pose, float] | None],
    frame: GridFrame,
    shape: tuple[int, int],
    tolerance_m: float = 0.05,
) -> Observation:
    """Cells seen free and cells seen blocked by a batch of readings.

    ``place`` gives the pose the vehicle had when a reading was taken and the beam's compass
    bearing (for a body-frame sonar, with the heading of that instant). ``tolerance_m``
    absorbs centimetre quantisation and pose error: free space is claimed only up to the echo
    minus the tolerance, and the obstacle is looked up just beyond the echo. Cells off the
    grid are left out: the grid is the whole world the planner knows.
    """
    rows, cols = shape
    free: set[Cell] = set()
    hits: set[Cell] = set()
    tol = tolerance_m / frame.cell_m
    for reading in readings:
        placed = place(reading)
        if placed is None:
            continue
        pose, bearing = placed
        origin = frame.local_to_grid(pose.north, pose.east)
        cells, hit = ray_cells(origin, bearing, reading.distance_m / frame.cell_m,
                               reading.max_m / frame.cell_m, tol)
        free.update(c for c in cells if 0 <= c[0] < rows and 0 <= c[1] < cols)
        if hit is not None and 0 <= hit[0] < rows and 0 <= hit[1] < cols:
            hits.add(hit)
    return Observation(frozenset(free - hits), frozenset(hits))


@dataclass(frozen=True)
class VirtualSonar:
    """A 360° scanning sonar simulated against a map, from the vehicle's reported pose."""

    world: GridMap
    range_m: float = 5.0
    beams: int = 72

    def sweep(self, pose: Pose) -> list[RangeReading]:
        frame = self.world.frame
        origin = frame.local_to_grid(pose.north, pose.east)
        max_cells = self.range_m / frame.cell_m
        step = 360.0 / self.beams
        out = []
        for i in range(self.beams):
            bearing = i * step
            d = cast_ray(self.world.blocked, origin, bearing, max_cells) * frame.cell_m
            out.append(RangeReading(pose.t, bearing, d, self.range_m))
        return out
