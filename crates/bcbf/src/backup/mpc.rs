//! The MPC backup of one Eventually part (17), (19), docs/method.md, solved by sequential convex
//! programming, each convex subproblem a [`ConicProgram`] ([`crate::solver`]).
//!
//! Decision variables: `π_0..π_{K−1}`, `x_1..x_K` and epigraph variables `s_1..s_K` with
//! `s_k ≤ h_μ(x_k)` for every predicate `μ` of `ψ_i` (so `s_k ≤ min_μ h_μ(x_k)`, the exact robustness).
//! When `ψ_i` is one ball to be inside or one half-plane, `h_ψ` is concave with a diagonal Hessian
//! and the objective holds it directly (`β ‖q − c‖²` up to a constant, or a linear term), with no
//! epigraph variables or cones (so also without their regularization `½ 10⁻⁴ s_k²`): K cones fewer.
//!
//! ```text
//! maximize   β_K s_K + Σ_{k=1}^{K−1} β_k s_k                                  (17a)
//! s.t.       x_{k+1} = F_Δ(x̄_k, π̄_k) + A_k (x_k − x̄_k) + B_k (π_k − π̄_k)    (17b), exact if linear
//!            π_k ∈ U                                                          (17c)
//!            x_0 = x(t)                                                       (17d)
//!            h_ψ(x_K) ≥ 0                                                     (17e)
//!            h_G(x_{k+1}) ≥ (1 − γ_G Δ) h_G(x_k)   nodes k, k+1 carrying the same Always parts (19b)
//!            h_G(x_k) ≥ 0                          a node whose set of Always parts changed
//! ```
//!
//! `h_ψ` and `h_G` are the smooth values the filter uses, so that the MPC certifies exactly what the
//! filter's rows then keep. Where a constraint involves one ball or half-plane it is modelled as in
//! [`convex_model`]: the concave part exactly, the convex part (an obstacle) linearized around
//! the previous plan, a lower bound, so the iterate satisfies the true constraint. Conjunctions and
//! boxes are linearized around the previous plan. Every constraint with a linearized term carries a
//! penalized slack, and a plan is accepted only when all slacks vanish. When no plan reaches the
//! target, a recovery plan with the reach constraint softened and the horizon `b − t` is tried
//! (see [`BackupStatus::Recovery`]).
//!
//! The number of stages `K` is fixed, which keeps the problem's structure fixed as the horizon
//! contracts. The stage length is `Δ = H(t)/K` (the paper's construction, and the task-level one
//! before the contraction); in the task-level construction, while the horizon contracts to the
//! deadline, the nodes stay at fixed absolute times ([`Grid::aligned`]): the first stage shortens,
//! passed stages become zero-length stages at the end, whose nodes repeat the terminal state and
//! whose Always constraints are kept, vacuous, so that the structure does not change.

mod convex_model;

use super::attempts::{solve_with_fallbacks, Attempts, BackupStatus, PlanState, SolveInput};
use super::{BackupPlan, Grid, Schedule};
use crate::barrier::AlwaysSet;
use crate::dynamics::Plant;
use crate::sensitivity::RolloutWork;
use crate::settings::{Construction, InputBounds, Settings};
use crate::solver::{Affine, ConeMark, ConicProgram, SolveObserver};
use crate::spec::{Predicate, Shape, StateFormula};
use clarabel::solver::DefaultSettings;
use convex_model::{
    has_linearized_term, linear_model, ConvexModel, NodeComponent, NodeState, PredicateTerm,
};
use nalgebra::DMatrix;

/// Weight of the small quadratic regularization on inputs and epigraph variables, which makes the
/// optimal plan unique and keeps successive plans from jumping between equal-cost solutions.
const REGULARIZATION: f64 = 1e-4;

/// Weight of the proximal term on the inputs for nonlinear plants (per input², against the
/// robustness weights `β`).
const PROXIMAL_WEIGHT: f64 = 1.0;

/// Penalty per unit of slack on a linearized Always constraint (an exact L1 penalty: far above the
/// robustness weights, so slacks are zero whenever the linearized constraints can be met).
const SLACK_WEIGHT: f64 = 1e4;

/// Penalty per unit of terminal violation in a recovery plan: below [`SLACK_WEIGHT`], so that a
/// recovery plan gives up reach before it gives up the Always constraints.
const TERMINAL_SLACK_WEIGHT: f64 = 1e3;

/// How far below 0 the rolled-out plan's terminal `h_ψ` may be and still count as reaching.
const TERMINAL_TOLERANCE: f64 = 1e-6;

