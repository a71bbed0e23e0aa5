//! The paper's Section V scenario end to end (docs/method.md, §7): the closed loop satisfies the task
//! according to the independent monitor, and a non-finite state or reference stops the run with
//! `SimError::NonFinite` at the step where it appears instead of panicking.

use bcbf::dynamics::{DoubleIntegrator, Plant};
use bcbf::filter::SafetyFilter;
use bcbf::monitor;
use bcbf::settings::{InputBounds, Settings};
use bcbf::sim::{simulate, Reference, Run, SimError, Sinusoid};
use bcbf::spec::{Predicate, Task, Temporal};

const DURATION: f64 = 6.0;

fn paper_task(plant: &DoubleIntegrator) -> Task {
    let p = ["px", "py"];
    Task::builder(plant.state_names())
        .always(0.0, 6.0, Predicate::ball_outside(&p, &[5.0, 2.0], 1.5))
        .eventually(0.2, 3.0, Predicate::ball_inside(&p, &[2.0, 4.0], 1.0))
        .eventually(3.2, 6.0, Predicate::ball_inside(&p, &[6.0, 5.0], 1.0))
        .build()
        .unwrap()
}

fn run_paper<R: Reference + ?Sized>(
    limit: f64,
    x0: &[f64],
    reference: &R,
) -> (Task, Result<Run, SimError>) {
    run_paper_with(limit, x0, reference, Settings::defaults(2))
}

fn run_paper_with<R: Reference + ?Sized>(
    limit: f64,
    x0: &[f64],
    reference: &R,
    settings: Settings,
) -> (Task, Result<Run, SimError>) {
    let plant = DoubleIntegrator::planar();
    let task = paper_task(&plant);
    let bounds = InputBounds::symmetric(2, limit);
    let mut filter = SafetyFilter::new(&plant, task.clone(), settings, bounds).unwrap();
    let run = simulate(&plant, &mut filter, reference, x0, DURATION);
    (task, run)
}

/// The obstacle's `h = ‖p − (5, 2)‖² − 1.5²` at every fine sample of the run inside `[0, 6]`,
/// computed here from the samples, not taken from the controller or the monitor.
fn obstacle_min_h(run: &Run) -> f64 {
    run.sample_times
        .iter()
        .zip(run.samples.chunks(4))
        .filter(|(t, _)| (0.0..=6.0).contains(*t))
        .map(|(_, x)| (x[0] - 5.0).powi(2) + (x[1] - 2.0).powi(2) - 1.5 * 1.5)
        .fold(f64::INFINITY, f64::min)
}

/// With the default bounds ±5 the paper run satisfies the task: the monitor says so, both targets
/// are reached inside their windows, the obstacle's `h > 0` at every fine sample, every applied
/// input is within the bounds, and the samples are finer than the control period and cover [0, 6].
#[test]
fn paper_run_satisfies_the_task() {
    let (task, run) = run_paper(5.0, &[0.0; 4], &Sinusoid::paper());
    let run = run.expect("the paper run completes");
    let settings = Settings::defaults(2);
    assert_eq!(run.steps.len(), 600);
    assert_eq!(run.sample_times.len(), 600 * settings.substeps + 1);
    assert_eq!(run.samples.len(), run.sample_times.len() * 4);
    assert_eq!(run.sample_times[0], 0.0);
    assert!((run.final_time - DURATION).abs() < 1e-9);
    assert!(run.sample_times.windows(2).all(|w| w[1] >= w[0]));

    let verdict = monitor::evaluate(&task, &run.sample_times, &run.samples).unwrap();
    assert!(verdict.satisfied, "{verdict:#?}");
    assert!(verdict.robustness >= 0.0);
    for (pv, part) in verdict.parts.iter().zip(task.parts()) {
        assert!(pv.satisfied, "part {}: {pv:?}", pv.part + 1);
        if part.op == Temporal::Eventually {
            let t = pv.reach_time.expect("target reached");
            assert!(
                part.a <= t && t <= part.b,
                "part {} reached at {t}",
                pv.part + 1
            );
        }
    }
    let min_h = obstacle_min_h(&run);
    assert!(min_h > 0.0, "obstacle min h = {min_h}");
    assert_eq!(verdict.parts[0].min_h, Some(min_h));

    for s in &run.steps {
        assert!(
            s.u.iter().all(|u| u.is_finite() && u.abs() <= 5.0),
            "t = {}: u = {:?}",
            s.t,
            s.u
        );
        assert_eq!(s.u_ref.len(), 2);
    }
    // The recorded step states are the samples at the control instants.
    for (k, s) in run.steps.iter().enumerate() {
        let i = k * settings.substeps;
        assert_eq!(&run.samples[4 * i..4 * i + 4], &s.x[..]);
        assert!((run.sample_times[i] - s.t).abs() < 1e-12);
    }
}

