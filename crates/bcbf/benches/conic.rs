//! Criterion benchmarks of one MPC convex subproblem (issue 5): the structured interior-point
//! solver against Clarabel on the same recorded programs of the paper scenario.
//!
//! The paper scenario (`scenarios/paper.toml`) is simulated once with every convex subproblem
//! recorded; each benchmark solves recorded programs with one persistent solver per method (as the
//! MPC keeps one per backup), so set-ups are amortized as in the closed loop.
//!
//! Run with `cargo bench -p bcbf --bench conic`; see BENCHMARKS.md for the figures.

use bcbf::scenario::Scenario;
use bcbf::solver::{quiet_settings, ConicProgram, ConicSolver, ProgramRecorder};
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use std::path::Path;

/// Every convex subproblem of the paper run, in order.
fn paper_programs() -> Vec<ConicProgram> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/paper.toml");
    let text = std::fs::read_to_string(&path).expect("the paper scenario");
    let scenario = Scenario::from_toml::<&str>(&text, "paper.toml", &[]).expect("valid");
    let mut filter = scenario.filter().expect("a valid filter");
    let recorder = ProgramRecorder::new();
    filter.observe_solves(recorder.clone());
    scenario
        .simulate(&mut filter)
        .expect("the paper run completes");
    recorder.take()
}

fn bench(c: &mut Criterion) {
    let programs = paper_programs();
    // One typical program (the one in the middle of the run), solved again and again.
    let typical = &programs[programs.len() / 2];
    let mut group = c.benchmark_group("conic/one_solve");
    for (name, solver) in [
        ("ipm", ConicSolver::Ipm),
        ("clarabel", ConicSolver::Clarabel),
    ] {
        let mut prog = typical.snapshot();
        prog.set_solver(solver);
        group.bench_function(name, |b| {
            b.iter(|| {
                prog.load(typical);
                black_box(prog.solve(quiet_settings()));
            })
        });
    }
    group.finish();
    // Every program of the run in turn, one persistent solver per structure family; `ipm_warm`
    // starts each from the previous program's solution, as the MPC does.
    let mut group = c.benchmark_group("conic/paper_run_mean");
    for (name, solver, warm) in [
        ("ipm", ConicSolver::Ipm, false),
        ("ipm_warm", ConicSolver::Ipm, true),
        ("clarabel", ConicSolver::Clarabel, false),
    ] {
        let mut prog = typical.snapshot();
        prog.set_solver(solver);
        prog.set_warm_start(warm);
        let mut k = 0;
        group.bench_function(name, |b| {
            b.iter(|| {
                prog.load(&programs[k]);
                k = (k + 1) % programs.len();
                black_box(prog.solve(quiet_settings()));
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
