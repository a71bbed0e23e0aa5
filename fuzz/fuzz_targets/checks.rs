//! What each fuzz target checks, on one input. The cargo-fuzz targets (`fuzz_targets/*.rs`) call
//! these under libFuzzer; `crates/bcbf/tests/fuzz_slice.rs` calls them on a short, fixed-seed
//! stream of mutated seeds in the ordinary test run.

// Each target uses only its own check.
#![allow(dead_code)]

use bcbf::filter::SafetyFilter;
use bcbf::lang::{parse_task, print_task, Variables};
use bcbf::scenario::Scenario;

/// The task parser on arbitrary text: it must never panic, every error must carry a position
/// inside the text, and every accepted task must print to text that parses back to the same task.
pub fn task_parser(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let vars = Variables::states(&["px", "py", "vx", "vy"])
        .with_vector("p", &["px", "py"])
        .with_vector("v", &["vx", "vy"]);
    match parse_task(text, &vars) {
        Ok(task) => {
            let printed = print_task(&task);
            let again = parse_task(&printed, &vars)
                .unwrap_or_else(|e| panic!("printed task does not parse: {printed}\n{e}"));
            assert_eq!(print_task(&again), printed, "round trip changed the task");
        }
        Err(e) => {
            let lines = text.split('\n').count().max(1);
            assert!(e.line >= 1 && e.line <= lines, "line {} of {lines}", e.line);
            assert!(e.column >= 1, "column {}", e.column);
            let _ = e.to_string();
        }
    }
}

/// The scenario loader on arbitrary text: it must never panic. Accepted scenarios must also build
/// a safety filter (or return its error) without panicking.
pub fn scenario_loader(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(scenario) = Scenario::from_toml::<&str>(text, "fuzz.toml", &[]) {
        let _ = scenario.initial_violations();
        let _ = SafetyFilter::new(
            scenario.plant.as_ref(),
            scenario.task.clone(),
            scenario.settings.clone(),
            scenario.bounds.clone(),
        );
    }
}

/// The most control steps, MPC stages and parts a `run_path` input may ask for (larger ones are
/// skipped, to keep one execution short).
const MAX_RUN_STEPS: usize = 300;
const MAX_RUN_STAGES: usize = 40;
const MAX_RUN_PARTS: usize = 6;

/// The whole `run` path on arbitrary text: an accepted scenario small enough to run quickly is
/// simulated and monitored. Nothing may panic; the run either completes, with a verdict (or a
/// monitor error) on its samples, or stops with a `SimError`.
pub fn run_path(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(scenario) = Scenario::from_toml::<&str>(text, "fuzz.toml", &[]) else {
        return;
    };
    let s = &scenario.settings;
    let small = (scenario.duration / s.dt) <= MAX_RUN_STEPS as f64
        && s.stages <= MAX_RUN_STAGES
        && s.brake_stages <= MAX_RUN_STAGES
        && s.substeps <= 20
        && scenario.task.parts().len() <= MAX_RUN_PARTS;
    if !small {
        return;
    }
    let Ok(mut filter) = scenario.filter() else {
        return;
    };
    if let Ok(run) = scenario.simulate(&mut filter) {
        let _ = bcbf::monitor::evaluate(&scenario.task, &run.sample_times, &run.samples);
    }
}
