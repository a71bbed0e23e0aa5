//! Every shipped scenario in `scenarios/` runs to a satisfied task: the monitor, on every
//! integration substep (so between control instants too), finds each Always part's `h` positive
//! and each target reached. Also the model selection of scenario files: each kind builds its
//! model, and parameters are checked per kind.

use bcbf::monitor;
use bcbf::scenario::{Scenario, MODEL_KINDS};
use bcbf::spec::Temporal;
use std::path::Path;

fn run_scenario(file: &str) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../scenarios")
        .join(file);
    let text = std::fs::read_to_string(&path).unwrap();
    let scenario = Scenario::from_toml::<&str>(&text, file, &[]).unwrap();
    let run = scenario.simulate(&mut scenario.filter().unwrap()).unwrap();
    let verdict = monitor::evaluate(&scenario.task, &run.sample_times, &run.samples).unwrap();
    assert!(verdict.satisfied, "{file}: {verdict:?}");
    for part in &verdict.parts {
        match part.op {
            Temporal::Always => {
                assert!(part.min_h.unwrap() > 0.0, "{file}: part {}", part.part + 1)
            }
            Temporal::Eventually => assert!(part.reach_time.is_some()),
        }
    }
    assert!(run.window_start_violations.is_empty());
    let header = header_fallbacks(&text).unwrap_or_else(|e| panic!("{file}: {e}"));
    let counted: Vec<(String, usize)> = run
        .fallbacks
        .entries()
        .iter()
        .filter(|(_, n)| *n > 0)
        .map(|(name, n)| (name.to_string(), *n))
        .collect();
    assert_eq!(
        header, counted,
        "{file}: the header's fallbacks under the defaults are not the run's"
    );
}

/// The fallback counts a scenario file's header gives for its run under the defaults: the text
/// after `Fallbacks under the defaults (bcbf run):` up to the first `(`, `;` or `.`, over as many
/// comment lines as it takes — `none`, or `name N, name N, ...` in the order of
/// `FallbackCounts::entries`.
fn header_fallbacks(text: &str) -> Result<Vec<(String, usize)>, String> {
    const KEY: &str = "Fallbacks under the defaults (bcbf run):";
    let comments: String = text
        .lines()
        .take_while(|l| l.starts_with('#') || l.trim().is_empty())
        .map(|l| l.trim_start_matches('#').trim())
        .collect::<Vec<_>>()
        .join(" ");
    let at = comments
        .find(KEY)
        .ok_or_else(|| format!("no `{KEY}` in the header"))?;
    let rest = &comments[at + KEY.len()..];
    let end = rest.find(['(', ';', '.']).unwrap_or(rest.len());
    let list = rest[..end].trim();
    if list == "none" {
        return Ok(Vec::new());
    }
    list.split(',')
        .map(|item| {
            let (name, n) = item
                .trim()
                .rsplit_once(' ')
                .ok_or_else(|| format!("`{item}` is not `name count`"))?;
            let n = n
                .parse()
                .map_err(|_| format!("`{n}` in `{item}` is not a count"))?;
            Ok((name.to_string(), n))
        })
        .collect()
}

#[test]
fn paper() {
    run_scenario("paper.toml");
}

#[test]
fn unicycle() {
    run_scenario("unicycle.toml");
}

#[test]
fn custom_robot() {
    run_scenario("custom_robot.toml");
}

#[test]
fn dynamic_unicycle() {
    run_scenario("dynamic_unicycle.toml");
}

#[test]
fn double_integrator_3d() {
    run_scenario("double_integrator_3d.toml");
}

#[test]
fn three_obstacles() {
    run_scenario("three_obstacles.toml");
}

#[test]
fn planar_quadrotor() {
    run_scenario("planar_quadrotor.toml");
}

