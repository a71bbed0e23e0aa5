"""`bcbf.run` gives what `bcbf run` gives: the same summary, the same files."""

import json
from pathlib import Path

import numpy as np
import pytest

import bcbf
from conftest import SCENARIOS, run_cli

# What does not depend on the machine: everything in summary.json but the timings.
TIMING_KEYS = {"timing_us"}


def comparable(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in TIMING_KEYS}


@pytest.fixture(scope="module")
def paper_cli(bcbf_bin, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cli")
    done = run_cli(bcbf_bin, "run", "--no-plots", "--quiet", "--out", str(out))
    assert done.returncode == 0, done.stderr
    return out


def test_run_summary_equals_the_command(paper_cli):
    result = bcbf.run(bcbf.Scenario.paper())
    cli = json.loads((paper_cli / "summary.json").read_text())
    assert result.satisfied is True and cli["satisfied"] is True
    assert result.robustness == cli["robustness"]
    assert comparable(result.summary) == comparable(cli)
    # The points the issue names, explicitly.
    for mine, theirs in zip(result.summary["parts"], cli["parts"]):
        assert mine.get("reach_time") == theirs.get("reach_time")
        assert mine["robustness"] == theirs["robustness"]
    assert result.summary["fallbacks"] == cli["fallbacks"]
    assert set(result.summary["timing_us"]) == set(cli["timing_us"])


def test_run_tables_are_the_command_files(paper_cli):
    result = bcbf.run(bcbf.Scenario.paper())
    header = (paper_cli / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert list(result.trajectory) == header
    cli = np.genfromtxt(paper_cli / "trajectory.csv", delimiter=",", skip_header=1)
    mine = np.column_stack([result.trajectory[c] for c in header])
    assert mine.shape == cli.shape
    np.testing.assert_array_equal(np.isnan(mine), np.isnan(cli))
    np.testing.assert_array_equal(mine[~np.isnan(mine)], cli[~np.isnan(cli)])
    samples = np.genfromtxt(paper_cli / "samples.csv", delimiter=",", names=True)
    for name in samples.dtype.names:
        np.testing.assert_array_equal(result.samples[name], samples[name])
    steps_header = (paper_cli / "steps.csv").read_text().splitlines()[0].split(",")
    assert list(result.steps) == steps_header
    assert result.steps["qp"].dtype.kind == "U"
    assert len(result.steps["step"]) == result.summary["steps"]
    assert result.trajectory["t"].dtype == np.float64


def test_run_into_a_directory_writes_the_command_files(tmp_path, paper_cli):
    out = tmp_path / "run"
    result = bcbf.run(bcbf.Scenario.paper(), out=out)
    assert result.satisfied
    names = {"trajectory.csv", "backups.csv", "steps.csv", "samples.csv", "summary.json"}
    assert names <= {p.name for p in out.iterdir()}
    for name in ["trajectory.csv", "samples.csv", "backups.csv"]:
        assert (out / name).read_bytes() == (paper_cli / name).read_bytes(), name
    written = json.loads((out / "summary.json").read_text())
    assert comparable(written) == comparable(result.summary)


def test_run_with_plots_draws_the_figures(tmp_path):
    out = tmp_path / "plots"
    bcbf.run(bcbf.Scenario.paper(), out=str(out), plots=True)
    for name in ["trajectory.svg", "trajectory.png", "inputs.svg", "report.html"]:
        assert (out / name).stat().st_size > 0, name


def test_plots_need_a_directory():
    with pytest.raises(ValueError, match="plots=True needs out"):
        bcbf.run(bcbf.Scenario.paper(), plots=True)


def test_a_violated_run_says_so():
    scenario = bcbf.Scenario.from_file(
        SCENARIOS / "paper.toml",
        overrides={"controller.construction": "paper", "controller.supervisor": "none",
                   "input.lower": [-1, -1], "input.upper": [1, 1]},
    )
    result = bcbf.run(scenario)
    assert result.satisfied is False
    assert result.summary["satisfied"] is False
    assert result.robustness is not None and result.robustness < 0


def test_check_is_what_the_command_prints(bcbf_bin):
    scenario = bcbf.Scenario.from_file(SCENARIOS / "three_obstacles.toml")
    check = scenario.check()
    printed = run_cli(bcbf_bin, "check", str(SCENARIOS / "three_obstacles.toml")).stdout
    assert f"task: {check['task']}" in printed
    assert check["task"] == scenario.task
    assert [p["kind"] for p in check["parts"]].count("eventually") == printed.count(" eventually [")
    for part in check["parts"]:
        if part["kind"] == "eventually":
            assert f"deadline b = {part['deadline']:g} s" in printed
    assert check["warnings"] == []


def test_to_toml_loads_back_to_the_same_scenario():
    scenario = bcbf.Scenario.paper({"input.upper": [10, 10], "controller.stages": 10})
    again = bcbf.Scenario.from_toml(scenario.to_toml())
    assert again.to_toml() == scenario.to_toml()
    assert again.check() == scenario.check()
    assert again.check()["stages"] == 10
    np.testing.assert_array_equal(again.input_bounds[1], [10, 10])


def test_overrides_take_python_values():
    scenario = bcbf.Scenario.paper(
        {
            "input.upper": np.array([8.0, 8.0]),
            "input.lower": (-8, -8),
            "controller.stages": np.int64(12),
            "controller.supervisor": "none",
            "duration": 7,
        }
    )
    assert scenario.duration == 7.0
    assert scenario.check()["stages"] == 12
    np.testing.assert_array_equal(scenario.input_bounds[0], [-8, -8])


def test_every_shipped_scenario_loads():
    for path in sorted(SCENARIOS.glob("*.toml")):
        scenario = bcbf.Scenario.from_file(path)
        assert scenario.check()["task"] == scenario.task
        assert bcbf.parse_task(scenario.task, scenario.state_names) == scenario.task, path


def test_sweep_equals_the_command(tmp_path, bcbf_bin):
    from conftest import ROOT

    sweep_file = ROOT / "sweeps" / "paper_start.toml"
    result = bcbf.sweep(sweep_file, tmp_path / "py", runs=3, seed=5, jobs=1, shard=(0, 1))
    done = run_cli(bcbf_bin, "sweep", str(sweep_file), "--runs", "3", "--seed", "5", "--quiet",
                   "--out", str(tmp_path / "cli"))
    assert done.returncode in (0, 1), done.stderr
    cli = json.loads((tmp_path / "cli" / "summary.json").read_text())
    assert result.summary["runs"] == cli["runs"] == 3
    assert result.summary["satisfied"] == cli["satisfied"]
    assert result.all_satisfied == (done.returncode == 0)
    cli_rows = (tmp_path / "cli" / "runs.csv").read_text().splitlines()
    assert list(result.runs) == cli_rows[0].split(",")
    # Rows are written as runs finish: compare them by run number.
    cli_runs = np.genfromtxt(tmp_path / "cli" / "runs.csv", delimiter=",", names=True)
    assert sorted(result.runs["run"]) == [0, 1, 2]
    mine = dict(zip(result.runs["run"], result.runs["robustness"]))
    theirs = dict(zip(cli_runs["run"], cli_runs["robustness"]))
    assert mine == theirs
    assert (tmp_path / "py" / "sweep.html").exists()
    with pytest.raises(ValueError, match="shard"):
        bcbf.sweep(sweep_file, tmp_path / "bad", shard=(3, 2))
    with pytest.raises(bcbf.ScenarioError, match="nope"):
        bad = tmp_path / "bad.toml"
        bad.write_text(f'scenario = "{ROOT / "scenarios" / "paper.toml"}"\nruns = 1\nseed = 1\n'
                       '[vary]\n"nope" = { choice = [1] }\n')
        bcbf.sweep(bad, tmp_path / "bad")


def test_an_expression_model_from_python():
    scenario = bcbf.Scenario.from_file(
        SCENARIOS / "custom_robot.toml", overrides={"model.constants.brake_gain": 3.0}
    )
    assert "brake_gain = 3.0" in scenario.to_toml()
    assert "brake_gain = 3.0" not in bcbf.Scenario.from_file(SCENARIOS / "custom_robot.toml").to_toml()
    assert scenario.check()["model"] == "expression"


def test_the_readme_snippet_says_what_the_package_does():
    """The README's Python example: its scenario and overrides give the result its comment shows,
    and `parse_task` prints what its comment shows."""
    import ast
    import re

    from conftest import ROOT

    text = (ROOT / "README.md").read_text()
    block = text[text.index("```python\nimport bcbf\n") :]
    block = block[: block.index("```\n", 10)]
    load = re.search(r'Scenario\.from_file\("([^"]+)", overrides=(\{.*\})\)', block)
    assert load, block
    scenario = bcbf.Scenario.from_file(
        str(ROOT / load.group(1)), overrides=ast.literal_eval(load.group(2))
    )
    shown = re.search(
        r"result\.satisfied, result\.robustness +# \((True|False), ([0-9.]+)\.\.\.\)", block
    )
    assert shown, block
    result = bcbf.run(scenario)
    assert str(result.satisfied) == shown.group(1)
    assert str(result.robustness).startswith(shown.group(2)), result.robustness
    task = re.search(r"bcbf\.parse_task\(\"([^\"]+)\"\) +# '([^']+)'", block)
    assert task, block
    assert str(bcbf.parse_task(task.group(1))) == task.group(2)
