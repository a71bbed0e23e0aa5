//! Properties of the monitor (docs/method.md): it agrees with a hand-computed constant-velocity trace,
//! its robustness sign equals satisfaction, and it refuses traces it cannot evaluate.

use bcbf::monitor::{evaluate, window_start_violations, MonitorError};
use bcbf::spec::{Predicate, Task, Temporal};
use proptest::prelude::*;

const NAMES: [&str; 4] = ["px", "py", "vx", "vy"];

/// Samples `t_k = k / 20` for `k = 0..=80` (0 to 4 s) of `p(t) = (t, 0)`, `v = (1, 0)`.
fn straight_line() -> (Vec<f64>, Vec<f64>) {
    let times: Vec<f64> = (0..=80).map(|k| k as f64 / 20.0).collect();
    let states = times.iter().flat_map(|&t| [t, 0.0, 1.0, 0.0]).collect();
    (times, states)
}

/// The hand-computed trace: a robot moving along `p(t) = (t, 0)`.
///
/// - Obstacle `G[0, 4] ‖p − (2, 1)‖² ≥ 0.5²`: `h(t) = (t − 2)² + 1 − 0.25`, smallest at `t = 2`
///   (a sample, k = 40): `min_h = 0.75`, critical time 2.
/// - Target `F[1, 4] ‖p − (3, 0.3)‖² ≤ 0.52²`: `h(t) = 0.2704 − 0.09 − (t − 3)² = 0.1804 − (t − 3)²`,
///   `≥ 0` iff `|t − 3| ≤ √0.1804 = 0.42474…`, i.e. from `t = 2.5753`; the first sample there is
///   `t = 2.6` (k = 52). The maximum is at `t = 3` (k = 60): robustness 0.1804.
/// - Early target `F[0, 1]` of the same ball: the best sample is `t = 1` (k = 20), robustness
///   `0.1804 − 4 = −3.8196`: violated, never reached.
#[test]
fn monitor_agrees_with_hand_computation() {
    let (times, states) = straight_line();
    let task = Task::builder(&NAMES)
        .always(
            0.0,
            4.0,
            Predicate::ball_outside(&["px", "py"], &[2.0, 1.0], 0.5),
        )
        .eventually(
            1.0,
            4.0,
            Predicate::ball_inside(&["px", "py"], &[3.0, 0.3], 0.52),
        )
        .eventually(
            0.0,
            1.0,
            Predicate::ball_inside(&["px", "py"], &[3.0, 0.3], 0.52),
        )
        .build()
        .unwrap();
    let v = evaluate(&task, &times, &states).unwrap();
    assert_eq!(v.parts.len(), 3);

    let g = &v.parts[0];
    assert_eq!(g.op, Temporal::Always);
    assert_eq!(g.interval, (0.0, 4.0));
    assert_eq!(g.samples, 81);
    assert!((g.robustness - 0.75).abs() < 1e-12, "{}", g.robustness);
    assert_eq!(g.min_h, Some(g.robustness));
    assert_eq!(g.critical_time, 2.0);
    assert!(g.satisfied);
    assert_eq!(g.reach_time, None);

    let f = &v.parts[1];
    assert_eq!(f.op, Temporal::Eventually);
    assert_eq!(f.samples, 61); // k = 20..=80
    let h_max = 0.52f64.powi(2) - 0.3f64.powi(2);
    assert!((f.robustness - h_max).abs() < 1e-12, "{}", f.robustness);
    assert_eq!(f.critical_time, 3.0);
    let entry = 3.0 - h_max.sqrt(); // 2.5753
    assert!(entry > 2.55 && entry < 2.6);
    assert_eq!(f.reach_time, Some(times[52]));
    assert!(f.satisfied);
    assert_eq!(f.min_h, None);

    let early = &v.parts[2];
    assert_eq!(early.samples, 21); // k = 0..=20
    assert!((early.robustness - (h_max - 4.0)).abs() < 1e-12);
    assert_eq!(early.critical_time, 1.0);
    assert_eq!(early.reach_time, None);
    assert!(!early.satisfied);

    // The task: the minimum over parts, satisfied only if all parts are.
    assert!(!v.satisfied);
    assert_eq!(v.robustness, early.robustness);
}

