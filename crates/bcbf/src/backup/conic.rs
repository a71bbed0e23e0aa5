//! A small builder of conic programs in Clarabel's form `min ½zᵀPz + qᵀz  s.t.  Az + s = b, s ∈ K`,
//! from affine expressions, and the convex models of predicates used by the MPC backup.
//!
//! Every predicate `h_μ` is concave (ball inside, box inside), convex (ball outside, box outside) or
//! affine (half-plane) in its components. A constraint `Σ cₜ h_μₜ(xₜ) + (affine) ≥ 0` keeps its one
//! concave term exactly (a rotated second-order cone for a ball, linear rows for a box) and replaces
//! every convex term by its linearization at the previous plan, which is a lower bound of it. The
//! convex program's feasible set then lies inside the true one (the convex–concave procedure), so
//! every iterate of the sequential scheme satisfies the true constraints. Expression predicates, whose
//! curvature is not known, are linearized too, without that guarantee.

pub mod ipm;

use crate::spec::{Predicate, Shape};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use ipm::{Cones, Ipm, IpmSettings, IpmStatus, Rows};
use smallvec::SmallVec;

/// The terms of an [`Affine`]: up to 16 are held inline, so that building the MPC's rows (a
/// dynamics row has `1 + n + m` terms) does not allocate.
pub type Terms = SmallVec<[(usize, f64); 16]>;

/// An affine expression `Σ cᵢ zᵢ + constant` over the program's variables.
#[derive(Debug, Clone, Default)]
pub struct Affine {
    /// `(variable, coefficient)` pairs; repeated variables add up.
    pub terms: Terms,
    /// The constant.
    pub constant: f64,
}

impl Affine {
    /// A constant.
    pub fn constant(c: f64) -> Self {
        Affine {
            terms: Terms::new(),
            constant: c,
        }
    }

    /// The single term `c · zᵢ`.
    pub fn term(i: usize, c: f64) -> Self {
        let mut terms = Terms::new();
        terms.push((i, c));
        Affine {
            terms,
            constant: 0.0,
        }
    }

    /// The value at `z`.
    pub fn value(&self, z: &[f64]) -> f64 {
        self.constant + self.terms.iter().map(|&(j, v)| v * z[j]).sum::<f64>()
    }

    /// Adds `c · e`.
    pub fn add_scaled(&mut self, e: &Affine, c: f64) {
        self.terms.extend(e.terms.iter().map(|&(i, v)| (i, c * v)));
        self.constant += c * e.constant;
    }

    /// Adds `c` times component `i` of `node` (a number at a fixed node): the same as adding
    /// `c · node.component(i)`, without building it.
    pub fn add_component(&mut self, node: NodeState<'_>, i: usize, c: f64) {
        match node {
            NodeState::Fixed(x) => self.constant += c * x[i],
            NodeState::Variables(off) => self.terms.push((off + i, c)),
        }
    }

    /// `c · e`.
    pub fn scaled(e: &Affine, c: f64) -> Self {
        let mut out = Affine::default();
        out.add_scaled(e, c);
        out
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

impl NodeState<'_> {
    /// Component `i` as an affine expression.
    pub fn component(&self, i: usize) -> Affine {
        match self {
            NodeState::Fixed(x) => Affine::constant(x[i]),
            NodeState::Variables(off) => Affine::term(off + i, 1.0),
        }
    }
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

/// A position in a program's list of constraints (see [`ConicProgram::mark`]): the constraints
/// added between two marks are a span whose margin [`ConicProgram::min_margin`] measures.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ConeMark {
    ineq: usize,
    socs: usize,
}

/// Rows of a conic program, grouped by cone, and the quadratic objective.
#[derive(Debug, Default)]
pub struct ConicProgram {
    n: usize,
    eq: RowPool,
    ineq: RowPool,
    socs: SocRows,
    q: Vec<f64>,
    p_diag: Vec<f64>,
    grad: Vec<f64>,
    cache: SolverCache,
    solver: ConicSolver,
    warm_start: bool,
    /// Whether the structured solver's polish is off (it is on by default).
    no_polish: bool,
    ipm: IpmWork,
}

/// Rows kept for reuse: clearing keeps every row's storage, and rows are filled in place or copied
/// term by term into kept slots (an [`Affine`] holds its terms inline, so moving one copies its
/// whole inline array).
#[derive(Default)]
struct RowPool {
    rows: Vec<Affine>,
    len: usize,
}

impl std::fmt::Debug for RowPool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // The rows in use only, not the kept ones past them.
        f.debug_list().entries(self.iter()).finish()
    }
}

