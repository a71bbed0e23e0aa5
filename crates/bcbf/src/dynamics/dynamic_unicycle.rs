//! The dynamic unicycle `ṗx = v cos θ`, `ṗy = v sin θ`, `θ̇ = ω`, `v̇ = a`: the forward speed is a
//! state and the inputs are the forward acceleration and the turn rate. Discretized by RK4
//! ([`rk4_field_step`](super::rk4_field_step)) with exact
//! dual-number Jacobians (one vector-dual pass,
//! [`rk4_field_jacobians_vec`](super::rk4_field_jacobians_vec)).
//!
//! Braking: `a = clamp(−k_b v)`, `ω = clamp(0)` — a straight-line stop; the speed decays
//! exponentially (linearly while `a` saturates). Kinks only where `a` saturates.
//!
//! Go-to-goal: the kinematic unicycle's law ([`Unicycle`](super::Unicycle)) gives a desired speed
//! `v_d = k_v e_f` (`e_f` the distance to the goal ahead of the robot) and the turn rate; a speed loop
//! tracks it:
//!
//! `a = clamp(k_a (k_v e_f − v))`, `ω = clamp(k_ω α ρ² / (ρ² + r²))`, with `α = atan2(e_l, e_f)` the
//! bearing of the goal and `ρ` its distance; the turn fades out within the goal radius `r`.
//!
//! Non-smooth, as for the kinematic unicycle: only the half-line straight behind the robot, where
//! `α` jumps between `±π` (at the goal itself `ω` is continuous with a zero derivative).

use super::unicycle::goal_bearing;
use super::{check_count, check_positive, clamped_policy, saturate, DualField, ParamError, Plant};
use nalgebra::DMatrix;
use num_dual::{Dual64, DualNum};

/// Parameters of the dynamic unicycle (scenario keys in `[model]` with the same names).
#[derive(Debug, Clone, PartialEq)]
pub struct DynamicUnicycleParams {
    /// RK4 substeps per step `Δ` (default 1).
    pub substeps: usize,
    /// Braking gain `k_b` in `a = −k_b v` (1/s, default 2).
    pub brake_gain: f64,
    /// Go-to-goal speed gain `k_v` in the desired speed `v_d = k_v e_f` (1/s, default 1).
    pub goal_speed_gain: f64,
    /// Go-to-goal speed-loop gain `k_a` in `a = k_a (v_d − v)` (1/s, default 3).
    pub goal_accel_gain: f64,
    /// Go-to-goal turn gain `k_ω` in `ω = k_ω α ρ² / (ρ² + r²)` (1/s, default 3; keep it above
    /// `goal_speed_gain`).
    pub goal_turn_gain: f64,
    /// Radius `r` inside which the go-to-goal turn rate fades out, `ω = k_ω α ρ² / (ρ² + r²)` with
    /// `ρ` the distance to the goal, so the robot does not spin on the goal where the bearing `α` is
    /// undefined (m, default 0.05).
    pub goal_radius: f64,
}

impl Default for DynamicUnicycleParams {
    fn default() -> Self {
        DynamicUnicycleParams {
            substeps: 1,
            brake_gain: 2.0,
            goal_speed_gain: 1.0,
            goal_accel_gain: 3.0,
            goal_turn_gain: 3.0,
            goal_radius: 0.05,
        }
    }
}

impl DynamicUnicycleParams {
    /// Checks every parameter's range.
    pub fn validate(&self) -> Result<(), ParamError> {
        check_count("substeps", self.substeps)?;
        check_positive("brake_gain", self.brake_gain)?;
        check_positive("goal_speed_gain", self.goal_speed_gain)?;
        check_positive("goal_accel_gain", self.goal_accel_gain)?;
        check_positive("goal_turn_gain", self.goal_turn_gain)?;
        check_positive("goal_radius", self.goal_radius)
    }
}

/// Dynamic unicycle: state `px, py` (m), `theta` (rad, from the x axis, counter-clockwise), `v` (m/s,
/// forward speed); input `a` (m/s², forward acceleration), `omega` (rad/s, turn rate). The speed `v`
/// is a scalar state, not a velocity vector, so [`velocity`](Plant::velocity) is `None` (a task can
/// name the state `v`, but not the vector `v`).
#[derive(Debug, Clone)]
pub struct DynamicUnicycle {
    state_names: Vec<String>,
    input_names: Vec<String>,
    position: Vec<usize>,
    /// The model parameters.
    pub params: DynamicUnicycleParams,
}

impl DynamicUnicycle {
    /// A dynamic unicycle with the given parameters.
    pub fn new(params: DynamicUnicycleParams) -> Self {
        DynamicUnicycle {
            state_names: ["px", "py", "theta", "v"].map(String::from).to_vec(),
            input_names: ["a", "omega"].map(String::from).to_vec(),
            position: vec![0, 1],
            params,
        }
    }
}

impl Default for DynamicUnicycle {
    fn default() -> Self {
        Self::new(DynamicUnicycleParams::default())
    }
}

impl DualField for DynamicUnicycle {
    fn field_state_dim(&self) -> usize {
        4
    }
    fn field_input_dim(&self) -> usize {
        2
    }
    fn field<D: DualNum<Primitive = f64> + Copy>(&self, x: &[D], u: &[D], out: &mut [D]) {
        let (s, c) = x[2].sin_cos();
        out[0] = x[3] * c;
        out[1] = x[3] * s;
        out[2] = u[1];
        out[3] = u[0];
    }
}

impl Plant for DynamicUnicycle {
    fn name(&self) -> &str {
        "dynamic_unicycle"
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
        None
    }
    super::dual_rk4::rk4_plant_methods!(6);

    fn braking_policy(
        &self,
        x: &[f64],
        lower: &[f64],
        upper: &[f64],
        u: &mut [f64],
        jac: &mut DMatrix<f64>,
    ) {
        jac.fill(0.0);
        u[0] = -self.params.brake_gain * x[3];
        u[1] = 0.0;
        jac[(0, 3)] = -self.params.brake_gain;
        saturate(lower, upper, u, jac);
    }

    fn goal_policy(
        &self,
        x: &[f64],
        goal: &[f64],
        lower: &[f64],
        upper: &[f64],
        u: &mut [f64],
        jac: &mut DMatrix<f64>,
    ) -> bool {
        debug_assert_eq!(goal.len(), 2);
        let p = &self.params;
        clamped_policy(x, lower, upper, u, jac, |xd: &[Dual64], out| {
            let (ahead, turn) = goal_bearing(xd[0], xd[1], xd[2], goal, p.goal_radius);
            out[0] = (ahead * p.goal_speed_gain - xd[3]) * p.goal_accel_gain;
            out[1] = turn * p.goal_turn_gain;
        });
        true
    }
}
