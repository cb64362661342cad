"""Copies and saved state of the planner: cheap look-ahead copies, and plain JSON to resume from.

A mixin of :class:`~epsplus_agent.planner.epsplus.EpsilonStarPlus`. A saved state holds what
cannot be derived (the grid's arrays, position, plan, books of given-up cells); the counts,
the lattice and the home field are rebuilt from the arrays on loading.
"""
from __future__ import annotations

import base64
from typing import TYPE_CHECKING

import numpy as np

from .config import PlannerConfig
from .grid import U

if TYPE_CHECKING:
    from .epsplus import EpsilonStarPlus


class SavedState:
    """``copy``, ``to_dict`` and ``from_dict`` of :class:`EpsilonStarPlus`."""

    def copy(self) -> "EpsilonStarPlus":
        new = type(self).__new__(type(self))
        new.__dict__.update(self.__dict__)
        new.grid = self.grid.copy()
        new.maps = self.maps.copy()
        new.vis = self.vis.copy(new.grid.blocked)
        new._changed = list(self._changed)
        self._own_fields = new._own_fields = False
        new.plan = list(self.plan)
        new.deferred, new.beyond, new.lengths = dict(self.deferred), dict(self.beyond), dict(self.lengths)
        return new

    _ARRAYS = ("states", "sensed", "blocked", "excluded", "target")
    _SCALARS = ("energy_left", "trips", "done", "needs_recharge", "phase", "etm_state", "trip_covered",
                "covered", "epoch")

    def to_dict(self) -> dict:
        """Everything needed to carry on after a crash, as plain JSON types."""
        d = {"config": self.config.to_dict(), "position": list(self.position), "heading": list(self.heading)}
        d.update({k: getattr(self, k) for k in self._SCALARS})
        d["arrays"] = {k: pack(getattr(self.grid, k)) for k in self._ARRAYS}
        d["plan"] = [list(c) for c in self.plan]
        d["goal"] = list(self.goal) if self.goal is not None else None
        d["retreat_from"] = list(self.retreat_from) if self.retreat_from is not None else None
        d["retreat_heading"] = list(self.retreat_heading)
        d["progress"] = self.last_trip_progressed
        d["deferred"] = [[r, c, ep] for (r, c), ep in sorted(self.deferred.items())]
        d["beyond"] = [[r, c, ep] for (r, c), ep in sorted(self.beyond.items())]
        d["lengths"] = dict(self.lengths)
        d["turns"], d["turn_energy"], d["moving"] = self.turns, self.turn_energy, list(self.moving)
        d["safe"] = None if self._safe is None else [list(self._safe[0]), [list(c) for c in self._safe[1]]]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "EpsilonStarPlus":
        p = cls(PlannerConfig.from_dict(d["config"]))
        for k in cls._ARRAYS:
            getattr(p.grid, k)[...] = unpack(d["arrays"][k], p.grid.shape)
        for k in cls._SCALARS:
            setattr(p, k, d[k])
        p.position, p.heading = tuple(d["position"]), tuple(d["heading"])
        p.plan = [tuple(c) for c in d["plan"]]
        p.goal = tuple(d["goal"]) if d["goal"] is not None else None
        p.retreat_from = tuple(d["retreat_from"]) if d["retreat_from"] is not None else None
        p.retreat_heading = tuple(d["retreat_heading"])
        p._progress = d["progress"]
        p.deferred = {(r, c): ep for r, c, ep in d["deferred"]}
        p.beyond = {(r, c): ep for r, c, ep in d["beyond"]}
        p.lengths = dict(d["lengths"])
        p.turns = int(d.get("turns", 0))  # state files from before turns were priced have none of these
        p.turn_energy = float(d.get("turn_energy", 0.0))
        p.moving = tuple(d.get("moving", p.heading))
        safe = d.get("safe")
        p._safe = None if safe is None else (tuple(safe[0]), [tuple(c) for c in safe[1]])
        g = p.grid
        p.maps.recount((g.states == U) & ~g.excluded, g.target)
        p._changed, p._lost_free = [], False
        for r, c in np.argwhere(~g.blocked):
            p.lattice.set_free((int(r), int(c)), True)
        p.home.rebuild()
        return p


def pack(a: np.ndarray) -> str:
    """A grid-sized array as base64 text, for JSON state files."""
    return base64.b64encode(np.ascontiguousarray(a).tobytes()).decode("ascii")


def unpack(s: str, shape: tuple[int, int], dtype=np.uint8) -> np.ndarray:
    """:func:`pack`'s text back into an array (read-only: it is a view of the decoded bytes)."""
    return np.frombuffer(base64.b64decode(s), dtype=dtype).reshape(shape)
