//! Properties of the discretized plant and of the sensitivities `S_k = ∂x_k/∂x₀` (docs/method.md):
//! every exact derivative equals a central finite difference of the map it differentiates.

use bcbf::dynamics::{rk4_step, DoubleIntegrator, Dynamics, Plant};
use bcbf::sensitivity::{rollout_closed_loop, rollout_open_loop, RolloutWork};
use nalgebra::DMatrix;
use proptest::prelude::*;

/// Central-difference step.
const FD_STEP: f64 = 1e-5;
/// Tolerance on derivatives (the maps are polynomial, so only rounding separates FD from exact).
const FD_TOL: f64 = 1e-6;

fn plant(dim: usize) -> DoubleIntegrator {
    if dim == 2 {
        DoubleIntegrator::planar()
    } else {
        DoubleIntegrator::new(dim)
    }
}

fn step_of(p: &DoubleIntegrator, x: &[f64], u: &[f64], dt: f64) -> Vec<f64> {
    let mut out = vec![0.0; p.state_dim()];
    p.step(x, u, dt, &mut out);
    out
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

/// Rolls out open-loop inputs and returns (states, sensitivities).
fn open_loop(
    p: &DoubleIntegrator,
    x0: &[f64],
    inputs: &[f64],
    dt: f64,
) -> (Vec<f64>, Vec<DMatrix<f64>>) {
    let (n, m) = (p.state_dim(), p.input_dim());
    let k = inputs.len() / m;
    let mut states = vec![0.0; (k + 1) * n];
    let mut sens = vec![DMatrix::zeros(n, n); k + 1];
    let mut work = RolloutWork::new(n, m);
    rollout_open_loop(p, x0, inputs, dt, &mut states, &mut sens, &mut work);
    (states, sens)
}

/// Rolls out the braking policy inside `[lower, upper]`; returns (states, inputs, sensitivities).
fn braking(
    p: &DoubleIntegrator,
    x0: &[f64],
    stages: usize,
    dt: f64,
    limit: f64,
) -> (Vec<f64>, Vec<f64>, Vec<DMatrix<f64>>) {
    let (n, m) = (p.state_dim(), p.input_dim());
    let (lower, upper) = (vec![-limit; m], vec![limit; m]);
    let mut states = vec![0.0; (stages + 1) * n];
    let mut inputs = vec![0.0; stages * m];
    let mut sens = vec![DMatrix::zeros(n, n); stages + 1];
    let mut work = RolloutWork::new(n, m);
    rollout_closed_loop(
        p,
        x0,
        stages,
        dt,
        |x, u, jac| {
            p.braking()
                .unwrap()
                .braking_input(x, &lower, &upper, u, jac)
        },
        &mut states,
        &mut inputs,
        &mut sens,
        &mut work,
    );
    (states, inputs, sens)
}

/// The smallest distance of the raw braking input `−k v` from a saturation bound along a rollout.
fn kink_distance(p: &DoubleIntegrator, states: &[f64], limit: f64) -> f64 {
    let n = p.state_dim();
    let vel = p.velocity().unwrap();
    states
        .chunks(n)
        .flat_map(|x| vel.iter().map(move |&i| (-p.brake_gain * x[i]).abs()))
        .map(|raw| (raw - limit).abs())
        .fold(f64::INFINITY, f64::min)
}

fn vec_strategy(len: usize, bound: f64) -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(-bound..bound, len)
}

/// A dimension (2 = `planar()`, 3), a state, an input and a stage length.
fn case() -> impl Strategy<Value = (usize, Vec<f64>, Vec<f64>, f64)> {
    prop_oneof![Just(2usize), Just(3usize)].prop_flat_map(|d| {
        (
            Just(d),
            vec_strategy(2 * d, 5.0),
            vec_strategy(d, 5.0),
            0.001..0.5f64,
        )
    })
}

