//! Scenario parameters (`[params]`) and the simulation's uncertainty keys (`[sim.disturbance]`,
//! `[sim.noise]`, `[sim.plant]`): where parameters may stand, the errors, and what a perturbed
//! run does.

use bcbf::scenario::{Scenario, ScenarioError, PAPER_TOML};

fn load(text: &str, set: &[&str]) -> Result<Scenario, ScenarioError> {
    Scenario::from_toml(text, "test.toml", set)
}

fn paper(set: &[&str]) -> Scenario {
    load(PAPER_TOML, set).expect("the paper scenario loads")
}

const SMALL: &str = r#"
task = "G[t0, t1] (norm(p - c)^2 >= r^2) & F[a, b] (norm(p - goal)^2 <= 0.25)"
[params]
t0 = 0
t1 = 4
a = 1
b = 3.5
c = [5, 2]
r = 1.5
goal = [2, 2]
x0 = -0.5
gain = 2
goal_x = 2
[initial]
state = ["x0", "2 * x0", 0, 0]
[reference]
kind = "expression"
u = ["gain * (goal_x - px)", "0"]
"#;

#[test]
fn parameters_stand_for_numbers_vectors_and_window_bounds() {
    let text = SMALL;
    let s = load(text, &[]).unwrap();
    let parts = s.task.parts();
    assert_eq!((parts[0].a, parts[0].b), (0.0, 4.0));
    assert_eq!((parts[1].a, parts[1].b), (1.0, 3.5));
    assert_eq!(s.initial_state, vec![-0.5, -1.0, 0.0, 0.0]);
    // The ball's centre and radius: h at the centre is −r².
    assert!((parts[0].formula.value(&[5.0, 2.0, 0.0, 0.0]) + 2.25).abs() < 1e-12);
    // The reference reads parameters: 2 · (2 − px) at px = 0.
    let mut u = [0.0; 2];
    bcbf::sim::Reference::eval(&s.reference, 0.0, &[0.0; 4], &mut u);
    assert_eq!(u, [4.0, 0.0]);
    // --set moves a parameter, and the task moves with it.
    let moved = load(text, &["params.b=3", "params.c=[6, 2]", "params.x0=0.25"]).unwrap();
    assert_eq!(moved.task.parts()[1].b, 3.0);
    assert!((moved.task.parts()[0].formula.value(&[6.0, 2.0, 0.0, 0.0]) + 2.25).abs() < 1e-12);
    assert_eq!(moved.initial_state, vec![0.25, 0.5, 0.0, 0.0]);
}

#[test]
fn the_shipped_paper_scenario_names_its_geometry() {
    let s = paper(&["params.target2_center=[6, 4.5]", "params.target1_end=2.5"]);
    assert_eq!(s.task.parts()[1].b, 2.5);
    let target2 = &s.task.parts()[2].formula;
    assert!((target2.value(&[6.0, 4.5, 0.0, 0.0]) - 1.0).abs() < 1e-12);
    // Moving the last window moves the default duration (the task's latest window end).
    let later = paper(&["params.target2_end=6.5", "params.obstacle_end=6.5"]);
    assert_eq!(later.duration, 6.5);
}

