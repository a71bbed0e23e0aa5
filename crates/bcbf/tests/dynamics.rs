//! Properties of every plant model (docs/models.md): the declared names and vectors fit the
//! dimensions; `f`, `g` and the vector field agree; every exact Jacobian (continuous, one-step,
//! braking and go-to-goal policies) equals a central finite difference of the map it differentiates;
//! RK4 converges at order 4 and the exact discretizations are exact; the braking policy brings every
//! model to rest and the go-to-goal policy brings it into a small ball around the goal, in closed
//! loop; and the per-step path allocates nothing.

use bcbf::dynamics::{
    rk4_field_jacobians, rk4_field_jacobians_vec, rk4_field_step, rk4_step, DoubleIntegrator,
    DynamicUnicycle, DynamicUnicycleParams, Dynamics, PlanarQuadrotor, PlanarQuadrotorParams,
    Plant, Rk4, SingleIntegrator, Unicycle, UnicycleParams, VectorField,
};
use nalgebra::DMatrix;
use proptest::prelude::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// Central-difference step.
const FD_STEP: f64 = 1e-5;
/// Tolerance on derivatives, relative to the Jacobian's size (FD truncation and rounding).
const FD_TOL: f64 = 1e-6;

/// A model with the input box and goal its closed-loop tests use.
struct Case {
    plant: Box<dyn Plant>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    /// Where random states and inputs are drawn: `x_i ∈ ±state_scale`, `u ∈ [lower, upper]`.
    state_scale: f64,
    /// Starts for the closed-loop tests.
    starts: Vec<Vec<f64>>,
}

fn cases() -> Vec<Case> {
    let hover = PlanarQuadrotor::default().hover_thrust();
    vec![
        Case {
            plant: Box::new(SingleIntegrator::new()),
            lower: vec![-2.0; 2],
            upper: vec![2.0; 2],
            state_scale: 5.0,
            starts: vec![vec![-3.0, 2.0], vec![4.0, 4.0]],
        },
        Case {
            plant: Box::new(DoubleIntegrator::planar()),
            lower: vec![-3.0; 2],
            upper: vec![3.0; 2],
            state_scale: 5.0,
            starts: vec![vec![-3.0, 2.0, 1.0, -2.0], vec![4.0, 4.0, 0.0, 0.0]],
        },
        Case {
            plant: Box::new(DoubleIntegrator::new(3)),
            lower: vec![-3.0; 3],
            upper: vec![3.0; 3],
            state_scale: 5.0,
            starts: vec![vec![-3.0, 2.0, 1.0, 1.0, -2.0, 0.5]],
        },
        Case {
            plant: Box::new(Unicycle::model(Default::default()).unwrap()),
            lower: vec![-1.5, -2.0],
            upper: vec![1.5, 2.0],
            state_scale: 4.0,
            // The goal straight ahead, behind-left (135°), nearly straight behind (170°).
            starts: vec![
                vec![-3.0, 0.0, 0.0],
                vec![2.0, -2.0, 0.0],
                vec![3.0, 1.0, 0.5],
            ],
        },
        Case {
            plant: Box::new(DynamicUnicycle::model(Default::default()).unwrap()),
            lower: vec![-2.0, -2.0],
            upper: vec![2.0, 2.0],
            state_scale: 4.0,
            starts: vec![
                vec![-3.0, 0.0, 0.0, 0.0],
                vec![2.0, -2.0, 0.0, 1.0],
                vec![3.0, 1.0, 0.5, 1.0],
            ],
        },
        Case {
            plant: Box::new(PlanarQuadrotor::model(Default::default()).unwrap()),
            lower: vec![0.0; 2],
            upper: vec![2.0 * hover; 2],
            state_scale: 1.0,
            starts: vec![
                vec![-2.0, 1.0, 0.0, 0.0, 0.0, 0.0],
                vec![1.5, -1.0, 0.3, 1.0, -1.0, 1.0],
            ],
        },
    ]
}

/// The goal of the closed-loop go-to-goal tests (the origin of the position).
fn goal(plant: &dyn Plant) -> Vec<f64> {
    vec![0.0; plant.position().len()]
}

