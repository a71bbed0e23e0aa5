//! A predicate `h_μ(x) ≥ e` as rows of a [`ConicProgram`], where the state `x` at a checkpoint is
//! an affine expression of the program's variables (the linearized rollout, `grid.rs`).
//!
//! As in the MPC backup's convex models: a concave `h_μ` is kept exactly (a ball to be inside as a
//! rotated second-order cone, a box to be inside as its faces), an affine one (a half-plane) is a
//! row, and a convex one (a ball or box to be outside) is replaced by its linearization at a chosen
//! point, which is a lower bound of it, so that the row is a restriction of the true constraint.
//! Expression predicates, whose curvature is not known, are linearized without that guarantee.

use crate::solver::{Affine, ConicProgram};
use crate::spec::{Predicate, Shape, Side};

/// How a predicate enters the program.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Curvature {
    /// Kept exactly (affine or concave).
    Exact,
    /// Linearized: convex (a restriction) or unknown (an expression).
    Linearized,
}

/// How `μ` enters the program.
pub(crate) fn curvature(mu: &Predicate) -> Curvature {
    match (mu.shape(), mu.side()) {
        (Shape::HalfPlane { .. }, _) => Curvature::Exact,
        (Shape::Ball { .. } | Shape::Box { .. }, Side::Inside) => Curvature::Exact,
        _ => Curvature::Linearized,
    }
}

/// The margin `e` that stands for a clearance of `delta` in the predicate's components: `2rδ` for a
/// ball (`r² − (r − δ)² ≈ 2rδ`), `‖n‖δ` for a half-plane, `δ` for a box and for an expression (in
/// the expression's own units).
pub(crate) fn margin(mu: &Predicate, delta: f64) -> f64 {
    match mu.shape() {
        Shape::Ball { radius, .. } => 2.0 * radius * delta,
        Shape::HalfPlane { normal, .. } => normal.iter().map(|c| c * c).sum::<f64>().sqrt() * delta,
        Shape::Box { .. } | Shape::Expression { .. } => delta,
    }
}

/// `h_μ(x) − e + σ ≥ 0` into `prog`, with `state(i)` the affine expression of state component `i`,
/// `slack` the index of `σ` (if any) and `at` the full state where a linearized predicate is
/// linearized. `grad` is a buffer of the state's length.
pub(crate) fn predicate_rows(
    prog: &mut ConicProgram,
    mu: &Predicate,
    state: &dyn Fn(usize) -> Affine,
    e: f64,
    slack: Option<usize>,
    at: &[f64],
    grad: &mut [f64],
) {
    let with_slack = |mut row: Affine, c: f64| {
        row.constant += c;
        if let Some(s) = slack {
            row.terms.push((s, 1.0));
        }
        row
    };
    let idx = mu.indices();
    let sign = mu.side().sign();
    match (mu.shape(), curvature(mu)) {
        (Shape::HalfPlane { normal, offset }, _) => {
            // sign · (offset − n·q) − e + σ ≥ 0.
            let mut row = Affine::constant(sign * offset);
            for (k, &i) in idx.iter().enumerate() {
                row.add_scaled(&state(i), -sign * normal[k]);
            }
            prog.non_negative(with_slack(row, -e));
        }
        (Shape::Ball { center, radius }, Curvature::Exact) => {
            // r² − ‖q − c‖² ≥ e − σ  ⇔  ‖q − c‖² ≤ w := r² − e + σ, the rotated cone
            // (w + 1, 2(q − c), w − 1) ∈ SOC.
            let w = with_slack(Affine::constant(radius * radius), -e);
            prog.push_cone_row(&w).constant += 1.0;
            for (k, &i) in idx.iter().enumerate() {
                let d = prog.new_cone_row();
                d.add_scaled(&state(i), 2.0);
                d.constant -= 2.0 * center[k];
            }
            prog.push_cone_row(&w).constant -= 1.0;
            prog.close_cone();
        }
        (Shape::Box { lower, upper }, Curvature::Exact) => {
            for (k, &i) in idx.iter().enumerate() {
                let q = state(i);
                let mut lo = q.clone();
                lo.constant -= lower[k];
                prog.non_negative(with_slack(lo, -e));
                let mut hi = Affine::scaled(&q, -1.0);
                hi.constant += upper[k];
                prog.non_negative(with_slack(hi, -e));
            }
        }
        _ => {
            // h(x̄) + ∇h(x̄)·(x − x̄) − e + σ ≥ 0.
            let h = mu.value_grad(at, grad);
            let mut row = Affine::constant(h);
            for &i in idx {
                if grad[i] != 0.0 {
                    row.add_scaled(&state(i), grad[i]);
                    row.constant -= grad[i] * at[i];
                }
            }
            prog.non_negative(with_slack(row, -e));
        }
    }
}
