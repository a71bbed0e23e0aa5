//! A primal-dual interior-point solver for exactly the programs [`ConicProgram`](super::ConicProgram)
//! builds: `min ½zᵀPz + qᵀz  s.t.  Az + s = b, s ∈ K` with `P` diagonal and positive semidefinite
//! and `K` a zero cone (the first rows), a nonnegative orthant (the next rows) and second-order cones.
//!
//! The method is Mehrotra's predictor–corrector from an infeasible start, with Nesterov–Todd
//! scaling `W` of every cone (`cones.rs`), on the reduced KKT system (`kkt.rs`), whose pattern is that
//! of the program's stages: the dynamics rows couple neighbouring stages only, and so do the cone
//! rows. The unknowns are ordered once per structure by reverse Cuthill–McKee (`ordering.rs`), and
//! the system is factored as `LDLᵀ` in envelope storage (`envelope.rs`), where the fill stays inside
//! the band. After the first solve of a given structure nothing is allocated.
//!
//! Solutions are polished (`polish.rs`): once the iterate meets the tolerances 1000 times looser (and
//! again at the tolerances themselves if that failed), the program is solved with the rows and
//! cones the iterate holds active, and the polished point is taken only if it passes the same
//! stopping test as an iterate, so it never loosens what "solved" means. This matters for the
//! MPC's programs, whose input bounds are active with multipliers near zero: an interior point
//! reaches such a bound only as its complementarity vanishes, and at the MPC's tolerance single
//! inputs sat far from the optimum (BENCHMARKS.md).
//!
//! A warm-started solve first tries the polish from the previous solution's active rows, before
//! any iteration (a hot start): the MPC's successive programs mostly keep their active set, so
//! that one polish (one or two factorizations) solves them, and the interior point runs only when
//! it fails. The first solve of a control step starts it from a prediction of the active rows
//! (`predict.rs`). When the hot start fails, the previous solution's slacks and multipliers, moved
//! into the interior, start the iterations.
//!
//! Termination follows Clarabel's criteria (feasibility residuals relative to the data and iterate
//! sizes, absolute or relative duality gap). Primal infeasibility is reported on a scale-free Farkas
//! certificate: `bᵀy < −ε_abs` and `‖Aᵀy‖₂ ≤ 1e-6 · (−bᵀy)` with `y` in the dual cone, so that no
//! point with `‖z‖₂ < 1e6` is feasible (`iterate.rs`). Anything else (dual infeasibility, stalls,
//! the iteration limit) is reported as not solved, and the caller decides (`ConicProgram::solve`
//! hands such a program to Clarabel).

// The kernels index several arrays of one length in lock-step; iterator chains would hide that.
#![allow(clippy::needless_range_loop)]

mod cones;
mod envelope;
mod held_cones;
mod iterate;
mod kkt;
mod ordering;
mod polish;
mod predict;
mod row_form;

pub use row_form::{Cones, Rows};

use cones::SocScale;
use envelope::Envelope;
use iterate::Program;
use predict::Prediction;
use row_form::Columns;

/// What the solver concluded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IpmStatus {
    /// Optimal to the tolerances.
    Solved,
    /// A Farkas certificate of primal infeasibility was found.
    PrimalInfeasible,
    /// The iteration limit was reached.
    MaxIterations,
    /// The Newton system or the step failed.
    NumericalError,
}

/// Tolerances and limits.
#[derive(Debug, Clone, Copy)]
pub struct IpmSettings {
    /// Iteration limit.
    pub max_iter: u32,
    /// Feasibility tolerance (relative to the data and iterate sizes).
    pub tol_feas: f64,
    /// Absolute duality-gap tolerance.
    pub tol_gap_abs: f64,
    /// Relative duality-gap tolerance.
    pub tol_gap_rel: f64,
    /// Absolute tolerance of the infeasibility certificate (`bᵀy < −tol_infeas_abs`).
    pub tol_infeas_abs: f64,
    /// Start from the previous solution when the previous solve was of the same structure and
    /// solved it (see [`Ipm::solve`]).
    pub warm_start: bool,
    /// Polish the solution on its active rows (see [`Ipm::solve`]).
    pub polish: bool,
}

impl Default for IpmSettings {
    fn default() -> Self {
        IpmSettings {
            max_iter: 100,
            tol_feas: 1e-8,
            tol_gap_abs: 1e-8,
            tol_gap_rel: 1e-8,
            tol_infeas_abs: 1e-8,
            warm_start: false,
            polish: true,
        }
    }
}

