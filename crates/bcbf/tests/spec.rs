//! Properties of predicates, state formulas and the task builder (`spec`): exact gradients,
//! exact negation, the smooth-minimum bounds (16) and the builder's validation errors.

use bcbf::spec::{Predicate, Shape, Side, SpecError, StateFormula, Task, Temporal};
use proptest::prelude::*;

const NAMES: [&str; 4] = ["px", "py", "vx", "vy"];
const FD_STEP: f64 = 1e-6;

fn names() -> Vec<String> {
    NAMES.iter().map(|s| s.to_string()).collect()
}

fn resolved(mut p: Predicate) -> Predicate {
    p.resolve(&names()).expect("valid predicate");
    p
}

/// Central finite-difference gradient of `f` at `x`.
fn fd_grad(x: &[f64], f: impl Fn(&[f64]) -> f64) -> Vec<f64> {
    (0..x.len())
        .map(|j| {
            let (mut xp, mut xm) = (x.to_vec(), x.to_vec());
            xp[j] += FD_STEP;
            xm[j] -= FD_STEP;
            (f(&xp) - f(&xm)) / (2.0 * FD_STEP)
        })
        .collect()
}

fn check_grad(p: &Predicate, x: &[f64]) -> Result<(), TestCaseError> {
    let mut grad = vec![f64::NAN; x.len()]; // must be fully overwritten
    let h = p.value_grad(x, &mut grad);
    prop_assert_eq!(h, p.value(x), "value_grad and value disagree");
    let fd = fd_grad(x, |xx| p.value(xx));
    for (j, (g, d)) in grad.iter().zip(&fd).enumerate() {
        prop_assert!(
            (g - d).abs() <= 1e-6 * (1.0 + g.abs()),
            "{p}: ∂h/∂x{j} = {g}, fd {d}"
        );
    }
    Ok(())
}

/// Gap between the smallest and second-smallest affine piece of a box's `h_inside` at `x`
/// (pieces `q − lower`, `upper − q`), i.e. the distance from a kink.
fn box_kink_gap(idx: &[usize], lower: &[f64], upper: &[f64], x: &[f64]) -> f64 {
    let mut pieces: Vec<f64> = idx
        .iter()
        .enumerate()
        .flat_map(|(k, &i)| [x[i] - lower[k], upper[k] - x[i]])
        .collect();
    pieces.sort_by(f64::total_cmp);
    pieces[1] - pieces[0]
}

fn state() -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(-6.0..6.0f64, 4)
}

fn point2() -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(-4.0..4.0f64, 2)
}

/// A resolved predicate over `(px, py)` or `(px, vy)` of any shape and side, smooth shapes only.
fn smooth_predicate() -> impl Strategy<Value = Predicate> {
    let comps = prop_oneof![Just(["px", "py"]), Just(["px", "vy"])];
    (comps, point2(), 0.2..3.0f64, 0usize..4).prop_map(|(c, v, r, kind)| {
        resolved(match kind {
            0 => Predicate::ball_inside(&c, &v, r),
            1 => Predicate::ball_outside(&c, &v, r),
            2 => Predicate::half_plane(&c, &[v[0] + 0.1, v[1]], r),
            _ => Predicate::half_plane(&c, &[v[0], v[1] - 0.1], -r).negated(),
        })
    })
}

