//! The MPC backup of one Eventually part (17), (19), DESIGN §3, solved by sequential convex
//! programming with Clarabel.
//!
//! Decision variables: `π_0..π_{K−1}`, `x_1..x_K` and epigraph variables `s_1..s_K` with
//! `s_k ≤ h_μ(x_k)` for every predicate `μ` of `ψ_i` (so `s_k ≤ min_μ h_μ(x_k)`, the exact robustness).
//!
//! ```text
//! maximize   β_K s_K + Σ_{k=1}^{K−1} β_k s_k                                  (17a)
//! s.t.       x_{k+1} = F_Δ(x̄_k, π̄_k) + A_k (x_k − x̄_k) + B_k (π_k − π̄_k)    (17b), exact if linear
//!            π_k ∈ U                                                          (17c)
//!            x_0 = x(t)                                                       (17d)
//!            h_μ(x_K) ≥ m_F for every μ ∈ ψ_i                                 (17e)
//!            h_μ(x_{k+1}) − m_G ≥ (1 − γ_G Δ)(h_μ(x_k) − m_G)  for μ of parts active at t+kΔ, t+(k+1)Δ
//!            h_μ(x_k) ≥ m_G                                  at the node where a part switches on (19b)
//! ```
//!
//! The margins `m = ln(L)/κ` (`L` the number of predicates conjoined, 0 for one predicate) make the
//! per-predicate constraints imply the smooth-minimum constraints the filter uses, since the smooth
//! minimum of `L` values is at least their minimum minus `ln(L)/κ`. Predicates are modelled as in
//! [`conic`](super::conic): concave ones exactly, convex ones (obstacles) linearized around the
//! previous plan, so each iterate is feasible for the true constraints.
//!
//! The number of stages `K` is fixed and the stage length is `Δ = H(t)/K`, which keeps the problem's
//! structure fixed as the horizon contracts.

use super::conic::{quiet_settings, Affine, ConicProgram, NodeState, PredicateTerm};
use super::{BackupPlan, Schedule};
use crate::barrier::AlwaysSet;
use crate::dynamics::Plant;
use crate::sensitivity::RolloutWork;
use crate::settings::{InputBounds, Settings};
use crate::spec::StateFormula;
use nalgebra::DMatrix;

/// Weight of the small quadratic regularization on inputs and epigraph variables, which makes the
/// optimal plan unique and keeps successive plans from jumping between equal-cost solutions.
const REGULARIZATION: f64 = 1e-4;

/// Horizons shorter than this are treated as expired.
const MIN_HORIZON: f64 = 1e-6;

/// What one backup solve did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MpcStatus {
    /// Solved; the SCP converged after `iterations` convex solves.
    Solved {
        /// Convex subproblems solved.
        iterations: usize,
    },
    /// The SCP hit its iteration limit; the last iterate, which satisfies the true constraints, is
    /// used. Counted as an event.
    NotConverged {
        /// Convex subproblems solved.
        iterations: usize,
    },
    /// The convex subproblem was infeasible or failed: the previous plan, shifted by one step, is used
    /// (DESIGN §5). Counted as a fallback.
    ShiftedPrevious,
    /// Infeasible with no previous plan to fall back on (e.g. at the backup's first step).
    Infeasible,
    /// The horizon has contracted to zero (`t = b`).
    Expired,
}

impl MpcStatus {
    /// Whether a plan is available after this solve.
    pub fn has_plan(&self) -> bool {
        matches!(
            self,
            Self::Solved { .. } | Self::NotConverged { .. } | Self::ShiftedPrevious
        )
    }

    /// A short name for files.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Solved { .. } => "solved",
            Self::NotConverged { .. } => "not_converged",
            Self::ShiftedPrevious => "shifted_previous",
            Self::Infeasible => "infeasible",
            Self::Expired => "expired",
        }
    }
}

