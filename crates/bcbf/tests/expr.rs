//! Expression predicates: values, exact gradients and use in the closed loop.

use bcbf::dynamics::{DoubleIntegrator, Plant};
use bcbf::filter::SafetyFilter;
use bcbf::monitor;
use bcbf::settings::{InputBounds, Settings};
use bcbf::sim::{simulate, Sinusoid};
use bcbf::spec::expr::{BinOp, Expr, Func};
use bcbf::spec::{Comparison, Predicate, SpecError, Task};
use proptest::prelude::*;

fn bin(op: BinOp, a: Expr, b: Expr) -> Expr {
    Expr::Bin(op, Box::new(a), Box::new(b))
}

/// `norm([px, py] - [cx, cy])^2` over the slots `px = 0`, `py = 1`.
fn squared_distance(c: [f64; 2]) -> Expr {
    let p = Expr::Vector(vec![Expr::Var(0), Expr::Var(1)]);
    let diff = bin(
        BinOp::Sub,
        p,
        Expr::Vector(vec![Expr::Num(c[0]), Expr::Num(c[1])]),
    );
    bin(
        BinOp::Pow,
        Expr::Call(Func::Norm, vec![diff]),
        Expr::Num(2.0),
    )
}

fn resolved(mut p: Predicate) -> Predicate {
    p.resolve(&["px", "py", "vx", "vy"].map(String::from))
        .unwrap();
    p
}

/// `norm(p - c)^2 >= r^2` written as an expression has exactly the ball predicate's value and
/// gradient, and its negation is exactly `−h`.
#[test]
fn expression_equals_the_ball_it_writes() {
    let ball = resolved(Predicate::ball_outside(&["px", "py"], &[5.0, 2.0], 1.5));
    let expr = resolved(Predicate::expression(
        &["px", "py"],
        squared_distance([5.0, 2.0]),
        Comparison::Ge,
        bin(BinOp::Pow, Expr::Num(1.5), Expr::Num(2.0)),
    ));
    for x in [
        [0.0, 0.0, 1.0, 2.0],
        [5.0, 2.0, 0.0, 0.0],
        [6.3, -1.2, 3.0, 0.5],
        [4.0, 3.5, 0.0, 0.0],
    ] {
        let (mut g1, mut g2) = ([0.0; 4], [0.0; 4]);
        let h1 = ball.value_grad(&x, &mut g1);
        let h2 = expr.value_grad(&x, &mut g2);
        assert!((h1 - h2).abs() <= 1e-12 * (1.0 + h1.abs()), "{h1} vs {h2}");
        for i in 0..4 {
            assert!(
                (g1[i] - g2[i]).abs() <= 1e-12,
                "component {i}: {g1:?} vs {g2:?}"
            );
        }
        assert_eq!(expr.negated().value(&x), -expr.value(&x));
    }
    // Shown in the task language's form, the one `bcbf::lang` parses back.
    assert_eq!(expr.to_string(), "norm([px, py] - [5, 2])^2 >= 1.5^2");
}

/// Random smooth expressions of two components: the exact gradient equals central finite
/// differences wherever the expression is finite and well conditioned.
fn smooth_expr() -> impl Strategy<Value = Expr> {
    let leaf = prop_oneof![
        (-3.0..3.0f64).prop_map(Expr::Num),
        (0..2usize).prop_map(Expr::Var)
    ];
    leaf.prop_recursive(4, 24, 2, |inner| {
        prop_oneof![
            inner.clone().prop_map(|e| Expr::Neg(Box::new(e))),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| bin(BinOp::Add, a, b)),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| bin(BinOp::Sub, a, b)),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| bin(BinOp::Mul, a, b)),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| {
                // a / (1 + b²) never divides by zero.
                let den = bin(
                    BinOp::Add,
                    Expr::Num(1.0),
                    bin(BinOp::Pow, b, Expr::Num(2.0)),
                );
                bin(BinOp::Div, a, den)
            }),
            (inner.clone(), 1..4i32).prop_map(|(a, k)| bin(BinOp::Pow, a, Expr::Num(k as f64))),
            inner.clone().prop_map(|e| Expr::Call(Func::Sin, vec![e])),
            inner.clone().prop_map(|e| Expr::Call(Func::Cos, vec![e])),
            inner
                .clone()
                .prop_map(|e| Expr::Call(Func::Exp, vec![bin(BinOp::Mul, Expr::Num(0.3), e)])),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| {
                Expr::Call(Func::Norm, vec![Expr::Vector(vec![a, b, Expr::Num(1.0)])])
            }),
            (inner.clone(), inner).prop_map(|(a, b)| {
                Expr::Call(
                    Func::Dot,
                    vec![
                        Expr::Vector(vec![a, Expr::Num(2.0)]),
                        Expr::Vector(vec![Expr::Num(0.5), b]),
                    ],
                )
            }),
        ]
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn expression_gradients_match_finite_differences(e in smooth_expr(), px in -2.0..2.0f64, py in -2.0..2.0f64) {
        let p = resolved(Predicate::expression(&["px", "py"], e, Comparison::Le, Expr::Num(0.5)));
        let x = [px, py, 0.3, -0.7];
        let mut g = [0.0; 4];
        let h = p.value_grad(&x, &mut g);
        prop_assume!(h.is_finite() && h.abs() < 1e6);
        prop_assert!((h - p.value(&x)).abs() <= 1e-12 * (1.0 + h.abs()));
        for i in 0..4 {
            let step = 1e-6 * (1.0 + x[i].abs());
            let (mut hi, mut lo) = (x, x);
            hi[i] += step;
            lo[i] -= step;
            let fd = (p.value(&hi) - p.value(&lo)) / (2.0 * step);
            prop_assume!(fd.is_finite());
            prop_assert!((g[i] - fd).abs() <= 1e-5 * (1.0 + fd.abs()), "component {}: {} vs {}", i, g[i], fd);
        }
        prop_assert_eq!(g[2], 0.0);
        prop_assert_eq!(g[3], 0.0);
    }
}