proptest! {
    #![proptest_config(ProptestConfig { failure_persistence: None, ..ProptestConfig::with_cases(64) })]

    /// Ball predicates (inside and outside): `value_grad` is the exact gradient of `value`.
    #[test]
    fn ball_gradients_match_fd(x in state(), c in point2(), r in 0.1..3.0f64) {
        check_grad(&resolved(Predicate::ball_inside(&["px", "py"], &c, r)), &x)?;
        check_grad(&resolved(Predicate::ball_outside(&["px", "py"], &c, r)), &x)?;
        check_grad(&resolved(Predicate::ball_inside(&["vy", "px"], &c, r)), &x)?;
    }

    /// Box predicates (inside and outside): the gradient is exact wherever `h` is differentiable
    /// (random points at least 1e-3 away from a kink), and negation is the outside box.
    #[test]
    fn box_gradients_match_fd(x in state(), lo in point2(), size in prop::collection::vec(0.1..4.0f64, 2)) {
        let up = [lo[0] + size[0], lo[1] + size[1]];
        let inside = resolved(Predicate::box_inside(&["px", "vx"], &lo, &up));
        let outside = resolved(Predicate::box_outside(&["px", "vx"], &lo, &up));
        prop_assume!(box_kink_gap(inside.indices(), &lo, &up, &x) > 1e-3);
        check_grad(&inside, &x)?;
        check_grad(&outside, &x)?;
        prop_assert_eq!(outside.value(&x), -inside.value(&x));
        // Inside iff h ≥ 0.
        let q = [x[0], x[2]];
        let is_in = (0..2).all(|k| lo[k] <= q[k] && q[k] <= up[k]);
        prop_assert_eq!(is_in, inside.value(&x) >= 0.0);
    }

    /// Half-plane predicates and their negations: exact gradient, `h = offset − n·q`.
    #[test]
    fn half_plane_gradients_match_fd(x in state(), n in point2(), d in -3.0..3.0f64) {
        prop_assume!(n[0].abs() + n[1].abs() > 1e-3);
        let p = resolved(Predicate::half_plane(&["py", "vx"], &n, d));
        check_grad(&p, &x)?;
        check_grad(&p.negated(), &x)?;
        let by_hand = d - (n[0] * x[1] + n[1] * x[2]);
        prop_assert!((p.value(&x) - by_hand).abs() <= 1e-12 * (1.0 + by_hand.abs()));
    }

    /// Negation is exact: `h_¬μ = −h_μ` and `∇h_¬μ = −∇h_μ` bit for bit; double negation is identity.
    #[test]
    fn negation_is_exactly_minus_h(x in state(), c in point2(), r in 0.1..3.0f64, kind in 0usize..5) {
        let lo = [c[0] - r, c[1] - 0.5 * r];
        let up = [c[0] + r, c[1] + r];
        let p = resolved(match kind {
            0 => Predicate::ball_inside(&["px", "py"], &c, r),
            1 => Predicate::ball_outside(&["px", "py"], &c, r),
            2 => Predicate::box_inside(&["px", "py"], &lo, &up),
            3 => Predicate::box_outside(&["px", "py"], &lo, &up),
            _ => Predicate::half_plane(&["px", "py"], &c, r),
        });
        let neg = p.negated();
        prop_assert_ne!(neg.side(), p.side());
        let (mut g, mut gn) = (vec![0.0; 4], vec![0.0; 4]);
        let h = p.value_grad(&x, &mut g);
        let hn = neg.value_grad(&x, &mut gn);
        prop_assert_eq!(hn, -h);
        for j in 0..4 {
            prop_assert_eq!(gn[j], -g[j]);
        }
        prop_assert_eq!(&neg.negated(), &p);
    }

    /// The smooth minimum of L ≥ 2 predicates lies in `[min − ln(L)/κ, min]` and its gradient equals
    /// finite differences of it.
    #[test]
    fn smooth_min_bounds_and_gradient(
        x in state(),
        preds in prop::collection::vec(smooth_predicate(), 2..5),
        kappa in 0.5..20.0f64,
    ) {
        let l = preds.len() as f64;
        let formula = StateFormula::all(preds.clone());
        let (mut grad, mut scratch) = (vec![f64::NAN; 4], vec![0.0; 4]);
        let smooth = formula.smooth_value(&x, kappa, &mut grad, &mut scratch);
        let exact = formula.value(&x);
        let min = preds.iter().map(|p| p.value(&x)).fold(f64::INFINITY, f64::min);
        prop_assert_eq!(exact, min);
        let tol = 1e-12 * (1.0 + min.abs());
        prop_assert!(smooth <= min + tol, "smooth {smooth} > min {min}");
        prop_assert!(smooth >= min - l.ln() / kappa - tol, "smooth {smooth} < min − ln L/κ = {}", min - l.ln() / kappa);
        let fd = fd_grad(&x, |xx| {
            let (mut g, mut s) = (vec![0.0; 4], vec![0.0; 4]);
            formula.smooth_value(xx, kappa, &mut g, &mut s)
        });
        for j in 0..4 {
            prop_assert!((grad[j] - fd[j]).abs() <= 1e-5 * (1.0 + grad[j].abs()),
                "∂/∂x{j}: {} vs fd {}", grad[j], fd[j]);
        }
    }

    /// The smooth minimum of one predicate is that predicate's value and gradient, unchanged.
    #[test]
    fn smooth_min_of_one_is_identity(x in state(), p in smooth_predicate(), kappa in 0.5..20.0f64) {
        let (mut g1, mut g2, mut s) = (vec![0.0; 4], vec![0.0; 4], vec![0.0; 4]);
        let v = StateFormula::from(p.clone()).smooth_value(&x, kappa, &mut g1, &mut s);
        prop_assert_eq!(v, p.value_grad(&x, &mut g2));
        prop_assert_eq!(g1, g2);
    }

    /// The smooth minimum stays finite and within its bounds for widely separated values
    /// (the shifted evaluation does not overflow).
    #[test]
    fn smooth_min_is_stable_for_large_values(x in state(), kappa in 1.0..50.0f64, far in 50.0..500.0f64) {
        let near = resolved(Predicate::ball_outside(&["px", "py"], &[x[0] + 0.5, x[1]], 0.1));
        let distant = resolved(Predicate::ball_inside(&["px", "py"], &[x[0], x[1]], far));
        let formula = StateFormula::from(near.clone()).and(distant.clone());
        let (mut g, mut s) = (vec![0.0; 4], vec![0.0; 4]);
        let v = formula.smooth_value(&x, kappa, &mut g, &mut s);
        let min = near.value(&x).min(distant.value(&x));
        prop_assert!(v.is_finite() && g.iter().all(|c| c.is_finite()));
        prop_assert!(v <= min + 1e-9 && v >= min - 2f64.ln() / kappa - 1e-9);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { failure_persistence: None, ..ProptestConfig::with_cases(64) })]

    /// The control value of a box (`smooth_value_grad`) is never above `h_μ`, at most
    /// `smoothing_margin = ln(2d)/κ` below it, and its gradient equals finite differences of it
    /// everywhere (kinks included: it is smooth); for other shapes it is `value_grad` exactly.
    #[test]
    fn smooth_box_is_a_tight_under_approximation(
        x in state(), lo in point2(), size in prop::collection::vec(0.1..4.0f64, 2),
        kappa in 0.5..30.0f64, outside in any::<bool>(),
    ) {
        let up = [lo[0] + size[0], lo[1] + size[1]];
        let p = resolved(if outside {
            Predicate::box_outside(&["px", "vx"], &lo, &up)
        } else {
            Predicate::box_inside(&["px", "vx"], &lo, &up)
        });
        let margin = p.smoothing_margin(kappa);
        prop_assert!((margin - 4f64.ln() / kappa).abs() <= 1e-15);
        let mut g = vec![f64::NAN; 4];
        let hs = p.smooth_value_grad(&x, kappa, &mut g);
        let h = p.value(&x);
        let tol = 1e-12 * (1.0 + h.abs());
        prop_assert!(hs <= h + tol, "smooth {hs} above h {h}");
        prop_assert!(hs >= h - margin - tol, "smooth {hs} below h − margin = {}", h - margin);
        let fd = fd_grad(&x, |xx| p.smooth_value_grad(xx, kappa, &mut [0.0; 4]));
        for j in 0..4 {
            prop_assert!((g[j] - fd[j]).abs() <= 1e-5 * (1.0 + g[j].abs()), "∂/∂x{j}: {} vs fd {}", g[j], fd[j]);
        }
        prop_assert_eq!(g[1], 0.0);
        prop_assert_eq!(g[3], 0.0);
    }

    /// For balls and half-planes the control value is the exact value, with zero margin.
    #[test]
    fn smooth_value_of_smooth_shapes_is_exact(x in state(), p in smooth_predicate(), kappa in 0.5..30.0f64) {
        let (mut g1, mut g2) = (vec![0.0; 4], vec![0.0; 4]);
        prop_assert_eq!(p.smooth_value_grad(&x, kappa, &mut g1), p.value_grad(&x, &mut g2));
        prop_assert_eq!(g1, g2);
        prop_assert_eq!(p.smoothing_margin(kappa), 0.0);
    }

    /// A conjunction with boxes: the smooth minimum lies in `[min − max margin − ln(L)/κ, min]`.
    #[test]
    fn smooth_min_with_boxes_is_bounded(
        x in state(), p in smooth_predicate(), lo in point2(), size in prop::collection::vec(0.1..4.0f64, 2),
        kappa in 0.5..30.0f64,
    ) {
        let up = [lo[0] + size[0], lo[1] + size[1]];
        let b = resolved(Predicate::box_outside(&["py", "vy"], &lo, &up));
        let margin = b.smoothing_margin(kappa);
        let formula = StateFormula::from(p).and(b);
        let (mut g, mut s) = (vec![0.0; 4], vec![0.0; 4]);
        let v = formula.smooth_value(&x, kappa, &mut g, &mut s);
        let min = formula.value(&x);
        let tol = 1e-12 * (1.0 + min.abs());
        prop_assert!(v <= min + tol && v >= min - margin - 2f64.ln() / kappa - tol, "{v} vs min {min}");
    }
}