/// The MPC backup of one Eventually part, with its buffers and previous plan.
#[derive(Debug)]
pub struct MpcBackup {
    /// Index of the part in the task.
    pub part: usize,
    /// When it runs.
    pub schedule: Schedule,
    target: StateFormula,
    settings: Settings,
    program: ConicProgram,
    plan: BackupPlan,
    iterate: BackupPlan,
    candidate: BackupPlan,
    has_plan: bool,
    work: RolloutWork,
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    next: Vec<f64>,
}

impl MpcBackup {
    /// The backup of part `part` (`F[a,b] ψ`) with the given lead.
    pub fn new(
        part: usize,
        target: StateFormula,
        schedule: Schedule,
        settings: &Settings,
        n: usize,
        m: usize,
    ) -> Self {
        let k = settings.stages;
        MpcBackup {
            part,
            schedule,
            target,
            settings: settings.clone(),
            program: ConicProgram::default(),
            plan: BackupPlan::new(n, m, k),
            iterate: BackupPlan::new(n, m, k),
            candidate: BackupPlan::new(n, m, k),
            has_plan: false,
            work: RolloutWork::new(n, m),
            a: DMatrix::zeros(n, n),
            b: DMatrix::zeros(n, m),
            next: vec![0.0; n],
        }
    }

    /// The target formula `ψ_i`.
    pub fn target(&self) -> &StateFormula {
        &self.target
    }

    /// The current plan, if any.
    pub fn plan(&self) -> Option<&BackupPlan> {
        self.has_plan.then_some(&self.plan)
    }

    /// Forgets the previous plan.
    pub fn reset(&mut self) {
        self.has_plan = false;
    }

    /// Solves the backup from state `x` at time `t`.
    pub fn solve<P: Plant + ?Sized>(
        &mut self,
        plant: &P,
        x: &[f64],
        t: f64,
        always: &AlwaysSet,
        bounds: &InputBounds,
    ) -> MpcStatus {
        let horizon = self.schedule.backup_horizon(t);
        if horizon < MIN_HORIZON {
            self.has_plan = false;
            return MpcStatus::Expired;
        }
        let dt = horizon / self.settings.stages as f64;
        let warm = self.has_plan;
        self.initial_guess(plant, x, t, dt, bounds, warm);
        let (mut solved, mut converged) = self.iterate_scp(plant, x, t, dt, always, bounds, !warm);
        if solved == 0 && warm {
            // The warm start's linearization may cut off every plan: retry from a cold start, keeping
            // the shifted previous plan aside as the fallback.
            std::mem::swap(&mut self.plan, &mut self.iterate);
            self.initial_guess(plant, x, t, dt, bounds, false);
            (solved, converged) = self.iterate_scp(plant, x, t, dt, always, bounds, true);
            if solved == 0 {
                std::mem::swap(&mut self.plan, &mut self.iterate);
            }
        }
        let had_plan = self.has_plan;
        std::mem::swap(&mut self.plan, &mut self.iterate);
        match (solved, converged, had_plan) {
            (0, _, true) => MpcStatus::ShiftedPrevious, // the plan is the shifted previous one
            (0, _, false) => {
                self.has_plan = false;
                MpcStatus::Infeasible
            }
            (it, true, _) => {
                self.has_plan = true;
                MpcStatus::Solved { iterations: it }
            }
            (it, false, _) => {
                self.has_plan = true;
                MpcStatus::NotConverged { iterations: it }
            }
        }
    }

    /// Sequential convex iterations from `self.iterate`; returns (solves that succeeded, converged).
    /// A cold start first solves with the linearized (convex-predicate) Always constraints left out,
    /// so that a far-away initial guess does not cut off the target; that relaxed solve only gives
    /// the next linearization point and never counts as a plan.
    #[allow(clippy::too_many_arguments)]
    fn iterate_scp<P: Plant + ?Sized>(
        &mut self,
        plant: &P,
        x: &[f64],
        t: f64,
        dt: f64,
        always: &AlwaysSet,
        bounds: &InputBounds,
        cold: bool,
    ) -> (usize, bool) {
        if cold && self.convex_step(plant, x, t, dt, always, bounds, true) {
            std::mem::swap(&mut self.iterate, &mut self.candidate);
        }
        let mut solved = 0;
        for _ in 0..self.settings.scp_iterations {
            if !self.convex_step(plant, x, t, dt, always, bounds, false) {
                return (solved, false);
            }
            solved += 1;
            let moved = self
                .candidate
                .inputs
                .iter()
                .zip(&self.iterate.inputs)
                .fold(0.0_f64, |acc, (a, b)| acc.max((a - b).abs()));
            std::mem::swap(&mut self.iterate, &mut self.candidate);
            if moved < self.settings.scp_tolerance {
                return (solved, true);
            }
        }
        (solved, false)
    }

