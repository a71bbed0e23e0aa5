"""`bcbf.monitor` equals `bcbf monitor --json`; `bcbf.parse_task` prints the canonical form."""

import json

import numpy as np
import pytest

import bcbf
from conftest import run_cli

PAPER_TASK = (
    "G[0,6] (norm(p - [5,2])^2 >= 1.5^2) & F[0.2,3] (norm(p - [2,4])^2 <= 1) "
    "& F[3.2,6] (norm(p - [6,5])^2 <= 1)"
)


def write_csv(path, trace):
    names = list(trace)
    rows = np.column_stack([np.asarray(trace[n], dtype=float) for n in names])
    with open(path, "w") as f:
        f.write(",".join(names) + "\n")
        for row in rows:
            f.write(",".join(repr(float(v)) for v in row) + "\n")


def random_trace(seed: int, samples: int = 400):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0, 6.5, samples))
    t[0] = 0.0
    walk = np.cumsum(rng.normal(0, 0.15, (samples, 2)), axis=0) + [0.5, 6.0]
    return {"t": t, "px": walk[:, 0], "py": walk[:, 1], "extra": rng.normal(size=samples)}


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_monitor_equals_the_command(tmp_path, bcbf_bin, seed):
    trace = random_trace(seed)
    path = tmp_path / "trace.csv"
    write_csv(path, trace)
    done = run_cli(bcbf_bin, "monitor", str(path), "--task", PAPER_TASK, "--json")
    assert done.returncode in (0, 1), done.stderr
    assert bcbf.monitor(PAPER_TASK, trace) == json.loads(done.stdout)


def test_monitor_on_a_run_and_a_dataframe():
    pandas = pytest.importorskip("pandas")
    result = bcbf.run(bcbf.Scenario.paper())
    verdict = bcbf.monitor(PAPER_TASK, result.samples)
    assert verdict["satisfied"] is True
    assert verdict["robustness"] == pytest.approx(result.robustness, abs=1e-12)
    assert [p["kind"] for p in verdict["parts"]] == ["always", "eventually", "eventually"]
    assert verdict["parts"][1]["reach_time"] == result.summary["parts"][1]["reach_time"]
    for part in verdict["parts"]:
        assert {"interval", "robustness", "critical_time"} <= set(part)
    frame = pandas.DataFrame(result.samples)
    frame["label"] = "unused text column"
    assert bcbf.monitor(PAPER_TASK, frame) == verdict


def test_monitor_errors():
    trace = random_trace(0, 50)
    with pytest.raises(bcbf.TaskError) as caught:
        bcbf.monitor("G[0,6] (norm(q - [5,2])^2 >= 1)", trace)
    assert caught.value.line == 1 and caught.value.column == 14
    assert "the trace's columns are px, py, extra" in str(caught.value)
    with pytest.raises(ValueError, match="trace has no column `t`"):
        bcbf.monitor("G[0,1] px >= 0", {"px": [1.0]})
    with pytest.raises(ValueError, match=r"column `px` has 2 samples and `t` has 3"):
        bcbf.monitor("G[0,1] px >= 0", {"t": [0, 1, 2], "px": [1.0, 2.0]})
    with pytest.raises(ValueError, match=r'trace\["px"\] must be a 1-D array, got shape \(2, 2\)'):
        bcbf.monitor("G[0,1] px >= 0", {"t": [0, 1], "px": [[1, 2], [3, 4]]})
    with pytest.raises(TypeError, match="trace must be a mapping"):
        bcbf.monitor("G[0,1] px >= 0", [1, 2, 3])
    with pytest.raises(TypeError, match=r'trace\["px"\] must be numbers'):
        bcbf.monitor("G[0,1] px >= 0", {"t": [0, 1], "px": ["a", "b"]})
    with pytest.raises(ValueError, match=r"trace: sample 1, column `px`: `NaN` is not a finite number"):
        bcbf.monitor("G[0,1] px >= 0", {"t": [0, 1], "px": [0.0, float("nan")]})
    with pytest.raises(ValueError, match="no samples"):
        bcbf.monitor("G[0,1] px >= 0", {"t": [], "px": []})


def test_parse_task_prints_the_canonical_form():
    assert bcbf.parse_task("F[0,1] px >= 100") == "F[0, 1] (px >= 100)"
    printed = bcbf.parse_task(PAPER_TASK)
    assert bcbf.parse_task(printed) == printed
    assert bcbf.parse_task("G[0,2] pz <= 3", ["px", "py", "pz"]) == "G[0, 2] (pz <= 3)"


def test_task_errors_are_located():
    with pytest.raises(bcbf.TaskError) as caught:
        bcbf.parse_task("G[0,6] (px >= 1)\n& F[1,2] (py <= )")
    e = caught.value
    assert isinstance(e, ValueError)
    assert (e.line, e.column) == (2, 17)
    assert str(e).startswith("line 2, column 17:")
    with pytest.raises(bcbf.TaskError, match="unknown variable `pz`"):
        bcbf.parse_task("G[0,1] pz >= 0")
