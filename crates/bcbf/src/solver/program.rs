//! A conic program in Clarabel's form `min ½zᵀPz + qᵀz  s.t.  Az + s = b, s ∈ K`, with `P`
//! diagonal, built row by row from affine expressions: equalities (the zero cone), inequalities
//! (the nonnegative orthant) and second-order cones. The program keeps its solvers — the
//! structured interior point ([`super::ipm`]) and Clarabel — from one solve to the next, so that
//! a program of the same structure (the MPC's, step after step and iteration after iteration)
//! reuses their set-up and starts from the previous solution.

use super::clarabel::SolverCache;
use super::ipm::FactorSize;
use super::ipm_adapter::IpmWork;
use super::observer::{Observer, SolveObserver};
use super::rows::{Affine, RowPool, SocRows};
use super::{ConicSolver, SolverCounters};
use crate::settings::SolverSettings;
use clarabel::solver::{DefaultSettings, SolverStatus};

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
    pub(super) n: usize,
    pub(super) eq: RowPool,
    pub(super) ineq: RowPool,
    pub(super) socs: SocRows,
    pub(super) q: Vec<f64>,
    pub(super) p_diag: Vec<f64>,
    pub(super) cache: SolverCache,
    pub(super) solver: ConicSolver,
    pub(super) warm_start: bool,
    /// Whether the structured solver's polish is off (it is on by default).
    pub(super) no_polish: bool,
    pub(super) ipm: IpmWork,
    /// Sees every program before it is solved (none by default).
    observer: Observer,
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

/// What [`ConicProgram::solve_into`] concluded (the solution itself is in its buffer).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SolveInfo {
    /// Clarabel's status.
    pub status: SolverStatus,
    /// Interior-point iterations.
    pub iterations: u32,
}

impl SolveInfo {
    /// Solved, or solved to reduced accuracy.
    pub fn is_solved(&self) -> bool {
        matches!(
            self.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        )
    }
}