/// Central finite-difference Jacobian of `map` at `z` (`rows × z.len()`).
fn fd_jacobian(z: &[f64], rows: usize, map: impl Fn(&[f64]) -> Vec<f64>) -> DMatrix<f64> {
    let mut jac = DMatrix::zeros(rows, z.len());
    for j in 0..z.len() {
        let (mut zp, mut zm) = (z.to_vec(), z.to_vec());
        zp[j] += FD_STEP;
        zm[j] -= FD_STEP;
        let (fp, fm) = (map(&zp), map(&zm));
        for i in 0..rows {
            jac[(i, j)] = (fp[i] - fm[i]) / (2.0 * FD_STEP);
        }
    }
    jac
}

fn assert_close(exact: &DMatrix<f64>, fd: &DMatrix<f64>, what: &str) -> Result<(), TestCaseError> {
    prop_assert_eq!(exact.shape(), fd.shape());
    let err = (exact - fd).amax();
    prop_assert!(
        err <= FD_TOL * (1.0 + exact.amax()),
        "{what}: max error {err}\nexact {exact}\nfd {fd}"
    );
    Ok(())
}

fn field_of(p: &dyn Plant, x: &[f64], u: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; p.state_dim()];
    p.vector_field(x, u, &mut out);
    out
}

fn step_of(p: &dyn Plant, x: &[f64], u: &[f64], dt: f64) -> Vec<f64> {
    let mut out = vec![0.0; p.state_dim()];
    p.step(x, u, dt, &mut out);
    out
}

/// Which policy a test exercises.
#[derive(Clone, Copy, Debug)]
enum Policy {
    Brake,
    Goal,
}

fn policy_of(case: &Case, policy: Policy, x: &[f64], goal: &[f64]) -> (Vec<f64>, DMatrix<f64>) {
    policy_in(case, policy, x, goal, &case.lower, &case.upper)
}

fn policy_in(
    case: &Case,
    policy: Policy,
    x: &[f64],
    goal: &[f64],
    lower: &[f64],
    upper: &[f64],
) -> (Vec<f64>, DMatrix<f64>) {
    let p = &*case.plant;
    let mut u = vec![0.0; p.input_dim()];
    let mut jac = DMatrix::from_element(p.input_dim(), p.state_dim(), 9.0);
    match policy {
        Policy::Brake => p
            .braking()
            .unwrap()
            .braking_input(x, lower, upper, &mut u, &mut jac),
        Policy::Goal => p
            .goal()
            .unwrap()
            .goal_input(x, goal, lower, upper, &mut u, &mut jac),
    }
    (u, jac)
}

/// Whether the go-to-goal law of a unicycle is near one of its documented non-smooth points: the
/// goal itself or the half-line straight behind the robot.
fn near_unicycle_kink(p: &dyn Plant, x: &[f64], goal: &[f64]) -> bool {
    if !p.name().contains("unicycle") {
        return false;
    }
    let (ex, ey) = (goal[0] - x[0], goal[1] - x[1]);
    let (s, c) = x[2].sin_cos();
    let bearing = (c * ey - s * ex).atan2(c * ex + s * ey);
    bearing.abs() > std::f64::consts::PI - 0.05 || ex.hypot(ey) < 1e-3
}

/// Closed loop under a policy, input held for `dt` (zero-order hold, as in a backup rollout);
/// returns the final state.
fn closed_loop(case: &Case, policy: Policy, x0: &[f64], dt: f64, duration: f64) -> Vec<f64> {
    let p = &*case.plant;
    let goal = goal(p);
    let mut x = x0.to_vec();
    for _ in 0..(duration / dt).round() as usize {
        let (u, _) = policy_of(case, policy, &x, &goal);
        for (j, &uj) in u.iter().enumerate() {
            assert!(
                uj >= case.lower[j] && uj <= case.upper[j],
                "input outside its box"
            );
        }
        x = step_of(p, &x, &u, dt);
    }
    x
}

