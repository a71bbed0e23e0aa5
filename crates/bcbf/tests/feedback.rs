//! The feedback backup (docs/method.md): its closed-loop sensitivities `S_k = ∂x_k/∂x₀` and stage
//! sensitivities `D_k = ∂x_k/∂Δ` equal central finite differences of the closed-loop rollout
//! `x_{k+1} = F_Δ(x_k, π_goal(x_k))` on the single and double integrators, the unicycle, the
//! dynamic unicycle and the planar quadrotor at random states; `∂F_Δ/∂Δ` of every model equals a central
//! difference of its step; the statuses follow the MPC's fallbacks; `controller.feedback_parts` is
//! validated with messages naming the key.

use bcbf::backup::{
    target_centre, validate_feedback_parts, BackupPlan, BackupStatus, FeedbackBackup, Schedule,
};
use bcbf::barrier::AlwaysSet;
use bcbf::dynamics::{
    DoubleIntegrator, DynamicUnicycle, Model, PlanarQuadrotor, Plant, SingleIntegrator, Unicycle,
};
use bcbf::filter::{FilterError, SafetyFilter};
use bcbf::settings::{InputBounds, Settings};
use bcbf::spec::{Predicate, StateFormula, Task};
use nalgebra::DMatrix;
use proptest::prelude::*;

/// A plant with the input bounds its go-to-goal policy is used with.
struct Case {
    plant: Box<dyn Plant>,
    bounds: InputBounds,
}

fn case(kind: usize) -> Case {
    match kind {
        0 => Case {
            plant: Box::new(DoubleIntegrator::planar()),
            bounds: InputBounds::symmetric(2, 5.0),
        },
        1 => Case {
            plant: Box::new(Unicycle::model(Default::default()).unwrap()),
            bounds: InputBounds {
                lower: vec![-1.5, -3.0],
                upper: vec![1.5, 3.0],
            },
        },
        2 => Case {
            plant: Box::new(DynamicUnicycle::model(Default::default()).unwrap()),
            bounds: InputBounds {
                lower: vec![-3.0, -3.0],
                upper: vec![3.0, 3.0],
            },
        },
        4 => Case {
            plant: Box::new(SingleIntegrator::new()),
            bounds: InputBounds::symmetric(2, 2.0),
        },
        _ => Case {
            plant: Box::new(PlanarQuadrotor::model(Default::default()).unwrap()),
            bounds: InputBounds {
                lower: vec![0.0, 0.0],
                upper: vec![5.0, 5.0],
            },
        },
    }
}

/// `F[a,b]` of the ball of radius 0.5 around `goal` over the plant's position, alone (no Always
/// part), and its schedule with `T = horizon`.
fn reach_task(plant: &dyn Plant, goal: &[f64], a: f64, b: f64) -> Task {
    let names = plant.state_names();
    let pos: Vec<&str> = plant
        .position()
        .iter()
        .map(|&i| names[i].as_str())
        .collect();
    Task::builder(names)
        .eventually(a, b, Predicate::ball_inside(&pos, goal, 0.5))
        .build()
        .unwrap()
}

/// The plan of a fresh feedback backup of `task`'s first part at `x0` and time `t`.
fn plan_of(
    c: &Case,
    task: &Task,
    settings: &Settings,
    x0: &[f64],
    t: f64,
) -> (BackupPlan, BackupStatus) {
    let plant = c.plant.as_ref();
    let (n, m) = (plant.state_dim(), plant.input_dim());
    let part = &task.parts()[0];
    let schedule = Schedule::new(part.a, part.b, settings.lead, settings.horizon);
    let goal = target_centre(plant, &part.formula).unwrap();
    let mut backup = FeedbackBackup::new(0, part.formula.clone(), goal, schedule, settings, n, m);
    let always = AlwaysSet::new(task, settings.kappa, settings.gamma_always, n);
    let status = backup.solve(plant, x0, t, &always, &c.bounds);
    (
        backup.plan().expect("a plan without Always parts").clone(),
        status,
    )
}

/// The closed-loop rollout's states (row-major) from `x0` with stage length `dt`, from `step` and
/// the go-to-goal policy alone.
fn roll(c: &Case, goal: &[f64], x0: &[f64], stages: usize, dt: f64) -> Vec<f64> {
    let plant = c.plant.as_ref();
    let (n, m) = (plant.state_dim(), plant.input_dim());
    let mut states = x0.to_vec();
    let (mut u, mut jac, mut next) = (vec![0.0; m], DMatrix::zeros(m, n), vec![0.0; n]);
    for k in 0..stages {
        let xk = states[k * n..(k + 1) * n].to_vec();
        plant.goal().unwrap().goal_input(
            &xk,
            goal,
            &c.bounds.lower,
            &c.bounds.upper,
            &mut u,
            &mut jac,
        );
        plant.step(&xk, &u, dt, &mut next);
        states.extend_from_slice(&next);
    }
    states
}

