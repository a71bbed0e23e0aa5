//! The convex models of predicates the MPC backup builds its subproblems from, as rows of a
//! [`ConicProgram`].
//!
//! Every predicate `h_μ` is concave (ball inside, box inside), convex (ball outside, box outside) or
//! affine (half-plane) in its components. A constraint `Σ cₜ h_μₜ(xₜ) + (affine) ≥ 0` keeps its one
//! concave term exactly (a rotated second-order cone for a ball, linear rows for a box) and replaces
//! every convex term by its linearization at the previous plan, which is a lower bound of it. The
//! convex program's feasible set then lies inside the true one (the convex–concave procedure), so
//! every iterate of the sequential scheme satisfies the true constraints. Expression predicates, whose
//! curvature is not known, are linearized too, without that guarantee.

use crate::solver::{Affine, ConeMark, ConicProgram};
use crate::spec::{Predicate, Shape};

/// Adding a node's state components to an [`Affine`].
pub trait NodeComponent {
    /// Adds `c` times component `i` of `node`: a constant at a fixed node, a term at a variable
    /// one.
    fn add_component(&mut self, node: NodeState<'_>, i: usize, c: f64);
}

impl NodeComponent for Affine {
    fn add_component(&mut self, node: NodeState<'_>, i: usize, c: f64) {
        match node {
            NodeState::Fixed(x) => self.constant += c * x[i],
            NodeState::Variables(off) => self.terms.push((off + i, c)),
        }
    }
}

/// The curvature of a term `coef · h_μ` in the state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Curvature {
    Affine,
    Concave,
    Convex,
    /// An expression predicate: linearized, with no lower-bound guarantee.
    Unknown,
}

/// The state at one node of a horizon: either fixed numbers (the measured `x₀`) or variables.
#[derive(Debug, Clone, Copy)]
pub enum NodeState<'a> {
    /// A known state.
    Fixed(&'a [f64]),
    /// Variables `z[offset + i]` for component `i`.
    Variables(usize),
}

/// One term `coef · h_μ(x)` of a constraint, with the linearization point `x̄` of the node.
#[derive(Debug, Clone, Copy)]
pub struct PredicateTerm<'a> {
    /// The predicate.
    pub predicate: &'a Predicate,
    /// Its coefficient.
    pub coef: f64,
    /// The node's state.
    pub node: NodeState<'a>,
    /// The linearization point of the node.
    pub linearize_at: &'a [f64],
}

impl PredicateTerm<'_> {
    /// Whether `coef · h_μ` is concave and not affine, so that it is kept exactly.
    fn is_strictly_concave(&self) -> bool {
        matches!(self.node, NodeState::Variables(_)) && self.curvature() == Curvature::Concave
    }

    /// Whether this term is replaced by its linearization: a convex term, or an expression whose
    /// curvature is unknown, at a variable node.
    fn is_linearized(&self) -> bool {
        matches!(self.node, NodeState::Variables(_))
            && matches!(self.curvature(), Curvature::Convex | Curvature::Unknown)
    }

    /// The curvature of `coef · h_μ` in the state.
    fn curvature(&self) -> Curvature {
        let sigma = self.coef * self.predicate.side().sign();
        match self.predicate.shape() {
            Shape::HalfPlane { .. } => Curvature::Affine,
            Shape::Expression { .. } => Curvature::Unknown,
            Shape::Ball { .. } | Shape::Box { .. } if sigma > 0.0 => Curvature::Concave,
            Shape::Ball { .. } | Shape::Box { .. } => Curvature::Convex,
        }
    }

    /// Adds `coef · h_μ` to `out`: exactly if it is affine or the node is fixed, else its
    /// linearization at `x̄`.
    fn add_affine_model(&self, grad: &mut [f64], out: &mut Affine) {
        let constant = match self.node {
            NodeState::Fixed(x) => self.coef * self.predicate.value(x),
            NodeState::Variables(_) => {
                let xb = self.linearize_at;
                let h = self.predicate.value_grad(xb, grad);
                let mut constant = self.coef * h;
                for &i in self.predicate.indices() {
                    out.add_component(self.node, i, self.coef * grad[i]);
                    constant -= self.coef * grad[i] * xb[i];
                }
                constant
            }
        };
        out.constant += constant;
    }
}

