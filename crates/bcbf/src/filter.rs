//! The safety filter (21), docs/method.md: at every control instant, solve each active backup, turn the
//! backup trajectories into linear constraints on `u`, and solve
//!
//! ```text
//! minimize   (u − u_ref)ᵀ Q (u − u_ref)
//! s.t.       ∇h_ψi(x_K)ᵀ (S_K ẋ − ε_i f_cl(x_K)) ≥ −γ_F h_ψi(x_K)         (21a), each active Eventually part
//!            ∇h_G(x_k)ᵀ S_k ẋ + ∂h_G/∂t ≥ −γ_G h_G(x_k, t + kΔ)          (21b), each backup, each node k
//!            u ∈ U,   ẋ = f(x) + g(x) u
//! ```
//!
//! `h_G` has no explicit time dependence between window switches, so `∂h_G/∂t = 0`. The QP is solved
//! by the solver [`SolverSettings::qp`] chooses (the dense active-set solver by default); its
//! fallback on infeasibility is in [`crate::fallback`].

use crate::backup::{
    target_centre, validate_feedback_parts, BackupPlan, BackupStatus, BrakeBackup,
    EventuallyBackup, FeedbackBackup, MpcBackup, Schedule,
};
use crate::barrier::AlwaysSet;
use crate::dynamics::{Plant, PlantRef};
use crate::fallback::FallbackCounts;
use crate::messages::number;
use crate::settings::{
    AlwaysRows, Construction, InputBounds, Settings, SettingsError, SolverSettings, SupervisorMode,
};
use crate::solver::{ActiveSetQp, DenseQpStatus, QpSolver, SolveObserver};
use crate::spec::{Task, Temporal};
use crate::supervisor::{Action, Supervisor};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::DMatrix;
use std::time::{Duration, Instant};

/// Rows whose input coefficients have a norm below this have no input authority.
const AUTHORITY_EPS: f64 = 1e-10;

/// Weight of the squared violation of the Eventually row with the earliest deadline in the relaxed
/// filter QP, against the reference's weight `Q` (the rows are scaled to unit norm first): the
/// reference gives way first. Each later deadline's weight is [`RELAXED_RATIO`] times smaller, so
/// the rows give way in the order of their deadlines, the latest first.
const RELAXED_WEIGHT: f64 = 1e8;

/// The ratio between the violation weights of successive deadlines in the relaxed filter QP.
const RELAXED_RATIO: f64 = 1e-2;

/// Upper bound on an Eventually row's violation in the relaxed filter QP (never active: it keeps
/// the box of the dense solver finite).
const MAX_VIOLATION: f64 = 1e9;

/// Where a filter row comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RowKind {
    /// (21a) of the Eventually part with this task index.
    Eventually(usize),
    /// (21b) at node `k` of the backup of this task part (`None` for the braking backup).
    Always {
        /// The backup's part, `None` for the braking backup.
        part: Option<usize>,
        /// Node index.
        node: usize,
    },
}

/// Outcome of the filter QP.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QpStatus {
    /// Solved.
    Solved,
    /// Infeasible: the fallback input was applied.
    Infeasible,
    /// The solver failed for another reason: the fallback input was applied.
    SolverFailure,
}

impl QpStatus {
    /// A short name for files.
    pub fn name(&self) -> &'static str {
        match self {
            QpStatus::Solved => "solved",
            QpStatus::Infeasible => "infeasible",
            QpStatus::SolverFailure => "solver_failure",
        }
    }
}

/// The filter QP: `min (u − u_ref)ᵀ Q (u − u_ref)` s.t. `aᵣ · u ≥ bᵣ` and `u ∈ U`.
#[derive(Debug, Clone)]
pub struct FilterQp {
    q: DMatrix<f64>,
    m: usize,
    a: Vec<f64>,
    b: Vec<f64>,
    kinds: Vec<RowKind>,
    solver: QpSolver,
    /// Clarabel's settings, when it solves the QP.
    clarabel: DefaultSettings<f64>,
    dense: ActiveSetQp,
    relaxed: Relaxed,
}

/// The relaxed filter QP of the prioritised fallback: variables `z = (u, σ)`, one violation `σᵢ ≥ 0`
/// per Eventually row, `minimize (u − u_ref)ᵀ Q (u − u_ref) + Σ Wᵢ σᵢ²` (`Wᵢ` falling with the
/// deadline's rank) subject to the kept Always
/// rows hard and `âᵢ · u + σᵢ ≥ b̂ᵢ` (each Eventually row scaled to unit norm), `u ∈ U`. Built once
/// for a number of Eventually rows; solves allocate nothing after the first.
#[derive(Debug, Clone)]
struct Relaxed {
    /// The violation variable of each Eventually part, by task index (its rank by deadline).
    slot_of: Vec<Option<usize>>,
    qp: Option<ActiveSetQp>,
    z_ref: Vec<f64>,
    z: Vec<f64>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    row: Vec<f64>,
}