/// `True` (the empty conjunction) has value `+∞` exactly and a zero gradient.
#[test]
fn truth_is_infinite_with_zero_gradient() {
    let t = StateFormula::truth();
    let (mut g, mut s) = (vec![3.0; 4], vec![0.0; 4]);
    assert_eq!(
        t.smooth_value(&[1.0, 2.0, 3.0, 4.0], 10.0, &mut g, &mut s),
        f64::INFINITY
    );
    assert_eq!(g, vec![0.0; 4]);
    assert_eq!(t.value(&[1.0, 2.0, 3.0, 4.0]), f64::INFINITY);
}

/// Ball, box and half-plane values are the documented formulas at a hand-checked point.
#[test]
fn predicate_values_follow_their_definitions() {
    let x = [1.0, 2.0, 0.5, -1.0];
    // r² − ‖q − c‖² with q = (1, 2), c = (4, 6), r = 2: 4 − (9 + 16) = −21.
    let ball = resolved(Predicate::ball_inside(&["px", "py"], &[4.0, 6.0], 2.0));
    assert_eq!(ball.value(&x), 4.0 - 25.0);
    assert_eq!(ball.negated().value(&x), 21.0);
    // Box [0, 3] × [−2, 0] over (px, vy): pieces 1, 2, 1, 1 → min 1.
    let bx = resolved(Predicate::box_inside(
        &["px", "vy"],
        &[0.0, -2.0],
        &[3.0, 0.0],
    ));
    assert_eq!(bx.value(&x), 1.0);
    // 2·px − py ≤ 3: 3 − (2 − 2) = 3.
    let hp = resolved(Predicate::half_plane(&["px", "py"], &[2.0, -1.0], 3.0));
    assert_eq!(hp.value(&x), 3.0);
}