/// A violated Always part: the line `p = (t, 0)` crosses the obstacle `‖p − (2, 0.3)‖ ≥ 0.5`; the
/// deepest point is `t = 2` with `h = 0.09 − 0.25 = −0.16`.
#[test]
fn violated_obstacle_is_reported() {
    let (times, states) = straight_line();
    let task = Task::builder(&NAMES)
        .always(
            0.0,
            4.0,
            Predicate::ball_outside(&["px", "py"], &[2.0, 0.3], 0.5),
        )
        .build()
        .unwrap();
    let v = evaluate(&task, &times, &states).unwrap();
    assert!(!v.satisfied);
    assert!((v.robustness - (0.09 - 0.25)).abs() < 1e-12);
    assert_eq!(v.parts[0].critical_time, 2.0);
    // The same window restricted to [0, 1] never comes within 1 of the centre: h(1) = 1 + 0.09 − 0.25.
    let task = Task::builder(&NAMES)
        .always(
            0.0,
            1.0,
            Predicate::ball_outside(&["px", "py"], &[2.0, 0.3], 0.5),
        )
        .build()
        .unwrap();
    let v = evaluate(&task, &times, &states).unwrap();
    assert!(v.satisfied);
    assert!((v.robustness - 0.84).abs() < 1e-12);
    assert_eq!(v.parts[0].critical_time, 1.0);
}

/// Windows are closed: an Eventually part met only at its window's last sample, and an Always
/// part violated only at its first sample, count that sample.
#[test]
fn window_ends_are_inclusive() {
    let (times, states) = straight_line();
    let px_at_least = |c: f64| Predicate::half_plane(&["px"], &[-1.0], -c); // −px ≤ −c
    let task = Task::builder(&NAMES)
        // px ≥ 2 holds from t = 2 on: F[1, 2] is met exactly at its end, with h = 0.
        .eventually(1.0, 2.0, px_at_least(2.0))
        // G[2, 4] px ≥ 2 holds with robustness exactly 0 at its first sample.
        .always(2.0, 4.0, px_at_least(2.0))
        // G[1.95, 4] px ≥ 2 fails only at its first sample t = 1.95 (h = −0.05).
        .always(times[39], 4.0, px_at_least(2.0))
        .build()
        .unwrap();
    let v = evaluate(&task, &times, &states).unwrap();
    assert_eq!(v.parts[0].reach_time, Some(2.0));
    assert_eq!(v.parts[0].robustness, 0.0);
    assert!(v.parts[0].satisfied);
    assert_eq!(v.parts[1].robustness, 0.0);
    assert_eq!(v.parts[1].critical_time, 2.0);
    assert!(v.parts[1].satisfied);
    assert_eq!(v.parts[2].robustness, times[39] - 2.0);
    assert_eq!(v.parts[2].critical_time, times[39]);
    assert!(!v.parts[2].satisfied);
}

fn trace() -> impl Strategy<Value = (Vec<f64>, Vec<f64>)> {
    prop::collection::vec((0.0..0.2f64, prop::array::uniform4(-3.0..3.0f64)), 30..60).prop_map(
        |s| {
            let mut t = 0.0;
            let mut times = Vec::new();
            let mut states = Vec::new();
            for (dt, x) in s {
                times.push(t);
                states.extend_from_slice(&x);
                t += dt;
            }
            // Make sure the trace covers [0, 3].
            let last = *times.last().unwrap();
            if last < 3.0 {
                times.push(3.0);
                states.extend_from_slice(&[0.0; 4]);
            }
            (times, states)
        },
    )
}

