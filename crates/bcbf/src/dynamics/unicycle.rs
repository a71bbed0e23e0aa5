//! The kinematic unicycle `ṗx = v cos θ`, `ṗy = v sin θ`, `θ̇ = ω`: the inputs are the forward
//! speed and the turn rate. A [`VectorField`] behind the public [`Rk4`] adapter (exact dual-number
//! Jacobians), as a user's own model would be; [`Unicycle::model`] builds the model.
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

use super::policy::StopAtOnce;
use super::{
    check_count, check_positive, goal_law, Model, ParamError, Rk4, StateSpace, VectorField,
};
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

/// The kinematic unicycle's vector field: state `px, py` (m), `theta` (rad, from the x axis,
/// counter-clockwise); input `v` (m/s, forward speed), `omega` (rad/s, turn rate). There is no
/// velocity vector in the state, so the model's [`velocity`](super::Plant::velocity) is `None`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Unicycle {
    /// The model parameters.
    pub params: UnicycleParams,
}

impl Unicycle {
    /// The kinematic unicycle as a model: its field behind [`Rk4`] with `params.substeps`
    /// substeps, the braking policy `u = clamp(0)` and the go-to-goal policy of the module docs.
    pub fn model(params: UnicycleParams) -> Result<Model<Rk4<Unicycle>>, ParamError> {
        params.validate()?;
        let space = StateSpace::new(&["px", "py", "theta"], &["v", "omega"])?
            .with_position(&["px", "py"])?;
        let (speed, turn, radius) = (
            params.goal_speed_gain,
            params.goal_turn_gain,
            params.goal_radius,
        );
        let substeps = params.substeps;
        let dynamics = Rk4::new(Unicycle { params }, substeps)?;
        Ok(Model::new("unicycle", space, dynamics)?
            .with_braking(StopAtOnce)
            .with_goal(goal_law(move |x: &[Dual64], goal, out| {
                let (ahead, bearing) = goal_bearing(x[0], x[1], x[2], goal, radius);
                out[0] = ahead * speed;
                out[1] = bearing * turn;
            })))
    }
}

impl VectorField for Unicycle {
    fn state_dim(&self) -> usize {
        3
    }
    fn input_dim(&self) -> usize {
        2
    }
    fn eval<D: DualNum<Primitive = f64> + Copy>(&self, x: &[D], u: &[D], out: &mut [D]) {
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
