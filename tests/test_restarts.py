"""An agent stopped at random moments and started again from its state file, in lock-step.

`test_agent_e2e`'s ten-kills test kills a real `run` process against a wall-clock emulator: real
signals, but where each kill lands depends on how busy the machine is. Here the agent's task is
cancelled at random *simulated* moments (its socket closes, as a killed process's does; the
vehicle flies on with the mission it holds) and started again from the state file 1.5 simulated
seconds later, as a process restart. A seed is then one run, whatever the machine is doing, and
it takes seconds, so several seeds and a noisy sonar can be afforded.
"""
from __future__ import annotations

import asyncio
import random
from pathlib import Path

import pytest

from epsplus_agent import lockstep
from epsplus_agent.commands.simulate import LINK_BAUD, LINK_LATENCY_MS, _Vehicle
from epsplus_agent.config import parse_config
from epsplus_agent.events import read_events
from epsplus_agent.session import Outputs, fly, summarise
from epsplus_agent.world import load_map
from e2e_support import KILL_MAP, scenario
from sim import BatteryConfig, EmulatorConfig, FaultConfig

E0 = 200.0
RESTART_S = 1.5  # simulated seconds from a stop to the new agent's start
QUIET = FaultConfig(baud=LINK_BAUD, latency_ms=LINK_LATENCY_MS)
NOISY = FaultConfig(range_noise_m=0.02, sensor_dropout=0.02, battery_noise=0.005, loss_in=0.01, loss_out=0.01,
                    baud=LINK_BAUD, latency_ms=LINK_LATENCY_MS, seed=5)


async def _stopped_and_restarted(tmp: Path, seed: int, faults: FaultConfig, stops: int = 10):
    """Fly the mission, stopping the agent ``stops`` times, each 1-8 committed steps and up to
    3 simulated seconds into a run. Returns (stops made, summary, truth, world, events)."""
    mp, _ = scenario(tmp, e0=E0, text=KILL_MAP)
    world = load_map(mp)
    cfg = parse_config({"map": {"file": str(mp)}, "energy": {"capacity": E0}}, "test")
    vehicle = _Vehicle(EmulatorConfig(world=world, faults=faults,
                                      battery=BatteryConfig.for_planner_units(E0, charge_w=400.0)), None)
    endpoint = await vehicle.start()
    out, state = Outputs.create(tmp / "run", fresh=True), tmp / "agent.state"
    rng, loop = random.Random(seed), asyncio.get_running_loop()
    made = 0
    try:
        for _ in range(stops + 1):
            task: asyncio.Future | None = None
            steps, delay = rng.randint(1, 8), rng.uniform(0.0, 3.0)
            first: list[int] = []

            def stop_later(agent, steps=steps, delay=delay) -> None:
                first.append(agent.stats.steps)
                if made < stops and len(first) > 1 and agent.stats.steps - first[0] == steps:
                    loop.call_later(delay, task.cancel)

            task = asyncio.ensure_future(fly(cfg, endpoint, out, world, state_file=state, progress=stop_later))
            try:
                agent, stats = await task
                break
            except asyncio.CancelledError:
                made += 1
                await asyncio.sleep(RESTART_S)
    finally:
        truth = await vehicle.stop()
    return made, summarise(agent, stats, world), truth, world, list(read_events(out.events))


@pytest.mark.parametrize("seed, faults", [(1, QUIET), (3, NOISY)], ids=["quiet-1", "noisy-3"])
def test_an_agent_stopped_ten_times_resumes_from_its_state_file_and_covers_everything(tmp_path, seed, faults):
    """Full coverage by the track, nothing covered twice but a cell a stop, home safe; every
    restart found the state file; no free cell ever became a wall."""
    made, summary, truth, world, events = lockstep.run(_stopped_and_restarted(tmp_path, seed, faults))
    assert made == 10
    assert truth.collisions == 0 and not truth.ran_flat and truth.cell == world.dock
    assert summary["covered_cells"] == summary["reachable_free_cells"] == int(world.reachable_from_dock().sum()), \
        summary["never_entered_cells"]
    kinds = [e["event"] for e in events]
    assert kinds.count("resumed") == made and kinds.count("finished") == 1
    false_walls = [c for e in events if e["event"] == "obstacle" for c in e["cells"] if not world.blocked[tuple(c)]]
    assert not false_walls
    covered: dict = {}
    for e in events:
        if e["event"] == "step" and e["covers"]:
            covered[tuple(e["cell"])] = covered.get(tuple(e["cell"]), 0) + 1
    twice = sum(1 for n in covered.values() if n > 1)
    assert twice <= made, f"{twice} cells covered more than once in {made} stops"


def test_a_restarted_run_is_the_same_run_for_the_same_seed(tmp_path):
    """Lock-step makes restarts reproducible: the same seed twice gives the same events."""
    def run(folder: Path) -> list:
        folder.mkdir()
        *_, events = lockstep.run(_stopped_and_restarted(folder, 4, NOISY, stops=4))
        return [{k: v for k, v in e.items() if k not in ("t", "state_file", "connect")} for e in events]

    assert run(tmp_path / "a") == run(tmp_path / "b")