/// `‖f(x) + g(x) π(x)‖`: zero exactly when the robot is at rest under the policy.
fn closed_loop_speed(case: &Case, policy: Policy, x: &[f64]) -> f64 {
    let (u, _) = policy_of(case, policy, x, &goal(&*case.plant));
    field_of(&*case.plant, x, &u)
        .iter()
        .map(|v| v * v)
        .sum::<f64>()
        .sqrt()
}

/// Random draws for every model: 16 state entries in `[-1, 1]`, 16 input fractions in `[0, 1]` and
/// a stage length; each model scales what it needs.
fn draws() -> impl Strategy<Value = (Vec<f64>, Vec<f64>, f64)> {
    (
        prop::collection::vec(-1.0..1.0f64, 16),
        prop::collection::vec(0.0..1.0f64, 16),
        0.01..0.2f64,
    )
}

fn state_from(case: &Case, unit: &[f64]) -> Vec<f64> {
    unit[..case.plant.state_dim()]
        .iter()
        .map(|v| v * case.state_scale)
        .collect()
}

fn input_from(case: &Case, fraction: &[f64]) -> Vec<f64> {
    (0..case.plant.input_dim())
        .map(|j| case.lower[j] + fraction[j] * (case.upper[j] - case.lower[j]))
        .collect()
}

/// The scenario `[model] kind` names.
const KINDS: [&str; 6] = [
    "single_integrator_2d",
    "double_integrator_2d",
    "double_integrator_3d",
    "unicycle",
    "dynamic_unicycle",
    "planar_quadrotor",
];

/// Names, position and velocity declarations agree with the dimensions, and every model carries
/// its scenario kind as its name.
#[test]
fn declarations_fit_dimensions() {
    let all = cases();
    for (case, kind) in all.iter().zip(KINDS) {
        let p = &*case.plant;
        assert_eq!(p.name(), kind);
        let (n, m) = (p.state_dim(), p.input_dim());
        let mut names: Vec<&String> = p.state_names().iter().chain(p.input_names()).collect();
        names.sort();
        names.dedup();
        assert_eq!(
            names.len(),
            n + m,
            "{kind}: state and input names are distinct"
        );
        let pos = p.position();
        assert!(
            (2..=3).contains(&pos.len()) && pos.iter().all(|&i| i < n),
            "{kind}"
        );
        if let Some(vel) = p.velocity() {
            assert_eq!(vel.len(), pos.len(), "{kind}: p and v have one length");
            assert!(vel.iter().all(|&i| i < n && !pos.contains(&i)), "{kind}");
        }
        for &i in pos {
            assert!(
                p.state_names()[i].starts_with('p'),
                "{kind}: position names"
            );
        }
        let linear = matches!(
            kind,
            "single_integrator_2d" | "double_integrator_2d" | "double_integrator_3d"
        );
        assert_eq!(p.is_linear(), linear, "{kind}: is_linear");
    }
}

/// The parameter structs accept their defaults and name the field they reject.
#[test]
fn params_validate() {
    assert!(UnicycleParams::default().validate().is_ok());
    assert!(DynamicUnicycleParams::default().validate().is_ok());
    assert!(PlanarQuadrotorParams::default().validate().is_ok());
    let bad = PlanarQuadrotorParams {
        mass: -1.0,
        ..Default::default()
    };
    assert_eq!(bad.validate().unwrap_err().field, "mass");
    let bad = UnicycleParams {
        substeps: 0,
        ..Default::default()
    };
    assert_eq!(bad.validate().unwrap_err().field, "substeps");
}

