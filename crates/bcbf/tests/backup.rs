//! Properties of the backups (docs/method.md, §5): the contractive schedule `H(t) = min(T, b − t)`, the
//! MPC backup's plans (reach the target, respect the bounds and the obstacle, are a true rollout of
//! their inputs) and its infeasible/expired outcomes, the shifted-plan fallback and the braking
//! backup.

use bcbf::backup::{BackupPlan, BackupStatus, BrakeBackup, MpcBackup, Schedule};
use bcbf::barrier::AlwaysSet;
use bcbf::dynamics::{DoubleIntegrator, Dynamics, Plant};
use bcbf::sensitivity::{
    rollout_open_loop, rollout_open_loop_grid, stage_length_sensitivity, RolloutWork,
};
use bcbf::settings::{InputBounds, Settings};
use bcbf::spec::{Predicate, Task};
use nalgebra::DMatrix;
use proptest::prelude::*;

const OBSTACLE_C: [f64; 2] = [5.0, 2.0];
const OBSTACLE_R: f64 = 1.5;
const TARGET_C: [f64; 2] = [2.0, 4.0];
const TARGET_R: f64 = 1.0;

/// The paper-like situation: obstacle as an Always part on [0, 6], target as `F[0.2, 3]`.
struct Setup {
    plant: DoubleIntegrator,
    task: Task,
    always: AlwaysSet,
    settings: Settings,
}

fn setup() -> Setup {
    let plant = DoubleIntegrator::planar();
    let p = ["px", "py"];
    let task = Task::builder(plant.state_names())
        .always(
            0.0,
            6.0,
            Predicate::ball_outside(&p, &OBSTACLE_C, OBSTACLE_R),
        )
        .eventually(0.2, 3.0, Predicate::ball_inside(&p, &TARGET_C, TARGET_R))
        .build()
        .unwrap();
    let settings = Settings::defaults(2);
    let always = AlwaysSet::new(&task, settings.kappa, settings.gamma_always, 4);
    Setup {
        plant,
        task,
        always,
        settings,
    }
}

fn mpc(s: &Setup) -> MpcBackup {
    let part = &s.task.parts()[1];
    let schedule = Schedule::new(part.a, part.b, s.settings.lead, s.settings.horizon);
    MpcBackup::new(1, part.formula.clone(), schedule, &s.settings, 4, 2)
}

fn obstacle_h(x: &[f64]) -> f64 {
    (x[0] - OBSTACLE_C[0]).powi(2) + (x[1] - OBSTACLE_C[1]).powi(2) - OBSTACLE_R * OBSTACLE_R
}

fn target_h(x: &[f64]) -> f64 {
    TARGET_R * TARGET_R - (x[0] - TARGET_C[0]).powi(2) - (x[1] - TARGET_C[1]).powi(2)
}

/// The horizon a plan of this status has: `H(t) = min(T, b − t)`, or `b − t` for a recovery plan,
/// which aims at the deadline itself. A recovery plan need not reach the target.
fn plan_horizon(backup: &MpcBackup, status: BackupStatus, t: f64) -> (f64, bool) {
    match status {
        BackupStatus::Recovery { .. } => (backup.schedule.b - t, false),
        _ => (backup.schedule.backup_horizon(t), true),
    }
}

