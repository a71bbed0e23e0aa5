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
//! Which solvers a filter uses, and their tolerances, are its [`SolverSettings`]
//! (`[controller.solver]` in a scenario file). Neither solver panics or errors on an infeasible
//! problem: the status says what happened, and the caller applies its fallback. A
//! [`SolveObserver`] installed on a filter sees every conic program before it is solved (tests and
//! benchmarks record the MPC's subproblems with a [`ProgramRecorder`]).

pub mod active_set;
mod clarabel;
pub mod ipm;
mod ipm_adapter;
mod observer;
mod program;
mod rows;

pub use active_set::{ActiveSetQp, DenseQpStatus};
pub use ipm::{FactorSize, IpmCounters};
pub use observer::{ProgramRecorder, SolveObserver};
pub use program::{ConeMark, ConicProgram, ConicSolution, SolveInfo};
pub use rows::{Affine, Terms};

use crate::settings::SolverSettings;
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

impl ConicSolver {
    /// A short name for files (`ipm`, `clarabel`).
    pub fn name(&self) -> &'static str {
        match self {
            ConicSolver::Ipm => "ipm",
            ConicSolver::Clarabel => "clarabel",
        }
    }
}

/// Which solver the filter QP uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum QpSolver {
    /// The dense dual active-set solver [`ActiveSetQp`] (the default): exact to rounding,
    /// allocation-free after the first solves.
    #[default]
    ActiveSet,
    /// Clarabel's interior point, built per solve (the reference the active-set solver is
    /// validated against).
    Clarabel,
}

impl QpSolver {
    /// A short name for files and benchmarks (`active_set`, `clarabel`).
    pub fn name(&self) -> &'static str {
        match self {
            QpSolver::ActiveSet => "active_set",
            QpSolver::Clarabel => "clarabel",
        }
    }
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

/// The MPC's conic solver settings by default (both solvers read them): quiet, gap and
/// feasibility tolerances 1e-9, at most 100 iterations ([`SolverSettings::conic_settings`] of the
/// defaults).
pub fn quiet_settings() -> DefaultSettings<f64> {
    SolverSettings::default().conic_settings()
}