    /// The SCP's first linearization point: the previous plan shifted, or inputs at the centre of
    /// the input box clamped to zero where zero is admissible.
    fn initial_guess<P: Plant + ?Sized>(
        &mut self,
        plant: &P,
        x: &[f64],
        t: f64,
        dt: f64,
        bounds: &InputBounds,
        warm: bool,
    ) {
        if warm {
            self.iterate
                .shift_from(&self.plan, plant, x, t, dt, &mut self.work);
        } else {
            let m = bounds.lower.len();
            for (k, u) in self.iterate.inputs.iter_mut().enumerate() {
                let j = k % m;
                *u = 0.0_f64.clamp(bounds.lower[j], bounds.upper[j]);
            }
            self.iterate.start_time = t;
            self.iterate.rollout(plant, x, dt, &mut self.work);
        }
    }

    /// One convex subproblem around `self.iterate`; on success the new iterate is in `self.candidate`.
    #[allow(clippy::too_many_arguments)]
    fn convex_step<P: Plant + ?Sized>(
        &mut self,
        plant: &P,
        x: &[f64],
        t: f64,
        dt: f64,
        always: &AlwaysSet,
        bounds: &InputBounds,
        relax: bool,
    ) -> bool {
        self.build(plant, x, t, dt, always, bounds, relax);
        let sol = self.program.solve(quiet_settings());
        if !sol.is_solved() || sol.z.iter().any(|v| !v.is_finite()) {
            return false;
        }
        let km = self.iterate.inputs.len();
        self.candidate.inputs.copy_from_slice(&sol.z[..km]);
        let m = bounds.lower.len();
        for stage in self.candidate.inputs.chunks_mut(m) {
            bounds.clamp(stage);
        }
        self.candidate.start_time = t;
        self.candidate.rollout(plant, x, dt, &mut self.work);
        true
    }

