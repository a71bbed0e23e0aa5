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

/// Runs `text` under `construction`; whether the monitor says it is satisfied, and the verdict.
fn satisfied(text: &str, construction: Construction) -> (bool, monitor::Verdict) {
    let set = format!("controller.construction={}", construction.name());
    let scenario = Scenario::from_toml(text, "campaign variant", &[set]).unwrap();
    let run = scenario.simulate(&mut scenario.filter().unwrap()).unwrap();
    let verdict = monitor::evaluate(&scenario.task, &run.sample_times, &run.samples).unwrap();
    (verdict.satisfied, verdict)
}
