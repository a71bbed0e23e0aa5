//! The paper's Section V scenario built with the Rust API: a 2-D double integrator avoids an
//! obstacle during [0, 6] s while reaching one target in [0.2, 3] s and another in [3.2, 6] s.
//!
//! Run with `cargo run --release -p bcbf --example paper [INPUT_LIMIT]` (default limit 5).

use bcbf::dynamics::{DoubleIntegrator, Plant};
use bcbf::filter::SafetyFilter;
use bcbf::monitor;
use bcbf::settings::{InputBounds, Settings};
use bcbf::sim::{simulate, Sinusoid};
use bcbf::spec::{Predicate, Task};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let plant = DoubleIntegrator::planar();
    let p = ["px", "py"];
    let task = Task::builder(plant.state_names())
        .always(0.0, 6.0, Predicate::ball_outside(&p, &[5.0, 2.0], 1.5))
        .eventually(0.2, 3.0, Predicate::ball_inside(&p, &[2.0, 4.0], 1.0))
        .eventually(3.2, 6.0, Predicate::ball_inside(&p, &[6.0, 5.0], 1.0))
        .build()?;
    let limit: f64 = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(5.0);
    let bounds = InputBounds::symmetric(2, limit);
    let mut filter = SafetyFilter::new(&plant, task.clone(), Settings::defaults(2), bounds)?;
    let run = simulate(&plant, &mut filter, &Sinusoid::paper(), &[0.0; 4], 6.0)?;
    let verdict = monitor::evaluate(&task, &run.sample_times, &run.samples)?;
    println!("task: {task}");
    let outcome = if verdict.satisfied {
        "satisfied"
    } else {
        "VIOLATED"
    };
    println!("{outcome} (robustness {:.4})", verdict.robustness);
    for part in &verdict.parts {
        let detail = match (part.reach_time, part.min_h) {
            (Some(t), _) => format!("target reached at t = {t:.3} s"),
            (None, Some(h)) => format!("obstacle kept out, min h = {h:.4}"),
            (None, None) => "target not reached".to_string(),
        };
        println!(
            "  part {}: {detail} (robustness {:.4})",
            part.part + 1,
            part.robustness
        );
    }
    let events: Vec<String> = (run.fallbacks.entries().iter())
        .filter(|(_, count)| *count > 0)
        .map(|(name, count)| format!("{name} {count}"))
        .collect();
    if events.is_empty() {
        println!("fallbacks: none");
    } else {
        println!("fallbacks: {}", events.join(", "));
    }
    println!("every 0.5 s: position, filtered input and reference input, filter QP status");
    for s in run.steps.iter().step_by(50) {
        println!(
            "  t = {:.2} s  p = ({:5.2}, {:5.2})  u = ({:5.2}, {:5.2})  u_ref = ({:5.2}, {:5.2})  QP {}",
            s.t,
            s.x[0],
            s.x[1],
            s.u[0],
            s.u[1],
            s.u_ref[0],
            s.u_ref[1],
            s.qp.name()
        );
    }
    Ok(())
}
