//! Backup controllers: one backup per Eventually part — the MPC backup (17)–(19) or, where
//! `controller.feedback_parts` selects it, the feedback backup that rolls out the plant's
//! go-to-goal policy — and the braking safety backup for intervals without an Eventually backup,
//! docs/method.md.
//!
//! A backup produces a [`BackupPlan`]: the trajectory `x_0..x_K` from the current state, the inputs
//! that generate it, and the sensitivities `S_k = ∂x_k/∂x_0` the filter needs. Both kinds of
//! Eventually backup try their plans in the same order, with the same fallbacks (the previous plan
//! shifted, a recovery plan), and say what they kept in one [`BackupStatus`].

mod attempts;
mod brake;
mod feedback;
mod mpc;
mod plan;

pub use attempts::BackupStatus;
pub use brake::BrakeBackup;
pub use feedback::{target_centre, validate_feedback_parts, FeedbackBackup};
pub use mpc::MpcBackup;
pub use plan::{BackupPlan, Grid};

use crate::barrier::AlwaysSet;
use crate::dynamics::Plant;
use crate::settings::InputBounds;
use crate::spec::StateFormula;

/// Which kind of backup an Eventually part uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BackupKind {
    /// The MPC backup (17)–(19), [`MpcBackup`] (the default).
    Mpc,
    /// The feedback backup, [`FeedbackBackup`] (selected by `controller.feedback_parts`).
    Feedback,
}

impl BackupKind {
    /// A short name for messages and files.
    pub fn name(&self) -> &'static str {
        match self {
            BackupKind::Mpc => "mpc",
            BackupKind::Feedback => "feedback",
        }
    }
}

#[derive(Debug)]
enum Backup {
    Mpc(Box<MpcBackup>),
    Feedback(Box<FeedbackBackup>),
}

/// The backup of one Eventually part, of either kind, with the interface the filter and the
/// recorders use.
#[derive(Debug)]
pub struct EventuallyBackup {
    /// Index of the part in the task.
    pub part: usize,
    /// When it runs.
    pub schedule: Schedule,
    backup: Backup,
}

impl EventuallyBackup {
    /// Wraps an MPC backup.
    pub fn mpc(backup: MpcBackup) -> Self {
        EventuallyBackup {
            part: backup.part,
            schedule: backup.schedule,
            backup: Backup::Mpc(Box::new(backup)),
        }
    }

    /// Wraps a feedback backup.
    pub fn feedback(backup: FeedbackBackup) -> Self {
        EventuallyBackup {
            part: backup.part,
            schedule: backup.schedule,
            backup: Backup::Feedback(Box::new(backup)),
        }
    }

    /// The backup's kind.
    pub fn kind(&self) -> BackupKind {
        match self.backup {
            Backup::Mpc(_) => BackupKind::Mpc,
            Backup::Feedback(_) => BackupKind::Feedback,
        }
    }

    /// The MPC backup, if this is one.
    pub fn as_mpc(&self) -> Option<&MpcBackup> {
        match &self.backup {
            Backup::Mpc(b) => Some(b),
            Backup::Feedback(_) => None,
        }
    }

    /// The feedback backup, if this is one.
    pub fn as_feedback(&self) -> Option<&FeedbackBackup> {
        match &self.backup {
            Backup::Feedback(b) => Some(b),
            Backup::Mpc(_) => None,
        }
    }

    /// The target formula `ψ_i`.
    pub fn target(&self) -> &StateFormula {
        match &self.backup {
            Backup::Mpc(b) => b.target(),
            Backup::Feedback(b) => b.target(),
        }
    }

    /// The current plan, if any.
    pub fn plan(&self) -> Option<&BackupPlan> {
        match &self.backup {
            Backup::Mpc(b) => b.plan(),
            Backup::Feedback(b) => b.plan(),
        }
    }

    /// Installs `observer` on the MPC backup's convex program (see
    /// [`crate::filter::SafetyFilter::observe_solves`]); a feedback backup solves no program.
    pub fn set_solve_observer(&mut self, observer: Box<dyn crate::solver::SolveObserver>) {
        if let Backup::Mpc(b) = &mut self.backup {
            b.set_solve_observer(observer);
        }
    }