/// The first trust-region radius, as a fraction of each input's range (halved every iteration);
/// used for problems with expression predicates and for nonlinear plants, whose linearized
/// dynamics hold only near the previous plan.
const TRUST_START: f64 = 0.5;

/// Largest slack for which an iterate counts as satisfying its Always constraints.
const SLACK_TOLERANCE: f64 = 1e-7;

/// Nonlinear plants: a step whose model gap exceeds this is rejected and the trust region shrinks;
/// below a tenth of it the trust region grows back (up to [`TRUST_START`]).
const DEFECT_REJECT: f64 = 0.5;

/// Linear plants: the iterations also stop when the plan's objective (17a) changes by less than
/// this, relative. The programs have input bounds active with multipliers near zero (the last
/// stages' inputs move only the terminal state), which an unpolished interior-point solution
/// approaches only as its complementarity vanishes, so solutions within the solver's tolerances
/// can differ in the inputs by more than `scp_tolerance` while the plan's worth does not change (the
/// structured solver's polish removes most of that, not all: a polish that fails, and solves handed
/// to Clarabel, leave the interior point's solution); a step that still improves the plan changes it by
/// far more.
const LINEAR_SETTLE: f64 = 1e-6;

/// The constant that makes the Always constraint of a node after a zero-length stage (which
/// repeats the previous node) vacuous, in the units of the predicates' `h`.
const VACUOUS: f64 = 100.0;

/// Smallest margin, in the units of the constraint rows, for which a linearized constraint counts as
/// strictly inactive at a subproblem's solution (the certificate of [`MpcBackup::iterate_scp`]).
const INACTIVE_MARGIN: f64 = 1e-3;

/// One backup problem: the plant, the state `x` at time `t`, the stage lengths, the Always set
/// and the input bounds.
struct Problem<'a, P: ?Sized> {
    plant: &'a P,
    x: &'a [f64],
    t: f64,
    grid: Grid,
    always: &'a AlwaysSet,
    bounds: &'a InputBounds,
}

impl<P: ?Sized> Clone for Problem<'_, P> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<P: ?Sized> Copy for Problem<'_, P> {}

/// What one convex subproblem gave.
#[derive(Debug, Clone, Copy)]
struct Step {
    /// The largest slack of a softened constraint (`+∞` when the plan misses the target).
    slack: f64,
    /// The model gap: the largest difference between the subproblem's states and the candidate's
    /// rollout (zero for linear plants).
    defect: f64,
    /// Whether every linearized constraint is strictly inactive at the solution of a subproblem
    /// whose only approximations are those linearizations: the solution then solves the true
    /// (unlinearized) problem, and relinearizing would return it again.
    certified: bool,
}