/// Checks a plan made at `(t, x)` with bounds `bounds`: start time, stage length, bounds, a true
/// rollout of its own inputs (states and `S_k`), terminal target and obstacle along the nodes.
fn check_plan(
    s: &Setup,
    plan: &BackupPlan,
    t: f64,
    x: &[f64],
    bounds: &InputBounds,
    (horizon, reaches): (f64, bool),
) -> Result<(), TestCaseError> {
    let k = s.settings.stages;
    prop_assert_eq!(plan.stages(), k);
    prop_assert_eq!(plan.start_time, t);
    // K stages of H/K, or (the task-level construction while the horizon contracts to the
    // deadline) the time-aligned grid: whole stages of T/K after a first one in (0, T/K].
    if plan.grid.aligned {
        let nominal = s.settings.horizon / k as f64;
        prop_assert!((plan.stage_dt - nominal).abs() <= 1e-12);
        prop_assert!(plan.grid.first > 0.0 && plan.grid.first <= nominal + 1e-6);
    } else {
        prop_assert!((plan.stage_dt - horizon / k as f64).abs() <= 1e-12);
    }
    prop_assert!((plan.node_time(k) - (t + horizon)).abs() <= 1e-9);
    for stage in plan.inputs.chunks(2) {
        for j in 0..2 {
            prop_assert!(
                stage[j] >= bounds.lower[j] && stage[j] <= bounds.upper[j],
                "input {:?} outside the bounds",
                stage
            );
        }
    }
    // A fresh rollout of the plan's inputs reproduces its states and sensitivities.
    let mut states = vec![0.0; (k + 1) * 4];
    let mut sens = vec![DMatrix::zeros(4, 4); k + 1];
    let mut work = RolloutWork::new(4, 2);
    rollout_open_loop_grid(
        &s.plant,
        x,
        &plan.inputs,
        &plan.grid,
        &mut states,
        &mut sens,
        &mut work,
    );
    for (i, (a, b)) in states.iter().zip(&plan.states).enumerate() {
        prop_assert!(
            (a - b).abs() <= 1e-9 * (1.0 + a.abs()),
            "state entry {i}: rollout {a} vs plan {b}"
        );
    }
    for (kk, (a, b)) in sens.iter().zip(&plan.sensitivities).enumerate() {
        prop_assert!(
            (a - b).amax() <= 1e-12,
            "S_{kk} differs from a fresh rollout"
        );
    }
    prop_assert_eq!(plan.state(0), x);
    // The terminal state satisfies the target (17e), unless it is a recovery plan.
    let h_term = target_h(plan.terminal());
    prop_assert!(!reaches || h_term >= -1e-6, "terminal h_ψ = {h_term}");
    // The obstacle (an Always part active over the whole horizon) holds at every node: the discrete
    // CBF condition h_{k+1} ≥ (1 − γΔ) h_k with h_0 ≥ 0 keeps every h_k ≥ 0.
    for kk in 0..=k {
        let h = obstacle_h(plan.state(kk));
        prop_assert!(h >= -1e-6, "node {kk}: obstacle h = {h}");
    }
    Ok(())
}

fn schedule_case() -> impl Strategy<Value = (f64, f64, f64, f64)> {
    // (a, b − a, lead, T)
    (0.0..5.0f64, 0.0..5.0f64, 0.0..1.0f64, 0.05..4.0f64)
}

