//! Control-affine plants `ẋ = f(x) + g(x) u` (1) and their discretizations.
//!
//! A [`Plant`] gives `f`, `g`, a one-step map `x⁺ = F_Δ(x, u)` with exact Jacobians (for the MPC
//! backup and the sensitivity recursion, docs/method.md), and a braking policy for the safety backup
//! (docs/method.md). Plants without an exact discretization use [`rk4_step`].

mod double_integrator;

pub use double_integrator::DoubleIntegrator;

use nalgebra::DMatrix;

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
