"""Ground-truth maps: MovingAI ``.map`` files and plain text grids.

The planner never sees these; the offline harness, the emulator and the virtual sonar do.
Two formats are read:

* MovingAI (``type octile`` / ``height`` / ``width`` / ``map`` header): ``.``, ``G``, ``S``
  are passable; ``@``, ``O``, ``T``, ``W`` are blocked.
* Plain text: ``.`` free, ``#`` obstacle, ``D`` the dock (free). Blank lines and lines
  starting with ``;`` are ignored.

Errors are :class:`MapError` with one line that names the file and the problem.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

from collections import deque

import numpy as np

from .errors import UserError
from .geometry import Cell, GridFrame

_MOVINGAI_FREE = set(".GS")
_MOVINGAI_BLOCKED = set("@OTW")


class MapError(UserError):
    """A map that cannot be used, with a one-line reason."""


@dataclass(frozen=True)
class GridMap:
    """A ground-truth occupancy grid with its dock and cell size."""

    blocked: np.ndarray = field(repr=False)  # bool (rows, cols), True = obstacle
    dock: Cell
    cell_m: float = 1.0
    name: str = "map"

    @property
    def shape(self) -> tuple[int, int]:
        return self.blocked.shape  # type: ignore[return-value]

    @cached_property
    def frame(self) -> GridFrame:
        """Made once (both are frozen): the emulator asks for it at every physics step."""
        return GridFrame(self.dock, self.cell_m)

    def free_cells(self) -> int:
        return int((~self.blocked).sum())

    def reachable_from_dock(self) -> np.ndarray:
        """Free cells 4-connected to the dock (what a complete coverage must visit).

        A breadth-first search; scipy's labelling only for big grids (importing it costs a
        fifth of a second, most of a small `plan`).
        """
        if self.blocked.size > 250_000:
            from scipy import ndimage

            labels, _ = ndimage.label(~self.blocked)
            return labels == labels[self.dock]
        return _flood(~self.blocked, self.dock)


def _flood(free: np.ndarray, start: Cell) -> np.ndarray:
    rows, cols = free.shape
    seen = np.zeros_like(free, dtype=bool)
    if not free[start]:
        return seen
    seen[start] = True
    todo = deque([start])
    while todo:
        r, c = todo.popleft()
        for n in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
            if 0 <= n[0] < rows and 0 <= n[1] < cols and free[n] and not seen[n]:
                seen[n] = True
                todo.append(n)
    return seen


def parse_map(text: str, name: str = "map") -> tuple[np.ndarray, Cell | None]:
    """Parse map text into (blocked array, dock from a ``D`` mark or None)."""
    lines = text.splitlines()
    if lines and lines[0].strip().lower().startswith("type"):
        return _parse_movingai(lines, name), None
    return _parse_plain(lines, name)


def _parse_movingai(lines: list[str], name: str) -> np.ndarray:
    header: dict[str, str] = {}
    i = 0
    while i < len(lines) and lines[i].strip().lower() != "map":
        parts = lines[i].split()
        if len(parts) != 2:
            raise MapError(f"{name}: bad MovingAI header line {i + 1}: {lines[i]!r}")
        header[parts[0].lower()] = parts[1]
        i += 1
    if i == len(lines):
        raise MapError(f"{name}: MovingAI header has no 'map' line")
    try:
        height, width = int(header["height"]), int(header["width"])
    except (KeyError, ValueError):
        raise MapError(f"{name}: MovingAI header needs integer 'height' and 'width'") from None
    rows = [ln.rstrip("\r\n") for ln in lines[i + 1 :] if ln.strip()]
    if len(rows) != height or height <= 0 or width <= 0:
        raise MapError(f"{name}: header says {height} rows, file has {len(rows)}")
    blocked = np.zeros((height, width), dtype=bool)
    for r, row in enumerate(rows):
        if len(row) != width:
            raise MapError(f"{name}: row {r} has {len(row)} cells, header says width {width}")
        for c, ch in enumerate(row):
            if ch in _MOVINGAI_BLOCKED:
                blocked[r, c] = True
            elif ch not in _MOVINGAI_FREE:
                raise MapError(f"{name}: unknown map character {ch!r} at row {r}, col {c}")
    return blocked


def _parse_plain(lines: list[str], name: str) -> tuple[np.ndarray, Cell | None]:
    rows = [ln.rstrip("\r\n") for ln in lines if ln.strip() and not ln.lstrip().startswith(";")]
    if not rows:
        raise MapError(f"{name}: the map is empty")
    width = len(rows[0])
    blocked = np.zeros((len(rows), width), dtype=bool)
    dock: Cell | None = None
    for r, row in enumerate(rows):
        if len(row) != width:
            raise MapError(f"{name}: row {r} has {len(row)} cells, row 0 has {width}")
        for c, ch in enumerate(row):
            if ch == "#":
                blocked[r, c] = True
            elif ch == "D":
                if dock is not None:
                    raise MapError(f"{name}: more than one dock 'D' (at {dock} and {(r, c)})")
                dock = (r, c)
            elif ch != ".":
                raise MapError(f"{name}: unknown map character {ch!r} at row {r}, col {c}")
    return blocked, dock


def default_dock(blocked: np.ndarray) -> Cell:
    """The free cell nearest the south-west (bottom-left) corner, as in the paper."""
    rows, _cols = blocked.shape
    free = np.argwhere(~blocked)
    if free.size == 0:
        raise MapError("the map has no free cell for a dock")
    d2 = (rows - 1 - free[:, 0]) ** 2 + free[:, 1] ** 2
    best = free[np.lexsort((free[:, 1], -free[:, 0], d2))[0]]
    return int(best[0]), int(best[1])


def check_dock(blocked: np.ndarray, dock: Cell, name: str = "map") -> Cell:
    rows, cols = blocked.shape
    r, c = dock
    if not (0 <= r < rows and 0 <= c < cols):
        raise MapError(f"{name}: dock {r},{c} is outside the {rows} x {cols} map")
    if blocked[r, c]:
        raise MapError(f"{name}: dock {r},{c} is on an obstacle")
    return (int(r), int(c))


class CellArgError(UserError, argparse.ArgumentTypeError):
    """A bad ROW,COL: a one-line UserError, and an argparse type error when used as ``type=``."""


def parse_cell(text: str) -> Cell:
    """Parse ``ROW,COL`` from the command line."""
    try:
        r, c = (int(v) for v in text.split(","))
    except ValueError:
        raise CellArgError(f"expected ROW,COL (two integers), got {text!r}") from None
    return r, c


def load_map(path: str | Path, dock: Cell | None = None, cell_m: float = 1.0) -> GridMap:
    """Read a map file; the dock is, in order: the argument, a ``D`` mark, the SW corner."""
    path = Path(path)
    if cell_m <= 0:
        raise MapError(f"cell size must be positive, got {cell_m}")
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MapError(f"map file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MapError(f"cannot read map {path}: {exc}") from None
    grid = map_from_text(text, dock, cell_m, path.name)
    return GridMap(grid.blocked, grid.dock, cell_m, path.stem)


def map_from_text(text: str, dock: Cell | None = None, cell_m: float = 1.0, name: str = "map") -> GridMap:
    """Build a GridMap from text (tests and configs that embed small maps)."""
    blocked, marked = parse_map(text, name)
    chosen = dock or marked or default_dock(blocked)
    return GridMap(blocked, check_dock(blocked, chosen, name), cell_m, name)
