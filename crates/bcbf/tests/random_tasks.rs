//! Random tasks through the whole pipeline: the filter never panics, every applied input is within
//! the bounds, and the monitor's verdict is well formed. (Satisfaction is not asserted: a random
//! task may be impossible.)

use bcbf::dynamics::{DoubleIntegrator, Plant};
use bcbf::filter::SafetyFilter;
use bcbf::monitor;
use bcbf::settings::{InputBounds, Settings};
use bcbf::sim::{simulate, Sinusoid};
use bcbf::spec::{Predicate, StateFormula, Task, Temporal};
use proptest::prelude::*;

/// A random predicate over the position: ball, box or half-plane, inside or outside.
fn predicate() -> impl Strategy<Value = Predicate> {
    let p = ["px", "py"];
    let centre = (-1.0..6.0f64, -1.0..6.0f64);
    prop_oneof![
        (centre.clone(), 0.3..2.0f64, any::<bool>()).prop_map(move |((x, y), r, inside)| {
            if inside {
                Predicate::ball_inside(&p, &[x, y], r)
            } else {
                Predicate::ball_outside(&p, &[x, y], r)
            }
        }),
        (centre.clone(), 0.3..2.0f64, 0.3..2.0f64, any::<bool>()).prop_map(
            move |((x, y), w, h, inside)| {
                let (lo, hi) = ([x, y], [x + w, y + h]);
                if inside {
                    Predicate::box_inside(&p, &lo, &hi)
                } else {
                    Predicate::box_outside(&p, &lo, &hi)
                }
            }
        ),
        (-1.0..1.0f64, -1.0..1.0f64, -2.0..8.0f64).prop_map(move |(nx, ny, d)| {
            let n = if nx.abs() + ny.abs() < 0.1 {
                [1.0, 0.0]
            } else {
                [nx, ny]
            };
            Predicate::half_plane(&p, &n, d)
        }),
    ]
}

/// One part: operator, window inside [0, 2], one or two predicates.
fn part() -> impl Strategy<Value = (bool, f64, f64, Vec<Predicate>)> {
    (
        any::<bool>(),
        0.0..1.0f64,
        0.3..1.0f64,
        proptest::collection::vec(predicate(), 1..=2),
    )
        .prop_map(|(always, a, len, preds)| (always, a, (a + len).min(2.0), preds))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn random_tasks_never_panic(
        parts in proptest::collection::vec(part(), 1..=3),
        limit in 1.0..10.0f64,
        x0 in proptest::collection::vec(-1.0..3.0f64, 4),
    ) {
        let plant = DoubleIntegrator::planar();
        let mut builder = Task::builder(plant.state_names());
        for (always, a, b, preds) in &parts {
            let op = if *always { Temporal::Always } else { Temporal::Eventually };
            builder = builder.part(op, *a, *b, StateFormula::all(preds.clone()), None);
        }
        let task = builder.build().unwrap();
        let mut settings = Settings::defaults(2);
        // T must satisfy a − t₀ ≤ T ≤ b − t₀ for every Eventually part; the shortest window decides.
        settings.horizon = task
            .parts()
            .iter()
            .filter(|p| p.op == Temporal::Eventually)
            .map(|p| p.b - (p.a - settings.lead).max(0.0))
            .fold(2.0, f64::min);
        settings.dt = 0.02;
        settings.substeps = 4;
        let bounds = InputBounds::symmetric(2, limit);
        let mut filter = match SafetyFilter::new(&plant, task.clone(), settings, bounds) {
            Ok(f) => f,
            Err(e) => {
                // Only the horizon consistency check may reject a random task.
                prop_assert!(e.to_string().contains("a − t₀ ≤ T ≤ b − t₀"), "{e}");
                return Ok(());
            }
        };
        let run = simulate(&plant, &mut filter, &Sinusoid::paper(), &x0, 2.0).expect("finite run");
        for s in &run.steps {
            for u in &s.u {
                prop_assert!(u.is_finite() && u.abs() <= limit + 1e-9, "u = {u}");
            }
        }
        let verdict = monitor::evaluate(&task, &run.sample_times, &run.samples).unwrap();
        prop_assert_eq!(verdict.parts.len(), task.parts().len());
        for p in &verdict.parts {
            prop_assert!(!p.robustness.is_nan());
            prop_assert_eq!(p.satisfied, p.robustness >= 0.0);
        }
        prop_assert_eq!(verdict.satisfied, verdict.parts.iter().all(|p| p.satisfied));
    }
}