proptest! {
    #![proptest_config(ProptestConfig { failure_persistence: None, ..ProptestConfig::with_cases(64) })]

    /// `step_jacobians` returns exactly the Jacobians of `step` in `x` and `u` (central differences).
    #[test]
    fn step_jacobians_match_finite_differences((d, x, u, dt) in case()) {
        let p = plant(d);
        let (n, m) = (p.state_dim(), p.input_dim());
        let mut a = DMatrix::zeros(n, n);
        let mut b = DMatrix::zeros(n, m);
        // Pre-fill with garbage: the Jacobians must be fully overwritten.
        a.fill(7.0);
        b.fill(-3.0);
        p.step_jacobians(&x, &u, dt, &mut a, &mut b);
        let fa = fd_jacobian(&x, n, |xx| step_of(&p, xx, &u, dt));
        let fb = fd_jacobian(&u, n, |uu| step_of(&p, &x, uu, dt));
        assert_close(&a, &fa, "A = ∂F/∂x")?;
        assert_close(&b, &fb, "B = ∂F/∂u")?;
    }

    /// The exact zero-order-hold step equals many tiny RK4 substeps of `ẋ = f(x) + g(x)u`.
    #[test]
    fn zoh_step_matches_fine_rk4((d, x, u, dt) in case()) {
        let p = plant(d);
        let n = p.state_dim();
        let exact = step_of(&p, &x, &u, dt);
        let substeps = 1000;
        let h = dt / substeps as f64;
        let (mut cur, mut next, mut work) = (x.clone(), vec![0.0; n], vec![0.0; 5 * n]);
        for _ in 0..substeps {
            rk4_step(&p, &cur, &u, h, &mut next, &mut work);
            std::mem::swap(&mut cur, &mut next);
        }
        for i in 0..n {
            prop_assert!((cur[i] - exact[i]).abs() <= 1e-9 * (1.0 + exact[i].abs()),
                "component {i}: rk4 {} vs exact {}", cur[i], exact[i]);
        }
    }

    /// `vector_field` equals `drift + input_matrix · u`, the control-affine form (1).
    #[test]
    fn vector_field_is_control_affine((d, x, u, _dt) in case()) {
        let p = plant(d);
        let (n, m) = (p.state_dim(), p.input_dim());
        let (mut f, mut xdot) = (vec![0.0; n], vec![0.0; n]);
        let mut g = DMatrix::from_element(n, m, 9.0);
        p.drift(&x, &mut f);
        p.input_matrix(&x, &mut g);
        p.vector_field(&x, &u, &mut xdot);
        for i in 0..n {
            let affine = f[i] + (0..m).map(|j| g[(i, j)] * u[j]).sum::<f64>();
            prop_assert!((affine - xdot[i]).abs() <= 1e-12);
        }
    }

    /// Open-loop sensitivities `S_k` equal finite differences of the rolled-out `x_k` in `x₀`, and
    /// (linear plant) equal `A_Δᵏ`.
    #[test]
    fn open_loop_sensitivities_match_finite_differences(
        (d, x0, _u, dt) in case(),
        seed in vec_strategy(3 * 8, 5.0),
        stages in 1usize..8,
    ) {
        let p = plant(d);
        let (n, m) = (p.state_dim(), p.input_dim());
        let inputs = &seed[..stages * m];
        let (states, sens) = open_loop(&p, &x0, inputs, dt);
        prop_assert_eq!(&states[..n], &x0[..]);
        prop_assert!((&sens[0] - DMatrix::identity(n, n)).amax() == 0.0, "S_0 must be I");
        let mut a = DMatrix::zeros(n, n);
        let mut b = DMatrix::zeros(n, m);
        p.step_jacobians(&x0, &inputs[..m], dt, &mut a, &mut b);
        let mut power = DMatrix::identity(n, n);
        for (k, s_k) in sens.iter().enumerate() {
            let fd = fd_jacobian(&x0, n, |xx| open_loop(&p, xx, inputs, dt).0[k * n..(k + 1) * n].to_vec());
            assert_close(s_k, &fd, &format!("S_{k}"))?;
            assert_close(s_k, &power, &format!("S_{k} vs A^{k}"))?;
            power = &a * power;
        }
        // The states are the repeated one-step map.
        let mut x = x0.clone();
        for k in 0..stages {
            x = step_of(&p, &x, &inputs[k * m..(k + 1) * m], dt);
            for i in 0..n {
                prop_assert!((x[i] - states[(k + 1) * n + i]).abs() <= 1e-12 * (1.0 + x[i].abs()));
            }
        }
    }

    /// Closed-loop sensitivities under an unsaturated braking policy equal finite differences of the
    /// closed-loop rollout (the policy's feedback is included, not held fixed).
    #[test]
    fn closed_loop_unsaturated_matches_finite_differences(
        (d, x0, _u, dt) in case(),
        stages in 1usize..10,
    ) {
        let p = plant(d);
        let n = p.state_dim();
        let limit = 1e6; // never reached: the policy is linear
        let (states, inputs, sens) = braking(&p, &x0, stages, dt, limit);
        // The recorded inputs are the policy's: u_k = −k v_k.
        let vel = p.velocity().unwrap();
        for k in 0..stages {
            for (j, &iv) in vel.iter().enumerate() {
                let want = -p.brake_gain * states[k * n + iv];
                prop_assert!((inputs[k * p.input_dim() + j] - want).abs() <= 1e-12 * (1.0 + want.abs()));
            }
        }
        prop_assert_eq!(sens.len(), stages + 1);
        for (k, s_k) in sens.iter().enumerate() {
            let fd = fd_jacobian(&x0, n, |xx| braking(&p, xx, stages, dt, limit).0[k * n..(k + 1) * n].to_vec());
            assert_close(s_k, &fd, &format!("closed-loop S_{k}"))?;
        }
        // With feedback the sensitivity differs from the open-loop one as soon as velocity matters.
        let (_, open) = open_loop(&p, &x0, &inputs, dt);
        if stages >= 1 {
            prop_assert!((&sens[stages] - &open[stages]).amax() > 1e-9);
        }
    }

    /// Closed-loop sensitivities under a saturated braking policy (a tight box) equal finite
    /// differences away from the saturation kinks; saturated axes contribute no feedback.
    #[test]
    fn closed_loop_saturated_matches_finite_differences(
        (d, x0, _u, dt) in case(),
        stages in 1usize..10,
    ) {
        let p = plant(d);
        let n = p.state_dim();
        let limit = 2.0; // |−5 v| > 2 for |v| > 0.4: most random states start saturated
        let (states, inputs, sens) = braking(&p, &x0, stages, dt, limit);
        prop_assume!(kink_distance(&p, &states, limit) > 1e-3);
        prop_assert!(inputs.iter().all(|u| u.abs() <= limit));
        for (k, s_k) in sens.iter().enumerate() {
            let fd = fd_jacobian(&x0, n, |xx| braking(&p, xx, stages, dt, limit).0[k * n..(k + 1) * n].to_vec());
            assert_close(s_k, &fd, &format!("saturated S_{k}"))?;
        }
    }
}

