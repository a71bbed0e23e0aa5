//! Sensitivity of a backup trajectory to its initial state, docs/method.md.
//!
//! `S_k = ∂x_k/∂x₀` with `S₀ = I`. For an open-loop plan the inputs are held fixed and
//! `S_{k+1} = A_k S_k` with `A_k = ∂F_Δ/∂x (x_k, π_k)`; for a feedback policy `π(x)` the closed-loop
//! Jacobian is used, `S_{k+1} = (A_k + B_k ∂π/∂x(x_k)) S_k` (the discrete variational equation).
//! The Jacobians come from [`Dynamics::step_jacobians`](crate::dynamics::Dynamics::step_jacobians), exact.

use crate::dynamics::Plant;
use nalgebra::DMatrix;

/// Buffers for rollouts, built once per plant.
#[derive(Debug, Clone)]
pub struct RolloutWork {
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    k: DMatrix<f64>,
    closed: DMatrix<f64>,
    step_dt: Vec<f64>,
}

impl RolloutWork {
    /// Buffers for an `n`-state, `m`-input plant.
    pub fn new(n: usize, m: usize) -> Self {
        RolloutWork {
            a: DMatrix::zeros(n, n),
            b: DMatrix::zeros(n, m),
            k: DMatrix::zeros(m, n),
            closed: DMatrix::zeros(n, n),
            step_dt: vec![0.0; n],
        }
    }
}

/// The step Jacobians `A_k`, `B_k` at stage `k` of a plan whose stages all last `dt`, into `a`,
/// `b`: a linear plant's depend on the stage length only, so they are evaluated at the first stage
/// and kept in `a`, `b` for the others.
pub(crate) fn stage_jacobians<P: Plant + ?Sized>(
    plant: &P,
    k: usize,
    x: &[f64],
    u: &[f64],
    dt: f64,
    a: &mut DMatrix<f64>,
    b: &mut DMatrix<f64>,
) {
    if k == 0 || !plant.is_linear() {
        plant.step_jacobians(x, u, dt, a, b);
    }
}

/// Rolls the plant out from `x0` under the open-loop inputs (`K × m`, row-major by stage) with stage
/// length `dt`, writing the `K + 1` states (row-major) and sensitivities `S_0..S_K`.
pub fn rollout_open_loop<P: Plant + ?Sized>(
    plant: &P,
    x0: &[f64],
    inputs: &[f64],
    dt: f64,
    states: &mut [f64],
    sens: &mut [DMatrix<f64>],
    work: &mut RolloutWork,
) {
    let (n, m) = (plant.state_dim(), plant.input_dim());
    let stages = inputs.len() / m;
    debug_assert_eq!(states.len(), (stages + 1) * n);
    debug_assert_eq!(sens.len(), stages + 1);
    states[..n].copy_from_slice(x0);
    sens[0].fill_with_identity();
    for k in 0..stages {
        let (done, next) = states.split_at_mut((k + 1) * n);
        let xk = &done[k * n..];
        let uk = &inputs[k * m..(k + 1) * m];
        plant.step(xk, uk, dt, &mut next[..n]);
        stage_jacobians(plant, k, xk, uk, dt, &mut work.a, &mut work.b);
        let (prev, rest) = sens.split_at_mut(k + 1);
        work.a.mul_to(&prev[k], &mut rest[0]);
    }
}

/// [`rollout_open_loop`] on the stages of `grid` (a zero-length stage repeats its node, with
/// `A = I`).
pub fn rollout_open_loop_grid<P: Plant + ?Sized>(
    plant: &P,
    x0: &[f64],
    inputs: &[f64],
    grid: &crate::backup::Grid,
    states: &mut [f64],
    sens: &mut [DMatrix<f64>],
    work: &mut RolloutWork,
) {
    let (n, m) = (plant.state_dim(), plant.input_dim());
    let stages = inputs.len() / m;
    debug_assert_eq!(states.len(), (stages + 1) * n);
    debug_assert_eq!(sens.len(), stages + 1);
    states[..n].copy_from_slice(x0);
    sens[0].fill_with_identity();
    let mut last_length = f64::NAN;
    for k in 0..stages {
        let (done, next) = states.split_at_mut((k + 1) * n);
        let xk = &done[k * n..];
        let uk = &inputs[k * m..(k + 1) * m];
        let (prev, rest) = sens.split_at_mut(k + 1);
        let length = grid.length(k);
        if length <= 0.0 {
            next[..n].copy_from_slice(xk);
            rest[0].copy_from(&prev[k]);
            continue;
        }
        plant.step(xk, uk, length, &mut next[..n]);
        // A linear plant's Jacobians depend on the stage length only.
        if !plant.is_linear() || length != last_length {
            plant.step_jacobians(xk, uk, length, &mut work.a, &mut work.b);
            last_length = length;
        }
        work.a.mul_to(&prev[k], &mut rest[0]);
    }
}

