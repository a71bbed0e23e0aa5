//! The `d`-dimensional double integrator `ṗ = v`, `v̇ = u` with its exact zero-order-hold
//! discretization `p⁺ = p + Δ v + ½ Δ² u`, `v⁺ = v + Δ u`.
//!
//! Braking: `u = clamp(−k v)` per axis. Go-to-goal: the saturated PD law
//! `u = clamp(k_p (goal − p) − k_d v)` per axis, critically damped by default (`k_d = 2 √k_p`).

use super::{BrakingPolicy, Dynamics, GoalPolicy, Plant, StateSpace};
use nalgebra::DMatrix;

/// Double integrator in `dim` dimensions: state `[p, v]` (`px, py[, pz], vx, vy[, vz]`), input
/// `u = [ax, ay[, az]]`. The paper's Section V model is `DoubleIntegrator::planar()`.
#[derive(Debug, Clone)]
pub struct DoubleIntegrator {
    dim: usize,
    space: StateSpace,
    /// Gain `k` of the braking policy `u = clamp(−k v)` (1/s, default 5).
    pub brake_gain: f64,
    /// Position gain `k_p` of the go-to-goal policy `u = clamp(k_p (goal − p) − k_d v)` (1/s², default
    /// 4: natural frequency 2 rad/s).
    pub goal_kp: f64,
    /// Velocity gain `k_d` of the go-to-goal policy (1/s, default 4 = `2 √k_p`, critically damped).
    pub goal_kd: f64,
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
        let position: Vec<String> = axes.iter().map(|a| format!("p{a}")).collect();
        let velocity: Vec<String> = axes.iter().map(|a| format!("v{a}")).collect();
        let inputs: Vec<String> = axes.iter().map(|a| format!("a{a}")).collect();
        let states: Vec<&String> = position.iter().chain(&velocity).collect();
        let space = StateSpace::new(&states, &inputs)
            .and_then(|s| s.with_position(&position))
            .and_then(|s| s.with_velocity(&velocity))
            .expect("the double integrator's names are valid");
        DoubleIntegrator {
            dim,
            space,
            brake_gain: 5.0,
            goal_kp: 4.0,
            goal_kd: 4.0,
        }
    }

    /// Checks the gains (all positive); the error names the field (the `[model]` key).
    pub fn validate(&self) -> Result<(), super::ParamError> {
        super::check_positive("brake_gain", self.brake_gain)?;
        super::check_positive("goal_kp", self.goal_kp)?;
        super::check_positive("goal_kd", self.goal_kd)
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
    fn space(&self) -> &StateSpace {
        &self.space
    }
    fn braking(&self) -> Option<&dyn BrakingPolicy> {
        Some(self)
    }
    fn goal(&self) -> Option<&dyn GoalPolicy> {
        Some(self)
    }
}

impl Dynamics for DoubleIntegrator {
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

    fn is_linear(&self) -> bool {
        true
    }

    fn vector_field_jacobians(
        &self,
        _x: &[f64],
        _u: &[f64],
        a: &mut DMatrix<f64>,
        b: &mut DMatrix<f64>,
    ) -> bool {
        a.fill(0.0);
        for i in 0..self.dim {
            a[(i, self.dim + i)] = 1.0;
        }
        self.input_matrix(&[], b);
        true
    }

    fn dims(&self) -> Option<(usize, usize)> {
        Some((2 * self.dim, self.dim))
    }
}

impl GoalPolicy for DoubleIntegrator {
    fn goal_input(
        &self,
        x: &[f64],
        goal: &[f64],
        lower: &[f64],
        upper: &[f64],
        u: &mut [f64],
        jac: &mut DMatrix<f64>,
    ) {
        let d = self.dim;
        debug_assert_eq!(goal.len(), d);
        jac.fill(0.0);
        for i in 0..d {
            u[i] = self.goal_kp * (goal[i] - x[i]) - self.goal_kd * x[d + i];
            jac[(i, i)] = -self.goal_kp;
            jac[(i, d + i)] = -self.goal_kd;
        }
        super::saturate(lower, upper, u, jac);
    }
}

impl BrakingPolicy for DoubleIntegrator {
    fn braking_input(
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