proptest! {
    #![proptest_config(ProptestConfig { failure_persistence: None, ..ProptestConfig::with_cases(64) })]

    /// `H(t)` is `T` before `b − T`, `b − t` after, exactly 0 at `b`, never negative; `ε` switches
    /// exactly at `b − T`; `t₀ = max(a − lead, 0)`.
    #[test]
    fn backup_horizon_contracts_to_zero((a, len, lead, horizon) in schedule_case(), s in 0.0..1.0f64) {
        let b = a + len;
        let sch = Schedule::new(a, b, lead, horizon);
        prop_assert_eq!(sch.t0, (a - lead).max(0.0));
        prop_assert_eq!(sch.contraction_start(), b - horizon);
        prop_assert_eq!(sch.backup_horizon(b), 0.0);
        // A time before b − T.
        let early = b - horizon - 0.01 - 3.0 * s;
        prop_assert_eq!(sch.backup_horizon(early), horizon);
        prop_assert!(!sch.epsilon_contracting(early));
        // A time in (b − T, b).
        let mid = b - horizon * (0.001 + 0.998 * s);
        prop_assert_eq!(sch.backup_horizon(mid), horizon.min(b - mid));
        prop_assert!(sch.backup_horizon(mid) <= horizon && sch.backup_horizon(mid) > 0.0);
        prop_assert!(sch.epsilon_contracting(mid));
        // After the deadline the horizon stays 0.
        prop_assert_eq!(sch.backup_horizon(b + 0.01 + s), 0.0);
        // Everywhere: min(T, b − t) clipped at 0, and the terminal time t + H(t) never passes b.
        for i in 0..=40 {
            let t = b - horizon - 1.0 + i as f64 * (horizon + 2.0) / 40.0;
            let hh = sch.backup_horizon(t);
            prop_assert!(hh >= 0.0);
            prop_assert_eq!(hh, horizon.min(b - t).max(0.0));
            if t <= b {
                prop_assert!(t + hh <= b + 1e-12);
            }
            prop_assert_eq!(sch.epsilon_contracting(t), t > b - horizon);
        }
        // Running on [t₀, b].
        prop_assert!(sch.is_running(sch.t0) && sch.is_running(b));
        prop_assert!(!sch.is_running(b + 1e-6));
        if sch.t0 > 1e-6 {
            prop_assert!(!sch.is_running(sch.t0 - 1e-6));
        }
    }

    /// `is_consistent` is exactly `a − t₀ ≤ T ≤ b − t₀` (away from the 1e-12 tolerance).
    #[test]
    fn consistency_matches_design_condition((a, len, lead, horizon) in schedule_case()) {
        let b = a + len;
        let sch = Schedule::new(a, b, lead, horizon);
        let lo = a - sch.t0;
        let hi = b - sch.t0;
        prop_assume!((horizon - lo).abs() > 1e-9 && (horizon - hi).abs() > 1e-9);
        prop_assert_eq!(sch.is_consistent(), lo <= horizon && horizon <= hi);
    }

    /// From random collision-free starts with modest speed, every MPC plan (when one exists)
    /// reaches the target, stays in the bounds and outside the obstacle, and is a true rollout of
    /// its inputs; the solve never panics.
    #[test]
    fn mpc_plans_are_feasible_rollouts(
        px in -1.0..3.0f64, py in -1.0..5.0f64,
        vx in -1.0..1.0f64, vy in -1.0..1.0f64,
        t in 0.0..1.0f64,
    ) {
        let s = setup();
        let x = [px, py, vx, vy];
        prop_assume!(obstacle_h(&x) > 0.1);
        let bounds = InputBounds::symmetric(2, 5.0);
        let mut backup = mpc(&s);
        let status = backup.solve(&s.plant, &x, t, &s.always, &bounds);
        prop_assert!(!matches!(status, BackupStatus::Expired | BackupStatus::ShiftedPrevious), "{status:?}");
        prop_assert_eq!(status.has_plan(), backup.plan().is_some());
        if let Some(plan) = backup.plan() {
            check_plan(&s, plan, t, &x, &bounds, plan_horizon(&backup, status, t))?;
        }
        // A warm-started second solve a little later is again a feasible rollout.
        if status.has_plan() {
            let t2 = t + 0.01;
            let mut x2 = [0.0; 4];
            s.plant.step(&x, backup.plan().unwrap().input(0), 0.01, &mut x2);
            let status2 = backup.solve(&s.plant, &x2, t2, &s.always, &bounds);
            prop_assert!(status2.has_plan(), "{status2:?}");
            check_plan(&s, backup.plan().unwrap(), t2, &x2, &bounds, plan_horizon(&backup, status2, t2))?;
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { failure_persistence: None, ..ProptestConfig::with_cases(32) })]

    /// From starts behind the obstacle (its linearization matters), every plan found still keeps
    /// every node outside the obstacle and reaches the target: the convex–concave iterates are
    /// feasible for the true non-convex constraint.
    #[test]
    fn mpc_plans_around_the_obstacle_stay_outside(
        px in 6.5..8.5f64, py in 0.0..3.5f64,
        vx in -1.0..1.0f64, vy in -1.0..1.0f64,
        t in 0.0..1.0f64,
    ) {
        let s = setup();
        let x = [px, py, vx, vy];
        prop_assume!(obstacle_h(&x) > 0.1);
        let bounds = InputBounds::symmetric(2, 5.0);
        let mut backup = mpc(&s);
        let status = backup.solve(&s.plant, &x, t, &s.always, &bounds);
        prop_assert_eq!(status.has_plan(), backup.plan().is_some());
        if let Some(plan) = backup.plan() {
            check_plan(&s, plan, t, &x, &bounds, plan_horizon(&backup, status, t))?;
        }
    }
}