impl RowPool {
    fn clear(&mut self) {
        self.len = 0;
    }

    /// A new row, empty.
    fn next(&mut self) -> &mut Affine {
        if self.len == self.rows.len() {
            self.rows.push(Affine::default());
        }
        let e = &mut self.rows[self.len];
        self.len += 1;
        e.terms.clear();
        e.constant = 0.0;
        e
    }

    /// A new row, a copy of `e`.
    fn push(&mut self, e: &Affine) -> &mut Affine {
        let row = self.next();
        for &t in &e.terms {
            row.terms.push(t);
        }
        row.constant = e.constant;
        row
    }
}

impl std::ops::Deref for RowPool {
    type Target = [Affine];

    fn deref(&self) -> &[Affine] {
        &self.rows[..self.len]
    }
}

impl Clone for RowPool {
    fn clone(&self) -> Self {
        RowPool {
            rows: self.to_vec(),
            len: self.len,
        }
    }

    fn clone_from(&mut self, other: &Self) {
        self.clear();
        for e in other.iter() {
            self.push(e);
        }
    }
}

/// The rows of the second-order cones, stored flat (cone `c` holds rows `ends[c−1]..ends[c]`), so
/// that a program rebuilt with the same shape reuses its storage.
#[derive(Debug, Clone, Default)]
struct SocRows {
    rows: RowPool,
    ends: Vec<usize>,
}

impl SocRows {
    fn clear(&mut self) {
        self.rows.clear();
        self.ends.clear();
    }

    fn len(&self) -> usize {
        self.ends.len()
    }

    /// Appends a row to the cone being built.
    fn push_row(&mut self, e: &Affine) -> &mut Affine {
        self.rows.push(e)
    }

    /// Appends an empty row to the cone being built, to be filled in place.
    fn new_row(&mut self) -> &mut Affine {
        self.rows.next()
    }

    /// Closes the cone being built.
    fn close(&mut self) {
        self.ends.push(self.rows.len());
    }

    /// The cones' rows, in order.
    fn iter(&self) -> impl Iterator<Item = &[Affine]> + '_ {
        (0..self.ends.len()).map(move |c| self.cone(c))
    }

    fn cone(&self, c: usize) -> &[Affine] {
        let start = if c == 0 { 0 } else { self.ends[c - 1] };
        &self.rows[start..self.ends[c]]
    }
}

/// Which solver [`ConicProgram::solve`] uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ConicSolver {
    /// The structured interior-point solver of [`ipm`] (the default, BENCHMARKS.md); a solve it
    /// cannot finish (iteration limit, numerical failure) is handed to Clarabel.
    #[default]
    Ipm,
    /// Clarabel only.
    Clarabel,
}

/// The structured solver, its row-form data and its counters.
#[derive(Debug, Default)]
struct IpmWork {
    solver: Ipm,
    rows: Rows,
    cones: Cones,
    terms: Vec<(usize, f64)>,
    /// The columns of every row's terms as the last converted program listed them (row `r`'s at
    /// `raw_ptr[r]..raw_ptr[r + 1]`), and each term's place in `rows.vals`: a program whose rows
    /// list the same columns in the same order (the MPC's, step after step) is converted by
    /// scattering its values into the same row form, without sorting its terms again.
    raw_ptr: Vec<usize>,
    raw_cols: Vec<usize>,
    place: Vec<usize>,
    /// Solves finished by the structured solver, and those handed to Clarabel.
    finished: usize,
    handed_over: usize,
}

impl IpmWork {
    /// Whether the rows of `parts` (in order) list the columns of the last converted program's
    /// rows, with the same cones.
    fn same_layout(
        &self,
        parts: [&[Affine]; 3],
        (eq, nonneg, mut socs): (usize, usize, impl Iterator<Item = usize>),
    ) -> bool {
        if self.cones.eq != eq
            || self.cones.nonneg != nonneg
            || !self.cones.socs.iter().all(|&d| socs.next() == Some(d))
            || socs.next().is_some()
            || self.raw_ptr.len() != parts.iter().map(|p| p.len()).sum::<usize>() + 1
        {
            return false;
        }
        let mut r = 0;
        for part in parts {
            for e in part {
                let raw = &self.raw_cols[self.raw_ptr[r]..self.raw_ptr[r + 1]];
                r += 1;
                if raw.len() != e.terms.len() || raw.iter().zip(&e.terms).any(|(&j, t)| j != t.0) {
                    return false;
                }
            }
        }
        true
    }

