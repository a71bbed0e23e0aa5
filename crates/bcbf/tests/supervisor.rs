//! The remaining-task supervisor (docs/method.md, "Remaining-task supervisor"): every task the
//! planner certifies is satisfied, the Always parts are kept whenever they alone are certified,
//! and the supervisor's bookkeeping matches the monitor's.

use bcbf::plan::{plan, PlanOptions, PlanStatus};
use bcbf::scenario::Scenario;
use bcbf::settings::SupervisorMode;
use bcbf::sim::Reference;
use bcbf::spec::Temporal;
use bcbf::supervisor::Level;
use bcbf::sweep::{RunStatus, Sweep};

fn campaign(name: &str) -> Sweep {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../sweeps/");
    let text = std::fs::read_to_string(format!("{dir}{name}")).unwrap();
    let file = Sweep::parse(&text, name).unwrap();
    let scenario_path = format!("{dir}{}", file.scenario.as_deref().unwrap());
    let scenario = std::fs::read_to_string(&scenario_path).unwrap();
    Sweep::new(file, name, Some((&scenario, &scenario_path))).unwrap()
}

/// A fixed slice of the shipped randomized campaign (BENCHMARKS.md quotes the whole of it): each
/// run whose task the planner certifies is satisfied, and no run whose Always parts it certifies
/// enters an obstacle.
#[test]
fn certified_campaign_tasks_are_satisfied() {
    let mut certified = 0;
    for (name, runs) in [
        ("campaign_two_targets.toml", 0..6),
        ("campaign_three_targets.toml", 0..4),
    ] {
        let sweep = campaign(name);
        for r in runs {
            let row = sweep.run_with(r, None, true);
            assert!(
                matches!(row.status, RunStatus::Satisfied | RunStatus::Violated),
                "{name} run {r}: {}",
                row.message
            );
            if row.plan.as_deref() == Some("certified") {
                certified += 1;
                assert_eq!(
                    row.status,
                    RunStatus::Satisfied,
                    "{name} run {r}: certified but {} (robustness {})",
                    row.message,
                    row.robustness
                );
            }
            if row.safety_plan.as_deref() == Some("certified") {
                let always = sweep.parts().iter().zip(&row.parts);
                for ((op, window), part) in always {
                    if *op == Temporal::Always {
                        assert!(
                            part.min_h.is_some_and(|h| h >= 0.0),
                            "{name} run {r}: Always part {window:?} violated, min h {:?}",
                            part.min_h
                        );
                    }
                }
            }
        }
    }
    assert!(certified >= 8, "{certified} of 10 runs certified");
}

/// The supervisor's first plan is `bcbf plan`'s: certified for the paper task, so the run keeps a
/// plan of the whole task to its end, and the result is satisfied.
#[test]
fn paper_scenario_keeps_a_plan_of_the_whole_task() {
    let scenario = Scenario::paper().unwrap();
    assert_eq!(
        plan(&scenario, &PlanOptions::default()).unwrap().status,
        PlanStatus::Certified
    );
    let mut filter = scenario.filter().unwrap();
    let mut run_levels = Vec::new();
    let model = scenario.plant.as_ref();
    let mut x = scenario.initial_state.clone();
    let (mut u, mut u_ref, mut next) = (vec![0.0; 2], vec![0.0; 2], vec![0.0; 4]);
    let dt = scenario.settings.dt;
    for step in 0..300 {
        let t = step as f64 * dt;
        scenario.reference.eval(t, &x, &mut u_ref);
        filter.step(model, t, &x, &u_ref, &mut u);
        run_levels.push(filter.supervisor().and_then(|s| s.level()));
        let sub = dt / scenario.settings.substeps as f64;
        for _ in 0..scenario.settings.substeps {
            model.step(&x, &u, sub, &mut next);
            std::mem::swap(&mut x, &mut next);
        }
    }
    assert!(
        run_levels.iter().all(|l| *l == Some(Level::Task)),
        "{run_levels:?}"
    );
    let stats = filter.supervisor().unwrap().stats();
    assert!(
        stats.quick_accepted > 0 && stats.full_rollouts > 0 && stats.searches > 0,
        "{stats:?}"
    );
    let mut filter = scenario.filter().unwrap();
    let run = scenario.simulate(&mut filter).unwrap();
    let verdict = bcbf::monitor::evaluate(&scenario.task, &run.sample_times, &run.samples).unwrap();
    assert!(verdict.satisfied, "{verdict:?}");
    assert_eq!(run.fallbacks.supervisor_no_plan, 0);
}