proptest! {
    #![proptest_config(ProptestConfig { failure_persistence: None, ..ProptestConfig::with_cases(48) })]

    /// `f(x) + g(x) u` equals the vector field, and the continuous Jacobians are the field's
    /// derivatives in `x` and `u` (with `∂/∂u = g`).
    #[test]
    fn field_and_continuous_jacobians((xs, us, _dt) in draws()) {
        for case in cases() {
            let p = &*case.plant;
            let (n, m) = (p.state_dim(), p.input_dim());
            let (x, u) = (state_from(&case, &xs), input_from(&case, &us));
            let mut f = vec![0.0; n];
            let mut g = DMatrix::from_element(n, m, 5.0);
            p.drift(&x, &mut f);
            p.input_matrix(&x, &mut g);
            let affine = DMatrix::from_column_slice(n, 1, &f) + &g * DMatrix::from_column_slice(m, 1, &u);
            let field = field_of(p, &x, &u);
            for i in 0..n {
                prop_assert!((affine[i] - field[i]).abs() <= 1e-12 * (1.0 + field[i].abs()), "{}: f + g u", p.name());
            }
            let mut a = DMatrix::from_element(n, n, 7.0);
            let mut b = DMatrix::from_element(n, m, -3.0);
            prop_assert!(p.vector_field_jacobians(&x, &u, &mut a, &mut b));
            assert_close(&a, &fd_jacobian(&x, n, |xx| field_of(p, xx, &u)), &format!("{}: ∂ẋ/∂x", p.name()))?;
            assert_close(&b, &fd_jacobian(&u, n, |uu| field_of(p, &x, uu)), &format!("{}: ∂ẋ/∂u", p.name()))?;
            prop_assert!((&b - &g).amax() <= 1e-12, "{}: ∂ẋ/∂u = g", p.name());
        }
    }

    /// `step_jacobians` are the Jacobians of `step` (fully overwritten).
    #[test]
    fn step_jacobians_match_finite_differences((xs, us, dt) in draws()) {
        for case in cases() {
            let p = &*case.plant;
            let (n, m) = (p.state_dim(), p.input_dim());
            let (x, u) = (state_from(&case, &xs), input_from(&case, &us));
            let mut a = DMatrix::from_element(n, n, 7.0);
            let mut b = DMatrix::from_element(n, m, -3.0);
            p.step_jacobians(&x, &u, dt, &mut a, &mut b);
            assert_close(&a, &fd_jacobian(&x, n, |xx| step_of(p, xx, &u, dt)), &format!("{}: A", p.name()))?;
            assert_close(&b, &fd_jacobian(&u, n, |uu| step_of(p, &x, uu, dt)), &format!("{}: B", p.name()))?;
        }
    }

    /// Braking and go-to-goal Jacobians equal finite differences of the policies: without saturation
    /// (a box too wide to reach) everywhere except the documented non-smooth points, and in the
    /// test box for the inputs strictly inside it, whose saturated rows must be zero.
    #[test]
    fn policy_jacobians_match_finite_differences((xs, _us, _dt) in draws()) {
        for case in cases() {
            let p = &*case.plant;
            let (n, m) = (p.state_dim(), p.input_dim());
            let x = state_from(&case, &xs);
            let goal: Vec<f64> = goal(p);
            let (wide_lo, wide_hi) = (vec![-1e9; m], vec![1e9; m]);
            for policy in [Policy::Brake, Policy::Goal] {
                if matches!(policy, Policy::Goal) && near_unicycle_kink(p, &x, &goal) {
                    continue;
                }
                let what = format!("{}: {policy:?}", p.name());
                let (_, jac) = policy_in(&case, policy, &x, &goal, &wide_lo, &wide_hi);
                let fd = fd_jacobian(&x, m, |xx| policy_in(&case, policy, xx, &goal, &wide_lo, &wide_hi).0);
                assert_close(&jac, &fd, &what)?;
                let (u, jac) = policy_of(&case, policy, &x, &goal);
                let fd = fd_jacobian(&x, m, |xx| policy_of(&case, policy, xx, &goal).0);
                for (j, &uj) in u.iter().enumerate() {
                    let (lo, hi) = (case.lower[j], case.upper[j]);
                    prop_assert!(uj >= lo && uj <= hi, "{what}: u in box");
                    let margin = 1e-3 * (hi - lo);
                    let inside = uj > lo + margin && uj < hi - margin;
                    let on_bound = uj == lo || uj == hi;
                    if inside {
                        assert_close(&jac.rows(j, 1).into(), &fd.rows(j, 1).into(), &what)?;
                    } else if on_bound {
                        prop_assert!(jac.row(j).amax() == 0.0, "{what}: saturated row {j} is zero");
                    }
                }
                prop_assert_eq!(jac.shape(), (m, n));
            }
        }
    }
}