/// What a run of sequential convex iterations achieved.
#[derive(Debug, Clone, Copy)]
struct ScpOutcome {
    solves: usize,
    feasible: bool,
    converged: bool,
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
    /// The predicates' convex models, which write the program's constraints.
    model: ConvexModel,
    /// The conic solvers' settings ([`crate::settings::SolverSettings::conic_settings`]), built
    /// once.
    conic_settings: DefaultSettings<f64>,
    /// The last subproblem's primal solution.
    solution: Vec<f64>,
    plan: BackupPlan,
    iterate: BackupPlan,
    candidate: BackupPlan,
    shifted: BackupPlan,
    slacks: Vec<usize>,
    /// The constraints of the current subproblem that hold a linearized convex term (each a
    /// restriction of the true constraint), as spans of the program's cones.
    linearized: Vec<(ConeMark, ConeMark)>,
    set: Vec<usize>,
    prev_set: Vec<usize>,
    grad: Vec<f64>,
    scratch: Vec<f64>,
    state: PlanState,
    soft_terminal: bool,
    relax: bool,
    trust: f64,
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
            program: {
                let mut program = ConicProgram::default();
                program.configure(&settings.solver);
                program
            },
            model: ConvexModel::new(n),
            conic_settings: settings.solver.conic_settings(),
            solution: Vec::new(),
            plan: BackupPlan::new(n, m, k),
            iterate: BackupPlan::new(n, m, k),
            candidate: BackupPlan::new(n, m, k),
            shifted: BackupPlan::new(n, m, k),
            slacks: Vec::new(),
            linearized: Vec::new(),
            set: Vec::new(),
            prev_set: Vec::new(),
            grad: vec![0.0; n],
            scratch: vec![0.0; n],
            state: PlanState::default(),
            soft_terminal: false,
            relax: false,
            trust: f64::INFINITY,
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
        self.state.has_plan.then_some(&self.plan)
    }

    /// The convex program of the last subproblem, with its solver's counters
    /// ([`ConicProgram::counters`]).
    pub fn program(&self) -> &ConicProgram {
        &self.program
    }

    /// Installs `observer` on the convex program: it sees each subproblem before it is solved.
    pub fn set_solve_observer(&mut self, observer: Box<dyn SolveObserver>) {
        self.program.set_observer(Some(observer));
    }

    /// Forgets the previous plan.
    pub fn reset(&mut self) {
        self.state = PlanState::default();
    }

    /// Solves the backup from state `x` at time `t`, with the fallbacks every Eventually backup
    /// shares (`backup/attempts.rs`, [`BackupStatus`]).
    pub fn solve<P: Plant + ?Sized>(
        &mut self,
        plant: &P,
        x: &[f64],
        t: f64,
        always: &AlwaysSet,
        bounds: &InputBounds,
    ) -> BackupStatus {
        let input = SolveInput {
            plant,
            x,
            t,
            always,
            bounds,
        };
        solve_with_fallbacks(self, &input)
    }

    /// Sequential convex iterations from `self.iterate`, which ends as the last iterate. Linearized
    /// Always constraints carry penalized slacks, so a subproblem is infeasible only when the hard
    /// constraints (dynamics, bounds, terminal reach) are; an iterate counts as feasible when its
    /// slacks vanish, and then (convex–concave procedure) it satisfies the true constraints.
    fn iterate_scp<P: Plant + ?Sized>(&mut self, p: &Problem<'_, P>) -> ScpOutcome {
        let mut outcome = ScpOutcome {
            solves: 0,
            feasible: false,
            converged: false,
        };
        let nonlinear = !p.plant.is_linear();
        self.trust = if self.has_unknown_curvature(p.always) || nonlinear {
            TRUST_START
        } else {
            f64::INFINITY
        };
        let range = p
            .bounds
            .lower
            .iter()
            .zip(&p.bounds.upper)
            .fold(0.0_f64, |acc, (l, u)| acc.max(u - l));
        let mut objective = self.plan_objective();
        // How much the plan's objective may still change when the iterations count as settled.
        let settle = if nonlinear {
            self.settings.scp_tolerance
        } else {
            LINEAR_SETTLE
        };
        for _ in 0..self.settings.scp_iterations {
            let Some(Step {
                slack,
                defect,
                certified,
            }) = self.convex_step(p)
            else {
                break;
            };
            outcome.solves += 1;
            let moved = self
                .candidate
                .inputs
                .iter()
                .zip(&self.iterate.inputs)
                .fold(0.0_f64, |acc, (a, b)| acc.max((a - b).abs()));
            if nonlinear {
                // Trust region by model fidelity: a step whose linearized dynamics drift from the
                // true rollout is rejected and retried in a smaller region; a faithful one is taken
                // and the region grows back.
                if defect > DEFECT_REJECT && moved >= self.settings.scp_tolerance {
                    self.trust = 0.5 * moved / range.max(f64::MIN_POSITIVE);
                    continue;
                }
                if defect < 0.1 * DEFECT_REJECT {
                    self.trust = (2.0 * self.trust).min(TRUST_START);
                }
            } else if self.trust.is_finite() {
                self.trust *= 0.5;
            }
            std::mem::swap(&mut self.iterate, &mut self.candidate);
            // For a nonlinear plant the subproblem's constraints held on its linearized states; the
            // plan is the true rollout, which must keep the Always set itself.
            let feasible = slack <= SLACK_TOLERANCE && (!nonlinear || self.rollout_keeps_always(p));
            if nonlinear && outcome.feasible && !feasible {
                // Never trade a feasible plan for an infeasible one: undo the step and retry in a
                // smaller region around the feasible plan.
                std::mem::swap(&mut self.iterate, &mut self.candidate);
                self.trust = 0.5 * moved / range.max(f64::MIN_POSITIVE);
                continue;
            }
            outcome.feasible = feasible;
            // The iterations also stop when the plan's true objective (17a) settles: for nonlinear
            // plants to `scp_tolerance` (iterations of a linearization converge only linearly, and
            // the last input changes then no longer change the plan's worth), for linear plants to
            // `LINEAR_SETTLE` (their inputs are determined only to the solver's noise).
            let settled = {
                let before = objective;
                objective = self.plan_objective();
                (objective - before).abs() <= settle * (1.0 + objective.abs())
            };
            // A certified solution solves the true problem, so the next iterate would be the same
            // plan: stop without the confirming solve.
            if moved < self.settings.scp_tolerance || settled || (certified && outcome.feasible) {
                outcome.converged = outcome.feasible;
                break;
            }
        }
        outcome
    }

    /// The objective (17a) of the rolled-out plan `self.iterate`, `β_K s_K + Σ β_k s_k` with `s_k`
    /// the target's smooth value at node `k`.
    fn plan_objective(&mut self) -> f64 {
        let k_stages = self.settings.stages;
        let kappa = self.settings.kappa;
        let plan = &self.iterate;
        (1..=k_stages)
            .map(|k| {
                let beta = if k == k_stages {
                    self.settings.beta_terminal
                } else {
                    self.settings.beta_stage
                };
                beta * self.target.smooth_value(
                    plan.state(k),
                    kappa,
                    &mut self.grad,
                    &mut self.scratch,
                )
            })
            .sum()
    }

    /// The stage lengths of a plan from `t` over `horizon`: `K` stages of `horizon / K`, or, in the
    /// task-level construction while the horizon contracts to the deadline `b`, the time-aligned
    /// grid whose nodes stay at `b − jΔ` ([`Grid::aligned`]), `Δ` the smallest whole number of
    /// control periods with `KΔ ≥ T`.
    fn grid_for(&self, t: f64, horizon: f64) -> Grid {
        let (k, big_t) = (self.settings.stages, self.settings.horizon);
        let to_deadline = (self.schedule.b - t - horizon).abs() < 1e-9;
        if self.settings.construction == Construction::Task
            && to_deadline
            && horizon <= big_t + 1e-9
        {
            // The nominal stage a whole number of control periods, so that the first stage is
            // never shorter than one (for a deadline on the control grid).
            let dt = self.settings.dt;
            let nominal = dt * (big_t / (k as f64 * dt) - 1e-9).ceil().max(1.0);
            Grid::aligned(horizon, nominal, k)
        } else {
            Grid::uniform(horizon / k as f64, k)
        }
    }

    /// Whether every node of the candidate's rollout (now `self.iterate`) with active Always parts
    /// has `h_G ≥ 0` (the smooth value, which is below the exact one).
    fn rollout_keeps_always<P: Plant + ?Sized>(&mut self, p: &Problem<'_, P>) -> bool {
        let k_stages = self.settings.stages;
        (1..=k_stages).all(|k| {
            let (lo, hi) = (p.t + p.grid.offset(k - 1), p.t + p.grid.offset(k));
            let xk = self.iterate.state(k);
            match p
                .always
                .value_grad_with(xk, lo, hi, &mut self.grad, &mut self.scratch)
            {
                Some(h) => h >= -TERMINAL_TOLERANCE,
                None => true,
            }
        })
    }

    /// Whether the target or an Always part holds an expression predicate, whose linearization has
    /// no curvature guarantee: then every iteration is confined to a shrinking trust region.
    fn has_unknown_curvature(&self, always: &AlwaysSet) -> bool {
        let expression = |mu: &Predicate| matches!(mu.shape(), Shape::Expression { .. });
        self.target.literals().iter().any(expression)
            || always
                .parts()
                .iter()
                .any(|part| part.formula.literals().iter().any(expression))
    }

    /// The cold start's linearization point: inputs at zero where zero is admissible (else the
    /// nearest bound), rolled out from `x`, then improved by one relaxed solve.
    fn cold_guess<P: Plant + ?Sized>(&mut self, p: &Problem<'_, P>) {
        let Problem {
            plant,
            x,
            t,
            grid,
            bounds,
            ..
        } = *p;
        let dt = grid.dt;
        let m = bounds.lower.len();
        let brake = plant.braking().filter(|_| !plant.is_linear());
        if let Some(brake) = brake {
            // Zero input can be far from any sensible motion (a quadrotor in free fall): start from
            // the braking policy's inputs along its own rollout instead.
            self.iterate.rollout_policy(
                plant,
                x,
                dt,
                |xk, u, jac| brake.braking_input(xk, &bounds.lower, &bounds.upper, u, jac),
                &mut self.work,
            );
        } else {
            for (k, u) in self.iterate.inputs.iter_mut().enumerate() {
                let j = k % m;
                *u = 0.0_f64.clamp(bounds.lower[j], bounds.upper[j]);
            }
        }
        self.iterate.start_time = t;
        self.iterate.rollout_grid(plant, x, grid, &mut self.work);
        // Linearizing an obstacle around this guess can wall the target off; a first solve without
        // the linearized Always constraints gives a better linearization point (never a plan).
        self.relax = true;
        if self.convex_step(p).is_some() {
            std::mem::swap(&mut self.iterate, &mut self.candidate);
        }
        self.relax = false;
    }

    /// One convex subproblem around `self.iterate`; on success the new iterate is in
    /// `self.candidate`, and the step's slack, model gap and certificate are returned.
    fn convex_step<P: Plant + ?Sized>(&mut self, p: &Problem<'_, P>) -> Option<Step> {
        let Problem {
            plant,
            x,
            t,
            grid,
            bounds,
            ..
        } = *p;
        let certifiable = self.build(p);
        let solved = self
            .program
            .solve_into(&self.conic_settings, &mut self.solution)
            .is_solved();
        let z = &self.solution;
        if !solved || z.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let km = self.iterate.inputs.len();
        self.candidate.inputs.copy_from_slice(&z[..km]);
        let m = bounds.lower.len();
        for stage in self.candidate.inputs.chunks_mut(m) {
            bounds.clamp(stage);
        }
        self.candidate.start_time = t;
        self.candidate.rollout_grid(plant, x, grid, &mut self.work);
        let slack = self.slacks.iter().map(|&i| z[i]).fold(0.0, f64::max);
        let n = plant.state_dim();
        let defect = z[km..km + self.candidate.stages() * n]
            .iter()
            .zip(&self.candidate.states[n..])
            .fold(0.0_f64, |acc, (a, b)| acc.max((a - b).abs()));
        // The rolled-out plan must truly reach the target (a linearized reach constraint can hold
        // while the true one does not); a recovery plan is exempt.
        let kappa = self.settings.kappa;
        let h = self.target.smooth_value(
            self.candidate.terminal(),
            kappa,
            &mut self.grad,
            &mut self.scratch,
        );
        let reaches = self.soft_terminal || h >= -TERMINAL_TOLERANCE;
        let certified = certifiable
            && self
                .linearized
                .iter()
                .all(|&(from, to)| self.program.min_margin(from, to, z) > INACTIVE_MARGIN);
        Some(Step {
            slack: if reaches { slack } else { f64::INFINITY },
            defect,
            certified,
        })
    }

    /// Builds the convex subproblem around `self.iterate`; returns whether its only approximations
    /// are the linearizations recorded in `self.linearized` (each a restriction of the true
    /// constraint), so that a solution at which they are all inactive solves the true problem.
    fn build<P: Plant + ?Sized>(&mut self, p: &Problem<'_, P>) -> bool {
        let Problem {
            plant,
            x,
            t,
            grid,
            always,
            bounds,
        } = *p;
        let (n, m, k_stages) = (plant.state_dim(), plant.input_dim(), self.settings.stages);
        let off_x = k_stages * m;
        let off_s = off_x + k_stages * n;
        // A target whose value is concave with a diagonal Hessian (one ball to be inside, one
        // half-plane) enters the objective directly; otherwise through epigraph variables s_k.
        let direct = direct_objective(self.target.literals());
        let n_var = if direct.is_some() {
            off_s
        } else {
            off_s + k_stages
        };
        let lin = &self.iterate;
        let prog = &mut self.program;
        let model = &mut self.model;
        prog.reset(n_var);
        self.slacks.clear();
        self.linearized.clear();
        // Linear dynamics are exact; a trust region means expression predicates, whose
        // linearizations are not restrictions; a relaxed solve leaves constraints out.
        let mut certifiable = plant.is_linear() && !self.trust.is_finite() && !self.relax;
        let slacks = &mut self.slacks;
        let linearized = &mut self.linearized;
        let relax = self.relax;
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
            match direct {
                // −β h(x_k) itself: β ‖q − c‖² (up to a constant) for a ball, −β h for a
                // half-plane.
                Some(mu) => {
                    let off = off_x + (k - 1) * n;
                    match mu.shape() {
                        Shape::Ball { center, .. } => {
                            for (&i, &c) in mu.indices().iter().zip(center) {
                                prog.add_quadratic_cost(off + i, 2.0 * beta);
                                prog.add_linear_cost(off + i, -2.0 * beta * c);
                            }
                        }
                        Shape::HalfPlane { normal, .. } => {
                            let sign = mu.side().sign();
                            for (&i, &a) in mu.indices().iter().zip(normal) {
                                prog.add_linear_cost(off + i, beta * sign * a);
                            }
                        }
                        Shape::Box { .. } | Shape::Expression { .. } => {
                            unreachable!("direct_objective takes balls and half-planes only")
                        }
                    }
                }
                None => {
                    prog.add_linear_cost(off_s + k - 1, -beta);
                    prog.add_quadratic_cost(off_s + k - 1, REGULARIZATION);
                }
            }
        }
        for i in 0..off_x {
            prog.add_quadratic_cost(i, REGULARIZATION);
        }
        if !plant.is_linear() {
            // Proximal term ½ w (π − π̄)² around the linearization point: the steps of a nonlinear
            // plan shrink as the iterates settle (it vanishes at a fixed point, so it does not move
            // the solution), where a pure trust region lets the inputs jump between its corners.
            for i in 0..off_x {
                prog.add_quadratic_cost(i, PROXIMAL_WEIGHT);
                prog.add_linear_cost(i, -PROXIMAL_WEIGHT * lin.inputs[i]);
            }
        }
        // Dynamics (17b), linearized around the iterate (exact for linear plants).
        let mut last_length = f64::NAN;
        for k in 0..k_stages {
            let (xb, ub) = (lin.state(k), lin.input(k));
            let length = grid.length(k);
            plant.step(xb, ub, length, &mut self.next);
            // A linear plant's Jacobians depend on the stage length only.
            if !plant.is_linear() || length != last_length {
                plant.step_jacobians(xb, ub, length, &mut self.a, &mut self.b);
                last_length = length;
            }
            for i in 0..n {
                let e = prog.new_equal_zero();
                e.add_component(node(k + 1), i, 1.0);
                let mut c = self.next[i];
                for (j, xbj) in xb.iter().enumerate() {
                    c -= self.a[(i, j)] * xbj;
                    e.add_component(node(k), j, -self.a[(i, j)]);
                }
                for (j, ubj) in ub.iter().enumerate() {
                    c -= self.b[(i, j)] * ubj;
                    e.terms.push((k * m + j, -self.b[(i, j)]));
                }
                e.constant -= c;
            }
        }
        // Input bounds (17c).
        for k in 0..k_stages {
            for j in 0..m {
                // u − lower ≥ 0 and upper − u ≥ 0.
                let u = k * m + j;
                let lo = prog.new_non_negative();
                lo.terms.push((u, 1.0));
                lo.constant -= bounds.lower[j];
                let hi = prog.new_non_negative();
                hi.terms.push((u, -1.0));
                hi.constant += bounds.upper[j];
                if self.trust.is_finite() {
                    // Trust region |π_kj − π̄_kj| ≤ trust · (upper − lower).
                    let radius = self.trust * (bounds.upper[j] - bounds.lower[j]);
                    let centre = lin.input(k)[j];
                    let below = prog.new_non_negative();
                    below.terms.push((u, 1.0));
                    below.constant += radius - centre;
                    let above = prog.new_non_negative();
                    above.terms.push((u, -1.0));
                    above.constant += radius + centre;
                }
            }
        }
        // Robustness epigraph s_k ≤ h_μ(x_k) and the terminal reach constraint (17e).
        let literals = self.target.literals();
        let epigraph_stages = if direct.is_some() { 0 } else { k_stages };
        for k in 1..=epigraph_stages {
            for mu in literals {
                let term = PredicateTerm {
                    predicate: mu,
                    coef: 1.0,
                    node: node(k),
                    linearize_at: lin.state(k),
                };
                let rest = Affine::term(off_s + k - 1, -1.0);
                let from = prog.mark();
                model.predicate_constraint(prog, &[term], rest);
                if has_linearized_term(&[term]) {
                    linearized.push((from, prog.mark()));
                }
            }
        }
        let kappa = self.settings.kappa;
        let (grad, scratch) = (&mut self.grad, &mut self.scratch);
        match exact_literal(literals) {
            // (17e) exactly: one ball or half-plane, whose smooth value is its value.
            Some(mu) => {
                let term = PredicateTerm {
                    predicate: mu,
                    coef: 1.0,
                    node: node(k_stages),
                    linearize_at: lin.state(k_stages),
                };
                let span = if self.soft_terminal {
                    let (_, from, to) = model.soft_predicate_constraint(
                        prog,
                        &[term],
                        Affine::default(),
                        TERMINAL_SLACK_WEIGHT,
                    );
                    (from, to)
                } else {
                    let from = prog.mark();
                    model.predicate_constraint(prog, &[term], Affine::constant(0.0));
                    (from, prog.mark())
                };
                if has_linearized_term(&[term]) {
                    linearized.push(span);
                }
            }
            // (17e) on the smooth value the filter uses, linearized (hard).
            None => {
                certifiable = false;
                let xb = lin.state(k_stages);
                let h = self.target.smooth_value(xb, kappa, grad, scratch);
                let e = linear_model(h, grad, node(k_stages), xb);
                if self.soft_terminal {
                    prog.soft_non_negative(e, TERMINAL_SLACK_WEIGHT);
                } else {
                    prog.non_negative(e);
                }
            }
        }
        // Always parts along the horizon in discrete CBF form (19b), docs/method.md, on the same h_G
        // the filter uses. Node k carries the parts whose window meets the stage [t_{k−1}, t_k]; the
        // chain compares node k with node k−1 only when both carry the same parts, and a node whose
        // set changed must be inside (h_G ≥ 0).
        // A node after a zero-length stage repeats the previous node: its constraint is kept, so
        // that the program's structure stays the same as stages drop out of an aligned grid, but
        // made vacuous by a constant far above any decay it could ask for.
        let (gamma, margin) = (self.settings.gamma_always, always.margin());
        let stage = |k: usize| (t + grid.offset(k.saturating_sub(1)), t + grid.offset(k));
        let (prev_set, set) = (&mut self.prev_set, &mut self.set);
        let (lo, hi) = stage(0);
        always.active_over(lo, hi, prev_set);
        for k in 1..=k_stages {
            let length = grid.length(k - 1);
            let vacuous = if length > 0.0 { 0.0 } else { VACUOUS };
            let rho = (1.0 - gamma * length).max(0.0);
            let (lo, hi) = stage(k);
            always.active_over(lo, hi, set);
            if !set.is_empty() {
                let chained = *set == *prev_set;
                let single = single_exact_literal(always, set);
                match single {
                    Some(mu) => {
                        // One ball or half-plane: exact concave part, linearized convex part.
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
                            constrain(
                                (prog, model),
                                (slacks, linearized),
                                relax,
                                &[now, before],
                                Affine::constant(vacuous - margin * (1.0 - rho)),
                            );
                        } else {
                            constrain(
                                (prog, model),
                                (slacks, linearized),
                                relax,
                                &[now],
                                Affine::constant(vacuous - margin),
                            );
                        }
                    }
                    None if relax => {}
                    None => {
                        // Several predicates or a box: the smooth h_G, linearized, softened.
                        certifiable = false;
                        // `set` is not empty and holds only parts with predicates, so h_G exists.
                        let xk = lin.state(k);
                        if let Some(h) = always.value_grad_with(xk, lo, hi, grad, scratch) {
                            let mut e = linear_model(h, grad, node(k), xk);
                            e.constant += vacuous;
                            let (plo, phi) = stage(k - 1);
                            let xp = if k == 1 { x } else { lin.state(k - 1) };
                            if chained {
                                if let Some(hp) =
                                    always.value_grad_with(xp, plo, phi, grad, scratch)
                                {
                                    e.add_scaled(&linear_model(hp, grad, node(k - 1), xp), -rho);
                                }
                            }
                            slacks.push(prog.soft_non_negative(e, SLACK_WEIGHT));
                        }
                    }
                }
            }
            std::mem::swap(prev_set, set);
        }
        certifiable
    }
}

