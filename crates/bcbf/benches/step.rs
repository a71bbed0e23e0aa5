//! Criterion benchmarks of the control step (issue 5): per phase on the paper scenario (MPC backup
//! solve, sensitivities, filter QP, whole step) and the scaling families in `K`, in the number of
//! Always parts and in the number of simultaneously running Eventually parts; and the whole step
//! with feedback backups instead of MPC backups.
//!
//! Every benchmark replays a recorded closed loop: the scenario is simulated once, its control
//! instants `(t, x, u_ref)` are kept, and each measured iteration is the next call of that closed
//! loop, on a filter (or backup) that has made exactly the calls before it. One iteration is one
//! control step, so the figures are per step, averaged over the replayed window (cold starts
//! included where the window has them). At the end of the window the filter is rebuilt, untimed.
//!
//! `paper/step` uses the default conic solver (the structured interior point, `ConicSolver::Ipm`)
//! and the default remaining-task supervisor; `paper/step_without_supervisor` replays the filter
//! alone (`controller.supervisor = "none"`); `paper/prepare` times the supervisor's first plan,
//! made before the loop (`SafetyFilter::prepare`);
//! `paper/step_clarabel` replays the same steps with Clarabel alone
//! (`controller.solver.conic`). `nonlinear/unicycle_step`
//! replays `scenarios/unicycle.toml` (the kinematic unicycle, RK4 with dual-number Jacobians);
//! `nonlinear/unicycle_step_expression` replays the same steps with the unicycle written as an
//! expression model.
//!
//! `paper/*` run the defaults (the remaining-task supervisor included, its first plan made
//! untimed before each window, as a run makes it before its loop); `scaling/*`, `feedback/step`
//! and `nonlinear/*` the filter alone (`controller.supervisor = "none"`), whose own step they
//! measure.
//!
//! Run with `cargo bench -p bcbf --bench step`; see BENCHMARKS.md for the figures.

use bcbf::backup::{BackupPlan, MpcBackup, Schedule};
use bcbf::barrier::AlwaysSet;
use bcbf::dynamics::{DoubleIntegrator, Plant};
use bcbf::filter::{FilterQp, SafetyFilter};
use bcbf::scenario::Scenario;
use bcbf::sensitivity::RolloutWork;
use bcbf::settings::{InputBounds, Settings, SolverSettings};
use bcbf::sim::{simulate, Reference, Sinusoid};
use bcbf::solver::{ConicSolver, QpSolver};
use bcbf::spec::{Predicate, Task};
use criterion::{criterion_group, criterion_main, BatchSize, BenchmarkId, Criterion};
use std::hint::black_box;
use std::time::{Duration, Instant};

/// A scenario and its recorded control instants.
struct Case {
    plant: DoubleIntegrator,
    task: Task,
    settings: Settings,
    bounds: InputBounds,
    /// `(t, x, u_ref)` of every control step of the window.
    steps: Vec<(f64, Vec<f64>, Vec<f64>)>,
}

impl Case {
    /// The paper's Section V scenario with `extra_always` far-away obstacles (windows `[0, 6]`)
    /// and `extra_eventually` more targets around target 1 (same window), recorded for `window`
    /// control steps.
    fn paper(
        settings: Settings,
        extra_always: usize,
        extra_eventually: usize,
        window: usize,
    ) -> Self {
        let plant = DoubleIntegrator::planar();
        let p = ["px", "py"];
        let mut builder = Task::builder(plant.state_names()).always(
            0.0,
            6.0,
            Predicate::ball_outside(&p, &[5.0, 2.0], 1.5),
        );
        for i in 0..extra_always {
            let c = [-20.0 - 3.0 * i as f64, -20.0];
            builder = builder.always(0.0, 6.0, Predicate::ball_outside(&p, &c, 1.0));
        }
        builder = builder.eventually(0.2, 3.0, Predicate::ball_inside(&p, &[2.0, 4.0], 1.0));
        for i in 0..extra_eventually {
            let r = 1.0 + 0.1 * (i + 1) as f64;
            builder = builder.eventually(0.2, 3.0, Predicate::ball_inside(&p, &[2.0, 4.0], r));
        }
        let task = builder
            .eventually(3.2, 6.0, Predicate::ball_inside(&p, &[6.0, 5.0], 1.0))
            .build()
            .expect("a valid task");
        let bounds = InputBounds::symmetric(2, 5.0);
        let mut case = Case {
            plant,
            task,
            settings,
            bounds,
            steps: Vec::new(),
        };
        case.record(window);
        case
    }

