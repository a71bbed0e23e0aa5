//! The feedback backup of one Eventually part `F[a,b] ψ`, docs/method.md: the plant's go-to-goal
//! policy ([`GoalPolicy`](crate::dynamics::GoalPolicy)) towards the centre of `ψ`'s ball or box, rolled out on the same
//! [`Schedule`] as the MPC backup (horizon `H(t) = min(T, b − t)`, `K` stages of `Δ = H/K`,
//! contracting for `t > b − T`), with closed-loop sensitivities
//! `S_{k+1} = (A_k + B_k Π_k) S_k` and closed-loop stage sensitivities
//! `D_{k+1} = (A_k + B_k Π_k) D_k + ∂F_Δ/∂Δ(x_k, π(x_k))`, `Π_k = ∂π/∂x(x_k)`
//! ([`BackupPlan::rollout_policy_stage_length`]).
//!
//! No optimization runs: a rollout whose terminal `h_ψ(x_K) ≥ 0` and whose nodes keep the Always set
//! is a plan ([`BackupStatus::Solved`] with 0 iterations). Otherwise the MPC's fallbacks apply, in the
//! same order and counted the same way ([`crate::fallback`]): the previous plan shifted by one step
//! ([`BackupStatus::ShiftedPrevious`], its inputs held, open-loop sensitivities); with no previous plan
//! (or a previous recovery plan), the policy rolled out over the rest of the window `b − t`
//! (contracting) if that keeps the Always set ([`BackupStatus::Recovery`] with 0 iterations: its row
//! (21a), with `h_ψ(x_K) < 0` unless it reaches by `b`, pulls the state towards the target); else
//! a previous plan shifted, else no plan ([`BackupStatus::Infeasible`]).

use super::attempts::{solve_with_fallbacks, Attempts, BackupStatus, PlanState, SolveInput};
use super::{BackupPlan, Schedule};
use crate::barrier::AlwaysSet;
use crate::dynamics::Plant;
use crate::sensitivity::RolloutWork;
use crate::settings::{InputBounds, Settings, SettingsError};
use crate::spec::{Shape, Side, StateFormula, Task, Temporal};

/// How far below 0 the rollout's terminal `h_ψ` (and its nodes' `h_G`) may be and still count.
const TOLERANCE: f64 = 1e-6;

/// The goal of the feedback backup for the target `ψ` on `plant`: the centre of `ψ`'s ball or box,
/// ordered as the plant's position components. `ψ` must be a single predicate, inside a ball or a
/// box over exactly the plant's position components; otherwise the reason is returned.
pub fn target_centre<P: Plant + ?Sized>(
    plant: &P,
    target: &StateFormula,
) -> Result<Vec<f64>, String> {
    let [mu] = target.literals() else {
        return Err(format!(
            "its target is a conjunction of {} predicates, which has no single centre; the feedback backup needs one ball or box",
            target.literals().len()
        ));
    };
    let centre: Vec<f64> = match mu.shape() {
        Shape::Ball { center, .. } => center.clone(),
        Shape::Box { lower, upper } => lower
            .iter()
            .zip(upper)
            .map(|(l, u)| 0.5 * (l + u))
            .collect(),
        Shape::HalfPlane { .. } => {
            return Err("its target is a half-plane, which has no centre".into())
        }
        Shape::Expression { .. } => {
            return Err("its target is an expression predicate, which has no centre".into())
        }
    };
    if mu.side() != Side::Inside {
        return Err("its target is the outside of a ball or box, which has no centre".into());
    }
    let position = plant.position();
    let mut goal = vec![f64::NAN; position.len()];
    let names = plant.state_names();
    let pos_names: Vec<&str> = position.iter().map(|&i| names[i].as_str()).collect();
    let same_set =
        mu.indices().len() == position.len() && mu.indices().iter().all(|i| position.contains(i));
    if !same_set {
        return Err(format!(
            "its target is over [{}], the feedback backup drives the position [{}]: the target must be over exactly the position components",
            mu.components().join(", "),
            pos_names.join(", ")
        ));
    }
    for (c, i) in centre.iter().zip(mu.indices()) {
        let j = position.iter().position(|p| p == i).expect("checked");
        goal[j] = *c;
    }
    Ok(goal)
}