/// The result of a solve.
#[derive(Debug, Clone, Copy)]
pub struct IpmResult {
    /// The status.
    pub status: IpmStatus,
    /// Iterations.
    pub iterations: u32,
}

/// What the solver has done over all its solves.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct IpmCounters {
    /// Solves started from the previous solution.
    pub warm_starts: usize,
    /// Warm starts that did not finish within 25 iterations and were solved again cold.
    pub warm_restarts: usize,
    /// Warm starts solved by the polish from the previous solution's active rows.
    pub hot_starts: usize,
    /// Polishes tried.
    pub polishes: usize,
    /// Polished points taken.
    pub polished: usize,
    /// Whole factorizations of the reduced system.
    pub factorizations: usize,
    /// Partial refactorizations (a polish round's changed rows on).
    pub partial_factorizations: usize,
    /// Active rows changed by the steps' predictions ([`Ipm::begin_step`]).
    pub predicted: usize,
    /// Predictions that missed: their polish failed, and the previous solution's rows were tried.
    pub prediction_misses: usize,
    /// Symbolic analyses made.
    pub analyses: usize,
    /// Refinement corrections made.
    pub refinements: usize,
}

/// The size of the factor of the reduced system.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FactorSize {
    /// Entries of the factor's envelope.
    pub entries: usize,
    /// Unknowns of the reduced system (variables and equality multipliers).
    pub unknowns: usize,
}

/// How far a warm start first moves the previous slacks and multipliers into the interior: every
/// nonnegative entry is raised to at least this, every cone's first entry to at least this above the
/// norm of the rest. The shift adapts per solver: halved after each warm start that finishes (down
/// to [`WARM_SHIFT_MIN`]), ten times larger after one that has to start again cold (up to
/// [`WARM_SHIFT_MAX`]): a fixed shift either costs iterations or, small, restarts (BENCHMARKS.md).
const WARM_SHIFT: f64 = 0.01;
/// The smallest warm-start shift.
const WARM_SHIFT_MIN: f64 = 1e-6;
/// The largest warm-start shift.
const WARM_SHIFT_MAX: f64 = 0.1;
/// Iterations a warm start may take before the solve starts again from the cold initial point.
const WARM_ITERATIONS: u32 = 25;

/// The structure a symbolic analysis was made for.
#[derive(Debug, Default, PartialEq, Eq)]
struct Structure {
    n: usize,
    cones: Cones,
    ptr: Vec<usize>,
    cols: Vec<usize>,
}