/// With wider bounds ±10 the obstacle is still avoided at every fine sample.
#[test]
fn paper_run_with_wide_bounds_avoids_the_obstacle() {
    let (_, run) = run_paper(10.0, &[0.0; 4], &Sinusoid::paper());
    let run = run.expect("the run completes");
    let min_h = obstacle_min_h(&run);
    assert!(min_h > 0.0, "obstacle min h = {min_h}");
    assert!(run
        .steps
        .iter()
        .all(|s| s.u.iter().all(|u| u.abs() <= 10.0)));
}

/// A NaN initial state is `NonFinite` at step 0, before any control step.
#[test]
fn nan_initial_state_is_reported_at_step_zero() {
    let (_, run) = run_paper(5.0, &[0.0, f64::NAN, 0.0, 0.0], &Sinusoid::paper());
    match run {
        Err(SimError::NonFinite {
            what,
            step,
            t,
            values,
        }) => {
            assert_eq!(what, "state");
            assert_eq!(step, 0);
            assert_eq!(t, 0.0);
            assert!(values[1].is_nan());
        }
        other => panic!("expected NonFinite, got {:?}", other.map(|r| r.steps.len())),
    }
}

/// A reference that turns NaN at `t ≥ 0.5` stops the run at the first control step with `t ≥ 0.5`
/// (control instants are `k · dt`), naming the reference input.
#[test]
fn nan_reference_is_reported_at_its_step() {
    let paper = Sinusoid::paper();
    let reference = move |t: f64, x: &[f64], out: &mut [f64]| {
        paper.eval(t, x, out);
        if t >= 0.5 {
            out[0] = f64::NAN;
        }
    };
    let dt = Settings::defaults(2).dt;
    let expected = (0..).find(|&k| k as f64 * dt >= 0.5).unwrap();
    let (_, run) = run_paper(5.0, &[0.0; 4], &reference);
    match run {
        Err(SimError::NonFinite {
            what,
            step,
            t,
            values,
        }) => {
            assert_eq!(what, "reference input");
            assert_eq!(step, expected);
            assert_eq!(t, expected as f64 * dt);
            assert!(values[0].is_nan());
            let msg = SimError::NonFinite {
                what,
                step,
                t,
                values,
            }
            .to_string();
            assert!(
                msg.starts_with(&format!("non-finite reference input at step {expected} ")),
                "{msg}"
            );
        }
        other => panic!("expected NonFinite, got {:?}", other.map(|r| r.steps.len())),
    }
}

/// A wrong initial-state length or a non-positive duration is a `Setup` error, not a panic.
#[test]
fn bad_setup_is_an_error() {
    let (_, run) = run_paper(5.0, &[0.0; 3], &Sinusoid::paper());
    assert!(matches!(run, Err(SimError::Setup(m)) if m.contains("3 entries")));
    let plant = DoubleIntegrator::planar();
    let mut filter = SafetyFilter::new(
        &plant,
        paper_task(&plant),
        Settings::defaults(2),
        InputBounds::symmetric(2, 5.0),
    )
    .unwrap();
    for d in [0.0, -1.0, f64::NAN] {
        let run = simulate(&plant, &mut filter, &Sinusoid::paper(), &[0.0; 4], d);
        assert!(matches!(run, Err(SimError::Setup(_))), "duration {d}");
    }
}

/// The hand-off case: started at (0, 6) moving at (1, −1), the robot leaves target 1 at about
/// 7 m/s away from target 2, so target 2's backup has no plan from its first step. The recovery plan
/// (least violation at the deadline, Always constraints kept) is used, the obstacle is never
/// touched, and target 2 is still reached inside its window. (The filter alone: the remaining-task
/// supervisor would not let the robot leave target 1 that way, tests/supervisor.rs.)
#[test]
fn backup_that_starts_infeasible_recovers() {
    let settings = Settings {
        supervisor: bcbf::settings::SupervisorMode::None,
        ..Settings::defaults(2)
    };
    let (task, run) = run_paper_with(5.0, &[0.0, 6.0, 1.0, -1.0], &Sinusoid::paper(), settings);
    let run = run.expect("the run completes");
    assert!(run.fallbacks.backup_recovery > 0, "{:?}", run.fallbacks);
    assert!(obstacle_min_h(&run) > 0.0);
    let verdict = monitor::evaluate(&task, &run.sample_times, &run.samples).unwrap();
    let target2 = &verdict.parts[2];
    let reach = target2.reach_time.expect("target 2 reached");
    assert!((3.2..=6.0).contains(&reach), "reach time {reach}");
    assert!(verdict.satisfied, "{verdict:?}");
}