    /// Converts the rows of `parts` (in order; `cones`: the zero-cone and nonnegative rows'
    /// numbers and the second-order cones' dimensions) to row form: by scattering into the last
    /// layout when [`IpmWork::same_layout`], else anew, recording the layout.
    fn convert<S: Iterator<Item = usize> + Clone>(
        &mut self,
        parts: [&[Affine]; 3],
        cones: (usize, usize, S),
    ) {
        if self.same_layout(parts, cones.clone()) {
            self.rows.vals.iter_mut().for_each(|v| *v = 0.0);
            let (mut r, mut t) = (0, 0);
            for part in parts {
                for e in part {
                    // s = b − A z = constant + terms · z.
                    for &(_, v) in &e.terms {
                        self.rows.vals[self.place[t]] -= v;
                        t += 1;
                    }
                    self.rows.b[r] = e.constant;
                    r += 1;
                }
            }
            return;
        }
        self.rows.clear();
        self.raw_ptr.clear();
        self.raw_ptr.push(0);
        self.raw_cols.clear();
        self.place.clear();
        for e in parts.into_iter().flatten() {
            self.terms.clear();
            self.terms.extend(e.terms.iter().map(|&(j, v)| (j, -v)));
            let start = self.rows.cols.len();
            self.rows.push(&mut self.terms, e.constant);
            let cols = &self.rows.cols[start..];
            for &(j, _) in &e.terms {
                self.raw_cols.push(j);
                let at = cols
                    .binary_search(&j)
                    .expect("a term's column is in its row");
                self.place.push(start + at);
            }
            self.raw_ptr.push(self.raw_cols.len());
        }
        self.cones.eq = cones.0;
        self.cones.nonneg = cones.1;
        self.cones.socs.clear();
        self.cones.socs.extend(cones.2);
    }
}

/// The Clarabel solver of the last solve and the structure it was built for: a program with the
/// same cones and the same sparsity of `A` and `P` is solved by updating the data of this solver
/// (Clarabel's data-update API, presolve off, structural zeros kept), which skips the set-up
/// (equilibration is kept from the set-up, the KKT system's ordering and symbolic factorization
/// are reused).
#[derive(Default)]
struct SolverCache {
    solver: Option<DefaultSolver<f64>>,
    cones: Vec<SupportedConeT<f64>>,
    a_colptr: Vec<usize>,
    a_rowval: Vec<usize>,
    p_colptr: Vec<usize>,
    p_rowval: Vec<usize>,
    /// Solves that reused the solver, and set-ups.
    reused: usize,
    built: usize,
}

impl std::fmt::Debug for SolverCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SolverCache")
            .field("built", &self.built)
            .field("reused", &self.reused)
            .finish()
    }
}

impl SolverCache {
    /// Whether the cached solver was built for this structure.
    fn matches(
        &self,
        cones: &[SupportedConeT<f64>],
        a: &CscMatrix<f64>,
        p: &CscMatrix<f64>,
    ) -> bool {
        self.solver.is_some()
            && self.cones == cones
            && self.a_colptr == a.colptr
            && self.a_rowval == a.rowval
            && self.p_colptr == p.colptr
            && self.p_rowval == p.rowval
    }

    /// A solver for this program: the cached one with its data updated when the structure matches,
    /// else a new one (`None` if Clarabel rejects the data). (`Vec`s because Clarabel's update
    /// traits are implemented for sized types only.)
    #[allow(clippy::ptr_arg)]
    fn solver(
        &mut self,
        p: &CscMatrix<f64>,
        q: &Vec<f64>,
        a: &CscMatrix<f64>,
        b: &Vec<f64>,
        cones: &[SupportedConeT<f64>],
        mut settings: DefaultSettings<f64>,
    ) -> Option<&mut DefaultSolver<f64>> {
        if self.matches(cones, a, p) {
            let solver = self.solver.as_mut().expect("checked by matches");
            if solver.update_data(&p.nzval, q, &a.nzval, b).is_ok() {
                self.reused += 1;
                return self.solver.as_mut();
            }
        }
        settings.presolve_enable = false;
        settings.input_sparse_dropzeros = false;
        self.solver = DefaultSolver::new(p, q, a, b, cones, settings).ok();
        self.built += 1;
        self.cones.clear();
        self.cones.extend_from_slice(cones);
        self.a_colptr.clone_from(&a.colptr);
        self.a_rowval.clone_from(&a.rowval);
        self.p_colptr.clone_from(&p.colptr);
        self.p_rowval.clone_from(&p.rowval);
        self.solver.as_mut()
    }
}

