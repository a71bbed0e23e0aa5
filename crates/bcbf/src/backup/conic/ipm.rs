//! A primal-dual interior-point solver for exactly the programs [`ConicProgram`](super::ConicProgram)
//! builds: `min ½zᵀPz + qᵀz  s.t.  Az + s = b, s ∈ K` with `P` diagonal and positive semidefinite
//! and `K` a zero cone (the first rows), a nonnegative orthant (the next rows) and second-order cones.
//!
//! The method is Mehrotra's predictor–corrector from an infeasible start, with Nesterov–Todd
//! scaling `W` of every cone (`W s = W⁻¹ y = λ`). Each Newton system eliminates the cone rows,
//!
//! ```text
//! [ P + GᵀW²G   Aₑᵀ ] [dz ]   [ −r_d − Gᵀ(W² r_p + W v) ]
//! [ Aₑ          0   ] [dyₑ] = [ −r_e                    ]
//! ```
//!
//! (`Aₑ` the equality rows, `G` the cone rows), a quasi-definite system of `n + mₑ` unknowns whose
//! pattern is that of the program's stages: the dynamics rows couple neighbouring stages only, and so
//! do the cone rows. The unknowns are ordered once per structure by reverse Cuthill–McKee, which
//! recovers the stage band whatever the variables' numbering, and the system is factored as `LDLᵀ` in
//! envelope (profile) storage, where the fill stays inside the band. A small static regularization
//! is removed by iterative refinement on the *full* system `[P Aₑᵀ Gᵀ; Aₑ 0 0; G 0 −W⁻²]`, with
//! the reduced factor as its solver: refining the reduced system alone leaves the error of `dz` to
//! be multiplied by `W²` (up to 1e12 near the solution) in `dy`. After the first solve of a given
//! structure nothing is allocated.
//!
//! Solutions are polished: once the iterate meets the tolerances 1000 times looser (and again at
//! the tolerances themselves if that failed), the program is solved with the nonnegative rows the
//! iterate holds active (`y > s`) as equalities and the rest left out, on the same envelope with
//! the active rows weighted `1/δ` and refinement on the exact system; every row the point violates
//! joins the active set and the row with the most negative multiplier leaves it (at most 10
//! rounds, each refactoring only from the first row its changes touch). The polished point
//! is taken only if it passes the same stopping test as an iterate, so it never loosens what
//! "solved" means; it then holds complementarity exactly. This matters for the MPC's programs,
//! whose input bounds are active with multipliers near zero: an interior point reaches such a bound
//! only as its complementarity vanishes, so at the MPC's tolerance of 1e-9 single inputs sat up to
//! 2e-2 (relative to scale) from the optimum, where polished solutions are within 4e-8 of it on
//! all of the paper run's 599 programs (BENCHMARKS.md).
//!
//! A second-order cone the iterate holds active (`s₀ − ‖s₁‖ < y₀`) is held on its boundary in the
//! polish: linearized at the projection `s̃` of its slack on the boundary, whose tangent plane
//! `n̂ᵀs = 0` passes through the apex, as one more row weighted `1/δ`, with the boundary's curvature
//! `ν/‖s̃‖ · Π(−J)Π` (`ν` its multiplier along the unit normal `n̂`, `Π` the projection on the
//! tangent plane) in the cone's block of the reduced matrix, and the multiplier of the last
//! linearization carried over (so the penalty's error `δ(ν − ν₀)` vanishes as the steps
//! converge). A held cone whose `ν` is the most negative multiplier leaves instead of a row; once
//! no row or cone changes on the refined point, a violated cone joins, and otherwise each held
//! cone whose slack is off the boundary or whose linearization point moved is linearized anew at
//! the slack: Newton's method on the boundary, at most 12 steps, each refactoring from the cone's
//! first row. A hot start that holds a cone gives up after 4 rounds (an SCP's next iteration,
//! whose active set moves with the linearization). Without this, every program with an active
//! cone (the MPC's terminal and per-stage balls, 54 % of double_integrator_3d's subproblems) kept
//! the interior point's solution, up to 2e-2 from Clarabel's; held, 796 of its 800 are polished,
//! all within 1e-6 of the exact optimum where one is found, and the run's filter steps take a
//! third fewer instructions (the hot starts hold too).
//!
//! A warm-started solve first tries the polish from the previous solution's active rows, before
//! any iteration: the MPC's successive programs mostly keep their active set, so that one polish
//! (one or two factorizations) solves them, and the interior point runs only when it fails
//! (paper run: all 595 warm starts end there; whole-run instructions 1.41 → 0.79 G, and 0.56 G
//! with the later savings).
//!
//! One leaving row per round, not all of them: the MPC's programs are nearly linear in the inputs
//! (their quadratic weight is 1e-4), so freeing several bounds at once — typically one input over
//! consecutive stages, whose effects on the plan are nearly the same — lets the free inputs swing by
//! 1e1–1e2 and the next rounds cascade; the true change is mostly one to three rows. Measured on the
//! paper run at `K = 80`: 475 of 595 warm starts solved by the first polish when every such row
//! left at once, 590 with one per round (BENCHMARKS.md).
//!
//! A hot start's rounds read the rows to change off the round's first solve, which is accurate to
//! the weighting `δ`, and refine only a point that changes no row (then read it again): a round
//! that changes rows needs nothing more accurate, and the point that is tested is always the
//! refined one. A polish after the interior point reads them off the refined point only: its first
//! guess holds many more rows, dependent ones among them, and deciding on the first solve there
//! led 5 of the 1,425 three_obstacles programs to accepted points up to 1e-2 from the optimum.
//!
//! The first solve of a control step ([`Ipm::begin_step`], called by the MPC) starts from a
//! prediction instead: each nonnegative row's trend over the solutions that ended the last two
//! steps is extrapolated (a free row joins when `2s_t − s_{t−1} < 0`, an active one leaves when
//! `y_t + 0.75 (y_t − y_{t−1}) < 0`: freeing a bound wrongly costs more than keeping it). A plan's
//! switching times cross about `dt · K / H` stage boundaries per step, so the changes grow with
//! `K`, and the trend of the rows next to a switching time foresees many of them: paper run at
//! `K = 80`, the partial refactorizations went 732 → 464. If the polish from the predicted rows
//! fails, the previous solution's rows are tried before the interior point. Only step
//! to step: between an SCP's iterations of one step the rows move with the linearization, not with
//! time, and extrapolating them there cost the other scenarios more rounds than it saved.
//!
//! Termination follows Clarabel's criteria (feasibility residuals relative to the data and iterate
//! sizes, absolute or relative duality gap). Primal infeasibility is reported on a scale-free Farkas
//! certificate: `bᵀy < −ε_abs` and `‖Aᵀy‖₂ ≤ 1e-6 · (−bᵀy)` with `y` in the dual cone, so that no
//! point with `‖z‖₂ < 1e6` is feasible. Anything else (dual infeasibility, stalls, the iteration
//! limit) is reported as not solved, and the caller decides (`ConicProgram::solve` hands such a
//! program to Clarabel).

// The kernels index several arrays of one length in lock-step; iterator chains would hide that.
#![allow(clippy::needless_range_loop)]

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

/// A program in row form: row `r` is `a_r · z + s_r = b_r`.
#[derive(Debug, Default, Clone)]
pub struct Rows {
    /// Start of each row in `cols`/`vals` (`rows + 1` entries).
    pub ptr: Vec<usize>,
    /// Column of each entry, strictly increasing within a row.
    pub cols: Vec<usize>,
    /// Value of each entry.
    pub vals: Vec<f64>,
    /// Right-hand side.
    pub b: Vec<f64>,
}

impl Rows {
    /// Clears, keeping allocations.
    pub fn clear(&mut self) {
        self.ptr.clear();
        self.ptr.push(0);
        self.cols.clear();
        self.vals.clear();
        self.b.clear();
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.b.len()
    }

    /// Whether there are no rows.
    pub fn is_empty(&self) -> bool {
        self.b.is_empty()
    }

    /// Appends a row from `(column, value)` pairs (repeated columns add up; the pairs are sorted in
    /// place) and its right-hand side.
    pub fn push(&mut self, terms: &mut [(usize, f64)], b: f64) {
        terms.sort_unstable_by_key(|t| t.0);
        let start = self.cols.len();
        for &(j, v) in terms.iter() {
            if self.cols.len() > start && *self.cols.last().expect("non-empty") == j {
                *self.vals.last_mut().expect("non-empty") += v;
            } else {
                self.cols.push(j);
                self.vals.push(v);
            }
        }
        self.ptr.push(self.cols.len());
        self.b.push(b);
    }

    fn row(&self, r: usize) -> (&[usize], &[f64]) {
        let (a, e) = (self.ptr[r], self.ptr[r + 1]);
        (&self.cols[a..e], &self.vals[a..e])
    }
}

/// The cones: `eq` zero-cone rows, then `nonneg` nonnegative rows, then second-order cones of the
/// given dimensions (`(t, x)` with `t ≥ ‖x‖`).
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Cones {
    /// Zero-cone rows.
    pub eq: usize,
    /// Nonnegative rows.
    pub nonneg: usize,
    /// Second-order cone dimensions.
    pub socs: Vec<usize>,
}

/// A column-major copy of a block of consecutive rows, so that products `Mᵀx` are gathers (one
/// sum per column) rather than scatters over the rows.
#[derive(Debug, Default)]
struct Columns {
    /// Start of each column in `row`/`val` (`n + 1` entries).
    ptr: Vec<usize>,
    /// Row of each entry, relative to the block's first row.
    row: Vec<usize>,
    /// Value of each entry.
    val: Vec<f64>,
    /// Position in `val` of each entry of the block, in row order.
    pos: Vec<usize>,
}

impl Columns {
    /// Lays out the columns of rows `r0..r1` of a program with `n` variables.
    fn build(&mut self, n: usize, rows: &Rows, r0: usize, r1: usize) {
        let (e0, e1) = (rows.ptr[r0], rows.ptr[r1]);
        self.ptr.clear();
        self.ptr.resize(n + 1, 0);
        for &j in &rows.cols[e0..e1] {
            self.ptr[j + 1] += 1;
        }
        for j in 0..n {
            self.ptr[j + 1] += self.ptr[j];
        }
        let mut next = self.ptr[..n].to_vec();
        self.row.clear();
        self.row.resize(e1 - e0, 0);
        self.pos.clear();
        for r in r0..r1 {
            for &j in rows.row(r).0 {
                self.row[next[j]] = r - r0;
                self.pos.push(next[j]);
                next[j] += 1;
            }
        }
        self.val.resize(e1 - e0, 0.0);
    }

    /// Copies the values of rows `r0..` (the block it was built for).
    fn load(&mut self, rows: &Rows, r0: usize) {
        let vals = &rows.vals[rows.ptr[r0]..];
        for (&p, &v) in self.pos.iter().zip(vals) {
            self.val[p] = v;
        }
    }

    /// `out += sign · Mᵀx` (`sign` ±1).
    fn add_t(&self, x: &[f64], sign: f64, out: &mut [f64]) {
        for (o, w) in out.iter_mut().zip(self.ptr.windows(2)) {
            let (rows, vals) = (&self.row[w[0]..w[1]], &self.val[w[0]..w[1]]);
            let sum: f64 = rows.iter().zip(vals).map(|(&r, &v)| v * x[r]).sum();
            *o += sign * sum;
        }
    }
}

/// `out[k] = a_{r0 + k} · x` for the rows `r0..r0 + out.len()`.
fn rows_times(rows: &Rows, r0: usize, x: &[f64], out: &mut [f64]) {
    let ptr = &rows.ptr[r0..r0 + out.len() + 1];
    for (o, w) in out.iter_mut().zip(ptr.windows(2)) {
        let (cols, vals) = (&rows.cols[w[0]..w[1]], &rows.vals[w[0]..w[1]]);
        *o = cols.iter().zip(vals).map(|(&j, &v)| v * x[j]).sum();
    }
}

/// The structure a symbolic analysis was made for.
#[derive(Debug, Default, PartialEq, Eq)]
struct Structure {
    n: usize,
    cones: Cones,
    ptr: Vec<usize>,
    cols: Vec<usize>,
}

