//! A robot that bcbf does not ship, written with the public API only: a unicycle whose forward
//! speed and turn rate are both states, driven by its forward acceleration `a` and its angular
//! acceleration `α`,
//!
//! `ṗx = v cos θ`, `ṗy = v sin θ`, `θ̇ = ω`, `v̇ = a`, `ω̇ = α`.
//!
//! The vector field is written once, generic over the scalar, and the [`Rk4`] adapter gives its
//! discretization and exact Jacobians; the braking policy (stop, and stop turning) is a law on
//! dual numbers, clamped to the input box by [`braking_law`]. The task — keep out of an obstacle
//! and the turn rate within ±2 rad/s, reach two targets in their windows — is text in the task
//! language, and the monitor judges the closed loop. `scenarios/custom_robot.toml` is the same
//! robot written in a scenario file.
//!
//! Run with `cargo run --release -p bcbf --example custom_robot`.

use bcbf::dynamics::{braking_law, DualNum, Model, ParamError, Rk4, StateSpace, VectorField};
use bcbf::filter::SafetyFilter;
use bcbf::settings::{InputBounds, Settings};

/// The robot's vector field: state `px, py, theta, v, omega`, input `a, alpha`.
struct Rover;

impl VectorField for Rover {
    fn state_dim(&self) -> usize {
        5
    }
    fn input_dim(&self) -> usize {
        2
    }
    fn eval<D: DualNum<Primitive = f64> + Copy>(&self, x: &[D], u: &[D], out: &mut [D]) {
        let (theta, v, omega) = (x[2], x[3], x[4]);
        out[0] = v * theta.cos();
        out[1] = v * theta.sin();
        out[2] = omega;
        out[3] = u[0];
        out[4] = u[1];
    }
}

/// The robot as a model: its names, its position `p = (px, py)`, RK4 with one substep per
/// control step, and a braking policy `a = −2 v`, `α = −4 ω`.
fn rover() -> Result<Model<Rk4<Rover>>, ParamError> {
    let space = StateSpace::new(&["px", "py", "theta", "v", "omega"], &["a", "alpha"])?
        .with_position(&["px", "py"])?;
    Ok(
        Model::new("rover", space, Rk4::new(Rover, 1)?)?.with_braking(braking_law(|x, u| {
            u[0] = x[3] * -2.0;
            u[1] = x[4] * -4.0;
        })),
    )
}

const TASK: &str = "
let obstacle = norm(p - [5, 2])^2 >= 1.5^2;
let turning = omega <= 2 & omega >= -2;
G[0, 6] (obstacle & turning) & F[0.2, 3] (norm(p - [2, 4])^2 <= 1) & F[3.2, 6] (norm(p - [6, 5])^2 <= 1)
";

/// The reference: speed up to 1.5 m/s and turn towards (8, 3), a line through the obstacle.
fn reference(_t: f64, x: &[f64], u: &mut [f64]) {
    let (ex, ey) = (8.0 - x[0], 3.0 - x[1]);
    let bearing = (ey * x[2].cos() - ex * x[2].sin()) / ex.hypot(ey);
    u[0] = 2.0 * (1.5 - x[3]);
    u[1] = 4.0 * (2.0 * bearing - x[4]);
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let plant = rover()?;
    let task = bcbf::lang::parse_task(TASK, &bcbf::scenario::model_variables(&plant))?;
    let bounds = InputBounds {
        lower: vec![-4.0, -6.0],
        upper: vec![4.0, 6.0],
    };
    let mut filter = SafetyFilter::new(&plant, task.clone(), Settings::defaults(2), bounds)?;
    let run = bcbf::sim::simulate(&plant, &mut filter, &reference, &[0.0; 5], 6.0)?;
    let verdict = bcbf::monitor::evaluate(&task, &run.sample_times, &run.samples)?;

    let outcome = if verdict.satisfied {
        "satisfied"
    } else {
        "VIOLATED"
    };
    println!("{outcome} (robustness {:.4})", verdict.robustness);
    for part in &verdict.parts {
        let detail = match (part.reach_time, part.min_h) {
            (Some(t), _) => format!("target reached at t = {t:.3} s"),
            (None, Some(h)) => format!("kept, min h = {h:.4}"),
            (None, None) => "target not reached".to_string(),
        };
        println!(
            "  part {}: {detail} (robustness {:.4})",
            part.part + 1,
            part.robustness
        );
    }
    println!("fallback events: {}", run.fallbacks.total());
    Ok(())
}
