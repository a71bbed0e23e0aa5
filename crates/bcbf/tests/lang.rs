//! The task language: parsing, compiling to structured shapes, printing (round trip), located
//! errors for everything outside the fragment, and exact gradients of parsed expressions.

use bcbf::dynamics::{DoubleIntegrator, Plant};
use bcbf::lang::{
    parse_expression, parse_predicate, parse_state_formula, parse_task, print_predicate,
    print_task, LangError, Variables,
};
use bcbf::spec::expr::{BinOp, Expr, Func};
use bcbf::spec::{Comparison, Predicate, Shape, Side, StateFormula, Task, Temporal};
use proptest::prelude::*;

const STATES: [&str; 4] = ["px", "py", "vx", "vy"];

fn vars() -> Variables {
    Variables::new(&STATES, &[("p", &["px", "py"]), ("v", &["vx", "vy"])])
}

fn task(text: &str) -> Task {
    parse_task(text, &vars()).unwrap_or_else(|e| panic!("{text}\n{e}"))
}

fn error(text: &str) -> LangError {
    match parse_task(text, &vars()) {
        Ok(t) => panic!("`{text}` parsed as {t}"),
        Err(e) => e,
    }
}

fn predicate(text: &str) -> Predicate {
    parse_predicate(text, &vars()).unwrap_or_else(|e| panic!("{text}\n{e}"))
}

const PAPER: &str = "G[0,6] (norm(p - [5,2])^2 >= 1.5^2) & F[0.2,3] (norm(p - [2,4])^2 <= 1) \
                     & F[3.2,6] (norm(p - [6,5])^2 <= 1)";

fn paper_builder() -> Task {
    let plant = DoubleIntegrator::planar();
    let p = ["px", "py"];
    Task::builder(plant.state_names())
        .always(0.0, 6.0, Predicate::ball_outside(&p, &[5.0, 2.0], 1.5))
        .eventually(0.2, 3.0, Predicate::ball_inside(&p, &[2.0, 4.0], 1.0))
        .eventually(3.2, 6.0, Predicate::ball_inside(&p, &[6.0, 5.0], 1.0))
        .build()
        .unwrap()
}

// ---------------------------------------------------------------------------------------------
// The paper's task and the printer.

/// The paper task written as text is exactly the builder's task of `examples/paper.rs`: the balls
/// are recognised, not left as expressions.
#[test]
fn paper_text_compiles_to_the_builder_task() {
    let plant = DoubleIntegrator::planar();
    let vars = Variables::new(plant.state_names(), &[("p", &["px", "py"])]);
    let parsed = parse_task(PAPER, &vars).unwrap();
    assert_eq!(parsed, paper_builder());
    for part in parsed.parts() {
        assert!(matches!(
            part.formula.literals()[0].shape(),
            Shape::Ball { .. }
        ));
    }
}

/// The same task with `let`s, keywords spelled out, comments and line breaks.
#[test]
fn paper_text_with_lets_and_words() {
    let text = "# the paper's task\n\
                let obstacle = norm(p - [5, 2])^2 >= 1.5^2;\n\
                let first = norm([px, py] - [2, 4])^2 <= 1;\n\
                let second = norm(p - [6, 5])^2 <= 1;   # reach this last\n\
                always[0, 6] obstacle and eventually[0.2, 3] first\n\
                  and finally[3.2, 6] (second)\n";
    assert_eq!(task(text), paper_builder());
}

#[test]
fn paper_task_prints_and_reparses() {
    let t = paper_builder();
    let text = print_task(&t);
    assert_eq!(
        text,
        "G[0, 6] (norm([px, py] - [5, 2])^2 >= 1.5^2) & F[0.2, 3] (norm([px, py] - [2, 4])^2 <= 1^2) \
         & F[3.2, 6] (norm([px, py] - [6, 5])^2 <= 1^2)"
    );
    assert_eq!(task(&text), t);
}

#[test]
fn parentheses_group_parts_and_lead_round_trips() {
    let t = task("(G[0,6] px >= 0 & (F[1,2; lead = 0.5] py <= 1)) & G[0, 1] true");
    assert_eq!(t.parts().len(), 3);
    assert_eq!(t.parts()[1].lead, Some(0.5));
    assert!(t.parts()[2].formula.literals().is_empty());
    assert_eq!(task(&print_task(&t)), t);
}