/// An `LDLᵀ` factorization in envelope storage of a symmetric matrix with a fixed ordering.
#[derive(Debug, Default)]
struct Envelope {
    /// `perm[new] = old`.
    perm: Vec<usize>,
    /// `iperm[old] = new`.
    iperm: Vec<usize>,
    /// First column of each (permuted) row's envelope.
    first: Vec<usize>,
    /// Start of each row in `val`; the row holds columns `first[i]..=i`.
    start: Vec<usize>,
    val: Vec<f64>,
    d: Vec<f64>,
    /// `1 / d`.
    dinv: Vec<f64>,
    /// The sign each pivot must have (+1 for variables, −1 for equality multipliers).
    sign: Vec<f64>,
    /// The factorization's updates `val[t] −= val[a..a+len] · val[b..b+len]` as `[a, b, len, t]`,
    /// in order, and where each row's updates start (set by [`Envelope::plan`]).
    ops: Vec<[u32; 4]>,
    ops_ptr: Vec<usize>,
}

impl Envelope {
    /// Offset of entry `(i, j)` (permuted indices) in `val`.
    #[inline]
    fn at(&self, i: usize, j: usize) -> usize {
        let (i, j) = if i >= j { (i, j) } else { (j, i) };
        debug_assert!(j >= self.first[i]);
        self.start[i] + j - self.first[i]
    }

    /// Offset of the entry of original indices `(a, b)`.
    #[inline]
    fn at_orig(&self, a: usize, b: usize) -> usize {
        self.at(self.iperm[a], self.iperm[b])
    }

    /// Lists the updates of the factorization for the current envelope (once per structure), so
    /// that [`Envelope::factor`] runs through flat offsets instead of recomputing them per entry.
    fn plan(&mut self) {
        self.ops.clear();
        self.ops_ptr.clear();
        for i in 0..self.first.len() {
            self.ops_ptr.push(self.ops.len());
            let (fi, ri) = (self.first[i], self.start[i]);
            for j in fi..i {
                let (fj, rj) = (self.first[j], self.start[j]);
                let k0 = fi.max(fj);
                // Rows whose envelopes do not overlap before column j update nothing.
                if k0 < j {
                    let op = [ri + k0 - fi, rj + k0 - fj, j - k0, ri + j - fi];
                    self.ops.push(op.map(|v| v as u32));
                }
            }
        }
        self.ops_ptr.push(self.ops.len());
    }

    /// Factors rows `from..` in place (all of them from 0), the rows before them holding the
    /// factor of a matrix whose leading rows are those of this one (a left-looking factorization's
    /// row depends only on the matrix's row and the factor's earlier rows); pivots of the wrong
    /// sign or too small are replaced by `±reg`.
    fn factor_from(&mut self, from: usize, reg: f64) -> usize {
        let Envelope {
            first,
            start,
            val,
            d: diag_d,
            dinv,
            sign,
            ops,
            ops_ptr,
            ..
        } = self;
        let n = first.len();
        let mut bumped = 0;
        for i in from..n {
            let (fi, ri) = (first[i], start[i]);
            // Rows before i are final (L, unit diagonal implied); row i holds L D until scaled.
            for op in &ops[ops_ptr[i]..ops_ptr[i + 1]] {
                let [a, b, len, t] = op.map(|v| v as usize);
                let update = dot(&val[a..a + len], &val[b..b + len]);
                val[t] -= update;
            }
            let row_i = &mut val[ri..=ri + i - fi];
            let (row, diag) = row_i.split_at_mut(i - fi);
            let mut d = diag[0];
            for (t, &dk) in row.iter_mut().zip(&dinv[fi..i]) {
                let l = *t * dk;
                d -= *t * l;
                *t = l;
            }
            if d * sign[i] <= reg {
                d = sign[i] * reg;
                bumped += 1;
            }
            diag_d[i] = d;
            dinv[i] = 1.0 / d;
        }
        bumped
    }

    /// Solves `LDLᵀ x = b` in place (`x` in original order), with `work` of the same length.
    fn solve(&self, x: &mut [f64], work: &mut [f64]) {
        let n = self.first.len();
        for (w, &p) in work.iter_mut().zip(&self.perm) {
            *w = x[p];
        }
        for i in 0..n {
            let (fi, ri) = (self.first[i], self.start[i]);
            let row = &self.val[ri..ri + i - fi];
            let (head, tail) = work[fi..=i].split_at_mut(i - fi);
            tail[0] -= dot(row, head);
        }
        for (w, d) in work.iter_mut().zip(&self.dinv) {
            *w *= d;
        }
        for i in (0..n).rev() {
            let (fi, ri) = (self.first[i], self.start[i]);
            let row = &self.val[ri..ri + i - fi];
            let (head, tail) = work[fi..=i].split_at_mut(i - fi);
            let xi = tail[0];
            for (v, l) in head.iter_mut().zip(row) {
                *v -= l * xi;
            }
        }
        for (w, &p) in work.iter().zip(&self.perm) {
            x[p] = *w;
        }
    }
}

/// Whether `t < ‖x‖₂`, without the square root.
#[inline]
fn below_norm(t: f64, x: &[f64]) -> bool {
    t < 0.0 || t * t < dot(x, x)
}

/// `aᵀb` for slices of one length.
#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Which scaling matrix [`Ipm::apply_w`] applies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Scale {
    W2,
    Inv,
    Inv2,
}

/// The scaling of one second-order cone: `W = η [w₀ w₁ᵀ; w₁ I + w₁w₁ᵀ/(1 + w₀)]`, `W² = η²(2wwᵀ − J)`.
///
/// The cone's block of the reduced matrix is `G_cᵀ M G_c`: `M = W² = uu · w̄w̄ᵀ − jj · J`
/// (`uu = 2η²`, `jj = η²`) in the interior point. In a polish that holds the cone active (`tangent`),
/// its linearization at a boundary point `s̃`: `M = uu · n̂n̂ᵀ + jj · Π(−J)Π` with `w̄ = n̂` the unit
/// normal there, `Π = I − n̂n̂ᵀ`, `uu = 1/δ`, `jj = ν/‖s̃‖` ([`Ipm::linearize_cone`]); since
/// `n̂ᵀJn̂ = 0`, `Π(−J)Π = −J + n̂m̂ᵀ + m̂n̂ᵀ` with `m̂ = Jn̂`. Zero for a cone a polish leaves out.
#[derive(Debug, Default, Clone, Copy)]
struct SocScale {
    eta: f64,
    uu: f64,
    jj: f64,
    tangent: bool,
}

impl SocScale {
    /// The Nesterov–Todd scaling of factor `η`.
    fn nt(eta: f64) -> Self {
        SocScale {
            eta,
            uu: 2.0 * eta * eta,
            jj: eta * eta,
            tangent: false,
        }
    }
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
    /// Solves started from the previous solution.
    pub warm_starts: usize,
    /// Warm starts that did not finish within 25 iterations and were solved again cold.
    pub warm_restarts: usize,
    /// Symbolic analyses made.
    pub analyses: usize,
    /// Refinement corrections made (over all solves).
    pub refinements: usize,
    /// The active rows of the last polished solution (`active_known`), the first guess of the
    /// next warm-started solve.
    active: Vec<bool>,
    active_known: bool,
    /// The last polished solution's slacks and multipliers of the nonnegative rows.
    pol_s: Vec<f64>,
    pol_y: Vec<f64>,
    /// Those of the solution that ended the previous step ([`Ipm::begin_step`]), if known.
    anchor_s: Vec<f64>,
    anchor_y: Vec<f64>,
    anchor_known: bool,
    /// The active rows before the prediction, while the next solve has not tried it.
    unpredicted: Vec<bool>,
    prediction_pending: bool,
    /// Active rows changed by the steps' predictions ([`Ipm::begin_step`]).
    pub predicted: usize,
    /// Predictions that missed: their polish failed, and the previous solution's rows were tried.
    pub prediction_misses: usize,
    /// Whole factorizations of the reduced system.
    pub factorizations: usize,
    /// Partial refactorizations (a polish round's changed rows on).
    pub partial_factorizations: usize,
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
    /// Polishes tried.
    pub polishes: usize,
    /// Polished points taken.
    pub polished: usize,
    /// Warm starts solved by the polish from the previous solution's active rows.
    pub hot_starts: usize,
}

/// One program's data as [`Ipm::solve`] received it, with the norms its stopping test scales by.
#[derive(Clone, Copy)]
struct Program<'a> {
    p_diag: &'a [f64],
    q: &'a [f64],
    rows: &'a Rows,
    cones: &'a Cones,
    settings: &'a IpmSettings,
    /// `‖b‖∞` and `‖q‖∞`.
    norm_b: f64,
    norm_q: f64,
}

/// The objectives, sizes and residual norms of an iterate ([`Ipm::measure`]).
#[derive(Debug, Clone, Copy)]
struct Measure {
    pobj: f64,
    dobj: f64,
    /// `bᵀy` over all rows.
    by: f64,
    /// `sᵀy`.
    sy: f64,
    nz: f64,
    ns: f64,
    ny: f64,
    res_p: f64,
    res_d: f64,
}

impl Measure {
    /// Primal and dual feasibility to `tol_feas`, relative to the data and iterate sizes.
    fn feasible(&self, settings: &IpmSettings, norm_b: f64, norm_q: f64) -> (bool, bool) {
        (
            self.res_p <= settings.tol_feas * (1.0 + norm_b + self.nz + self.ns),
            self.res_d <= settings.tol_feas * (1.0 + norm_q + self.nz + self.ny),
        )
    }

    /// The duality gap to the absolute or the relative tolerance.
    fn gap_ok(&self, settings: &IpmSettings) -> bool {
        let gap = (self.pobj - self.dobj).abs();
        gap <= settings.tol_gap_abs
            || gap <= settings.tol_gap_rel * self.pobj.abs().min(self.dobj.abs()).max(1.0)
    }

