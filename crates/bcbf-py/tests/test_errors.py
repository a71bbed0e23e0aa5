"""Every error path raises the documented exception, with a message naming what is wrong; no
input crashes the interpreter (hypothesis feeds arbitrary text and arrays)."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import bcbf
from conftest import SCENARIOS

PAPER_TOML = (SCENARIOS / "paper.toml").read_text()


def test_scenario_errors():
    with pytest.raises(bcbf.ScenarioError, match=r"<toml>: .*line 1"):
        bcbf.Scenario.from_toml("name = ")
    with pytest.raises(bcbf.ScenarioError, match=r'overrides\["controller.stages"\]: `controller.stages` must be a whole number ≥ 1, got `"abc"`'):
        bcbf.Scenario.paper({"controller.stages": "abc"})
    with pytest.raises(bcbf.ScenarioError, match=r'overrides\["controller.nope"\]'):
        bcbf.Scenario.paper({"controller.nope": 1})
    with pytest.raises(bcbf.ScenarioError, match="input.upper"):
        bcbf.Scenario.paper({"input.upper": [1, 2, 3]})
    with pytest.raises(FileNotFoundError):
        bcbf.Scenario.from_file(SCENARIOS / "no_such_file.toml")
    with pytest.raises(TypeError, match="overrides: keys must be dotted keys as str"):
        bcbf.Scenario.paper({1: 2})
    with pytest.raises(TypeError, match=r'overrides\["duration"\]: expected a number, bool, str, list or dict, got object'):
        bcbf.Scenario.paper({"duration": object()})
    assert issubclass(bcbf.ScenarioError, ValueError)
    assert issubclass(bcbf.TaskError, ValueError)


def test_a_task_error_inside_a_scenario_is_a_scenario_error():
    text = PAPER_TOML.replace("F[target1_start,", "F[target1_start ,,", 1)
    assert text != PAPER_TOML
    with pytest.raises(bcbf.ScenarioError, match="task"):
        bcbf.Scenario.from_toml(text)


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=80))
def test_arbitrary_task_text(text):
    try:
        printed = bcbf.parse_task(text)
    except bcbf.TaskError as e:
        assert e.line >= 1 and e.column >= 1
        return
    assert bcbf.parse_task(printed) == printed


TASK_ALPHABET = st.sampled_from(list("GF[](),;&!<>=-+*/^ .0123456789pxyvnorm") + ["norm(", "px", "py", "let a = "])


@settings(max_examples=300, deadline=None)
@given(st.lists(TASK_ALPHABET, max_size=30).map("".join))
def test_task_like_text(text):
    try:
        printed = bcbf.parse_task(text)
    except bcbf.TaskError:
        return
    assert bcbf.parse_task(printed) == printed


FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    hnp.arrays(np.float64, hnp.array_shapes(min_dims=0, max_dims=2, max_side=5), elements=FLOATS),
    hnp.arrays(np.float64, hnp.array_shapes(min_dims=0, max_dims=2, max_side=3), elements=FLOATS),
    st.floats(min_value=-1.0, max_value=10.0),
)
def test_arbitrary_arrays_to_step(x, u_ref, t):
    filt = bcbf.SafetyFilter(bcbf.Scenario.paper({"controller.supervisor": "none"}))
    try:
        u = filt.step(t, x, u_ref)
    except (ValueError, TypeError):
        return
    lower, upper = bcbf.Scenario.paper().input_bounds
    assert u.shape == (2,) and np.all(np.isfinite(u))
    assert np.all(lower - 1e-6 <= u) and np.all(u <= upper + 1e-6)


@settings(max_examples=150, deadline=None)
@given(
    st.dictionaries(
        st.sampled_from(["t", "px", "py", "vx", "q"]),
        hnp.arrays(np.float64, hnp.array_shapes(min_dims=0, max_dims=2, max_side=6), elements=FLOATS),
        max_size=5,
    )
)
def test_arbitrary_traces_to_monitor(trace):
    try:
        verdict = bcbf.monitor("G[0,6] (norm(p - [5,2])^2 >= 1.5^2) & F[0,1] px >= 0", trace)
    except (ValueError, TypeError):
        return
    assert isinstance(verdict["satisfied"], bool)
