//! Backup controllers: one backup per Eventually part — the MPC backup (17)–(19) or, where
//! `controller.feedback_parts` selects it, the feedback backup that rolls out the plant's
//! go-to-goal policy — and the braking safety backup for intervals without an Eventually backup,
//! docs/method.md.
//!
//! A backup produces a [`BackupPlan`]: the trajectory `x_0..x_K` from the current state, the inputs
//! that generate it, and the sensitivities `S_k = ∂x_k/∂x_0` the filter needs.

mod brake;
mod feedback;
mod mpc;

pub use brake::BrakeBackup;
pub use feedback::{target_centre, validate_feedback_parts, FeedbackBackup};
pub use mpc::{MpcBackup, MpcStatus};

use crate::barrier::AlwaysSet;
use crate::dynamics::Plant;
use crate::sensitivity::{rollout_open_loop, stage_length_sensitivity, RolloutWork};
use crate::settings::InputBounds;
use crate::spec::StateFormula;
use nalgebra::DMatrix;

/// A backup trajectory with its inputs and sensitivities.
#[derive(Debug, Clone)]
pub struct BackupPlan {
    /// Time the plan starts (the control instant it was made at).
    pub start_time: f64,
    /// Stage length `Δ`.
    pub stage_dt: f64,
    /// Whether the plan's horizon contracts with time (ends at a fixed deadline), so that its nodes
    /// move as `dx_k/dt = S_k ẋ − D_k/K`.
    pub contracting: bool,
    /// States `x_0..x_K`, row-major, `(K + 1) · n`.
    pub states: Vec<f64>,
    /// Inputs `π_0..π_{K−1}`, row-major, `K · m`.
    pub inputs: Vec<f64>,
    /// `S_0..S_K`.
    pub sensitivities: Vec<DMatrix<f64>>,
    /// `D_k = ∂x_k/∂Δ`, row-major (zero for a feedback plan of fixed horizon).
    pub stage_sensitivities: Vec<f64>,
    n: usize,
    m: usize,
}

impl BackupPlan {
    /// An empty plan of `stages` stages for an `n`-state, `m`-input plant.
    pub fn new(n: usize, m: usize, stages: usize) -> Self {
        BackupPlan {
            start_time: 0.0,
            stage_dt: 0.0,
            contracting: false,
            states: vec![0.0; (stages + 1) * n],
            inputs: vec![0.0; stages * m],
            sensitivities: vec![DMatrix::zeros(n, n); stages + 1],
            stage_sensitivities: vec![0.0; (stages + 1) * n],
            n,
            m,
        }
    }

    /// Number of stages `K`.
    pub fn stages(&self) -> usize {
        self.inputs.len() / self.m
    }

    /// State `x_k`.
    pub fn state(&self, k: usize) -> &[f64] {
        &self.states[k * self.n..(k + 1) * self.n]
    }

    /// `D_k = ∂x_k/∂Δ`.
    pub fn stage_sensitivity(&self, k: usize) -> &[f64] {
        &self.stage_sensitivities[k * self.n..(k + 1) * self.n]
    }

    /// Input `π_k`.
    pub fn input(&self, k: usize) -> &[f64] {
        &self.inputs[k * self.m..(k + 1) * self.m]
    }

    /// The terminal state `x_K`.
    pub fn terminal(&self) -> &[f64] {
        self.state(self.stages())
    }

    /// The input applied at the end of the horizon, used for `f_cl(x_K)` in (21a): the last stage's.
    pub fn terminal_input(&self) -> &[f64] {
        self.input(self.stages() - 1)
    }

    /// Time of node `k`.
    pub fn node_time(&self, k: usize) -> f64 {
        self.start_time + k as f64 * self.stage_dt
    }

    /// The piecewise-constant input at time `τ` after the plan's start (clamped to the plan).
    pub fn input_at(&self, tau: f64) -> &[f64] {
        let k = if self.stage_dt > 0.0 {
            (tau / self.stage_dt + 1e-9).floor()
        } else {
            0.0
        };
        let k = (k.max(0.0) as usize).min(self.stages() - 1);
        self.input(k)
    }