/// The outcome of a conic solve.
#[derive(Debug, Clone)]
pub struct ConicSolution {
    /// Clarabel's status.
    pub status: SolverStatus,
    /// The primal solution (meaningful when solved).
    pub z: Vec<f64>,
    /// Interior-point iterations.
    pub iterations: u32,
}

impl ConicSolution {
    /// Solved, or solved to reduced accuracy.
    pub fn is_solved(&self) -> bool {
        matches!(
            self.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        )
    }
}

impl ConicProgram {
    /// Clears the program for `n` variables with state length `state_dim`, keeping allocations.
    pub fn reset(&mut self, n: usize, state_dim: usize) {
        self.n = n;
        self.eq.clear();
        self.ineq.clear();
        self.socs.clear();
        self.q.clear();
        self.q.resize(n, 0.0);
        self.p_diag.clear();
        self.p_diag.resize(n, 0.0);
        self.grad.resize(state_dim, 0.0);
    }

    /// Adds `c zᵢ` to the linear objective.
    pub fn add_linear_cost(&mut self, i: usize, c: f64) {
        self.q[i] += c;
    }

    /// Adds `½ w zᵢ²` to the objective.
    pub fn add_quadratic_cost(&mut self, i: usize, w: f64) {
        self.p_diag[i] += w;
    }

    /// `e = 0`.
    pub fn equal_zero(&mut self, e: Affine) {
        self.eq.push(&e);
    }

    /// A new row `e = 0`, empty, to be filled in place (the same as [`ConicProgram::equal_zero`]
    /// of the filled row, without building it first).
    pub fn new_equal_zero(&mut self) -> &mut Affine {
        self.eq.next()
    }

    /// `e ≥ 0`.
    pub fn non_negative(&mut self, e: Affine) {
        self.ineq.push(&e);
    }

    /// A new row `e ≥ 0`, empty, to be filled in place (the same as
    /// [`ConicProgram::non_negative`] of the filled row, without building it first).
    pub fn new_non_negative(&mut self) -> &mut Affine {
        self.ineq.next()
    }

    /// Adds a variable with linear cost `c` and returns its index.
    pub fn add_variable(&mut self, c: f64) -> usize {
        self.n += 1;
        self.q.push(c);
        self.p_diag.push(0.0);
        self.n - 1
    }

    /// `e + σ ≥ 0` with a new slack `σ ≥ 0` costing `weight · σ`; returns the slack's index.
    pub fn soft_non_negative(&mut self, mut e: Affine, weight: f64) -> usize {
        let slack = self.add_variable(weight);
        e.terms.push((slack, 1.0));
        self.non_negative(Affine::term(slack, 1.0));
        self.non_negative(e);
        slack
    }

