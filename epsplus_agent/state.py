"""The agent's state file: what it knows, so a restarted agent carries on where it stopped.

Written after every committed step: the planner (grid of explored and obstacle cells, energy,
trip count, where it is in its trip), and beside it the dock's position, the cells the track
entered and the sonar's evidence (:mod:`evidence`), as JSON. Writes are atomic (temporary file,
fsync, rename), so a crash mid-write leaves the last good file; the one before it is kept as
``FILE.prev``. A file that cannot be read is a one-line error that names it, and nothing is
overwritten: the operator decides.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

from .errors import UserError
from .missionfile import write_atomic
from .planner.epsplus import EpsilonStarPlus

VERSION = 1


def save_state(path: str | os.PathLike, planner: EpsilonStarPlus, extra: dict | None = None) -> None:
    """Replace the state file; the one it replaces is kept as FILE.prev.

    The previous file is copied, not moved, so that FILE exists and is whole at every instant:
    an agent killed between the two writes still finds its state (moving it left a moment with
    no FILE at all, and a restart then took the vehicle's position for the dock).
    """
    path = Path(path)
    if path.exists():
        write_atomic(path.with_name(path.name + ".prev"), path.read_text(encoding="utf-8"))
    write_atomic(path, json.dumps({"version": VERSION, "planner": planner.to_dict(), **(extra or {})}))


def load_state(path: str | os.PathLike) -> tuple[EpsilonStarPlus, dict] | None:
    """The planner saved in ``path`` and the rest of the file, or None if there is no file yet."""
    path = Path(path)
    if not path.exists():
        return None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        if doc.get("version") != VERSION:
            raise ValueError(f"version {doc.get('version')!r}, expected {VERSION}")
        return EpsilonStarPlus.from_dict(doc.pop("planner")), doc
    except (OSError, ValueError, KeyError, TypeError) as exc:
        prev = path.with_name(path.name + ".prev")
        hint = f"; the previous one is {prev}" if prev.exists() else ""
        raise UserError(f"state file {path} is unreadable ({type(exc).__name__}: {exc}){hint}; left as it is") from None
