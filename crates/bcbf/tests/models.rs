//! Users' own models (docs/models.md, "Your own model"): a shipped model re-implemented through the
//! public API gives the built-in's closed loop; a user model's derivatives equal finite
//! differences; models written as expressions in a scenario file reproduce the built-ins' runs;
//! and a bad model description is an error that names the key, the element and the place.

use bcbf::dynamics::{
    braking_law, goal_law, Dual64, DualNum, Dynamics, Model, ParamError, Plant, Rk4, StateSpace,
    VectorField,
};
use bcbf::monitor;
use bcbf::scenario::Scenario;
use nalgebra::DMatrix;
use std::path::Path;

fn shipped(file: &str) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../scenarios")
        .join(file);
    std::fs::read_to_string(path).unwrap()
}

fn load(text: &str, overrides: &[&str]) -> Scenario {
    Scenario::from_toml(text, "test.toml", overrides).unwrap()
}

fn load_err(text: &str) -> String {
    Scenario::from_toml::<&str>(text, "m.toml", &[])
        .unwrap_err()
        .to_string()
}

/// The kinematic unicycle as a user would write it, knowing only its equations and the go-to-goal
/// law of docs/models.md.
struct MyUnicycle;

impl VectorField for MyUnicycle {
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

fn my_unicycle() -> Result<Model<Rk4<MyUnicycle>>, ParamError> {
    let space =
        StateSpace::new(&["px", "py", "theta"], &["v", "omega"])?.with_position(&["px", "py"])?;
    Ok(Model::new("my_unicycle", space, Rk4::new(MyUnicycle, 1)?)?
        .with_braking(braking_law(|_, u| u.fill(Dual64::from_re(0.0))))
        .with_goal(goal_law(|x, goal, u| {
            let (ex, ey) = (-x[0] + goal[0], -x[1] + goal[1]);
            let (s, c) = x[2].sin_cos();
            let (ahead, left) = (c * ex + s * ey, c * ey - s * ex);
            let d2 = ex * ex + ey * ey;
            u[0] = ahead;
            u[1] = if d2.re == 0.0 {
                Dual64::from_re(0.0)
            } else {
                left.atan2(ahead) * (d2 / (d2 + 0.05 * 0.05)) * 3.0
            };
        })))
}

/// Runs `scenario` with `plant` in place of its own model; the trajectory (row-major states at the
/// control instants) and the verdict.
fn closed_loop<P: Plant + ?Sized>(scenario: &Scenario, plant: &P) -> (Vec<f64>, monitor::Verdict) {
    let mut filter = bcbf::filter::SafetyFilter::new(
        plant,
        scenario.task.clone(),
        scenario.settings.clone(),
        scenario.bounds.clone(),
    )
    .unwrap();
    let run = bcbf::sim::simulate(
        plant,
        &mut filter,
        &scenario.reference,
        &scenario.initial_state,
        scenario.duration,
    )
    .unwrap();
    let verdict = monitor::evaluate(&scenario.task, &run.sample_times, &run.samples).unwrap();
    let states = run.steps.iter().flat_map(|s| s.x.clone()).collect();
    (states, verdict)
}

fn max_difference(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// The unicycle scenario with the user's unicycle (public adapter, own policies) gives the
/// built-in's closed loop, and so does its feedback-backup variant, which uses the goal law.
#[test]
fn a_shipped_model_through_the_public_adapter_gives_the_same_closed_loop() {
    let user = my_unicycle().unwrap();
    for overrides in [&[][..], &["controller.feedback_parts=[2, 3]"][..]] {
        let scenario = load(&shipped("unicycle.toml"), overrides);
        let (built_in, v1) = closed_loop(&scenario, scenario.plant.as_ref());
        let (mine, v2) = closed_loop(&scenario, &user);
        let diff = max_difference(&built_in, &mine);
        assert!(
            diff <= 1e-12,
            "{overrides:?}: trajectories differ by {diff}"
        );
        assert_eq!(v1.satisfied, v2.satisfied);
        assert!((v1.robustness - v2.robustness).abs() <= 1e-12);
    }
}

/// A kinematic bicycle (steering angle a state), as in `examples/custom_robot.rs`.
#[derive(Debug)]
struct Bicycle;

impl VectorField for Bicycle {
    fn state_dim(&self) -> usize {
        5
    }
    fn input_dim(&self) -> usize {
        2
    }
    fn eval<D: DualNum<Primitive = f64> + Copy>(&self, x: &[D], u: &[D], out: &mut [D]) {
        out[0] = x[3] * x[2].cos();
        out[1] = x[3] * x[2].sin();
        out[2] = x[3] * x[4].tan() / 0.5;
        out[3] = u[0];
        out[4] = u[1];
    }
}

fn bicycle() -> Model<Rk4<Bicycle>> {
    let space = StateSpace::new(&["px", "py", "theta", "v", "delta"], &["a", "sigma"])
        .and_then(|s| s.with_position(&["px", "py"]))
        .unwrap();
    Model::new("bicycle", space, Rk4::new(Bicycle, 3).unwrap())
        .unwrap()
        .with_braking(braking_law(|x, u| {
            u[0] = x[3] * -2.0 + x[4] * x[4];
            u[1] = x[4] * -4.0;
        }))
}

/// Central difference of `map` at `z` in direction `j`.
fn central(map: &dyn Fn(&[f64]) -> Vec<f64>, z: &[f64], j: usize, h: f64) -> Vec<f64> {
    let (mut lo, mut hi) = (z.to_vec(), z.to_vec());
    lo[j] -= h;
    hi[j] += h;
    let (a, b) = (map(&lo), map(&hi));
    a.iter().zip(&b).map(|(a, b)| (b - a) / (2.0 * h)).collect()
}

/// Asserts that column `j` of `exact` equals the central difference.
fn assert_column(exact: &DMatrix<f64>, j: usize, fd: &[f64], what: &str) {
    for (i, d) in fd.iter().enumerate() {
        let e = exact[(i, j)];
        assert!(
            (e - d).abs() <= 1e-6 * (1.0 + e.abs()),
            "{what}: entry ({i}, {j}) exact {e}, finite difference {d}"
        );
    }
}

/// Every derivative the filter uses of a user model — the step's Jacobians, the continuous
/// Jacobians, `∂F/∂Δ`, `g` and the braking policy's Jacobian — equals a central difference.
#[test]
fn a_user_models_derivatives_match_finite_differences() {
    let p = bicycle();
    let (n, m, dt, h) = (5, 2, 0.05, 1e-6);
    let states = [
        [0.3, -0.2, 0.7, 1.2, 0.3],
        [-1.0, 2.0, -2.5, 0.4, -0.3],
        [0.0, 0.0, 0.0, 0.0, 0.0],
    ];
    let u = [0.7, -0.3];
    for x in states {
        let (mut a, mut b) = (DMatrix::zeros(n, n), DMatrix::zeros(n, m));
        p.step_jacobians(&x, &u, dt, &mut a, &mut b);
        let step = |xu: &[f64]| {
            let mut out = vec![0.0; n];
            p.step(&xu[..n], &xu[n..], dt, &mut out);
            out
        };
        let (mut ac, mut bc) = (DMatrix::zeros(n, n), DMatrix::zeros(n, m));
        assert!(p.vector_field_jacobians(&x, &u, &mut ac, &mut bc));
        let field = |xu: &[f64]| {
            let mut out = vec![0.0; n];
            p.vector_field(&xu[..n], &xu[n..], &mut out);
            out
        };
        let xu: Vec<f64> = x.iter().chain(&u).copied().collect();
        for j in 0..n + m {
            let (exact, cont) = if j < n { (&a, &ac) } else { (&b, &bc) };
            let col = if j < n { j } else { j - n };
            assert_column(exact, col, &central(&step, &xu, j, h), "∂F_Δ");
            assert_column(cont, col, &central(&field, &xu, j, h), "∂(f + g u)");
        }
        let mut g = DMatrix::zeros(n, m);
        p.input_matrix(&x, &mut g);
        assert!((&g - &bc).amax() <= 1e-12, "g = ∂(f + g u)/∂u");
        let mut dstep = vec![0.0; n];
        p.step_length_derivative(&x, &u, dt, &mut dstep);
        let by_dt = |d: &[f64]| {
            let mut out = vec![0.0; n];
            p.step(&x, &u, d[0], &mut out);
            out
        };
        let fd = central(&by_dt, &[dt], 0, h);
        assert!(max_difference(&dstep, &fd) <= 1e-6, "∂F_Δ/∂Δ");
        let (lower, upper) = ([-4.0, -2.0], [4.0, 2.0]);
        let brake = p.braking().unwrap();
        let mut jac = DMatrix::zeros(m, n);
        let mut ub = [0.0; 2];
        brake.braking_input(&x, &lower, &upper, &mut ub, &mut jac);
        let policy = |xx: &[f64]| {
            let (mut uu, mut jj) = (vec![0.0; m], DMatrix::zeros(m, n));
            brake.braking_input(xx, &lower, &upper, &mut uu, &mut jj);
            uu
        };
        for j in 0..n {
            assert_column(&jac, j, &central(&policy, &x, j, h), "∂π_brake/∂x");
        }
    }
}

/// Names and shapes are checked where the model is put together.
#[test]
fn state_spaces_and_models_reject_bad_descriptions() {
    let err = |r: Result<StateSpace, ParamError>| r.unwrap_err().to_string();
    assert_eq!(
        err(StateSpace::new(&["x", "x"], &["u"])),
        "model.states: `x` is named twice"
    );
    assert_eq!(
        err(StateSpace::new(&["x", "u"], &["u"])),
        "model.inputs: `u` is named twice"
    );
    assert_eq!(
        err(StateSpace::new(&["x"], &["u"]).and_then(|s| s.with_position(&["y"]))),
        "model.position: `y` is not a state; the states are x"
    );
    assert_eq!(
        err(StateSpace::new(&["2x"], &["u"])),
        "model.states: `2x` is not a name (letters, digits and `_`, not starting with a digit)"
    );
    let space = StateSpace::new(&["x", "y"], &["u"])
        .and_then(|s| s.with_position(&["x"]))
        .unwrap();
    let wrong = Model::new("wrong", space, Rk4::new(Bicycle, 1).unwrap()).unwrap_err();
    assert_eq!(
        wrong.to_string(),
        "model.states: the dynamics have 5 states and 2 inputs, the state space names 2 states and 1 inputs"
    );
    assert_eq!(
        Rk4::new(Bicycle, 0).unwrap_err().to_string(),
        "model.substeps: must be between 1 and 1000, got 0"
    );
}

/// `shipped(file)` with its `[model]` table (up to the next table) replaced by `model`.
fn with_model(file: &str, model: &str) -> String {
    let text = shipped(file);
    let start = text.find("[model]").unwrap();
    let end = start + 1 + text[start + 1..].find("\n[").unwrap();
    format!("{}{model}\n{}", &text[..start], &text[end..])
}

const DOUBLE_INTEGRATOR: &str = r#"[model]
kind = "expression"
states = ["px", "py", "vx", "vy"]
inputs = ["ax", "ay"]
position = ["px", "py"]
velocity = ["vx", "vy"]
f = ["vx", "vy", "0", "0"]
g = [["0", "0"], ["0", "0"], ["1", "0"], ["0", "1"]]
brake = ["-brake_gain * vx", "-brake_gain * vy"]
goal = ["4 * (gx - px) - 4 * vx", "4 * (gy - py) - 4 * vy"]
[model.constants]
brake_gain = 5
"#;

const UNICYCLE: &str = r#"[model]
kind = "expression"
states = ["px", "py", "theta"]
inputs = ["v", "omega"]
position = ["px", "py"]
f = ["0", "0", "0"]
g = [["cos(theta)", "0"], ["sin(theta)", "0"], ["0", "1"]]
brake = ["0", "0"]
"#;

/// The planar quadrotor, with its braking cascade (docs/models.md) written out: the desired
/// acceleration `a = −k_b v`, `tanh(y)` as `1 − 2 / (exp(2y) + 1)`.
const PLANAR_QUADROTOR: &str = r#"[model]
kind = "expression"
states = ["px", "pz", "theta", "vx", "vz", "omega"]
inputs = ["t1", "t2"]
position = ["px", "pz"]
velocity = ["vx", "vz"]
f = ["vx", "vz", "omega", "0", "-gravity", "0"]
g = [["0", "0"], ["0", "0"], ["0", "0"],
     ["-sin(theta) / mass", "-sin(theta) / mass"],
     ["cos(theta) / mass", "cos(theta) / mass"],
     ["-arm / inertia", "arm / inertia"]]
brake = [
  "mass * (gravity - brake_gain * vz) / 2 - ((max_tilt * (1 - 2 / (exp(2 * brake_gain * vx / (gravity * max_tilt)) + 1)) - theta) * 36 - 12 * omega) * inertia / (2 * arm)",
  "mass * (gravity - brake_gain * vz) / 2 + ((max_tilt * (1 - 2 / (exp(2 * brake_gain * vx / (gravity * max_tilt)) + 1)) - theta) * 36 - 12 * omega) * inertia / (2 * arm)",
]
substeps = 2
[model.constants]
mass = 0.5
inertia = 0.005
arm = 0.15
gravity = 9.81
brake_gain = 2
max_tilt = 0.5
"#;

/// Runs a scenario text; its trajectory, verdict and fallback counts.
fn run_text(text: &str, overrides: &[&str]) -> (Vec<f64>, monitor::Verdict, Vec<usize>) {
    let scenario = load(text, overrides);
    let run = scenario.simulate(&mut scenario.filter().unwrap()).unwrap();
    let verdict = monitor::evaluate(&scenario.task, &run.sample_times, &run.samples).unwrap();
    let states = run.steps.iter().flat_map(|s| s.x.clone()).collect();
    let fallbacks = run.fallbacks.entries().iter().map(|e| e.1).collect();
    (states, verdict, fallbacks)
}

/// The double integrator, the unicycle and the planar quadrotor written as expression models
/// reproduce the built-ins' runs: the same verdict, reach times and fallback counts, and the
/// trajectory within 1e-9 (the quadrotor's within 1e-6: its field in the `f + g u` form rounds
/// differently from the built-in's, which sums the thrusts first, and its SCP, which stops at a
/// tolerance of 1e-3, carries that rounding along the run to 7.1e-7).
#[test]
fn expression_models_reproduce_the_built_in_runs() {
    let feedback = ["controller.feedback_parts=[2, 3]"];
    let paper = ["controller.construction=paper"];
    let cases = [
        ("paper.toml", DOUBLE_INTEGRATOR, &[][..], 1e-9),
        ("paper.toml", DOUBLE_INTEGRATOR, &feedback[..], 1e-9),
        ("unicycle.toml", UNICYCLE, &[][..], 1e-9),
        // Under the task-level construction the quadrotor's run has stretches of infeasible QPs
        // that carry the field's rounding to 2.1e-4; under the paper's it stays within 1e-6.
        ("planar_quadrotor.toml", PLANAR_QUADROTOR, &paper[..], 1e-6),
    ];
    for (file, model, overrides, tolerance) in cases {
        let (built_in, v1, f1) = run_text(&shipped(file), overrides);
        let (expr, v2, f2) = run_text(&with_model(file, model), overrides);
        assert_eq!(v1.satisfied, v2.satisfied, "{file}");
        let reach = |v: &monitor::Verdict| v.parts.iter().map(|p| p.reach_time).collect::<Vec<_>>();
        assert_eq!(reach(&v1), reach(&v2), "{file}: reach times");
        assert_eq!(f1, f2, "{file}: fallback counts");
        let diff = max_difference(&built_in, &expr);
        assert!(
            diff <= tolerance,
            "{file} {overrides:?}: trajectories differ by {diff}"
        );
    }
}

/// The shipped expression model's constants are overridable with `--set`, and change the model.
#[test]
fn expression_model_constants_are_overridable() {
    let text = shipped("custom_robot.toml");
    let s = load(&text, &["model.constants.brake_gain=3"]);
    let brake = |s: &Scenario| {
        let (mut u, mut jac) = ([0.0; 2], DMatrix::zeros(2, 5));
        let x = [0.0, 0.0, 0.0, 1.0, 0.5];
        let policy = s.plant.braking().unwrap();
        policy.braking_input(&x, &s.bounds.lower, &s.bounds.upper, &mut u, &mut jac);
        u
    };
    assert_eq!(brake(&load(&text, &[])), [-2.0, -2.0]);
    assert_eq!(brake(&s), [-3.0, -2.0]);
}

/// Each mistake in an expression model is an exit-2 error that names the key, the element and,
/// inside an expression, the line and column.
#[test]
fn expression_model_errors_name_the_key_and_place() {
    let model = |body: &str| {
        format!("task = \"G[0, 1] (px >= -10)\"\n[model]\nkind = \"expression\"\nstates = [\"px\", \"vx\"]\ninputs = [\"ax\"]\nposition = [\"px\"]\n{body}\n")
    };
    let good = "f = [\"vx\", \"0\"]\ng = [[\"0\"], [\"1\"]]\nbrake = [\"-vx\"]";
    assert!(Scenario::from_toml::<&str>(&model(good), "m.toml", &[]).is_ok());
    let cases = [
        (
            "f = [\"vx\", \"q * 2\"]\ng = [[\"0\"], [\"1\"]]\nbrake = [\"-vx\"]",
            "m.toml: model.f.1: (the drift of `vx`) line 1, column 1: unknown variable `q`; the model's variables are px, vx",
        ),
        (
            "f = [\"vx\", \"0\"]\ng = [[\"0\"], [\"1\", \"0\"]]\nbrake = [\"-vx\"]",
            "m.toml: model.g.1: has 2 entries, the model has 1 inputs (ax): one per input",
        ),
        (
            "f = [\"vx\", \"0\"]\ng = [[\"0\"]]\nbrake = [\"-vx\"]",
            "m.toml: model.g: has 1 rows, the model has 2 states (px, vx): one row per state",
        ),
        (
            "f = [\"vx\"]\ng = [[\"0\"], [\"1\"]]\nbrake = [\"-vx\"]",
            "m.toml: model.f: has 1 expressions, the model has 2 states (px, vx)",
        ),
        (
            "f = [\"vx\", \"0\"]\ng = [[\"0\"], [\"1\"]]\nbrake = [\"-vx\", \"0\"]",
            "m.toml: model.brake: has 2 expressions, the model has 1 inputs (ax): one per input",
        ),
        (
            "f = [\"vx\", \"1 / px\"]\ng = [[\"0\"], [\"1\"]]\nbrake = [\"-vx\"]",
            "m.toml: model.f.1: is inf at the initial state",
        ),
        (
            "f = [\"vx\", \"0\"]\ng = [[\"0\"], [\"sqrt(px - 1)\"]]\nbrake = [\"-vx\"]",
            "m.toml: model.g.1.0: is NaN at the initial state",
        ),
        (
            "f = [\"vx\", \"0\"]\ng = [[\"0\"], [\"1\"]]\nbrake = [\"-vx / px\"]",
            "m.toml: model.brake.0: is NaN at the initial state",
        ),
        (
            "f = [\"vx\", \"0\"]\ng = [[\"0\"], [\"1\"]]",
            "m.toml: model.brake: the task has an Always part (part 1), so the model needs a braking policy for its safety backup: one expression per input (ax)",
        ),
        (
            "f = [\"vx\", \"0\"]\ng = [[\"0\"], [\"1\"]]\nbrake = [\"-vx\"]\nmass = 2",
            "m.toml: model.mass: is not a parameter of model `expression`; its parameters are brake, constants, f, g, goal, inputs, position, states, substeps, velocity",
        ),
        (
            "g = [[\"0\"], [\"1\"]]\nbrake = [\"-vx\"]",
            "m.toml: model.f: kind = \"expression\" needs `f`: the drift, one expression per state",
        ),
        (
            "f = [\"vx\", \"0\"]\ng = [[\"0\"], [\"[1, 2]\"]]\nbrake = [\"-vx\"]",
            "m.toml: model.g.1.0: (the effect of `ax` on `vx`) line 1, column 1: an expression must be a number, got a vector of length 2",
        ),
        (
            "f = [\"vx\", \"0\"]\ng = \"1\"\nbrake = [\"-vx\"]",
            "m.toml: model.g: must be a list of rows, each a list of strings, e.g. [[\"0\", \"1\"], [\"1\", \"0\"]]; got `\"1\"`",
        ),
    ];
    for (body, want) in cases {
        let got = load_err(&model(body));
        assert!(got.starts_with(want), "got:\n{got}\nwant:\n{want}");
    }
    let position = load_err(&model(good).replace("position = [\"px\"]", "position = [\"py\"]"));
    assert_eq!(
        position,
        "m.toml: model.position: `py` is not a state; the states are px, vx"
    );
}