/// After a temporal operator the formula is one atom: `G[0,6] a & F[1,2] b` is two parts.
#[test]
fn temporal_body_is_one_atom() {
    let t = task("let a = px >= 0; let b = py <= 1; G[0,6] a & F[1,2] b");
    assert_eq!(t.parts().len(), 2);
    assert_eq!(t.parts()[0].op, Temporal::Always);
    assert_eq!(t.parts()[1].op, Temporal::Eventually);
    let t = task("let a = px >= 0; let b = py <= 1; let c = a & b; G[0,6] (a & b) & F[0, 1] c");
    assert_eq!(t.parts().len(), 2);
    assert_eq!(t.parts()[0].formula, t.parts()[1].formula);
    assert_eq!(t.parts()[0].formula.literals().len(), 2);
}

// ---------------------------------------------------------------------------------------------
// Compilation: shapes, slots, negation.

#[test]
fn balls_are_recognised_when_h_is_the_same() {
    let p = ["px", "py"];
    let cases = [
        (
            "norm(p - [5,2])^2 >= 1.5^2",
            Predicate::ball_outside(&p, &[5.0, 2.0], 1.5),
        ),
        (
            "norm(p - [5,2])^2 <= 2.25",
            Predicate::ball_inside(&p, &[5.0, 2.0], 1.5),
        ),
        (
            "norm([5,2] - p)^2 <= 4",
            Predicate::ball_inside(&p, &[5.0, 2.0], 2.0),
        ),
        (
            "norm(p)^2 <= 1",
            Predicate::ball_inside(&p, &[0.0, 0.0], 1.0),
        ),
        (
            "1.5^2 <= norm(p - [1, -1])^2",
            Predicate::ball_outside(&p, &[1.0, -1.0], 1.5),
        ),
        (
            "norm(p - [2*2, 1+1])^2 >= (1/2)^2",
            Predicate::ball_outside(&p, &[4.0, 2.0], 0.5),
        ),
        (
            "norm([vy, px] - [1, 2])^2 <= 9",
            Predicate::ball_inside(&["vy", "px"], &[1.0, 2.0], 3.0),
        ),
        (
            "!(norm(p - [5,2])^2 >= 1.5^2)",
            Predicate::ball_inside(&p, &[5.0, 2.0], 1.5),
        ),
    ];
    for (text, mut expected) in cases {
        expected.resolve(&STATES.map(String::from)).unwrap();
        assert_eq!(predicate(text), expected, "{text}");
    }
}

/// Text, components, normal, offset and side.
type HalfPlaneCase = (
    &'static str,
    &'static [&'static str],
    &'static [f64],
    f64,
    Side,
);

#[test]
fn half_planes_are_recognised_with_the_matching_side() {
    let cases: [HalfPlaneCase; 6] = [
        (
            "px + 2*py <= 3",
            &["px", "py"],
            &[1.0, 2.0],
            3.0,
            Side::Inside,
        ),
        (
            "dot([1,2], p) >= 0",
            &["px", "py"],
            &[1.0, 2.0],
            0.0,
            Side::Outside,
        ),
        ("px >= 1", &["px"], &[1.0], 1.0, Side::Outside),
        (
            "3 - vx >= 2*vy",
            &["vx", "vy"],
            &[-1.0, -2.0],
            -3.0,
            Side::Outside,
        ),
        (
            "(px - 1)/2 <= py",
            &["px", "py"],
            &[0.5, -1.0],
            0.5,
            Side::Inside,
        ),
        (
            "dot(p - [1, 1], [0, 1]) <= 0",
            &["px", "py"],
            &[0.0, 1.0],
            1.0,
            Side::Inside,
        ),
    ];
    for (text, comps, normal, offset, side) in cases {
        let p = predicate(text);
        assert_eq!(p.components(), comps, "{text}");
        assert_eq!(p.side(), side, "{text}");
        match p.shape() {
            Shape::HalfPlane {
                normal: n,
                offset: d,
            } => {
                assert_eq!(n.as_slice(), normal, "{text}");
                assert_eq!(*d, offset, "{text}");
            }
            s => panic!("{text}: {s:?}"),
        }
        // h is the expression's.
        let e = expression_predicate(text);
        for x in [[0.3, -1.2, 2.0, 0.7], [4.0, 1.0, -3.0, 2.5]] {
            assert!((p.value(&x) - e.value(&x)).abs() < 1e-12, "{text}");
        }
    }
}

/// The same comparison as an expression predicate (what `h` must equal).
fn expression_predicate(text: &str) -> Predicate {
    // `> / <` never become shapes and have the same h as `>= / <=`.
    let strict = text.replacen(">=", ">", 1).replacen("<=", "<", 1);
    let p = predicate(&strict);
    assert!(matches!(p.shape(), Shape::Expression { .. }), "{strict}");
    p
}