/// Checks `settings.feedback_parts` against the task and the plant: each number must be a 1-based
/// Eventually part, at most once, whose target has a centre ([`target_centre`]), and the plant must
/// have a go-to-goal policy. Errors name `controller.feedback_parts`.
pub fn validate_feedback_parts<P: Plant + ?Sized>(
    plant: &P,
    task: &Task,
    settings: &Settings,
) -> Result<(), SettingsError> {
    let err = |message: String| SettingsError {
        field: "controller.feedback_parts".into(),
        message,
    };
    let parts = task.parts();
    for (j, &p) in settings.feedback_parts.iter().enumerate() {
        if p == 0 || p > parts.len() {
            return Err(err(format!(
                "part {p} does not exist: the task has parts 1 to {} (as `bcbf check` numbers them)",
                parts.len()
            )));
        }
        if settings.feedback_parts[..j].contains(&p) {
            return Err(err(format!("part {p} is listed twice")));
        }
        let part = &parts[p - 1];
        if part.op != Temporal::Eventually {
            return Err(err(format!(
                "part {p} is an Always part; only Eventually parts have a backup to choose"
            )));
        }
        target_centre(plant, &part.formula).map_err(|why| err(format!("part {p}: {why}")))?;
    }
    if !settings.feedback_parts.is_empty() && plant.goal().is_none() {
        return Err(err(format!(
            "the model `{}` has no go-to-goal policy, so no part can use a feedback backup (docs/models.md)",
            plant.name()
        )));
    }
    Ok(())
}

/// The feedback backup of one Eventually part, with its buffers and previous plan.
#[derive(Debug)]
pub struct FeedbackBackup {
    /// Index of the part in the task.
    pub part: usize,
    /// When it runs.
    pub schedule: Schedule,
    target: StateFormula,
    goal: Vec<f64>,
    kappa: f64,
    stages: usize,
    plan: BackupPlan,
    candidate: BackupPlan,
    state: PlanState,
    work: RolloutWork,
    grad: Vec<f64>,
    scratch: Vec<f64>,
}

impl FeedbackBackup {
    /// The feedback backup of part `part` (`F[a,b] ψ`) towards `goal` (from [`target_centre`]), with
    /// `settings.stages` stages.
    pub fn new(
        part: usize,
        target: StateFormula,
        goal: Vec<f64>,
        schedule: Schedule,
        settings: &Settings,
        n: usize,
        m: usize,
    ) -> Self {
        let k = settings.stages;
        FeedbackBackup {
            part,
            schedule,
            target,
            goal,
            kappa: settings.kappa,
            stages: k,
            plan: BackupPlan::new(n, m, k),
            candidate: BackupPlan::new(n, m, k),
            state: PlanState::default(),
            work: RolloutWork::new(n, m),
            grad: vec![0.0; n],
            scratch: vec![0.0; n],
        }
    }

    /// The target formula `ψ_i`.
    pub fn target(&self) -> &StateFormula {
        &self.target
    }

    /// The goal the policy drives the position to, in the order of [`Plant::position`].
    pub fn goal(&self) -> &[f64] {
        &self.goal
    }

    /// The current plan, if any.
    pub fn plan(&self) -> Option<&BackupPlan> {
        self.state.has_plan.then_some(&self.plan)
    }

    /// Forgets the previous plan.
    pub fn reset(&mut self) {
        self.state = PlanState::default();
    }

    /// Rolls the policy out from `x` at time `t` into the candidate plan, with stage length `dt`.
    /// Panics if the plant has no go-to-goal policy (checked by [`validate_feedback_parts`]).
    fn roll_candidate<P: Plant + ?Sized>(
        &mut self,
        plant: &P,
        x: &[f64],
        t: f64,
        dt: f64,
        bounds: &InputBounds,
    ) {
        let goal = &self.goal;
        let policy = plant
            .goal()
            .expect("the plant has a go-to-goal policy (validated)");
        self.candidate.start_time = t;
        self.candidate.rollout_policy_stage_length(
            plant,
            x,
            dt,
            |xk, u, jac| policy.goal_input(xk, goal, &bounds.lower, &bounds.upper, u, jac),
            &mut self.work,
        );
    }