/// Richardson-extrapolated central differences of `map` in a scalar, from steps `h, h/2` and from
/// `h/2, h/4`: `Some(the finer one)` when the two agree (the map is smooth there), `None` at a kink (a
/// saturation or another non-smooth point of the policy crossed within `h`), where no derivative
/// exists to compare with.
fn smooth_fd(map: impl Fn(f64) -> Vec<f64>, h: f64) -> Option<Vec<f64>> {
    let diff = |h: f64| -> Vec<f64> {
        let (p, q) = (map(h), map(-h));
        p.iter().zip(&q).map(|(a, b)| (a - b) / (2.0 * h)).collect()
    };
    let (d1, d2, d4) = (diff(h), diff(0.5 * h), diff(0.25 * h));
    let extrapolate = |c: &[f64], f: &[f64]| -> Vec<f64> {
        c.iter().zip(f).map(|(c, f)| (4.0 * f - c) / 3.0).collect()
    };
    let (coarse, fine) = (extrapolate(&d1, &d2), extrapolate(&d2, &d4));
    let agree = coarse
        .iter()
        .zip(&fine)
        .all(|(a, b)| (a - b).abs() <= 1e-6 * (1.0 + b.abs()));
    agree.then_some(fine)
}

/// Checks `S_k` and `D_k` of the plan against central differences of [`roll`]; returns how many
/// directions were compared (kinks are skipped).
fn check_plan(c: &Case, goal: &[f64], plan: &BackupPlan) -> Result<usize, TestCaseError> {
    let n = c.plant.state_dim();
    let stages = plan.stages();
    let dt = plan.stage_dt;
    let x0 = plan.state(0).to_vec();
    let nominal = roll(c, goal, &x0, stages, dt);
    for (a, b) in nominal.iter().zip(&plan.states) {
        prop_assert!((a - b).abs() <= 1e-12 * (1.0 + a.abs()), "states differ");
    }
    let tol = |v: f64| 1e-5 * (1.0 + v.abs());
    let mut compared = 0;
    for j in 0..n {
        let fd = smooth_fd(
            |e| {
                let mut x = x0.clone();
                x[j] += e;
                roll(c, goal, &x, stages, dt)
            },
            1e-5,
        );
        let Some(fd) = fd else { continue };
        compared += 1;
        for k in 0..=stages {
            for i in 0..n {
                let exact = plan.sensitivities[k][(i, j)];
                let d = fd[k * n + i];
                prop_assert!(
                    (exact - d).abs() <= tol(exact),
                    "{}: S_{k}[{i},{j}] = {exact}, finite difference {d}",
                    c.plant.name()
                );
            }
        }
    }
    let fd = smooth_fd(|e| roll(c, goal, &x0, stages, dt + e), 1e-5 * dt);
    if let Some(fd) = fd {
        compared += 1;
        for k in 0..=stages {
            for i in 0..n {
                let exact = plan.stage_sensitivity(k)[i];
                let d = fd[k * n + i];
                prop_assert!(
                    (exact - d).abs() <= tol(exact),
                    "{}: D_{k}[{i}] = {exact}, finite difference {d}",
                    c.plant.name()
                );
            }
        }
    }
    Ok(compared)
}

/// A random state of model `kind` near the workspace of the shipped scenarios.
fn state_strategy(kind: usize) -> BoxedStrategy<Vec<f64>> {
    match kind {
        0 => prop::collection::vec(-3.0..3.0f64, 4).boxed(),
        1 => (-3.0..3.0f64, -3.0..3.0f64, -3.0..3.0f64)
            .prop_map(|(a, b, c)| vec![a, b, c])
            .boxed(),
        4 => prop::collection::vec(-3.0..3.0f64, 2).boxed(),
        2 => (-3.0..3.0f64, -3.0..3.0f64, -3.0..3.0f64, -1.0..1.0f64)
            .prop_map(|(a, b, c, d)| vec![a, b, c, d])
            .boxed(),
        _ => (
            -2.0..2.0f64,
            -2.0..2.0f64,
            -0.3..0.3f64,
            -1.0..1.0f64,
            -1.0..1.0f64,
            -1.0..1.0f64,
        )
            .prop_map(|(a, b, c, d, e, f)| vec![a, b, c, d, e, f])
            .boxed(),
    }
}

fn model_and_state() -> impl Strategy<Value = (usize, Vec<f64>, f64, f64, f64)> {
    (0..5usize).prop_flat_map(|kind| {
        (
            Just(kind),
            state_strategy(kind),
            -2.0..2.0f64,
            -2.0..2.0f64,
            0.0..3.0f64,
        )
    })
}