    /// The stopping test with every tolerance [`POLISH_LOOSE`] times larger.
    fn loosely_solved(&self, settings: &IpmSettings, norm_b: f64, norm_q: f64) -> bool {
        let loose = IpmSettings {
            tol_feas: POLISH_LOOSE * settings.tol_feas,
            tol_gap_abs: POLISH_LOOSE * settings.tol_gap_abs,
            tol_gap_rel: POLISH_LOOSE * settings.tol_gap_rel,
            ..*settings
        };
        let (p, d) = self.feasible(&loose, norm_b, norm_q);
        p && d && self.gap_ok(&loose)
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

/// ε of the primal infeasibility certificate.
const CERTIFICATE_TOLERANCE: f64 = 1e-6;
const STEP_FRACTION: f64 = 0.99;
/// The fraction of the step to the cones' boundary that a warm-started solve takes: a warm start
/// begins close to the solution, where longer steps pay (paper run: 4.6 % fewer instructions than
/// with 0.99; cold solves took more iterations with 0.995).
const WARM_STEP_FRACTION: f64 = 0.995;
const STATIC_REG: f64 = 1e-8;
const STATIC_REG_EQ: f64 = 1e-11;
const DYNAMIC_REG: f64 = 1e-13;
/// Iterative refinement as Clarabel's: at most 10 corrections, stopping at an error of
/// `1e-12 + 1e-13 · scale` or when a correction improves the error by less than 5×.
const REFINE_STEPS: usize = 10;
const REFINE_ABS: f64 = 1e-12;
const REFINE_REL: f64 = 1e-13;
const REFINE_RATIO: f64 = 5.0;
/// The corrector's refinement also stops at a residual of this fraction of `min(μ, ‖residuals‖∞)`
/// (an inexact Newton step; measured: paper median step 196 → 169 µs, closed loop unchanged to
/// 1e-10, validation figures unchanged).
const INEXACT_NEWTON: f64 = 0.01;
/// How far a warm start first moves the previous slacks and multipliers into the interior: every
/// nonnegative entry is raised to at least this, every cone's first entry to at least this above the
/// norm of the rest. The shift adapts per solver: halved after each warm start that finishes (down
/// to [`WARM_SHIFT_MIN`]), ten times larger after one that has to start again cold (up to
/// [`WARM_SHIFT_MAX`]). Measured on the paper run: mean iterations 6.5 at a fixed 0.01; median
/// step 161 → 116 µs with the adaptation, the other shipped scenarios 10–40 % faster, no
/// fallback count changed (BENCHMARKS.md).
const WARM_SHIFT: f64 = 0.01;
/// The smallest warm-start shift.
const WARM_SHIFT_MIN: f64 = 1e-6;
/// The largest warm-start shift.
const WARM_SHIFT_MAX: f64 = 0.1;
/// Iterations a warm start may take before the solve starts again from the cold initial point.
const WARM_ITERATIONS: u32 = 25;
/// The regularization `δ` of the active rows in the polishing system (their weight `1/δ` in the
/// reduced matrix; refinement removes it).
const POLISH_DELTA: f64 = 1e-8;
/// Refinement corrections of the polishing solve, at most.
const POLISH_STEPS: usize = 10;
/// Active-set corrections of a polish, at most (each one factorization).
const POLISH_ROUNDS: usize = 10;
/// The most relinearizations of the active cones in one polish (Newton steps on their boundary).
const POLISH_NEWTON: usize = 12;
/// The most rounds of a hot start's polish while it holds a cone. Such hot starts are mostly an
/// SCP's next iteration of a nonlinear plant, whose active set moves with the linearization:
/// planar_quadrotor's closed loop took 297 of them to the 10-round limit only to fail, and most of
/// those that succeeded needed at most 3 rounds.
const POLISH_ROUNDS_HOT_CONE: usize = 4;
/// A step's prediction frees an active row when its multiplier's trend over the last step, taken
/// this far (in steps), crosses zero (a free row joins when its slack's, taken one step, does).
/// Less than a step because a bound freed wrongly costs more than one kept wrongly (the freed inputs
/// swing, see [`Ipm::polish`]): whole runs, callgrind, 1 → 0.75: double_integrator_3d −1.4 %,
/// three_obstacles −0.8 %, paper −0.5 %, paper at K = 80 +0.6 %.
const PREDICT_LEAVE: f64 = 0.75;
/// The share of the gap tolerance an active row's multiplier may take when the polished point
/// clips it to zero; a more negative multiplier makes the row leave the active set.
const POLISH_GAP_SHARE: f64 = 0.1;
/// A polish is first tried when the iterate meets the tolerances this many times larger.
const POLISH_LOOSE: f64 = 1e3;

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

    /// Entries of the factor's envelope and number of unknowns of the reduced system.
    pub fn factor_size(&self) -> (usize, usize) {
        (self.env.val.len(), self.env.first.len())
    }

    /// The slacks of the cone rows of the last solve.
    pub fn slacks(&self) -> &[f64] {
        &self.s
    }

    /// Orders the reduced system and lays out its envelope for this structure.
    fn analyse(&mut self, n: usize, rows: &Rows, cones: &Cones) {
        self.analyses += 1;
        self.anchor_known = false;
        self.prediction_pending = false;
        let me = cones.eq;
        let nk = n + me;
        // Adjacency of the reduced system (variables 0..n, multipliers n..n+me), with a marker.
        let mut adj: Vec<Vec<usize>> = vec![Vec::new(); nk];
        let mut mark = vec![usize::MAX; nk];
        let link = |adj: &mut Vec<Vec<usize>>, a: usize, b: usize| {
            if a != b {
                adj[a].push(b);
                adj[b].push(a);
            }
        };
        for r in 0..me {
            for &j in rows.row(r).0 {
                link(&mut adj, n + r, j);
            }
        }
        self.pair_ptr.clear();
        self.pair_ptr.push(0);
        for r in me..me + cones.nonneg {
            let cols = rows.row(r).0;
            for (a, &ca) in cols.iter().enumerate() {
                for &cb in &cols[..a] {
                    link(&mut adj, ca, cb);
                }
            }
        }
        self.clique_ptr.clear();
        self.clique_ptr.push(0);
        self.clique.clear();
        self.clique_pos.clear();
        let mut r0 = me + cones.nonneg;
        for (c, &dim) in cones.socs.iter().enumerate() {
            let base = self.clique.len();
            for r in r0..r0 + dim {
                for &j in rows.row(r).0 {
                    if mark[j] != c {
                        mark[j] = c;
                        self.clique.push(j);
                    }
                }
            }
            for r in r0..r0 + dim {
                for &j in rows.row(r).0 {
                    let p = self.clique[base..]
                        .iter()
                        .position(|&x| x == j)
                        .expect("in the clique");
                    self.clique_pos.push(p);
                }
            }
            let cl = self.clique[base..].to_vec();
            for (a, &ca) in cl.iter().enumerate() {
                for &cb in &cl[..a] {
                    link(&mut adj, ca, cb);
                }
            }
            self.clique_ptr.push(self.clique.len());
            r0 += dim;
        }
        for list in adj.iter_mut() {
            list.sort_unstable();
            list.dedup();
        }
        // Reverse Cuthill–McKee, component by component, from a pseudo-peripheral node.
        let degree: Vec<usize> = adj.iter().map(Vec::len).collect();
        let mut order = Vec::with_capacity(nk);
        let mut placed = vec![false; nk];
        let mut level = vec![0usize; nk];
        let bfs = |start: usize, placed: &mut [bool], level: &mut [usize], out: &mut Vec<usize>| {
            let begin = out.len();
            out.push(start);
            placed[start] = true;
            level[start] = 0;
            let mut head = begin;
            let mut nbrs = Vec::new();
            while head < out.len() {
                let v = out[head];
                head += 1;
                nbrs.clear();
                nbrs.extend(adj[v].iter().copied().filter(|&u| !placed[u]));
                nbrs.sort_by_key(|&u| (degree[u], u));
                for &u in &nbrs {
                    placed[u] = true;
                    level[u] = level[v] + 1;
                    out.push(u);
                }
            }
            begin
        };
        // A BFS that places nothing: the component of `start` and its deepest level (the levels
        // stay in `level`).
        let probe =
            |start: usize, placed: &mut [bool], level: &mut [usize], out: &mut Vec<usize>| {
                let begin = bfs(start, placed, level, out);
                let comp: Vec<usize> = out[begin..].to_vec();
                for &v in &comp {
                    placed[v] = false;
                }
                out.truncate(begin);
                let far = comp.iter().map(|&v| level[v]).max().unwrap_or(0);
                (comp, far)
            };
        let farthest = |comp: &[usize], level: &[usize], far: usize| {
            comp.iter()
                .copied()
                .filter(|&v| level[v] == far)
                .min_by_key(|&v| (degree[v], v))
                .expect("a farthest node")
        };
        while order.len() < nk {
            let seed = (0..nk)
                .filter(|&v| !placed[v])
                .min_by_key(|&v| (degree[v], v))
                .expect("an unplaced node");
            // Pseudo-peripheral node: repeat BFS from the farthest node of least degree.
            let mut start = seed;
            let mut depth = 0;
            for _ in 0..4 {
                let (comp, far) = probe(start, &mut placed, &mut level, &mut order);
                if far <= depth && start != seed {
                    break;
                }
                depth = far;
                start = farthest(&comp, &level, far);
            }
            // Oriented so that the first variable's end of the band comes first in the reversed
            // order: the BFS then starts from the other end. (The polish refactors only from the
            // first row a change of its active set touches; the MPC's plans change their active
            // rows more often in their later stages, whose variables then come last.)
            let (comp, far) = probe(start, &mut placed, &mut level, &mut order);
            if comp.contains(&0) && 2 * level[0] < far {
                start = farthest(&comp, &level, far);
            }
            bfs(start, &mut placed, &mut level, &mut order);
        }
        order.reverse();
        let env = &mut self.env;
        env.perm.clone_from(&order);
        env.iperm.resize(nk, 0);
        for (new, &old) in order.iter().enumerate() {
            env.iperm[old] = new;
        }
        env.first.clear();
        env.first.extend(0..nk);
        for (old, list) in adj.iter().enumerate() {
            let i = env.iperm[old];
            for &u in list {
                let j = env.iperm[u];
                if j < i && j < env.first[i] {
                    env.first[i] = j;
                }
            }
        }
        env.start.clear();
        let mut total = 0;
        for i in 0..nk {
            env.start.push(total);
            total += i - env.first[i] + 1;
        }
        env.val.resize(total, 0.0);
        env.d.resize(nk, 0.0);
        env.dinv.resize(nk, 0.0);
        env.sign.clear();
        env.sign.resize(nk, 0.0);
        for (old, &new) in env.iperm.iter().enumerate() {
            env.sign[new] = if old < n { 1.0 } else { -1.0 };
        }
        env.plan();
        // Offsets of every contribution.
        self.pairs.clear();
        for r in me..me + cones.nonneg {
            let cols = rows.row(r).0;
            for (a, &ca) in cols.iter().enumerate() {
                for &cb in &cols[..=a] {
                    self.pairs.push(env.at_orig(ca, cb));
                }
            }
            self.pair_ptr.push(self.pairs.len());
        }
        for c in 0..cones.socs.len() {
            let cl = &self.clique[self.clique_ptr[c]..self.clique_ptr[c + 1]];
            for (a, &ca) in cl.iter().enumerate() {
                for &cb in &cl[..=a] {
                    self.pairs.push(env.at_orig(ca, cb));
                }
            }
            self.pair_ptr.push(self.pairs.len());
        }
        self.pair_last.clear();
        self.pair_last.extend(
            self.pair_ptr
                .windows(2)
                .map(|w| self.pairs[w[0]..w[1]].iter().copied().max().unwrap_or(0)),
        );
        self.diag_pos.clear();
        self.diag_pos.extend((0..nk).map(|v| env.at_orig(v, v)));
        self.eq_pos.clear();
        for r in 0..me {
            for &j in rows.row(r).0 {
                self.eq_pos.push(env.at_orig(n + r, j));
            }
        }
        self.template.resize(total, 0.0);
        self.all_cols.build(n, rows, 0, rows.len());
        self.cone_cols.build(n, rows, me, rows.len());
        self.structure = Structure {
            n,
            cones: cones.clone(),
            ptr: rows.ptr.clone(),
            cols: rows.cols.clone(),
        };
    }

    fn matches(&self, n: usize, rows: &Rows, cones: &Cones) -> bool {
        self.structure.n == n
            && self.structure.cones == *cones
            && self.structure.ptr == rows.ptr
            && self.structure.cols == rows.cols
    }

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
        self.unpredicted.resize(mc, false);
        for v in [
            &mut self.pol_s,
            &mut self.pol_y,
            &mut self.anchor_s,
            &mut self.anchor_y,
        ] {
            v.resize(mc, 0.0);
        }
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

    /// Marks the next solve as the first of a new control step: its first guess of the active
    /// rows is extrapolated from the solutions that ended the last two steps.
    pub fn begin_step(&mut self) {
        if !self.active_known {
            self.anchor_known = false;
            return;
        }
        let ml = self.structure.cones.nonneg;
        self.prediction_pending = false;
        if self.anchor_known {
            self.unpredicted[..ml].copy_from_slice(&self.active[..ml]);
            for r in 0..ml {
                let guess = if self.active[r] {
                    let (y, y0) = (self.pol_y[r], self.anchor_y[r]);
                    y + PREDICT_LEAVE * (y - y0) >= 0.0
                } else {
                    2.0 * self.pol_s[r] - self.anchor_s[r] < 0.0
                };
                if guess != self.active[r] {
                    self.active[r] = guess;
                    self.predicted += 1;
                    self.prediction_pending = true;
                }
            }
        }
        self.anchor_s[..ml].copy_from_slice(&self.pol_s[..ml]);
        self.anchor_y[..ml].copy_from_slice(&self.pol_y[..ml]);
        self.anchor_known = true;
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
            self.warm_starts += 1;
            let limited = IpmSettings {
                max_iter: settings.max_iter.min(WARM_ITERATIONS),
                ..*settings
            };
            if self.shift <= 0.0 {
                self.shift = WARM_SHIFT;
            }
            let result = self.solve_from(
                &Program {
                    settings: &limited,
                    ..prog
                },
                true,
            );
            if matches!(
                result.status,
                IpmStatus::Solved | IpmStatus::PrimalInfeasible
            ) {
                self.warm = result.status == IpmStatus::Solved;
                self.shift = (self.shift * 0.5).max(WARM_SHIFT_MIN);
                return result;
            }
            self.shift = (self.shift * 10.0).min(WARM_SHIFT_MAX);
            self.warm_restarts += 1;
            spent = result.iterations;
        }
        let mut result = self.solve_from(&prog, false);
        self.warm = result.status == IpmStatus::Solved;
        result.iterations += spent;
        result
    }