/// RK4 error after one step of length `dt` with `substeps` substeps, against 4096 substeps.
fn rk4_error<F: VectorField>(field: &F, x: &[f64], u: &[f64], dt: f64, substeps: usize) -> f64 {
    let n = x.len();
    let (mut coarse, mut fine) = (vec![0.0; n], vec![0.0; n]);
    rk4_field_step(field, x, u, dt, substeps, &mut coarse);
    rk4_field_step(field, x, u, dt, 4096, &mut fine);
    coarse
        .iter()
        .zip(&fine)
        .map(|(c, f)| (c - f).abs())
        .fold(0.0, f64::max)
}

/// Halving the RK4 step divides the error by about 16 (order 4) for every nonlinear model, and a
/// model's `step` is RK4 with its `substeps` parameter.
#[test]
fn rk4_converges_at_fourth_order() {
    fn check<F: VectorField>(field: F, x: &[f64], u: &[f64], dt: f64, substeps: usize) {
        let model = Rk4::new(field, substeps).unwrap();
        let name = std::any::type_name::<F>();
        let errors: Vec<f64> = [1, 2, 4, 8]
            .iter()
            .map(|&s| rk4_error(model.field(), x, u, dt, s))
            .collect();
        for w in errors.windows(2) {
            let ratio = w[0] / w[1];
            assert!(
                (13.0..19.0).contains(&ratio),
                "{name}: error ratio {ratio} ({errors:?})",
            );
        }
        let mut via_step = vec![0.0; x.len()];
        let mut via_rk4 = vec![0.0; x.len()];
        model.step(x, u, dt, &mut via_step);
        rk4_field_step(model.field(), x, u, dt, substeps, &mut via_rk4);
        assert_eq!(via_step, via_rk4, "{name}: step is RK4 with its substeps");
    }
    check(Unicycle::default(), &[0.5, -1.0, 0.3], &[1.5, 2.0], 0.5, 1);
    check(
        DynamicUnicycle::default(),
        &[0.5, -1.0, 0.3, 1.0],
        &[1.0, 2.0],
        0.5,
        1,
    );
    check(
        PlanarQuadrotor::default(),
        &[0.0, 1.0, 0.3, 1.0, -0.5, 2.0],
        &[2.3, 2.6],
        0.25,
        2,
    );
}

/// The one-pass vector-dual Jacobians (what the models use) equal the `n + m` scalar-dual passes.
#[test]
fn vector_and_scalar_dual_jacobians_agree() {
    fn check<F: VectorField, const NM: usize>(model: &F, x: &[f64], u: &[f64]) {
        let (n, m) = (x.len(), u.len());
        let (mut a1, mut b1) = (DMatrix::zeros(n, n), DMatrix::zeros(n, m));
        let (mut a2, mut b2) = (DMatrix::zeros(n, n), DMatrix::zeros(n, m));
        rk4_field_jacobians(model, x, u, 0.1, 3, &mut a1, &mut b1);
        rk4_field_jacobians_vec::<F, NM>(model, x, u, 0.1, 3, &mut a2, &mut b2);
        assert!((&a1 - &a2).amax() <= 1e-13 * (1.0 + a1.amax()));
        assert!((&b1 - &b2).amax() <= 1e-13 * (1.0 + b1.amax()));
    }
    check::<_, 5>(&Unicycle::default(), &[0.5, -1.0, 0.3], &[1.5, 2.0]);
    check::<_, 6>(
        &DynamicUnicycle::default(),
        &[0.5, -1.0, 0.3, 1.0],
        &[1.0, 2.0],
    );
    check::<_, 8>(
        &PlanarQuadrotor::default(),
        &[0.0, 1.0, 0.3, 1.0, -0.5, 2.0],
        &[2.3, 2.6],
    );
}