impl ConicProgram {
    /// Clears the program for `n` variables, keeping allocations.
    pub fn reset(&mut self, n: usize) {
        self.n = n;
        self.eq.clear();
        self.ineq.clear();
        self.socs.clear();
        self.q.clear();
        self.q.resize(n, 0.0);
        self.p_diag.clear();
        self.p_diag.resize(n, 0.0);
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

    /// A second-order cone `(e₀, e₁, …) ∈ SOC`, `e₀ ≥ ‖(e₁, …)‖`.
    pub fn second_order_cone(&mut self, rows: Vec<Affine>) {
        for e in &rows {
            self.socs.push_row(e);
        }
        self.socs.close();
    }

    /// Appends a copy of `e` to the second-order cone being built (its first row is `e₀`),
    /// returned to be adjusted in place; [`ConicProgram::close_cone`] ends the cone.
    pub fn push_cone_row(&mut self, e: &Affine) -> &mut Affine {
        self.socs.push_row(e)
    }

    /// Appends an empty row to the second-order cone being built, to be filled in place.
    pub fn new_cone_row(&mut self) -> &mut Affine {
        self.socs.new_row()
    }

    /// Ends the second-order cone being built.
    pub fn close_cone(&mut self) {
        self.socs.close();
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

    /// Number of constraint rows.
    pub fn rows(&self) -> usize {
        self.eq.len() + self.ineq.len() + self.socs.rows.len()
    }

    /// Number of variables.
    pub fn variables(&self) -> usize {
        self.n
    }

    /// The equality rows (`e = 0`).
    pub fn equalities(&self) -> &[Affine] {
        &self.eq
    }

    /// The inequality rows (`e ≥ 0`).
    pub fn inequalities(&self) -> &[Affine] {
        &self.ineq
    }

    /// Number of second-order cones.
    pub fn cone_count(&self) -> usize {
        self.socs.len()
    }

    /// The rows `(e₀, e₁, …)` of second-order cone `c` (`e₀ ≥ ‖(e₁, …)‖`), `c < cone_count()`.
    pub fn cone_rows(&self, c: usize) -> &[Affine] {
        self.socs.cone(c)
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

    /// A copy of the program's data (rows, cones, objective), without solver state.
    pub fn snapshot(&self) -> ConicProgram {
        ConicProgram {
            n: self.n,
            eq: self.eq.clone(),
            ineq: self.ineq.clone(),
            socs: self.socs.clone(),
            q: self.q.clone(),
            p_diag: self.p_diag.clone(),
            solver: self.solver,
            ..ConicProgram::default()
        }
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

    /// Takes the solver, the warm start and the polish from `options` (its tolerances are the
    /// caller's, [`SolverSettings::conic_settings`]).
    pub fn configure(&mut self, options: &SolverSettings) {
        self.set_solver(options.conic);
        self.set_warm_start(options.warm_start);
        self.set_polish(options.polish);
    }

    /// Installs `observer`, which sees this program before each of its solves (or removes the
    /// observer with `None`).
    pub fn set_observer(&mut self, observer: Option<Box<dyn SolveObserver>>) {
        self.observer = Observer(observer);
    }

    /// Chooses the solver of [`ConicProgram::solve`].
    pub fn set_solver(&mut self, solver: ConicSolver) {
        self.solver = solver;
    }

    /// The solver of [`ConicProgram::solve`].
    pub fn solver(&self) -> ConicSolver {
        self.solver
    }

    /// Whether the structured solver starts from the previous solution when this program has the
    /// structure of the last one it solved (default off; the MPC turns it on). See
    /// [`super::ipm::Ipm::solve`].
    pub fn set_warm_start(&mut self, on: bool) {
        self.warm_start = on;
    }

    /// Whether the structured solver polishes its solutions on their active rows (default on). See
    /// [`super::ipm::Ipm::solve`].
    pub fn set_polish(&mut self, on: bool) {
        self.no_polish = !on;
    }

    /// Marks the next solve as the first of a new control step (see
    /// [`super::ipm::Ipm::begin_step`]).
    pub fn begin_step(&mut self) {
        self.ipm.solver.begin_step();
    }

    /// What this program's solvers have done over all its solves.
    pub fn counters(&self) -> SolverCounters {
        SolverCounters {
            ipm_solves: self.ipm.finished,
            handed_over: self.ipm.handed_over,
            clarabel_setups: self.cache.built,
            clarabel_reuses: self.cache.reused,
            ipm: self.ipm.solver.counters(),
        }
    }

    /// The size of the structured solver's factor of its reduced system.
    pub fn factor_size(&self) -> FactorSize {
        self.ipm.solver.factor_size()
    }

    /// Solves with the chosen solver (the tolerances and iteration limit of `settings` apply to
    /// both). Never panics on infeasibility: the status says what happened.
    pub fn solve(&mut self, settings: DefaultSettings<f64>) -> ConicSolution {
        let mut z = Vec::new();
        let info = self.solve_into(&settings, &mut z);
        ConicSolution {
            status: info.status,
            z,
            iterations: info.iterations,
        }
    }

    /// [`ConicProgram::solve`] with the primal solution written to `z` (resized to the number of
    /// variables): with the structured solver and a program whose structure was solved before,
    /// this allocates nothing. A solve the structured solver cannot decide (iteration limit,
    /// numerical failure) is handed to Clarabel.
    pub fn solve_into(&mut self, settings: &DefaultSettings<f64>, z: &mut Vec<f64>) -> SolveInfo {
        if let Some(mut observer) = self.observer.0.take() {
            observer.solving(self);
            self.observer.0 = Some(observer);
        }
        if self.solver == ConicSolver::Ipm {
            let ipm_settings = self.ipm_settings(settings);
            if let Some((status, iterations)) = self.solve_ipm_into(&ipm_settings, z) {
                self.ipm.finished += 1;
                return SolveInfo { status, iterations };
            }
            self.ipm.handed_over += 1;
        }
        let sol = self.solve_clarabel(settings.clone());
        z.clear();
        z.extend_from_slice(&sol.z);
        SolveInfo {
            status: sol.status,
            iterations: sol.iterations,
        }
    }
}