fn error(text: &str, set: &[&str]) -> String {
    match load(text, set) {
        Ok(_) => panic!("expected an error"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn parameter_errors_name_the_parameter() {
    let e = error(&SMALL.replace("r = 1.5", "r = \"wide\""), &[]);
    assert!(
        e.contains("params.r: must be a number or a list of 1 to 8 numbers, got `\"wide\"`"),
        "{e}"
    );
    let e = error(&SMALL.replace("r = 1.5", "r = [1, [2]]"), &[]);
    assert!(e.contains("params.r: must be a number or a list"), "{e}");
    let e = error(&SMALL.replace("x0 = -0.5", "x0 = -0.5\npx = 1"), &[]);
    assert!(
        e.contains("params.px: is also the name of one of the model's variables"),
        "{e}"
    );
    let e = error(&SMALL.replace("x0 = -0.5", "x0 = -0.5\npi = 3"), &[]);
    assert!(e.contains("params.pi: `pi` already means something"), "{e}");
    let e = error(&SMALL.replace("x0 = -0.5", "x0 = -0.5\nlet = 3"), &[]);
    assert!(e.contains("params.let: a parameter's name must be"), "{e}");
    // A window bound must be a number parameter.
    let e = error(&SMALL.replace("F[a, b]", "F[a, c]"), &[]);
    assert!(
        e.contains("a window bound must be a number, got a vector of length 2"),
        "{e}"
    );
    let e = error(&SMALL.replace("F[a, b]", "F[a, bb]"), &[]);
    assert!(
        e.contains("unknown variable `bb`") && e.contains("the parameters are"),
        "{e}"
    );
    // A bound may be arithmetic of numbers and parameters, but not of the state.
    let s = load(&SMALL.replace("F[a, b]", "F[a, a + 2 * 1.25]"), &[]).unwrap();
    assert_eq!(s.task.parts()[1].b, 3.5);
    let e = error(&SMALL.replace("F[a, b]", "F[a, px]"), &[]);
    assert!(e.contains("it cannot read the state variable `px`"), "{e}");
    // An unknown name in an expression lists the parameters.
    let e = error(&SMALL.replace("norm(p - goal)", "norm(p - gaol)"), &[]);
    assert!(
        e.contains("unknown variable `gaol`") && e.contains("the parameters are"),
        "{e}"
    );
    // An initial state entry is a number expression of the parameters.
    let e = error(&SMALL.replace("\"2 * x0\"", "\"c\""), &[]);
    assert!(
        e.contains("initial.state.1:") && e.contains("must be a number, got a vector of length 2"),
        "{e}"
    );
    let e = error(&SMALL.replace("\"2 * x0\"", "\"y0\""), &[]);
    assert!(
        e.contains("initial.state.1:") && e.contains("unknown variable `y0`"),
        "{e}"
    );
    // --set of a parameter the file does not declare.
    let e = error(SMALL, &["params.q=1"]);
    assert!(
        e.contains("--set params.q=1: unknown key `params.q`"),
        "{e}"
    );
}

#[test]
fn perturbation_errors_name_the_key() {
    let e = error(
        PAPER_TOML,
        &["sim.noise={kind=\"uniform\", bound=[0.1, 0.1]}"],
    );
    assert!(
        e.contains("sim.noise.bound: has 2 entries, the model has 4 states"),
        "{e}"
    );
    let e = error(
        PAPER_TOML,
        &["sim.noise={kind=\"laplace\", std=[0, 0, 0, 0]}"],
    );
    assert!(e.contains("sim.noise.kind: must be `uniform` (with `bound`) or `gaussian` (with `std`), got `laplace`"), "{e}");
    let e = error(
        PAPER_TOML,
        &["sim.disturbance={kind=\"gaussian\", bound=[0, 0, 0, 0]}"],
    );
    assert!(
        e.contains("sim.disturbance.bound: does not apply to kind = \"gaussian\"; give `std`"),
        "{e}"
    );
    let e = error(
        PAPER_TOML,
        &["sim.disturbance={kind=\"uniform\", bound=[0, 0, -1, 0]}"],
    );
    assert!(
        e.contains("sim.disturbance.bound: must be finite and ≥ 0"),
        "{e}"
    );
    let e = error(PAPER_TOML, &["sim.plant={mass=2}"]);
    assert!(
        e.contains("sim.plant.\"mass\": must name a model key, `model.KEY`"),
        "{e}"
    );
    let e = error(PAPER_TOML, &["sim.plant={\"model.mass\"=2}"]);
    assert!(e.contains("sim.plant") && e.contains("mass"), "{e}");
}

fn final_state(s: &Scenario) -> Vec<f64> {
    let mut f = s.filter().unwrap();
    s.simulate(&mut f).unwrap().final_state
}

#[test]
fn perturbed_runs_are_reproducible_from_their_seed_and_judged_on_the_true_state() {
    let clean = final_state(&paper(&[]));
    let noisy = |seed: &str| {
        paper(&[
            "sim.noise={kind=\"gaussian\", std=[0.01, 0.01, 0.02, 0.02]}",
            "sim.disturbance={kind=\"uniform\", bound=[0, 0, 0.3, 0.3]}",
            seed,
        ])
    };
    let a = final_state(&noisy("sim.seed=3"));
    assert_eq!(a, final_state(&noisy("sim.seed=3")), "same seed, same run");
    assert_ne!(
        a,
        final_state(&noisy("sim.seed=4")),
        "another seed, another run"
    );
    assert_ne!(a, clean);
    // The recorded trajectory is the true state: with noise, the step's x is the sample at the
    // control instant, not what the filter saw.
    let s = noisy("sim.seed=3");
    let mut f = s.filter().unwrap();
    let run = s.simulate(&mut f).unwrap();
    let n = 4;
    let substeps = s.settings.substeps;
    for (k, step) in run.steps.iter().enumerate().step_by(50) {
        let sample = &run.samples[k * substeps * n..(k * substeps + 1) * n];
        assert_eq!(step.x.as_slice(), sample, "step {k}");
    }
}

#[test]
fn a_disturbance_moves_the_state_by_its_integral() {
    // Zero input on a double integrator at rest: a constant disturbance w on the velocities
    // (bound = [0, 0, b, b] drawn per period) moves v by Σ w·dt exactly.
    let text = r#"
task = "F[0, 1] true"
duration = 1.0
[controller]
horizon = 1.0
[sim]
seed = 9
[sim.disturbance]
kind = "uniform"
bound = [0, 0, 0.5, 0.5]
"#;
    let s = load(text, &[]).unwrap();
    let mut f = s.filter().unwrap();
    let run = s.simulate(&mut f).unwrap();
    let v = &run.final_state[2..];
    assert!(
        v.iter().all(|x| x.abs() > 0.0 && x.abs() <= 0.5 + 1e-12),
        "{v:?}"
    );
    // Positions are unchanged by the disturbance's first-order term on positions (bound 0),
    // but follow the velocity.
    assert!(run.final_state[0].abs() <= 0.5);
}

#[test]
fn plant_mismatch_changes_the_simulated_plant_only() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../scenarios/planar_quadrotor.toml"
    ))
    .unwrap();
    let base = load(
        &text,
        &[
            "duration=2",
            "params.target_start=0.5",
            "params.target_end=2",
            "params.safety_end=2",
            "controller.horizon=1.5",
        ],
    )
    .unwrap();
    let heavy = load(
        &text,
        &[
            "duration=2",
            "params.target_start=0.5",
            "params.target_end=2",
            "params.safety_end=2",
            "controller.horizon=1.5",
            "sim.plant={\"model.mass\"=0.55}",
        ],
    )
    .unwrap();
    assert!(heavy.sim_plant.is_some() && base.sim_plant.is_none());
    assert_eq!(heavy.settings.dt, base.settings.dt);
    assert_ne!(final_state(&heavy), final_state(&base));
}

