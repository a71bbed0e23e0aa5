//! The solvers of the control step, and the programs they solve.
//!
//! - The filter QP (21), a handful of inputs and up to a few hundred rows, is solved by a dense
//!   dual active-set method ([`active_set`]), exact to rounding and allocation-free after its
//!   first solves.
//! - The MPC backup's convex subproblems are [`ConicProgram`]s: `min ½zᵀPz + qᵀz  s.t.
//!   Az + s = b, s ∈ K` with `P` diagonal and `K` a product of a zero cone, a nonnegative orthant
//!   and second-order cones, built row by row from [`Affine`] expressions. They are solved by a
//!   structured primal-dual interior-point method ([`ipm`]) that exploits their stage band, starts
//!   from the previous solution and polishes its solutions on their active rows and cones; a
//!   solve it cannot decide goes to Clarabel, which can also be chosen for every solve
//!   ([`ConicSolver`]). Each program keeps its solvers' set-up from one solve to the next.
//!
//! Neither solver panics or errors on an infeasible problem: the status says what happened, and
//! the caller applies its fallback.

pub mod active_set;
mod clarabel;
pub mod ipm;
mod ipm_adapter;
mod program;
mod rows;

pub use active_set::{ActiveSetQp, DenseQpStatus};
pub use ipm::{FactorSize, IpmCounters};
pub use program::{ConeMark, ConicProgram, ConicSolution, SolveInfo};
pub use rows::{Affine, Terms};

use ::clarabel::solver::DefaultSettings;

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

/// What a [`ConicProgram`]'s solvers have done over all its solves
/// ([`ConicProgram::counters`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SolverCounters {
    /// Solves the structured solver finished.
    pub ipm_solves: usize,
    /// Solves the structured solver could not decide and handed to Clarabel.
    pub handed_over: usize,
    /// Solves that set Clarabel up anew.
    pub clarabel_setups: usize,
    /// Solves that updated the data of the previous Clarabel solver instead.
    pub clarabel_reuses: usize,
    /// The structured solver's own counters.
    pub ipm: IpmCounters,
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
