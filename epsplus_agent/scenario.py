"""Scenario files: one TOML describing the map, energy model, sensor and planner options.

Sections read here: ``[map]`` (file, cell_m, dock), ``[energy]``, ``[sensor]``, ``[planner]``.
Other sections (``[vehicle]``, ``[link]``, ...) belong to other parts of the agent and are
left alone; an unknown key inside one of *these* sections is an error, so typos are caught.
Every problem is a :class:`UserError` with one line naming the key and the value.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path

from .planner.epsplus import STRATEGIES
from .errors import UserError
from .planner.energy import EnergyModel


@dataclass(frozen=True)
class MapSection:
    file: str | None = None  # resolved relative to the scenario file
    cell_m: float = 1.0
    dock: tuple[int, int] | None = None


@dataclass(frozen=True)
class SensorSection:
    range_m: float = 5.0
    beams: int = 72


@dataclass(frozen=True)
class PlannerSection:
    strategy: str = "wavefront"  # the default planner (docs/algorithm.md); "epsplus" is the paper's ε*+
    level0_radius: int = 3
    coarse_radius: int = 1
    turn_weight: float = 1 / 90
    restart: str = "plateau"


@dataclass(frozen=True)
class Scenario:
    map: MapSection = field(default_factory=MapSection)
    energy: EnergyModel = field(default_factory=EnergyModel)
    sensor: SensorSection = field(default_factory=SensorSection)
    planner: PlannerSection = field(default_factory=PlannerSection)
    extra: dict = field(default_factory=dict)  # sections owned by others, untouched
    source: str = "<defaults>"


_SECTIONS = {"map": MapSection, "energy": EnergyModel, "sensor": SensorSection, "planner": PlannerSection}
_TYPES = {
    ("map", "file"): str, ("map", "cell_m"): float, ("map", "dock"): "cell",
    ("energy", "capacity"): float, ("energy", "coverage_per_m"): float,
    ("energy", "travel_per_m"): float, ("energy", "reserve"): float, ("energy", "per_turn"): float,
    ("energy", "travel_per_turn"): float,
    ("sensor", "range_m"): float, ("sensor", "beams"): int,
    ("planner", "strategy"): STRATEGIES, ("planner", "level0_radius"): int,
    ("planner", "coarse_radius"): int, ("planner", "turn_weight"): float,
    ("planner", "restart"): ("plateau", "coarse"),
}
_POSITIVE = {("map", "cell_m"), ("energy", "capacity"), ("energy", "coverage_per_m"),
             ("energy", "travel_per_m"), ("sensor", "range_m"), ("sensor", "beams"),
             ("planner", "level0_radius"), ("planner", "coarse_radius")}


def _value(where: str, section: str, key: str, value):
    kind = _TYPES[(section, key)]
    name = f"{where}: [{section}] {key}"
    if kind == "cell":
        if not (isinstance(value, list) and len(value) == 2 and all(isinstance(v, int) for v in value)):
            raise UserError(f"{name} must be [row, col] (two integers), got {value!r}")
        return (value[0], value[1])
    if isinstance(kind, tuple):
        if value not in kind:
            raise UserError(f"{name} must be one of {', '.join(kind)}, got {value!r}")
        return value
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, kind) or isinstance(value, bool):
        raise UserError(f"{name} must be a {kind.__name__}, got {value!r}")
    if (section, key) in _POSITIVE and value <= 0:
        raise UserError(f"{name} must be positive, got {value!r}")
    if (section, key) in (("energy", "reserve"), ("energy", "per_turn"), ("energy", "travel_per_turn")) and value < 0:
        raise UserError(f"{name} must be >= 0, got {value!r}")
    return value


def parse_scenario(data: dict, where: str = "scenario") -> Scenario:
    parts: dict = {}
    extra = {}
    for section, body in data.items():
        if section not in _SECTIONS:
            extra[section] = body
            continue
        if not isinstance(body, dict):
            raise UserError(f"{where}: [{section}] must be a table, got {body!r}")
        known = {f.name for f in fields(_SECTIONS[section])}
        kwargs = {}
        for key, value in body.items():
            if key not in known:
                raise UserError(f"{where}: unknown key {key!r} in [{section}] (known: {', '.join(sorted(known))})")
            kwargs[key] = _value(where, section, key, value)
        try:
            parts[section] = _SECTIONS[section](**kwargs)
        except ValueError as exc:
            raise UserError(f"{where}: [{section}] {exc}") from None
    return Scenario(**parts, extra=extra, source=where)


def load_scenario(path: str | Path) -> Scenario:
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UserError(f"config file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"cannot read config {path}: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: not valid TOML: {exc}") from None
    sc = parse_scenario(data, str(path))
    if sc.map.file is not None:
        resolved = (path.parent / sc.map.file).resolve()
        sc = Scenario(MapSection(str(resolved), sc.map.cell_m, sc.map.dock), sc.energy, sc.sensor,
                      sc.planner, sc.extra, sc.source)
    return sc