proptest! {
    #![proptest_config(ProptestConfig { failure_persistence: None, ..ProptestConfig::with_cases(64) })]

    /// On random traces every part's and the task's robustness sign equals satisfaction, G is the
    /// minimum and F the maximum of `h` over the window's samples, and an F part is reached exactly
    /// when it is satisfied (at a sample where `h ≥ 0`).
    #[test]
    fn robustness_sign_equals_satisfaction((times, states) in trace(), c in prop::array::uniform2(-2.0..2.0f64), r in 0.2..2.0f64) {
        let task = Task::builder(&NAMES)
            .always(0.5, 2.0, Predicate::ball_outside(&["px", "py"], &c, r))
            .eventually(1.0, 3.0, Predicate::ball_inside(&["px", "vy"], &c, r))
            .build()
            .unwrap();
        let v = evaluate(&task, &times, &states).unwrap();
        for (pv, part) in v.parts.iter().zip(task.parts()) {
            prop_assert_eq!(pv.satisfied, pv.robustness >= 0.0);
            let hs: Vec<(f64, f64)> = times
                .iter()
                .enumerate()
                .filter(|(_, &t)| part.in_window(t))
                .map(|(s, &t)| (t, part.formula.value(&states[4 * s..4 * s + 4])))
                .collect();
            prop_assert_eq!(pv.samples, hs.len());
            match part.op {
                Temporal::Always => {
                    let min = hs.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
                    prop_assert_eq!(pv.robustness, min);
                }
                Temporal::Eventually => {
                    let max = hs.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
                    prop_assert_eq!(pv.robustness, max);
                    let first = hs.iter().find(|p| p.1 >= 0.0).map(|p| p.0);
                    prop_assert_eq!(pv.reach_time, first);
                    prop_assert_eq!(pv.reach_time.is_some(), pv.satisfied);
                }
            }
        }
        prop_assert_eq!(v.satisfied, v.robustness >= 0.0);
        prop_assert_eq!(v.satisfied, v.parts.iter().all(|p| p.satisfied));
    }
}

fn simple_task(a: f64, b: f64) -> Task {
    Task::builder(&NAMES)
        .eventually(
            a,
            b,
            Predicate::ball_inside(&["px", "py"], &[0.0, 0.0], 1.0),
        )
        .build()
        .unwrap()
}

/// A trace that ends before (or starts after) a window is `NotCovered`, with the message naming
/// the part, its window and the trace's span.
#[test]
fn trace_not_covering_a_window_is_an_error() {
    let times = [0.0, 1.0, 2.0];
    let states = [0.0; 12];
    let err = evaluate(&simple_task(1.0, 4.0), &times, &states).unwrap_err();
    assert_eq!(
        err,
        MonitorError::NotCovered {
            part: 1,
            a: 1.0,
            b: 4.0,
            start: 0.0,
            end: 2.0
        }
    );
    assert_eq!(
        err.to_string(),
        "part 1 has window [1, 4] but the trace covers [0, 2]"
    );
    let late = [0.5, 1.0, 2.0];
    assert!(matches!(
        evaluate(&simple_task(0.0, 2.0), &late, &states),
        Err(MonitorError::NotCovered { part: 1, .. })
    ));
    // A window inside the trace's span that holds no sample is not covered either.
    let err = evaluate(&simple_task(1.2, 1.5), &times, &states).unwrap_err();
    assert!(
        matches!(err, MonitorError::NotCovered { a, b, .. } if a == 1.2 && b == 1.5),
        "{err:?}"
    );
}

