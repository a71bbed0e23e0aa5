//! The task-level construction (docs/method.md, "Task-level construction"): the time-aligned
//! contraction grid keeps the shifted previous plan exactly feasible, and campaign variants of the
//! paper's task (`examples/campaign.rs`, seed 1) that the paper's construction fails, one per
//! failure mechanism, are satisfied by the monitor under the default construction.

use bcbf::backup::{BackupPlan, Grid};
use bcbf::monitor;
use bcbf::scenario::Scenario;
use bcbf::settings::Construction;
use bcbf::sim::Reference;

/// `Grid::aligned` puts the nodes at `b − j·Δ`: the first stage in `(0, Δ]`, whole stages after
/// it, zero-length stages at the end, the total the horizon.
#[test]
fn aligned_grid_keeps_its_nodes_at_fixed_times() {
    let (dt, k, b) = (0.1, 20, 3.0);
    for step in 0..200 {
        let t = 1.0 + step as f64 * 0.01;
        let grid = Grid::aligned(b - t, dt, k);
        assert!(
            grid.first > 0.0 && grid.first <= dt + 1e-6,
            "t = {t}: {grid:?}"
        );
        assert!((grid.offset(k) - (b - t)).abs() < 1e-9, "t = {t}: {grid:?}");
        for node in 1..=grid.full + 1 {
            let time = t + grid.offset(node);
            let j = (b - time) / dt;
            assert!(
                (j - j.round()).abs() < 1e-6,
                "t = {t}, node {node} at {time}"
            );
        }
        for stage in grid.full + 1..k {
            assert_eq!(grid.length(stage), 0.0);
        }
    }
}

/// In the contraction phase of the paper run, the plan of target 1 shifted by one control step
/// onto the next aligned grid, from the state its first input leads to, is the same trajectory:
/// the same terminal state, so the terminal reach constraint still holds (the paper's `H(t)/K`
/// grid moves every node instead).
#[test]
fn shifted_plan_is_exactly_a_candidate_of_the_next_problem() {
    let scenario = Scenario::paper().unwrap();
    let plant = scenario.plant.as_ref();
    let mut filter = scenario.filter().unwrap();
    let dt = scenario.settings.dt;
    let (horizon, stages) = (scenario.settings.horizon, scenario.settings.stages);
    let mut x = scenario.initial_state.clone();
    let (mut u, mut u_ref) = (vec![0.0; 2], vec![0.0; 2]);
    let mut checked = 0;
    for step in 0..280 {
        let t = step as f64 * dt;
        scenario.reference.eval(t, &x, &mut u_ref);
        filter.step(plant, t, &x, &u_ref, &mut u);
        let backup = &filter.backups()[0];
        if let (true, Some(plan)) = (filter.is_running(backup, t), backup.plan()) {
            let b = backup.schedule.b;
            if plan.contracting && t > b - horizon + dt && b - t > 2.0 * dt {
                assert!(plan.grid.aligned, "t = {t}");
                let mut next = vec![0.0; 4];
                plant.step(&x, plan.input(0), dt, &mut next);
                let mut shifted = BackupPlan::new(4, 2, stages);
                let grid = Grid::aligned(b - t - dt, horizon / stages as f64, stages);
                let mut work = bcbf::sensitivity::RolloutWork::new(4, 2);
                shifted.shift_from_grid(plan, plant, &next, t + dt, grid, &mut work);
                for (a, e) in shifted.terminal().iter().zip(plan.terminal()) {
                    assert!((a - e).abs() < 1e-9, "t = {t}: {a} against {e}");
                }
                checked += 1;
            }
        }
        let mut after = vec![0.0; 4];
        plant.step(&x, &u, dt, &mut after);
        x = after;
    }
    assert!(checked > 50, "{checked} contracted steps checked");
}

/// The paper's construction fails the variant `text`, the task-level construction satisfies it.
fn paper_fails_task_holds(text: &str) {
    let (paper, _) = satisfied(text, Construction::Paper);
    assert!(!paper, "the paper's construction fails this variant");
    let (task, verdict) = satisfied(text, Construction::Task);
    assert!(task, "{verdict:?}");
}

/// Runs `text` under `construction`; whether the monitor says it is satisfied, and the verdict.
fn satisfied(text: &str, construction: Construction) -> (bool, monitor::Verdict) {
    let set = format!("controller.construction={}", construction.name());
    let scenario = Scenario::from_toml(text, "campaign variant", &[set]).unwrap();
    let run = scenario.simulate(&mut scenario.filter().unwrap()).unwrap();
    let verdict = monitor::evaluate(&scenario.task, &run.sample_times, &run.samples).unwrap();
    (verdict.satisfied, verdict)
}

/// Campaign variant 111, plan lost while the previous target's backup still runs: the paper's overlapping backups ask for conflicting reach rows, the QP is infeasible and the fallback applies one backup's input; with the backups one at a time there is one reach row at a time.
#[test]
fn overlapping_backups_no_longer_conflict() {
    let text = r#"
# Campaign variant 111 (examples/campaign.rs, seed 1) (reference: Sinusoid).
name = "campaign-1-111"
duration = 8.39
task = """
G[0, 8.39] norm(p - [8.43, 7.81])^2 >= 1.27^2 &
F[0.31, 3.07] norm(p - [2.8, 4.26])^2 <= 0.97^2 &
F[3.26, 5.99] norm(p - [6.47, 5.63])^2 <= 1.01^2 &
F[5.55, 8.39] norm(p - [11.37, 6.62])^2 <= 0.97^2
"""

[model]
kind = "double_integrator_2d"

[initial]
state = [0.41, -0.15, 0.55, 0.31]

[input]
lower = [-7.67, -7.67]
upper = [7.67, 7.67]

[reference]
kind = "expression"
u = ["0.24 + sin(pi * t)", "-0.48 + cos(pi * t)"]

[controller]
dt = 0.02
horizon = 1.9
lead = 0.27
"#;
    paper_fails_task_holds(text);
}