#[test]
fn boxes_are_recognised_in_their_printed_form() {
    let mut b = Predicate::box_inside(&["px", "vy"], &[-1.0, 0.5], &[2.0, 3.0]);
    b.resolve(&STATES.map(String::from)).unwrap();
    let text = print_predicate(&b);
    assert_eq!(text, "min(px - (-1), 2 - px, vy - 0.5, 3 - vy) >= 0");
    assert_eq!(predicate(&text), b);
    assert_eq!(predicate(&print_predicate(&b.negated())), b.negated());
}

#[test]
fn other_comparisons_stay_expressions() {
    for text in [
        "norm(p - [5,2]) >= 1.5",
        "norm(p - [5,2])^2 > 1.5^2",
        "norm(p - [5,2])^2 <= 2",
        "norm(p - [5,2])^2 + px <= 4",
        "px * py >= 1",
        "px > 1",
        "sin(px) <= 0.5",
        "min(px - 1, 2 - py) >= 0",
    ] {
        assert!(
            matches!(predicate(text).shape(), Shape::Expression { .. }),
            "{text}"
        );
    }
}

/// Slots follow first use, a predicate is over exactly the components it uses, and named vectors
/// expand to their components.
#[test]
fn slots_are_in_first_use_order() {
    let p = predicate("vy * sin(px) + norm(v) >= 1");
    assert_eq!(p.components(), ["vy", "px", "vx"]);
    assert_eq!(p.indices(), [3, 0, 2]);
    let Shape::Expression { lhs, op, rhs } = p.shape() else {
        panic!()
    };
    assert_eq!(*op, Comparison::Ge);
    assert_eq!(*rhs, Expr::Num(1.0));
    let expected = Expr::Bin(
        BinOp::Add,
        Box::new(Expr::Bin(
            BinOp::Mul,
            Box::new(Expr::Var(0)),
            Box::new(Expr::Call(Func::Sin, vec![Expr::Var(1)])),
        )),
        Box::new(Expr::Call(
            Func::Norm,
            vec![Expr::Vector(vec![Expr::Var(2), Expr::Var(0)])],
        )),
    );
    assert_eq!(*lhs, expected);
}

#[test]
fn precedence_and_negative_literals() {
    let lhs = |text: &str| match predicate(&format!("{text} >= sin(px)")).shape() {
        Shape::Expression { lhs, .. } => lhs.clone(),
        _ => unreachable!(),
    };
    let bin = |op, a, b| Expr::Bin(op, Box::new(a), Box::new(b));
    let x = Expr::Var(0);
    // -x^2 = -(x^2); 2^3^2 = 2^(3^2); -2 folds; 1e-3 and .5 are numbers.
    assert_eq!(
        lhs("-px^2"),
        Expr::Neg(Box::new(bin(BinOp::Pow, x.clone(), Expr::Num(2.0))))
    );
    assert_eq!(
        lhs("px^3^2"),
        bin(
            BinOp::Pow,
            x.clone(),
            bin(BinOp::Pow, Expr::Num(3.0), Expr::Num(2.0))
        )
    );
    assert_eq!(lhs("-2 * px"), bin(BinOp::Mul, Expr::Num(-2.0), x.clone()));
    assert_eq!(
        lhs("px - 1e-3 / .5"),
        bin(
            BinOp::Sub,
            x.clone(),
            bin(BinOp::Div, Expr::Num(1e-3), Expr::Num(0.5))
        )
    );
    assert_eq!(lhs("px^-1"), bin(BinOp::Pow, x.clone(), Expr::Num(-1.0)));
    assert_eq!(
        lhs("-(2)"),
        Expr::Neg(Box::new(Expr::Num(2.0))),
        "only a literal directly after `-` folds"
    );
}

#[test]
fn negation_flips_a_predicate() {
    let p = predicate("sin(px) >= py");
    assert_eq!(predicate("!(sin(px) >= py)"), p.negated());
    assert_eq!(predicate("not sin(px) >= py"), p.negated());
    assert_eq!(predicate("!!(sin(px) >= py)"), p);
    let f = parse_state_formula("let a = px >= 1; !a & true & py <= 2", &vars()).unwrap();
    assert_eq!(f.literals().len(), 2);
    assert_eq!(f.literals()[0], predicate("px >= 1").negated());
}

#[test]
fn free_expressions_use_state_order() {
    let e = parse_expression("-2*vx + sin(px) + norm(p)", &vars()).unwrap();
    let names = STATES.map(String::from);
    assert_eq!(
        e.display(&names).to_string(),
        "(-2) * vx + sin(px) + norm([px, py])"
    );
    assert_eq!(
        e.value(&|k| [1.0, 0.0, 3.0, 0.0][k]).scalar(),
        -6.0 + 1f64.sin() + 1.0
    );
    let err = parse_expression("p", &vars()).unwrap_err();
    assert!(
        err.message.starts_with("an expression must be a number"),
        "{err}"
    );
}