    fn filter(&self) -> SafetyFilter {
        self.filter_with(&self.settings.solver)
    }

    /// [`Case::filter_with`], prepared at the window's first instant as a run is before its loop
    /// (`SafetyFilter::prepare`: the supervisor's first plan, untimed).
    fn prepared_with(&self, solver: &SolverSettings) -> SafetyFilter {
        let mut filter = self.filter_with(solver);
        let (t, x, _) = &self.steps[0];
        filter.prepare(&self.plant, *t, x);
        filter
    }

    /// The case's filter with other solvers.
    fn filter_with(&self, solver: &SolverSettings) -> SafetyFilter {
        let settings = Settings {
            solver: solver.clone(),
            ..self.settings.clone()
        };
        SafetyFilter::new(
            &self.plant,
            self.task.clone(),
            settings,
            self.bounds.clone(),
        )
        .expect("a valid scenario")
    }

    /// Simulates the closed loop (which prepares the filter) and keeps its first `window` control
    /// instants.
    fn record(&mut self, window: usize) {
        let mut filter = self.filter();
        let duration = window as f64 * self.settings.dt;
        let reference = Sinusoid::paper();
        let run = simulate(&self.plant, &mut filter, &reference, &[0.0; 4], duration)
            .expect("the run completes");
        self.steps = run
            .steps
            .iter()
            .map(|s| {
                let mut u_ref = vec![0.0; 2];
                reference.eval(s.t, &s.x, &mut u_ref);
                (s.t, s.x.clone(), u_ref)
            })
            .collect();
    }

    /// Total time of `iters` replayed control steps of the whole filter.
    fn time_steps(&self, iters: u64) -> Duration {
        self.time_steps_with(iters, &self.settings.solver)
    }

    /// [`Case::time_steps`] with other solvers, on the same recorded control instants.
    fn time_steps_with(&self, iters: u64, solver: &SolverSettings) -> Duration {
        let mut filter = self.prepared_with(solver);
        let mut u = vec![0.0; 2];
        let mut total = Duration::ZERO;
        let mut i = 0;
        for _ in 0..iters {
            if i == self.steps.len() {
                filter = self.prepared_with(solver);
                i = 0;
            }
            let (t, x, u_ref) = &self.steps[i];
            let start = Instant::now();
            black_box(filter.step(&self.plant, *t, x, u_ref, &mut u));
            total += start.elapsed();
            i += 1;
        }
        total
    }
}

/// The MPC backup of target 1 alone, replayed over the control steps where it runs.
fn bench_backup(c: &mut Criterion, case: &Case) {
    let part = case
        .task
        .eventually_indices()
        .next()
        .expect("an Eventually part");
    let p = &case.task.parts()[part];
    let s = &case.settings;
    let schedule = Schedule::new(p.a, p.b, s.lead, s.horizon);
    let always = AlwaysSet::new(&case.task, s.kappa, s.gamma_always, 4);
    let steps: Vec<_> = case
        .steps
        .iter()
        .filter(|(t, ..)| schedule.is_running(*t))
        .collect();
    let new = || MpcBackup::new(part, p.formula.clone(), schedule, s, 4, 2);
    c.bench_function("paper/backup_solve", |b| {
        b.iter_custom(|iters| {
            let mut backup = new();
            let mut total = Duration::ZERO;
            let mut i = 0;
            for _ in 0..iters {
                if i == steps.len() {
                    backup = new();
                    i = 0;
                }
                let (t, x, _) = steps[i];
                let start = Instant::now();
                black_box(backup.solve(&case.plant, x, *t, &always, &case.bounds));
                total += start.elapsed();
                i += 1;
            }
            total
        })
    });
}