proptest! {
    #![proptest_config(ProptestConfig { failure_persistence: None, ..ProptestConfig::with_cases(48) })]

    /// The plan's `S_k` and `D_k` equal central differences of the closed-loop rollout, at random
    /// states, goals and times (fixed and contracting horizons), on five models.
    #[test]
    fn feedback_sensitivities_match_finite_differences(
        (kind, x0, gx, gy, t) in model_and_state()
    ) {
        let c = case(kind);
        let goal = [gx, gy];
        let task = reach_task(c.plant.as_ref(), &goal, 0.5, 3.5);
        let settings = Settings { stages: 10, ..Settings::defaults(2) };
        let (plan, status) = plan_of(&c, &task, &settings, &x0, t);
        prop_assert!(matches!(status, BackupStatus::Solved { iterations: 0 } | BackupStatus::Recovery { iterations: 0 }), "{status:?}");
        // A Recovery plan runs to the deadline b = 3.5 and contracts.
        let recovery = matches!(status, BackupStatus::Recovery { .. });
        prop_assert_eq!(plan.contracting, t > 1.5 || recovery);
        let horizon = if recovery { 3.5 - t } else { (2.0_f64).min(3.5 - t) };
        prop_assert!((plan.stage_dt - horizon / 10.0).abs() < 1e-12);
        let compared = check_plan(&c, &goal, &plan)?;
        prop_assert!(compared > 0, "every direction crossed a kink");
    }

    /// `∂F_Δ/∂Δ` from `Plant::step_length_derivative` equals a central difference of `step` in `Δ`
    /// (RK4 models: the derivative of the scheme, not the vector field at the end state).
    #[test]
    fn step_length_derivative_matches_finite_differences(
        (kind, x0, u0, u1, dt) in model_and_state(),
    ) {
        let c = case(kind);
        let plant = c.plant.as_ref();
        let n = plant.state_dim();
        let dt = 0.01 + 0.1 * dt;
        let u = [
            c.bounds.lower[0] + (c.bounds.upper[0] - c.bounds.lower[0]) * (u0 + 2.0) / 4.0,
            c.bounds.lower[1] + (c.bounds.upper[1] - c.bounds.lower[1]) * (u1 + 2.0) / 4.0,
        ];
        let mut exact = vec![0.0; n];
        plant.step_length_derivative(&x0, &u, dt, &mut exact);
        let step = |h: f64| {
            let mut out = vec![0.0; n];
            plant.step(&x0, &u, dt + h, &mut out);
            out
        };
        let fd = smooth_fd(step, 1e-5 * dt).expect("the step is smooth in Δ");
        for i in 0..n {
            prop_assert!((exact[i] - fd[i]).abs() <= 1e-6 * (1.0 + exact[i].abs()),
                "{}: ∂F/∂Δ[{i}] = {}, finite difference {}", plant.name(), exact[i], fd[i]);
        }
    }
}

/// The planar double integrator's feedback plan towards a reachable goal is Solved (terminal
/// `h_ψ ≥ 0`, no optimization); from far away it is a Recovery plan; after a Solved plan a rollout
/// that stops reaching keeps the previous plan shifted; a rollout through an obstacle with no
/// previous plan is Infeasible (no plan).
#[test]
fn feedback_statuses_follow_the_mpc_fallbacks() {
    let c = case(0);
    let plant = c.plant.as_ref();
    let p = ["px", "py"];
    let settings = Settings::defaults(2);
    let target = Predicate::ball_inside(&p, &[2.0, 0.0], 0.5);
    let task = Task::builder(plant.state_names())
        .always(0.0, 10.0, Predicate::ball_outside(&p, &[4.0, 4.0], 1.5))
        .eventually(1.0, 10.0, target.clone())
        .build()
        .unwrap();
    let schedule = Schedule::new(1.0, 10.0, settings.lead, settings.horizon);
    let goal = target_centre(plant, &task.parts()[1].formula).unwrap();
    assert_eq!(goal, vec![2.0, 0.0]);
    let always = AlwaysSet::new(&task, settings.kappa, settings.gamma_always, 4);
    let mut fb = FeedbackBackup::new(
        1,
        task.parts()[1].formula.clone(),
        goal,
        schedule,
        &settings,
        4,
        2,
    );
    let near = [0.5, 0.0, 0.0, 0.0];
    let status = fb.solve(plant, &near, 1.0, &always, &c.bounds);
    assert_eq!(status, BackupStatus::Solved { iterations: 0 });
    let plan = fb.plan().unwrap();
    let h = fb.target().smooth_value(
        plan.terminal(),
        settings.kappa,
        &mut [0.0; 4],
        &mut [0.0; 4],
    );
    assert!(h >= 0.0);
    // Far away and fast the wrong way: the rollout misses; the previous plan is shifted.
    let away = [-10.0, 0.0, -3.0, 0.0];
    assert_eq!(
        fb.solve(plant, &away, 1.01, &always, &c.bounds),
        BackupStatus::ShiftedPrevious
    );
    assert_eq!(fb.plan().unwrap().start_time, 1.01);
    fb.reset();
    let status = fb.solve(plant, &away, 1.02, &always, &c.bounds);
    assert_eq!(status, BackupStatus::Recovery { iterations: 0 });
    assert!(status.has_plan() && fb.plan().is_some());
    // The straight way from (6, 6) to the goal (2, 0) crosses the obstacle at (4, 4): every
    // rollout, over H(t) or over b − t, enters it.
    fb.reset();
    let through = [6.0, 6.0, -3.0, -3.0];
    assert_eq!(
        fb.solve(plant, &through, 1.0, &always, &c.bounds),
        BackupStatus::Infeasible
    );
    assert!(fb.plan().is_none());
    // At the deadline the horizon has contracted to zero.
    assert_eq!(
        fb.solve(plant, &near, 10.0, &always, &c.bounds),
        BackupStatus::Expired
    );
}