/// The braking policy's Jacobian equals finite differences of its input, saturated or not.
#[test]
fn braking_policy_jacobian_matches_finite_differences() {
    let p = DoubleIntegrator::planar();
    let (lower, upper) = ([-2.0, -1.0], [1.0, 3.0]);
    // vx, vy chosen so that raw = −5 v is inside, below and above the box on different axes.
    for x in [
        [0.3, -0.2, 0.1, -0.3], // raw = (−0.5, 1.5): both inside
        [0.0, 0.0, 1.0, -1.0],  // raw = (−5, 5): both saturated
        [1.0, 2.0, -0.1, 0.5],  // raw = (0.5, −2.5): x inside, y saturated low
    ] {
        let mut u = [0.0; 2];
        let mut jac = DMatrix::from_element(2, 4, 5.0);
        p.braking()
            .unwrap()
            .braking_input(&x, &lower, &upper, &mut u, &mut jac);
        for j in 0..2 {
            assert!(u[j] >= lower[j] && u[j] <= upper[j]);
        }
        let fd = fd_jacobian(&x, 2, |xx| {
            let mut uu = [0.0; 2];
            let mut jj = DMatrix::zeros(2, 4);
            p.braking()
                .unwrap()
                .braking_input(xx, &lower, &upper, &mut uu, &mut jj);
            uu.to_vec()
        });
        assert!((&jac - &fd).amax() < FD_TOL, "x = {x:?}: {jac} vs {fd}");
    }
}

/// `D_k = ∂x_k/∂Δ` from `stage_length_sensitivity` equals central differences of re-rolling the
/// same inputs with stage length `Δ ± δ`, at random states, inputs and stage lengths.
#[test]
fn stage_length_sensitivity_matches_finite_differences() {
    use bcbf::sensitivity::stage_length_sensitivity;
    let plant = DoubleIntegrator::planar();
    let mut runner = proptest::test_runner::TestRunner::new(proptest::test_runner::Config {
        cases: 64,
        failure_persistence: None,
        ..Default::default()
    });
    let strategy = (
        proptest::collection::vec(-3.0..3.0f64, 4),
        proptest::collection::vec(-5.0..5.0f64, 2 * 12),
        0.01..0.2f64,
    );
    runner
        .run(&strategy, |(x0, inputs, dt)| {
            let k = inputs.len() / 2;
            let roll = |h: f64| {
                let mut states = vec![0.0; (k + 1) * 4];
                let mut sens = vec![nalgebra::DMatrix::zeros(4, 4); k + 1];
                let mut work = RolloutWork::new(4, 2);
                rollout_open_loop(&plant, &x0, &inputs, h, &mut states, &mut sens, &mut work);
                states
            };
            let states = roll(dt);
            let mut d = vec![0.0; (k + 1) * 4];
            stage_length_sensitivity(
                &plant,
                &states,
                &inputs,
                dt,
                &mut d,
                &mut RolloutWork::new(4, 2),
            );
            let delta = 1e-4 * dt;
            let (hi, lo) = (roll(dt + delta), roll(dt - delta));
            for i in 0..d.len() {
                let fd = (hi[i] - lo[i]) / (2.0 * delta);
                prop_assert!(
                    (d[i] - fd).abs() <= 1e-6 * (1.0 + fd.abs()),
                    "entry {i}: {} vs {fd}",
                    d[i]
                );
            }
            Ok(())
        })
        .unwrap();
}