impl Attempts for MpcBackup {
    fn schedule(&self) -> &Schedule {
        &self.schedule
    }

    fn state(&mut self) -> &mut PlanState {
        &mut self.state
    }

    /// The SCP from the previous plan shifted by one step (its first guess of the active rows
    /// following their trend over the last steps), or from a cold start; a warm start that fails
    /// is retried cold, keeping the shifted previous plan as the fallback.
    fn reach<P: Plant + ?Sized>(
        &mut self,
        input: &SolveInput<'_, P>,
        horizon: f64,
        start: PlanState,
    ) -> Option<BackupStatus> {
        let problem = problem(input, self.grid_for(input.t, horizon));
        let warm = start.has_plan;
        if warm {
            // The shifted plan's sensitivities are computed only if it is kept (the iterations
            // read its inputs and states).
            let SolveInput { plant, x, t, .. } = *input;
            self.shifted
                .shift_states_from(&self.plan, plant, x, t, problem.grid);
            self.iterate.copy_from(&self.shifted);
            // The solver's first guess of the active rows follows their trend over the last steps.
            self.program.begin_step();
        } else {
            self.cold_guess(&problem);
        }
        let mut outcome = self.iterate_scp(&problem);
        if !outcome.feasible && warm && !start.recovering {
            // The warm start may have led the iterations astray: retry from a cold start, keeping
            // the shifted previous plan as the fallback.
            self.cold_guess(&problem);
            outcome = self.iterate_scp(&problem);
        }
        let iterations = outcome.solves;
        match (outcome.feasible, outcome.converged) {
            (false, _) => None,
            (true, true) => Some(BackupStatus::Solved { iterations }),
            (true, false) => Some(BackupStatus::NotConverged { iterations }),
        }
    }

