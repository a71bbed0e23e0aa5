//! Controller settings: every constant the paper leaves open, with documented defaults.

use crate::solver::{ConicSolver, QpSolver};
use clarabel::solver::DefaultSettings;
use nalgebra::DMatrix;

/// Errors in settings or input bounds.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct SettingsError {
    /// The offending setting, by its scenario-file name.
    pub field: String,
    /// What is wrong.
    pub message: String,
}

fn err(field: &str, message: impl Into<String>) -> SettingsError {
    SettingsError {
        field: field.to_string(),
        message: message.into(),
    }
}

/// Which stages of each backup trajectory carry an Always row (21b) in the filter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AlwaysRows {
    /// Every node `k = 0..K` of every backup (the default; see docs/method.md).
    #[default]
    AllStages,
    /// Only `k = 0`, the paper's Remark 4.
    StageZero,
}

/// Which construction the filter uses (`controller.construction`; docs/method.md, "Task-level
/// construction").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Construction {
    /// The task-level construction (the default): prioritised fallbacks (Always rows before
    /// Eventually rows before the reference, the braking backup last), a contraction grid at fixed
    /// absolute times, the Eventually backups one at a time by deadline with the next started as
    /// soon as the previous part is reached, and the Always margin
    /// ([`Settings::always_margin`]).
    #[default]
    Task,
    /// The paper's literal construction: `K` stages of `H(t)/K`, each backup from `a − lead`, and on
    /// an infeasible QP the first input of the backup with the earliest deadline.
    Paper,
}

/// Whether the remaining-task supervisor checks the filter's input (`controller.supervisor`;
/// docs/method.md, "Remaining-task supervisor").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SupervisorMode {
    /// A certified plan of the whole remaining task is kept and every input is checked against it
    /// ([`crate::supervisor::Supervisor`]); the default.
    #[default]
    Plan,
    /// No supervisor: the filter's input is applied as the construction computes it.
    None,
}

impl SupervisorMode {
    /// The name in scenario files.
    pub fn name(&self) -> &'static str {
        match self {
            SupervisorMode::Plan => "plan",
            SupervisorMode::None => "none",
        }
    }
}

impl Construction {
    /// The name in scenario files.
    pub fn name(&self) -> &'static str {
        match self {
            Construction::Task => "task",
            Construction::Paper => "paper",
        }
    }
}

/// The box `U = [lower, upper]` of admissible inputs.
#[derive(Debug, Clone, PartialEq)]
pub struct InputBounds {
    /// Lower bounds, one per input.
    pub lower: Vec<f64>,
    /// Upper bounds, one per input.
    pub upper: Vec<f64>,
}

impl InputBounds {
    /// Symmetric bounds `|uᵢ| ≤ limit`.
    pub fn symmetric(m: usize, limit: f64) -> Self {
        InputBounds {
            lower: vec![-limit; m],
            upper: vec![limit; m],
        }
    }