    /// Copies another plan of the same size into this one, reusing the buffers.
    pub fn copy_from(&mut self, other: &BackupPlan) {
        self.start_time = other.start_time;
        self.stage_dt = other.stage_dt;
        self.contracting = other.contracting;
        self.states.copy_from_slice(&other.states);
        self.stage_sensitivities
            .copy_from_slice(&other.stage_sensitivities);
        self.inputs.copy_from_slice(&other.inputs);
        for (s, o) in self.sensitivities.iter_mut().zip(&other.sensitivities) {
            s.copy_from(o);
        }
    }

    /// Re-rolls the plan's inputs from `x0` with stage length `dt`, refreshing states and sensitivities.
    pub fn rollout<P: Plant + ?Sized>(
        &mut self,
        plant: &P,
        x0: &[f64],
        dt: f64,
        work: &mut RolloutWork,
    ) {
        self.stage_dt = dt;
        rollout_open_loop(
            plant,
            x0,
            &self.inputs,
            dt,
            &mut self.states,
            &mut self.sensitivities,
            work,
        );
        stage_length_sensitivity(
            plant,
            &self.states,
            &self.inputs,
            dt,
            &mut self.stage_sensitivities,
            work,
        );
    }

    /// Writes into `self` the previous plan shifted to start at `t` with stage length `dt`: the
    /// input at each new node is the previous plan's input at that time (docs/method.md fallback and the
    /// SCP warm start), then the plan is rolled out from `x0`.
    pub fn shift_from<P: Plant + ?Sized>(
        &mut self,
        prev: &BackupPlan,
        plant: &P,
        x0: &[f64],
        t: f64,
        dt: f64,
        work: &mut RolloutWork,
    ) {
        self.shift_inputs_from(prev, t, dt);
        self.rollout(plant, x0, dt, work);
    }

    /// [`BackupPlan::shift_from`] without the sensitivities: the shifted inputs and their states
    /// only (the same as `shift_from`'s), the sensitivities left stale until a
    /// [`BackupPlan::rollout`] with the same `x0` and `dt`.
    pub fn shift_states_from<P: Plant + ?Sized>(
        &mut self,
        prev: &BackupPlan,
        plant: &P,
        x0: &[f64],
        t: f64,
        dt: f64,
    ) {
        self.shift_inputs_from(prev, t, dt);
        self.stage_dt = dt;
        let (n, m) = (self.n, self.m);
        self.states[..n].copy_from_slice(x0);
        for k in 0..self.stages() {
            let (done, next) = self.states.split_at_mut((k + 1) * n);
            plant.step(
                &done[k * n..],
                &self.inputs[k * m..(k + 1) * m],
                dt,
                &mut next[..n],
            );
        }
    }

    /// The inputs of `prev` shifted to start at `t` with stage length `dt`.
    fn shift_inputs_from(&mut self, prev: &BackupPlan, t: f64, dt: f64) {
        let m = self.m;
        for k in 0..self.stages() {
            let tau = t + k as f64 * dt - prev.start_time;
            let u = prev.input_at(tau);
            self.inputs[k * m..(k + 1) * m].copy_from_slice(u);
        }
        self.start_time = t;
    }
}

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
    ) -> MpcStatus {
        match &mut self.backup {
            Backup::Mpc(b) => b.solve(plant, x, t, always, bounds),
            Backup::Feedback(b) => b.solve(plant, x, t, always, bounds),
        }
    }
}

/// When an Eventually part's backup runs: `[t₀, b]` with `t₀ = max(a − lead, 0)`, horizon
/// `H(t) = min(T, b − t)` and contraction (`ε = 1`) for `t > b − T`.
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
}

impl Schedule {
    /// The schedule of `F[a,b]` with the given lead and `T`.
    pub fn new(a: f64, b: f64, lead: f64, horizon: f64) -> Self {
        Schedule {
            a,
            b,
            t0: (a - lead).max(0.0),
            horizon,
        }
    }

    /// The contractive horizon `H(t) = min(T, b − t)`, never negative; exactly 0 at `t = b`.
    pub fn backup_horizon(&self, t: f64) -> f64 {
        self.horizon.min(self.b - t).max(0.0)
    }

    /// `ε(t)`: whether the horizon is contracting (`t > b − T`).
    pub fn epsilon_contracting(&self, t: f64) -> bool {
        t > self.b - self.horizon
    }

    /// Whether the backup runs at `t` (`t₀ ≤ t ≤ b`).
    pub fn is_running(&self, t: f64) -> bool {
        self.t0 <= t + crate::barrier::WINDOW_EPS && t <= self.b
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