    /// No plan reaches the target within H(t): the plan for the least violation at the deadline b
    /// itself (horizon b − t, which is all the task asks for, and contracts), from the previous
    /// plan shifted or from a cold start.
    fn recover<P: Plant + ?Sized>(
        &mut self,
        input: &SolveInput<'_, P>,
        horizon: f64,
        start: PlanState,
    ) -> Option<usize> {
        self.soft_terminal = true;
        let grid = self.grid_for(input.t, (self.schedule.b - input.t).max(horizon));
        let problem = problem(input, grid);
        if start.has_plan {
            let SolveInput { plant, x, t, .. } = *input;
            self.iterate
                .shift_from_grid(&self.plan, plant, x, t, grid, &mut self.work);
        } else {
            self.cold_guess(&problem);
        }
        let recovery = self.iterate_scp(&problem);
        self.soft_terminal = false;
        recovery.feasible.then_some(recovery.solves)
    }

    fn take_candidate(&mut self, contracting: bool) {
        std::mem::swap(&mut self.plan, &mut self.iterate);
        self.plan.contracting = contracting;
    }

    /// The previous plan shifted by [`Attempts::reach`] (by [`BackupPlan::shift_states_from`]),
    /// with its sensitivities.
    fn keep_shifted<P: Plant + ?Sized>(&mut self, input: &SolveInput<'_, P>, _horizon: f64) {
        let grid = self.shifted.grid;
        self.shifted
            .rollout_grid(input.plant, input.x, grid, &mut self.work);
        std::mem::swap(&mut self.plan, &mut self.shifted);
        self.plan.contracting = self.schedule.epsilon_contracting(input.t);
    }
}

