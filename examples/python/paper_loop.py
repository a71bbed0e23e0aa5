"""The paper's scenario in a control loop you own: your numpy simulation of the double integrator,
bcbf's safety filter called every 10 ms, the result verified with bcbf's monitor and plotted.

    pip install ./crates/bcbf-py matplotlib
    python examples/python/paper_loop.py [OUT.png]

The filter only sees the measured state and the reference; the plant, its integration and the
reference are this script's. It prints the verdict and writes the figure (default paper_loop.png).
"""

import sys
from pathlib import Path

import numpy as np

import bcbf

ROOT = Path(__file__).resolve().parents[2]


def plant_step(x, u, h):
    """The exact discretization of the 2-D double integrator over h with u held."""
    p, v = x[:2], x[2:]
    return np.concatenate([p + v * h + 0.5 * u * h * h, v + u * h])


def reference(t, x):
    """A nominal controller that knows nothing of the task: head right at 1 m/s."""
    return 2.0 * (np.array([1.0, 0.0]) - x[2:])


def main(out: Path) -> int:
    scenario = bcbf.Scenario.from_file(ROOT / "scenarios" / "paper.toml")
    filt = bcbf.SafetyFilter(scenario)
    dt, substeps = scenario.dt, scenario.substeps
    steps = int(round(scenario.duration / dt))

    x = scenario.initial_state
    times, states, inputs, references, step_us = [0.0], [x], [], [], []
    for k in range(steps):
        t = k * dt
        u_ref = reference(t, x)
        u = filt.step(t, x, u_ref)
        step_us.append(filt.last_report["step_us"])
        inputs.append(u)
        references.append(u_ref)
        for s in range(substeps):  # samples between control steps, for the monitor
            x = plant_step(x, u, dt / substeps)
            times.append(t + (s + 1) * dt / substeps)
            states.append(x)

    states = np.array(states)
    trace = {"t": np.array(times), **{n: states[:, i] for i, n in enumerate(scenario.state_names)}}
    verdict = bcbf.monitor(scenario.task, trace)
    word = "satisfied" if verdict["satisfied"] else "VIOLATED"
    print(f"task: {scenario.task}")
    print(f"{word} (robustness {verdict['robustness']:.4f})")
    for part in verdict["parts"]:
        detail = (f"reached at t = {part['reach_time']:.3f} s" if part["kind"] == "eventually"
                  else f"min h = {part['robustness']:.4f}")
        print(f"  part {part['part']} {part['kind']} {part['interval']}: {detail}")
    print(f"filter step: median {np.median(step_us):.0f} µs, max {np.max(step_us):.0f} µs")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.5))
    ang = np.linspace(0, 2 * np.pi, 200)
    # The regions of scenarios/paper.toml (its [params]).
    for (cx, cy), r, colour, label in [((5, 2), 1.5, "tab:red", "obstacle"),
                                       ((2, 4), 1.0, "tab:green", "target 1, [0.2, 3] s"),
                                       ((6, 5), 1.0, "tab:blue", "target 2, [3.2, 6] s")]:
        ax.fill(cx + r * np.cos(ang), cy + r * np.sin(ang), color=colour, alpha=0.25, label=label)
    ax.plot(states[:, 0], states[:, 1], "k-", lw=1.5, label="closed loop")
    ax.plot(*states[0, :2], "ko")
    ax.set_aspect("equal")
    ax.set_xlabel("px (m)")
    ax.set_ylabel("py (m)")
    ax.set_title(f"paper task, {word} (ρ = {verdict['robustness']:.3f})")
    ax.legend(loc="lower right", fontsize=8)
    control_t = np.arange(steps) * dt
    inputs, references = np.array(inputs), np.array(references)
    for i, name in enumerate(scenario.input_names):
        bx.plot(control_t, inputs[:, i], label=f"{name} filtered")
        bx.plot(control_t, references[:, i], "--", label=f"{name} reference")
    bx.set_xlabel("t (s)")
    bx.set_ylabel("input (m/s²)")
    bx.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")
    return 0 if verdict["satisfied"] else 1


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("paper_loop.png")))
