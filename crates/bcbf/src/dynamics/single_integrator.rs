//! The planar single integrator `ṗ = u`: the input is the velocity. Its step `p⁺ = p + Δ u` is
//! exact.
//!
//! Braking: `u = clamp(0)` — the robot is at rest as soon as the input is zero (the clamp only
//! matters for an input box that excludes 0). Go-to-goal: the saturated proportional law
//! `u = clamp(k_p (goal − p))` per axis.

use super::policy::StopAtOnce;
use super::{saturate, BrakingPolicy, Dynamics, GoalPolicy, Plant, StateSpace};
use nalgebra::DMatrix;

/// Single integrator in the plane: state `px, py` (m), input `vx, vy` (m/s). Position is the whole
/// state; there is no velocity state, so [`velocity`](super::Plant::velocity) is `None` (the input is the
/// velocity).
#[derive(Debug, Clone)]
pub struct SingleIntegrator {
    space: StateSpace,
    /// Gain `k_p` of the go-to-goal policy `u = clamp(k_p (goal − p))` (1/s, default 2: the distance
    /// halves every 0.35 s until the input saturates).
    pub goal_kp: f64,
}

impl SingleIntegrator {
    /// The planar single integrator with the default goal gain.
    pub fn new() -> Self {
        SingleIntegrator {
            space: StateSpace::new(&["px", "py"], &["vx", "vy"])
                .and_then(|s| s.with_position(&["px", "py"]))
                .expect("the single integrator's names are valid"),
            goal_kp: 2.0,
        }
    }

    /// Checks the gain (positive); the error names the field (the `[model]` key).
    pub fn validate(&self) -> Result<(), super::ParamError> {
        super::check_positive("goal_kp", self.goal_kp)
    }
}

impl Default for SingleIntegrator {
    fn default() -> Self {
        Self::new()
    }
}

impl Plant for SingleIntegrator {
    fn name(&self) -> &str {
        "single_integrator_2d"
    }
    fn space(&self) -> &StateSpace {
        &self.space
    }
    fn braking(&self) -> Option<&dyn BrakingPolicy> {
        Some(&StopAtOnce)
    }
    fn goal(&self) -> Option<&dyn GoalPolicy> {
        Some(self)
    }
}

impl Dynamics for SingleIntegrator {
    fn dims(&self) -> Option<(usize, usize)> {
        Some((2, 2))
    }
    fn is_linear(&self) -> bool {
        true
    }

    fn drift(&self, _x: &[f64], out: &mut [f64]) {
        out.fill(0.0);
    }

    fn input_matrix(&self, _x: &[f64], out: &mut DMatrix<f64>) {
        out.fill_with_identity();
    }

    fn vector_field(&self, _x: &[f64], u: &[f64], out: &mut [f64]) {
        out.copy_from_slice(u);
    }

    fn vector_field_jacobians(
        &self,
        _x: &[f64],
        _u: &[f64],
        a: &mut DMatrix<f64>,
        b: &mut DMatrix<f64>,
    ) -> bool {
        a.fill(0.0);
        b.fill_with_identity();
        true
    }

    fn step(&self, x: &[f64], u: &[f64], dt: f64, out: &mut [f64]) {
        for i in 0..2 {
            out[i] = x[i] + dt * u[i];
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
        a.fill_with_identity();
        b.fill_with_identity();
        *b *= dt;
    }
}

impl GoalPolicy for SingleIntegrator {
    fn goal_input(
        &self,
        x: &[f64],
        goal: &[f64],
        lower: &[f64],
        upper: &[f64],
        u: &mut [f64],
        jac: &mut DMatrix<f64>,
    ) {
        debug_assert_eq!(goal.len(), 2);
        jac.fill(0.0);
        for i in 0..2 {
            u[i] = self.goal_kp * (goal[i] - x[i]);
            jac[(i, i)] = -self.goal_kp;
        }
        saturate(lower, upper, u, jac);
    }
}
