//! Control-affine plants `ẋ = f(x) + g(x) u` (1) and their discretizations.
//!
//! A [`Plant`] gives `f`, `g`, a one-step map `x⁺ = F_Δ(x, u)` with exact Jacobians (for the MPC
//! backup and the sensitivity recursion, docs/method.md), and a braking policy for the safety backup
//! (docs/method.md), and optionally a go-to-goal feedback policy (an alternative backup for an
//! Eventually part). Every model and its parameters are described in docs/models.md.
//!
//! | model | state | input | step |
//! |---|---|---|---|
//! | [`SingleIntegrator`] | `px, py` | `vx, vy` | exact |
//! | [`DoubleIntegrator`] | `px, py[, pz], vx, vy[, vz]` | `ax, ay[, az]` | exact (zero-order hold) |
//! | [`Unicycle`] | `px, py, theta` | `v, omega` | RK4 |
//! | [`DynamicUnicycle`] | `px, py, theta, v` | `a, omega` | RK4 |
//! | [`PlanarQuadrotor`] | `px, pz, theta, vx, vz, omega` | `t1, t2` | RK4 |
//!
//! The nonlinear models write their vector field once over dual numbers ([`DualField`]); their step
//! is RK4 with a fixed number of substeps and their Jacobians are that same RK4 run on dual numbers
//! ([`rk4_field_jacobians_vec`], one pass on a vector dual number), exact to rounding. The per-step
//! path of every model uses stack buffers of at most [`MAX_DIM`] entries and allocates nothing.

mod double_integrator;
mod dual_rk4;
mod dynamic_unicycle;
mod planar_quadrotor;
mod policy;
mod single_integrator;
mod unicycle;

pub use double_integrator::DoubleIntegrator;
pub use dual_rk4::{
    field_drift, field_input_matrix, field_jacobians, rk4_dual, rk4_field_jacobians,
    rk4_field_jacobians_vec, rk4_field_step, rk4_field_step_length_derivative, DualField,
};
pub use dynamic_unicycle::{DynamicUnicycle, DynamicUnicycleParams};
pub use planar_quadrotor::{PlanarQuadrotor, PlanarQuadrotorParams};
pub use policy::{clamped_policy, saturate};
pub use single_integrator::SingleIntegrator;
pub use unicycle::{Unicycle, UnicycleParams};

use nalgebra::DMatrix;

/// The largest state dimension and the largest input dimension a model built on [`DualField`] or
/// [`clamped_policy`] may have: the size of their stack buffers.
pub const MAX_DIM: usize = 16;

/// A model parameter out of its range, found by a params struct's `validate()`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("model.{field}: {message}")]
pub struct ParamError {
    /// The parameter's name, the params struct field and the scenario key in `[model]`.
    pub field: &'static str,
    /// What is wrong, with the value found.
    pub message: String,
}

/// `Ok` if `value` is finite and positive, else a [`ParamError`] for `field`.
pub(crate) fn check_positive(field: &'static str, value: f64) -> Result<(), ParamError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ParamError {
            field,
            message: format!("must be positive, got {value}"),
        })
    }
}

/// `Ok` if `value` is at least 1, else a [`ParamError`] for `field`.
pub(crate) fn check_count(field: &'static str, value: usize) -> Result<(), ParamError> {
    if (1..=1000).contains(&value) {
        Ok(())
    } else {
        Err(ParamError {
            field,
            message: format!("must be between 1 and 1000, got {value}"),
        })
    }
}

/// A control-affine plant `ẋ = f(x) + g(x) u`.
///
/// Slices passed in have the plant's state length `n` or input length `m`; a wrong length is a
/// programming error (checked by `debug_assert!`).
pub trait Plant: Send + Sync {
    /// A short name for messages and files.
    fn name(&self) -> &str;
    /// State component names, e.g. `px, py, vx, vy`.
    fn state_names(&self) -> &[String];
    /// Input component names, e.g. `ax, ay`.
    fn input_names(&self) -> &[String];
    /// Indices of the position vector `p` in the state.
    fn position(&self) -> &[usize];
    /// Indices of the velocity vector `v`, where the model has one.
    fn velocity(&self) -> Option<&[usize]>;

    /// State dimension `n`.
    fn state_dim(&self) -> usize {
        self.state_names().len()
    }
    /// Input dimension `m`.
    fn input_dim(&self) -> usize {
        self.input_names().len()
    }

    /// Drift `f(x)` into `out` (length `n`).
    fn drift(&self, x: &[f64], out: &mut [f64]);
    /// Input matrix `g(x)` into `out` (`n × m`).
    fn input_matrix(&self, x: &[f64], out: &mut DMatrix<f64>);

