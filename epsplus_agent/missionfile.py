"""Missions as files: QGroundControl ``.plan`` JSON and the ``QGC WPL 110`` text format.

Why both: ``.plan`` opens in QGroundControl; ``QGC WPL 110`` is what Mission Planner, MAVProxy and
pymavlink's ``mavwp.MAVWPLoader`` read. Every mission the agent uploads is saved so an operator
can see exactly what the vehicle was told. Files are written atomically (temporary file,
rename): a crash leaves the old file or the new one, never half of one. Only a file that
replaces one worth keeping (the state file) is also fsynced: the archive writes a new file at
every upload, and at 4 ms an fsync on a slow disk that was a tenth of a simulated mission's time.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import replace
from pathlib import Path
from typing import Sequence

from epsplus_agent.errors import UserError
from epsplus_agent.link.mission_items import GLOBAL_FRAMES, MissionItem

WPL_HEADER = "QGC WPL 110"
FIRMWARE_ARDUPILOT = 3
VEHICLE_SUBMARINE = 12
INT_FRAMES = frozenset({5, 6, 11})  # their x/y come back as integers


class MissionFileError(UserError):
    """A mission file that cannot be read or written."""


def write_atomic(path: str | os.PathLike, text: str, *, durable: bool = True) -> None:
    """Replace ``path`` with ``text`` so that a crash never leaves a partial file; ``durable``
    also waits until file and rename are on the disk (survives a power cut, costs milliseconds)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            if durable:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise MissionFileError(f"cannot write {path}: {exc.strerror}") from None
    if not durable:
        return
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def _xy_from_float(frame: int, value: float) -> int | float:
    """File coordinates are degrees/metres; *_INT frames go back to MISSION_ITEM_INT integers."""
    if frame in INT_FRAMES:
        return round(value * 1e7) if frame in GLOBAL_FRAMES else round(value * 1e4)
    return value


# ---------------------------------------------------------------- QGC WPL 110


def wpl_text(items: Sequence[MissionItem]) -> str:
    lines = [WPL_HEADER]
    for item in items:
        x, y = item.float_xy()
        fields = [str(item.seq), str(item.current), str(item.frame), str(item.command)]
        fields += [_num(v) for v in (item.param1, item.param2, item.param3, item.param4)]
        fields += [f"{x:.8f}", f"{y:.8f}", _num(item.z), str(item.autocontinue)]
        lines.append("\t".join(fields))
    return "\n".join(lines) + "\n"


def _num(value: float) -> str:
    return "nan" if math.isnan(value) else repr(float(value))


def save_wpl(path: str | os.PathLike, items: Sequence[MissionItem], *, durable: bool = True) -> None:
    write_atomic(path, wpl_text(items), durable=durable)


def load_wpl(path: str | os.PathLike) -> list[MissionItem]:
    lines = _read(path).splitlines()
    if not lines or lines[0].strip() != WPL_HEADER:
        first = lines[0].strip() if lines else ""
        raise MissionFileError(f"{path}: not a {WPL_HEADER} file (first line {first[:40]!r})")
    items = []
    for number, line in enumerate(lines[1:], start=2):
        if not line.strip() or line.startswith("#"):
            continue
        items.append(_wpl_item(path, number, line.split()))
    return items


def _wpl_item(path, number: int, a: list[str]) -> MissionItem:
    if len(a) != 12:
        raise MissionFileError(f"{path} line {number}: expected 12 fields, found {len(a)}")
    try:
        frame = int(a[2])
        return MissionItem(seq=int(a[0]), current=int(a[1]), frame=frame, command=int(a[3]),
                           param1=float(a[4]), param2=float(a[5]), param3=float(a[6]), param4=float(a[7]),
                           x=_xy_from_float(frame, float(a[8])), y=_xy_from_float(frame, float(a[9])),
                           z=float(a[10]), autocontinue=int(a[11]))
    except ValueError as exc:
        raise MissionFileError(f"{path} line {number}: {exc}") from None


# ---------------------------------------------------------------- QGroundControl .plan


