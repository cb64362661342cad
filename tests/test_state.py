"""The agent's state file: written atomically, the previous one kept, the file always there."""
from __future__ import annotations

import json

from epsplus_agent.planner.epsplus import EpsilonStarPlus, PlannerConfig
from epsplus_agent.state import load_state, save_state


def test_each_save_keeps_the_previous_file_and_the_state_is_never_missing(tmp_path, monkeypatch):
    path = tmp_path / "agent.state"
    first = EpsilonStarPlus(PlannerConfig((4, 5), (3, 0)))
    save_state(path, first, {"dock_ned": [1.0, 2.0]})
    second = first.copy()
    second.observe([(2, 0)], [(3, 1)])
    seen = []
    import epsplus_agent.state as state

    real = state.write_atomic

    def watching(target, text):  # at every write, the state file itself is there and whole
        seen.append(json.loads(path.read_text())["version"])
        real(target, text)

    monkeypatch.setattr(state, "write_atomic", watching)
    save_state(path, second, {"dock_ned": [1.0, 2.0]})
    assert seen == [1, 1]
    planner, extra = load_state(path)
    assert planner.states[3, 1] == second.states[3, 1] != first.states[3, 1]
    assert extra["dock_ned"] == [1.0, 2.0]
    prev, _ = load_state(tmp_path / "agent.state.prev")
    assert (prev.states == first.states).all()
