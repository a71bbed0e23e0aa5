//! Properties of the Always set `h_G(x, t)` (docs/method.md): inactive parts are left out of the smooth
//! minimum (never counted as `h = 0`), windows are closed at both ends, and with no active part
//! there is no constraint.

use bcbf::barrier::AlwaysSet;
use bcbf::spec::{Predicate, StateFormula, Task};
use proptest::prelude::*;

const NAMES: [&str; 4] = ["px", "py", "vx", "vy"];
const KAPPA: f64 = 10.0;
const GAMMA: f64 = 5.0;

/// Obstacle A (active on [0, 1]) and obstacle B (active on [2, 3]).
fn obstacles(ca: [f64; 2], cb: [f64; 2]) -> (Predicate, Predicate, AlwaysSet) {
    let a = Predicate::ball_outside(&["px", "py"], &ca, 1.0);
    let b = Predicate::ball_outside(&["px", "py"], &cb, 1.5);
    let task = Task::builder(&NAMES)
        .always(0.0, 1.0, a)
        .always(2.0, 3.0, b)
        .eventually(
            0.5,
            2.5,
            Predicate::ball_inside(&["px", "py"], &[9.0, 9.0], 1.0),
        )
        .build()
        .unwrap();
    let pa = task.parts()[0].formula.literals()[0].clone();
    let pb = task.parts()[1].formula.literals()[0].clone();
    (pa, pb, AlwaysSet::new(&task, KAPPA, GAMMA, 4))
}

fn state() -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(-6.0..6.0f64, 4)
}

fn centre() -> impl Strategy<Value = [f64; 2]> {
    (-5.0..5.0f64, -5.0..5.0f64).prop_map(|(a, b)| [a, b])
}

proptest! {
    #![proptest_config(ProptestConfig { failure_persistence: None, ..ProptestConfig::with_cases(64) })]

    /// While only part A is active, `h_G` and its gradient are exactly A's (a single predicate), and
    /// likewise for B; between the windows there is no constraint (`None`).
    #[test]
    fn only_active_parts_count(x in state(), ca in centre(), cb in centre(), s in 0.0..1.0f64) {
        let (pa, pb, mut set) = obstacles(ca, cb);
        let (mut g, mut ga) = (vec![f64::NAN; 4], vec![0.0; 4]);
        let t_a = s; // in [0, 1]
        let h = set.value_grad(&x, t_a, &mut g).expect("A active");
        prop_assert_eq!(h, pa.value_grad(&x, &mut ga));
        prop_assert_eq!(&g, &ga);
        let t_b = 2.0 + s; // in [2, 3]
        let h = set.value_grad(&x, t_b, &mut g).expect("B active");
        prop_assert_eq!(h, pb.value_grad(&x, &mut ga));
        prop_assert_eq!(&g, &ga);
        let t_gap = 1.0 + 1e-6 + s * (1.0 - 2e-6); // strictly inside (1, 2)
        prop_assert_eq!(set.value_grad(&x, t_gap, &mut g), None);
        prop_assert!(!set.any_active(t_gap));
        prop_assert_eq!(set.value_grad(&x, 3.0 + 1e-6 + s, &mut g), None);
    }

    /// An inactive part never lowers `h_G`, however deep inside its obstacle the state is: the
    /// value equals the active part's and is positive whenever that part is satisfied.
    #[test]
    fn inactive_part_never_makes_h_negative(x in state(), t in 0.0..1.0f64) {
        // B is centred on the state itself (h_B = −2.25), A is far away (h_A ≫ 0).
        let far = [x[0] + 20.0, x[1] - 20.0];
        let (pa, pb, mut set) = obstacles(far, [x[0], x[1]]);
        prop_assert!(pb.value(&x) < 0.0);
        let mut g = vec![0.0; 4];
        let h = set.value_grad(&x, t, &mut g).unwrap();
        prop_assert!(h > 0.0, "h_G = {h} with only the satisfied part A active");
        prop_assert_eq!(h, pa.value(&x));
    }

    /// With both parts active (overlapping windows) `h_G` is their smooth minimum: within
    /// `[min − ln 2/κ, min]`.
    #[test]
    fn overlapping_parts_use_smooth_min(x in state(), ca in centre(), cb in centre(), t in 1.0..2.0f64) {
        let a = Predicate::ball_outside(&["px", "py"], &ca, 1.0);
        let b = Predicate::ball_outside(&["px", "py"], &cb, 1.5);
        let task = Task::builder(&NAMES).always(0.0, 2.0, a).always(1.0, 3.0, b).build().unwrap();
        let mut set = AlwaysSet::new(&task, KAPPA, GAMMA, 4);
        let mut g = vec![0.0; 4];
        let h = set.value_grad(&x, t, &mut g).unwrap();
        let min = task.parts().iter().map(|p| p.formula.value(&x)).fold(f64::INFINITY, f64::min);
        prop_assert!(h <= min + 1e-12 && h >= min - 2f64.ln() / KAPPA - 1e-12, "h {h} min {min}");
        // It is the same as the smooth minimum of the flattened conjunction.
        let both = StateFormula::all(vec![
            task.parts()[0].formula.literals()[0].clone(),
            task.parts()[1].formula.literals()[0].clone(),
        ]);
        let (mut g2, mut s) = (vec![0.0; 4], vec![0.0; 4]);
        let h2 = both.smooth_value(&x, KAPPA, &mut g2, &mut s);
        prop_assert!((h - h2).abs() <= 1e-12 * (1.0 + h.abs()));
    }
}