def plan_dict(items: Sequence[MissionItem], *, cruise_speed: float = 1.0, hover_speed: float = 0.5,
              home: tuple[float, float, float] | None = None, home_item: bool = True) -> dict:
    """The .plan structure. With ``home_item`` item 0 is the home slot (ArduPilot): it becomes
    ``plannedHomePosition`` (unless ``home`` is given) and is not listed among the items."""
    body = list(items)
    if home_item and body:
        first = body.pop(0)
        if home is None:
            lat, lon = first.float_xy()
            home = (lat, lon, first.z)
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "epsplus-agent",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "rallyPoints": {"points": [], "version": 2},
        "mission": {
            "version": 2,
            "firmwareType": FIRMWARE_ARDUPILOT,
            "vehicleType": VEHICLE_SUBMARINE,
            "cruiseSpeed": cruise_speed,
            "hoverSpeed": hover_speed,
            "plannedHomePosition": list(home or (0.0, 0.0, 0.0)),
            "items": [_plan_item(item) for item in body],
        },
    }


def _plan_item(item: MissionItem) -> dict:
    x, y = item.float_xy()
    params = [item.param1, item.param2, item.param3, item.param4, x, y, item.z]
    return {
        "type": "SimpleItem",
        "autoContinue": bool(item.autocontinue),
        "command": item.command,
        "doJumpId": item.seq,
        "frame": item.frame,
        "params": [None if math.isnan(p) else p for p in params],  # QGC writes NaN as null
        "mission_type": item.mission_type,
    }


def save_plan(path: str | os.PathLike, items: Sequence[MissionItem], *, durable: bool = True,
              compact: bool = False, **options) -> None:
    """``compact``: one line, written by json's C encoder (indenting is its pure-Python one, ten
    times slower: 2 s of a 30 s simulated mission that archives every upload)."""
    text = json.dumps(plan_dict(items, **options), indent=None if compact else 2)
    write_atomic(path, text + "\n", durable=durable)


def load_plan(path: str | os.PathLike, *, home_item: bool = True) -> list[MissionItem]:
    """Items of a .plan file; with ``home_item`` the planned home comes back as item 0."""
    try:
        doc = json.loads(_read(path))
        mission = doc["mission"]
        if doc.get("fileType") != "Plan":
            raise MissionFileError(f"{path}: fileType is {doc.get('fileType')!r}, expected 'Plan'")
        entries = mission["items"]
        items = [_from_plan_item(path, n, entry) for n, entry in enumerate(entries)]
        if home_item:
            lat, lon, alt = (float(v) for v in mission["plannedHomePosition"])
            items.insert(0, MissionItem(0, 0, 16, x=lat, y=lon, z=alt))
    except json.JSONDecodeError as exc:
        raise MissionFileError(f"{path}: not JSON ({exc.msg} at line {exc.lineno})") from None
    except (KeyError, TypeError, ValueError) as exc:
        raise MissionFileError(f"{path}: not a QGroundControl plan ({type(exc).__name__}: {exc})") from None
    return [_renumber(item, seq) for seq, item in enumerate(items)]


def _from_plan_item(path, index: int, entry: dict) -> MissionItem:
    if entry.get("type") != "SimpleItem":
        raise MissionFileError(f"{path}: mission item {index} is a {entry.get('type')!r}; "
                               "only SimpleItem is supported")
    p = [math.nan if v is None else float(v) for v in entry["params"]]
    frame = int(entry["frame"])
    return MissionItem(seq=int(entry.get("doJumpId", index)), frame=frame, command=int(entry["command"]),
                       autocontinue=int(bool(entry.get("autoContinue", True))), param1=p[0], param2=p[1],
                       param3=p[2], param4=p[3], x=_xy_from_float(frame, p[4]), y=_xy_from_float(frame, p[5]),
                       z=p[6], mission_type=int(entry.get("mission_type", 0)))


def _renumber(item: MissionItem, seq: int) -> MissionItem:
    return item if item.seq == seq else replace(item, seq=seq)


def _read(path: str | os.PathLike) -> str:
    try:
        return Path(path).read_text()
    except FileNotFoundError:
        raise MissionFileError(f"mission file {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MissionFileError(f"cannot read mission file {path}: {exc}") from None
