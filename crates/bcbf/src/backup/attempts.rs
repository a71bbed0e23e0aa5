//! The order of an Eventually backup's attempts and fallbacks, shared by the MPC and the feedback
//! backups (docs/method.md): a plan that reaches the target within the horizon `H(t)`; else the
//! previous plan shifted by one step; else (no previous plan, or a recovery plan before) a
//! recovery plan over the rest of the window `b − t`; else the previous plan shifted; else no
//! plan. Each backup supplies its attempts ([`Attempts`]); [`solve_with_fallbacks`] orders them
//! and keeps the state between steps ([`PlanState`]). The outcome is a [`BackupStatus`].

use super::Schedule;
use crate::barrier::AlwaysSet;
use crate::dynamics::Plant;
use crate::settings::InputBounds;

/// Horizons shorter than this are treated as expired.
const MIN_HORIZON: f64 = 1e-6;

/// What one backup solve did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BackupStatus {
    /// Solved: a plan reaches the target. The MPC's SCP converged after `iterations` convex
    /// solves (a feedback backup's rollout solves none).
    Solved {
        /// Convex subproblems solved.
        iterations: usize,
    },
    /// The MPC's SCP hit its iteration limit; the last iterate, which satisfies the true
    /// constraints, is used. Counted as an event.
    NotConverged {
        /// Convex subproblems solved.
        iterations: usize,
    },
    /// No plan reaches the target (the convex subproblem was infeasible or failed, or the rollout
    /// misses): the previous plan, shifted by one step, is used (docs/method.md). Counted as a
    /// fallback.
    ShiftedPrevious,
    /// No plan reaches the target and there is no previous plan to keep (typically from the backup's
    /// first step): a recovery plan, which keeps the Always constraints and minimizes the terminal
    /// violation `max(0, −h_ψ(x_K))`, is used, so that its row (21a), with `h_ψ(x_K) < 0`, drives the
    /// state back towards the set the backup can certify. Counted as an event.
    Recovery {
        /// Convex subproblems solved.
        iterations: usize,
    },
    /// No plan at all: not even a recovery plan keeps the Always constraints.
    Infeasible,
    /// The horizon has contracted to zero (`t = b`).
    Expired,
}

impl BackupStatus {
    /// Whether a plan is available after this solve.
    pub fn has_plan(&self) -> bool {
        matches!(
            self,
            Self::Solved { .. }
                | Self::NotConverged { .. }
                | Self::ShiftedPrevious
                | Self::Recovery { .. }
        )
    }

    /// The convex subproblems solved, where the status carries them.
    pub fn iterations(&self) -> Option<usize> {
        match self {
            Self::Solved { iterations }
            | Self::NotConverged { iterations }
            | Self::Recovery { iterations } => Some(*iterations),
            _ => None,
        }
    }

    /// A short name for files.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Solved { .. } => "solved",
            Self::NotConverged { .. } => "not_converged",
            Self::ShiftedPrevious => "shifted_previous",
            Self::Recovery { .. } => "recovery",
            Self::Infeasible => "infeasible",
            Self::Expired => "expired",
        }
    }
}

/// What a backup keeps between steps: whether it has a plan, and whether that plan is a
/// recovery plan.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(super) struct PlanState {
    pub(super) has_plan: bool,
    pub(super) recovering: bool,
}

/// One backup solve's data: the plant, the state `x` at time `t`, the Always set and the input
/// bounds.
pub(super) struct SolveInput<'a, P: ?Sized> {
    pub(super) plant: &'a P,
    pub(super) x: &'a [f64],
    pub(super) t: f64,
    pub(super) always: &'a AlwaysSet,
    pub(super) bounds: &'a InputBounds,
}

/// The attempts of one kind of Eventually backup, which [`solve_with_fallbacks`] orders. Each
/// attempt leaves its plan as the backup's candidate, which [`Attempts::take_candidate`] makes the
/// plan.
pub(super) trait Attempts {
    /// When the backup runs.
    fn schedule(&self) -> &Schedule;

    /// The state kept between steps.
    fn state(&mut self) -> &mut PlanState;

    /// A plan that reaches the target within the horizon `horizon`, from `start`, the state
    /// before this solve: its status ([`BackupStatus::Solved`] or [`BackupStatus::NotConverged`]),
    /// or `None`.
    fn reach<P: Plant + ?Sized>(
        &mut self,
        input: &SolveInput<'_, P>,
        horizon: f64,
        start: PlanState,
    ) -> Option<BackupStatus>;

    /// A recovery plan over the rest of the window, `max(b − t, horizon)`, that keeps the Always
    /// set: the convex subproblems it solved, or `None`.
    fn recover<P: Plant + ?Sized>(
        &mut self,
        input: &SolveInput<'_, P>,
        horizon: f64,
        start: PlanState,
    ) -> Option<usize>;

    /// Makes the candidate the plan; `contracting`: whether its horizon contracts.
    fn take_candidate(&mut self, contracting: bool);

    /// Makes the previous plan, shifted to start at `t` with the stage length of the horizon
    /// `horizon`, the plan, with its sensitivities.
    fn keep_shifted<P: Plant + ?Sized>(&mut self, input: &SolveInput<'_, P>, horizon: f64);
}

/// Solves `backup` from `input`'s state and time with the fallbacks in their order (module
/// documentation).
pub(super) fn solve_with_fallbacks<B: Attempts, P: Plant + ?Sized>(
    backup: &mut B,
    input: &SolveInput<'_, P>,
) -> BackupStatus {
    let schedule = *backup.schedule();
    let horizon = schedule.backup_horizon(input.t);
    if horizon < MIN_HORIZON {
        backup.state().has_plan = false;
        return BackupStatus::Expired;
    }
    let start = *backup.state();
    if let Some(status) = backup.reach(input, horizon, start) {
        backup.take_candidate(schedule.epsilon_contracting(input.t));
        *backup.state() = PlanState {
            has_plan: true,
            recovering: false,
        };
        return status;
    }
    if start.has_plan && !start.recovering {
        backup.keep_shifted(input, horizon);
        return BackupStatus::ShiftedPrevious;
    }
    if let Some(iterations) = backup.recover(input, horizon, start) {
        backup.take_candidate(true);
        *backup.state() = PlanState {
            has_plan: true,
            recovering: true,
        };
        return BackupStatus::Recovery { iterations };
    }
    if start.has_plan {
        backup.keep_shifted(input, horizon);
        return BackupStatus::ShiftedPrevious;
    }
    *backup.state() = PlanState::default();
    BackupStatus::Infeasible
}
