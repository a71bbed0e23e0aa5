//! Control-affine plants `ẋ = f(x) + g(x) u` (1), their discretizations and their backup policies.
//!
//! A model is three things, kept apart so that a user supplies only what a task needs:
//!
//! - **what it is** — a [`StateSpace`]: state and input names, and which states form the task's
//!   position vector `p` and velocity vector `v`;
//! - **what it does** — its [`Dynamics`]: `f`, `g`, the one-step map `x⁺ = F_Δ(x, u)` and its exact
//!   Jacobians (for the MPC backup and the sensitivity recursion, docs/method.md);
//! - **its backup policies** — a [`BrakingPolicy`] for the safety backup (needed when the task has
//!   an Always part) and a [`GoalPolicy`] for the feedback backup of an Eventually part (needed only
//!   where a scenario asks for one).
//!
//! A [`Plant`] is what the filter takes: the dynamics, the state space and the policies it has.
//! [`Model`] puts the three together from parts; a user's own robot is usually
//! `Model::new(name, space, Rk4::new(field, substeps)?)` with a [`VectorField`] written once,
//! generic over the scalar, and its policies from [`braking_law`] and [`goal_law`]
//! (`crates/bcbf/examples/custom_robot.rs`, docs/models.md "Your own model").
//!
//! | model | state | input | step |
//! |---|---|---|---|
//! | [`SingleIntegrator`] | `px, py` | `vx, vy` | exact |
//! | [`DoubleIntegrator`] | `px, py[, pz], vx, vy[, vz]` | `ax, ay[, az]` | exact (zero-order hold) |
//! | [`Unicycle`] | `px, py, theta` | `v, omega` | RK4 |
//! | [`DynamicUnicycle`] | `px, py, theta, v` | `a, omega` | RK4 |
//! | [`PlanarQuadrotor`] | `px, pz, theta, vx, vz, omega` | `t1, t2` | RK4 |
//! | [`ExpressionField`] | from a scenario file | from a scenario file | RK4 |
//!
//! The nonlinear models are vector fields behind the public [`Rk4`] adapter, exactly as a user's
//! model is: RK4 with a fixed number of substeps, and Jacobians from that same RK4 run on dual
//! numbers (one pass on a vector dual number), exact to rounding. The per-step path of every model
//! uses stack buffers of at most [`MAX_DIM`] entries and allocates nothing.

mod double_integrator;
mod dynamic_unicycle;
mod expression;
mod model;
mod planar_quadrotor;
mod policy;
mod rk4;
mod single_integrator;
mod unicycle;

pub use double_integrator::DoubleIntegrator;
pub use dynamic_unicycle::{DynamicUnicycle, DynamicUnicycleParams};
pub use expression::{ExpressionError, ExpressionField, ExpressionLaw, ExpressionModelSpec};
pub use model::{BrakingPolicy, GoalPolicy, Model, StateSpace};
/// The dual numbers a [`VectorField`] and a policy law are written on (re-exported from
/// `num-dual`, so that a model needs no dependency of its own).
pub use num_dual::{Dual64, DualNum};
pub use planar_quadrotor::{PlanarQuadrotor, PlanarQuadrotorParams};
pub use policy::{braking_law, clamped_policy, goal_law, saturate};
pub use rk4::{
    field_drift, field_input_matrix, field_jacobians, rk4_dual, rk4_field_jacobians,
    rk4_field_jacobians_vec, rk4_field_step, rk4_field_step_length_derivative, Rk4, VectorField,
};
pub use single_integrator::SingleIntegrator;
pub use unicycle::{Unicycle, UnicycleParams};

use nalgebra::DMatrix;

/// The largest state dimension and the largest input dimension a model may have: the size of the
/// per-step stack buffers.
pub const MAX_DIM: usize = 16;

/// A model parameter or description out of its range, found when a model is built or validated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("model.{field}: {message}")]
pub struct ParamError {
    /// The parameter's name: the params struct field and the scenario key in `[model]`.
    pub field: String,
    /// What is wrong, with the value found.
    pub message: String,
}

impl ParamError {
    /// An error about `field`.
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        ParamError {
            field: field.into(),
            message: message.into(),
        }
    }
}

/// `Ok` if `value` is finite and positive, else a [`ParamError`] for `field`.
pub(crate) fn check_positive(field: &'static str, value: f64) -> Result<(), ParamError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ParamError::new(
            field,
            format!("must be positive, got {}", crate::messages::number(value)),
        ))
    }
}

/// `Ok` if `value` is between 1 and 1000, else a [`ParamError`] for `field`.
pub(crate) fn check_count(field: &'static str, value: usize) -> Result<(), ParamError> {
    if (1..=1000).contains(&value) {
        Ok(())
    } else {
        Err(ParamError::new(
            field,
            format!("must be between 1 and 1000, got {value}"),
        ))
    }
}

/// What a model does: the control-affine vector field `ẋ = f(x) + g(x) u`, its discretization
/// `x⁺ = F_Δ(x, u)` and their exact Jacobians.
///
/// Slices passed in have the model's state length `n` or input length `m`; a wrong length is a
/// programming error (checked by `debug_assert!`). A vector field written once generically over
/// the scalar gets every method from the [`Rk4`] adapter.
pub trait Dynamics: Send + Sync {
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

