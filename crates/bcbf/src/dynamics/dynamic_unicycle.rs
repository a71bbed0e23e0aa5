//! The dynamic unicycle `ṗx = v cos θ`, `ṗy = v sin θ`, `θ̇ = ω`, `v̇ = a`: the forward speed is a
//! state and the inputs are the forward acceleration and the turn rate. A [`VectorField`] behind the
//! public [`Rk4`] adapter (exact dual-number Jacobians); [`DynamicUnicycle::model`] builds the model.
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
use super::{
    check_count, check_positive, goal_law, saturate, BrakingPolicy, Model, ParamError, Rk4,
    StateSpace, VectorField,
};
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

/// The dynamic unicycle's vector field: state `px, py` (m), `theta` (rad, from the x axis,
/// counter-clockwise), `v` (m/s, forward speed); input `a` (m/s², forward acceleration), `omega`
/// (rad/s, turn rate). The speed `v` is a scalar state, not a velocity vector, so the model's
/// [`velocity`](super::Plant::velocity) is `None` (a task can name the state `v`, but not the
/// vector `v`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DynamicUnicycle {
    /// The model parameters.
    pub params: DynamicUnicycleParams,
}

impl DynamicUnicycle {
    /// The dynamic unicycle as a model: its field behind [`Rk4`] with `params.substeps`
    /// substeps, and the braking and go-to-goal policies of the module docs.
    pub fn model(params: DynamicUnicycleParams) -> Result<Model<Rk4<DynamicUnicycle>>, ParamError> {
        params.validate()?;
        let space = StateSpace::new(&["px", "py", "theta", "v"], &["a", "omega"])?
            .with_position(&["px", "py"])?;
        let p = params.clone();
        let dynamics = Rk4::new(DynamicUnicycle { params }, p.substeps)?;
        Ok(Model::new("dynamic_unicycle", space, dynamics)?
            .with_braking(StraightStop { gain: p.brake_gain })
            .with_goal(goal_law(move |x: &[Dual64], goal, out| {
                let (ahead, turn) = goal_bearing(x[0], x[1], x[2], goal, p.goal_radius);
                out[0] = (ahead * p.goal_speed_gain - x[3]) * p.goal_accel_gain;
                out[1] = turn * p.goal_turn_gain;
            })))
    }
}

impl VectorField for DynamicUnicycle {
    fn state_dim(&self) -> usize {
        4
    }
    fn input_dim(&self) -> usize {
        2
    }
    fn eval<D: DualNum<Primitive = f64> + Copy>(&self, x: &[D], u: &[D], out: &mut [D]) {
        let (s, c) = x[2].sin_cos();
        out[0] = x[3] * c;
        out[1] = x[3] * s;
        out[2] = u[1];
        out[3] = u[0];
    }
}

/// The straight-line stop `a = clamp(−k_b v)`, `ω = clamp(0)`.
#[derive(Debug, Clone, Copy)]
struct StraightStop {
    gain: f64,
}

impl BrakingPolicy for StraightStop {
    fn braking_input(
        &self,
        x: &[f64],
        lower: &[f64],
        upper: &[f64],
        u: &mut [f64],
        jac: &mut DMatrix<f64>,
    ) {
        jac.fill(0.0);
        u[0] = -self.gain * x[3];
        u[1] = 0.0;
        jac[(0, 3)] = -self.gain;
        saturate(lower, upper, u, jac);
    }
}