#[test]
fn expression_models_read_parameters() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../scenarios/custom_robot.toml"
    ))
    .unwrap();
    // The braking law's gain as a scenario parameter instead of a model constant.
    let with_param = text
        .replace("\"-brake_gain * v\"", "\"-stop_gain * v\"")
        .replace("[params]\n", "[params]\nstop_gain = 2.0\n");
    // A 1 s run: every window within it.
    let short = [
        "duration=1",
        "params.safety_end=1",
        "params.target1_start=0",
        "params.target1_end=1",
        "params.target2_start=0",
        "params.target2_end=1",
        "controller.horizon=1",
    ];
    let a = load(&text, &short);
    let b = load(&with_param, &short);
    let (a, b) = (a.unwrap(), b.unwrap());
    let brake = |s: &Scenario| {
        let x = [0.0, 0.0, 0.0, 1.0, 0.5];
        let mut u = [0.0; 2];
        let mut jac = nalgebra::DMatrix::zeros(2, 5);
        s.plant.braking().unwrap().braking_input(
            &x,
            &s.bounds.lower,
            &s.bounds.upper,
            &mut u,
            &mut jac,
        );
        u
    };
    assert_eq!(brake(&a), brake(&b));
    let mut stronger = short.to_vec();
    stronger.push("params.stop_gain=3");
    let c = load(&with_param, &stronger).unwrap();
    assert_ne!(brake(&a), brake(&c));
}

/// A radius parameter set (or drawn by a sweep) below zero makes the scenario invalid, with the
/// task's located message, instead of meaning the ball of its absolute value.
#[test]
fn a_negative_radius_parameter_is_invalid() {
    let e = load(PAPER_TOML, &["params.target1_radius=-0.5"]).unwrap_err();
    let text = e.to_string();
    assert!(
        text.contains("the ball's radius `target1_radius^2` is -0.5: a radius must be ≥ 0"),
        "{text}"
    );
    assert!(load(PAPER_TOML, &["params.target1_radius=0.5"]).is_ok());
}
