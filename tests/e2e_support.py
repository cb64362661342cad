"""Shared set-up for end-to-end tests: the small area and a whole mission flown on the emulator.

Import it from a test module as ``from e2e_support import ...`` (pytest puts ``tests/`` on the
path). :func:`run_small_mission` runs ``epsplus-agent simulate``'s core: the emulator in a child
process, the agent against it over loopback TCP, every output written under ``tmp_path/out``.
"""
from __future__ import annotations

import asyncio
from pathlib import Path

from epsplus_agent import lockstep
from epsplus_agent.commands.simulate import simulate
from epsplus_agent.config import parse_config
from epsplus_agent.events import read_events
from epsplus_agent.session import Outputs
from epsplus_agent.world import load_map

MAP = """\
............
............
...##.......
...##...#...
........#...
............
............
"""
E0 = 70.0  # small enough that covering the 7 x 12 map takes several trips

# The restart tests' area (E0 = 200: two trips): bigger, so that ten restarts land in flight
KILL_MAP = """\
................
................
...##......#....
...##......#....
........#.......
........#...##..
................
.....##.........
.....##.........
................
"""


def scenario(tmp_path: Path, extra: str = "", e0: float = E0, text: str = MAP) -> tuple[Path, Path]:
    """The map file and a run.toml naming it, for the CLI."""
    mp = tmp_path / "area.txt"
    mp.write_text(text)
    cfg = tmp_path / "run.toml"
    cfg.write_text(f'[map]\nfile = "{mp.name}"\n[energy]\ncapacity = {e0}\n' + extra)
    return mp, cfg


def run_small_mission(tmp_path: Path, speedup: float | None = None, e0: float = E0, link: dict | None = None,
                      agent: dict | None = None, text: str = MAP, **emu) -> tuple[dict, Outputs]:
    """Fly the whole coverage of :data:`MAP`; ``emu`` goes to ``sim.EmulatorConfig`` (e.g. ``faults=``).

    In lock-step (``speedup`` None, the default): the same arguments give the same run, however
    busy the machine. Returns the run's summary (with the emulator's truth: collisions, ran_flat,
    final cell, true_min_battery_pct) and its outputs (tlog, events.jsonl, missions/).
    """
    mp, _cfg = scenario(tmp_path, e0=e0, text=text)
    cfg = parse_config({"map": {"file": str(mp)}, "energy": {"capacity": e0}, "link": link or {},
                        "agent": agent or {}}, "test")
    out = Outputs.create(tmp_path / "out", fresh=True)
    job = simulate(cfg, load_map(mp), out, speedup, charge_w=400.0, emulator_options=emu)
    summary = lockstep.run(job) if speedup is None else asyncio.run(job)
    return summary, out


def events_of(out: Outputs, kind: str) -> list[dict]:
    """The run's events of one kind, in order."""
    return [e for e in read_events(out.events) if e["event"] == kind]