/// From the paper's start (rest at the origin, t = 0) the backup finds a plan.
#[test]
fn mpc_solves_the_paper_start() {
    let s = setup();
    let bounds = InputBounds::symmetric(2, 5.0);
    let mut backup = mpc(&s);
    let status = backup.solve(&s.plant, &[0.0; 4], 0.0, &s.always, &bounds);
    assert!(
        matches!(
            status,
            BackupStatus::Solved { .. } | BackupStatus::NotConverged { .. }
        ),
        "{status:?}"
    );
    let plan = backup.plan().unwrap();
    assert!(target_h(plan.terminal()) >= -1e-6);
    assert_eq!(
        status.name(),
        if matches!(status, BackupStatus::Solved { .. }) {
            "solved"
        } else {
            "not_converged"
        }
    );
}

/// The SCP's certificate (linearized rows strictly inactive): a warm solve whose plan stays clear of
/// the obstacle stops after one convex solve, and that plan is a fixed point of the iterations:
/// solving again at the same state and time, linearized at it, returns the same plan. A plan that
/// must bend around the obstacle (its linearized rows active) is not certified by its first solve,
/// and its converged plan is a fixed point too.
#[test]
fn certified_plans_are_fixed_points() {
    let s = setup();
    let bounds = InputBounds::symmetric(2, 5.0);
    for (x, t, clear) in [
        ([0.0, 0.0, 0.0, 0.0], 0.0, true),
        ([1.0, 2.0, 0.5, 1.0], 0.5, true),
        ([6.8, 1.0, 0.0, 0.0], 0.5, false),
        ([5.0, 0.2, 0.0, 0.0], 0.5, false),
    ] {
        let mut backup = mpc(&s);
        let first = backup.solve(&s.plant, &x, t, &s.always, &bounds);
        assert!(
            matches!(first, BackupStatus::Solved { .. }),
            "x = {x:?}: {first:?}"
        );
        if !clear {
            assert!(first.iterations().unwrap() >= 2, "{first:?}");
        }
        let before = backup.plan().unwrap().clone();
        let again = backup.solve(&s.plant, &x, t, &s.always, &bounds);
        if clear {
            assert_eq!(again, BackupStatus::Solved { iterations: 1 }, "x = {x:?}");
        } else {
            assert!(
                matches!(again, BackupStatus::Solved { .. }),
                "x = {x:?}: {again:?}"
            );
        }
        let after = backup.plan().unwrap();
        let moved = before
            .states
            .iter()
            .zip(&after.states)
            .fold(0.0_f64, |m, (a, b)| m.max((a - b).abs()));
        // A certified plan moves by solver noise only (the programs are flat in the inputs;
        // measured up to 1.4e-5); a converged one by up to the SCP's own tolerance, which stops the
        // iterations once no input moves more than `scp_tolerance` (measured up to 6.1e-4).
        let bound = if clear {
            1e-4
        } else {
            s.settings.scp_tolerance
        };
        assert!(moved <= bound, "x = {x:?}: the plan moved by {moved}");
        let h_min = (0..=s.settings.stages)
            .map(|k| obstacle_h(after.state(k)))
            .fold(f64::INFINITY, f64::min);
        assert!(h_min >= -1e-6, "x = {x:?}: obstacle h = {h_min}");
        if !clear {
            assert!(
                h_min <= 0.5,
                "x = {x:?}: the plan does not bend around the obstacle"
            );
        }
    }
}

