//! The planar quadrotor (a vertical-plane bicopter) with the two rotor thrusts as inputs:
//!
//! `ṗx = vx`, `ṗz = vz`, `θ̇ = ω`,
//! `v̇x = −(t1 + t2) sin θ / m`, `v̇z = (t1 + t2) cos θ / m − g`, `ω̇ = (t2 − t1) l / I`.
//!
//! Sign convention: `x` to the right, `z` up, `θ` counter-clockwise in that plane (so a positive
//! tilt points the thrust towards −x); rotor 1 sits at `−l` (left), rotor 2 at `+l` (right) along
//! the body axis, so `t2 > t1` turns the vehicle counter-clockwise. A [`VectorField`] behind the
//! public [`Rk4`] adapter (default 2 substeps per step, exact dual-number Jacobians);
//! [`PlanarQuadrotor::model`] builds the model.
//!
//! Braking and go-to-goal share one saturated cascade: a desired acceleration `(a_x, a_z)` becomes
//! a desired tilt `θ_d = −θ_max tanh(a_x / (g θ_max))` (≈ `−a_x / g` for small tilts, never beyond
//! `θ_max`), a total thrust `T = m (g + a_z)` and an attitude PD `θ̈_d = k_θ (θ_d − θ) − k_ω ω`
//! realised by the thrust difference `t2 − t1 = I θ̈_d / l`; then each thrust is clamped to its box:
//!
//! `t1 = clamp(T/2 − I θ̈_d / (2l))`, `t2 = clamp(T/2 + I θ̈_d / (2l))`.
//!
//! Braking (hover in place): `a = −k_b v`. Go-to-goal: `a = k_p (goal − p) − k_d v`. Both are smooth
//! except where a thrust saturates. The attitude error is not wrapped: the laws level the vehicle
//! to `θ = 0`, not to the nearest multiple of `2π`.

use super::{
    braking_law, check_count, check_positive, goal_law, Model, ParamError, Rk4, StateSpace,
    VectorField,
};
use num_dual::{Dual64, DualNum};

/// Parameters of the planar quadrotor (scenario keys in `[model]` with the same names). The
/// defaults describe a 0.5 kg vehicle with 15 cm arms; hover needs `m g / 2 ≈ 2.45 N` per rotor, so
/// thrust bounds of about `[0, 5]` N per rotor suit it.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanarQuadrotorParams {
    /// Mass `m` (kg, default 0.5).
    pub mass: f64,
    /// Moment of inertia `I` about the axis normal to the plane (kg·m², default 0.005).
    pub inertia: f64,
    /// Arm length `l`, rotor to centre (m, default 0.15).
    pub arm: f64,
    /// Gravitational acceleration `g` (m/s², default 9.81).
    pub gravity: f64,
    /// RK4 substeps per step `Δ` (default 2).
    pub substeps: usize,
    /// Braking gain `k_b` in the desired acceleration `a = −k_b v` (1/s, default 2).
    pub brake_gain: f64,
    /// Attitude gain `k_θ` (1/s², default 36: 6 rad/s).
    pub attitude_kp: f64,
    /// Attitude rate gain `k_ω` (1/s, default 12 = `2 √k_θ`, critically damped).
    pub attitude_kd: f64,
    /// Largest commanded tilt `θ_max` (rad, default 0.5).
    pub max_tilt: f64,
    /// Go-to-goal position gain `k_p` (1/s², default 2.25: 1.5 rad/s).
    pub goal_kp: f64,
    /// Go-to-goal velocity gain `k_d` (1/s, default 3 = `2 √k_p`, critically damped).
    pub goal_kd: f64,
}

impl Default for PlanarQuadrotorParams {
    fn default() -> Self {
        PlanarQuadrotorParams {
            mass: 0.5,
            inertia: 0.005,
            arm: 0.15,
            gravity: 9.81,
            substeps: 2,
            brake_gain: 2.0,
            attitude_kp: 36.0,
            attitude_kd: 12.0,
            max_tilt: 0.5,
            goal_kp: 2.25,
            goal_kd: 3.0,
        }
    }
}