    /// Starts the backup at `t`, before its scheduled start `t₀` ([`Schedule::start_early`]).
    pub fn start_early(&mut self, t: f64) {
        self.schedule.start_early(t);
        match &mut self.backup {
            Backup::Mpc(b) => b.schedule.start_early(t),
            Backup::Feedback(b) => b.schedule.start_early(t),
        }
    }

    /// Forgets the previous plan.
    pub fn reset(&mut self) {
        match &mut self.backup {
            Backup::Mpc(b) => b.reset(),
            Backup::Feedback(b) => b.reset(),
        }
    }

    /// Solves (MPC) or rolls out (feedback) the backup from state `x` at time `t`.
    pub fn solve<P: Plant + ?Sized>(
        &mut self,
        plant: &P,
        x: &[f64],
        t: f64,
        always: &AlwaysSet,
        bounds: &InputBounds,
    ) -> BackupStatus {
        match &mut self.backup {
            Backup::Mpc(b) => b.solve(plant, x, t, always, bounds),
            Backup::Feedback(b) => b.solve(plant, x, t, always, bounds),
        }
    }
}

/// When an Eventually part's backup runs: `[t₀, b]` with `t₀ = max(a − lead, 0)`, horizon
/// `H(t) = min(T, b − t)` and contraction (`ε = 1`) for `t > b − T`.
///
/// A backup started early ([`Schedule::start_early`], the task-level construction's hand-off: the
/// next part's backup starts as soon as the previous part is reached) runs from its `start < t₀`;
/// before `t₀` its terminal time is `max(t + H(t), a)`, inside the window, so its horizon is
/// `max(min(T, b − t), a − t)`, and it contracts (towards the fixed terminal time `a`) while
/// `t < a − T`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    /// Window start `a`.
    pub a: f64,
    /// Deadline `b`.
    pub b: f64,
    /// Backup start `t₀`.
    pub t0: f64,
    /// Maximum horizon `T`.
    pub horizon: f64,
    /// When the backup starts: `t₀`, or earlier once [`Schedule::start_early`] moved it.
    pub start: f64,
}

impl Schedule {
    /// The schedule of `F[a,b]` with the given lead and `T`.
    pub fn new(a: f64, b: f64, lead: f64, horizon: f64) -> Self {
        Schedule {
            a,
            b,
            t0: (a - lead).max(0.0),
            horizon,
            start: (a - lead).max(0.0),
        }
    }

    /// Moves the start to `t` if that is earlier.
    pub fn start_early(&mut self, t: f64) {
        self.start = self.start.min(t);
    }

    /// Whether `t` lies before `t₀` in a backup started early.
    fn before_t0(&self, t: f64) -> bool {
        self.start < self.t0 && t < self.t0
    }

    /// The contractive horizon `H(t) = min(T, b − t)`, never negative; exactly 0 at `t = b`. Before
    /// `t₀` in a backup started early, `max(H(t), a − t)`.
    pub fn backup_horizon(&self, t: f64) -> f64 {
        let h = self.horizon.min(self.b - t).max(0.0);
        if self.before_t0(t) {
            h.max(self.a - t)
        } else {
            h
        }
    }

    /// `ε(t)`: whether the horizon is contracting (`t > b − T`, or, before `t₀` in a backup started
    /// early, `t < a − T`).
    pub fn epsilon_contracting(&self, t: f64) -> bool {
        t > self.b - self.horizon || (self.before_t0(t) && t < self.a - self.horizon)
    }

    /// The fixed terminal time of a contracting horizon at `t`: `b`, or `a` before `a − T` in a
    /// backup started early.
    pub fn contraction_end(&self, t: f64) -> f64 {
        if t > self.b - self.horizon {
            self.b
        } else {
            self.a
        }
    }

    /// Whether the backup runs at `t` (`start ≤ t ≤ b`; `start = t₀` unless started early).
    pub fn is_running(&self, t: f64) -> bool {
        self.start <= t + crate::barrier::WINDOW_EPS && t <= self.b
    }

    /// The time the horizon starts to contract, `b − T`.
    pub fn contraction_start(&self) -> f64 {
        self.b - self.horizon
    }

    /// The consistency condition of docs/method.md: `a − t₀ ≤ T ≤ b − t₀`.
    pub fn is_consistent(&self) -> bool {
        self.a - self.t0 <= self.horizon + 1e-12 && self.horizon <= self.b - self.t0 + 1e-12
    }
}
