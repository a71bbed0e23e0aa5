"""What calling `SafetyFilter.step` from Python adds to the Rust step, on the paper scenario.

    python crates/bcbf-py/bench/step_overhead.py [--runs 5]

Each call is timed from Python (time.perf_counter_ns around `step`) and from Rust (the report's
`step_us`, the time of the filter's step itself, measured inside the call with the GIL
released). The difference per call is what the binding adds: converting the arrays, taking the
lock, releasing and taking back the GIL, and making the result array. Prints medians over all
calls of all runs, and the median of the per-call differences.
"""

import argparse
import time

import numpy as np

import bcbf


def plant_step(x, u, h):
    p, v = x[:2], x[2:]
    return np.concatenate([p + v * h + 0.5 * u * h * h, v + u * h])


def one_run(scenario, into):
    filt = bcbf.SafetyFilter(scenario)
    dt = scenario.dt
    x = scenario.initial_state
    wall, inner = [], []
    out = np.zeros(len(scenario.input_names)) if into else None
    for k in range(int(round(scenario.duration / dt))):
        t = k * dt
        u_ref = scenario.reference(t, x)
        start = time.perf_counter_ns()
        u = filt.step(t, x, u_ref, out)
        wall.append((time.perf_counter_ns() - start) / 1e3)
        inner.append(filt.last_report["step_us"])
        x = plant_step(x, u, dt)
    return np.array(wall), np.array(inner)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--supervisor", default=None, help='controller.supervisor ("plan" or "none")')
    parser.add_argument("--out", action="store_true", help="step into a preallocated array (out=)")
    args = parser.parse_args()
    overrides = {"controller.supervisor": args.supervisor} if args.supervisor else None
    scenario = bcbf.Scenario.paper(overrides)
    walls, inners = zip(*(one_run(scenario, args.out) for _ in range(args.runs)))
    wall, inner = np.concatenate(walls), np.concatenate(inners)
    # The timer's own cost: two back-to-back readings.
    clock = []
    for _ in range(10000):
        a = time.perf_counter_ns()
        clock.append((time.perf_counter_ns() - a) / 1e3)
    timer = float(np.median(clock))
    added = wall - inner
    print(f"{len(wall)} calls over {args.runs} runs of the paper scenario"
          + (f" (supervisor {args.supervisor})" if args.supervisor else "")
          + (" into out=" if args.out else ""))
    print(f"  step from Python: median {np.median(wall):.2f} µs")
    print(f"  step in Rust:     median {np.median(inner):.2f} µs")
    print(f"  added per call:   median {np.median(added):.2f} µs, p95 {np.percentile(added, 95):.2f} µs"
          f" (the timer itself: {timer:.2f} µs)")


if __name__ == "__main__":
    main()
