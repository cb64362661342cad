"""Range readings to planner cells, and the virtual sonar for vehicles that have none.

ArduSub SITL has no obstacles, so ``--virtual-sonar MAP`` makes the agent take its range
readings from a map at the vehicle's reported position instead of from the vehicle. It uses
:func:`sweep.cast_rays`, the very function the emulator's sonar uses, so a SITL run meets
the same obstacles an emulator run does.
"""
from __future__ import annotations

from dataclasses import dataclass
from collections import Counter
from typing import Callable, Iterable

from .geometry import Cell, GridFrame
from .sweep import cast_rays, sweep_evidence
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
    bearing (for a body-frame sonar, with the heading of that instant). Readings taken at the
    same instant and range limit (one sweep) are placed once and traced together.
    ``tolerance_m`` absorbs centimetre quantisation and pose error (see
    :func:`geometry.ray_cells`). Cells off the grid are left out: the grid is the whole world
    the planner knows.

    Where beams disagree about a cell, they are weighed (:func:`sweep.sweep_evidence`): the
    cell is an obstacle if the echoes blaming it outweigh the beams that passed through it,
    and free only if no echo blames it; a tie leaves it unknown, which the planner treats as
    blocked. But a short echo (range noise beyond the tolerance, a spurious echo) lands on a
    free cell the other beams of the sweep see through; since the planner's obstacles are
    permanent, letting it win would wall off free water for good (around the dock, it boxed
    the vehicle in). Over a mission, :class:`evidence.Evidence` weighs every sweep together.
    """
    passes, blames = sweep_counts(readings, place, frame, tolerance_m)
    inside = lambda c: 0 <= c[0] < shape[0] and 0 <= c[1] < shape[1]  # noqa: E731
    obstacles = frozenset(c for c, w in blames.items() if w > passes[c] and inside(c))
    free = frozenset(c for c in passes if c not in blames and inside(c))
    return Observation(free, obstacles)


def sweep_counts(
    readings: Iterable[RangeReading],
    place: Callable[[RangeReading], tuple[Pose, float] | None],
    frame: GridFrame,
    tolerance_m: float = 0.05,
) -> tuple[Counter, Counter]:
    """Per-cell beams that passed through and echoes that blamed it, over a batch of readings
    (see :func:`readings_to_cells`); cells may lie off the grid."""
    passes: Counter = Counter()
    blames: Counter = Counter()
    groups: dict[tuple[float, float, bool], list[RangeReading]] = {}
    for r in readings:
        groups.setdefault((r.t, r.max_m, r.relative), []).append(r)
    for group in groups.values():
        placed = place(group[0])
        if placed is None:
            continue
        pose, bearing0 = placed
        offset = bearing0 - group[0].bearing_deg
        origin = frame.local_to_grid(pose.north, pose.east)
        ev = sweep_evidence(origin, [r.bearing_deg + offset for r in group],
                            [r.distance_m / frame.cell_m for r in group], group[0].max_m / frame.cell_m,
                            tolerance_m / frame.cell_m)
        passes.update(ev.passes)
        blames.update(ev.blames)
    return passes, blames


@dataclass(frozen=True)
class VirtualSonar:
    """A 360° scanning sonar simulated against a map, from the vehicle's reported pose."""

    world: GridMap
    range_m: float = 5.0
    beams: int = 72

    def sweep(self, pose: Pose) -> list[RangeReading]:
        frame = self.world.frame
        origin = frame.local_to_grid(pose.north, pose.east)
        bearings = [i * 360.0 / self.beams for i in range(self.beams)]
        dist = cast_rays(self.world.blocked, origin, bearings, self.range_m / frame.cell_m) * frame.cell_m
        return [RangeReading(pose.t, b, float(d), self.range_m) for b, d in zip(bearings, dist)]
