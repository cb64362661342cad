"""The ε*+ energy model (Definition 3 of the paper): energy is proportional to path length,
plus, where the vehicle must stop, a price per turn.

Coverage moves cost ``coverage_per_m`` per metre (the paper: twice the travel rate); advance
and retreat moves cost ``travel_per_m``. Tasking a cell costs nothing by itself: only motion
is charged, so a cell reached at the end of an advance is covered at the travel rate.

``per_turn`` and ``travel_per_turn`` (0 in the paper) are what a change of direction costs on top
of the metres, covering and in transit. ArduSub's S-curve navigator stops at every corner of a
mission (real SITL, 90° corners), and a vehicle whose battery is mostly hotel load pays for the
time that braking and accelerating again lose: on the emulator 1.06 s from coverage speed and
2.17 s from transit speed, 0.35 and 0.71 units (benchmarks/stop_cost.py). A model that counts
only metres plans trips the vehicle cannot fly: the agent learns the dearer metre from its
battery and flies more trips than the plan.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

SEGMENTS = ("coverage", "advance", "retreat")


@dataclass(frozen=True)
class EnergyModel:
    capacity: float = 320.0  # E0, energy units for a full charge
    coverage_per_m: float = 1.0
    travel_per_m: float = 0.5  # advance and retreat
    reserve: float = 0.0  # never plan below this much energy left
    per_turn: float = 0.0  # a change of direction (a stop at a waypoint) while covering, on top of the metres
    travel_per_turn: float | None = None  # the same in advance and retreat (None: per_turn)

    def __post_init__(self) -> None:
        if not self.capacity > 0:
            raise ValueError(f"energy capacity must be positive, got {self.capacity}")
        if not (self.coverage_per_m > 0 and self.travel_per_m > 0):
            raise ValueError(
                f"energy rates must be positive, got coverage {self.coverage_per_m}, travel {self.travel_per_m}"
            )
        if not 0 <= self.reserve < self.capacity:
            raise ValueError(f"reserve must be in [0, capacity), got {self.reserve}")
        for name in ("per_turn", "travel_per_turn"):
            value = getattr(self, name)
            if value is not None and not 0 <= value < self.capacity:
                raise ValueError(f"{name} must be in [0, capacity), got {value}")

    def rate(self, segment: str) -> float:
        if segment == "coverage":
            return self.coverage_per_m
        if segment in ("advance", "retreat"):
            return self.travel_per_m
        raise ValueError(f"unknown segment kind {segment!r}, expected one of {SEGMENTS}")

    def cost(self, metres: float, segment: str) -> float:
        """Energy to move ``metres`` on a segment of kind ``segment``."""
        return metres * self.rate(segment)

    def turn(self, segment: str) -> float:
        """Energy of a change of direction on a segment of kind ``segment``: a stop loses more
        time from transit speed than from coverage speed."""
        self.rate(segment)  # a kind it does not know is an error here too
        if segment == "coverage" or self.travel_per_turn is None:
            return self.per_turn
        return self.travel_per_turn

    def turns(self, n: float, segment: str) -> float:
        """Energy of ``n`` changes of direction on a segment of kind ``segment``."""
        return n * self.turn(segment)

    def scaled(self, factor: float) -> "EnergyModel":
        """Every cost (metres and turns) times ``factor``: a vehicle dearer than the model."""
        travel_turn = None if self.travel_per_turn is None else self.travel_per_turn * factor
        return replace(self, coverage_per_m=self.coverage_per_m * factor, travel_per_m=self.travel_per_m * factor,
                       per_turn=self.per_turn * factor, travel_per_turn=travel_turn)

    @property
    def usable(self) -> float:
        """Energy a full charge may spend before touching the reserve."""
        return self.capacity - self.reserve

    def to_dict(self) -> dict:
        return {
            "capacity": self.capacity,
            "coverage_per_m": self.coverage_per_m,
            "travel_per_m": self.travel_per_m,
            "reserve": self.reserve,
            "per_turn": self.per_turn,
            "travel_per_turn": self.travel_per_turn,
        }


def direction(a: tuple[int, int], b: tuple[int, int]) -> tuple[float, float] | None:
    """The unit vector of the move ``a`` -> ``b`` (None for a move of zero length)."""
    d = math.dist(a, b)
    return None if d == 0 else ((b[0] - a[0]) / d, (b[1] - a[1]) / d)


def turned(heading: tuple[float, float], a: tuple[int, int], b: tuple[int, int]) -> bool:
    """Does the move ``a`` -> ``b`` leave ``heading`` (a unit vector)? A move of zero length does not."""
    way = direction(a, b)
    return way is not None and abs(way[0] - heading[0]) + abs(way[1] - heading[1]) > 1e-9