/// Each model kind loads with its defaults and reports its names; a parameter of another kind, a
/// misspelt one and an out-of-range one are rejected with the field and the kind's parameters.
#[test]
fn model_kinds_and_their_parameters() {
    let base = |kind: &str, extra: &str| {
        format!("task = \"G[0, 1] true\"\n[model]\nkind = \"{kind}\"\n{extra}\n")
    };
    let expected = [
        ("single_integrator_2d", "px, py", "vx, vy"),
        ("double_integrator_1d", "px, vx", "ax"),
        ("double_integrator_2d", "px, py, vx, vy", "ax, ay"),
        (
            "double_integrator_3d",
            "px, py, pz, vx, vy, vz",
            "ax, ay, az",
        ),
        ("unicycle", "px, py, theta", "v, omega"),
        ("dynamic_unicycle", "px, py, theta, v", "a, omega"),
        ("planar_quadrotor", "px, pz, theta, vx, vz, omega", "t1, t2"),
    ];
    // Every built-in kind, and `expression` (tests/models.rs), which has no defaults to load.
    assert_eq!(expected.len() + 1, MODEL_KINDS.len());
    assert_eq!(MODEL_KINDS.last(), Some(&"expression"));
    for (kind, states, inputs) in expected {
        let s = Scenario::from_toml::<&str>(&base(kind, ""), "m.toml", &[]).unwrap();
        assert_eq!(s.plant.name(), kind);
        assert_eq!(s.plant.state_names().join(", "), states);
        assert_eq!(s.plant.input_names().join(", "), inputs);
    }
    let q = Scenario::from_toml::<&str>(
        &base("planar_quadrotor", "mass = 0.8\nsubsteps = 4"),
        "m.toml",
        &[],
    )
    .unwrap();
    assert_eq!(q.plant.name(), "planar_quadrotor");
    let err = |kind: &str, extra: &str| {
        Scenario::from_toml::<&str>(&base(kind, extra), "m.toml", &[])
            .unwrap_err()
            .to_string()
    };
    assert_eq!(
        err("double_integrator_2d", "mass = 1.0"),
        "m.toml: model.mass: is not a parameter of model `double_integrator_2d`; its parameters are brake_gain, goal_kd, goal_kp"
    );
    assert_eq!(
        err("unicycle", "substeps = 0"),
        "m.toml: model.substeps: must be between 1 and 1000, got 0"
    );
    assert_eq!(
        err("planar_quadrotor", "mass = -1"),
        "m.toml: model.mass: must be positive, got -1"
    );
    assert_eq!(
        err("planar_quadrotor", "mass = \"heavy\""),
        "m.toml: model.mass: must be a number, got `\"heavy\"`"
    );
    assert!(err("hovercraft", "").contains(
        "model.kind: unknown model `hovercraft`; known: single_integrator_2d, double_integrator_1d"
    ));
    // `--set` reaches parameters the file leaves out.
    let s = Scenario::from_toml(&base("planar_quadrotor", ""), "m.toml", &["model.mass=0.7"]);
    assert!(s.is_ok(), "{s:?}");
}

#[test]
fn planar_quadrotor_feedback() {
    run_scenario("planar_quadrotor_feedback.toml");
}

/// The files the tests above run: every file in `scenarios/`, so that a new one cannot go
/// unchecked.
#[test]
fn every_shipped_scenario_is_run() {
    const RUN: [&str; 8] = [
        "custom_robot.toml",
        "double_integrator_3d.toml",
        "dynamic_unicycle.toml",
        "paper.toml",
        "planar_quadrotor.toml",
        "planar_quadrotor_feedback.toml",
        "three_obstacles.toml",
        "unicycle.toml",
    ];
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios");
    let mut shipped: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|name| name.ends_with(".toml"))
        .collect();
    shipped.sort();
    assert_eq!(shipped, RUN, "add a test for each new scenario file");
    let text = include_str!("scenarios.rs");
    for name in RUN {
        assert!(
            text.contains(&format!("run_scenario(\"{name}\")")),
            "{name} has no test"
        );
    }
}