/// Times going backwards (or NaN) are a `Time` error at the offending index.
#[test]
fn non_monotone_times_are_an_error() {
    let states = [0.0; 16];
    let err = evaluate(&simple_task(0.0, 1.0), &[0.0, 0.5, 0.4, 1.0], &states).unwrap_err();
    assert_eq!(err, MonitorError::Time { index: 2, t: 0.4 });
    assert_eq!(
        err.to_string(),
        "sample 2: time 0.4 is not finite or goes backwards"
    );
    let err = evaluate(&simple_task(0.0, 1.0), &[0.0, f64::NAN, 0.6, 1.0], &states).unwrap_err();
    assert!(
        matches!(err, MonitorError::Time { index: 1, t } if t.is_nan()),
        "{err:?}"
    );
    // Repeated times (a control instant recorded twice) are allowed.
    assert!(evaluate(&simple_task(0.0, 1.0), &[0.0, 0.5, 0.5, 1.0], &states).is_ok());
}

/// A NaN or infinite state value is a `NonFinite` error naming the sample and its time.
#[test]
fn non_finite_states_are_an_error() {
    let times = [0.0, 0.5, 1.0];
    let mut states = [0.0; 12];
    states[4 + 3] = f64::NAN;
    let err = evaluate(&simple_task(0.0, 1.0), &times, &states).unwrap_err();
    assert_eq!(err, MonitorError::NonFinite { index: 1, t: 0.5 });
    assert_eq!(
        err.to_string(),
        "sample 1 (t = 0.5): non-finite state value"
    );
    states[4 + 3] = 0.0;
    states[8] = f64::INFINITY;
    assert_eq!(
        evaluate(&simple_task(0.0, 1.0), &times, &states).unwrap_err(),
        MonitorError::NonFinite { index: 2, t: 1.0 }
    );
}

/// Mismatched lengths and an empty trace are `Shape` errors.
#[test]
fn malformed_traces_are_shape_errors() {
    assert!(matches!(
        evaluate(&simple_task(0.0, 1.0), &[], &[]),
        Err(MonitorError::Shape(_))
    ));
    let err = evaluate(&simple_task(0.0, 1.0), &[0.0, 1.0], &[0.0; 7]).unwrap_err();
    assert!(
        matches!(&err, MonitorError::Shape(m) if m.contains("need 8") && m.contains("got 7")),
        "{err}"
    );
}

/// Assumption 1 is judged at each Always window's start, on the first sample at or after `a`: on
/// `p(t) = (t, 0)`, `G[1.5, 4] px <= 1` starts violated (h = 1 − 1.5 = −0.5 at t = 1.5), while
/// `G[0, 4] px <= 1` and `G[0.5, 4] px <= 3` start satisfied (the first is violated later, which is
/// the monitor's business, not a start violation); a window opening between samples is judged at
/// the next one.
#[test]
fn window_start_violations_follow_assumption_1() {
    let (times, states) = straight_line();
    let task = Task::builder(&NAMES)
        .always(0.0, 4.0, Predicate::half_plane(&["px"], &[1.0], 1.0))
        .always(1.5, 4.0, Predicate::half_plane(&["px"], &[1.0], 1.0))
        .always(0.5, 4.0, Predicate::half_plane(&["px"], &[1.0], 3.0))
        .always(2.01, 4.0, Predicate::half_plane(&["px"], &[1.0], 2.0))
        .build()
        .unwrap();
    let found = window_start_violations(&task, &times, &states);
    assert_eq!(found.len(), 2, "{found:?}");
    assert_eq!((found[0].part, found[0].time), (1, 1.5));
    assert!((found[0].value + 0.5).abs() < 1e-12);
    assert_eq!(found[1].part, 3);
    assert!(
        (found[1].time - 2.05).abs() < 1e-12,
        "next sample after 2.01"
    );
    assert!((found[1].value + 0.05).abs() < 1e-12);
    assert!(found[0].to_string().starts_with(
        "part 2 G[1.5, 4] is violated at its window's start: h = -0.500000 < 0 at t = 1.5"
    ));
    // From an initial state only windows opening at 0 can be judged.
    let at_start = window_start_violations(&task, &[0.0], &[2.0, 0.0, 0.0, 0.0]);
    assert_eq!(at_start.len(), 1);
    assert_eq!(at_start[0].part, 0);
}