    /// Replaces the plan by the previous plan's inputs shifted to start at `t`, rolled out open loop
    /// from `x` with stage length `dt` (the MPC's [`BackupStatus::ShiftedPrevious`]).
    fn shift_previous<P: Plant + ?Sized>(
        &mut self,
        plant: &P,
        x: &[f64],
        t: f64,
        dt: f64,
        contracting: bool,
    ) {
        self.candidate
            .shift_from(&self.plan, plant, x, t, dt, &mut self.work);
        std::mem::swap(&mut self.plan, &mut self.candidate);
        self.plan.contracting = contracting;
    }

    /// The candidate's terminal `h_ψ(x_K)` (the filter's smooth value).
    fn candidate_terminal_h(&mut self) -> f64 {
        self.target.smooth_value(
            self.candidate.terminal(),
            self.kappa,
            &mut self.grad,
            &mut self.scratch,
        )
    }

    /// Whether the candidate keeps the Always set at its nodes `1..K` (each over its stage's time).
    fn candidate_keeps_always(&mut self, always: &AlwaysSet) -> bool {
        let plan = &self.candidate;
        (1..=self.stages).all(|k| {
            let (lo, hi) = (plan.node_time(k - 1), plan.node_time(k));
            match always.value_grad_with(plan.state(k), lo, hi, &mut self.grad, &mut self.scratch) {
                Some(h) => h >= -TOLERANCE,
                None => true,
            }
        })
    }

    /// Rolls the backup out from state `x` at time `t`; the status says what plan it keeps, with
    /// the MPC's meanings and fallbacks (module documentation; `backup/attempts.rs`).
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
}

impl Attempts for FeedbackBackup {
    fn schedule(&self) -> &Schedule {
        &self.schedule
    }

    fn state(&mut self) -> &mut PlanState {
        &mut self.state
    }

    /// The policy rolled out over the horizon: a plan if it reaches the target and keeps the
    /// Always set (no convex solve).
    fn reach<P: Plant + ?Sized>(
        &mut self,
        input: &SolveInput<'_, P>,
        horizon: f64,
        _start: PlanState,
    ) -> Option<BackupStatus> {
        let dt = horizon / self.stages as f64;
        self.roll_candidate(input.plant, input.x, input.t, dt, input.bounds);
        let reaches = self.candidate_terminal_h() >= -TOLERANCE;
        (reaches && self.candidate_keeps_always(input.always))
            .then_some(BackupStatus::Solved { iterations: 0 })
    }

    /// No rollout reaches the target within H(t): the policy rolled out over the rest of the
    /// window, b − t (all the task asks for), whose horizon contracts, as the MPC's recovery plan
    /// does; a plan if it keeps the Always set.
    fn recover<P: Plant + ?Sized>(
        &mut self,
        input: &SolveInput<'_, P>,
        horizon: f64,
        _start: PlanState,
    ) -> Option<usize> {
        let recovery_dt = (self.schedule.b - input.t).max(horizon) / self.stages as f64;
        self.roll_candidate(input.plant, input.x, input.t, recovery_dt, input.bounds);
        self.candidate_keeps_always(input.always).then_some(0)
    }

    fn take_candidate(&mut self, contracting: bool) {
        std::mem::swap(&mut self.plan, &mut self.candidate);
        self.plan.contracting = contracting;
    }

    fn keep_shifted<P: Plant + ?Sized>(&mut self, input: &SolveInput<'_, P>, horizon: f64) {
        let dt = horizon / self.stages as f64;
        let contracting = self.schedule.epsilon_contracting(input.t);
        self.shift_previous(input.plant, input.x, input.t, dt, contracting);
    }
}