/// An unknown component name is `UnknownComponent`, and the message lists the known names.
#[test]
fn unknown_component_lists_known_names() {
    let err = Task::builder(&NAMES)
        .always(
            0.0,
            1.0,
            Predicate::ball_outside(&["px", "pz"], &[0.0, 0.0], 1.0),
        )
        .build()
        .unwrap_err();
    assert_eq!(
        err,
        SpecError::UnknownComponent {
            name: "pz".into(),
            known: "px, py, vx, vy".into()
        }
    );
    let msg = err.to_string();
    assert!(msg.contains("`pz`"), "{msg}");
    assert!(msg.contains("px, py, vx, vy"), "{msg}");
    assert_eq!(
        msg,
        "unknown state component `pz`; the model's state components are: px, py, vx, vy"
    );
}

/// A zero, negative, infinite or NaN radius is a `Range` error on "radius".
#[test]
fn bad_radius_is_rejected() {
    for r in [0.0, -1.0, f64::INFINITY, f64::NAN] {
        let err = Task::builder(&NAMES)
            .eventually(
                0.0,
                1.0,
                Predicate::ball_inside(&["px", "py"], &[0.0, 0.0], r),
            )
            .build()
            .unwrap_err();
        match &err {
            SpecError::Range { what, must, value } => {
                assert_eq!(what, "radius");
                assert_eq!(*must, "positive and finite");
                assert!(value.to_bits() == r.to_bits(), "value {value} vs {r}");
            }
            other => panic!("radius {r}: expected Range, got {other:?}"),
        }
        assert_eq!(
            err.to_string(),
            format!("radius must be positive and finite, got {r}")
        );
    }
}

/// A window with `b < a` is a `Range` error naming the part, its operator and the window end.
#[test]
fn window_end_before_start_is_rejected() {
    let ok = Predicate::ball_inside(&["px", "py"], &[0.0, 0.0], 1.0);
    let err = Task::builder(&NAMES)
        .always(0.0, 6.0, ok.clone())
        .eventually(3.0, 2.0, ok.clone())
        .build()
        .unwrap_err();
    assert_eq!(
        err,
        SpecError::Range {
            what: "part 2 (eventually) window end b".into(),
            must: "finite and ≥ the window start",
            value: 2.0
        }
    );
    assert_eq!(
        err.to_string(),
        "part 2 (eventually) window end b must be finite and ≥ the window start, got 2"
    );
    // A negative start and a negative lead are rejected too; b = a is a valid (point) window.
    let err = Task::builder(&NAMES)
        .always(-0.5, 1.0, ok.clone())
        .build()
        .unwrap_err();
    assert!(
        matches!(&err, SpecError::Range { what, .. } if what == "part 1 (always) window start a"),
        "{err:?}"
    );
    let err = Task::builder(&NAMES)
        .eventually_with_lead(1.0, 2.0, ok.clone(), -0.1)
        .build()
        .unwrap_err();
    assert!(
        matches!(&err, SpecError::Range { what, .. } if what == "part 1 (eventually) lead"),
        "{err:?}"
    );
    assert!(Task::builder(&NAMES)
        .eventually(2.0, 2.0, ok)
        .build()
        .is_ok());
}