/// The sensitivity of the nodes to the stage length, `D_k = ∂x_k/∂Δ` (row-major, `(K + 1) · n`), of
/// an open-loop plan whose `K` stages all last `Δ`: `D_0 = 0`, `D_{k+1} = A_k D_k + f(x_{k+1}) +
/// g(x_{k+1}) π_k` (the derivative of a step's end state in its length is the vector field there,
/// exact for an exact discretization). When the horizon contracts as `Δ = (b − t)/K`, node `k` moves
/// as `dx_k/dt = S_k ẋ − D_k / K`.
pub fn stage_length_sensitivity<P: Plant + ?Sized>(
    plant: &P,
    states: &[f64],
    inputs: &[f64],
    dt: f64,
    out: &mut [f64],
    work: &mut RolloutWork,
) {
    let (n, m) = (plant.state_dim(), plant.input_dim());
    let stages = inputs.len() / m;
    debug_assert_eq!(out.len(), (stages + 1) * n);
    out[..n].iter_mut().for_each(|d| *d = 0.0);
    for k in 0..stages {
        let (xk, uk) = (&states[k * n..(k + 1) * n], &inputs[k * m..(k + 1) * m]);
        stage_jacobians(plant, k, xk, uk, dt, &mut work.a, &mut work.b);
        let (done, next) = out.split_at_mut((k + 1) * n);
        let (dk, dnext) = (&done[k * n..], &mut next[..n]);
        plant.vector_field(&states[(k + 1) * n..(k + 2) * n], uk, dnext);
        for (i, d) in dnext.iter_mut().enumerate() {
            *d += (0..n).map(|j| work.a[(i, j)] * dk[j]).sum::<f64>();
        }
    }
}

/// Rolls the plant out from `x0` under the feedback policy `policy(x, u, ∂π/∂x)` for `stages` stages,
/// writing states, the inputs used and the closed-loop sensitivities.
#[allow(clippy::too_many_arguments)]
pub fn rollout_closed_loop<P, F>(
    plant: &P,
    x0: &[f64],
    stages: usize,
    dt: f64,
    mut policy: F,
    states: &mut [f64],
    inputs: &mut [f64],
    sens: &mut [DMatrix<f64>],
    work: &mut RolloutWork,
) where
    P: Plant + ?Sized,
    F: FnMut(&[f64], &mut [f64], &mut DMatrix<f64>),
{
    let (n, m) = (plant.state_dim(), plant.input_dim());
    states[..n].copy_from_slice(x0);
    sens[0].fill_with_identity();
    for k in 0..stages {
        let (done, next) = states.split_at_mut((k + 1) * n);
        let xk = &done[k * n..];
        let uk = &mut inputs[k * m..(k + 1) * m];
        policy(xk, uk, &mut work.k);
        plant.step(xk, uk, dt, &mut next[..n]);
        stage_jacobians(plant, k, xk, uk, dt, &mut work.a, &mut work.b);
        work.closed.copy_from(&work.a);
        work.closed.gemm(1.0, &work.b, &work.k, 1.0);
        let (prev, rest) = sens.split_at_mut(k + 1);
        work.closed.mul_to(&prev[k], &mut rest[0]);
    }
}

/// [`rollout_closed_loop`] that also writes the closed-loop stage sensitivities
/// `D_k = ∂x_k/∂Δ` (row-major, `(K + 1) · n`) of the rollout `x_{k+1} = F_Δ(x_k, π(x_k))` whose `K`
/// stages all last `Δ`: `D_0 = 0`, `D_{k+1} = (A_k + B_k ∂π/∂x(x_k)) D_k + ∂F_Δ/∂Δ(x_k, π(x_k))`,
/// with `∂F_Δ/∂Δ` from [`Dynamics::step_length_derivative`](crate::dynamics::Dynamics::step_length_derivative) (exact for every model). The policy must
/// not depend on `Δ`.
#[allow(clippy::too_many_arguments)]
pub fn rollout_closed_loop_stage_length<P, F>(
    plant: &P,
    x0: &[f64],
    stages: usize,
    dt: f64,
    mut policy: F,
    states: &mut [f64],
    inputs: &mut [f64],
    sens: &mut [DMatrix<f64>],
    stage_sens: &mut [f64],
    work: &mut RolloutWork,
) where
    P: Plant + ?Sized,
    F: FnMut(&[f64], &mut [f64], &mut DMatrix<f64>),
{
    let (n, m) = (plant.state_dim(), plant.input_dim());
    debug_assert_eq!(states.len(), (stages + 1) * n);
    debug_assert_eq!(stage_sens.len(), (stages + 1) * n);
    states[..n].copy_from_slice(x0);
    sens[0].fill_with_identity();
    stage_sens[..n].iter_mut().for_each(|d| *d = 0.0);
    for k in 0..stages {
        let (done, next) = states.split_at_mut((k + 1) * n);
        let xk = &done[k * n..];
        let uk = &mut inputs[k * m..(k + 1) * m];
        policy(xk, uk, &mut work.k);
        plant.step(xk, uk, dt, &mut next[..n]);
        stage_jacobians(plant, k, xk, uk, dt, &mut work.a, &mut work.b);
        plant.step_length_derivative(xk, uk, dt, &mut work.step_dt);
        work.closed.copy_from(&work.a);
        work.closed.gemm(1.0, &work.b, &work.k, 1.0);
        let (prev, rest) = sens.split_at_mut(k + 1);
        work.closed.mul_to(&prev[k], &mut rest[0]);
        let (done, next) = stage_sens.split_at_mut((k + 1) * n);
        let (dk, dnext) = (&done[k * n..], &mut next[..n]);
        for (i, d) in dnext.iter_mut().enumerate() {
            *d = work.step_dt[i] + (0..n).map(|j| work.closed[(i, j)] * dk[j]).sum::<f64>();
        }
    }
}