/// `controller.supervisor`: `plan` by default, `none` under the paper's construction unless set,
/// and a bad value is a located error.
#[test]
fn supervisor_key_defaults_and_errors() {
    let with = |sets: &[&str]| {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        Scenario::from_toml(bcbf::scenario::PAPER_TOML, "paper.toml", &sets)
    };
    assert_eq!(with(&[]).unwrap().settings.supervisor, SupervisorMode::Plan);
    assert_eq!(
        with(&["controller.construction=\"paper\""])
            .unwrap()
            .settings
            .supervisor,
        SupervisorMode::None
    );
    assert_eq!(
        with(&[
            "controller.construction=\"paper\"",
            "controller.supervisor=\"plan\""
        ])
        .unwrap()
        .settings
        .supervisor,
        SupervisorMode::Plan
    );
    let err = with(&["controller.supervisor=\"always\""])
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("controller.supervisor")
            && err
                .contains("must be `plan` (the remaining-task supervisor) or `none`, got `always`"),
        "{err}"
    );
    assert!(with(&["controller.supervisor=\"none\""])
        .unwrap()
        .filter()
        .unwrap()
        .supervisor()
        .is_none());
}

/// A plant unlike the model (a heavier robot) leaves the plan; the supervisor re-judges and plans
/// again from the state it sees, without a panic, and counts what it did.
#[test]
fn plant_unlike_the_model_is_handled() {
    let sets: Vec<String> =
        ["sim.disturbance={ kind = \"uniform\", bound = [0.0, 0.0, 0.3, 0.3] }"]
            .iter()
            .map(|s| s.to_string())
            .collect();
    let scenario = Scenario::from_toml(bcbf::scenario::PAPER_TOML, "paper.toml", &sets).unwrap();
    let mut filter = scenario.filter().unwrap();
    let run = scenario.simulate(&mut filter).unwrap();
    assert_eq!(run.steps.len(), 600);
    let f = &run.fallbacks;
    assert!(
        f.supervisor_replanned
            + f.supervisor_blended
            + f.supervisor_plan_input
            + f.supervisor_no_plan
            > 0,
        "{f:?}"
    );
}

/// A run longer than its task: the supervisor plans to the task's end only, so the run is the
/// default run over the task's 6 s, and after the task nothing is changed.
#[test]
fn a_run_longer_than_its_task_is_the_task_run_then_the_reference() {
    let scenario = Scenario::paper().unwrap();
    let long = Scenario::from_toml(
        bcbf::scenario::PAPER_TOML,
        "paper.toml",
        &["duration=20".to_string()],
    )
    .unwrap();
    assert_eq!(
        bcbf::supervisor::planned_duration(&long.task, long.settings.dt, long.duration),
        6.0
    );
    assert_eq!(
        bcbf::supervisor::planned_duration(&long.task, long.settings.dt, 2.5),
        2.5
    );
    let run = scenario.simulate(&mut scenario.filter().unwrap()).unwrap();
    let mut long_filter = long.filter().unwrap();
    let long_run = long.simulate(&mut long_filter).unwrap();
    assert_eq!(long_filter.supervisor().unwrap().planned_steps(), 600);
    assert_eq!(run.steps.len(), 600);
    assert_eq!(long_run.steps.len(), 2000);
    for (a, b) in run.steps.iter().zip(&long_run.steps) {
        assert_eq!((a.t, &a.x, &a.u), (b.t, &b.x, &b.u));
    }
    for s in &long_run.steps[600..] {
        assert_eq!(s.u, s.u_ref, "at t = {}", s.t);
    }
    let verdict =
        bcbf::monitor::evaluate(&long.task, &long_run.sample_times, &long_run.samples).unwrap();
    assert!(verdict.satisfied, "{verdict:?}");
}