/// Re-rolling a `K`-stage plan: states, `S_k` and `D_k`.
fn bench_sensitivity(c: &mut Criterion, case: &Case) {
    let k = case.settings.stages;
    let mut plan = BackupPlan::new(4, 2, k);
    for (i, u) in plan.inputs.iter_mut().enumerate() {
        *u = (i as f64 * 0.7).sin() * 3.0;
    }
    let mut work = RolloutWork::new(4, 2);
    let x0 = [0.5, 1.0, 1.5, -0.5];
    c.bench_function("paper/sensitivity", |b| {
        b.iter(|| plan.rollout(&case.plant, black_box(&x0), 0.1, &mut work))
    });
}

/// The filter QPs of the paper run, solved by each solver in turn.
fn bench_filter(c: &mut Criterion, case: &Case) {
    let mut filter = case.filter();
    let mut u = vec![0.0; 2];
    let qps: Vec<(FilterQp, Vec<f64>)> = case
        .steps
        .iter()
        .map(|(t, x, u_ref)| {
            filter.step(&case.plant, *t, x, u_ref, &mut u);
            (filter.qp().clone(), u_ref.clone())
        })
        .collect();
    let mut group = c.benchmark_group("paper/filter_qp");
    for solver in [QpSolver::ActiveSet, QpSolver::Clarabel] {
        group.bench_function(BenchmarkId::from_parameter(solver.name()), |b| {
            let mut qps = qps.clone();
            for (qp, _) in &mut qps {
                qp.set_solver(solver);
            }
            let mut i = 0;
            b.iter(|| {
                let count = qps.len();
                let (qp, u_ref) = &mut qps[i % count];
                i += 1;
                black_box(qp.solve(u_ref, &case.bounds, &mut u))
            })
        });
    }
    group.finish();
}

fn paper(c: &mut Criterion) {
    let case = Case::paper(Settings::defaults(2), 0, 0, 600);
    c.bench_function("paper/step", |b| {
        b.iter_custom(|iters| case.time_steps(iters))
    });
    // The same replay with the MPC's convex subproblems on Clarabel alone.
    c.bench_function("paper/step_clarabel", |b| {
        let clarabel = SolverSettings {
            conic: ConicSolver::Clarabel,
            ..case.settings.solver.clone()
        };
        b.iter_custom(|iters| case.time_steps_with(iters, &clarabel))
    });
    // The filter alone, without the remaining-task supervisor (docs/method.md).
    let alone = Case::paper(
        Settings {
            supervisor: bcbf::settings::SupervisorMode::None,
            ..Settings::defaults(2)
        },
        0,
        0,
        600,
    );
    c.bench_function("paper/step_without_supervisor", |b| {
        b.iter_custom(|iters| alone.time_steps(iters))
    });
    // The supervisor's first plan, made before the loop (`SafetyFilter::prepare`).
    c.bench_function("paper/prepare", |b| {
        b.iter_batched(
            || case.filter(),
            |mut filter| black_box(filter.prepare(&case.plant, 0.0, &[0.0; 4])),
            BatchSize::SmallInput,
        )
    });
    bench_backup(c, &case);
    bench_sensitivity(c, &case);
    bench_filter(c, &case);
}

/// The first second of the paper scenario (target 1's backup, from its cold start) in each family.
const FAMILY_WINDOW: usize = 100;

/// The default settings without the remaining-task supervisor: the scaling families, the feedback
/// backups and the nonlinear models measure the filter's own step (its backups and QP), which the
/// supervisor's rollouts and planner searches would otherwise dominate.
fn alone() -> Settings {
    Settings {
        supervisor: bcbf::settings::SupervisorMode::None,
        ..Settings::defaults(2)
    }
}