    /// Sizes the workspace for the program and loads its constant parts: the reduced matrix's
    /// template (`P`, the regularization, `Aₑ`) and the column-major copies of the rows.
    fn load(&mut self, p_diag: &[f64], rows: &Rows, cones: &Cones) {
        let n = p_diag.len();
        let me = cones.eq;
        let mc = rows.len() - me;
        self.resize(n, me, mc, cones.socs.len());
        self.p.clear();
        self.p.extend_from_slice(p_diag);
        self.template.iter_mut().for_each(|v| *v = 0.0);
        for j in 0..n {
            self.template[self.diag_pos[j]] = p_diag[j] + STATIC_REG;
        }
        for r in 0..me {
            self.template[self.diag_pos[n + r]] = -STATIC_REG_EQ;
        }
        let mut k = 0;
        for r in 0..me {
            for &v in rows.row(r).1 {
                self.template[self.eq_pos[k]] += v;
                k += 1;
            }
        }
        self.all_cols.load(rows, 0);
        self.stacked.resize(me + mc, 0.0);
        self.cone_cols.load(rows, me);
    }

    /// [`Ipm::solve`] from the cold initial point, or from the current iterates (`warm`), on a
    /// program [`Ipm::load`] has loaded.
    fn solve_from(&mut self, prog: &Program<'_>, warm: bool) -> IpmResult {
        let Program {
            p_diag,
            q,
            rows,
            cones,
            settings,
            norm_b,
            norm_q,
        } = *prog;
        let n = q.len();
        let me = cones.eq;
        let mc = rows.len() - me;
        let nu = (cones.nonneg + cones.socs.len()) as f64;

        let pending = std::mem::replace(&mut self.prediction_pending, false);
        let hot = warm && settings.polish && std::mem::replace(&mut self.active_known, false);
        if hot {
            // The previous solution's active rows first: when they are still the right ones, one
            // polish solves the program.
            let (pobj, dobj, _) = self.objectives(prog);
            let mut solved = self.polish(prog, (pobj, dobj), true);
            if !solved && pending {
                // The step's prediction missed: the previous solution's own rows.
                self.prediction_misses += 1;
                let ml = cones.nonneg;
                self.active[..ml].copy_from_slice(&self.unpredicted[..ml]);
                solved = self.polish(prog, (pobj, dobj), true);
            }
            if solved {
                self.hot_starts += 1;
                return IpmResult {
                    status: IpmStatus::Solved,
                    iterations: 0,
                };
            }
        }
        self.active_known = false;
        if warm {
            // The previous solution, its slacks and multipliers moved into the interior.
            warm_into_cone(&mut self.s, cones, self.shift);
            warm_into_cone(&mut self.y, cones, self.shift);
        } else {
            // Initial point: the least-squares solve with W = I, shifted into the cones.
            self.w.iter_mut().for_each(|v| *v = 1.0);
            for sc in self.soc.iter_mut() {
                *sc = SocScale::nt(1.0);
            }
            self.identity_soc_scaling(cones);
            if !self.factor_kkt(rows, cones) {
                return self.fail(IpmStatus::NumericalError, 0);
            }
            // [P Aₑᵀ Gᵀ; Aₑ 0 0; G 0 −I] (z, yₑ, y) = (−q, bₑ, h): y = Gz − h, s = −y.
            for j in 0..n {
                self.rhs[j] = -q[j];
            }
            for r in 0..me {
                self.rhs[n + r] = rows.b[r];
            }
            self.b3.copy_from_slice(&rows.b[me..]);
            self.solve_full(rows, cones, REFINE_STEPS);
            self.z.copy_from_slice(&self.dz);
            self.ye.copy_from_slice(&self.dye);
            for r in 0..mc {
                self.y[r] = self.dy[r];
                self.s[r] = -self.dy[r];
            }
            shift_into_cone(&mut self.s, cones);
            shift_into_cone(&mut self.y, cones);
        }

        let mut iter = 0;
        // Whether a polish has been tried before the iterate met the tolerances.
        let mut polish_tried = false;
        loop {
            let mut m = self.measure(prog);
            let (primal_ok, dual_ok) = m.feasible(settings, norm_b, norm_q);
            if primal_ok && dual_ok && m.gap_ok(settings) {
                if settings.polish {
                    self.polish(prog, (m.pobj, m.dobj), false);
                }
                return IpmResult {
                    status: IpmStatus::Solved,
                    iterations: iter,
                };
            }
            if settings.polish && !polish_tried && m.loosely_solved(settings, norm_b, norm_q) {
                polish_tried = true;
                if self.polish(prog, (m.pobj, m.dobj), false) {
                    return IpmResult {
                        status: IpmStatus::Solved,
                        iterations: iter,
                    };
                }
                // The polish used the residual vectors.
                m = self.measure(prog);
            }
            let (by, sy, res_p, res_d) = (m.by, m.sy, m.res_p, m.res_d);
            // Primal infeasibility: `bᵀy < −ε_abs` and `‖Aᵀy‖₂ < −ε bᵀy` (y is in the dual cone
            // by construction), so that ŷ = y / (−bᵀy) has bᵀŷ = −1 and ‖Aᵀŷ‖ < ε: no point with
            // ‖z‖₂ < 1/ε is feasible. The ratio is scale-free (unlike Clarabel's, which is posed
            // on its homogeneous embedding); dual infeasibility is not detected (the iterates then
            // diverge until the iteration limit).
            if !(primal_ok && dual_ok) && by < -settings.tol_infeas_abs {
                // Aᵀy = r_d − Pz − q.
                let aty = (0..n)
                    .map(|j| (self.rd[j] - p_diag[j] * self.z[j] - q[j]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                if aty < -CERTIFICATE_TOLERANCE * by {
                    return IpmResult {
                        status: IpmStatus::PrimalInfeasible,
                        iterations: iter,
                    };
                }
            }
            if iter >= settings.max_iter {
                return IpmResult {
                    status: IpmStatus::MaxIterations,
                    iterations: iter,
                };
            }
            iter += 1;
            let mu = sy / nu.max(1.0);

            // Scaling and the Newton matrix.
            if !self.scale(cones) {
                return self.fail(IpmStatus::NumericalError, iter);
            }
            if !self.factor_kkt(rows, cones) {
                return self.fail(IpmStatus::NumericalError, iter);
            }
            // Predictor: v = −λ.
            for (v, &l) in self.v.iter_mut().zip(&self.lam) {
                *v = -l;
            }
            // The predictor only sets σ and the second-order term of the corrector's right-hand
            // side, so it is not refined; the corrector, the step taken, is.
            self.direction(rows, cones, 0);
            let alpha_a = self.max_step(cones, 1.0);
            let sy_a: f64 = (self.s.iter().zip(&self.ds))
                .zip(self.y.iter().zip(&self.dy))
                .map(|((&s, &ds), (&y, &dy))| (s + alpha_a * ds) * (y + alpha_a * dy))
                .sum();
            let sigma = (sy_a / sy).clamp(0.0, 1.0).powi(3);
            // Corrector: λ ∘ v = −(λ∘λ + (W ds_a)∘(W⁻¹ dy_a) − σμ e).
            self.scaled_steps(cones);
            self.corrector_rhs(cones, sigma * mu);
            // An inexact Newton step: refinement stops once the system's residual is a small
            // fraction of the iterate's own residuals and complementarity, which the step then
            // reduces as if it were exact; near the solution this is the absolute rule again.
            self.refine_floor = INEXACT_NEWTON * mu.min(res_p.max(res_d));
            self.direction(rows, cones, REFINE_STEPS);
            self.refine_floor = 0.0;
            // A bound of 2 > 1 / STEP_FRACTION: any larger step is cut to 1 anyway.
            let fraction = if warm {
                WARM_STEP_FRACTION
            } else {
                STEP_FRACTION
            };
            let alpha = (fraction * self.max_step(cones, 2.0)).min(1.0);
            if alpha.is_nan() || alpha <= 0.0 || !alpha.is_finite() {
                return self.fail(IpmStatus::NumericalError, iter);
            }
            for (x, dx) in [
                (&mut self.z, &self.dz),
                (&mut self.ye, &self.dye),
                (&mut self.s, &self.ds),
                (&mut self.y, &self.dy),
            ] {
                for (x, &d) in x.iter_mut().zip(dx) {
                    *x += alpha * d;
                }
            }
            if self.z.iter().any(|v| !v.is_finite()) {
                return self.fail(IpmStatus::NumericalError, iter);
            }
        }
    }

    /// The primal and dual objectives of the iterate and `bᵀy` (the part of [`Ipm::measure`] a
    /// hot start's polish needs, without the residuals).
    fn objectives(&self, prog: &Program<'_>) -> (f64, f64, f64) {
        let (p_diag, q, rows) = (prog.p_diag, prog.q, prog.rows);
        let xpx: f64 = (0..q.len())
            .map(|j| p_diag[j] * self.z[j] * self.z[j])
            .sum();
        let qx: f64 = q.iter().zip(&self.z).map(|(a, b)| a * b).sum();
        let me = prog.cones.eq;
        let by: f64 = (0..me).map(|r| rows.b[r] * self.ye[r]).sum::<f64>()
            + self
                .y
                .iter()
                .zip(&rows.b[me..])
                .map(|(y, b)| y * b)
                .sum::<f64>();
        (0.5 * xpx + qx, -0.5 * xpx - by, by)
    }

    /// The residuals `r_d`, `r_e`, `r_p` of the iterate (into `rd`, `re`, `rp`) and its measures.
    fn measure(&mut self, prog: &Program<'_>) -> Measure {
        let (p_diag, q, rows, cones) = (prog.p_diag, prog.q, prog.rows, prog.cones);
        let me = cones.eq;
        for (((rd, &p), &z), &q) in self.rd.iter_mut().zip(p_diag).zip(&self.z).zip(q) {
            *rd = p * z + q;
        }
        self.stacked[..me].copy_from_slice(&self.ye);
        self.stacked[me..].copy_from_slice(&self.y);
        self.all_cols.add_t(&self.stacked, 1.0, &mut self.rd);
        rows_times(rows, 0, &self.z, &mut self.re);
        for (re, &b) in self.re.iter_mut().zip(&rows.b) {
            *re -= b;
        }
        rows_times(rows, me, &self.z, &mut self.rp);
        for ((rp, &s), &b) in self.rp.iter_mut().zip(&self.s).zip(&rows.b[me..]) {
            *rp += s - b;
        }
        let (pobj, dobj, by) = self.objectives(prog);
        let inf = |v: &[f64]| v.iter().fold(0.0_f64, |a, x| a.max(x.abs()));
        Measure {
            pobj,
            dobj,
            by,
            sy: self.s.iter().zip(&self.y).map(|(a, b)| a * b).sum(),
            nz: inf(&self.z),
            ns: inf(&self.s),
            ny: inf(&self.y).max(inf(&self.ye)),
            res_p: inf(&self.re).max(inf(&self.rp)),
            res_d: inf(&self.rd),
        }
    }

    /// Polishes the iterate: solves the program with the nonnegative rows the iterate holds active
    /// (`y > s`) as equalities, the cones it holds active on their boundary (linearized, with the
    /// boundary's curvature and Newton steps, [`Ipm::linearize_cone`]) and the other rows and
    /// cones left out, on the same envelope (the active rows weighted `1/δ`, [`POLISH_DELTA`])
    /// with refinement on the exact system `[P Aₑᵀ G_Aᵀ; Aₑ 0 0; G_A 0 0]`. The polished point,
    /// with its slacks and multipliers projected on the cones, replaces the primal and
    /// equality-dual iterate if it passes the stopping test (`settings`); it then holds
    /// complementarity exactly, where an interior point only approaches it. Nothing changes when
    /// the factorization fails, a cone's slack reaches its apex, the rounds or Newton steps run
    /// out, or the test fails. The slacks and cone multipliers stay the
    /// interior point's, for the next warm start. `hot`: the first guess is the last polished
    /// solution's active set instead of the iterate's, and the polished slacks and multipliers are
    /// kept as well (there is no interior point of this program).
    fn polish(&mut self, prog: &Program<'_>, (pobj, dobj): (f64, f64), hot: bool) -> bool {
        let Program {
            rows,
            cones,
            settings,
            norm_b,
            norm_q,
            ..
        } = *prog;
        let me = cones.eq;
        let ml = cones.nonneg;
        self.polishes += 1;
        // The polished point's dual residual `r_d` enters its duality gap as `zᵀr_d`: the solve
        // refines to the usual target, or below it as far as the gap tolerance needs.
        let gap_allowed = settings
            .tol_gap_abs
            .max(settings.tol_gap_rel * pobj.abs().min(dobj.abs()).max(1.0));
        let z1: f64 = self.z.iter().map(|v| v.abs()).sum();
        let target =
            (REFINE_ABS + REFINE_REL * norm_b.max(norm_q)).min(0.1 * gap_allowed / (1.0 + z1));
        let weight = 1.0 / POLISH_DELTA.sqrt();
        for r in 0..ml {
            let active = if hot {
                self.active[r]
            } else {
                self.y[r] > self.s[r]
            };
            self.w[r] = if active { weight } else { 0.0 };
        }
        // A cone the iterate holds active (its slack nearer the boundary than its multiplier is
        // large: `s₀ − ‖s₁‖ < y₀`; both lie on the boundary at an active cone's optimum, where a
        // free cone's multiplier is zero) is linearized at its slack's projection on the
        // boundary, with its multiplier's component along the normal there; the others are left
        // out.
        let mut r0 = ml;
        for (c, &dim) in cones.socs.iter().enumerate() {
            let (s, y) = (&self.s[r0..r0 + dim], &self.y[r0..r0 + dim]);
            let on = below_norm(s[0] - y[0], &s[1..]);
            self.cone_off(c, r0, dim);
            if on {
                self.cone_s[r0..r0 + dim].copy_from_slice(&self.s[r0..r0 + dim]);
                if !self.linearize_cone(c, r0, dim, None) {
                    return false;
                }
            }
            r0 += dim;
        }
        let tol_p = settings.tol_feas * (1.0 + norm_b);
        let tol_d = settings.tol_feas * (1.0 + norm_q);
        self.changed.clear();
        self.cones_changed.clear();
        let (mut rounds, mut newton) = (0, 0);
        loop {
            let factored = if rounds == 0 && newton == 0 {
                self.factor_kkt(rows, cones)
            } else {
                self.refactor_rows(rows, cones)
            };
            self.changed.clear();
            self.cones_changed.clear();
            if !factored {
                return false;
            }
            // A hot start's rows to change are read off the first solve, accurate to the weighting
            // (`δ` relative): a round that changes rows needs no more, and only a point that
            // changes none is refined and read again. After the interior point, whose guess holds
            // more rows and dependent ones, the rows are read off the refined point only; so are
            // they while a cone is held (its linearization is tested on the refined point).
            let zero = self.polish_start(prog, target);
            let mut relinearized = false;
            let mut refined = !hot || self.any_cone_held();
            if refined {
                self.polish_refine(prog, target, zero);
            }
            loop {
                // Every row left out that the point violates joins the active rows; of the active
                // rows with a negative multiplier, the most negative leaves them. A multiplier
                // counts as negative below the dual tolerance, or below what the candidate's gap
                // can absorb when it is clipped to zero (its row's `b_r y_r`). The rounds end when
                // no row changes.
                let mut leaving: Option<(usize, f64)> = None;
                for r in 0..ml {
                    let b = rows.b[me + r];
                    if self.w[r] == 0.0 {
                        if b - self.gdz[r] < -tol_p {
                            self.w[r] = weight;
                            self.changed.push(r);
                        }
                    } else {
                        let y = self.dy[r];
                        if y < -tol_d.min(POLISH_GAP_SHARE * gap_allowed / (1.0 + b.abs()))
                            && leaving.is_none_or(|(_, v)| y < v)
                        {
                            leaving = Some((r, y));
                        }
                    }
                }
                // A held cone whose multiplier is the most negative of all leaves instead of a
                // row.
                let held = self.any_cone_held();
                let cones_leaving = if held {
                    self.cone_changes(prog, tol_p, tol_d, false)
                } else {
                    Some(None)
                };
                match (leaving, cones_leaving) {
                    (_, None) => return false,
                    (Some((_, y)), Some(Some((c, nu)))) if nu < y => self.leave_cone(prog, c),
                    (_, Some(Some((c, _)))) if leaving.is_none() => self.leave_cone(prog, c),
                    (Some((r, _)), _) => {
                        self.w[r] = 0.0;
                        self.changed.push(r);
                    }
                    (None, Some(_)) => {}
                }
                if !self.changed.is_empty() || !self.cones_changed.is_empty() {
                    break;
                }
                if refined {
                    // No row or cone changes: the cones left out that the point violates join;
                    // if none does, the held cones' linearizations, on the refined point.
                    if self.cone_changes(prog, tol_p, tol_d, true).is_none() {
                        return false;
                    }
                    if !self.cones_changed.is_empty() {
                        break;
                    }
                    if !self.relinearize_cones(prog, tol_p, tol_d) {
                        return false;
                    }
                    if !self.cones_changed.is_empty() {
                        relinearized = true;
                        newton += 1;
                        if newton > POLISH_NEWTON {
                            return false;
                        }
                    }
                    break;
                }
                self.polish_refine(prog, target, zero);
                refined = true;
            }
            if !self.changed.is_empty() || (!self.cones_changed.is_empty() && !relinearized) {
                rounds += 1;
                // A hot start holding a cone gives up sooner (see [`POLISH_ROUNDS_HOT_CONE`]).
                let limit = if hot && self.any_cone_held() {
                    POLISH_ROUNDS_HOT_CONE
                } else {
                    POLISH_ROUNDS
                };
                if rounds >= limit {
                    return false;
                }
            } else if self.cones_changed.is_empty() {
                break;
            }
        }
        // The candidate: slacks h − G z, projected on the cones, and the multipliers on the
        // orthant; tested in place of the iterate, which is put back if it fails.
        for (((ds, &g), &b), r) in self
            .ds
            .iter_mut()
            .zip(&self.gdz)
            .zip(&rows.b[me..])
            .zip(0..)
        {
            *ds = b - g;
            if r < ml {
                *ds = ds.max(0.0);
            }
        }
        let mut r0 = ml;
        for &dim in &cones.socs {
            let s = &mut self.ds[r0..r0 + dim];
            s[0] = s[0].max(tail_norm(s));
            r0 += dim;
        }
        for y in &mut self.dy[..ml] {
            *y = y.max(0.0);
        }
        let mut r0 = ml;
        for (c, &dim) in cones.socs.iter().enumerate() {
            // A cone left out has a zero multiplier.
            if self.cone_on[c] {
                let y = &mut self.dy[r0..r0 + dim];
                y[0] = y[0].max(tail_norm(y));
            }
            r0 += dim;
        }
        self.swap_candidate();
        let m = self.measure(prog);
        let (primal_ok, dual_ok) = m.feasible(settings, norm_b, norm_q);
        let accepted = primal_ok && dual_ok && m.gap_ok(settings);
        self.swap_candidate();
        if accepted {
            self.z.copy_from_slice(&self.dz);
            self.ye.copy_from_slice(&self.dye);
            if hot {
                // No interior point of this program exists to keep for the next warm start.
                self.s.copy_from_slice(&self.ds);
                self.y.copy_from_slice(&self.dy);
            }
            for r in 0..ml {
                self.active[r] = self.w[r] > 0.0;
            }
            self.pol_s[..ml].copy_from_slice(&self.ds[..ml]);
            self.pol_y[..ml].copy_from_slice(&self.dy[..ml]);
            self.active_known = true;
            self.polished += 1;
        }
        accepted
    }

    /// The polishing system's solution for the current weights (`w`, factored), by one solve of
    /// the regularized system (none when zero meets `target`): into `dz`, `dyₑ`, `dy` and
    /// `gdz = G dz`. Returns the residual of zero, for [`Ipm::polish_refine`].
    fn polish_start(&mut self, prog: &Program<'_>, target: f64) -> f64 {
        let (q, rows, cones) = (prog.q, prog.rows, prog.cones);
        let me = cones.eq;
        let n = q.len();
        for v in [&mut self.dz, &mut self.dye, &mut self.dy, &mut self.gdz] {
            v.iter_mut().for_each(|x| *x = 0.0);
        }
        // The residual of zero: the right-hand side.
        let (r1, r2) = self.rhs.split_at_mut(n);
        for (r, &q) in r1.iter_mut().zip(q) {
            *r = -q;
        }
        r2.copy_from_slice(&rows.b[..me]);
        let ml = cones.nonneg;
        for ((r, &w), &b) in self.b3[..ml].iter_mut().zip(&self.w).zip(&rows.b[me..]) {
            *r = if w > 0.0 { b } else { 0.0 };
        }
        // A held cone: `y_c = ν n̂ + M (G_c z − (b_c − s̃))`, its carried-over `ν n̂` moved to the
        // right-hand side.
        let held = self.any_cone_held();
        let mut r0 = ml;
        for (c, &dim) in cones.socs.iter().enumerate() {
            for r in r0..r0 + dim {
                self.b3[r] = if self.cone_on[c] {
                    rows.b[me + r] - self.cone_s[r]
                } else {
                    0.0
                };
            }
            r0 += dim;
        }
        if held {
            self.cone_cols
                .add_t(&self.cone_shift, -1.0, &mut self.rhs[..n]);
        }
        let err = self.residual_norm();
        if err > target {
            self.solve_full_once(rows, cones);
            self.add_correction(1.0);
        }
        if held {
            for (y, &t) in self.dy[ml..].iter_mut().zip(&self.cone_shift[ml..]) {
                *y += t;
            }
        }
        err
    }

    /// Whether the polish holds any cone.
    fn any_cone_held(&self) -> bool {
        self.cone_on.iter().any(|&on| on)
    }

    /// The multiplier `ν = ν₀ − n̂ᵀs/δ` of held cone `c` (rows `r0..r0 + dim`) along its normal, for
    /// the slack `s` in `ds`.
    fn held_multiplier(&self, c: usize, r0: usize, dim: usize) -> f64 {
        self.cone_nu[c] - dot(&self.w[r0..r0 + dim], &self.ds[r0..r0 + dim]) / POLISH_DELTA
    }

    /// Leaves cone `c` (rows `r0..r0 + dim`) out of the polish: its block of the reduced matrix
    /// is zero (so its rows' `w` are not read) and so is its carried-over multiplier.
    fn cone_off(&mut self, c: usize, r0: usize, dim: usize) {
        if std::mem::replace(&mut self.cone_on[c], false) {
            self.cone_shift[r0..r0 + dim]
                .iter_mut()
                .for_each(|v| *v = 0.0);
        }
        self.cone_nu[c] = 0.0;
        self.soc[c] = SocScale::default();
    }

    /// Holds cone `c` (rows `r0..r0 + dim`) active in the polish, linearized at the projection
    /// `s̃ = t (1, x̂)`, `t = (s₀ + ‖x‖)/2`, of the slack `s = (s₀, x)` in `cone_s` (replaced by
    /// `s̃`) on the cone's boundary: the tangent plane there passes through the apex, `n̂ᵀs = 0`
    /// with the unit normal `n̂ = (1, −x̂)/√2`, and the curvature of the boundary enters as the
    /// Hessian `ν/‖s̃‖ · (−J)` (`ν`: the multiplier along `n̂`, from `nu` or else the iterate's
    /// `n̂ᵀy`; `−J` restricted to the tangent plane is the boundary's second fundamental form,
    /// `‖s̃‖` times the curvature). False at the apex, where no normal exists.
    fn linearize_cone(&mut self, c: usize, r0: usize, dim: usize, nu: Option<f64>) -> bool {
        let s = &mut self.cone_s[r0..r0 + dim];
        let norm = tail_norm(s);
        let t = 0.5 * (s[0] + norm);
        if !(norm > 1e-12 * (1.0 + s[0].abs()) && t > 0.0) {
            return false;
        }
        let n0 = std::f64::consts::FRAC_1_SQRT_2;
        self.w[r0] = n0;
        s[0] = t;
        for i in 1..dim {
            let x = s[i] / norm;
            s[i] = t * x;
            self.w[r0 + i] = -n0 * x;
        }
        let n = &self.w[r0..r0 + dim];
        let nu = nu.unwrap_or_else(|| dot(n, &self.y[r0..r0 + dim]));
        for (v, &n) in self.cone_shift[r0..r0 + dim].iter_mut().zip(n) {
            *v = nu * n;
        }
        self.cone_on[c] = true;
        self.cone_nu[c] = nu;
        self.soc[c] = SocScale {
            eta: 0.0,
            uu: 1.0 / POLISH_DELTA,
            jj: nu.max(0.0) / (std::f64::consts::SQRT_2 * t),
            tangent: true,
        };
        true
    }

    /// The cones' part of a polish round, on its solve (`gdz`): with `joins`, each cone left out
    /// that the point violates joins (linearized at its slack, `ν = 0`, into `cones_changed`), and
    /// every cone's slack `s = b_c − G_c z` goes to `ds`; without, only the held cones' do. Returns
    /// the held cone whose multiplier `ν = ν₀ − n̂ᵀs/δ` is the most negative below `−tol_d`, if
    /// any; `None` when a cone cannot be linearized.
    fn cone_changes(
        &mut self,
        prog: &Program<'_>,
        tol_p: f64,
        tol_d: f64,
        joins: bool,
    ) -> Option<Option<(usize, f64)>> {
        let (rows, cones) = (prog.rows, prog.cones);
        let (me, ml) = (cones.eq, cones.nonneg);
        let mut leaving: Option<(usize, f64)> = None;
        let mut r0 = ml;
        for (c, &dim) in cones.socs.iter().enumerate() {
            let on = self.cone_on[c];
            if on || joins {
                for r in r0..r0 + dim {
                    self.ds[r] = rows.b[me + r] - self.gdz[r];
                }
            }
            let s = &self.ds[r0..r0 + dim];
            if on {
                let nu = self.held_multiplier(c, r0, dim);
                if nu < -tol_d && leaving.is_none_or(|(_, v)| nu < v) {
                    leaving = Some((c, nu));
                }
            } else if joins && below_norm(s[0] + tol_p, &s[1..]) {
                self.cone_s[r0..r0 + dim].copy_from_slice(&self.ds[r0..r0 + dim]);
                if !self.linearize_cone(c, r0, dim, Some(0.0)) {
                    return None;
                }
                self.cones_changed.push(c);
            }
            r0 += dim;
        }
        Some(leaving)
    }

    /// Leaves held cone `c` out of the polish from the next round on.
    fn leave_cone(&mut self, prog: &Program<'_>, c: usize) {
        let socs = &prog.cones.socs;
        let r0 = prog.cones.nonneg + socs[..c].iter().sum::<usize>();
        self.cone_off(c, r0, socs[c]);
        self.cones_changed.push(c);
    }

    /// After a polish solve that changes no row or cone (its point refined, in `gdz`; the slacks
    /// `s = b_c − G_c z` in `ds` from [`Ipm::cone_changes`]): each held cone whose slack is off the
    /// boundary or whose linearization point moved is linearized anew at the slack (a Newton step
    /// on the boundary: the tangent plane and the curvature at the new point, the multiplier
    /// `ν = ν₀ − n̂ᵀs/δ` carried over), into `cones_changed`. False when a cone cannot be
    /// linearized.
    fn relinearize_cones(&mut self, prog: &Program<'_>, tol_p: f64, tol_d: f64) -> bool {
        let cones = prog.cones;
        let mut r0 = cones.nonneg;
        for (c, &dim) in cones.socs.iter().enumerate() {
            if self.cone_on[c] {
                let s = &self.ds[r0..r0 + dim];
                let margin = s[0] - tail_norm(s);
                let nu = self.held_multiplier(c, r0, dim);
                let moved = (s.iter().zip(&self.cone_s[r0..r0 + dim]))
                    .fold(0.0_f64, |m, (a, b)| m.max((a - b).abs()));
                let radius = std::f64::consts::SQRT_2 * self.cone_s[r0];
                if margin.abs() > 0.1 * tol_p || nu.max(0.0) * moved / radius > 0.1 * tol_d {
                    self.cone_s[r0..r0 + dim].copy_from_slice(&self.ds[r0..r0 + dim]);
                    if !self.linearize_cone(c, r0, dim, Some(nu)) {
                        return false;
                    }
                    self.cones_changed.push(c);
                }
            }
            r0 += dim;
        }
        true
    }

    /// Refines the polishing system's solution on the exact system until its residual is below
    /// `target` or a correction gains less than 5× (`previous`: the residual before the last
    /// correction); at most [`POLISH_STEPS`] corrections.
    fn polish_refine(&mut self, prog: &Program<'_>, target: f64, mut previous: f64) {
        let (p_diag, q, rows, cones) = (prog.p_diag, prog.q, prog.rows, prog.cones);
        let me = cones.eq;
        let n = q.len();
        for _ in 0..POLISH_STEPS {
            let (r1, r2) = self.rhs.split_at_mut(n);
            for (((r, &q), &p), &dz) in r1.iter_mut().zip(q).zip(p_diag).zip(&self.dz) {
                *r = -q - p * dz;
            }
            self.stacked[..me].copy_from_slice(&self.dye);
            self.stacked[me..].copy_from_slice(&self.dy);
            self.all_cols.add_t(&self.stacked, -1.0, r1);
            rows_times(rows, 0, &self.dz, r2);
            for (r, &b) in r2.iter_mut().zip(&rows.b) {
                *r = b - *r;
            }
            // A held cone's relation to the point holds by construction: zero there.
            let ml = cones.nonneg;
            let b = &rows.b[me..];
            for (((r, &w), &g), &b) in self.b3[..ml].iter_mut().zip(&self.w).zip(&self.gdz).zip(b) {
                *r = if w > 0.0 { b - g } else { 0.0 };
            }
            self.b3[ml..].iter_mut().for_each(|r| *r = 0.0);
            let err = self.residual_norm();
            if err <= target || err > previous / REFINE_RATIO {
                break;
            }
            previous = err;
            self.solve_full_once(rows, cones);
            self.add_correction(1.0);
        }
    }

    /// `‖(rhs, b3)‖∞`: the size of the full system's residual (or right-hand side) held there.
    fn residual_norm(&self) -> f64 {
        self.rhs
            .iter()
            .chain(&self.b3)
            .fold(0.0_f64, |a, v| a.max(v.abs()))
    }

    /// Exchanges the iterate `(z, yₑ, s, y)` with `(dz, dyₑ, ds, dy)`.
    fn swap_candidate(&mut self) {
        std::mem::swap(&mut self.z, &mut self.dz);
        std::mem::swap(&mut self.ye, &mut self.dye);
        std::mem::swap(&mut self.s, &mut self.ds);
        std::mem::swap(&mut self.y, &mut self.dy);
    }

    fn fail(&self, status: IpmStatus, iterations: u32) -> IpmResult {
        IpmResult { status, iterations }
    }

    /// The scaling of W = I for the second-order cones (w̄ = e).
    fn identity_soc_scaling(&mut self, cones: &Cones) {
        let mut r0 = cones.nonneg;
        for &dim in &cones.socs {
            self.w[r0] = 1.0;
            for i in 1..dim {
                self.w[r0 + i] = 0.0;
            }
            r0 += dim;
        }
    }

    /// Nesterov–Todd scalings and λ = W s; `w` holds √(y/s) for nonnegative rows and w̄ per SOC.
    fn scale(&mut self, cones: &Cones) -> bool {
        let ml = cones.nonneg;
        for (((w, lam), &s), &y) in (self.w[..ml].iter_mut().zip(&mut self.lam[..ml]))
            .zip(&self.s)
            .zip(&self.y)
        {
            if !(s > 0.0 && y > 0.0) {
                return false;
            }
            *w = (y / s).sqrt();
            *lam = (s * y).sqrt();
        }
        let mut r0 = ml;
        for (c, &dim) in cones.socs.iter().enumerate() {
            let s = &self.s[r0..r0 + dim];
            let y = &self.y[r0..r0 + dim];
            let sj = jnorm(s);
            let yj = jnorm(y);
            if !(sj > 0.0 && yj > 0.0) {
                return false;
            }
            let sy: f64 = s.iter().zip(y).map(|(a, b)| a * b).sum::<f64>() / (sj * yj);
            let gamma = ((1.0 + sy) / 2.0).sqrt();
            // w̄ = (ȳ + J s̄) / (2γ).
            let w = &mut self.w[r0..r0 + dim];
            w[0] = (y[0] / yj + s[0] / sj) / (2.0 * gamma);
            for i in 1..dim {
                w[i] = (y[i] / yj - s[i] / sj) / (2.0 * gamma);
            }
            let eta = (yj / sj).sqrt();
            self.soc[c] = SocScale::nt(eta);
            let (w, s) = (&self.w[r0..r0 + dim], &self.s[r0..r0 + dim]);
            soc_w(eta, w, s, &mut self.lam[r0..r0 + dim], false);
            r0 += dim;
        }
        true
    }

    /// Assembles `P + GᵀW²G` (+ regularization) and `Aₑ` and factors it.
    fn factor_kkt(&mut self, rows: &Rows, cones: &Cones) -> bool {
        self.factorizations += 1;
        self.assemble::<false>(rows, cones, 0);
        self.env.factor_from(0, DYNAMIC_REG);
        self.env.d.iter().all(|d| d.is_finite())
    }

    /// The reduced matrix for the current scaling, into the envelope: all of it, or (`PARTIAL`)
    /// its entries from offset `s0` on (the envelope's rows are stored one after the other, so
    /// those are whole rows, and the entries before them are left as they are).
    fn assemble<const PARTIAL: bool>(&mut self, rows: &Rows, cones: &Cones, s0: usize) {
        let me = cones.eq;
        // Local slices: stores into the matrix then need no reload of the other fields.
        let val = &mut self.env.val[..];
        let (pairs, pair_ptr, w) = (&self.pairs[..], &self.pair_ptr[..], &self.w[..]);
        let keep = |p: usize| !PARTIAL || p >= s0;
        if PARTIAL {
            val[s0..].copy_from_slice(&self.template[s0..]);
        } else {
            val.copy_from_slice(&self.template);
        }
        let ml = cones.nonneg;
        for r in 0..ml {
            let w2 = w[r] * w[r];
            if w2 == 0.0 || (PARTIAL && self.pair_last[r] < s0) {
                continue;
            }
            let vals = rows.row(me + r).1;
            let mut pos = pairs[pair_ptr[r]..pair_ptr[r + 1]].iter();
            for (a, &va) in vals.iter().enumerate() {
                let wa = w2 * va;
                for (&vb, &p) in vals[..=a].iter().zip(&mut pos) {
                    if keep(p) {
                        val[p] += wa * vb;
                    }
                }
            }
        }
        let mut r0 = ml;
        let mut e0 = 0;
        for (c, &dim) in cones.socs.iter().enumerate() {
            let SocScale {
                uu, jj, tangent, ..
            } = self.soc[c];
            let e1 = e0 + rows.ptr[me + r0 + dim] - rows.ptr[me + r0];
            if (uu == 0.0 && jj == 0.0) || (PARTIAL && self.pair_last[ml + c] < s0) {
                (r0, e0) = (r0 + dim, e1);
                continue;
            }
            // Clique matrix G_cᵀ M G_c = uu · uuᵀ − jj · G_cᵀ J G_c, u = G_cᵀ w̄ (and in a
            // polish + jj (u u₂ᵀ + u₂ uᵀ), u₂ = G_cᵀ J w̄).
            let (c0, c1) = (self.clique_ptr[c], self.clique_ptr[c + 1]);
            let nc = c1 - c0;
            let u = &mut self.u[..nc];
            u.iter_mut().for_each(|v| *v = 0.0);
            let u2 = &mut self.u2[..nc];
            u2.iter_mut().for_each(|v| *v = 0.0);
            let dense = &mut self.dense[..nc * nc];
            dense.iter_mut().for_each(|v| *v = 0.0);
            let mut e = e0;
            for i in 0..dim {
                let vals = rows.row(me + r0 + i).1;
                let wi = w[r0 + i];
                let ji = if i == 0 { -1.0 } else { 1.0 };
                let posr = &self.clique_pos[e..e + vals.len()];
                for (&pa, &va) in posr.iter().zip(vals) {
                    u[pa] += wi * va;
                    u2[pa] -= ji * wi * va;
                    for (&pb, &vb) in posr.iter().zip(vals) {
                        if pb <= pa {
                            dense[pa * nc + pb] += ji * va * vb;
                        }
                    }
                }
                e += vals.len();
            }
            let mut pos = pairs[pair_ptr[ml + c]..pair_ptr[ml + c + 1]].iter();
            for a in 0..nc {
                let (ua, row) = (uu * u[a], &dense[a * nc..=a * nc + a]);
                if tangent {
                    let (ja, j2a) = (jj * u[a], jj * u2[a]);
                    for (((&ub, &u2b), &g), &p) in
                        u[..=a].iter().zip(&u2[..=a]).zip(row).zip(&mut pos)
                    {
                        if keep(p) {
                            val[p] += ua * ub + jj * g + ja * u2b + j2a * ub;
                        }
                    }
                    continue;
                }
                for ((&ub, &g), &p) in u[..=a].iter().zip(row).zip(&mut pos) {
                    if keep(p) {
                        val[p] += ua * ub + jj * g;
                    }
                }
            }
            (r0, e0) = (r0 + dim, e1);
        }
    }

    /// [`Ipm::factor_kkt`] after the weights of the nonnegative rows in `changed` and the blocks of
    /// the cones in `cones_changed` changed, and nothing else since the last factorization: only
    /// the factor's rows from the first one those rows and cones touch are recomputed (the result
    /// is the same as a whole factorization's).
    fn refactor_rows(&mut self, rows: &Rows, cones: &Cones) -> bool {
        let me = cones.eq;
        let cliques = (self.cones_changed.iter())
            .flat_map(|&c| &self.clique[self.clique_ptr[c]..self.clique_ptr[c + 1]]);
        let from = (self.changed.iter())
            .flat_map(|&r| rows.row(me + r).0)
            .chain(cliques)
            .map(|&j| self.env.iperm[j])
            .min();
        let Some(from) = from else {
            return true;
        };
        self.partial_factorizations += 1;
        self.assemble::<true>(rows, cones, self.env.start[from]);
        self.env.factor_from(from, DYNAMIC_REG);
        self.env.d[from..].iter().all(|d| d.is_finite())
    }

    /// `out = M x` over the cone rows for `M` one of `W²`, `W⁻¹`, `W⁻²`.
    fn apply_w(&self, cones: &Cones, x: &[f64], out: &mut [f64], mode: Scale) {
        let ml = cones.nonneg;
        for r in 0..ml {
            let w = self.w[r];
            out[r] = match mode {
                Scale::W2 => w * w * x[r],
                Scale::Inv => x[r] / w,
                Scale::Inv2 => x[r] / (w * w),
            };
        }
        let mut r0 = ml;
        for (c, &dim) in cones.socs.iter().enumerate() {
            let w = &self.w[r0..r0 + dim];
            let (xs, os) = (&x[r0..r0 + dim], &mut out[r0..r0 + dim]);
            let SocScale {
                eta,
                uu,
                jj,
                tangent,
            } = self.soc[c];
            match mode {
                Scale::Inv => soc_w(eta, w, xs, os, true),
                Scale::W2 => {
                    // M = uu · wwᵀ − jj · J (W² = η²(2wwᵀ − J) in the interior point), in a
                    // polish + jj (w mᵀ + m wᵀ), m = J w.
                    let wx = dot(w, xs);
                    let (mut a, mut b) = (uu * wx, 0.0);
                    if tangent {
                        let mx = w[0] * xs[0]
                            - w[1..].iter().zip(&xs[1..]).map(|(p, q)| p * q).sum::<f64>();
                        a += jj * mx;
                        b = jj * wx;
                    }
                    os[0] = a * w[0] + b * w[0] - jj * xs[0];
                    for i in 1..dim {
                        os[i] = a * w[i] - b * w[i] + jj * xs[i];
                    }
                }
                Scale::Inv2 => {
                    // W⁻² = η⁻²(2JwwᵀJ − J).
                    let e2 = 1.0 / (eta * eta);
                    let wx: f64 =
                        w[0] * xs[0] - w[1..].iter().zip(&xs[1..]).map(|(a, b)| a * b).sum::<f64>();
                    os[0] = e2 * (2.0 * w[0] * wx - xs[0]);
                    for i in 1..dim {
                        os[i] = e2 * (-2.0 * w[i] * wx + xs[i]);
                    }
                }
            }
            r0 += dim;
        }
    }

    /// Solves the full system `[P Aₑᵀ Gᵀ; Aₑ 0 0; G 0 −W⁻²] (x, xₑ, x_y) = (b₁, b₂, b₃)` for the
    /// right-hand side in `rhs` (first `n + mₑ`) and `b3`, once through the reduced factorization:
    /// the solution goes to `sol` and `ysol`.
    fn solve_full_once(&mut self, rows: &Rows, cones: &Cones) {
        let me = cones.eq;
        let n = self.z.len();
        // Reduced rhs: b₁ + GᵀW² b₃.
        let mut t1 = std::mem::take(&mut self.t1);
        self.apply_w(cones, &self.b3, &mut t1, Scale::W2);
        self.sol.copy_from_slice(&self.rhs);
        self.cone_cols.add_t(&t1, 1.0, &mut self.sol[..n]);
        self.env.solve(&mut self.sol, &mut self.work);
        // x_y = W²(G x − b₃).
        rows_times(rows, me, &self.sol, &mut self.gsol);
        for ((t, &g), &b) in t1.iter_mut().zip(&self.gsol).zip(&self.b3) {
            *t = g - b;
        }
        let mut ysol = std::mem::take(&mut self.ysol);
        self.apply_w(cones, &t1, &mut ysol, Scale::W2);
        self.ysol = ysol;
        self.t1 = t1;
    }

    /// Solves the full system with iterative refinement; the solution goes to `dz`, `dye`, `dy`.
    fn solve_full(&mut self, rows: &Rows, cones: &Cones, max_refine: usize) {
        let n = self.z.len();
        self.solve_full_once(rows, cones);
        self.dz.copy_from_slice(&self.sol[..n]);
        self.dye.copy_from_slice(&self.sol[n..]);
        self.dy.copy_from_slice(&self.ysol);
        self.gdz.copy_from_slice(&self.gsol);
        if max_refine == 0 {
            return;
        }
        // Keep the right-hand side.
        std::mem::swap(&mut self.rhs0, &mut self.rhs);
        std::mem::swap(&mut self.b30, &mut self.b3);
        let scale = self
            .rhs0
            .iter()
            .chain(&self.b30)
            .fold(0.0_f64, |a, v| a.max(v.abs()));
        let mut previous = f64::INFINITY;
        // Each pass computes the residual and, unless it stops, one correction.
        // `G dz` is kept up to date from the solves' `G x` (`gdz`), so a pass gathers `Aₑ dz`,
        // `Aₑᵀ dyₑ` and `Gᵀ dy` only.
        for _ in 0..max_refine + 1 {
            // Residuals of the full system into rhs and b3.
            let (r1, r2) = self.rhs.split_at_mut(n);
            for (((r, &b), &p), &dz) in r1.iter_mut().zip(&self.rhs0).zip(&self.p).zip(&self.dz) {
                *r = b - p * dz;
            }
            self.stacked[..self.dye.len()].copy_from_slice(&self.dye);
            self.stacked[self.dye.len()..].copy_from_slice(&self.dy);
            self.all_cols.add_t(&self.stacked, -1.0, r1);
            rows_times(rows, 0, &self.dz, r2);
            for (r, &b) in r2.iter_mut().zip(&self.rhs0[n..]) {
                *r = b - *r;
            }
            let mut t2 = std::mem::take(&mut self.t2);
            self.apply_w(cones, &self.dy, &mut t2, Scale::Inv2);
            for (((r, &b), &g), &t) in self.b3.iter_mut().zip(&self.b30).zip(&self.gdz).zip(&t2) {
                *r = b - (g - t);
            }
            self.t2 = t2;
            let err = self.residual_norm();
            if err > previous {
                // The last correction made it worse: undo it.
                self.add_correction(-1.0);
                break;
            }
            if err <= (REFINE_ABS + REFINE_REL * scale).max(self.refine_floor)
                || err > previous / REFINE_RATIO
            {
                break;
            }
            previous = err;
            self.refinements += 1;
            self.solve_full_once(rows, cones);
            self.add_correction(1.0);
        }
    }

    /// Adds `sign` (±1) times the last solve (`sol`, `ysol`, `gsol`) to `dz`, `dye`, `dy`, `gdz`.
    fn add_correction(&mut self, sign: f64) {
        let n = self.dz.len();
        for (d, &x) in self.dz.iter_mut().zip(&self.sol[..n]) {
            *d += sign * x;
        }
        for (d, &x) in self.dye.iter_mut().zip(&self.sol[n..]) {
            *d += sign * x;
        }
        for (d, &x) in self.dy.iter_mut().zip(&self.ysol) {
            *d += sign * x;
        }
        for (d, &x) in self.gdz.iter_mut().zip(&self.gsol) {
            *d += sign * x;
        }
    }

    /// The direction for the complementarity right-hand side `v` (in `self.v`): `dz`, `dyₑ`, `ds`, `dy`.
    fn direction(&mut self, rows: &Rows, cones: &Cones, max_refine: usize) {
        // b₁ = −r_d, b₂ = −r_e, b₃ = −r_p − W⁻¹v.
        for (b, &r) in self.rhs.iter_mut().zip(self.rd.iter().chain(&self.re)) {
            *b = -r;
        }
        let mut b3 = std::mem::take(&mut self.b3);
        self.apply_w(cones, &self.v, &mut b3, Scale::Inv);
        for (b, rp) in b3.iter_mut().zip(&self.rp) {
            *b = -rp - *b;
        }
        self.b3 = b3;
        self.solve_full(rows, cones, max_refine);
        // ds = −r_p − G dz.
        for ((ds, &rp), &g) in self.ds.iter_mut().zip(&self.rp).zip(&self.gdz) {
            *ds = -rp - g;
        }
    }
}

impl Ipm {
    /// The largest step `α ≤ limit` keeping `s + α ds` and `y + α dy` in the cones. A cone that
    /// still holds `x + α dx` at the current bound `α` cannot lower it (the feasible steps of a
    /// convex cone form an interval), so its boundary is computed only when it does not.
    fn max_step(&self, cones: &Cones, limit: f64) -> f64 {
        let ml = cones.nonneg;
        let mut alpha = limit;
        for (x, dx) in [(&self.s, &self.ds), (&self.y, &self.dy)] {
            for (&x, &dx) in x[..ml].iter().zip(&dx[..ml]) {
                if x + alpha * dx < 0.0 {
                    alpha = -x / dx;
                }
            }
            let mut r0 = ml;
            for &dim in &cones.socs {
                let (xc, dc) = (&x[r0..r0 + dim], &dx[r0..r0 + dim]);
                r0 += dim;
                let t = xc[0] + alpha * dc[0];
                if t > 0.0 {
                    let rest: f64 = xc[1..]
                        .iter()
                        .zip(&dc[1..])
                        .map(|(&a, &b)| (a + alpha * b) * (a + alpha * b))
                        .sum();
                    if t * t > rest {
                        continue;
                    }
                }
                alpha = alpha.min(soc_step(xc, dc));
            }
        }
        alpha
    }

    /// `t1 = W ds`, `t2 = W⁻¹ dy` (the scaled affine steps).
    fn scaled_steps(&mut self, cones: &Cones) {
        let ml = cones.nonneg;
        for (((t1, t2), &w), (&ds, &dy)) in (self.t1[..ml].iter_mut().zip(&mut self.t2[..ml]))
            .zip(&self.w)
            .zip(self.ds.iter().zip(&self.dy))
        {
            *t1 = w * ds;
            *t2 = dy / w;
        }
        let mut r0 = ml;
        for (c, &dim) in cones.socs.iter().enumerate() {
            let eta = self.soc[c].eta;
            let w = &self.w[r0..r0 + dim];
            soc_w(
                eta,
                w,
                &self.ds[r0..r0 + dim],
                &mut self.t1[r0..r0 + dim],
                false,
            );
            soc_w(
                eta,
                w,
                &self.dy[r0..r0 + dim],
                &mut self.t2[r0..r0 + dim],
                true,
            );
            r0 += dim;
        }
    }

    /// `v = −λ + λ \ (σμ e − t1 ∘ t2)`.
    fn corrector_rhs(&mut self, cones: &Cones, sigma_mu: f64) {
        let ml = cones.nonneg;
        for ((v, &lam), (&a, &b)) in
            (self.v[..ml].iter_mut().zip(&self.lam)).zip(self.t1.iter().zip(&self.t2))
        {
            *v = -lam + (sigma_mu - a * b) / lam;
        }
        let mut r0 = ml;
        for &dim in &cones.socs {
            let (a, b) = (&self.t1[r0..r0 + dim], &self.t2[r0..r0 + dim]);
            let lam = &self.lam[r0..r0 + dim];
            let v = &mut self.v[r0..r0 + dim];
            // r = σμ e − a ∘ b.
            v[0] = sigma_mu - a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
            for i in 1..dim {
                v[i] = -(a[0] * b[i] + b[0] * a[i]);
            }
            // λ \ r, then − λ.
            let l1: f64 = lam[1..].iter().map(|x| x * x).sum();
            let det = lam[0] * lam[0] - l1;
            let l1r1: f64 = lam[1..].iter().zip(&v[1..]).map(|(x, y)| x * y).sum();
            let v0 = (lam[0] * v[0] - l1r1) / det;
            for i in 1..dim {
                v[i] = (v[i] - v0 * lam[i]) / lam[0] - lam[i];
            }
            v[0] = v0 - lam[0];
            r0 += dim;
        }
    }
}

/// The largest `α ≥ 0` with `x + α dx` in the second-order cone (`x` interior; 1e30 if unbounded).
fn soc_step(x: &[f64], dx: &[f64]) -> f64 {
    let j = |a: &[f64], b: &[f64]| {
        a[0] * b[0] - a[1..].iter().zip(&b[1..]).map(|(u, v)| u * v).sum::<f64>()
    };
    let a = j(dx, dx);
    let b = 2.0 * j(x, dx);
    let c = j(x, x).max(0.0);
    // Smallest positive root of a α² + b α + c (c > 0).
    let mut alpha = 1e30_f64;
    if a.abs() <= 1e-300 {
        if b < 0.0 {
            alpha = -c / b;
        }
    } else {
        let disc = b * b - 4.0 * a * c;
        if disc >= 0.0 {
            let sq = disc.sqrt();
            let qq = -0.5 * (b + b.signum() * sq);
            for r in [qq / a, if qq != 0.0 { c / qq } else { f64::INFINITY }] {
                if r > 0.0 && r < alpha {
                    alpha = r;
                }
            }
        }
    }
    // Also the half-cone: x₀ + α dx₀ ≥ 0.
    if dx[0] < 0.0 {
        alpha = alpha.min(-x[0] / dx[0]);
    }
    alpha
}

/// `out = W x` for one SOC with `W = η [w₀ w₁ᵀ; w₁ I + w₁w₁ᵀ/(1 + w₀)]` (or `W⁻¹` when `inverse`).
fn soc_w(eta: f64, w: &[f64], x: &[f64], out: &mut [f64], inverse: bool) {
    let (sgn, scale) = if inverse {
        (-1.0, 1.0 / eta)
    } else {
        (1.0, eta)
    };
    let dim = w.len();
    let d: f64 = (1..dim).map(|i| w[i] * x[i]).sum::<f64>() * sgn;
    out[0] = scale * (w[0] * x[0] + d);
    let c = x[0] + d / (1.0 + w[0]);
    for i in 1..dim {
        out[i] = scale * (x[i] + sgn * w[i] * c);
    }
}

/// `√(x₀² − ‖x₁‖²)`, or 0 outside the cone's interior.
fn jnorm(x: &[f64]) -> f64 {
    let t = tail_norm(x);
    if x[0] <= t {
        return 0.0;
    }
    ((x[0] - t) * (x[0] + t)).sqrt()
}

/// Shifts `x` into the interior of the cones: with `α` the largest over the cones of minus the
/// least eigenvalue, `x + (1 + α) e` when `α ≥ −1e-8` (CVXOPT's rule for its starting point).
fn shift_into_cone(x: &mut [f64], cones: &Cones) {
    let ml = cones.nonneg;
    let mut alpha = f64::NEG_INFINITY;
    for &v in &x[..ml] {
        alpha = alpha.max(-v);
    }
    let mut r0 = ml;
    for &dim in &cones.socs {
        let t = tail_norm(&x[r0..r0 + dim]);
        alpha = alpha.max(t - x[r0]);
        r0 += dim;
    }
    if alpha >= -1e-8 {
        let shift = 1.0 + alpha.max(0.0);
        for v in &mut x[..ml] {
            *v += shift;
        }
        let mut r0 = ml;
        for &dim in &cones.socs {
            x[r0] += shift;
            r0 += dim;
        }
    }
}

/// `‖(x₁, …)‖₂`, the norm of a cone vector's tail.
fn tail_norm(x: &[f64]) -> f64 {
    x[1..].iter().map(|v| v * v).sum::<f64>().sqrt()
}

/// Moves `x` (a previous solution's slacks or multipliers) into the interior for a warm start:
/// nonnegative entries to at least `shift`, each cone's first entry to at least `shift` above the
/// norm of the rest.
fn warm_into_cone(x: &mut [f64], cones: &Cones, shift: f64) {
    let ml = cones.nonneg;
    for v in &mut x[..ml] {
        *v = v.max(shift);
    }
    let mut r0 = ml;
    for &dim in &cones.socs {
        let t = tail_norm(&x[r0..r0 + dim]);
        x[r0] = x[r0].max(t + shift);
        r0 += dim;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn interior(seed: f64) -> [f64; 4] {
        let x = [0.3 * seed, -0.7, 0.2 + seed];
        let t = x.iter().map(|v| v * v).sum::<f64>().sqrt() + 0.5;
        [t, x[0], x[1], x[2]]
    }

    /// The Nesterov–Todd scaling of a second-order cone: `W² s = y`, `W⁻¹ W x = x`, and the
    /// Jordan-product division used by the corrector.
    #[test]
    fn soc_scaling_maps_s_to_y() {
        let (s, y) = (interior(0.4), interior(-1.3));
        let mut ipm = Ipm::default();
        let cones = Cones {
            eq: 0,
            nonneg: 0,
            socs: vec![4],
        };
        ipm.s = s.to_vec();
        ipm.y = y.to_vec();
        ipm.w = vec![0.0; 4];
        ipm.lam = vec![0.0; 4];
        ipm.soc = vec![SocScale::default()];
        assert!(ipm.scale(&cones));
        let mut out = [0.0; 4];
        ipm.apply_w(&cones, &s, &mut out, Scale::W2);
        for (a, b) in out.iter().zip(&y) {
            assert!((a - b).abs() < 1e-12, "{out:?} vs {y:?}");
        }
        let mut back = [0.0; 4];
        ipm.apply_w(&cones, &out, &mut back, Scale::Inv2);
        for (a, b) in back.iter().zip(&s) {
            assert!((a - b).abs() < 1e-12);
        }
        // λ = W s = W⁻¹ y.
        let mut winv_y = [0.0; 4];
        ipm.apply_w(&cones, &y, &mut winv_y, Scale::Inv);
        for (a, b) in winv_y.iter().zip(&ipm.lam) {
            assert!((a - b).abs() < 1e-12);
        }
    }

    /// A stage-wise program: `K` stages of an input `u_k` and a state `x_k`, dynamics
    /// `x_{k+1} − x_k − u_k = 0`, bounds on every input, a coupling row per stage and one SOC over
    /// three variables in the middle.
    fn stage_program(k: usize) -> (Vec<f64>, Rows, Cones) {
        let n = 2 * k;
        let mut rows = Rows::default();
        rows.clear();
        for s in 0..k - 1 {
            rows.push(
                &mut [(2 * s + 3, 1.0), (2 * s + 1, -1.0), (2 * s, -1.0)],
                0.0,
            );
        }
        let mut nonneg = 0;
        for s in 0..k {
            rows.push(&mut [(2 * s, 1.0)], 1.0);
            rows.push(&mut [(2 * s, -1.0)], 1.0);
            rows.push(&mut [(2 * s, 0.5), (2 * s + 1, -0.25)], 2.0);
            nonneg += 3;
        }
        let m = 2 * (k / 2);
        rows.push(&mut [(m + 1, -1.0)], 3.0);
        rows.push(&mut [(m, -1.0)], 0.0);
        rows.push(&mut [(m + 2, -0.5)], 0.0);
        let cones = Cones {
            eq: k - 1,
            nonneg,
            socs: vec![3],
        };
        let p = (0..n).map(|j| 1e-4 + (j % 3) as f64).collect();
        (p, rows, cones)
    }

    /// Refactoring only from the first row a weight change touches gives the factor a whole
    /// factorization gives, to the bit, wherever the changed rows sit in the ordering, with the
    /// cone's scaling on (an interior-point matrix) or off (a polish's).
    #[test]
    fn partial_refactorization_is_a_whole_one() {
        let k = 12;
        let (p, rows, cones) = stage_program(k);
        let mut ipm = Ipm::default();
        ipm.analyse(p.len(), &rows, &cones);
        ipm.load(&p, &rows, &cones);
        let ml = cones.nonneg;
        let mut checked = 0;
        for eta in [0.0, 1.7] {
            for first in 0..ml {
                for second in [first, (first * 7 + 3) % ml] {
                    let base = |r: usize| {
                        if r % 4 == 1 {
                            0.0
                        } else {
                            1.0 + 0.1 * r as f64
                        }
                    };
                    for r in 0..ml {
                        ipm.w[r] = base(r);
                    }
                    ipm.identity_soc_scaling(&cones);
                    ipm.soc[0] = SocScale::nt(eta);
                    assert!(ipm.factor_kkt(&rows, &cones));
                    let changed = [first, second];
                    for &r in &changed {
                        ipm.w[r] = if base(r) == 0.0 { 1e4 } else { 0.0 };
                    }
                    ipm.changed.clear();
                    ipm.changed.extend(changed);
                    partial_is_whole(
                        &mut ipm,
                        &rows,
                        &cones,
                        &format!("rows {changed:?}, eta {eta}"),
                    );
                    checked += 1;
                }
            }
        }
        assert_eq!(checked, 4 * ml);
        // A cone held in a polish (its linearization and curvature, `tangent`) changed alone.
        let dim = cones.socs[0];
        for jj in [0.0, 0.3, 40.0] {
            for r in 0..ml {
                ipm.w[r] = if r % 3 == 0 { 1e4 } else { 0.0 };
            }
            ipm.identity_soc_scaling(&cones);
            ipm.soc[0] = SocScale::nt(1.3);
            assert!(ipm.factor_kkt(&rows, &cones));
            let n0 = std::f64::consts::FRAC_1_SQRT_2;
            ipm.w[ml] = n0;
            for i in 1..dim {
                ipm.w[ml + i] = -n0 * if i == 1 { 1.0 } else { 0.0 };
            }
            ipm.soc[0] = SocScale {
                eta: 0.0,
                uu: 1.0 / POLISH_DELTA,
                jj,
                tangent: true,
            };
            ipm.changed.clear();
            ipm.cones_changed.clear();
            ipm.cones_changed.push(0);
            partial_is_whole(&mut ipm, &rows, &cones, &format!("cone, jj {jj}"));
        }
    }

    /// Refactors from the changes in `ipm.changed` and `ipm.cones_changed`, then factors whole, and
    /// asserts both give the same factor to the bit.
    fn partial_is_whole(ipm: &mut Ipm, rows: &Rows, cones: &Cones, what: &str) {
        assert!(ipm.refactor_rows(rows, cones));
        let (val, d) = (ipm.env.val.clone(), ipm.env.d.clone());
        ipm.changed.clear();
        ipm.cones_changed.clear();
        assert!(ipm.factor_kkt(rows, cones));
        let same = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
        assert!(same(&val, &ipm.env.val) && same(&d, &ipm.env.d), "{what}");
    }

    /// The step to the cone's boundary.
    #[test]
    fn soc_step_reaches_the_boundary() {
        let x = [2.0, 1.0, 0.0];
        let dx = [-1.0, 0.0, 0.0];
        assert!((soc_step(&x, &dx) - 1.0).abs() < 1e-14);
        let dx = [1.0, 0.0, 0.0];
        assert!(soc_step(&x, &dx) >= 1e29);
    }
}