/// The interior-point solver and its workspace.
#[derive(Debug, Default)]
pub struct Ipm {
    structure: Structure,
    env: Envelope,
    /// Per cone row, the envelope offsets of its pairs `(a, b)`, `a ≥ b` in the row's order, for
    /// nonnegative rows; per SOC, those of its clique.
    pair_ptr: Vec<usize>,
    pairs: Vec<usize>,
    /// The largest of each cone row's (each SOC's) offsets.
    pair_last: Vec<usize>,
    /// Union of the columns of each SOC's rows.
    clique_ptr: Vec<usize>,
    clique: Vec<usize>,
    /// Position of each SOC row entry in its clique.
    clique_pos: Vec<usize>,
    /// Envelope offsets of `P`'s diagonal and of `Aₑ`'s entries, and of the multipliers' diagonal.
    diag_pos: Vec<usize>,
    eq_pos: Vec<usize>,
    template: Vec<f64>,
    /// Column-major copies of all rows `A` and of the cone rows `G`.
    all_cols: Columns,
    cone_cols: Columns,
    /// A multiplier for all rows, `(yₑ, y)` stacked, for products with `Aᵀ`.
    stacked: Vec<f64>,
    // Iterates and work vectors.
    z: Vec<f64>,
    ye: Vec<f64>,
    s: Vec<f64>,
    y: Vec<f64>,
    dz: Vec<f64>,
    dye: Vec<f64>,
    ds: Vec<f64>,
    dy: Vec<f64>,
    rd: Vec<f64>,
    re: Vec<f64>,
    rp: Vec<f64>,
    lam: Vec<f64>,
    w: Vec<f64>,
    soc: Vec<SocScale>,
    v: Vec<f64>,
    t1: Vec<f64>,
    t2: Vec<f64>,
    rhs: Vec<f64>,
    sol: Vec<f64>,
    work: Vec<f64>,
    dense: Vec<f64>,
    u: Vec<f64>,
    u2: Vec<f64>,
    p: Vec<f64>,
    b3: Vec<f64>,
    b30: Vec<f64>,
    rhs0: Vec<f64>,
    ysol: Vec<f64>,
    /// `G x` of the last solve's `x` (`sol`), and `G dz` of the direction.
    gsol: Vec<f64>,
    gdz: Vec<f64>,
    /// Whether the iterates hold the solution of the last solve, of the current structure.
    warm: bool,
    /// The warm start's current shift into the interior (adapted, see [`WARM_SHIFT`]).
    shift: f64,
    /// Residual of the Newton system below which refinement stops (besides the absolute rule).
    refine_floor: f64,
    /// The active rows of the last polished solution (`active_known`), the first guess of the
    /// next warm-started solve.
    active: Vec<bool>,
    active_known: bool,
    /// The last polished solution's slacks and multipliers of the nonnegative rows.
    pol_s: Vec<f64>,
    pol_y: Vec<f64>,
    /// The step's prediction of the active rows ([`Ipm::begin_step`]).
    prediction: Prediction,
    /// The nonnegative rows a polish round moves into or out of the active set.
    changed: Vec<usize>,
    /// The cones a polish round holds, frees or linearizes anew.
    cones_changed: Vec<usize>,
    /// Per cone in a polish: whether it is held active, and its multiplier `ν` along the unit
    /// normal of its linearization; per cone row, the boundary point `s̃` it is linearized at, and
    /// `ν n̂` (zero elsewhere), the multiplier the last linearization carries over.
    cone_on: Vec<bool>,
    cone_nu: Vec<f64>,
    cone_s: Vec<f64>,
    cone_shift: Vec<f64>,
    counters: IpmCounters,
}

impl Ipm {
    /// The primal solution of the last solve.
    pub fn z(&self) -> &[f64] {
        &self.z
    }

    /// The dual solution of the last solve (equality rows first, then the cone rows). After a
    /// polish that ended interior-point iterations the equality multipliers are the polished
    /// point's and the cone multipliers stay the interior point's (for the next warm start), as do
    /// the slacks; after a hot start (no iteration) all are the polished point's.
    pub fn dual(&self) -> (&[f64], &[f64]) {
        (&self.ye, &self.y)
    }

    /// The slacks of the cone rows of the last solve.
    pub fn slacks(&self) -> &[f64] {
        &self.s
    }

    /// What the solver has done over all its solves.
    pub fn counters(&self) -> IpmCounters {
        self.counters
    }

    /// The size of the factor of the reduced system of the last structure solved.
    pub fn factor_size(&self) -> FactorSize {
        FactorSize {
            entries: self.env.val.len(),
            unknowns: self.env.first.len(),
        }
    }

    /// Solves the program; the solution is then in [`Ipm::z`].
    ///
    /// With `settings.warm_start`, a program of the same structure as the last one solved starts
    /// from that solution, its slacks and multipliers moved into the interior by a shift that
    /// adapts (0.01 at first; the MPC's successive programs differ only by the measured state and
    /// the linearization point). If that start does not finish within 25 iterations, or fails, the
    /// solve starts again from the cold initial point, so a warm start can cost time but never
    /// changes what the solver can decide. With `settings.polish` the solution is polished on its
    /// active rows, and a warm start first tries the previous solution's active rows (see the
    /// module documentation).
    pub fn solve(
        &mut self,
        p_diag: &[f64],
        q: &[f64],
        rows: &Rows,
        cones: &Cones,
        settings: &IpmSettings,
    ) -> IpmResult {
        let n = q.len();
        if !self.matches(n, rows, cones) {
            self.analyse(n, rows, cones);
            self.warm = false;
        }
        self.load(p_diag, rows, cones);
        let inf = |v: &[f64]| v.iter().fold(0.0_f64, |a, x| a.max(x.abs()));
        let prog = Program {
            p_diag,
            q,
            rows,
            cones,
            settings,
            norm_b: inf(&rows.b),
            norm_q: inf(q),
        };
        let warm = settings.warm_start && std::mem::replace(&mut self.warm, false);
        let mut spent = 0;
        if warm {
            match self.solve_warm(&prog) {
                Ok(result) => return result,
                Err(iterations) => spent = iterations,
            }
        }
        let mut result = self.solve_from(&prog, false);
        self.warm = result.status == IpmStatus::Solved;
        result.iterations += spent;
        result
    }