/// A target out of reach within the horizon (tight bounds) gives a recovery plan, and a
/// later solve with a previous plan falls back to `ShiftedPrevious`, whose plan is the previous
/// inputs re-rolled from the new state; without a previous plan a recovery plan is used, and only
/// when even the Always constraints cannot be kept is the status `Infeasible`.
#[test]
fn unreachable_target_is_infeasible_never_panics() {
    let s = setup();
    // |u| ≤ 0.1 for at most 2 s moves at most ½·0.1·2² = 0.2 from rest; the target is ≥ 3.47 away.
    let tight = InputBounds::symmetric(2, 0.1);
    let mut backup = mpc(&s);
    // No plan reaches the target and there is no previous plan: a recovery plan, which keeps the
    // obstacle and comes as close to the target as it can by the deadline b = 3 itself.
    let status = backup.solve(&s.plant, &[0.0; 4], 0.0, &s.always, &tight);
    assert!(
        matches!(status, BackupStatus::Recovery { .. }),
        "{status:?}"
    );
    assert_eq!(status.name(), "recovery");
    let plan = backup.plan().expect("a recovery plan");
    assert!(
        (plan.node_time(plan.stages()) - 3.0).abs() < 1e-12,
        "ends at the deadline"
    );
    assert!(plan.contracting);
    assert!(
        target_h(plan.terminal()) < 0.0,
        "the target is out of reach"
    );
    for k in 0..=plan.stages() {
        assert!(
            obstacle_h(plan.state(k)) >= -1e-6,
            "node {k} keeps the obstacle"
        );
    }
    for u in &plan.inputs {
        assert!(u.abs() <= 0.1 + 1e-12);
    }
    // Inside the obstacle at rest with |u| ≤ 0.1, not even the Always constraint can be kept
    // (the discrete CBF condition asks h to grow by (1 − ρ)|h| each stage): no plan at all.
    backup.reset();
    let inside = [5.0, 2.0, 0.0, 0.0];
    let status = backup.solve(&s.plant, &inside, 0.0, &s.always, &tight);
    assert_eq!(status, BackupStatus::Infeasible);
    assert!(!status.has_plan());
    assert!(backup.plan().is_none());
    assert_eq!(status.name(), "infeasible");
    backup.reset();

    // A feasible solve, then an unreachable state: the shifted previous plan is kept.
    let bounds = InputBounds::symmetric(2, 5.0);
    assert!(backup
        .solve(&s.plant, &[0.0; 4], 0.0, &s.always, &bounds)
        .has_plan());
    let prev = backup.plan().unwrap().clone();
    let far = [-40.0, -40.0, -5.0, -5.0];
    let status = backup.solve(&s.plant, &far, 0.01, &s.always, &bounds);
    assert_eq!(status, BackupStatus::ShiftedPrevious);
    let plan = backup.plan().unwrap();
    assert_eq!(plan.start_time, 0.01);
    assert_eq!(plan.state(0), &far);
    // Its inputs are the previous plan's inputs at the same absolute times.
    for k in 0..plan.stages() {
        let tau = plan.node_time(k) - prev.start_time;
        assert_eq!(plan.input(k), prev.input_at(tau), "stage {k}");
    }
    let mut states = vec![0.0; plan.states.len()];
    let mut sens = vec![DMatrix::zeros(4, 4); plan.stages() + 1];
    rollout_open_loop(
        &s.plant,
        &far,
        &plan.inputs,
        plan.stage_dt,
        &mut states,
        &mut sens,
        &mut RolloutWork::new(4, 2),
    );
    assert_eq!(states, plan.states);
    // With the sensitivities of that rollout (the shifted plan gets them only when it is kept).
    assert_eq!(sens, plan.sensitivities);
    let mut stage_sens = vec![0.0; plan.states.len()];
    stage_length_sensitivity(
        &s.plant,
        &states,
        &plan.inputs,
        plan.stage_dt,
        &mut stage_sens,
        &mut RolloutWork::new(4, 2),
    );
    assert_eq!(stage_sens, plan.stage_sensitivities);
}

