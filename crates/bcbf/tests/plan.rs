//! The planner (`bcbf::plan`, docs/plan.md): a certified plan is one whose inputs, rolled out
//! through the plant at the scenario's own sampling by this test (not by the planner), the
//! monitor judges satisfied; designed-infeasible variants are never certified; `infeasible`
//! comes with its proof; the planner re-plans from a later start.

use bcbf::monitor;
use bcbf::plan::{plan, plan_from, Plan, PlanOptions, PlanStatus, Start};
use bcbf::scenario::Scenario;
use std::path::Path;

const SHIPPED: [&str; 8] = [
    "paper",
    "three_obstacles",
    "double_integrator_3d",
    "unicycle",
    "dynamic_unicycle",
    "custom_robot",
    "planar_quadrotor",
    "planar_quadrotor_feedback",
];

fn scenario(name: &str, overrides: &[&str]) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../scenarios/{name}.toml"));
    let text = std::fs::read_to_string(&path).expect("a shipped scenario");
    Scenario::from_toml(&text, name, overrides).expect("a valid scenario")
}

/// The plan's inputs rolled out from the scenario's initial state exactly as `bcbf run` samples a
/// run (every substep of every control period, the input held over the period), here, in the
/// test: times and states for the monitor.
fn rollout(s: &Scenario, x0: &[f64], t0: f64, plan: &Plan) -> (Vec<f64>, Vec<f64>) {
    let (dt, substeps) = (s.settings.dt, s.settings.substeps);
    let m = s.plant.input_dim();
    let mut x = x0.to_vec();
    let mut next = x.clone();
    let (mut times, mut states) = (vec![t0], x.clone());
    for (k, &t) in plan.step_times.iter().enumerate() {
        let h = dt.min(s.duration - t);
        let u = &plan.inputs[k * m..(k + 1) * m];
        for (j, (&lo, &hi)) in s.bounds.lower.iter().zip(&s.bounds.upper).enumerate() {
            assert!(
                lo <= u[j] && u[j] <= hi,
                "input {j} = {} outside [{lo}, {hi}]",
                u[j]
            );
        }
        for i in 0..substeps {
            s.plant.step(&x, u, h / substeps as f64, &mut next);
            std::mem::swap(&mut x, &mut next);
            times.push(if i + 1 == substeps {
                t + h
            } else {
                t + (i + 1) as f64 * h / substeps as f64
            });
            states.extend_from_slice(&x);
        }
    }
    assert_eq!(times.last().copied(), plan.sample_times.last().copied());
    (times, states)
}

/// Every shipped scenario gets a certified plan, for the whole task and for its Always parts
/// alone, and the monitor judges the test's own rollout of the plan's inputs satisfied.
#[test]
fn certified_plans_of_every_shipped_scenario_pass_the_monitor() {
    for name in SHIPPED {
        let s = scenario(name, &[]);
        for safety_only in [false, true] {
            let options = PlanOptions::default().with_safety_only(safety_only);
            let o = plan(&s, &options).expect("valid options");
            println!(
                "{name}{}: {} in {:.1} ms ({} solves, {} initializations, margin {})",
                if safety_only { " --safety-only" } else { "" },
                o.status.name(),
                o.stats.elapsed.as_secs_f64() * 1e3,
                o.stats.solves,
                o.stats.initializations,
                o.stats.margin,
            );
            assert_eq!(o.status, PlanStatus::Certified, "{name} {safety_only}");
            let p = o.plan.as_ref().expect("a certified plan");
            let (times, states) = rollout(&s, &s.initial_state, 0.0, p);
            let task = if safety_only { &o.task } else { &s.task };
            let verdict = monitor::evaluate(task, &times, &states).expect("judged");
            assert!(verdict.satisfied, "{name}: {verdict:?}");
            assert_eq!(Some(verdict.robustness), o.robustness());
            if safety_only {
                assert!(o.task.eventually_indices().next().is_none());
            }
        }
    }
}