impl FilterQp {
    /// A QP for `m` inputs with weight `Q` (symmetric positive definite, as
    /// [`Settings::validate`] checks).
    pub fn new(q: DMatrix<f64>) -> Self {
        let m = q.nrows();
        let row_major: Vec<f64> = q.transpose().iter().copied().collect();
        let dense = ActiveSetQp::new(m, &row_major).expect("Q is positive definite");
        FilterQp {
            q,
            m,
            a: Vec::new(),
            b: Vec::new(),
            kinds: Vec::new(),
            solver: QpSolver::default(),
            clarabel: SolverSettings::default().qp_settings(),
            dense,
            relaxed: Relaxed {
                slot_of: Vec::new(),
                qp: None,
                z_ref: Vec::new(),
                z: Vec::new(),
                lower: Vec::new(),
                upper: Vec::new(),
                row: Vec::new(),
            },
        }
    }

    /// Prepares the relaxed QP of [`FilterQp::solve_relaxed`] for the Eventually parts `parts`,
    /// given as `(task index, deadline)`: each part's violation is weighted by its deadline's rank.
    pub fn set_relaxation_parts(&mut self, parts: &[(usize, f64)]) {
        let (m, dim) = (self.m, self.m + parts.len());
        let mut order: Vec<(usize, f64)> = parts.to_vec();
        order.sort_by(|a, b| a.1.total_cmp(&b.1));
        let len = parts.iter().map(|p| p.0 + 1).max().unwrap_or(0);
        let mut slot_of = vec![None; len];
        for (rank, &(part, _)) in order.iter().enumerate() {
            slot_of[part] = Some(rank);
        }
        let mut weight = vec![0.0; dim * dim];
        for i in 0..m {
            for j in 0..m {
                weight[i * dim + j] = self.q[(i, j)];
            }
        }
        for rank in 0..parts.len() {
            let i = m + rank;
            weight[i * dim + i] = RELAXED_WEIGHT * RELAXED_RATIO.powi(rank as i32);
        }
        self.relaxed = Relaxed {
            slot_of,
            qp: ActiveSetQp::new(dim, &weight),
            z_ref: vec![0.0; dim],
            z: vec![0.0; dim],
            lower: vec![0.0; dim],
            upper: vec![MAX_VIOLATION; dim],
            row: vec![0.0; dim],
        };
    }

    /// The prioritised fallback's QP: the Always rows for which `keep` holds are hard, the
    /// Eventually rows are relaxed with the least violation (each scaled to unit norm, its squared
    /// violation weighted far above the reference), other rows are left out; `u ∈ U`. Writes the
    /// minimizer into `u` when solved. Always solved by the dense solver, whatever
    /// [`FilterQp::solver`] says.
    pub fn solve_relaxed(
        &mut self,
        u_ref: &[f64],
        bounds: &InputBounds,
        u: &mut [f64],
        keep: impl Fn(RowKind) -> bool,
    ) -> QpStatus {
        let m = self.m;
        let r = &mut self.relaxed;
        let Some(qp) = r.qp.as_mut() else {
            return QpStatus::SolverFailure;
        };
        qp.clear();
        let mut feasible = true;
        for ((a, &b), &kind) in self.a.chunks_exact(m).zip(&self.b).zip(&self.kinds) {
            r.row.fill(0.0);
            match kind {
                RowKind::Eventually(part) => {
                    let Some(slot) = r.slot_of.get(part).copied().flatten() else {
                        continue;
                    };
                    let norm = a.iter().map(|v| v * v).sum::<f64>().sqrt();
                    for (z, v) in r.row.iter_mut().zip(a) {
                        *z = v / norm;
                    }
                    r.row[m + slot] = 1.0;
                    feasible &= qp.add_row(&r.row, b / norm);
                }
                RowKind::Always { .. } if keep(kind) => {
                    r.row[..m].copy_from_slice(a);
                    feasible &= qp.add_row(&r.row, b);
                }
                _ => {}
            }
        }
        r.lower[..m].copy_from_slice(&bounds.lower);
        r.upper[..m].copy_from_slice(&bounds.upper);
        qp.add_bounds(&r.lower, &r.upper);
        if !feasible {
            return QpStatus::Infeasible;
        }
        r.z_ref[..m].copy_from_slice(u_ref);
        match qp.solve(&r.z_ref, &mut r.z) {
            DenseQpStatus::Solved => {
                u.copy_from_slice(&r.z[..m]);
                QpStatus::Solved
            }
            DenseQpStatus::Infeasible => QpStatus::Infeasible,
            DenseQpStatus::IterationLimit => QpStatus::SolverFailure,
        }
    }

    /// Takes the solver and Clarabel's tolerance from `options`.
    pub fn configure(&mut self, options: &SolverSettings) {
        self.solver = options.qp;
        self.clarabel = options.qp_settings();
    }

    /// Chooses the solver.
    pub fn set_solver(&mut self, solver: QpSolver) {
        self.solver = solver;
    }

    /// The solver in use.
    pub fn solver(&self) -> QpSolver {
        self.solver
    }

    /// Removes all rows.
    pub fn clear(&mut self) {
        self.a.clear();
        self.b.clear();
        self.kinds.clear();
    }