impl PlanarQuadrotorParams {
    /// Checks every parameter's range (all positive, `max_tilt < π/2`).
    pub fn validate(&self) -> Result<(), ParamError> {
        check_positive("mass", self.mass)?;
        check_positive("inertia", self.inertia)?;
        check_positive("arm", self.arm)?;
        check_positive("gravity", self.gravity)?;
        check_count("substeps", self.substeps)?;
        check_positive("brake_gain", self.brake_gain)?;
        check_positive("attitude_kp", self.attitude_kp)?;
        check_positive("attitude_kd", self.attitude_kd)?;
        check_positive("max_tilt", self.max_tilt)?;
        if self.max_tilt >= std::f64::consts::FRAC_PI_2 {
            return Err(ParamError::new(
                "max_tilt",
                format!("must be below π/2, got {}", self.max_tilt),
            ));
        }
        check_positive("goal_kp", self.goal_kp)?;
        check_positive("goal_kd", self.goal_kd)
    }
}

/// The planar quadrotor's vector field: state `px, pz` (m), `theta` (rad), `vx, vz` (m/s),
/// `omega` (rad/s); input the rotor thrusts `t1, t2` (N). Position `p = (px, pz)`, velocity
/// `v = (vx, vz)`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PlanarQuadrotor {
    /// The model parameters.
    pub params: PlanarQuadrotorParams,
}

impl PlanarQuadrotor {
    /// The planar quadrotor as a model: its field behind [`Rk4`] with `params.substeps`
    /// substeps, and the braking (hover) and go-to-goal policies of the module docs.
    pub fn model(params: PlanarQuadrotorParams) -> Result<Model<Rk4<PlanarQuadrotor>>, ParamError> {
        params.validate()?;
        let space = StateSpace::new(&["px", "pz", "theta", "vx", "vz", "omega"], &["t1", "t2"])?
            .with_position(&["px", "pz"])?
            .with_velocity(&["vx", "vz"])?;
        let (brake, goal) = (params.clone(), params.clone());
        let substeps = params.substeps;
        let dynamics = Rk4::new(PlanarQuadrotor { params }, substeps)?;
        Ok(Model::new("planar_quadrotor", space, dynamics)?
            .with_braking(braking_law(move |x: &[Dual64], out| {
                let k = brake.brake_gain;
                stabilizer(&brake, x, -x[3] * k, -x[4] * k, out);
            }))
            .with_goal(goal_law(move |x: &[Dual64], target, out| {
                let (kp, kd) = (goal.goal_kp, goal.goal_kd);
                let ax = (-x[0] + target[0]) * kp - x[3] * kd;
                let az = (-x[1] + target[1]) * kp - x[4] * kd;
                stabilizer(&goal, x, ax, az, out);
            })))
    }

    /// The thrust per rotor that holds the vehicle level in hover, `m g / 2` (N).
    pub fn hover_thrust(&self) -> f64 {
        0.5 * self.params.mass * self.params.gravity
    }
}

/// The unsaturated cascade: rotor thrusts that realise the desired acceleration `(ax, az)`.
fn stabilizer<D: DualNum<Primitive = f64> + Copy>(
    p: &PlanarQuadrotorParams,
    x: &[D],
    ax: D,
    az: D,
    out: &mut [D],
) {
    let tilt = -(ax / (p.gravity * p.max_tilt)).tanh() * p.max_tilt;
    let thrust = (az + p.gravity) * p.mass;
    let angular_accel = (tilt - x[2]) * p.attitude_kp - x[5] * p.attitude_kd;
    let half_difference = angular_accel * (0.5 * p.inertia / p.arm);
    out[0] = thrust * 0.5 - half_difference;
    out[1] = thrust * 0.5 + half_difference;
}

impl VectorField for PlanarQuadrotor {
    fn state_dim(&self) -> usize {
        6
    }
    fn input_dim(&self) -> usize {
        2
    }
    fn eval<D: DualNum<Primitive = f64> + Copy>(&self, x: &[D], u: &[D], out: &mut [D]) {
        let p = &self.params;
        let (s, c) = x[2].sin_cos();
        let thrust = u[0] + u[1];
        out[0] = x[3];
        out[1] = x[4];
        out[2] = x[5];
        out[3] = -thrust * s / p.mass;
        out[4] = thrust * c / p.mass - p.gravity;
        out[5] = (u[1] - u[0]) * (p.arm / p.inertia);
    }
}