/// A target farther than the input bounds allow within its window is `infeasible`, with the
/// reachability bound named in the proof, and without a search.
#[test]
fn a_target_out_of_reach_is_infeasible_with_the_bound() {
    let s = scenario(
        "paper",
        &["input.lower=[-0.5,-0.5]", "input.upper=[0.5,0.5]"],
    );
    let o = plan(&s, &PlanOptions::default()).unwrap();
    assert_eq!(o.status, PlanStatus::Infeasible);
    let proof = o.infeasibility.as_ref().expect("a proof");
    assert_eq!((proof.part, proof.kind), (1, "reachability"));
    assert!(proof.message.contains("reachability bound"), "{proof}");
    // |p_i(t)| ≤ ½ · 0.5 · 3² = 2.25 by t = 3: (2, 4) is 1.75 from that box, beyond radius 1.
    assert!(proof.message.contains("1.7500"), "{proof}");
    assert_eq!(o.stats.solves, 0);
    // The unicycle's speed bound: |p(t)| ≤ 0.5 t ≤ 1.5 by t = 3, and the dynamic unicycle's
    // |p(t)| ≤ ½ · 0.3 t² ≤ 1.35: target 1 at (2, 4) is out of reach for both.
    for (name, set) in [
        ("unicycle", ["input.lower=[-0.5,-3]", "input.upper=[0.5,3]"]),
        (
            "dynamic_unicycle",
            ["input.lower=[-0.3,-3]", "input.upper=[0.3,3]"],
        ),
    ] {
        let o = plan(&scenario(name, &set), &PlanOptions::default()).unwrap();
        assert_eq!(o.status, PlanStatus::Infeasible, "{name}");
        let proof = o.infeasibility.as_ref().unwrap();
        assert_eq!((proof.part, proof.kind), (1, "reachability"), "{name}");
    }
    // At bounds 1.0 the box reaches |p_i| ≤ 4.5, which meets target 1: no proof.
    let s = scenario("paper", &["input.lower=[-1,-1]", "input.upper=[1,1]"]);
    let o = plan(&s, &PlanOptions::default()).unwrap();
    assert_ne!(o.status, PlanStatus::Infeasible);
}

/// A target inside an obstacle for its whole window is never certified (and not called
/// infeasible: no bound proves it, so it is `not_found`).
#[test]
fn a_target_inside_an_obstacle_is_never_certified() {
    let task =
        "task=\"G[0, 6] (norm(p - [2, 4])^2 >= 1.5^2) & F[0.2, 3] (norm(p - [2, 4])^2 <= 1) \
                & F[3.2, 6] (norm(p - [6, 5])^2 <= 1)\"";
    let s = scenario("paper", &[task]);
    let options = PlanOptions::default().with_time_limit(Some(std::time::Duration::from_secs(5)));
    let o = plan(&s, &options).unwrap();
    assert_eq!(o.status, PlanStatus::NotFound);
    assert!(o.robustness().is_none());
    assert!(o.message().contains("may still be feasible"));
}

/// A start inside an obstacle whose window opens at 0 is `infeasible` (the monitor judges the
/// start state itself), for the task and for its Always parts alone.
#[test]
fn a_start_inside_an_obstacle_is_infeasible() {
    let s = scenario("paper", &["initial.state=[5, 2.5, 0, 0]"]);
    for safety_only in [false, true] {
        let o = plan(&s, &PlanOptions::default().with_safety_only(safety_only)).unwrap();
        assert_eq!(o.status, PlanStatus::Infeasible);
        let proof = o.infeasibility.as_ref().unwrap();
        assert_eq!((proof.part, proof.kind), (0, "initial_state"));
    }
}

/// Start states from which the filter alone (`controller.supervisor = "none"`) misses a target
/// under the construction named: the test runs the filter and the monitor confirms the miss, then
/// the planner certifies the start (the task was feasible). Under the default supervisor these
/// runs are satisfied: it keeps a certified plan of the remaining task.
#[test]
fn starts_the_filter_misses_are_certified() {
    for (name, state, construction) in [
        ("paper", "[0, 1, 0, 0]", "task"),
        ("paper", "[0, 0, 0, 2]", "task"),
        ("paper", "[0, 0, -2, 0]", "task"),
        ("paper", "[0, 0, 0, -4]", "task"),
        ("paper", "[2, 0, 2, 0]", "paper"),
        ("paper", "[1, 0, 3, 0]", "paper"),
        ("three_obstacles", "[0, 0, -2, -2]", "paper"),
        ("unicycle", "[0, 0, 3.1]", "task"),
        ("unicycle", "[1, -1, 0]", "task"),
    ] {
        let start = format!("initial.state={state}");
        let filter_alone = scenario(
            name,
            &[
                &start,
                "controller.supervisor=\"none\"",
                &format!("controller.construction=\"{construction}\""),
            ],
        );
        let run = filter_alone
            .simulate(&mut filter_alone.filter().unwrap())
            .unwrap();
        let verdict =
            monitor::evaluate(&filter_alone.task, &run.sample_times, &run.samples).expect("judged");
        assert!(
            !verdict.satisfied,
            "{name} {state}: the filter alone ({construction}) no longer misses this start"
        );
        let s = scenario(name, &[&start]);
        let o = plan(&s, &PlanOptions::default()).unwrap();
        assert_eq!(o.status, PlanStatus::Certified, "{name} {state}");
        let (times, states) = rollout(&s, &s.initial_state, 0.0, o.plan.as_ref().unwrap());
        assert!(
            monitor::evaluate(&s.task, &times, &states)
                .unwrap()
                .satisfied
        );
    }
}