    /// Builds the convex subproblem around `self.iterate`; `relax` leaves out Always constraints
    /// that would be linearized.
    #[allow(clippy::too_many_arguments)]
    fn build<P: Plant + ?Sized>(
        &mut self,
        plant: &P,
        x: &[f64],
        t: f64,
        dt: f64,
        always: &AlwaysSet,
        bounds: &InputBounds,
        relax: bool,
    ) {
        let (n, m, k_stages) = (plant.state_dim(), plant.input_dim(), self.settings.stages);
        let off_x = k_stages * m;
        let off_s = off_x + k_stages * n;
        let n_var = off_s + k_stages;
        let lin = &self.iterate;
        let prog = &mut self.program;
        prog.reset(n_var, n);
        let node = |k: usize| {
            if k == 0 {
                NodeState::Fixed(x)
            } else {
                NodeState::Variables(off_x + (k - 1) * n)
            }
        };
        // Objective (17a) with a small regularization.
        for k in 1..=k_stages {
            let beta = if k == k_stages {
                self.settings.beta_terminal
            } else {
                self.settings.beta_stage
            };
            prog.add_linear_cost(off_s + k - 1, -beta);
            prog.add_quadratic_cost(off_s + k - 1, REGULARIZATION);
        }
        for i in 0..off_x {
            prog.add_quadratic_cost(i, REGULARIZATION);
        }
        // Dynamics (17b), linearized around the iterate (exact for linear plants).
        for k in 0..k_stages {
            let (xb, ub) = (lin.state(k), lin.input(k));
            plant.step(xb, ub, dt, &mut self.next);
            plant.step_jacobians(xb, ub, dt, &mut self.a, &mut self.b);
            for i in 0..n {
                let mut e = node(k + 1).component(i);
                let mut c = self.next[i];
                for (j, xbj) in xb.iter().enumerate() {
                    c -= self.a[(i, j)] * xbj;
                    e.add_scaled(&node(k).component(j), -self.a[(i, j)]);
                }
                for (j, ubj) in ub.iter().enumerate() {
                    c -= self.b[(i, j)] * ubj;
                    e.terms.push((k * m + j, -self.b[(i, j)]));
                }
                e.constant -= c;
                prog.equal_zero(e);
            }
        }
        // Input bounds (17c).
        for k in 0..k_stages {
            for j in 0..m {
                let u = Affine {
                    terms: vec![(k * m + j, 1.0)],
                    constant: 0.0,
                };
                let mut lo = u.clone();
                lo.constant -= bounds.lower[j];
                prog.non_negative(lo);
                let mut hi = Affine::scaled(&u, -1.0);
                hi.constant += bounds.upper[j];
                prog.non_negative(hi);
            }
        }
        // Robustness epigraph s_k ≤ h_μ(x_k) and the terminal reach constraint (17e).
        let literals = self.target.literals();
        let margin_f = margin(literals.len(), self.settings.kappa);
        for k in 1..=k_stages {
            for mu in literals {
                let term = PredicateTerm {
                    predicate: mu,
                    coef: 1.0,
                    node: node(k),
                    linearize_at: lin.state(k),
                };
                let rest = Affine {
                    terms: vec![(off_s + k - 1, -1.0)],
                    constant: 0.0,
                };
                prog.predicate_constraint(&[term], rest);
            }
        }
        for mu in literals {
            let term = PredicateTerm {
                predicate: mu,
                coef: 1.0,
                node: node(k_stages),
                linearize_at: lin.state(k_stages),
            };
            let m = margin_f + mu.smoothing_margin(self.settings.kappa);
            prog.predicate_constraint(&[term], Affine::constant(-m));
        }
        // Always parts along the horizon in discrete CBF form (19b), DESIGN §2–3.
        let rho = (1.0 - self.settings.gamma_always * dt).max(0.0);
        let margin_g = margin(always.literal_count(), self.settings.kappa);
        for part in always.parts() {
            for k in 1..=k_stages {
                // Node k carries the part when its window meets the stage [t_{k−1}, t_k].
                let stage = |k: usize| (t + k.saturating_sub(1) as f64 * dt, t + k as f64 * dt);
                let (lo, hi) = stage(k);
                if !part.overlaps(lo, hi) {
                    continue;
                }
                let (plo, phi) = stage(k - 1);
                let chained = part.overlaps(plo, phi);
                for mu in part.formula.literals() {
                    let now = PredicateTerm {
                        predicate: mu,
                        coef: 1.0,
                        node: node(k),
                        linearize_at: lin.state(k),
                    };
                    if chained {
                        let before = PredicateTerm {
                            predicate: mu,
                            coef: -rho,
                            node: node(k - 1),
                            linearize_at: lin.state(k - 1),
                        };
                        let terms = [now, before];
                        if !(relax && ConicProgram::has_linearized_term(&terms)) {
                            prog.predicate_constraint(
                                &terms,
                                Affine::constant(
                                    -(margin_g + mu.smoothing_margin(self.settings.kappa))
                                        * (1.0 - rho),
                                ),
                            );
                        }
                    } else if !(relax && ConicProgram::has_linearized_term(&[now])) {
                        let m = margin_g + mu.smoothing_margin(self.settings.kappa);
                        prog.predicate_constraint(&[now], Affine::constant(-m));
                    }
                }
            }
        }
    }
}

/// `ln(L)/κ` for `L > 1` conjoined predicates, else 0.
pub(crate) fn margin(literals: usize, kappa: f64) -> f64 {
    if literals > 1 {
        (literals as f64).ln() / kappa
    } else {
        0.0
    }
}