/// The linear model `value + grad · (x − x̄)` of a function at a node (just `value` at a fixed node,
/// where `value` must be the function at the fixed state).
pub fn linear_model(value: f64, grad: &[f64], node: NodeState<'_>, xbar: &[f64]) -> Affine {
    let mut out = Affine::constant(value);
    if let NodeState::Variables(_) = node {
        for (i, &g) in grad.iter().enumerate() {
            if g != 0.0 {
                out.add_component(node, i, g);
                out.constant -= g * xbar[i];
            }
        }
    }
    out
}

/// Whether any term of a constraint would be linearized (a convex term at a variable node).
pub fn has_linearized_term(terms: &[PredicateTerm<'_>]) -> bool {
    terms.iter().any(PredicateTerm::is_linearized)
}

/// Writes predicate constraints into a program, with a gradient buffer of the state's length.
#[derive(Debug, Clone, Default)]
pub struct ConvexModel {
    grad: Vec<f64>,
}

impl ConvexModel {
    /// The model for an `n`-state plant.
    pub fn new(n: usize) -> Self {
        ConvexModel { grad: vec![0.0; n] }
    }

    /// `Σ terms + rest ≥ 0` into `prog`, modelled as the module docs describe.
    pub fn predicate_constraint(
        &mut self,
        prog: &mut ConicProgram,
        terms: &[PredicateTerm<'_>],
        rest: Affine,
    ) {
        let exact = terms.iter().position(|t| t.is_strictly_concave());
        let mut other = rest;
        for (k, t) in terms.iter().enumerate() {
            if Some(k) != exact {
                t.add_affine_model(&mut self.grad, &mut other);
            }
        }
        match exact {
            None => prog.non_negative(other),
            Some(k) => concave_constraint(prog, &terms[k], other),
        }
    }

    /// `Σ terms + rest + σ ≥ 0` into `prog` with a new slack `σ ≥ 0` that costs `weight · σ`;
    /// returns the slack's index and the marks around the constraint itself (without the slack's
    /// own row `σ ≥ 0`). An exact (L1) penalty: with a weight above the constraint's multiplier the
    /// slack is zero whenever the hard constraint is feasible.
    pub fn soft_predicate_constraint(
        &mut self,
        prog: &mut ConicProgram,
        terms: &[PredicateTerm<'_>],
        mut rest: Affine,
        weight: f64,
    ) -> (usize, ConeMark, ConeMark) {
        let slack = prog.add_variable(weight);
        rest.terms.push((slack, 1.0));
        prog.non_negative(Affine::term(slack, 1.0));
        let from = prog.mark();
        self.predicate_constraint(prog, terms, rest);
        (slack, from, prog.mark())
    }
}

/// `coef · h_μ(x) + other ≥ 0` into `prog` for a concave `coef · h_μ`, with
/// `σ = coef · sign > 0`.
fn concave_constraint(prog: &mut ConicProgram, term: &PredicateTerm<'_>, other: Affine) {
    let sigma = term.coef * term.predicate.side().sign();
    let idx = term.predicate.indices();
    match term.predicate.shape() {
        Shape::Ball { center, radius } => {
            // σ (r² − ‖q − c‖²) + other ≥ 0  ⇔  ‖q − c‖² ≤ w := r² + other/σ,
            // the rotated cone (w + 1, 2(q − c), w − 1) ∈ SOC.
            let mut w = Affine::scaled(&other, 1.0 / sigma);
            w.constant += radius * radius;
            prog.push_cone_row(&w).constant += 1.0;
            for (k, &i) in idx.iter().enumerate() {
                let d = prog.new_cone_row();
                d.add_component(term.node, i, 2.0);
                d.constant -= 2.0 * center[k];
            }
            prog.push_cone_row(&w).constant -= 1.0;
            prog.close_cone();
        }
        Shape::Box { lower, upper } => {
            // σ minₚ pieceₚ + other ≥ 0  ⇔  σ pieceₚ + other ≥ 0 for every piece.
            for (k, &i) in idx.iter().enumerate() {
                let mut lo = other.clone();
                lo.add_component(term.node, i, sigma);
                lo.constant -= sigma * lower[k];
                prog.non_negative(lo);
                let mut hi = other.clone();
                hi.add_component(term.node, i, -sigma);
                hi.constant += sigma * upper[k];
                prog.non_negative(hi);
            }
        }
        Shape::HalfPlane { .. } | Shape::Expression { .. } => {
            unreachable!("only concave balls and boxes are kept exactly")
        }
    }
}