    /// Adds the row `a · u ≥ b`.
    pub fn add_row(&mut self, a: &[f64], b: f64, kind: RowKind) {
        debug_assert_eq!(a.len(), self.m);
        self.a.extend_from_slice(a);
        self.b.push(b);
        self.kinds.push(kind);
    }

    /// Number of rows (without the bounds).
    pub fn rows(&self) -> usize {
        self.b.len()
    }

    /// Row `r` as `(a, b, kind)`.
    pub fn row(&self, r: usize) -> (&[f64], f64, RowKind) {
        (
            &self.a[r * self.m..(r + 1) * self.m],
            self.b[r],
            self.kinds[r],
        )
    }

    /// Solves the QP with the chosen solver, writing the minimizer into `u` when solved (`u` is
    /// left untouched otherwise).
    pub fn solve(&mut self, u_ref: &[f64], bounds: &InputBounds, u: &mut [f64]) -> QpStatus {
        match self.solver {
            QpSolver::ActiveSet => self.solve_active_set(u_ref, bounds, u),
            QpSolver::Clarabel => self.solve_clarabel(u_ref, bounds, u, self.clarabel.clone()),
        }
    }

    /// Solves with the dense active-set solver; the bounds enter as `2m` rows.
    fn solve_active_set(&mut self, u_ref: &[f64], bounds: &InputBounds, u: &mut [f64]) -> QpStatus {
        let m = self.m;
        let dense = &mut self.dense;
        dense.clear();
        let mut feasible = true;
        for (a, &b) in self.a.chunks_exact(m).zip(&self.b) {
            feasible &= dense.add_row(a, b);
        }
        dense.add_bounds(&bounds.lower, &bounds.upper);
        if !feasible {
            return QpStatus::Infeasible;
        }
        match dense.solve(u_ref, u) {
            DenseQpStatus::Solved => QpStatus::Solved,
            DenseQpStatus::Infeasible => QpStatus::Infeasible,
            DenseQpStatus::IterationLimit => QpStatus::SolverFailure,
        }
    }

    /// Solves with Clarabel under `settings` (a fresh solver per call), writing the minimizer into
    /// `u` when solved.
    pub fn solve_clarabel(
        &self,
        u_ref: &[f64],
        bounds: &InputBounds,
        u: &mut [f64],
        settings: DefaultSettings<f64>,
    ) -> QpStatus {
        let m = self.m;
        let rows = self.rows();
        // In w = u − u_ref the objective is wᵀQw with no linear term, so Clarabel's objective and
        // gap are on the scale of the true objective (with u the constant u_refᵀQu_ref drops out
        // and the relative gap is taken on a much larger number).
        // P = 2Q (upper triangle), q = 0.
        let (mut pi, mut pj, mut pv) = (Vec::new(), Vec::new(), Vec::new());
        let lin = vec![0.0; m];
        for j in 0..m {
            for i in 0..=j {
                if self.q[(i, j)] != 0.0 {
                    pi.push(i);
                    pj.push(j);
                    pv.push(2.0 * self.q[(i, j)]);
                }
            }
        }
        let p = CscMatrix::new_from_triplets(m, m, pi, pj, pv);
        // Rows: −a·w ≤ −(b − a·u_ref), then w ≤ upper − u_ref, −w ≤ −(lower − u_ref).
        let (mut ai, mut aj, mut av) = (Vec::new(), Vec::new(), Vec::new());
        let mut rhs = Vec::with_capacity(rows + 2 * m);
        for r in 0..rows {
            // Each row scaled to unit norm (a zero row kept as it is).
            let row = &self.a[r * m..(r + 1) * m];
            let norm = row.iter().map(|v| v * v).sum::<f64>().sqrt();
            let scale = if norm > 0.0 { 1.0 / norm } else { 1.0 };
            for (j, &v) in row.iter().enumerate() {
                if v != 0.0 {
                    ai.push(r);
                    aj.push(j);
                    av.push(-v * scale);
                }
            }
            let shift: f64 = row.iter().zip(u_ref).map(|(a, r)| a * r).sum();
            rhs.push(-(self.b[r] - shift) * scale);
        }
        for j in 0..m {
            ai.extend([rows + j, rows + m + j]);
            aj.extend([j, j]);
            av.extend([1.0, -1.0]);
        }
        rhs.extend(bounds.upper.iter().zip(u_ref).map(|(h, r)| h - r));
        rhs.extend(bounds.lower.iter().zip(u_ref).map(|(l, r)| r - l));
        let a = CscMatrix::new_from_triplets(rows + 2 * m, m, ai, aj, av);
        let cones = [SupportedConeT::NonnegativeConeT(rows + 2 * m)];
        let Ok(mut solver) = DefaultSolver::new(&p, &lin, &a, &rhs, &cones, settings) else {
            return QpStatus::SolverFailure;
        };
        solver.solve();
        let sol = &solver.solution;
        match sol.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved
                if sol.x.iter().all(|v| v.is_finite()) =>
            {
                for ((u, w), r) in u.iter_mut().zip(&sol.x).zip(u_ref) {
                    *u = w + r;
                }
                QpStatus::Solved
            }
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                QpStatus::Infeasible
            }
            _ => QpStatus::SolverFailure,
        }
    }
}