/// At the deadline `t = b` the backup has expired and drops its plan.
#[test]
fn backup_expires_at_the_deadline() {
    let s = setup();
    let bounds = InputBounds::symmetric(2, 5.0);
    let mut backup = mpc(&s);
    assert!(backup
        .solve(&s.plant, &[0.0; 4], 0.0, &s.always, &bounds)
        .has_plan());
    let status = backup.solve(&s.plant, &[2.0, 4.0, 0.0, 0.0], 3.0, &s.always, &bounds);
    assert_eq!(status, BackupStatus::Expired);
    assert!(!status.has_plan() && backup.plan().is_none());
}

/// `shift_from` by zero time with the same stage length reproduces the plan; `input_at` is the
/// piecewise-constant input, clamped to the plan.
#[test]
fn shifting_a_plan_by_zero_reproduces_it() {
    let plant = DoubleIntegrator::planar();
    let mut plan = BackupPlan::new(4, 2, 5);
    plan.inputs = vec![1.0, -1.0, 2.0, 0.5, -3.0, 0.0, 0.25, 4.0, -1.5, -2.0];
    plan.start_time = 1.0;
    let x0 = [0.5, -0.5, 1.0, 0.0];
    let mut work = RolloutWork::new(4, 2);
    plan.rollout(&plant, &x0, 0.1, &mut work);
    let mut copy = BackupPlan::new(4, 2, 5);
    copy.shift_from(&plan, &plant, &x0, 1.0, 0.1, &mut work);
    assert_eq!(copy.inputs, plan.inputs);
    assert_eq!(copy.states, plan.states);
    assert_eq!(plan.input_at(0.0), &[1.0, -1.0]);
    assert_eq!(plan.input_at(0.15), &[2.0, 0.5]);
    assert_eq!(plan.input_at(10.0), &[-1.5, -2.0]);
    assert_eq!(plan.input_at(-1.0), &[1.0, -1.0]);
    assert_eq!(plan.terminal_input(), &[-1.5, -2.0]);
    assert_eq!(plan.terminal(), plan.state(5));
}

/// The braking backup stays in the bounds, never speeds up, and ends slower than it started; its
/// sensitivities are those of the closed loop (not `A^k`).
#[test]
fn braking_backup_slows_down_within_bounds() {
    let plant = DoubleIntegrator::planar();
    let bounds = InputBounds::symmetric(2, 5.0);
    let mut brake = BrakeBackup::new(2.0, 20, 4, 2);
    let x = [1.0, 1.0, 3.0, -2.0];
    let plan = brake.compute(&plant, &x, 0.7, &bounds).clone();
    assert_eq!(plan.start_time, 0.7);
    assert!((plan.stage_dt - 0.1).abs() < 1e-15);
    assert!(plan.inputs.iter().all(|u| u.abs() <= 5.0));
    let speed = |k: usize| plan.state(k)[2].hypot(plan.state(k)[3]);
    for k in 0..plan.stages() {
        assert!(speed(k + 1) <= speed(k) + 1e-12, "stage {k}");
    }
    assert!(speed(plan.stages()) < 0.01 * speed(0));
    // Open-loop A^K would keep ∂v_K/∂v_0 = I; the braking feedback shrinks it.
    let s = &plan.sensitivities[plan.stages()];
    assert!(s[(2, 2)].abs() < 0.1 && s[(3, 3)].abs() < 0.1);
    assert_eq!(brake.plan().states, plan.states);
}
