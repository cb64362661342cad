"""The ``epsplus-agent plan`` command: outputs, and one-line errors with exit status 2."""
import json

import pytest

from epsplus_agent.cli import main


@pytest.fixture
def small_map(tmp_path):
    path = tmp_path / "m.txt"
    path.write_text("........\n..##....\n..##....\n........\nD.......\n")
    return path


def test_plan_writes_trajectory_summary_and_figure(tmp_path, small_map, capsys):
    out = tmp_path / "out"
    assert main(["plan", "--map", str(small_map), "--out", str(out), "--energy", "30"]) == 0
    traj = json.loads((out / "trajectory.json").read_text())
    summary = json.loads((out / "summary.json").read_text())
    assert traj["steps"][0]["cell"] == [4, 0] and traj["steps"][-1]["cell"] == [4, 0]
    assert {s["segment"] for s in traj["steps"]} <= {"coverage", "advance", "retreat"}
    assert summary["coverage_ratio"] == 1.0 and summary["trips"] >= 2
    assert set(summary["decision_ms"]) == {"median", "p99", "max"}
    assert (out / "trajectory.png").stat().st_size > 1000


@pytest.mark.parametrize("extra, needle", [
    (["--dock", "1,2"], "on an obstacle"),
    (["--dock", "9,0"], "outside"),
    (["--dock", "x"], "ROW,COL"),
    (["--energy", "0"], "--energy"),
    (["--energy", "-5"], "--energy"),
    (["--sensor-range", "0"], "--sensor-range"),
    (["--cell", "0"], "--cell"),
    (["--energy", "0.5"], "too small"),
    (["--turn-cost", "-1"], "--turn-cost must be a number >= 0, got -1.0"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, small_map, capsys, extra, needle):
    code = _run(["plan", "--map", str(small_map), "--out", str(tmp_path / "o"), *extra])
    err = capsys.readouterr().err.strip()
    # our errors are one line; argparse type errors are its usual usage block + one error line
    assert code == 2 and needle in err.splitlines()[-1] and "Traceback" not in err
    if not err.startswith("usage:"):
        assert "\n" not in err


def test_malformed_and_missing_maps(tmp_path, capsys):
    bad = tmp_path / "bad.txt"
    bad.write_text("..x\n...\n")
    for path, needle in ((bad, "unknown map character"), (tmp_path / "none.txt", "not found")):
        assert _run(["plan", "--map", str(path), "--out", str(tmp_path / "o")]) == 2
        assert needle in capsys.readouterr().err


def _run(argv):
    try:
        return main(argv)
    except SystemExit as exc:  # argparse errors (e.g. a bad --dock type) exit 2 too
        return exc.code


def test_scenario_loader_tolerates_foreign_sections_and_names_bad_keys(tmp_path):
    from epsplus_agent.errors import UserError
    from epsplus_agent.scenario import load_scenario, parse_scenario

    sc = parse_scenario({"energy": {"capacity": 100}, "vehicle": {"anything": 1}})
    assert sc.energy.capacity == 100.0 and sc.extra == {"vehicle": {"anything": 1}}
    with pytest.raises(UserError, match="unknown key 'capacty' in \\[energy\\]"):
        parse_scenario({"energy": {"capacty": 1}})
    with pytest.raises(UserError, match="range_m must be positive"):
        parse_scenario({"sensor": {"range_m": 0}})
    with pytest.raises(UserError, match="strategy"):
        parse_scenario({"planner": {"strategy": "fast"}})
    with pytest.raises(UserError, match=r"\[energy\] per_turn must be >= 0, got -0.3"):
        parse_scenario({"energy": {"per_turn": -0.3}})
    with pytest.raises(UserError, match=r"\[energy\] travel_per_turn must be >= 0, got -1.0"):
        parse_scenario({"energy": {"travel_per_turn": -1}})
    paper = load_scenario("configs/paper.toml")
    assert paper.energy.capacity == 320.0 and paper.map.file.endswith("scenario1.txt")


def test_priced_turns_make_the_plan_pay_for_its_corners(tmp_path, small_map):
    """The same map with and without a price per turn: the priced plan's energy is its metres'
    and its corners', and it needs at least as many trips."""
    runs = {}
    for cost in ("0", "0.5"):
        out = tmp_path / cost
        assert main(["plan", "--map", str(small_map), "--out", str(out), "--energy", "30", "--turn-cost", cost,
                     "--no-picture"]) == 0
        runs[cost] = json.loads((out / "summary.json").read_text())
    flat, priced = runs["0"], runs["0.5"]
    lengths = priced["path_length_m"]
    metres = lengths["coverage"] + 0.5 * (lengths["advance"] + lengths["retreat"])
    assert priced["energy_used"] > metres + 1.0  # the corners were paid for
    assert abs(flat["energy_used"] - (flat["path_length_m"]["coverage"] + 0.5 * (
        flat["path_length_m"]["advance"] + flat["path_length_m"]["retreat"]))) < 1e-6
    assert priced["trips"] >= flat["trips"] and priced["coverage_ratio"] == flat["coverage_ratio"] == 1.0


def test_simulate_energy_override_keeps_the_scenarios_price_per_turn():
    import argparse

    from epsplus_agent.commands.simulate import _scenario_config

    args = argparse.Namespace(config="configs/paper.toml", map=None, dock=None, energy=100.0, sensor_range=None)
    energy = _scenario_config(args).scenario.energy
    assert energy.capacity == 100.0 and (energy.per_turn, energy.travel_per_turn) == (0.35, 0.71)