/// A centre with the wrong number of entries is a `Dimension` error with both counts.
#[test]
fn wrong_center_length_is_rejected() {
    let err = Task::builder(&NAMES)
        .always(
            0.0,
            1.0,
            Predicate::ball_outside(&["px", "py"], &[1.0, 2.0, 3.0], 1.0),
        )
        .build()
        .unwrap_err();
    assert_eq!(
        err,
        SpecError::Dimension {
            what: "center",
            got: 3,
            expected: 2
        }
    );
    assert_eq!(
        err.to_string(),
        "center has 3 entries but the predicate is over 2 components"
    );
}

/// Degenerate boxes and half-planes are rejected with their own `Range` errors.
#[test]
fn degenerate_box_and_half_plane_are_rejected() {
    let err = Task::builder(&NAMES)
        .always(
            0.0,
            1.0,
            Predicate::box_inside(&["px", "py"], &[0.0, 1.0], &[1.0, 1.0]),
        )
        .build()
        .unwrap_err();
    assert!(
        matches!(&err, SpecError::Range { value, .. } if *value == 1.0),
        "{err:?}"
    );
    assert!(
        err.to_string().contains("greater than the lower corner"),
        "{err}"
    );
    let err = Task::builder(&NAMES)
        .always(
            0.0,
            1.0,
            Predicate::half_plane(&["px", "py"], &[0.0, 0.0], 1.0),
        )
        .build()
        .unwrap_err();
    assert!(err.to_string().contains("non-zero"), "{err}");
}

/// A valid task keeps its parts in order, resolves indices and splits into Always/Eventually parts.
#[test]
fn built_task_resolves_and_splits_parts() {
    let task = Task::builder(&NAMES)
        .always(
            0.0,
            6.0,
            Predicate::ball_outside(&["px", "py"], &[5.0, 2.0], 1.5),
        )
        .eventually(
            0.2,
            3.0,
            Predicate::ball_inside(&["py", "px"], &[4.0, 2.0], 1.0),
        )
        .eventually(
            3.2,
            6.0,
            Predicate::ball_inside(&["px", "py"], &[6.0, 5.0], 1.0),
        )
        .build()
        .unwrap();
    assert_eq!(task.parts().len(), 3);
    assert_eq!(task.always_indices().collect::<Vec<_>>(), vec![0]);
    assert_eq!(task.eventually_indices().collect::<Vec<_>>(), vec![1, 2]);
    assert_eq!(task.parts()[1].op, Temporal::Eventually);
    assert_eq!(task.parts()[1].formula.literals()[0].indices(), &[1, 0]);
    assert_eq!(task.horizon(), 6.0);
    let lit = &task.parts()[0].formula.literals()[0];
    assert_eq!(lit.side(), Side::Outside);
    assert!(matches!(lit.shape(), Shape::Ball { radius, .. } if *radius == 1.5));
    // Windows are closed.
    assert!(task.parts()[1].in_window(0.2) && task.parts()[1].in_window(3.0));
    assert!(!task.parts()[1].in_window(3.0 + 1e-12));
}

/// A predicate over no components is rejected by the builder (it has no meaning as a region).
#[test]
fn predicate_over_no_components_is_rejected() {
    let none: [&str; 0] = [];
    assert!(Task::builder(&NAMES)
        .always(0.0, 1.0, Predicate::box_outside(&none, &[], &[]))
        .build()
        .is_err());
    assert!(Task::builder(&NAMES)
        .always(0.0, 1.0, Predicate::ball_outside(&none, &[], 1.0))
        .build()
        .is_err());
    let err = Predicate::box_inside(&none, &[], &[])
        .resolve(&names())
        .unwrap_err();
    assert_eq!(
        err.to_string(),
        "number of predicate components must be at least 1, got 0"
    );
}