/// Ill-typed expressions are rejected when the task is built, with a message that says why.
#[test]
fn ill_typed_expressions_are_rejected() {
    let build = |lhs: Expr| {
        Task::builder(&["px", "py", "vx", "vy"])
            .always(
                0.0,
                1.0,
                Predicate::expression(&["px", "py"], lhs, Comparison::Ge, Expr::Num(0.0)),
            )
            .build()
    };
    let vector = Expr::Vector(vec![Expr::Var(0), Expr::Var(1)]);
    let cases = [
        (vector.clone(), "the left-hand side of a comparison must be a number, got a vector of length 2"),
        (Expr::Call(Func::Norm, vec![Expr::Var(0)]), "`norm` takes a vector, got a number (use `abs` for a number)"),
        (bin(BinOp::Add, vector.clone(), Expr::Var(0)), "`+` cannot combine a vector of length 2 with a number"),
        (Expr::Call(Func::Sin, vec![]), "`sin` takes 1 argument, got 0"),
        (Expr::Call(Func::Dot, vec![vector.clone(), Expr::Vector(vec![Expr::Num(1.0)])]), "`dot` takes two vectors of equal length, got a vector of length 2 and a vector of length 1"),
        (Expr::Call(Func::Min, vec![Expr::Var(0)]), "`min` takes at least 2 arguments, got 1"),
        (Expr::Var(2), "the left-hand side uses component slot 2 but the predicate has 2 components"),
    ];
    for (lhs, message) in cases {
        match build(lhs) {
            Err(SpecError::Expression(m)) => assert_eq!(m, message),
            other => panic!("expected an expression error `{message}`, got {other:?}"),
        }
    }
}

/// The paper's task with every predicate written as an expression (so the MPC linearizes them
/// rather than using their cone structure) is still satisfied in closed loop.
#[test]
fn paper_task_written_as_expressions_is_satisfied() {
    let plant = DoubleIntegrator::planar();
    let p = ["px", "py"];
    let sq = |r: f64| bin(BinOp::Pow, Expr::Num(r), Expr::Num(2.0));
    let task = Task::builder(plant.state_names())
        .always(
            0.0,
            6.0,
            Predicate::expression(&p, squared_distance([5.0, 2.0]), Comparison::Ge, sq(1.5)),
        )
        .eventually(
            0.2,
            3.0,
            Predicate::expression(&p, squared_distance([2.0, 4.0]), Comparison::Le, sq(1.0)),
        )
        .eventually(
            3.2,
            6.0,
            Predicate::expression(&p, squared_distance([6.0, 5.0]), Comparison::Le, sq(1.0)),
        )
        .build()
        .unwrap();
    let mut filter = SafetyFilter::new(
        &plant,
        task.clone(),
        Settings::defaults(2),
        InputBounds::symmetric(2, 5.0),
    )
    .unwrap();
    let run = simulate(&plant, &mut filter, &Sinusoid::paper(), &[0.0; 4], 6.0).unwrap();
    let verdict = monitor::evaluate(&task, &run.sample_times, &run.samples).unwrap();
    assert!(verdict.satisfied, "{verdict:?}");
}