/// Re-planning from a later control instant (the shrinking-horizon use): from the certified plan's
/// state at t = 2, warm-started from it, with nothing reached yet, the rest of the task is
/// certified on the window from 2 s; with the first target marked reached, it is left out.
#[test]
fn replanning_from_a_later_start() {
    let s = scenario("paper", &[]);
    let first = plan(&s, &PlanOptions::default()).unwrap();
    let p = first.plan.as_ref().unwrap();
    let n = s.plant.state_dim();
    let k = p
        .sample_times
        .iter()
        .position(|&t| (t - 2.0).abs() < 1e-9)
        .unwrap();
    let x = p.samples[k * n..(k + 1) * n].to_vec();
    let start = Start {
        time: 2.0,
        state: x.clone(),
        reached: Vec::new(),
    };
    let again = plan_from(&s, &start, &PlanOptions::default(), Some(p)).unwrap();
    assert_eq!(again.status, PlanStatus::Certified);
    assert_eq!(again.task_parts, vec![0, 1, 2]);
    assert_eq!(again.task.parts()[1].a, 2.0);
    let (times, states) = rollout(&s, &x, 2.0, again.plan.as_ref().unwrap());
    assert!(
        monitor::evaluate(&again.task, &times, &states)
            .unwrap()
            .satisfied
    );
    let reached = Start {
        reached: vec![1],
        ..start
    };
    let rest = plan_from(&s, &reached, &PlanOptions::default(), Some(p)).unwrap();
    assert_eq!(rest.status, PlanStatus::Certified);
    assert_eq!(rest.task_parts, vec![0, 2]);
    // A start between control instants is bad input.
    let off = Start {
        time: 2.005,
        state: x,
        reached: Vec::new(),
    };
    assert!(plan_from(&s, &off, &PlanOptions::default(), None).is_err());
}

/// A campaign's cost: the paper task from 200 start states on a grid near the origin (positions in
/// [−1, 1]², velocities in [−2, 2]², at rest among them), planned for the task and for its Always
/// part; prints the statuses and the total time (`cargo test --release -p bcbf --test plan
/// campaign -- --ignored --nocapture`; BENCHMARKS.md).
#[test]
#[ignore]
fn campaign() {
    let started = std::time::Instant::now();
    let (mut certified, mut not_found, mut infeasible, mut safety) = (0, 0, 0, 0);
    let mut slowest = 0.0_f64;
    let mut k = 0u64;
    for i in 0..200u64 {
        // A fixed low-discrepancy sequence: the same starts on every run.
        let frac = |d: u64| {
            ((i + 1) as f64 * [0.754877666, 0.569840291, 0.430159709, 0.245122334][d as usize])
                .fract()
        };
        let x = [
            2.0 * frac(0) - 1.0,
            2.0 * frac(1) - 1.0,
            4.0 * frac(2) - 2.0,
            4.0 * frac(3) - 2.0,
        ];
        let mut s = scenario("paper", &[]);
        s.initial_state = x.to_vec();
        let o = plan(&s, &PlanOptions::default()).unwrap();
        slowest = slowest.max(o.stats.elapsed.as_secs_f64());
        match o.status {
            PlanStatus::Certified => certified += 1,
            PlanStatus::NotFound => not_found += 1,
            PlanStatus::Infeasible => infeasible += 1,
        }
        let o = plan(&s, &PlanOptions::default().with_safety_only(true)).unwrap();
        safety += usize::from(o.status == PlanStatus::Certified);
        k += 1;
    }
    println!(
        "{k} starts: {certified} certified, {not_found} not found, {infeasible} infeasible; safety-only certified {safety}; {:.2} s in all, slowest plan {:.3} s",
        started.elapsed().as_secs_f64(),
        slowest
    );
}