/// What one control step did.
#[derive(Debug, Clone)]
pub struct StepReport {
    /// Status of every Eventually backup that ran (MPC or feedback), by task part index.
    pub backups: Vec<(usize, BackupStatus)>,
    /// Whether the braking safety backup was used.
    pub brake: bool,
    /// The filter QP's status.
    pub qp: QpStatus,
    /// Filter rows (without bounds).
    pub rows: usize,
    /// Fallback events of this step.
    pub events: FallbackCounts,
    /// Terminal `h_ψ(x_K)` of each Eventually backup that has a plan, by task part index.
    pub terminal_h: Vec<(usize, f64)>,
    /// Wall time of the backups and sensitivities.
    pub backup_time: Duration,
    /// Wall time of building and solving the filter QP (and of the supervisor's check).
    pub filter_time: Duration,
    /// What the remaining-task supervisor did (`None` without one).
    pub supervisor: Option<Action>,
}

impl StepReport {
    /// An empty report (no backups, QP solved, no rows).
    pub fn new() -> Self {
        StepReport {
            backups: Vec::new(),
            brake: false,
            qp: QpStatus::Solved,
            rows: 0,
            events: FallbackCounts::default(),
            terminal_h: Vec::new(),
            backup_time: Duration::ZERO,
            filter_time: Duration::ZERO,
            supervisor: None,
        }
    }

    /// Empties the report, keeping its lists' capacity.
    pub fn clear(&mut self) {
        self.backups.clear();
        self.brake = false;
        self.qp = QpStatus::Solved;
        self.rows = 0;
        self.events = FallbackCounts::default();
        self.terminal_h.clear();
        self.backup_time = Duration::ZERO;
        self.filter_time = Duration::ZERO;
        self.supervisor = None;
    }
}

impl Default for StepReport {
    fn default() -> Self {
        Self::new()
    }
}

/// Errors in setting up a filter.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FilterError {
    /// Bad settings or bounds.
    #[error(transparent)]
    Settings(#[from] SettingsError),
    /// The task was built for other state names than the plant's.
    #[error("the task is over states [{task}] but the plant `{plant}` has states [{states}]")]
    StateMismatch {
        /// The task's state names.
        task: String,
        /// The plant's name.
        plant: String,
        /// The plant's state names.
        states: String,
    },
    /// The task has an Always part but the plant has no braking policy for the safety backup.
    #[error("the task has an Always part, so the model `{plant}` needs a braking policy for its safety backup (docs/models.md)")]
    NoBrakingPolicy {
        /// The plant's name.
        plant: String,
    },
    /// An Eventually part violates `a − t₀ ≤ T ≤ b − t₀`.
    #[error(
        "part {part} (task.{index}) F[{}, {}]: the backup horizon controller.horizon = {} must satisfy a − t₀ ≤ T ≤ b − t₀, here [{}, {}] with t₀ = max(a − lead, 0) = {} (docs/method.md, the contractive horizon); change controller.horizon or the part's lead",
        number(*.a), number(*.b), number(*.horizon), number(*.lo), number(*.hi), number(*.t0)
    )]
    Inconsistent {
        /// 1-based part number.
        part: usize,
        /// 0-based index in the scenario's `task` list.
        index: usize,
        /// Window start.
        a: f64,
        /// Window end.
        b: f64,
        /// `T`.
        horizon: f64,
        /// Backup start.
        t0: f64,
        /// `a − t₀`.
        lo: f64,
        /// `b − t₀`.
        hi: f64,
    },
}

/// The backup whose plan a step's rows (21b) follow.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum RowSource {
    /// The braking safety backup.
    Brake,
    /// The Eventually backup at this index of the filter's list.
    Eventually(usize),
}

/// The backup-CBF safety filter for one task: backups, their buffers and the QP, built once.
pub struct SafetyFilter {
    settings: Settings,
    bounds: InputBounds,
    task: Task,
    always: AlwaysSet,
    /// One backup per Eventually part, MPC or feedback, in task order.
    eventually: Vec<EventuallyBackup>,
    brake: BrakeBackup,
    supervisor: Option<Supervisor>,
    satisfied: Vec<bool>,
    rows: RowBuilder,
    /// The task-level hand-off: a backup runs only once every Eventually part with an earlier
    /// deadline is reached or past its deadline.
    sequential: bool,
}

/// The filter QP and the buffers its rows are built in, apart from the backups, so that a row is
/// built from a plan the backups own without copying.
struct RowBuilder {
    qp: FilterQp,
    /// `f(x)` and `g(x)` at the current state.
    f: Vec<f64>,
    g: DMatrix<f64>,
    /// `∇h` at a backup node and `w = S_kᵀ ∇h`.
    grad: Vec<f64>,
    w: Vec<f64>,
    row: Vec<f64>,
    scratch: Vec<f64>,
}