    /// Checks lengths against `m` and that `lower < upper`, finite.
    pub fn validate(&self, m: usize) -> Result<(), SettingsError> {
        if self.lower.len() != m {
            return Err(err(
                "input.lower",
                format!("has {} entries, the model has {m} inputs", self.lower.len()),
            ));
        }
        if self.upper.len() != m {
            return Err(err(
                "input.upper",
                format!("has {} entries, the model has {m} inputs", self.upper.len()),
            ));
        }
        for (i, (l, u)) in self.lower.iter().zip(&self.upper).enumerate() {
            let number = crate::messages::number;
            let k = i + 1;
            if !l.is_finite() {
                return Err(err(
                    "input.lower",
                    format!("entry {k} (input {k}) must be finite, got {}", number(*l)),
                ));
            }
            if !u.is_finite() {
                return Err(err(
                    "input.upper",
                    format!("entry {k} (input {k}) must be finite, got {}", number(*u)),
                ));
            }
            if l >= u {
                return Err(err(
                    "input.lower",
                    format!(
                        "entry {k} (input {k}) is {} but input.upper's is {}: each lower bound must be < its upper bound",
                        number(*l),
                        number(*u)
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Clamps `u` into the box.
    pub fn clamp(&self, u: &mut [f64]) {
        for ((ui, l), h) in u.iter_mut().zip(&self.lower).zip(&self.upper) {
            *ui = ui.clamp(*l, *h);
        }
    }
}

/// The solvers of one filter and their options (`[controller.solver]`). The defaults are the
/// solvers and tolerances every figure in BENCHMARKS.md was measured with.
#[derive(Debug, Clone, PartialEq)]
pub struct SolverSettings {
    /// The MPC backups' conic solver (default the structured interior point,
    /// [`ConicSolver::Ipm`], which hands a solve it cannot decide to Clarabel).
    pub conic: ConicSolver,
    /// The filter QP's solver (default the dense active-set solver, [`QpSolver::ActiveSet`]).
    pub qp: QpSolver,
    /// Whether the structured solver polishes its solutions on their active rows and cones
    /// (default true; see docs/method.md).
    pub polish: bool,
    /// Whether the structured solver starts each of an MPC backup's subproblems from the previous
    /// solution of the same structure (default true).
    pub warm_start: bool,
    /// Feasibility and duality-gap tolerance (absolute and relative) of the MPC's conic solves,
    /// either solver (default 1e-9: Clarabel's default 1e-8 left each solver ≈ 1e-6 from the
    /// converged closed loop, BENCHMARKS.md).
    pub tolerance: f64,
    /// Iteration limit of the MPC's conic solves (default 100).
    pub max_iterations: u32,
    /// Feasibility and duality-gap tolerance of the filter QP when Clarabel solves it (default
    /// 1e-8, Clarabel's own; the active-set solver is exact to rounding).
    pub qp_tolerance: f64,
}

impl Default for SolverSettings {
    fn default() -> Self {
        SolverSettings {
            conic: ConicSolver::Ipm,
            qp: QpSolver::ActiveSet,
            polish: true,
            warm_start: true,
            tolerance: 1e-9,
            max_iterations: 100,
            qp_tolerance: 1e-8,
        }
    }
}

impl SolverSettings {
    /// Checks the tolerances (positive, finite, below 1) and the iteration limit (1 to 10,000).
    pub fn validate(&self) -> Result<(), SettingsError> {
        let tolerance = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 && v < 1.0 {
                Ok(())
            } else {
                Err(err(
                    name,
                    format!("must be in (0, 1), got {}", crate::messages::number(v)),
                ))
            }
        };
        tolerance("controller.solver.tolerance", self.tolerance)?;
        tolerance("controller.solver.qp_tolerance", self.qp_tolerance)?;
        if !(1..=10_000).contains(&self.max_iterations) {
            return Err(err(
                "controller.solver.max_iterations",
                format!("must be between 1 and 10000, got {}", self.max_iterations),
            ));
        }
        Ok(())
    }

    /// The settings of the MPC's conic solves (both solvers read them): quiet, the gap and
    /// feasibility tolerances [`SolverSettings::tolerance`], the iteration limit
    /// [`SolverSettings::max_iterations`], Clarabel's defaults otherwise.
    pub fn conic_settings(&self) -> DefaultSettings<f64> {
        DefaultSettings {
            verbose: false,
            max_iter: self.max_iterations,
            tol_gap_abs: self.tolerance,
            tol_gap_rel: self.tolerance,
            tol_feas: self.tolerance,
            ..DefaultSettings::default()
        }
    }

    /// Clarabel's settings for the filter QP: quiet, the gap and feasibility tolerances
    /// [`SolverSettings::qp_tolerance`], Clarabel's defaults otherwise.
    pub fn qp_settings(&self) -> DefaultSettings<f64> {
        DefaultSettings {
            verbose: false,
            tol_gap_abs: self.qp_tolerance,
            tol_gap_rel: self.qp_tolerance,
            tol_feas: self.qp_tolerance,
            ..DefaultSettings::default()
        }
    }
}

/// Settings of the safety filter and its backups. Defaults are those of `scenarios/paper.toml`.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// Control period `dt` in seconds (default 0.01).
    pub dt: f64,
    /// Backup horizon `T` in seconds (default 2).
    pub horizon: f64,
    /// MPC stages `K` (default 20); the stage length is `Δ = H(t)/K`.
    pub stages: usize,
    /// Terminal robustness weight `β_K` (default 100).
    pub beta_terminal: f64,
    /// Stage robustness weight `β_k`, `k < K` (default 1).
    pub beta_stage: f64,
    /// Class-K gain of the Eventually rows, `α(h) = γ_F h` (default 1).
    pub gamma_eventually: f64,
    /// Class-K gain of the Always rows and the MPC's discrete CBF, `α(h) = γ_G h` (default 5).
    pub gamma_always: f64,
    /// Smooth-minimum sharpness `κ` (default 10).
    pub kappa: f64,
    /// Filter weight `Q` (`m × m`, symmetric positive definite; default identity).
    pub q: DMatrix<f64>,
    /// Default lead: an Eventually part's backup starts at `t₀ = max(a − lead, 0)` (default 0.2 s).
    pub lead: f64,
    /// Which backup stages carry Always rows (default all).
    pub always_rows: AlwaysRows,
    /// Maximum sequential-convex iterations per backup solve (default 8).
    pub scp_iterations: usize,
    /// SCP stops when no input of the plan moves more than this (default 1e-3).
    pub scp_tolerance: f64,
    /// Horizon of the braking safety backup in seconds (default 2).
    pub brake_horizon: f64,
    /// Stages of the braking safety backup (default 20).
    pub brake_stages: usize,
    /// Keep the braking backup's rows at every step, not only when no Eventually backup has a plan
    /// (default false).
    pub brake_always: bool,
    /// Plant integration substeps per control period, also the monitor's sampling (default 10).
    pub substeps: usize,
    /// Eventually parts (1-based, as `bcbf check` numbers them) whose backup is the feedback
    /// backup instead of the MPC (default none); checked against the task by
    /// [`crate::backup::validate_feedback_parts`].
    pub feedback_parts: Vec<usize>,
    /// The solvers and their options (defaults: [`SolverSettings::default`]).
    pub solver: SolverSettings,
    /// The construction (default [`Construction::Task`]; [`Construction::Paper`] for comparison).
    pub construction: Construction,
    /// Margin on the Always set in the task-level construction: the backups and the filter keep
    /// `h_G ≥ always_margin` at their nodes instead of `h_G ≥ 0`, which covers the chords of the
    /// trajectory between nodes (default 0.05, in the units of the predicates' `h`; ignored by the
    /// paper's construction).
    pub always_margin: f64,
    /// The remaining-task supervisor (default [`SupervisorMode::Plan`]; scenario files default to
    /// `none` under the paper's construction).
    pub supervisor: SupervisorMode,
}

impl Settings {
    /// The defaults for an `m`-input plant.
    pub fn defaults(m: usize) -> Self {
        Settings {
            dt: 0.01,
            horizon: 2.0,
            stages: 20,
            beta_terminal: 100.0,
            beta_stage: 1.0,
            gamma_eventually: 1.0,
            gamma_always: 5.0,
            kappa: 10.0,
            q: DMatrix::identity(m, m),
            lead: 0.2,
            always_rows: AlwaysRows::AllStages,
            scp_iterations: 8,
            scp_tolerance: 1e-3,
            brake_horizon: 2.0,
            brake_stages: 20,
            brake_always: false,
            substeps: 10,
            feedback_parts: Vec::new(),
            solver: SolverSettings::default(),
            construction: Construction::Task,
            always_margin: 0.05,
            supervisor: SupervisorMode::Plan,
        }
    }

    /// Validates every field for an `m`-input plant.
    pub fn validate(&self, m: usize) -> Result<(), SettingsError> {
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(err(
                    name,
                    format!(
                        "must be positive and finite, got {}",
                        crate::messages::number(v)
                    ),
                ))
            }
        };
        let non_negative = |name: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(err(
                    name,
                    format!("must be ≥ 0 and finite, got {}", crate::messages::number(v)),
                ))
            }
        };
        positive("controller.dt", self.dt)?;
        positive("controller.horizon", self.horizon)?;
        positive("controller.beta_terminal", self.beta_terminal)?;
        non_negative("controller.beta_stage", self.beta_stage)?;
        positive("controller.gamma_eventually", self.gamma_eventually)?;
        positive("controller.gamma_always", self.gamma_always)?;
        positive("controller.kappa", self.kappa)?;
        non_negative("controller.lead", self.lead)?;
        non_negative("controller.always_margin", self.always_margin)?;
        positive("controller.scp_tolerance", self.scp_tolerance)?;
        positive("controller.brake_horizon", self.brake_horizon)?;
        let count = |name: &str, v: usize, lo: usize, hi: usize| {
            if (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(err(name, format!("must be between {lo} and {hi}, got {v}")))
            }
        };
        count("controller.stages", self.stages, 1, 1000)?;
        count("controller.brake_stages", self.brake_stages, 1, 1000)?;
        count("controller.scp_iterations", self.scp_iterations, 1, 100)?;
        count("sim.substeps", self.substeps, 1, 1000)?;
        if self.q.nrows() != m || self.q.ncols() != m {
            return Err(err(
                "controller.q",
                format!(
                    "must be {m} × {m}, got {} × {}",
                    self.q.nrows(),
                    self.q.ncols()
                ),
            ));
        }
        if self.q.iter().any(|v| !v.is_finite()) || (&self.q - self.q.transpose()).amax() > 1e-12 {
            return Err(err("controller.q", "must be finite and symmetric"));
        }
        if self.q.clone().cholesky().is_none() {
            return Err(err("controller.q", "must be positive definite"));
        }
        self.solver.validate()
    }
}