/// Windows are closed at both ends: each part is active at exactly `a` and `b`, not just after `b`.
#[test]
fn windows_are_closed_at_both_ends() {
    let (pa, pb, mut set) = obstacles([0.0, 0.0], [4.0, 4.0]);
    let x = [2.0, 2.0, 0.0, 0.0];
    let mut g = vec![0.0; 4];
    assert_eq!(set.value_grad(&x, 0.0, &mut g), Some(pa.value(&x)));
    assert_eq!(set.value_grad(&x, 1.0, &mut g), Some(pa.value(&x)));
    assert_eq!(set.value_grad(&x, 2.0, &mut g), Some(pb.value(&x)));
    assert_eq!(set.value_grad(&x, 3.0, &mut g), Some(pb.value(&x)));
    assert_eq!(set.value_grad(&x, 1.0 + 1e-6, &mut g), None);
    assert_eq!(set.value_grad(&x, 2.0 - 1e-6, &mut g), None);
    assert_eq!(set.value_grad(&x, 3.0 + 1e-6, &mut g), None);
    assert_eq!(set.value_grad(&x, -1e-6, &mut g), None);
    // Node times computed as t + kΔ that round just past a window end still count.
    let t = 1.0 + f64::EPSILON; // the next float after 1.0, as a rounded 0.05 · 20 might give
    assert!(t > 1.0);
    assert!(set.value_grad(&x, t, &mut g).is_some());
}

/// `value_grad_during(t0, t1)` takes every part whose closed window meets `[t0, t1]` (touching at an
/// end counts), and equals `value_grad(t)` for `t0 = t1 = t`.
#[test]
fn value_grad_during_takes_parts_meeting_the_interval() {
    let (pa, pb, mut set) = obstacles([0.0, 0.0], [4.0, 4.0]);
    let x = [2.0, 1.0, 0.0, 0.0];
    let mut g = vec![0.0; 4];
    assert_eq!(
        set.value_grad_during(&x, 1.5, 2.0, &mut g),
        Some(pb.value(&x))
    );
    assert_eq!(
        set.value_grad_during(&x, 3.0, 3.5, &mut g),
        Some(pb.value(&x))
    );
    assert_eq!(
        set.value_grad_during(&x, -0.5, 0.0, &mut g),
        Some(pa.value(&x))
    );
    assert_eq!(
        set.value_grad_during(&x, 1.0 + 1e-6, 2.0 - 1e-6, &mut g),
        None
    );
    assert_eq!(set.value_grad_during(&x, 3.0 + 1e-6, 9.0, &mut g), None);
    // Both windows meet [0.5, 2.5]: the smooth minimum of both.
    let both = set.value_grad_during(&x, 0.5, 2.5, &mut g).unwrap();
    let min = pa.value(&x).min(pb.value(&x));
    assert!(both <= min && both >= min - 2f64.ln() / KAPPA);
    for t in [0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 3.5] {
        let mut g2 = vec![0.0; 4];
        let during = set.value_grad_during(&x, t, t, &mut g);
        assert_eq!(during, set.value_grad(&x, t, &mut g2));
        if during.is_some() {
            assert_eq!(g, g2); // (the gradient is unspecified when there is no constraint)
        }
    }
}

/// `any_active_within` sees a window opening inside `[t0, t1]`, and `alpha(h) = γ_G h`.
#[test]
fn activity_queries_and_alpha() {
    let (_, _, set) = obstacles([0.0, 0.0], [4.0, 4.0]);
    assert_eq!(set.parts().len(), 2);
    assert_eq!(set.literal_count(), 2);
    assert!(set.any_active_within(1.2, 2.0));
    assert!(set.any_active_within(1.5, 2.5));
    assert!(!set.any_active_within(1.2, 1.9));
    assert!(!set.any_active_within(3.1, 9.0));
    assert!(set.any_active(0.5) && !set.any_active(1.5) && set.any_active(2.5));
    assert_eq!(set.alpha(0.3), GAMMA * 0.3);
    assert_eq!(set.alpha(-2.0), GAMMA * -2.0);
}

/// A task with no Always part never yields an Always constraint.
#[test]
fn no_always_part_means_no_constraint() {
    let task = Task::builder(&NAMES)
        .eventually(
            0.0,
            5.0,
            Predicate::ball_inside(&["px", "py"], &[1.0, 1.0], 1.0),
        )
        .build()
        .unwrap();
    let mut set = AlwaysSet::new(&task, KAPPA, GAMMA, 4);
    let mut g = vec![0.0; 4];
    for t in [0.0, 1.0, 5.0] {
        assert_eq!(set.value_grad(&[0.0; 4], t, &mut g), None);
    }
    assert!(!set.any_active_within(0.0, 10.0));
}