    /// `Σ terms + rest + σ ≥ 0` with a new slack `σ ≥ 0` that costs `weight · σ`; returns the slack's
    /// index and the marks around the constraint itself (without the slack's own row `σ ≥ 0`). An
    /// exact (L1) penalty: with a weight above the constraint's multiplier the slack is zero whenever
    /// the hard constraint is feasible.
    pub fn soft_predicate_constraint(
        &mut self,
        terms: &[PredicateTerm<'_>],
        mut rest: Affine,
        weight: f64,
    ) -> (usize, ConeMark, ConeMark) {
        let slack = self.add_variable(weight);
        rest.terms.push((slack, 1.0));
        self.non_negative(Affine::term(slack, 1.0));
        let from = self.mark();
        self.predicate_constraint(terms, rest);
        (slack, from, self.mark())
    }

    /// The current end of the inequality and cone lists.
    pub fn mark(&self) -> ConeMark {
        ConeMark {
            ineq: self.ineq.len(),
            socs: self.socs.len(),
        }
    }

    /// The smallest margin at `z` of the constraints added between marks `from` and `to`: `e(z)` of
    /// an inequality, `e₀(z) − ‖(e₁(z), …)‖` of a cone (`+∞` for an empty span). A positive margin
    /// means every constraint of the span is strictly inactive at `z`.
    pub fn min_margin(&self, from: ConeMark, to: ConeMark, z: &[f64]) -> f64 {
        let ineq = self.ineq[from.ineq..to.ineq].iter().map(|e| e.value(z));
        let socs = (from.socs..to.socs).map(|c| {
            let c = self.socs.cone(c);
            let r = c[1..]
                .iter()
                .map(|e| e.value(z).powi(2))
                .sum::<f64>()
                .sqrt();
            c[0].value(z) - r
        });
        ineq.chain(socs).fold(f64::INFINITY, f64::min)
    }

    /// Whether any term of a constraint would be linearized (a convex term at a variable node).
    pub fn has_linearized_term(terms: &[PredicateTerm<'_>]) -> bool {
        terms.iter().any(PredicateTerm::is_linearized)
    }

    /// `Σ terms + rest ≥ 0`, modelled as the module docs describe.
    pub fn predicate_constraint(&mut self, terms: &[PredicateTerm<'_>], rest: Affine) {
        let exact = terms.iter().position(|t| t.is_strictly_concave());
        let mut other = rest;
        for (k, t) in terms.iter().enumerate() {
            if Some(k) != exact {
                t.add_affine_model(&mut self.grad, &mut other);
            }
        }
        match exact {
            None => self.non_negative(other),
            Some(k) => self.concave_constraint(&terms[k], other),
        }
    }

    /// `coef · h_μ(x) + other ≥ 0` for a concave `coef · h_μ`, with `σ = coef · sign > 0`.
    fn concave_constraint(&mut self, term: &PredicateTerm<'_>, other: Affine) {
        let sigma = term.coef * term.predicate.side().sign();
        let idx = term.predicate.indices();
        match term.predicate.shape() {
            Shape::Ball { center, radius } => {
                // σ (r² − ‖q − c‖²) + other ≥ 0  ⇔  ‖q − c‖² ≤ w := r² + other/σ,
                // the rotated cone (w + 1, 2(q − c), w − 1) ∈ SOC.
                let mut w = Affine::scaled(&other, 1.0 / sigma);
                w.constant += radius * radius;
                self.socs.push_row(&w).constant += 1.0;
                for (k, &i) in idx.iter().enumerate() {
                    let d = self.socs.new_row();
                    d.add_component(term.node, i, 2.0);
                    d.constant -= 2.0 * center[k];
                }
                self.socs.push_row(&w).constant -= 1.0;
                self.socs.close();
            }
            Shape::Box { lower, upper } => {
                // σ minₚ pieceₚ + other ≥ 0  ⇔  σ pieceₚ + other ≥ 0 for every piece.
                for (k, &i) in idx.iter().enumerate() {
                    let mut lo = other.clone();
                    lo.add_component(term.node, i, sigma);
                    lo.constant -= sigma * lower[k];
                    self.non_negative(lo);
                    let mut hi = other.clone();
                    hi.add_component(term.node, i, -sigma);
                    hi.constant += sigma * upper[k];
                    self.non_negative(hi);
                }
            }
            Shape::HalfPlane { .. } | Shape::Expression { .. } => {
                unreachable!("only concave balls and boxes are kept exactly")
            }
        }
    }

    /// Number of constraint rows.
    pub fn rows(&self) -> usize {
        self.eq.len() + self.ineq.len() + self.socs.rows.len()
    }

    /// How many solves set Clarabel up anew and how many updated the previous solver's data.
    pub fn solver_counts(&self) -> (usize, usize) {
        (self.cache.built, self.cache.reused)
    }

    /// A copy of the program's data (rows, cones, objective), without solver state.
    pub fn snapshot(&self) -> ConicProgram {
        ConicProgram {
            n: self.n,
            eq: self.eq.clone(),
            ineq: self.ineq.clone(),
            socs: self.socs.clone(),
            q: self.q.clone(),
            p_diag: self.p_diag.clone(),
            grad: self.grad.clone(),
            solver: self.solver,
            ..ConicProgram::default()
        }
    }

    /// The equality rows (`e = 0`).
    pub fn equalities(&self) -> &[Affine] {
        &self.eq
    }

    /// The inequality rows (`e ≥ 0`).
    pub fn inequalities(&self) -> &[Affine] {
        &self.ineq
    }

    /// The objective's diagonal `P` and linear term `q` (`½ zᵀPz + qᵀz`).
    pub fn costs(&self) -> (&[f64], &[f64]) {
        (&self.p_diag, &self.q)
    }

    /// The objective `½ zᵀPz + qᵀz` at `z`.
    pub fn objective(&self, z: &[f64]) -> f64 {
        (0..self.n)
            .map(|i| 0.5 * self.p_diag[i] * z[i] * z[i] + self.q[i] * z[i])
            .sum()
    }

    /// The largest violation of the program's constraints at `z`: `|e|` on equalities, `−e` on
    /// inequalities, `‖(e₁, …)‖ − e₀` on cones (0 when `z` is feasible).
    pub fn violation(&self, z: &[f64]) -> f64 {
        let eq = self.eq.iter().map(|e| e.value(z).abs());
        let ineq = self.ineq.iter().map(|e| -e.value(z));
        let socs = self.socs.iter().map(|c| {
            let t = c[0].value(z);
            let r = c[1..]
                .iter()
                .map(|e| e.value(z).powi(2))
                .sum::<f64>()
                .sqrt();
            r - t
        });
        eq.chain(ineq).chain(socs).fold(0.0, f64::max)
    }

    /// A second-order cone `(e₀, e₁, …) ∈ SOC`, `e₀ ≥ ‖(e₁, …)‖`.
    pub fn second_order_cone(&mut self, rows: Vec<Affine>) {
        for e in &rows {
            self.socs.push_row(e);
        }
        self.socs.close();
    }

    /// Replaces this program's data by `other`'s, keeping this program's solvers (so that a
    /// program of the same structure reuses them, as in the MPC).
    pub fn load(&mut self, other: &ConicProgram) {
        self.n = other.n;
        self.eq.clone_from(&other.eq);
        self.ineq.clone_from(&other.ineq);
        self.socs.clone_from(&other.socs);
        self.q.clone_from(&other.q);
        self.p_diag.clone_from(&other.p_diag);
    }

    /// Number of variables.
    pub fn variables(&self) -> usize {
        self.n
    }

    /// Number of second-order cones.
    pub fn cone_count(&self) -> usize {
        self.socs.len()
    }

    /// The rows `(e₀, e₁, …)` of second-order cone `c` (`e₀ ≥ ‖(e₁, …)‖`), `c < cone_count()`.
    pub fn cone_rows(&self, c: usize) -> &[Affine] {
        self.socs.cone(c)
    }

    /// Chooses the solver of [`ConicProgram::solve`].
    pub fn set_solver(&mut self, solver: ConicSolver) {
        self.solver = solver;
    }

    /// Whether the structured solver starts from the previous solution when this program has the
    /// structure of the last one it solved (default off; the MPC turns it on). See
    /// [`ipm::Ipm::solve`].
    pub fn set_warm_start(&mut self, on: bool) {
        self.warm_start = on;
    }

    /// Marks the next solve as the first of a new control step (see [`ipm::Ipm::begin_step`]).
    pub fn begin_step(&mut self) {
        self.ipm.solver.begin_step();
    }

    /// Whether the structured solver polishes its solutions on their active rows (default on). See
    /// [`ipm::Ipm::solve`].
    pub fn set_polish(&mut self, on: bool) {
        self.no_polish = !on;
    }

    /// The structured solver's polishes tried, those whose point it took, and the warm starts
    /// that the first polish (from the previous solution's active rows) solved.
    pub fn polish_counts(&self) -> (usize, usize, usize) {
        let ipm = &self.ipm.solver;
        (ipm.polishes, ipm.polished, ipm.hot_starts)
    }

    /// The structured solver's whole and partial factorizations of its reduced system.
    pub fn factor_counts(&self) -> (usize, usize) {
        let ipm = &self.ipm.solver;
        (ipm.factorizations, ipm.partial_factorizations)
    }

    /// The structured solver's active rows changed by the steps' predictions
    /// ([`ConicProgram::begin_step`]), and the predictions that missed.
    pub fn prediction_counts(&self) -> (usize, usize) {
        let ipm = &self.ipm.solver;
        (ipm.predicted, ipm.prediction_misses)
    }

    /// The structured solver's warm starts and, of those, the ones solved again from a cold start.
    pub fn warm_counts(&self) -> (usize, usize) {
        (self.ipm.solver.warm_starts, self.ipm.solver.warm_restarts)
    }

    /// The solver of [`ConicProgram::solve`].
    pub fn solver(&self) -> ConicSolver {
        self.solver
    }

    /// The structured solver's symbolic analyses, refinement corrections, and the size of its
    /// factor (envelope entries, unknowns of the reduced system).
    pub fn ipm_stats(&self) -> (usize, usize, usize, usize) {
        let (len, dim) = self.ipm.solver.factor_size();
        (
            self.ipm.solver.analyses,
            self.ipm.solver.refinements,
            len,
            dim,
        )
    }

    /// How many solves the structured solver finished and how many it handed to Clarabel.
    pub fn ipm_counts(&self) -> (usize, usize) {
        (self.ipm.finished, self.ipm.handed_over)
    }

    /// Solves with the chosen solver (the tolerances and iteration limit of `settings` apply to
    /// both). Never panics on infeasibility: the status says what happened.
    pub fn solve(&mut self, settings: DefaultSettings<f64>) -> ConicSolution {
        let mut z = Vec::new();
        let (status, iterations) = self.solve_into(&settings, &mut z);
        ConicSolution {
            status,
            z,
            iterations,
        }
    }

    /// [`ConicProgram::solve`] with the primal solution written to `z` (resized to the number of
    /// variables) and the status and iterations returned: with the structured solver and a
    /// program whose structure was solved before, this allocates nothing.
    pub fn solve_into(
        &mut self,
        settings: &DefaultSettings<f64>,
        z: &mut Vec<f64>,
    ) -> (SolverStatus, u32) {
        let tolerance = TOLERANCE.with(|t| t.get());
        RECORDING.with(|r| {
            if let Some(list) = r.borrow_mut().as_mut() {
                list.push(self.snapshot());
            }
        });
        let solver = FORCED.with(|f| f.get()).unwrap_or(self.solver);
        if solver == ConicSolver::Ipm {
            let tol = |v: f64| tolerance.unwrap_or(v);
            let ipm_settings = IpmSettings {
                max_iter: settings.max_iter,
                tol_feas: tol(settings.tol_feas),
                tol_gap_abs: tol(settings.tol_gap_abs),
                tol_gap_rel: tol(settings.tol_gap_rel),
                tol_infeas_abs: settings.tol_infeas_abs,
                warm_start: self.warm_start,
                polish: !self.no_polish,
            };
            if let Some(out) = self.solve_ipm_into(&ipm_settings, z) {
                self.ipm.finished += 1;
                return out;
            }
            self.ipm.handed_over += 1;
            HANDED_OVER.with(|c| c.set(c.get() + 1));
        }
        let mut settings = settings.clone();
        if let Some(tol) = tolerance {
            settings.tol_gap_abs = tol;
            settings.tol_gap_rel = tol;
            settings.tol_feas = tol;
        }
        let sol = self.solve_clarabel(settings);
        z.clear();
        z.extend_from_slice(&sol.z);
        (sol.status, sol.iterations)
    }

    /// Solves with the structured solver; `None` when it could not decide.
    pub fn solve_ipm(&mut self, settings: &DefaultSettings<f64>) -> Option<ConicSolution> {
        let ipm_settings = IpmSettings {
            max_iter: settings.max_iter,
            tol_feas: settings.tol_feas,
            tol_gap_abs: settings.tol_gap_abs,
            tol_gap_rel: settings.tol_gap_rel,
            tol_infeas_abs: settings.tol_infeas_abs,
            warm_start: self.warm_start,
            polish: !self.no_polish,
        };
        let mut z = Vec::new();
        let (status, iterations) = self.solve_ipm_into(&ipm_settings, &mut z)?;
        Some(ConicSolution {
            status,
            z,
            iterations,
        })
    }

    /// The structured solver's solve into `z`; `None` when it could not decide.
    fn solve_ipm_into(
        &mut self,
        settings: &IpmSettings,
        z: &mut Vec<f64>,
    ) -> Option<(SolverStatus, u32)> {
        let w = &mut self.ipm;
        let ends = &self.socs.ends;
        let socs = (0..ends.len()).map(|c| ends[c] - if c == 0 { 0 } else { ends[c - 1] });
        w.convert(
            [&self.eq, &self.ineq, &self.socs.rows],
            (self.eq.len(), self.ineq.len(), socs),
        );
        let result = w
            .solver
            .solve(&self.p_diag, &self.q, &w.rows, &w.cones, settings);
        let status = match result.status {
            IpmStatus::Solved => SolverStatus::Solved,
            IpmStatus::PrimalInfeasible => SolverStatus::PrimalInfeasible,
            IpmStatus::MaxIterations | IpmStatus::NumericalError => return None,
        };
        z.clear();
        z.extend_from_slice(w.solver.z());
        Some((status, result.iterations))
    }

    /// Solves with Clarabel, reusing the previous solve's solver when the structure is the same.
    pub fn solve_clarabel(&mut self, settings: DefaultSettings<f64>) -> ConicSolution {
        let m = self.rows();
        let (mut ii, mut jj, mut vv, mut b) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::with_capacity(m));
        let mut cones = Vec::new();
        let mut row = 0;
        let mut push_row = |e: &Affine, b: &mut Vec<f64>| {
            for &(j, v) in &e.terms {
                ii.push(row);
                jj.push(j);
                vv.push(-v); // s = b − A z = constant + terms · z
            }
            b.push(e.constant);
            row += 1;
        };
        self.eq.iter().for_each(|e| push_row(e, &mut b));
        if !self.eq.is_empty() {
            cones.push(SupportedConeT::ZeroConeT(self.eq.len()));
        }
        self.ineq.iter().for_each(|e| push_row(e, &mut b));
        if !self.ineq.is_empty() {
            cones.push(SupportedConeT::NonnegativeConeT(self.ineq.len()));
        }
        for cone in self.socs.iter() {
            cone.iter().for_each(|e| push_row(e, &mut b));
            cones.push(SupportedConeT::SecondOrderConeT(cone.len()));
        }
        let a = CscMatrix::new_from_triplets(m, self.n, ii, jj, vv);
        let diag: Vec<usize> = (0..self.n).collect();
        let p =
            CscMatrix::new_from_triplets(self.n, self.n, diag.clone(), diag, self.p_diag.clone());
        match self.cache.solver(&p, &self.q, &a, &b, &cones, settings) {
            Some(solver) => {
                solver.solve();
                let s = &solver.solution;
                ConicSolution {
                    status: s.status,
                    z: s.x.clone(),
                    iterations: s.iterations,
                }
            }
            None => ConicSolution {
                status: SolverStatus::NumericalError,
                z: vec![0.0; self.n],
                iterations: 0,
            },
        }
    }
}

thread_local! {
    static RECORDING: std::cell::RefCell<Option<Vec<ConicProgram>>> =
        const { std::cell::RefCell::new(None) };
    static FORCED: std::cell::Cell<Option<ConicSolver>> = const { std::cell::Cell::new(None) };
    static TOLERANCE: std::cell::Cell<Option<f64>> = const { std::cell::Cell::new(None) };
    static HANDED_OVER: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

/// How many solves the structured solver has handed to Clarabel on this thread so far, over every
/// program (for tests that tell the structured path from the Clarabel fallback).
pub fn handovers_on_this_thread() -> usize {
    HANDED_OVER.with(|c| c.get())
}

/// Runs `f` and returns, with its result, a [`ConicProgram::snapshot`] of every program solved on
/// this thread meanwhile (for tests and benchmarks that replay the convex subproblems of a run).
pub fn record_programs<R>(f: impl FnOnce() -> R) -> (R, Vec<ConicProgram>) {
    let previous = RECORDING.with(|r| r.borrow_mut().replace(Vec::new()));
    let out = f();
    let list = RECORDING.with(|r| std::mem::replace(&mut *r.borrow_mut(), previous));
    (out, list.unwrap_or_default())
}

/// Runs `f` with every [`ConicProgram::solve`] on this thread using `solver`, whatever the
/// program's own choice (for comparing whole runs under both solvers).
pub fn with_solver<R>(solver: ConicSolver, f: impl FnOnce() -> R) -> R {
    let previous = FORCED.with(|c| c.replace(Some(solver)));
    let out = f();
    FORCED.with(|c| c.set(previous));
    out
}

/// Runs `f` with every [`ConicProgram::solve`] on this thread stopping at feasibility and gap
/// tolerances `tol` instead of the caller's (for comparing solvers at matched tight tolerances).
pub fn with_tolerance<R>(tol: f64, f: impl FnOnce() -> R) -> R {
    let previous = TOLERANCE.with(|c| c.replace(Some(tol)));
    let out = f();
    TOLERANCE.with(|c| c.set(previous));
    out
}

/// The MPC's solver settings (both solvers read them): quiet, gap and feasibility tolerances 1e-9
/// (Clarabel's default 1e-8 left each solver ≈ 1e-6 from the converged closed loop; BENCHMARKS.md).
pub fn quiet_settings() -> DefaultSettings<f64> {
    DefaultSettings {
        verbose: false,
        max_iter: 100,
        tol_gap_abs: 1e-9,
        tol_gap_rel: 1e-9,
        tol_feas: 1e-9,
        ..DefaultSettings::default()
    }
}