/// The exact discretizations (single and double integrators) equal a very fine RK4 integration of
/// their vector field to rounding (RK4 is exact on these polynomial flows, so 1000 substeps only
/// accumulate rounding).
#[test]
fn exact_discretizations_are_exact() {
    for case in cases().into_iter().filter(|c| c.plant.is_linear()) {
        let p = &*case.plant;
        let n = p.state_dim();
        let x: Vec<f64> = (0..n).map(|i| 0.7 * i as f64 - 1.0).collect();
        let u: Vec<f64> = (0..p.input_dim()).map(|j| 1.0 - 0.6 * j as f64).collect();
        let dt = 0.3;
        let exact = step_of(p, &x, &u, dt);
        let (mut fine, mut next, mut work) = (x.clone(), vec![0.0; n], vec![0.0; 5 * n]);
        for _ in 0..1000 {
            rk4_step(p, &fine, &u, dt / 1000.0, &mut next, &mut work);
            fine.copy_from_slice(&next);
        }
        for i in 0..n {
            assert!(
                (exact[i] - fine[i]).abs() < 1e-12,
                "{}: component {i}",
                p.name()
            );
        }
    }
}

/// The braking policy brings every model to rest (`f + g π = 0`) from every start, both with a fine
/// input hold (0.02 s) and with the brake backup's default stage length (0.1 s).
#[test]
fn braking_reaches_rest() {
    for case in cases() {
        for x0 in &case.starts {
            for dt in [0.02, 0.1] {
                let x = closed_loop(&case, Policy::Brake, x0, dt, 6.0);
                let speed = closed_loop_speed(&case, Policy::Brake, &x);
                assert!(
                    speed < 1e-3,
                    "{}: from {x0:?} (Δ = {dt}) ends at {x:?}, |ẋ| = {speed}",
                    case.plant.name()
                );
            }
        }
    }
}

/// The go-to-goal policy brings every model within 0.1 m of the goal, and nearly to rest, within
/// 6 s from every start, with a fine input hold and with 0.1 s stages.
#[test]
fn goal_policy_reaches_the_goal() {
    for case in cases() {
        let p = &*case.plant;
        for x0 in &case.starts {
            for dt in [0.02, 0.1] {
                let x = closed_loop(&case, Policy::Goal, x0, dt, 6.0);
                let distance = p
                    .position()
                    .iter()
                    .map(|&i| x[i] * x[i])
                    .sum::<f64>()
                    .sqrt();
                let speed = closed_loop_speed(&case, Policy::Goal, &x);
                assert!(
                    distance < 0.1 && speed < 0.2,
                    "{}: from {x0:?} (Δ = {dt}) ends at {x:?}: distance {distance}, |ẋ| = {speed}",
                    p.name()
                );
            }
        }
    }
}

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

/// Counts this thread's allocations, so one test can watch the per-step path while others run.
struct CountingAllocator;

unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// `step`, `step_jacobians`, the field, its Jacobians and both policies allocate nothing, for every
/// model.
#[test]
fn per_step_path_allocates_nothing() {
    for case in cases() {
        let p = &*case.plant;
        let (n, m) = (p.state_dim(), p.input_dim());
        let x: Vec<f64> = (0..n).map(|i| 0.3 * i as f64 - 0.5).collect();
        let u: Vec<f64> = (0..m)
            .map(|j| 0.5 * (case.lower[j] + case.upper[j]) + 0.1)
            .collect();
        let goal = vec![1.0; p.position().len()];
        let (mut out, mut ui) = (vec![0.0; n], vec![0.0; m]);
        let (mut a, mut b, mut jac) = (
            DMatrix::zeros(n, n),
            DMatrix::zeros(n, m),
            DMatrix::zeros(m, n),
        );
        let before = ALLOCATIONS.with(Cell::get);
        p.step(&x, &u, 0.1, &mut out);
        p.step_jacobians(&x, &u, 0.1, &mut a, &mut b);
        p.drift(&x, &mut out);
        p.input_matrix(&x, &mut b);
        p.vector_field(&x, &u, &mut out);
        p.vector_field_jacobians(&x, &u, &mut a, &mut b);
        p.braking()
            .unwrap()
            .braking_input(&x, &case.lower, &case.upper, &mut ui, &mut jac);
        p.goal()
            .unwrap()
            .goal_input(&x, &goal, &case.lower, &case.upper, &mut ui, &mut jac);
        let after = ALLOCATIONS.with(Cell::get);
        assert_eq!(
            after,
            before,
            "{}: allocations on the per-step path",
            p.name()
        );
    }
}