    /// `ẋ = f(x) + g(x) u` into `out`.
    fn vector_field(&self, x: &[f64], u: &[f64], out: &mut [f64]);

    /// One step of the discretized plant `x⁺ = F_Δ(x, u)` with `u` held over `[0, Δ]`.
    fn step(&self, x: &[f64], u: &[f64], dt: f64, out: &mut [f64]);

    /// The Jacobians `A = ∂F_Δ/∂x` (`n × n`) and `B = ∂F_Δ/∂u` (`n × m`) at `(x, u)`.
    fn step_jacobians(
        &self,
        x: &[f64],
        u: &[f64],
        dt: f64,
        a: &mut DMatrix<f64>,
        b: &mut DMatrix<f64>,
    );

    /// The braking policy `π_brake(x)` of the safety backup: drives the velocity to zero inside the
    /// input box `[lower, upper]`. Writes the input into `u` and `∂π/∂x` (`m × n`) into `jac`.
    fn braking_policy(
        &self,
        x: &[f64],
        lower: &[f64],
        upper: &[f64],
        u: &mut [f64],
        jac: &mut DMatrix<f64>,
    );

    /// `∂F_Δ/∂Δ (x, u)` into `out` (length `n`): how one step's end state moves with the step
    /// length, `u` held. The default is the vector field at the end state, `f(x⁺) + g(x⁺) u` with
    /// `x⁺ = F_Δ(x, u)`, exact for an exact discretization (the flow); the RK4 models override it
    /// with the derivative of their scheme ([`rk4_field_step_length_derivative`]), exact to rounding.
    ///
    /// # Panics
    /// The default panics if `n` exceeds [`MAX_DIM`] (its stack buffer).
    fn step_length_derivative(&self, x: &[f64], u: &[f64], dt: f64, out: &mut [f64]) {
        let n = x.len();
        let mut end = [0.0; MAX_DIM];
        self.step(x, u, dt, &mut end[..n]);
        self.vector_field(&end[..n], u, out);
    }

    /// Whether `F_Δ` is linear in `(x, u)` (then the MPC needs no trust region). Default `false`.
    fn is_linear(&self) -> bool {
        false
    }

    /// The continuous-time Jacobians `∂(f + g u)/∂x` into `a` (`n × n`) and `∂(f + g u)/∂u = g(x)`
    /// into `b` (`n × m`) at `(x, u)`. Returns `false` (and leaves both untouched) if the plant does
    /// not provide them; every model in this module does.
    fn vector_field_jacobians(
        &self,
        _x: &[f64],
        _u: &[f64],
        _a: &mut DMatrix<f64>,
        _b: &mut DMatrix<f64>,
    ) -> bool {
        false
    }

    /// A go-to-goal feedback policy `π_goal(x)` that drives the position `p` (the components
    /// [`position`](Plant::position)) to `goal` (same length) and comes to rest there, inside the input
    /// box `[lower, upper]`. Writes the input into `u` and `∂π/∂x` (`m × n`) into `jac` and returns
    /// `true`; returns `false` (leaving `u`, `jac` untouched) if the plant has no such policy (the
    /// default). Each model documents its gains and its non-smooth points.
    fn goal_policy(
        &self,
        _x: &[f64],
        _goal: &[f64],
        _lower: &[f64],
        _upper: &[f64],
        _u: &mut [f64],
        _jac: &mut DMatrix<f64>,
    ) -> bool {
        false
    }
}

/// One classical Runge–Kutta step of `ẋ = f(x) + g(x) u` with `u` held; `work` needs `5n` entries.
pub fn rk4_step<P: Plant + ?Sized>(
    plant: &P,
    x: &[f64],
    u: &[f64],
    dt: f64,
    out: &mut [f64],
    work: &mut [f64],
) {
    let n = x.len();
    let (k1, rest) = work.split_at_mut(n);
    let (k2, rest) = rest.split_at_mut(n);
    let (k3, rest) = rest.split_at_mut(n);
    let (k4, rest) = rest.split_at_mut(n);
    let tmp = &mut rest[..n];
    plant.vector_field(x, u, k1);
    axpy_into(tmp, x, 0.5 * dt, k1);
    plant.vector_field(tmp, u, k2);
    axpy_into(tmp, x, 0.5 * dt, k2);
    plant.vector_field(tmp, u, k3);
    axpy_into(tmp, x, dt, k3);
    plant.vector_field(tmp, u, k4);
    for i in 0..n {
        out[i] = x[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
}

fn axpy_into(out: &mut [f64], x: &[f64], a: f64, y: &[f64]) {
    out.iter_mut()
        .zip(x.iter().zip(y))
        .for_each(|(o, (xi, yi))| *o = xi + a * yi);
}