/// Campaign variant 1, next backup starts infeasible after an early reach: target 1 is reached early, the reference carries the robot away until target 2's backup starts at a − lead; started at the reach, it holds the robot from the start.
#[test]
fn next_backup_starts_at_the_previous_reach() {
    let text = r#"
# Campaign variant 1 (examples/campaign.rs, seed 1) (reference: Sinusoid).
name = "campaign-1-1"
duration = 7.18
task = """
G[0, 7.18] norm(p - [-1.05, 4.84])^2 >= 0.54^2 &
G[0, 7.18] norm(p - [2.57, 2.63])^2 >= 1.19^2 &
F[0.8, 3.25] norm(p - [0.72, 3.88])^2 <= 0.74^2 &
F[5.48, 7.18] norm(p - [-3.96, 4.16])^2 <= 0.91^2
"""

[model]
kind = "double_integrator_2d"

[initial]
state = [0.39, 0.41, 0.0, 0.0]

[input]
lower = [-4.53, -4.53]
upper = [4.53, 4.53]

[reference]
kind = "expression"
u = ["-0.2 + sin(pi * t)", "-2.72 + cos(pi * t)"]

[controller]
dt = 0.01
horizon = 1.8
lead = 0.14
"#;
    paper_fails_task_holds(text);
}

/// Campaign variant 55, obstacle entered after an infeasible QP whose fallback applied a reach backup's input; the prioritised fallback keeps the Always rows and relaxes the reach rows.
#[test]
fn obstacle_kept_when_the_qp_is_infeasible() {
    let text = r#"
# Campaign variant 55 (examples/campaign.rs, seed 1) (reference: Sinusoid).
name = "campaign-1-55"
duration = 6.22
task = """
G[0, 6.22] norm(p - [-0.6, 0.96])^2 >= 0.54^2 &
G[0, 6.22] norm(p - [0.68, -1.55])^2 >= 1.02^2 &
F[2.14, 4.15] norm(p - [1.45, 1.86])^2 <= 0.98^2 &
F[3.89, 6.22] norm(p - [3.57, 3.73])^2 <= 1.08^2
"""

[model]
kind = "double_integrator_2d"

[initial]
state = [0.3, -0.07, -1.35, -0.61]

[input]
lower = [-4.86, -4.86]
upper = [4.86, 4.86]

[reference]
kind = "expression"
u = ["-0 + sin(pi * t)", "-0 + cos(pi * t)"]

[controller]
dt = 0.02
horizon = 0.9
lead = 0.11
"#;
    paper_fails_task_holds(text);
}

/// Campaign variant 103, obstacle entered with the QP solved, between the backups' nodes (a reference pulling into the obstacle); the Always margin covers the chords.
#[test]
fn obstacle_kept_between_backup_nodes() {
    let text = r#"
# Campaign variant 103 (examples/campaign.rs, seed 1) (reference: IntoObstacle).
name = "campaign-1-103"
duration = 8.65
task = """
G[0, 8.65] norm(p - [9.49, 3.01])^2 >= 1.12^2 &
G[0, 8.65] norm(p - [0.79, 2.24])^2 >= 1.14^2 &
F[0.53, 3.42] norm(p - [2.68, 1.18])^2 <= 0.74^2 &
F[3.73, 6.2] norm(p - [7.33, 1.81])^2 <= 0.77^2 &
F[5.85, 8.65] norm(p - [9.74, 0.87])^2 <= 0.92^2
"""

[model]
kind = "double_integrator_2d"

[initial]
state = [0.26, -0.07, 0.0, 0.0]

[input]
lower = [-5.2, -5.2]
upper = [5.2, 5.2]

[reference]
kind = "expression"
u = ["3.61 * (9.49 - px) - 2 * vx", "3.61 * (3.01 - py) - 2 * vy"]

[controller]
dt = 0.01
horizon = 0.9
lead = 0.45
"#;
    paper_fails_task_holds(text);
}

/// Campaign variant 15, a plan lost after stretches of infeasible QPs (three targets, an obstacle window opening mid-run).
#[test]
fn plan_kept_after_an_infeasible_qp() {
    let text = r#"
# Campaign variant 15 (examples/campaign.rs, seed 1) (reference: Away).
name = "campaign-1-15"
duration = 8.04
task = """
G[2.73, 4.36] norm(p - [4.35, 1.38])^2 >= 1.36^2 &
G[0, 8.04] norm(p - [2.18, -0.02])^2 >= 0.86^2 &
F[1.34, 3.58] norm(p - [1.79, 2.41])^2 <= 0.71^2 &
F[3.46, 5.81] norm(p - [5.59, 3.93])^2 <= 1.03^2 &
F[5.24, 8.04] norm(p - [7.97, 6.5])^2 <= 0.72^2
"""

[model]
kind = "double_integrator_2d"

[initial]
state = [0.39, -0.31, 0.0, 0.0]

[input]
lower = [-4.68, -4.68]
upper = [4.68, 4.68]

[reference]
kind = "expression"
u = ["-1.09 + sin(pi * t)", "-2.11 + cos(pi * t)"]

[controller]
dt = 0.02
horizon = 2.3
lead = 0.44
"#;
    paper_fails_task_holds(text);
}