/// How a backup node moves with time, which decides the time-derivative term of its row.
#[derive(Debug, Clone, Copy)]
enum NodeMotion<'a> {
    /// The node rides along with the plan's start (`dx_k/dt = S_k ẋ`): a horizon of constant
    /// length, and node 0 of every plan.
    Riding,
    /// `K` stages of `H(t)/K` contracting to a deadline: `dx_k/dt = S_k ẋ − D_k/K` (12), with
    /// `D_k` and `K`.
    Uniform(&'a [f64], usize),
    /// The time-aligned contraction grid: the node is at a fixed absolute time, so with the first
    /// input `π_0` held it does not move, `dx_k/dt = S_k (ẋ − f(x) − g(x) π_0)`.
    Aligned(&'a [f64]),
}

impl RowBuilder {
    /// Adds `∇hᵀ dx_k/dt ≥ −α`, i.e. `(gᵀ Sᵀ∇h) · u ≥ −α − (Sᵀ∇h)·f + …` with the time-derivative
    /// term of `motion`, for the node of sensitivity `s`, with `∇h` already in `self.grad`.
    fn push_node(
        &mut self,
        s: &DMatrix<f64>,
        motion: NodeMotion<'_>,
        alpha: f64,
        kind: RowKind,
        events: &mut FallbackCounts,
    ) {
        for (j, w) in self.w.iter_mut().enumerate() {
            *w = (0..self.grad.len()).map(|i| s[(i, j)] * self.grad[i]).sum();
        }
        for (j, r) in self.row.iter_mut().enumerate() {
            *r = (0..self.w.len()).map(|i| self.g[(i, j)] * self.w[i]).sum();
        }
        let rhs = match motion {
            NodeMotion::Riding => -alpha - dot(&self.w, &self.f),
            // The node moves with the contracting horizon: dx_k/dt = S_k ẋ − D_k/K (12).
            NodeMotion::Uniform(d, stages) => {
                -alpha - dot(&self.w, &self.f) + dot(&self.grad, d) / stages as f64
            }
            // ∇hᵀ S_k g (u − π_0) ≥ −α: the row holds at u = π_0 whenever h ≥ 0.
            NodeMotion::Aligned(pi0) => -alpha + dot(&self.row, pi0),
        };
        self.push_row(rhs, kind, events);
    }

    /// Adds `self.row · u ≥ rhs` (`self.row = gᵀ w`), dropping it (and counting it if violated)
    /// when it has no input authority.
    fn push_row(&mut self, rhs: f64, kind: RowKind, events: &mut FallbackCounts) {
        let norm = self.row.iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm <= AUTHORITY_EPS {
            if rhs > 1e-9 {
                events.uncontrollable_row += 1;
            }
            return;
        }
        self.qp.add_row(&self.row, rhs, kind);
    }
}

impl SafetyFilter {
    /// Builds the filter for `task` on `plant`; validates settings, bounds and each schedule.
    pub fn new<P: Plant + ?Sized>(
        plant: &P,
        task: Task,
        settings: Settings,
        bounds: InputBounds,
    ) -> Result<Self, FilterError> {
        let (n, m) = (plant.state_dim(), plant.input_dim());
        settings.validate(m)?;
        bounds.validate(m)?;
        if task.state_names() != plant.state_names() {
            return Err(FilterError::StateMismatch {
                task: task.state_names().join(", "),
                plant: plant.name().to_string(),
                states: plant.state_names().join(", "),
            });
        }
        if plant.braking().is_none() && task.always_indices().next().is_some() {
            return Err(FilterError::NoBrakingPolicy {
                plant: plant.name().to_string(),
            });
        }
        validate_feedback_parts(plant, &task, &settings)?;
        let mut eventually = Vec::new();
        for i in task.eventually_indices() {
            let part = &task.parts()[i];
            let schedule = Schedule::new(
                part.a,
                part.b,
                part.lead.unwrap_or(settings.lead),
                settings.horizon,
            );
            if !schedule.is_consistent() {
                return Err(FilterError::Inconsistent {
                    part: i + 1,
                    index: i,
                    a: part.a,
                    b: part.b,
                    horizon: settings.horizon,
                    t0: schedule.t0,
                    lo: part.a - schedule.t0,
                    hi: part.b - schedule.t0,
                });
            }
            let backup = if settings.feedback_parts.contains(&(i + 1)) {
                let goal = target_centre(plant, &part.formula).expect("validated");
                EventuallyBackup::feedback(FeedbackBackup::new(
                    i,
                    part.formula.clone(),
                    goal,
                    schedule,
                    &settings,
                    n,
                    m,
                ))
            } else {
                EventuallyBackup::mpc(MpcBackup::new(
                    i,
                    part.formula.clone(),
                    schedule,
                    &settings,
                    n,
                    m,
                ))
            };
            eventually.push(backup);
        }
        let margin = match settings.construction {
            Construction::Task => settings.always_margin,
            Construction::Paper => 0.0,
        };
        let always =
            AlwaysSet::new(&task, settings.kappa, settings.gamma_always, n).with_margin(margin);
        let brake = BrakeBackup::new(settings.brake_horizon, settings.brake_stages, n, m);
        let mut qp = FilterQp::new(settings.q.clone());
        qp.configure(&settings.solver);
        let deadlines: Vec<(usize, f64)> =
            eventually.iter().map(|b| (b.part, b.schedule.b)).collect();
        qp.set_relaxation_parts(&deadlines);
        let supervisor = (settings.supervisor == SupervisorMode::Plan).then(|| {
            // Until the run's duration is known (set_run_duration), the task's end on the
            // control grid.
            Supervisor::new(
                plant,
                task.clone(),
                bounds.clone(),
                settings.solver.clone(),
                settings.dt,
                settings.substeps,
                f64::INFINITY,
            )
        });
        Ok(SafetyFilter {
            supervisor,
            sequential: settings.construction == Construction::Task,
            satisfied: vec![false; task.parts().len()],
            rows: RowBuilder {
                qp,
                f: vec![0.0; n],
                g: DMatrix::zeros(n, m),
                grad: vec![0.0; n],
                w: vec![0.0; n],
                row: vec![0.0; m],
                scratch: vec![0.0; n],
            },
            settings,
            bounds,
            task,
            always,
            eventually,
            brake,
        })
    }

    /// The run's duration: the remaining-task supervisor plans to its end or to the task's last
    /// window end on the control grid, whichever comes first (by default the latter;
    /// [`crate::supervisor::planned_duration`]); a no-op without a supervisor.
    pub fn set_run_duration(&mut self, duration: f64) {
        if let Some(supervisor) = &mut self.supervisor {
            supervisor.set_duration(duration);
        }
    }

    /// Makes the remaining-task supervisor's first plan from `x` at time `t` before the control
    /// loop starts ([`Supervisor::prepare`]), so that the first step does not spend the planner's
    /// whole search; returns whether the supervisor holds a plan (`true` without a supervisor).
    pub fn prepare<P: Plant + ?Sized>(&mut self, plant: &P, t: f64, x: &[f64]) -> bool {
        match &mut self.supervisor {
            Some(supervisor) => supervisor.prepare(&PlantRef(plant), t, x),
            None => true,
        }
    }

    /// The remaining-task supervisor (`None` with `controller.supervisor = "none"`).
    pub fn supervisor(&self) -> Option<&Supervisor> {
        self.supervisor.as_ref()
    }

    /// The settings.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// The input bounds.
    pub fn bounds(&self) -> &InputBounds {
        &self.bounds
    }

    /// The task.
    pub fn task(&self) -> &Task {
        &self.task
    }

    /// The backups, one per Eventually part, in task order (MPC or feedback, see
    /// [`EventuallyBackup::kind`]).
    pub fn backups(&self) -> &[EventuallyBackup] {
        &self.eventually
    }

    /// Installs a clone of `observer` on every MPC backup's convex program: it sees each
    /// subproblem before it is solved, in the order of the solves (to record them with a
    /// [`crate::solver::ProgramRecorder`], for instance). Feedback backups solve no program.
    pub fn observe_solves<O: SolveObserver + Clone + 'static>(&mut self, observer: O) {
        for backup in &mut self.eventually {
            backup.set_solve_observer(Box::new(observer.clone()));
        }
    }

    /// The filter QP of the last step, with its rows (21a), (21b).
    pub fn qp(&self) -> &FilterQp {
        &self.rows.qp
    }

    /// The braking backup's last plan.
    pub fn brake_plan(&self) -> &BackupPlan {
        self.brake.plan()
    }

    /// Which parts the controller considers reached (Eventually parts whose target was entered
    /// inside the window). This is the controller's own belief; [`crate::monitor`] verifies.
    pub fn reached(&self) -> &[bool] {
        &self.satisfied
    }

    /// Whether an Eventually part's backup runs at `t`: inside `[t₀, b]` (its start moved earlier by
    /// the hand-off) and not yet reached; in the task-level construction also every Eventually part
    /// with an earlier deadline reached or past its deadline, so that backups run one at a time in
    /// the order of their deadlines.
    pub fn is_running(&self, backup: &EventuallyBackup, t: f64) -> bool {
        !self.satisfied[backup.part]
            && backup.schedule.is_running(t)
            && (!self.sequential || self.previous_done(backup.schedule.b, t))
    }

    /// Whether every Eventually part with a deadline before `deadline` is reached or past it.
    fn previous_done(&self, deadline: f64, t: f64) -> bool {
        self.eventually
            .iter()
            .all(|o| o.schedule.b >= deadline || self.satisfied[o.part] || t > o.schedule.b)
    }

    /// One control step at time `t` and state `x`: writes the filtered input into `u`.
    pub fn step<P: Plant + ?Sized>(
        &mut self,
        plant: &P,
        t: f64,
        x: &[f64],
        u_ref: &[f64],
        u: &mut [f64],
    ) -> StepReport {
        let mut report = StepReport::new();
        self.step_into(plant, t, x, u_ref, u, &mut report);
        report
    }

    /// [`SafetyFilter::step`] writing into `report`, whose lists are cleared and reused: once they
    /// have grown to the number of Eventually parts, a step whose backups allocate nothing (the
    /// feedback and braking backups) allocates nothing.
    pub fn step_into<P: Plant + ?Sized>(
        &mut self,
        plant: &P,
        t: f64,
        x: &[f64],
        u_ref: &[f64],
        u: &mut [f64],
        report: &mut StepReport,
    ) {
        let start = Instant::now();
        self.update_reached(t, x);
        if self.settings.construction == Construction::Task {
            self.hand_off(t);
        }
        report.clear();
        // Backups (17)–(19) and their sensitivities.
        for k in 0..self.eventually.len() {
            if !self.is_running(&self.eventually[k], t) {
                self.eventually[k].reset();
                continue;
            }
            let status = self.eventually[k].solve(plant, x, t, &self.always, &self.bounds);
            match status {
                BackupStatus::ShiftedPrevious => report.events.backup_infeasible += 1,
                BackupStatus::Recovery { .. } => report.events.backup_recovery += 1,
                BackupStatus::Infeasible => report.events.backup_start_infeasible += 1,
                BackupStatus::NotConverged { .. } => report.events.scp_not_converged += 1,
                _ => {}
            }
            report.backups.push((self.eventually[k].part, status));
        }
        let any_plan = self
            .eventually
            .iter()
            .any(|b| b.plan().is_some() && self.is_running(b, t));
        if (!any_plan || self.settings.brake_always)
            && self
                .always
                .any_active_within(t, t + self.settings.brake_horizon)
        {
            self.brake.compute(plant, x, t, &self.bounds);
            report.brake = true;
        }
        let after_backups = Instant::now();
        report.backup_time = after_backups - start;

        // Rows of (21a) and (21b).
        self.rows.qp.clear();
        plant.drift(x, &mut self.rows.f);
        plant.input_matrix(x, &mut self.rows.g);
        for k in 0..self.eventually.len() {
            if !self.is_running(&self.eventually[k], t) || self.eventually[k].plan().is_none() {
                continue;
            }
            let h = self.eventually_row(k, &mut report.events);
            report.terminal_h.push((self.eventually[k].part, h));
            self.always_rows(RowSource::Eventually(k), &mut report.events);
        }
        if report.brake {
            self.always_rows(RowSource::Brake, &mut report.events);
        }
        report.rows = self.rows.qp.rows();
        report.qp = self.rows.qp.solve(u_ref, &self.bounds, u);
        if report.qp != QpStatus::Solved {
            report.events.qp_infeasible += 1;
            match self.settings.construction {
                Construction::Paper => self.fallback_input(plant, t, x, u_ref, u),
                Construction::Task => self.prioritised_fallback(plant, t, x, u_ref, u, report),
            }
            // The fallback may have added the braking backup's rows.
            report.rows = self.rows.qp.rows();
        }
        self.bounds.clamp(u);
        if let Some(supervisor) = &mut self.supervisor {
            let action = supervisor.supervise(&PlantRef(plant), t, x, u);
            let events = &mut report.events;
            match action {
                Action::Replanned => events.supervisor_replanned += 1,
                Action::Blended(_) => events.supervisor_blended += 1,
                Action::PlanInput => events.supervisor_plan_input += 1,
                Action::NoPlan => events.supervisor_no_plan += 1,
                Action::Idle | Action::Kept => {}
            }
            report.supervisor = Some(action);
        }
        report.filter_time = after_backups.elapsed();
    }

    /// The task-level hand-off: an unreached Eventually part whose backup has not started yet starts
    /// it now when every Eventually part with an earlier deadline is reached or past its deadline
    /// (so the next part's backup starts as soon as the previous part is reached, rather than
    /// letting the reference carry the robot away until `a − lead`; its terminal time is then
    /// `max(t + T, a)`, [`crate::backup::Schedule::backup_horizon`]).
    fn hand_off(&mut self, t: f64) {
        for k in 0..self.eventually.len() {
            let b = &self.eventually[k];
            if self.satisfied[b.part] || b.schedule.start <= t || t > b.schedule.b {
                continue;
            }
            if self.previous_done(b.schedule.b, t) {
                self.eventually[k].start_early(t);
            }
        }
    }

    /// Marks Eventually parts whose target holds now, inside their window.
    fn update_reached(&mut self, t: f64, x: &[f64]) {
        for (i, part) in self.task.parts().iter().enumerate() {
            if part.op == Temporal::Eventually && part.in_window(t) && part.formula.value(x) >= 0.0
            {
                self.satisfied[i] = true;
            }
        }
    }

    /// Adds (21a) for backup `k`; returns `h_ψ(x_K)`.
    fn eventually_row(&mut self, k: usize, events: &mut FallbackCounts) -> f64 {
        let backup = &self.eventually[k];
        let plan = backup.plan().expect("checked by the caller");
        let rows = &mut self.rows;
        let h = backup.target().smooth_value(
            plan.terminal(),
            self.settings.kappa,
            &mut rows.grad,
            &mut rows.scratch,
        );
        if !h.is_finite() {
            return h; // ψ = True: nothing to reach, no row.
        }
        let stages = plan.stages();
        let motion = node_motion(plan, stages);
        let alpha = self.settings.gamma_eventually * h;
        rows.push_node(
            &plan.sensitivities[stages],
            motion,
            alpha,
            RowKind::Eventually(backup.part),
            events,
        );
        h
    }

    /// Adds (21b) along the plan of `source`.
    fn always_rows(&mut self, source: RowSource, events: &mut FallbackCounts) {
        let (plan, part) = match source {
            RowSource::Brake => (self.brake.plan(), None),
            RowSource::Eventually(k) => {
                let b = &self.eventually[k];
                (b.plan().expect("checked by the caller"), Some(b.part))
            }
        };
        let last = match self.settings.always_rows {
            AlwaysRows::AllStages => plan.stages(),
            AlwaysRows::StageZero => 0,
        };
        let rows = &mut self.rows;
        for node in 0..=last {
            if !plan.is_distinct_node(node) {
                continue; // it repeats the terminal node
            }
            let (from, to) = (plan.node_time(node.saturating_sub(1)), plan.node_time(node));
            let Some(h) = self
                .always
                .value_grad_during(plan.state(node), from, to, &mut rows.grad)
            else {
                continue;
            };
            rows.push_node(
                &plan.sensitivities[node],
                node_motion(plan, node),
                self.always.alpha(h),
                RowKind::Always { part, node },
                events,
            );
        }
    }

    /// The prioritised fallback of the task-level construction (docs/method.md, "Fallbacks"): the
    /// Always rows of every backup hard and the Eventually rows relaxed with the least violation;
    /// else the Always rows of one backup (the running Eventually backups' by deadline, then the
    /// braking backup's, computed now if it was not); else the braking input. Counts which held.
    fn prioritised_fallback<P: Plant + ?Sized>(
        &mut self,
        plant: &P,
        t: f64,
        x: &[f64],
        u_ref: &[f64],
        u: &mut [f64],
        report: &mut StepReport,
    ) {
        let mut order: smallvec::SmallVec<[(f64, usize); 8]> = self
            .eventually
            .iter()
            .filter(|b| self.is_running(b, t) && b.plan().is_some())
            .map(|b| (b.schedule.b, b.part))
            .collect();
        order.sort_by(|a, b| a.0.total_cmp(&b.0));
        let qp = &mut self.rows.qp;
        let all_always = |k: RowKind| matches!(k, RowKind::Always { .. });
        if qp.solve_relaxed(u_ref, &self.bounds, u, all_always) == QpStatus::Solved {
            report.events.reach_relaxed += 1;
            return;
        }
        for &(_, part) in &order {
            let own = |k: RowKind| matches!(k, RowKind::Always { part: Some(p), .. } if p == part);
            if qp.solve_relaxed(u_ref, &self.bounds, u, own) == QpStatus::Solved {
                report.events.safety_reduced += 1;
                return;
            }
        }
        if plant.braking().is_some() && !self.always.parts().is_empty() {
            if !report.brake {
                self.brake.compute(plant, x, t, &self.bounds);
                report.brake = true;
                self.always_rows(RowSource::Brake, &mut report.events);
            }
            let brake = |k: RowKind| matches!(k, RowKind::Always { part: None, .. });
            if self.rows.qp.solve_relaxed(u_ref, &self.bounds, u, brake) == QpStatus::Solved {
                report.events.safety_reduced += 1;
                return;
            }
        }
        report.events.brake_input += 1;
        let mut jac = DMatrix::zeros(u.len(), x.len());
        match plant.braking().filter(|_| !self.always.parts().is_empty()) {
            Some(brake) => {
                brake.braking_input(x, &self.bounds.lower, &self.bounds.upper, u, &mut jac)
            }
            None => u.copy_from_slice(u_ref),
        }
    }

    /// The fallback input of the paper's construction (docs/method.md): `π_0` of the running Eventually backup with the earliest
    /// deadline, else of the braking backup, else `u_ref`; clamped to `U` by the caller.
    fn fallback_input<P: Plant + ?Sized>(
        &mut self,
        plant: &P,
        t: f64,
        x: &[f64],
        u_ref: &[f64],
        u: &mut [f64],
    ) {
        let urgent = self
            .eventually
            .iter()
            .filter(|b| self.is_running(b, t))
            .filter_map(|b| b.plan().map(|p| (b.schedule.b, p)))
            .min_by(|a, b| a.0.total_cmp(&b.0));
        if let Some((_, plan)) = urgent {
            u.copy_from_slice(plan.input(0));
            return;
        }
        let mut jac = DMatrix::zeros(u.len(), x.len());
        match plant.braking().filter(|_| !self.always.parts().is_empty()) {
            Some(brake) => {
                brake.braking_input(x, &self.bounds.lower, &self.bounds.upper, u, &mut jac)
            }
            None => u.copy_from_slice(u_ref),
        }
    }
}

/// How node `k` of `plan` moves with time.
fn node_motion(plan: &BackupPlan, k: usize) -> NodeMotion<'_> {
    match (plan.contracting, plan.grid.aligned) {
        (false, _) => NodeMotion::Riding,
        (true, true) if k == 0 => NodeMotion::Riding,
        (true, true) => NodeMotion::Aligned(plan.input(0)),
        (true, false) => NodeMotion::Uniform(plan.stage_sensitivity(k), plan.stages()),
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