    /// `∂F_Δ/∂Δ (x, u)` into `out` (length `n`): how one step's end state moves with the step
    /// length, `u` held. The default is the vector field at the end state, `f(x⁺) + g(x⁺) u` with
    /// `x⁺ = F_Δ(x, u)`, exact for an exact discretization (the flow); [`Rk4`] overrides it with
    /// the derivative of its scheme ([`rk4_field_step_length_derivative`]), exact to rounding.
    ///
    /// # Panics
    /// The default panics if `n` exceeds [`MAX_DIM`] (its stack buffer).
    fn step_length_derivative(&self, x: &[f64], u: &[f64], dt: f64, out: &mut [f64]) {
        let n = x.len();
        let mut end = [0.0; MAX_DIM];
        self.step(x, u, dt, &mut end[..n]);
        self.vector_field(&end[..n], u, out);
    }

    /// The state and input dimensions `(n, m)`, where the dynamics know them ([`Model::new`] then
    /// checks them against its state space). Default `None`.
    fn dims(&self) -> Option<(usize, usize)> {
        None
    }

    /// Whether `F_Δ` is linear in `(x, u)` (then the MPC needs no trust region). Default `false`.
    fn is_linear(&self) -> bool {
        false
    }

    /// The continuous-time Jacobians `∂(f + g u)/∂x` into `a` (`n × n`) and `∂(f + g u)/∂u = g(x)`
    /// into `b` (`n × m`) at `(x, u)`. Returns `false` (and leaves both untouched) if the dynamics
    /// do not provide them; every model in this module does.
    fn vector_field_jacobians(
        &self,
        _x: &[f64],
        _u: &[f64],
        _a: &mut DMatrix<f64>,
        _b: &mut DMatrix<f64>,
    ) -> bool {
        false
    }
}

/// A model as the safety filter uses it: its [`Dynamics`], its [`StateSpace`] and the backup
/// policies it has.
pub trait Plant: Dynamics {
    /// A short name for messages and files.
    fn name(&self) -> &str;
    /// What the model is: state and input names, position and velocity.
    fn space(&self) -> &StateSpace;
    /// The braking policy of the safety backup, if the model has one (a task with an Always part
    /// needs it).
    fn braking(&self) -> Option<&dyn BrakingPolicy> {
        None
    }
    /// The go-to-goal policy of the feedback backup, if the model has one (needed only by an
    /// Eventually part whose backup is the feedback backup).
    fn goal(&self) -> Option<&dyn GoalPolicy> {
        None
    }

    /// State component names, e.g. `px, py, vx, vy`.
    fn state_names(&self) -> &[String] {
        self.space().state_names()
    }
    /// Input component names, e.g. `ax, ay`.
    fn input_names(&self) -> &[String] {
        self.space().input_names()
    }
    /// Indices of the position vector `p` in the state.
    fn position(&self) -> &[usize] {
        self.space().position()
    }
    /// Indices of the velocity vector `v`, where the model has one.
    fn velocity(&self) -> Option<&[usize]> {
        self.space().velocity()
    }
    /// State dimension `n`.
    fn state_dim(&self) -> usize {
        self.space().state_dim()
    }
    /// Input dimension `m`.
    fn input_dim(&self) -> usize {
        self.space().input_dim()
    }
}

/// A reference to any plant, sized, so that a generic `&P` (`P: ?Sized`) can be passed where
/// `&dyn Plant` is wanted: every method delegates.
pub(crate) struct PlantRef<'a, P: ?Sized>(pub &'a P);

impl<P: Plant + ?Sized> Dynamics for PlantRef<'_, P> {
    fn drift(&self, x: &[f64], out: &mut [f64]) {
        self.0.drift(x, out)
    }
    fn input_matrix(&self, x: &[f64], out: &mut DMatrix<f64>) {
        self.0.input_matrix(x, out)
    }
    fn vector_field(&self, x: &[f64], u: &[f64], out: &mut [f64]) {
        self.0.vector_field(x, u, out)
    }
    fn step(&self, x: &[f64], u: &[f64], dt: f64, out: &mut [f64]) {
        self.0.step(x, u, dt, out)
    }
    fn step_jacobians(
        &self,
        x: &[f64],
        u: &[f64],
        dt: f64,
        a: &mut DMatrix<f64>,
        b: &mut DMatrix<f64>,
    ) {
        self.0.step_jacobians(x, u, dt, a, b)
    }
    fn step_length_derivative(&self, x: &[f64], u: &[f64], dt: f64, out: &mut [f64]) {
        self.0.step_length_derivative(x, u, dt, out)
    }
    fn dims(&self) -> Option<(usize, usize)> {
        self.0.dims()
    }
    fn is_linear(&self) -> bool {
        self.0.is_linear()
    }
    fn vector_field_jacobians(
        &self,
        x: &[f64],
        u: &[f64],
        a: &mut DMatrix<f64>,
        b: &mut DMatrix<f64>,
    ) -> bool {
        self.0.vector_field_jacobians(x, u, a, b)
    }
}

impl<P: Plant + ?Sized> Plant for PlantRef<'_, P> {
    fn name(&self) -> &str {
        self.0.name()
    }
    fn space(&self) -> &StateSpace {
        self.0.space()
    }
    fn braking(&self) -> Option<&dyn BrakingPolicy> {
        self.0.braking()
    }
    fn goal(&self) -> Option<&dyn GoalPolicy> {
        self.0.goal()
    }
    fn state_names(&self) -> &[String] {
        self.0.state_names()
    }
    fn input_names(&self) -> &[String] {
        self.0.input_names()
    }
    fn position(&self) -> &[usize] {
        self.0.position()
    }
    fn velocity(&self) -> Option<&[usize]> {
        self.0.velocity()
    }
    fn state_dim(&self) -> usize {
        self.0.state_dim()
    }
    fn input_dim(&self) -> usize {
        self.0.input_dim()
    }
}

/// One classical Runge–Kutta step of `ẋ = f(x) + g(x) u` with `u` held; `work` needs `5n` entries.
pub fn rk4_step<P: Dynamics + ?Sized>(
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