fn scaling(c: &mut Criterion) {
    let mut group = c.benchmark_group("scaling/stages");
    for k in [10, 20, 40, 80] {
        let settings = Settings {
            stages: k,
            ..alone()
        };
        let case = Case::paper(settings, 0, 0, FAMILY_WINDOW);
        group.bench_function(BenchmarkId::from_parameter(k), |b| {
            b.iter_custom(|iters| case.time_steps(iters))
        });
    }
    group.finish();
    let mut group = c.benchmark_group("scaling/always_parts");
    for parts in [1, 4, 16, 64] {
        let case = Case::paper(alone(), parts - 1, 0, FAMILY_WINDOW);
        group.bench_function(BenchmarkId::from_parameter(parts), |b| {
            b.iter_custom(|iters| case.time_steps(iters))
        });
    }
    group.finish();
    let mut group = c.benchmark_group("scaling/eventually_parts");
    for parts in [1, 2, 4, 8] {
        let case = Case::paper(alone(), 0, parts - 1, FAMILY_WINDOW);
        group.bench_function(BenchmarkId::from_parameter(parts), |b| {
            b.iter_custom(|iters| case.time_steps(iters))
        });
    }
    group.finish();
}

/// The whole paper scenario (600 steps) with feedback backups for both targets
/// (`controller.feedback_parts = [2, 3]`), the filter alone, against the same scenario with MPC
/// backups in `paper/step_without_supervisor`.
fn feedback(c: &mut Criterion) {
    let settings = Settings {
        feedback_parts: vec![2, 3],
        ..alone()
    };
    let case = Case::paper(settings, 0, 0, 600);
    c.bench_function("feedback/step", |b| {
        b.iter_custom(|iters| case.time_steps(iters))
    });
}

/// The kinematic unicycle written as an expression model (`kind = "expression"`,
/// docs/models.md), for `nonlinear/unicycle_step_expression`.
const UNICYCLE_EXPRESSION: &str = r#"[model]
kind = "expression"
states = ["px", "py", "theta"]
inputs = ["v", "omega"]
position = ["px", "py"]
f = ["0", "0", "0"]
g = [["cos(theta)", "0"], ["sin(theta)", "0"], ["0", "1"]]
brake = ["0", "0"]
"#;

/// The whole closed loop of `scenarios/unicycle.toml` (600 steps), replayed as the paper's is,
/// with the built-in model (`nonlinear/unicycle_step`) and with the same model written as
/// expressions (`nonlinear/unicycle_step_expression`), on the same recorded steps; the filter
/// alone (`controller.supervisor = "none"`).
fn nonlinear(c: &mut Criterion) {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenarios/unicycle.toml");
    let text = std::fs::read_to_string(path).expect("the shipped unicycle scenario");
    let sets = ["controller.supervisor=\"none\"".to_string()];
    let scenario = Scenario::from_toml(&text, path, &sets).expect("a valid scenario");
    let run = scenario
        .simulate(&mut scenario.filter().expect("a valid filter"))
        .expect("the run completes");
    let start = text.find("[model]").expect("a [model] table");
    let end = start
        + 1
        + text[start + 1..]
            .find("\n[")
            .expect("a table after [model]");
    let expression_text = format!("{}{UNICYCLE_EXPRESSION}\n{}", &text[..start], &text[end..]);
    let expression =
        Scenario::from_toml(&expression_text, path, &sets).expect("a valid expression scenario");
    for (name, scenario) in [
        ("nonlinear/unicycle_step", &scenario),
        ("nonlinear/unicycle_step_expression", &expression),
    ] {
        let plant = scenario.plant.as_ref();
        let filter = || scenario.filter().expect("a valid filter");
        let m = plant.input_dim();
        c.bench_function(name, |b| {
            b.iter_custom(|iters| {
                let mut f = filter();
                let mut u = vec![0.0; m];
                let mut total = Duration::ZERO;
                let mut i = 0;
                for _ in 0..iters {
                    if i == run.steps.len() {
                        f = filter();
                        i = 0;
                    }
                    let s = &run.steps[i];
                    let start = Instant::now();
                    black_box(f.step(plant, s.t, &s.x, &s.u_ref, &mut u));
                    total += start.elapsed();
                    i += 1;
                }
                total
            })
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(20)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(4));
    targets = paper, scaling, feedback, nonlinear
}
criterion_main!(benches);
