//! Criterion benchmarks of the planner (`bcbf::plan`, issue 18): one whole `plan` call, the
//! certificate (the rollout at the scenario's sampling and the monitor) included, from the
//! scenario's initial state.
//!
//! Run with `cargo bench -p bcbf --bench plan`; see BENCHMARKS.md for the figures.

use bcbf::plan::{plan, PlanOptions, PlanStatus};
use bcbf::scenario::Scenario;
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use std::path::Path;

fn scenario(name: &str) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../scenarios/{name}.toml"));
    let text = std::fs::read_to_string(&path).expect("a shipped scenario");
    Scenario::from_toml::<&str>(&text, name, &[]).expect("valid")
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("plan");
    group.sample_size(20);
    for name in [
        "paper",
        "three_obstacles",
        "double_integrator_3d",
        "unicycle",
    ] {
        let s = scenario(name);
        for (label, options) in [
            ("task", PlanOptions::default()),
            ("safety_only", PlanOptions::default().with_safety_only(true)),
        ] {
            let o = plan(&s, &options).expect("valid options");
            assert_eq!(o.status, PlanStatus::Certified, "{name} {label}");
            group.bench_function(format!("{name}/{label}"), |b| {
                b.iter(|| black_box(plan(&s, &options).expect("valid options")))
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
