"""The ε*+ energy model (Definition 3 of the paper): energy is proportional to path length.

Coverage moves cost ``coverage_per_m`` per metre (the paper: twice the travel rate); advance
and retreat moves cost ``travel_per_m``. Tasking a cell costs nothing by itself: only motion
is charged, so a cell reached at the end of an advance is covered at the travel rate.
"""
from __future__ import annotations

from dataclasses import dataclass

SEGMENTS = ("coverage", "advance", "retreat")


@dataclass(frozen=True)
class EnergyModel:
    capacity: float = 320.0  # E0, energy units for a full charge
    coverage_per_m: float = 1.0
    travel_per_m: float = 0.5  # advance and retreat
    reserve: float = 0.0  # never plan below this much energy left

    def __post_init__(self) -> None:
        if not self.capacity > 0:
            raise ValueError(f"energy capacity must be positive, got {self.capacity}")
        if not (self.coverage_per_m > 0 and self.travel_per_m > 0):
            raise ValueError(
                f"energy rates must be positive, got coverage {self.coverage_per_m}, travel {self.travel_per_m}"
            )
        if not 0 <= self.reserve < self.capacity:
            raise ValueError(f"reserve must be in [0, capacity), got {self.reserve}")

    def rate(self, segment: str) -> float:
        if segment == "coverage":
            return self.coverage_per_m
        if segment in ("advance", "retreat"):
            return self.travel_per_m
        raise ValueError(f"unknown segment kind {segment!r}, expected one of {SEGMENTS}")

    def cost(self, metres: float, segment: str) -> float:
        """Energy to move ``metres`` on a segment of kind ``segment``."""
        return metres * self.rate(segment)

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
        }
