//! The `d`-dimensional double integrator `ṗ = v`, `v̇ = u` with its exact zero-order-hold
//! discretization `p⁺ = p + Δ v + ½ Δ² u`, `v⁺ = v + Δ u`.

use super::Plant;
use nalgebra::DMatrix;

/// Double integrator in `dim` dimensions: state `[p, v]` (`px, py[, pz], vx, vy[, vz]`), input
/// `u = [ax, ay[, az]]`. The paper's Section V model is `DoubleIntegrator::planar()`.
#[derive(Debug, Clone)]
pub struct DoubleIntegrator {
    dim: usize,
    state_names: Vec<String>,
    input_names: Vec<String>,
    position: Vec<usize>,
    velocity: Vec<usize>,
    /// Gain `k` of the braking policy `u = clamp(−k v)` (1/s).
    pub brake_gain: f64,
}

const AXES: [&str; 3] = ["x", "y", "z"];

impl DoubleIntegrator {
    /// A double integrator in 1, 2 or 3 dimensions.
    ///
    /// # Panics
    /// If `dim` is not 1, 2 or 3.
    pub fn new(dim: usize) -> Self {
        assert!(
            (1..=3).contains(&dim),
            "double integrator dimension must be 1, 2 or 3"
        );
        let axes = &AXES[..dim];
        let mut state_names: Vec<String> = axes.iter().map(|a| format!("p{a}")).collect();
        state_names.extend(axes.iter().map(|a| format!("v{a}")));
        DoubleIntegrator {
            dim,
            state_names,
            input_names: axes.iter().map(|a| format!("a{a}")).collect(),
            position: (0..dim).collect(),
            velocity: (dim..2 * dim).collect(),
            brake_gain: 5.0,
        }
    }

    /// The 2-D model of the paper, `x = [px, py, vx, vy]`, `u = [ax, ay]`.
    pub fn planar() -> Self {
        Self::new(2)
    }
}

impl Plant for DoubleIntegrator {
    fn name(&self) -> &str {
        match self.dim {
            1 => "double_integrator_1d",
            2 => "double_integrator_2d",
            _ => "double_integrator_3d",
        }
    }
    fn state_names(&self) -> &[String] {
        &self.state_names
    }
    fn input_names(&self) -> &[String] {
        &self.input_names
    }
    fn position(&self) -> &[usize] {
        &self.position
    }
    fn velocity(&self) -> Option<&[usize]> {
        Some(&self.velocity)
    }

    fn drift(&self, x: &[f64], out: &mut [f64]) {
        let d = self.dim;
        out[..d].copy_from_slice(&x[d..2 * d]);
        out[d..].iter_mut().for_each(|o| *o = 0.0);
    }

    fn input_matrix(&self, _x: &[f64], out: &mut DMatrix<f64>) {
        out.fill(0.0);
        for i in 0..self.dim {
            out[(self.dim + i, i)] = 1.0;
        }
    }

    fn vector_field(&self, x: &[f64], u: &[f64], out: &mut [f64]) {
        let d = self.dim;
        out[..d].copy_from_slice(&x[d..2 * d]);
        out[d..2 * d].copy_from_slice(&u[..d]);
    }

    fn step(&self, x: &[f64], u: &[f64], dt: f64, out: &mut [f64]) {
        let d = self.dim;
        for i in 0..d {
            out[i] = x[i] + dt * x[d + i] + 0.5 * dt * dt * u[i];
            out[d + i] = x[d + i] + dt * u[i];
        }
    }

    fn step_jacobians(
        &self,
        _x: &[f64],
        _u: &[f64],
        dt: f64,
        a: &mut DMatrix<f64>,
        b: &mut DMatrix<f64>,
    ) {
        let d = self.dim;
        a.fill_with_identity();
        b.fill(0.0);
        for i in 0..d {
            a[(i, d + i)] = dt;
            b[(i, i)] = 0.5 * dt * dt;
            b[(d + i, i)] = dt;
        }
    }

    fn braking_policy(
        &self,
        x: &[f64],
        lower: &[f64],
        upper: &[f64],
        u: &mut [f64],
        jac: &mut DMatrix<f64>,
    ) {
        let d = self.dim;
        jac.fill(0.0);
        for i in 0..d {
            let raw = -self.brake_gain * x[d + i];
            u[i] = raw.clamp(lower[i], upper[i]);
            if raw > lower[i] && raw < upper[i] {
                jac[(i, d + i)] = -self.brake_gain;
            }
        }
    }
}