// ---------------------------------------------------------------------------------------------
// Errors.

/// Every rejected input: (text, line, column, start of the message).
const BAD: &[(&str, usize, usize, &str)] = &[
    ("G[0,1] F[0,1] px >= 1", 1, 8, "nested temporal operators are not in the timed reach-avoid fragment; write each as its own part"),
    ("G[0,1] (px >= 1 & F[0,2] py >= 0)", 1, 19, "nested temporal operators are not in the timed reach-avoid fragment"),
    ("G[0,1] (px >= 1 | py <= 2)", 1, 17, "disjunction (`|`, `or`) is not in the timed reach-avoid fragment"),
    ("G[0,1] px >= 1 or F[1,2] py >= 0", 1, 16, "disjunction (`|`, `or`) is not in the timed reach-avoid fragment"),
    ("G[0,1] px >= 1 U[0,1] py >= 1", 1, 16, "until (`U`, `until`) is not in the timed reach-avoid fragment"),
    ("G[0,1] px >= 1 until py >= 1", 1, 16, "until (`U`, `until`) is not in the timed reach-avoid fragment"),
    ("G[0, inf] px >= 1", 1, 6, "unbounded intervals are not in the timed reach-avoid fragment"),
    ("F[0,) px >= 1", 1, 5, "unbounded intervals are not in the timed reach-avoid fragment"),
    ("F[0, 5) px >= 1", 1, 7, "windows are closed intervals: write `[0, 5]`, not `[0, 5)`"),
    ("G px >= 1", 1, 3, "expected an interval `[a, b]` after `G`"),
    ("G[3, 1] px >= 1", 1, 2, "the interval `[3, 1]` has its start after its end (a > b), which is not in the timed reach-avoid fragment; write `[1, 3]`"),
    ("G[-1, 1] px >= 1", 1, 3, "the window start must be ≥ 0"),
    ("!G[0,6] px >= 1", 1, 1, "negated temporal operators are not in the timed reach-avoid fragment: `!G[0,6] ψ` is `F[0,6] !ψ`, which needs ψ to be a single predicate; write `F[0,6] !(px >= 1)`"),
    ("not F[1,2] (px >= 1 & py >= 1)", 1, 1, "negated temporal operators are not in the timed reach-avoid fragment: `!F[1,2] ψ` is `G[1,2] !ψ`, which needs ψ to be a single predicate; here ψ is a conjunction"),
    ("G[0,6] !(px >= 1 & py >= 2)", 1, 8, "the negation of a conjunction, `!(px >= 1 & py >= 2)`, is a disjunction"),
    ("G[0,6] !true", 1, 8, "`!true` is false"),
    ("px >= 1", 1, 1, "a state formula outside any temporal operator is not a task"),
    ("G[0,1] px >= 1 & py <= 2", 1, 18, "a state formula outside any temporal operator is not a task"),
    ("let a = G[0,1] px >= 1;\nF[0,1] a", 1, 9, "a `let` holds a state formula, not a temporal operator"),
    ("G[0,1] qx >= 1", 1, 8, "unknown variable `qx`; the model's variables are px, py, vx, vy and its named vectors are p = [px, py], v = [vx, vy]"),
    ("G[0,1] tan(px) >= 1", 1, 8, "unknown function `tan`; the functions are sqrt, abs, sin, cos, exp, norm, dot, min, max"),
    ("G[0,1] norm(p) + [1, 2] >= 1", 1, 16, "`+` cannot combine a number with a vector of length 2"),
    ("G[0,1] p >= 1", 1, 8, "the left-hand side of a comparison must be a number, got a vector of length 2"),
    ("G[0,1] norm(px) >= 1", 1, 8, "`norm` takes a vector, got a number"),
    ("G[0,1] dot(p, [1, 2, 3]) >= 1", 1, 8, "`dot` takes two vectors of equal length"),
    ("G[0,1] (px >= 1", 1, 16, "expected `)`, found the end of the input"),
    ("G[0,1] px >= ", 1, 14, "expected an expression, found the end of the input"),
    ("G[0,1] px >= 1 py", 1, 16, "expected `&` or the end of the input, found `py`"),
    ("", 1, 1, "expected a formula, found the end of the input"),
    ("G[0,1] px == 1", 1, 11, "an equality (`==`) is not a predicate of the fragment"),
    ("G[0,1] px != 1", 1, 11, "`!=` is a disjunction"),
    ("G[0,1] 0 <= px <= 1", 1, 16, "chained comparisons are not supported"),
    ("G[0,1] px", 1, 8, "`px` is a number, not a formula: expected a comparison, e.g. `px >= 0`"),
    ("G[0,1] 1 >= 0", 1, 8, "the comparison `1 >= 0` uses no state variable"),
    ("let a = px >= 1;\nlet a = py >= 1;\nG[0,1] a", 2, 5, "`a` is already defined by the `let` on line 1"),
    ("let px = py >= 1; G[0,1] px", 1, 5, "`px` is a state variable of the model"),
    ("let a = px >= 1; G[0,1] a + 1 >= 2", 1, 25, "`a` is a formula (a `let`), not a number"),
    ("let a = b; let b = px >= 1; G[0,1] a", 1, 9, "unknown variable `b`"),
    ("G[0,1] px >= 1e999", 1, 14, "the number `1e999` is too large"),
    ("G[0,1] px >= 1e", 1, 16, "expected the exponent's digits"),
    ("G[0,2] (px >= 1)\n  & F[0,1; lead = 1] py >= 0\n  & G[0,1; lead = 2] py >= 0", 3, 12, "`lead` applies to eventually parts only"),
    ("G[0,6] false", 1, 8, "`false` is not a state formula of the fragment"),
    ("G[0,1] (px >= 1) + 1 >= 0", 1, 8, "`(px >= 1)` is a formula, but a number is expected here"),
    ("G[0,1] px >= 1\n& F[0, 2] (\n  norm(p - [1, 2])^2 <= 1 |\n  py > 3)", 3, 27, "disjunction"),
    ("G[0,1] px(1) >= 0", 1, 8, "`px` is a variable, not a function"),
    ("G[0,1] sin >= 0", 1, 8, "`sin` is a function; call it as `sin(…)`"),
    ("G[0,1] [] >= 0", 1, 9, "expected an expression, found `]`"),
    ("G[0,1] min(px) >= 0", 1, 8, "`min` takes at least 2 arguments, got 1"),
    ("G[0,1] [px, p] >= 0", 1, 13, "vector entries must be numbers, not vectors"),
    ("G[0 1] px >= 0", 1, 5, "expected `,`, found `1`"),
    ("let = px >= 0; G[0,1] px >= 0", 1, 5, "expected a name for the `let`, found `=`"),
    ("let a = px >= 0 G[0,1] a", 1, 17, "expected `;`, found `G`"),
    ("G[0,1] px >= 1 &", 1, 17, "expected a formula, found the end of the input"),
    ("G[0,1]\tpx >= @", 1, 14, "expected an expression, found `@`"),
    ("F[0,1] (ψ >= 1)", 1, 9, "expected an expression or a formula, found `ψ`"),
];

