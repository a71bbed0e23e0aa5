"""`bcbf.SafetyFilter` in a loop the test owns reproduces `bcbf run`; its reports and errors."""

import threading

import numpy as np
import pytest

import bcbf


def double_integrator_step(x: np.ndarray, u: np.ndarray, h: float) -> np.ndarray:
    """The exact discretization of the 2-D double integrator over `h` with `u` held."""
    p, v = x[:2], x[2:]
    return np.concatenate([p + v * h + 0.5 * u * h * h, v + u * h])


def own_loop(scenario: bcbf.Scenario, filt: bcbf.SafetyFilter, steps=None):
    """The user's loop: the filter every `dt`, the plant integrated as `bcbf run` samples it."""
    dt, substeps = scenario.dt, scenario.substeps
    if steps is None:
        steps = int(round(scenario.duration / dt))
    x = scenario.initial_state
    xs, us = [], []
    for k in range(steps):
        t = k * dt
        u = filt.step(t, x, scenario.reference(t, x))
        xs.append(x)
        us.append(u)
        for _ in range(substeps):
            x = double_integrator_step(x, u, dt / substeps)
    return np.array(xs), np.array(us), x


def test_own_loop_reproduces_the_run():
    scenario = bcbf.Scenario.paper()
    result = bcbf.run(scenario)
    xs, us, final = own_loop(scenario, bcbf.SafetyFilter(scenario))
    run_x = np.column_stack([result.trajectory[n] for n in scenario.state_names])[:-1]
    run_u = np.column_stack([result.trajectory[n] for n in scenario.input_names])[:-1]
    assert xs.shape == run_x.shape
    np.testing.assert_allclose(xs, run_x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(us, run_u, rtol=0, atol=1e-9)
    np.testing.assert_allclose(final, result.summary["final_state"], rtol=0, atol=1e-9)


def test_own_loop_reproduces_the_command_file(tmp_path, bcbf_bin):
    from conftest import run_cli

    done = run_cli(bcbf_bin, "run", "--no-plots", "--quiet", "--out", str(tmp_path))
    assert done.returncode == 0, done.stderr
    cli = np.genfromtxt(tmp_path / "trajectory.csv", delimiter=",", names=True)
    scenario = bcbf.Scenario.paper()
    xs, us, _ = own_loop(scenario, bcbf.SafetyFilter(scenario))
    run_x = np.column_stack([cli[n] for n in scenario.state_names])[:-1]
    run_u = np.column_stack([cli[n] for n in scenario.input_names])[:-1]
    np.testing.assert_allclose(xs, run_x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(us, run_u, rtol=0, atol=1e-9)


def test_reset_starts_again():
    scenario = bcbf.Scenario.paper()
    filt = bcbf.SafetyFilter(scenario)
    first, _, _ = own_loop(scenario, filt, steps=100)
    filt.reset()
    assert filt.last_report is None
    again, _, _ = own_loop(scenario, filt, steps=100)
    np.testing.assert_array_equal(first, again)


def test_last_report():
    scenario = bcbf.Scenario.paper()
    filt = bcbf.SafetyFilter(scenario)
    assert filt.last_report is None
    x = scenario.initial_state
    u = filt.step(0.0, x, [0.0, 0.0])
    lower, upper = scenario.input_bounds
    assert u.shape == (2,) and np.all(lower - 1e-9 <= u) and np.all(u <= upper + 1e-9)
    report = filt.last_report
    assert report["t"] == 0.0
    assert report["active"] == [1, 2]
    assert [b["part"] for b in report["backups"]] == [2]
    assert report["backups"][0]["status"] in {"solved", "not_converged", "recovery",
                                              "shifted_previous", "infeasible"}
    assert report["qp"] in {"solved", "infeasible", "solver_failure"}
    assert isinstance(report["fallbacks"], dict)
    assert report["supervisor"]["action"] in {"idle", "kept", "replanned", "blended",
                                              "plan_input", "no_plan"}
    for key in ["backup_us", "filter_us", "step_us"]:
        assert report[key] >= 0
    assert report["step_us"] >= report["backup_us"]
    assert filt.state_names == ["px", "py", "vx", "vy"]
    assert filt.input_names == ["ax", "ay"]


def test_step_takes_lists_and_arrays_alike():
    scenario = bcbf.Scenario.paper()
    a, b = bcbf.SafetyFilter(scenario), bcbf.SafetyFilter(scenario)
    x = scenario.initial_state
    ua = a.step(0.0, x, np.zeros(2))
    ub = b.step(0.0, [float(v) for v in x], [0, 0])
    np.testing.assert_array_equal(ua, ub)
    # A strided view is read correctly too.
    wide = np.zeros((4, 2))
    wide[:, 0] = x
    uc = bcbf.SafetyFilter(scenario).step(0.0, wide[:, 0], np.zeros(2))
    np.testing.assert_array_equal(ua, uc)


@pytest.mark.parametrize(
    "x, u_ref, error, message",
    [
        (np.zeros(3), np.zeros(2), ValueError, r"x must be a 1-D array of 4 numbers, got 3 numbers"),
        (np.zeros((2, 2)), np.zeros(2), ValueError, r"x must be a 1-D array of 4 numbers, got shape \(2, 2\)"),
        (np.zeros(4), np.zeros(3), ValueError, r"u_ref must be a 1-D array of 2 numbers, got 3 numbers"),
        (["a", "b", "c", "d"], np.zeros(2), TypeError, r"x must be numbers convertible to float64"),
        (np.array([0, 0, np.nan, 0]), np.zeros(2), ValueError, r"x\[2\] is NaN: every entry must be a finite number"),
        (np.zeros(4), [np.inf, 0], ValueError, r"u_ref\[0\] is inf"),
        (None, np.zeros(2), ValueError, r"x must be a 1-D array of 4 numbers, got shape \(\)"),
    ],
)
def test_step_rejects_bad_arrays(x, u_ref, error, message):
    filt = bcbf.SafetyFilter(bcbf.Scenario.paper())
    with pytest.raises(error, match=message):
        filt.step(0.0, x, u_ref)
    # The filter is still usable after a refused call.
    assert filt.step(0.0, np.zeros(4), np.zeros(2)).shape == (2,)


def test_step_rejects_a_time_that_is_not_finite():
    filt = bcbf.SafetyFilter(bcbf.Scenario.paper())
    with pytest.raises(ValueError, match="t must be a finite number, got NaN"):
        filt.step(float("nan"), np.zeros(4), np.zeros(2))


def test_filters_step_in_threads():
    scenario = bcbf.Scenario.paper()
    expected, _, _ = own_loop(scenario, bcbf.SafetyFilter(scenario), steps=50)
    results = [None, None]

    def work(i):
        results[i] = own_loop(scenario, bcbf.SafetyFilter(scenario), steps=50)[0]

    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for r in results:
        np.testing.assert_array_equal(r, expected)


def test_step_into_out():
    scenario = bcbf.Scenario.paper()
    a, b = bcbf.SafetyFilter(scenario), bcbf.SafetyFilter(scenario)
    x = scenario.initial_state
    out = np.full(2, np.nan)
    returned = b.step(0.0, x, np.zeros(2), out)
    assert returned is out or np.shares_memory(returned, out)
    np.testing.assert_array_equal(out, a.step(0.0, x, np.zeros(2)))
    for bad in [np.zeros(3), np.zeros(2, dtype=np.float32), np.zeros((2, 2))[:, 0], [0.0, 0.0]]:
        with pytest.raises(ValueError, match="out must be a writable contiguous float64 array of 2 numbers"):
            b.step(0.01, x, np.zeros(2), bad)
        # A refused call leaves the filter as it was: its last step is still the one at t = 0.
        assert b.last_report["t"] == 0.0
    frozen = np.zeros(2)
    frozen.flags.writeable = False
    with pytest.raises(ValueError, match="out must be a writable"):
        b.step(0.02, x, np.zeros(2), frozen)
