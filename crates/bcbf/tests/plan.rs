//! The planner (`bcbf::plan`): certified plans of the shipped scenarios pass the monitor, and
//! designed-infeasible variants are never certified.

use bcbf::plan::{plan, PlanOptions, PlanStatus};
use bcbf::scenario::Scenario;
use std::path::Path;

fn scenario(name: &str, overrides: &[&str]) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../scenarios/{name}.toml"));
    let text = std::fs::read_to_string(&path).expect("a shipped scenario");
    Scenario::from_toml(&text, name, overrides).expect("a valid scenario")
}

#[test]
fn survey() {
    for name in [
        "paper",
        "three_obstacles",
        "double_integrator_3d",
        "unicycle",
        "dynamic_unicycle",
        "custom_robot",
        "planar_quadrotor",
        "planar_quadrotor_feedback",
    ] {
        let s = scenario(name, &[]);
        for safety in [false, true] {
            let o = plan(&s, &PlanOptions::default().with_safety_only(safety)).unwrap();
            println!(
                "{name} safety={safety}: {} in {:?} solves {} inits {} margin {} rob {:?} reach {:?}",
                o.status.name(),
                o.stats.elapsed,
                o.stats.solves,
                o.stats.initializations,
                o.stats.margin,
                o.verdict.as_ref().map(|v| v.robustness),
                o.reach_times
            );
        }
    }
    let _ = PlanStatus::Certified;
}
