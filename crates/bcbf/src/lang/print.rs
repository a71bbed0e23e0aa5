//! The printer: tasks, state formulas and predicates in the text syntax, so that parsing the output
//! gives back the same values.

use crate::spec::expr::{BinOp, Expr, Func};
use crate::spec::{Part, Predicate, Shape, Side, StateFormula, Task, Temporal};

/// Prints a task: its parts joined by ` & `, e.g.
/// `G[0, 6] (norm([px, py] - [5, 2])^2 >= 1.5^2) & F[0.2, 3] (norm([px, py] - [2, 4])^2 <= 1^2)`.
pub fn print_task(task: &Task) -> String {
    let parts: Vec<String> = task.parts().iter().map(print_part).collect();
    parts.join(" & ")
}

/// Prints one part: `G[a, b] (ψ)` or `F[a, b; lead = L] (ψ)`, `true` for an empty formula.
pub fn print_part(part: &Part) -> String {
    let op = match part.op {
        Temporal::Always => "G",
        Temporal::Eventually => "F",
    };
    let lead = match part.lead {
        Some(l) => format!("; lead = {l}"),
        None => String::new(),
    };
    let body = if part.formula.literals().is_empty() {
        "true".to_string()
    } else {
        format!("({})", print_state_formula(&part.formula))
    };
    format!("{op}[{}, {}{lead}] {body}", part.a, part.b)
}

/// Prints a state formula: `true`, or its predicates joined by ` & `.
pub fn print_state_formula(formula: &StateFormula) -> String {
    if formula.literals().is_empty() {
        return "true".into();
    }
    let literals: Vec<String> = formula.literals().iter().map(print_predicate).collect();
    literals.join(" & ")
}

fn num(v: f64) -> Expr {
    Expr::Num(v)
}

fn bin(op: BinOp, a: Expr, b: Expr) -> Expr {
    Expr::Bin(op, Box::new(a), Box::new(b))
}

fn show(e: &Expr, names: &[String]) -> String {
    // `Expr::display` spaces every binary operator; powers read better tight (`x^2`).
    without_negative_zero(e)
        .display(names)
        .to_string()
        .replace(" ^ ", "^")
}

/// `Expr::display` prints `-0.0` as `-0` without parentheses, which re-parses as a negation
/// (`-0^2` is `-(0^2)`); `0.0 == -0.0`, so printing it as `0` keeps the round trip exact.
fn without_negative_zero(e: &Expr) -> Expr {
    match e {
        Expr::Num(c) if *c == 0.0 => Expr::Num(0.0),
        Expr::Num(_) | Expr::Var(_) => e.clone(),
        Expr::Vector(items) => Expr::Vector(items.iter().map(without_negative_zero).collect()),
        Expr::Call(f, args) => Expr::Call(*f, args.iter().map(without_negative_zero).collect()),
        Expr::Neg(inner) => Expr::Neg(Box::new(without_negative_zero(inner))),
        Expr::Bin(op, a, b) => Expr::Bin(
            *op,
            Box::new(without_negative_zero(a)),
            Box::new(without_negative_zero(b)),
        ),
    }
}

/// Prints one predicate as a comparison.
///
/// - ball: `norm([px, py] - [5, 2])^2 >= 1.5^2` (outside) or `<=` (inside);
/// - box: `min(px - 0, 1 - px, py - 2, 3 - py) >= 0` (inside) or `<= 0` (outside);
/// - half-plane: `px + 2 * py <= 3` (inside, `n·q <= d`) or `>=` (outside);
/// - expression: `lhs ⋈ rhs`, or `!(lhs ⋈ rhs)` when negated.
pub fn print_predicate(p: &Predicate) -> String {
    let names = p.components();
    let q = || Expr::Vector((0..names.len()).map(Expr::Var).collect());
    let outside = p.side() == Side::Outside;
    match p.shape() {
        Shape::Ball { center, radius } => {
            let diff = bin(
                BinOp::Sub,
                q(),
                Expr::Vector(center.iter().map(|&c| num(c)).collect()),
            );
            let lhs = bin(BinOp::Pow, Expr::Call(Func::Norm, vec![diff]), num(2.0));
            let rhs = bin(BinOp::Pow, num(*radius), num(2.0));
            let op = if outside { ">=" } else { "<=" };
            format!("{} {op} {}", show(&lhs, names), show(&rhs, names))
        }
        Shape::Box { lower, upper } => {
            let mut pieces = Vec::with_capacity(2 * names.len());
            for (k, (&l, &u)) in lower.iter().zip(upper).enumerate() {
                pieces.push(bin(BinOp::Sub, Expr::Var(k), num(l)));
                pieces.push(bin(BinOp::Sub, num(u), Expr::Var(k)));
            }
            let op = if outside { "<=" } else { ">=" };
            format!("{} {op} 0", show(&Expr::Call(Func::Min, pieces), names))
        }
        Shape::HalfPlane { normal, offset } => {
            let mut lhs: Option<Expr> = None;
            for (k, &n) in normal.iter().enumerate() {
                let term = if n == 1.0 {
                    Expr::Var(k)
                } else if n == -1.0 {
                    Expr::Neg(Box::new(Expr::Var(k)))
                } else {
                    bin(BinOp::Mul, num(n), Expr::Var(k))
                };
                lhs = Some(match lhs {
                    None => term,
                    Some(acc) => bin(BinOp::Add, acc, term),
                });
            }
            let lhs = lhs.unwrap_or(num(0.0));
            let op = if outside { ">=" } else { "<=" };
            format!("{} {op} {}", show(&lhs, names), show(&num(*offset), names))
        }
        Shape::Expression { lhs, op, rhs } => {
            let text = format!("{} {} {}", show(lhs, names), op.symbol(), show(rhs, names));
            if outside {
                format!("!({text})")
            } else {
                text
            }
        }
    }
}