/// The backup problem of `input` on `grid`.
fn problem<'a, P: ?Sized>(input: &SolveInput<'a, P>, grid: Grid) -> Problem<'a, P> {
    Problem {
        plant: input.plant,
        x: input.x,
        t: input.t,
        grid,
        always: input.always,
        bounds: input.bounds,
    }
}

/// A predicate constraint; one with a linearized (non-convex) term is softened with a penalized slack
/// recorded in `slacks`, and its span in `linearized` (or left out when `relax`); exact ones stay
/// hard.
fn constrain(
    (prog, model): (&mut ConicProgram, &mut ConvexModel),
    (slacks, linearized): (&mut Vec<usize>, &mut Vec<(ConeMark, ConeMark)>),
    relax: bool,
    terms: &[PredicateTerm<'_>],
    rest: Affine,
) {
    if has_linearized_term(terms) {
        if relax {
            return;
        }
        let (slack, from, to) = model.soft_predicate_constraint(prog, terms, rest, SLACK_WEIGHT);
        slacks.push(slack);
        linearized.push((from, to));
    } else {
        model.predicate_constraint(prog, terms, rest);
    }
}

/// The target's single predicate when its value `h` can be the objective itself, `−β h` convex with a
/// diagonal Hessian: a ball to be inside (`h = r² − ‖q − c‖²`) or a half-plane (affine).
fn direct_objective(literals: &[Predicate]) -> Option<&Predicate> {
    match literals {
        [mu] => match mu.shape() {
            Shape::Ball { .. } if mu.side().sign() > 0.0 => Some(mu),
            Shape::HalfPlane { .. } => Some(mu),
            _ => None,
        },
        _ => None,
    }
}

/// The target's single predicate when the exact model applies (one ball or half-plane).
fn exact_literal(literals: &[Predicate]) -> Option<&Predicate> {
    match literals {
        [mu] if !matches!(mu.shape(), Shape::Box { .. }) => Some(mu),
        _ => None,
    }
}

/// The single ball or half-plane predicate of the Always parts in `set`, if that is all they hold.
fn single_exact_literal<'a>(always: &'a AlwaysSet, set: &[usize]) -> Option<&'a Predicate> {
    let mut literals = set
        .iter()
        .flat_map(|&j| always.parts()[j].formula.literals());
    match (literals.next(), literals.next()) {
        (Some(mu), None) => exact_literal(std::slice::from_ref(mu)),
        _ => None,
    }
}