    /// A warm-started solve of at most [`WARM_ITERATIONS`] iterations, adapting the shift: its
    /// result when it decides, else the iterations it spent.
    fn solve_warm(&mut self, prog: &Program<'_>) -> Result<IpmResult, u32> {
        self.counters.warm_starts += 1;
        let limited = IpmSettings {
            max_iter: prog.settings.max_iter.min(WARM_ITERATIONS),
            ..*prog.settings
        };
        if self.shift <= 0.0 {
            self.shift = WARM_SHIFT;
        }
        let result = self.solve_from(
            &Program {
                settings: &limited,
                ..*prog
            },
            true,
        );
        if matches!(
            result.status,
            IpmStatus::Solved | IpmStatus::PrimalInfeasible
        ) {
            self.warm = result.status == IpmStatus::Solved;
            self.shift = (self.shift * 0.5).max(WARM_SHIFT_MIN);
            return Ok(result);
        }
        self.shift = (self.shift * 10.0).min(WARM_SHIFT_MAX);
        self.counters.warm_restarts += 1;
        Err(result.iterations)
    }

    /// Orders the reduced system and lays out its envelope for this structure.
    fn analyse(&mut self, n: usize, rows: &Rows, cones: &Cones) {
        self.counters.analyses += 1;
        self.prediction.forget();
        let adj = self.adjacency(n, rows, cones);
        let order = ordering::reverse_cuthill_mckee(&adj);
        self.env.lay_out(&order, &adj, n);
        self.locate_contributions(n, rows, cones);
        self.all_cols.build(n, rows, 0, rows.len());
        self.cone_cols.build(n, rows, cones.eq, rows.len());
        self.structure = Structure {
            n,
            cones: cones.clone(),
            ptr: rows.ptr.clone(),
            cols: rows.cols.clone(),
        };
    }

    /// Whether the last analysis was made for this structure.
    fn matches(&self, n: usize, rows: &Rows, cones: &Cones) -> bool {
        self.structure.n == n
            && self.structure.cones == *cones
            && self.structure.ptr == rows.ptr
            && self.structure.cols == rows.cols
    }

    /// Sizes the iterates and work vectors for `n` variables, `me` equality rows, `mc` cone rows
    /// and `nsoc` second-order cones.
    fn resize(&mut self, n: usize, me: usize, mc: usize, nsoc: usize) {
        for v in [&mut self.z, &mut self.dz, &mut self.rd] {
            v.resize(n, 0.0);
        }
        for v in [&mut self.ye, &mut self.dye, &mut self.re] {
            v.resize(me, 0.0);
        }
        for v in [
            &mut self.s,
            &mut self.y,
            &mut self.ds,
            &mut self.dy,
            &mut self.rp,
            &mut self.lam,
            &mut self.w,
            &mut self.v,
            &mut self.t1,
            &mut self.t2,
            &mut self.b3,
            &mut self.b30,
            &mut self.ysol,
            &mut self.gsol,
            &mut self.gdz,
            &mut self.cone_s,
            &mut self.cone_shift,
        ] {
            v.resize(mc, 0.0);
        }
        for v in [&mut self.rhs, &mut self.rhs0, &mut self.sol, &mut self.work] {
            v.resize(n + me, 0.0);
        }
        self.active.resize(mc, false);
        for v in [&mut self.pol_s, &mut self.pol_y] {
            v.resize(mc, 0.0);
        }
        self.prediction.resize(mc);
        // Zero outside the cones' rows, which only the polish writes.
        self.cone_shift.iter_mut().for_each(|v| *v = 0.0);
        self.changed.reserve(mc);
        self.cones_changed.reserve(nsoc);
        self.cone_on.clear();
        self.cone_on.resize(nsoc, false);
        self.cone_nu.resize(nsoc, 0.0);
        self.soc.resize(nsoc, SocScale::default());
        let maxc = (0..nsoc)
            .map(|c| self.clique_ptr[c + 1] - self.clique_ptr[c])
            .max()
            .unwrap_or(0);
        let maxd = self.structure.cones.socs.iter().copied().max().unwrap_or(0);
        self.dense.resize(maxc * maxc, 0.0);
        self.u.resize(maxc.max(maxd), 0.0);
        self.u2.resize(maxc, 0.0);
    }
}