fn settings_error(result: Result<(), bcbf::settings::SettingsError>) -> String {
    let e = result.unwrap_err();
    assert_eq!(e.field, "controller.feedback_parts");
    e.message
}

/// Bad `controller.feedback_parts`: each message names the key and the part.
#[test]
fn bad_feedback_parts_are_rejected_by_name() {
    let di = DoubleIntegrator::planar();
    let bounds = InputBounds::symmetric(2, 5.0);
    let p = ["px", "py"];
    let names = di.state_names();
    let task = Task::builder(names)
        .always(0.0, 6.0, Predicate::ball_outside(&p, &[5.0, 2.0], 1.5))
        .eventually(0.2, 3.0, Predicate::ball_inside(&p, &[2.0, 4.0], 1.0))
        .eventually(3.2, 6.0, Predicate::half_plane(&p, &[1.0, 0.0], 1.0))
        .eventually(
            3.2,
            6.0,
            StateFormula::from(Predicate::ball_inside(&p, &[2.0, 4.0], 1.0))
                .and(Predicate::ball_inside(&p, &[2.5, 4.0], 1.0)),
        )
        .eventually(3.2, 6.0, Predicate::ball_inside(&["px"], &[2.0], 1.0))
        .eventually(
            3.2,
            6.0,
            Predicate::box_inside(&p, &[1.0, 3.0], &[2.0, 5.0]),
        )
        .build()
        .unwrap();
    let with = |parts: Vec<usize>| Settings {
        feedback_parts: parts,
        ..Settings::defaults(2)
    };
    let check = |parts: Vec<usize>| validate_feedback_parts(&di, &task, &with(parts));
    assert!(check(vec![]).is_ok());
    assert!(check(vec![2, 6]).is_ok());
    assert!(settings_error(check(vec![1])).contains("part 1 is an Always part"));
    assert!(
        settings_error(check(vec![0])).contains("part 0 does not exist: the task has parts 1 to 6")
    );
    assert!(settings_error(check(vec![7])).contains("part 7 does not exist"));
    assert!(settings_error(check(vec![2, 2])).contains("part 2 is listed twice"));
    assert!(settings_error(check(vec![3])).contains("part 3: its target is a half-plane"));
    assert!(settings_error(check(vec![4]))
        .contains("part 4: its target is a conjunction of 2 predicates"));
    assert!(settings_error(check(vec![5])).contains(
        "part 5: its target is over [px], the feedback backup drives the position [px, py]"
    ));
    // A box's centre.
    assert_eq!(
        target_centre(&di, &task.parts()[5].formula).unwrap(),
        vec![1.5, 4.0]
    );
    // The filter refuses the same settings with the same message.
    let Err(FilterError::Settings(e)) =
        SafetyFilter::new(&di, task.clone(), with(vec![1]), bounds.clone())
    else {
        panic!("the filter accepted feedback_parts = [1]");
    };
    assert_eq!(e.field, "controller.feedback_parts");

    // A model without a go-to-goal policy: the single integrator's dynamics and names alone.
    let si = SingleIntegrator::new();
    let plant = Model::new("no_goal", si.space().clone(), si).unwrap();
    let task = Task::builder(plant.state_names())
        .eventually(0.2, 3.0, Predicate::ball_inside(&p, &[2.0, 4.0], 1.0))
        .build()
        .unwrap();
    let message = settings_error(validate_feedback_parts(&plant, &task, &with(vec![1])));
    assert!(
        message.contains("the model `no_goal` has no go-to-goal policy"),
        "{message}"
    );
}
