//! The kinematic unicycle `ṗx = v cos θ`, `ṗy = v sin θ`, `θ̇ = ω`: the inputs are the forward
//! speed and the turn rate. Discretized by RK4 ([`rk4_field_step`](super::rk4_field_step)) with exact
//! dual-number Jacobians (one vector-dual pass,
//! [`rk4_field_jacobians_vec`](super::rk4_field_jacobians_vec)).
//!
//! Braking: `u = clamp(0)` — the robot stops as soon as the input is zero.
//!
//! Go-to-goal, in the body frame: with `e = goal − p` seen from the robot, `e_f = cos θ e_x + sin θ e_y`
//! (ahead), `e_l = −sin θ e_x + cos θ e_y` (to the left) and the bearing `α = atan2(e_l, e_f)`,
//!
//! `v = clamp(k_v e_f)` (`= k_v ρ cos α`, `ρ = ‖e‖`), `ω = clamp(k_ω α ρ² / (ρ² + r²))`.
//!
//! Away from the goal (`ρ ≫ r`) and with `k_ω > k_v` the bearing decays
//! (`α̇ = k_v sin α cos α − k_ω α` while unsaturated) and the distance never grows
//! (`ρ̇ = −k_v ρ cos² α`); a negative `v` (reversing) is used only if the input box allows it,
//! otherwise the robot turns on the spot first. Within the goal radius `r` the turn fades out, so
//! the robot does not spin on the goal, where the bearing is undefined; `ω` is continuous there
//! with a zero derivative at the goal itself. The one non-smooth set is the half-line straight
//! behind the robot (`e_f < 0`, `e_l = 0`), where `α` jumps between `±π`; elsewhere the Jacobian is
//! exact.

use super::{check_count, check_positive, clamped_policy, saturate, DualField, ParamError, Plant};
use nalgebra::DMatrix;
use num_dual::{Dual64, DualNum};

/// Parameters of the kinematic unicycle (scenario keys in `[model]` with the same names).
#[derive(Debug, Clone, PartialEq)]
pub struct UnicycleParams {
    /// RK4 substeps per step `Δ` (default 1).
    pub substeps: usize,
    /// Go-to-goal speed gain `k_v` in `v = k_v e_f` (1/s, default 1).
    pub goal_speed_gain: f64,
    /// Go-to-goal turn gain `k_ω` in `ω = k_ω α ρ² / (ρ² + r²)` (1/s, default 3; keep it above
    /// `goal_speed_gain`).
    pub goal_turn_gain: f64,
    /// Radius `r` inside which the go-to-goal turn rate fades out, `ω = k_ω α ρ² / (ρ² + r²)` with
    /// `ρ` the distance to the goal, so the robot does not spin on the goal where the bearing `α` is
    /// undefined (m, default 0.05).
    pub goal_radius: f64,
}

impl Default for UnicycleParams {
    fn default() -> Self {
        UnicycleParams {
            substeps: 1,
            goal_speed_gain: 1.0,
            goal_turn_gain: 3.0,
            goal_radius: 0.05,
        }
    }
}

impl UnicycleParams {
    /// Checks every parameter's range.
    pub fn validate(&self) -> Result<(), ParamError> {
        check_count("substeps", self.substeps)?;
        check_positive("goal_speed_gain", self.goal_speed_gain)?;
        check_positive("goal_turn_gain", self.goal_turn_gain)?;
        check_positive("goal_radius", self.goal_radius)
    }
}

/// Kinematic unicycle: state `px, py` (m), `theta` (rad, from the x axis, counter-clockwise); input
/// `v` (m/s, forward speed), `omega` (rad/s, turn rate). There is no velocity vector in the state, so
/// [`velocity`](Plant::velocity) is `None`.
#[derive(Debug, Clone)]
pub struct Unicycle {
    state_names: Vec<String>,
    input_names: Vec<String>,
    position: Vec<usize>,
    /// The model parameters.
    pub params: UnicycleParams,
}

impl Unicycle {
    /// A kinematic unicycle with the given parameters.
    pub fn new(params: UnicycleParams) -> Self {
        Unicycle {
            state_names: ["px", "py", "theta"].map(String::from).to_vec(),
            input_names: ["v", "omega"].map(String::from).to_vec(),
            position: vec![0, 1],
            params,
        }
    }
}

impl Default for Unicycle {
    fn default() -> Self {
        Self::new(UnicycleParams::default())
    }
}

impl DualField for Unicycle {
    fn field_state_dim(&self) -> usize {
        3
    }
    fn field_input_dim(&self) -> usize {
        2
    }
    fn field<D: DualNum<Primitive = f64> + Copy>(&self, x: &[D], u: &[D], out: &mut [D]) {
        let (s, c) = x[2].sin_cos();
        out[0] = u[0] * c;
        out[1] = u[0] * s;
        out[2] = u[1];
    }
}

/// The goal seen from a robot at `(px, py)` with heading `theta`: the distance ahead `e_f` and the
/// faded bearing `α ρ² / (ρ² + r²)` (`α = atan2(e_l, e_f)`, `ρ` the distance, `r = radius`), which
/// tends to 0 at the goal, where `α` itself is undefined (exactly 0 there).
pub(crate) fn goal_bearing<D: DualNum<Primitive = f64> + Copy>(
    px: D,
    py: D,
    theta: D,
    goal: &[f64],
    radius: f64,
) -> (D, D) {
    let (ex, ey) = (-px + goal[0], -py + goal[1]);
    let (s, c) = theta.sin_cos();
    let ahead = c * ex + s * ey;
    let left = c * ey - s * ex;
    let distance_sq = ex * ex + ey * ey;
    if distance_sq.re() == 0.0 {
        return (ahead, D::zero());
    }
    let fade = distance_sq / (distance_sq + radius * radius);
    (ahead, left.atan2(ahead) * fade)
}

impl Plant for Unicycle {
    fn name(&self) -> &str {
        "unicycle"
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
    super::dual_rk4::rk4_plant_methods!(5);

    fn braking_policy(
        &self,
        _x: &[f64],
        lower: &[f64],
        upper: &[f64],
        u: &mut [f64],
        jac: &mut DMatrix<f64>,
    ) {
        u.fill(0.0);
        jac.fill(0.0);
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
            out[0] = ahead * p.goal_speed_gain;
            out[1] = turn * p.goal_turn_gain;
        });
        true
    }
}
