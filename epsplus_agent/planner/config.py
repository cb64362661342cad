"""The planner's plain data: its configuration (checked on construction) and the steps it emits.

Kept apart from the planner so that callers that only build a configuration or read steps
need none of the planning code; ``epsplus`` re-exports both names.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

from ..geometry import Cell
from .energy import EnergyModel

_EPS = 1e-9  # tolerance of the energy comparisons (shared by the monitor and the trip start)
STRATEGIES = ("epsplus", "resume", "wavefront")


@dataclass(frozen=True)
class PlannerConfig:
    shape: tuple[int, int]
    dock: Cell
    cell_m: float = 1.0
    energy: EnergyModel = field(default_factory=EnergyModel)
    strategy: str = "wavefront"  # see docs/algorithm.md: "epsplus" is the paper's ε*+
    level0_radius: int = 3
    coarse_radius: int = 1
    turn_weight: float = 1 / 90  # C_Tu per degree, with C_Tr = 1 per cell
    restart: str = "plateau"  # "plateau" (default) or "coarse" (paper-literal p_U*mean(B) climb)

    def __post_init__(self) -> None:
        rows, cols = self.shape
        if rows <= 0 or cols <= 0:
            raise ValueError(f"grid shape must be positive, got {self.shape}")
        if not (0 <= self.dock[0] < rows and 0 <= self.dock[1] < cols):
            raise ValueError(f"dock {self.dock} is outside the {rows} x {cols} grid")
        if not self.cell_m > 0:
            raise ValueError(f"cell size must be positive, got {self.cell_m}")
        if self.strategy not in STRATEGIES:
            raise ValueError(f"strategy must be one of {STRATEGIES}, got {self.strategy!r}")
        if self.restart not in ("plateau", "coarse"):
            raise ValueError(f"restart must be 'plateau' or 'coarse', got {self.restart!r}")
        if self.level0_radius < 1 or self.coarse_radius < 1:
            raise ValueError("neighbourhood radii must be >= 1")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["shape"], d["dock"] = list(self.shape), list(self.dock)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "PlannerConfig":
        d = dict(d)
        d["shape"], d["dock"] = tuple(d["shape"]), tuple(d["dock"])
        d["energy"] = EnergyModel(**d["energy"])
        return cls(**d)


@dataclass(frozen=True)
class Step:
    cell: Cell
    segment: str  # "coverage" | "advance" | "retreat"
    energy_left: float  # model energy left on arrival
    covers: bool  # the cell is tasked (marked explored) on arrival
