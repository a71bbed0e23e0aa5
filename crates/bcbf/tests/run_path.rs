//! The whole run path on random small scenarios (property test): a scenario written as a user
//! would write it — any model kind, one or two obstacles and targets at random places with random
//! windows, random bounds, period, stages and reference — is loaded, its filter built, simulated
//! and monitored. Nothing panics: the loader accepts it or says why, the run completes or stops
//! with a `SimError`, and a completed run's verdict is consistent (robustness sign = satisfied,
//! the task's robustness the minimum of its parts').

use bcbf::scenario::Scenario;
use proptest::prelude::*;

/// A model kind, its state length, and a reference input for it.
const MODELS: [(&str, usize, &str); 6] = [
    ("single_integrator_2d", 2, "[0.5, 0.2]"),
    ("double_integrator_2d", 4, "[1.0, 0.5]"),
    ("unicycle", 3, "[0.8, 0.3]"),
    ("dynamic_unicycle", 4, "[0.5, 0.2]"),
    ("planar_quadrotor", 6, "[2.5, 2.5]"),
    ("double_integrator_3d", 6, "[1.0, 0.5, 0.0]"),
];

#[derive(Debug, Clone)]
struct Small {
    model: usize,
    obstacle: (f64, f64, f64),
    target: (f64, f64, f64),
    window: (f64, f64),
    second: Option<(f64, f64, f64, f64)>,
    bound: f64,
    dt: f64,
    stages: usize,
    horizon: f64,
    start: f64,
}

fn small() -> impl Strategy<Value = Small> {
    (
        0..MODELS.len(),
        (-2.0..2.0f64, -2.0..2.0f64, 0.05..1.0f64),
        (-2.0..2.0f64, -2.0..2.0f64, 0.1..1.0f64),
        (0.2..0.8f64, 0.2..1.0f64),
        proptest::option::of((-2.0..2.0f64, -2.0..2.0f64, 0.1..1.0f64, 0.0..0.6f64)),
        0.5..6.0f64,
        prop::sample::select(vec![0.01, 0.02, 0.05]),
        2..12usize,
        0.0..1.0f64,
        -0.5..0.5f64,
    )
        .prop_map(
            |(model, obstacle, target, (a, len), second, bound, dt, stages, horizon, start)| {
                Small {
                    model,
                    obstacle,
                    target,
                    window: (a, a + len),
                    second,
                    bound,
                    dt,
                    stages,
                    // The rule a − t₀ ≤ T ≤ b − t₀ with t₀ = a − 0.2 (every window opens after 0.2 s).
                    horizon: 0.2 + horizon * len,
                    start,
                }
            },
        )
}

fn toml(s: &Small) -> String {
    let (kind, n, reference) = MODELS[s.model];
    let m = reference.matches(',').count() + 1;
    let (ox, oy, or) = s.obstacle;
    let (tx, ty, tr) = s.target;
    let (a, b) = s.window;
    let mut task = format!(
        "G[0, {b}] (norm([px, {y}] - [{ox}, {oy}])^2 >= {or}^2) & F[{a}, {b}] (norm([px, {y}] - [{tx}, {ty}])^2 <= {tr}^2)",
        y = if kind == "planar_quadrotor" { "pz" } else { "py" }
    );
    if let Some((x, y, r, delay)) = s.second {
        let y_name = if kind == "planar_quadrotor" {
            "pz"
        } else {
            "py"
        };
        task.push_str(&format!(
            " & F[{}, {}] (norm([px, {y_name}] - [{x}, {y}])^2 <= {r}^2)",
            a + delay,
            b + delay
        ));
    }
    let mut state = vec![0.0; n];
    state[0] = s.start;
    let (lower, upper) = if kind == "planar_quadrotor" {
        (vec![0.0; m], vec![s.bound.max(0.5) * 2.0; m])
    } else {
        (vec![-s.bound; m], vec![s.bound; m])
    };
    let list = |v: &[f64]| {
        let items: Vec<String> = v.iter().map(|x| format!("{x:?}")).collect();
        format!("[{}]", items.join(", "))
    };
    format!(
        "task = \"{task}\"\n[model]\nkind = \"{kind}\"\n[initial]\nstate = {}\n[input]\nlower = {}\nupper = {}\n\
         [reference]\nkind = \"constant\"\nvalue = {reference}\n[controller]\ndt = {}\nstages = {}\nhorizon = {}\n",
        list(&state),
        list(&lower),
        list(&upper),
        s.dt,
        s.stages,
        s.horizon,
    )
}

proptest! {
    #![proptest_config(ProptestConfig { failure_persistence: None, ..ProptestConfig::with_cases(48) })]

    #[test]
    fn small_scenarios_run_without_panics(s in small()) {
        let text = toml(&s);
        // Every generated scenario is valid (windows open after 0.2 s, T within the rule).
        let scenario = Scenario::from_toml::<&str>(&text, "random.toml", &[])
            .unwrap_or_else(|e| panic!("{text}\n{e}"));
        let mut filter = scenario.filter().unwrap_or_else(|e| panic!("{text}\n{e}"));
        let _ = scenario.initial_violations();
        if let Ok(run) = scenario.simulate(&mut filter) {
            let verdict = bcbf::monitor::evaluate(&scenario.task, &run.sample_times, &run.samples)
                .unwrap_or_else(|e| panic!("{text}\nmonitor: {e}"));
            prop_assert_eq!(verdict.satisfied, verdict.robustness >= 0.0);
            let min = verdict.parts.iter().map(|p| p.robustness).fold(f64::INFINITY, f64::min);
            prop_assert_eq!(verdict.robustness, min);
            prop_assert_eq!(run.steps.len(), (scenario.duration / scenario.settings.dt - 1e-9).ceil() as usize);
        }
    }
}