#[test]
fn bad_inputs_are_located_and_explained() {
    assert!(BAD.len() >= 25);
    let mut failures = Vec::new();
    for &(text, line, column, message) in BAD {
        let e = error(text);
        if (e.line, e.column) != (line, column) || !e.message.starts_with(message) {
            failures.push(format!(
                "{text:?}: expected {line}:{column} `{message}`\n  got {}:{} `{}`",
                e.line, e.column, e.message
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn error_display_has_the_line_and_a_caret() {
    let e = error("let a = px >= 1;\nG[0,1] a & F[0,2] qx >= 1");
    assert_eq!((e.line, e.column), (2, 19));
    assert_eq!(e.source_line, "G[0,1] a & F[0,2] qx >= 1");
    let shown = e.to_string();
    let lines: Vec<&str> = shown.lines().collect();
    assert!(lines[0].starts_with("line 2, column 19: unknown variable `qx`"));
    assert_eq!(lines[1], "  G[0,1] a & F[0,2] qx >= 1");
    assert_eq!(lines[2], format!("  {}^", " ".repeat(18)));
    // Columns count characters, not bytes.
    let e = error("G[0,1] (‖px‖ >= 1)");
    assert_eq!((e.line, e.column), (1, 9));
    assert!(e.to_string().ends_with(&format!("  {}^", " ".repeat(8))));
    // Syntax errors say what was expected.
    let e = error("G[0,1] (px >= 1");
    assert_eq!(e.expected, ["`)`"]);
}

#[test]
fn named_vectors_must_name_states() {
    let vars = Variables::states(&STATES).with_vector("q", &["px", "wz"]);
    let e = parse_task("G[0,1] norm(q) <= 1", &vars).unwrap_err();
    assert_eq!((e.line, e.column), (1, 13));
    assert!(e
        .message
        .starts_with("the named vector `q` lists `wz`, which is not a state variable"));
}

#[test]
fn deep_nesting_is_an_error_not_a_crash() {
    for text in [
        format!("G[0,1] {}px >= 1{}", "(".repeat(5000), ")".repeat(5000)),
        format!("G[0,1] {}px >= 1", "-".repeat(5000)),
        format!("G[0,1] {}px >= 1", "!".repeat(5000)),
        format!("G[0,1] {}px >= 1", "G[0,1] ".repeat(2000)),
        format!("G[0,1] {} >= 1", vec!["px"; 5000].join("+")),
        format!("G[0,1] {} >= 1", vec!["px"; 5000].join("^")),
        format!("G[0,1] {}", "[".repeat(5000)),
    ] {
        let e = error(&text);
        assert!(e.message.contains("nested"), "{}", e.message);
    }
    // Reasonable nesting is fine.
    task(&format!(
        "G[0,1] {}px >= 1{}",
        "(".repeat(20),
        ")".repeat(20)
    ));
}

// ---------------------------------------------------------------------------------------------
// Property tests.

/// Every error is located inside the text (or just past its end) and displays without panicking.
fn assert_located(text: &str, result: Result<Task, LangError>) {
    if let Err(e) = result {
        let lines = text.split('\n').count();
        assert!(e.line >= 1 && e.line <= lines, "{text:?}: {e:?}");
        assert!(e.column >= 1, "{text:?}: {e:?}");
        assert!(e.offset <= text.len());
        let line_text = text.split('\n').nth(e.line - 1).unwrap_or("");
        assert!(e.column <= line_text.chars().count() + 1, "{text:?}: {e:?}");
        assert!(!e.message.is_empty());
        let _ = e.to_string();
    }
}

fn token() -> impl Strategy<Value = &'static str> {
    prop::sample::select(vec![
        "G",
        "F",
        "always",
        "eventually",
        "U",
        "let",
        "a",
        "=",
        ";",
        "[",
        "]",
        "(",
        ")",
        ",",
        "0",
        "1.5",
        "-",
        "+",
        "*",
        "/",
        "^",
        "&",
        "|",
        "!",
        "not",
        ">=",
        "<=",
        ">",
        "<",
        "px",
        "py",
        "p",
        "v",
        "norm",
        "dot",
        "min",
        "sin",
        "true",
        "inf",
        " ",
        "\n",
        "#",
        "e",
        ".",
        "lead",
    ])
}

const VALID: &[&str] = &[
    PAPER,
    "let a = norm(p - [5,2]) >= 1.5;\nG[0, 6] (a & px + 2*py <= 3) & F[1, 2; lead = 0.5] !(sin(vx) > 0)",
    "G[0,1] min(px - 1, 2 - px, py - 0, 1 - py) >= 0 & F[0.5, 1] dot([1, -1], v) <= -0.25",
];

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn arbitrary_text_never_panics(text in ".{0,80}") {
        assert_located(&text, parse_task(&text, &vars()));
    }

    #[test]
    fn token_soup_never_panics(tokens in prop::collection::vec(token(), 0..40)) {
        let text = tokens.join(" ");
        assert_located(&text, parse_task(&text, &vars()));
        let text = tokens.concat();
        assert_located(&text, parse_task(&text, &vars()));
    }

    #[test]
    fn mutated_tasks_never_panic(
        which in 0..VALID.len(),
        edits in prop::collection::vec((any::<prop::sample::Index>(), 0u8..3, "[\\[\\](),;&|!<>=^*/+\\-.0-9a-zG ψ\n]"), 1..4),
    ) {
        let mut chars: Vec<char> = VALID[which].chars().collect();
        for (at, kind, s) in edits {
            let k = at.index(chars.len() + 1);
            let c = s.chars().next().unwrap_or(' ');
            match kind {
                0 if k < chars.len() => { chars.remove(k); }
                1 if k < chars.len() => chars[k] = c,
                _ => chars.insert(k, c),
            }
        }
        let text: String = chars.into_iter().collect();
        let result = parse_task(&text, &vars());
        if let Ok(t) = &result {
            // Whatever parses prints back to itself.
            prop_assert_eq!(&task(&print_task(t)), t);
        }
        assert_located(&text, result);
    }

    /// Random tasks with ball, box, half-plane and expression predicates print and parse back to
    /// the same task.
    #[test]
    fn random_tasks_round_trip(t in random_task()) {
        let text = print_task(&t);
        let back = parse_task(&text, &vars());
        prop_assert!(back.is_ok(), "{}\n{}", text, back.unwrap_err());
        prop_assert_eq!(back.unwrap(), t, "{}", text);
    }

    /// Parsed expressions have exact gradients: they match central finite differences.
    #[test]
    fn parsed_gradients_match_finite_differences(
        which in 0..GRADIENT_CASES.len(),
        x in prop::array::uniform4(-3.0f64..3.0),
    ) {
        let f: StateFormula = parse_state_formula(GRADIENT_CASES[which], &vars()).unwrap();
        let p = &f.literals()[0];
        let mut grad = [0.0; 4];
        let h = p.value_grad(&x, &mut grad);
        prop_assert!((h - p.value(&x)).abs() <= 1e-12 * (1.0 + h.abs()));
        for i in 0..4 {
            let step = 1e-6;
            let (mut hi, mut lo) = (x, x);
            hi[i] += step;
            lo[i] -= step;
            let fd = (p.value(&hi) - p.value(&lo)) / (2.0 * step);
            prop_assert!(
                (fd - grad[i]).abs() <= 1e-5 * (1.0 + fd.abs()),
                "{}: d/dx{} = {} but finite differences give {}", GRADIENT_CASES[which], i, grad[i], fd
            );
        }
    }
}

const GRADIENT_CASES: &[&str] = &[
    "sin(px)*py + exp(0.1*px) >= norm(p)",
    "!(cos(vx - vy) * px^2 <= sqrt(1 + py^2))",
    "dot(p - [1, 2], v) / (1 + vx^2) >= -px^3",
    "norm(p - [5,2])^2 >= 1.5^2",
    "px + 2*py <= 3",
    "exp(-norm(v)^2) + (py^2 + 1)^-2 > 0.5",
];

// ---------------------------------------------------------------------------------------------
// Random tasks for the round trip.

fn value() -> impl Strategy<Value = f64> {
    prop_oneof![
        (-40i32..40).prop_map(|k| f64::from(k) / 4.0),
        -1e3f64..1e3,
        any::<f64>().prop_filter("finite", |v| v.is_finite()),
    ]
}

/// A subset of the states in a random order.
fn components(max: usize) -> impl Strategy<Value = Vec<String>> {
    Just(STATES.map(String::from).to_vec())
        .prop_shuffle()
        .prop_flat_map(move |all| (1..=max).prop_map(move |n| all[..n].to_vec()))
}

/// A random scalar expression over slots `0..4` (renumbered to first use afterwards).
fn scalar_expr() -> impl Strategy<Value = Expr> {
    let leaf = prop_oneof![value().prop_map(Expr::Num), (0usize..4).prop_map(Expr::Var),];
    leaf.prop_recursive(4, 24, 3, |inner| {
        let bin = |op: BinOp| {
            (inner.clone(), inner.clone())
                .prop_map(move |(a, b)| Expr::Bin(op, Box::new(a), Box::new(b)))
        };
        prop_oneof![
            bin(BinOp::Add),
            bin(BinOp::Sub),
            bin(BinOp::Mul),
            bin(BinOp::Div),
            bin(BinOp::Pow),
            inner
                .clone()
                .prop_filter("no Neg(Num): it prints as a negative number", |e| {
                    !matches!(e, Expr::Num(_))
                })
                .prop_map(|e| Expr::Neg(Box::new(e))),
            (
                prop::sample::select(vec![Func::Sqrt, Func::Abs, Func::Sin, Func::Cos, Func::Exp]),
                inner.clone()
            )
                .prop_map(|(f, e)| Expr::Call(f, vec![e])),
            prop::collection::vec(inner.clone(), 2..4).prop_map(|v| Expr::Call(Func::Min, v)),
            prop::collection::vec(inner.clone(), 2..4).prop_map(|v| Expr::Call(Func::Max, v)),
            prop::collection::vec(inner.clone(), 1..4)
                .prop_map(|v| Expr::Call(Func::Norm, vec![Expr::Vector(v)])),
            (inner.clone(), inner.clone(), inner.clone(), inner).prop_map(|(a, b, c, d)| {
                Expr::Call(
                    Func::Dot,
                    vec![Expr::Vector(vec![a, b]), Expr::Vector(vec![c, d])],
                )
            }),
        ]
    })
}

/// Renumbers slots in first-use order (left to right, as printed), returning the names used.
fn renumber(e: &mut Expr, map: &mut Vec<usize>) {
    match e {
        Expr::Num(_) => {}
        Expr::Var(k) => {
            let pos = match map.iter().position(|m| m == k) {
                Some(p) => p,
                None => {
                    map.push(*k);
                    map.len() - 1
                }
            };
            *k = pos;
        }
        Expr::Vector(items) | Expr::Call(_, items) => {
            items.iter_mut().for_each(|i| renumber(i, map))
        }
        Expr::Neg(inner) => renumber(inner, map),
        Expr::Bin(_, a, b) => {
            renumber(a, map);
            renumber(b, map);
        }
    }
}

/// An expression predicate that is not one of the recognised shapes: `sin(e₁ + px) ⋈ e₂`.
fn expression_pred() -> impl Strategy<Value = Predicate> {
    (
        scalar_expr(),
        scalar_expr(),
        0usize..4,
        prop::sample::select(vec![
            Comparison::Ge,
            Comparison::Gt,
            Comparison::Le,
            Comparison::Lt,
        ]),
        any::<bool>(),
    )
        .prop_map(|(a, b, k, op, negate)| {
            let with_var = Expr::Bin(BinOp::Add, Box::new(a), Box::new(Expr::Var(k)));
            let mut lhs = Expr::Call(Func::Sin, vec![with_var]);
            let mut rhs = b;
            let mut map = Vec::new();
            renumber(&mut lhs, &mut map);
            renumber(&mut rhs, &mut map);
            let names: Vec<&str> = map.iter().map(|&k| STATES[k]).collect();
            let p = Predicate::expression(&names, lhs, op, rhs);
            if negate {
                p.negated()
            } else {
                p
            }
        })
}

fn shaped_pred() -> impl Strategy<Value = Predicate> {
    prop_oneof![
        (
            components(4),
            prop::collection::vec(value(), 4),
            1e-3f64..10.0,
            any::<bool>()
        )
            .prop_map(|(q, c, r, outside)| {
                let c = &c[..q.len()];
                if outside {
                    Predicate::ball_outside(&q, c, r)
                } else {
                    Predicate::ball_inside(&q, c, r)
                }
            }),
        (
            components(4),
            prop::collection::vec((value(), 1e-3f64..10.0), 4),
            any::<bool>()
        )
            .prop_map(|(q, lo_w, inside)| {
                let lo: Vec<f64> = lo_w[..q.len()].iter().map(|(l, _)| *l).collect();
                let hi: Vec<f64> = lo_w[..q.len()].iter().map(|(l, w)| l + w).collect();
                if inside {
                    Predicate::box_inside(&q, &lo, &hi)
                } else {
                    Predicate::box_outside(&q, &lo, &hi)
                }
            })
            .prop_filter("a box needs lower < upper after rounding", |p| {
                match p.shape() {
                    Shape::Box { lower, upper } => lower.iter().zip(upper).all(|(l, u)| l < u),
                    _ => true,
                }
            }),
        (
            components(4),
            prop::collection::vec(value(), 4),
            value(),
            any::<bool>()
        )
            .prop_filter_map("a non-zero normal", |(q, n, d, negate)| {
                let n = &n[..q.len()];
                if n.iter().all(|&v| v == 0.0) {
                    return None;
                }
                let p = Predicate::half_plane(&q, n, d);
                Some(if negate { p.negated() } else { p })
            }),
    ]
}

fn random_task() -> impl Strategy<Value = Task> {
    let formula = prop::collection::vec(prop_oneof![shaped_pred(), expression_pred()], 0..3);
    let part = (
        any::<bool>(),
        0.0f64..20.0,
        0.0f64..10.0,
        formula,
        prop::option::of(0.0f64..5.0),
    );
    prop::collection::vec(part, 1..4).prop_map(|parts| {
        let mut b = Task::builder(&STATES);
        for (always, a, w, literals, lead) in parts {
            let op = if always {
                Temporal::Always
            } else {
                Temporal::Eventually
            };
            let lead = if always { None } else { lead };
            b = b.part(op, a, a + w, StateFormula::all(literals), lead);
        }
        b.build().unwrap()
    })
}

/// A ball's radius written `r^2` must not be negative (a parameter drawn negative in a sweep is
/// an invalid scenario, not the ball of `|r|`); a negative constant elsewhere is an expression.
#[test]
fn a_negative_ball_radius_is_an_error() {
    let e = error("G[0,6] (norm(p - [5,2])^2 >= (-1.5)^2)");
    assert_eq!((e.line, e.column), (1, 30));
    assert_eq!(
        e.message,
        "the ball's radius `(-1.5)^2` is -1.5: a radius must be ≥ 0"
    );
    let e = error("F[0,6] ((0 - 2)^2 >= norm(p)^2)");
    assert_eq!(
        e.message,
        "the ball's radius `(0 - 2)^2` is -2: a radius must be ≥ 0"
    );
    let vars = vars().with_constant("r", bcbf::lang::Constant::Number(-0.5));
    let e = parse_task("F[0,6] (norm(p - [2,4])^2 <= r^2)", &vars).unwrap_err();
    assert_eq!(
        e.message,
        "the ball's radius `r^2` is -0.5: a radius must be ≥ 0"
    );
    // Not a ball: a negative number squared on its own is fine.
    task("G[0,6] (px^2 >= (-1)^2)");
}
