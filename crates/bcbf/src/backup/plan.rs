//! A backup's plan: the trajectory `x_0..x_K` from the current state, the inputs that generate it,
//! and the sensitivities `S_k = ∂x_k/∂x_0` and `D_k = ∂x_k/∂Δ` the filter's rows need; with the
//! rollouts that refresh it and the shift of a previous plan to a later start (the SCP's warm
//! start and the fallback).

use crate::dynamics::Plant;
use crate::sensitivity::{
    rollout_closed_loop, rollout_closed_loop_stage_length, rollout_open_loop,
    rollout_open_loop_grid, stage_length_sensitivity, RolloutWork,
};
use nalgebra::DMatrix;

/// Tolerance (s) below which a remaining horizon counts as a whole number of grid stages.
const GRID_EPS: f64 = 1e-6;

/// The stage lengths of a plan: stage 0 lasts `first`, stages `1..=full` last `dt`, the rest (if
/// any) last 0, so that their nodes repeat the terminal state. A uniform grid has `first = dt` and
/// `full = K − 1`. The time-aligned contraction grid (docs/method.md, "Task-level construction")
/// keeps its nodes at `b − j·dt`, fixed absolute times counted back from the deadline, so that only
/// the first stage shortens as time passes and a stage drops out (becomes a zero-length stage at
/// the end) each time a node is passed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grid {
    /// Length of stage 0.
    pub first: f64,
    /// Length of stages `1..=full`.
    pub dt: f64,
    /// Number of full stages after the first.
    pub full: usize,
    /// Whether this is the time-aligned contraction grid (its nodes `k ≥ 1` are at fixed absolute
    /// times, so a node moves as `dx_k/dt = S_k (ẋ − f(x) − g(x) π_0)`).
    pub aligned: bool,
}

impl Grid {
    /// `stages` stages of length `dt`.
    pub fn uniform(dt: f64, stages: usize) -> Self {
        Grid {
            first: dt,
            dt,
            full: stages.saturating_sub(1),
            aligned: false,
        }
    }

    /// The time-aligned grid of `stages` stages of nominal length `dt` over the remaining horizon
    /// `horizon ≤ stages · dt` (to a deadline): `first ∈ (0, dt]`, then whole stages.
    pub fn aligned(horizon: f64, dt: f64, stages: usize) -> Self {
        let whole = ((horizon - GRID_EPS) / dt).floor().max(0.0);
        // Float checked: a finite, non-negative count, clamped below `stages`.
        let full = if whole.is_finite() {
            (whole as usize).min(stages.saturating_sub(1))
        } else {
            0
        };
        Grid {
            first: (horizon - full as f64 * dt).max(0.0),
            dt,
            full,
            aligned: true,
        }
    }

    /// Length of stage `k`.
    pub fn length(&self, k: usize) -> f64 {
        match k {
            0 => self.first,
            k if k <= self.full => self.dt,
            _ => 0.0,
        }
    }

    /// Time of node `k` after the plan's start.
    pub fn offset(&self, k: usize) -> f64 {
        match k {
            0 => 0.0,
            k => self.first + (k.min(self.full + 1) - 1) as f64 * self.dt,
        }
    }

    /// The stage that holds the time `tau` after the plan's start, among `stages` (the last
    /// stage of positive length beyond the horizon).
    pub fn stage_at(&self, tau: f64, stages: usize) -> usize {
        let last = self.full.min(stages.saturating_sub(1));
        if tau < self.first - 1e-9 || self.dt <= 0.0 {
            return 0;
        }
        let k = ((tau - self.first) / self.dt + 1e-9).floor() + 1.0;
        // Float checked: a finite stage index clamped into 0..=last before the conversion.
        if k.is_finite() {
            k.clamp(0.0, last as f64) as usize
        } else {
            0
        }
    }
}

/// A backup trajectory with its inputs and sensitivities.
#[derive(Debug, Clone)]
pub struct BackupPlan {
    /// Time the plan starts (the control instant it was made at).
    pub start_time: f64,
    /// Stage length `Δ` (of the full stages; see [`BackupPlan::grid`]).
    pub stage_dt: f64,
    /// The stage lengths.
    pub grid: Grid,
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
            grid: Grid::uniform(0.0, stages),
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
        self.start_time + self.grid.offset(k)
    }

    /// Whether node `k ≥ 1` ends a stage of positive length (the nodes after a zero-length stage
    /// repeat the terminal state).
    pub fn is_distinct_node(&self, k: usize) -> bool {
        k == 0 || self.grid.length(k - 1) > 0.0
    }

    /// The piecewise-constant input at time `τ` after the plan's start (clamped to the plan).
    pub fn input_at(&self, tau: f64) -> &[f64] {
        self.input(self.grid.stage_at(tau, self.stages()))
    }

    /// Copies another plan of the same size into this one, reusing the buffers.
    pub fn copy_from(&mut self, other: &BackupPlan) {
        self.start_time = other.start_time;
        self.stage_dt = other.stage_dt;
        self.grid = other.grid;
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
        let stages = self.stages();
        self.rollout_grid(plant, x0, Grid::uniform(dt, stages), work);
    }

    /// Re-rolls the plan's inputs from `x0` on `grid`, refreshing states and sensitivities (the
    /// stage sensitivities `D_k` only for a uniform grid; an aligned plan's rows do not use them).
    pub fn rollout_grid<P: Plant + ?Sized>(
        &mut self,
        plant: &P,
        x0: &[f64],
        grid: Grid,
        work: &mut RolloutWork,
    ) {
        self.grid = grid;
        let dt = grid.dt;
        self.stage_dt = dt;
        if grid.aligned {
            rollout_open_loop_grid(
                plant,
                x0,
                &self.inputs,
                &grid,
                &mut self.states,
                &mut self.sensitivities,
                work,
            );
            self.stage_sensitivities.fill(0.0);
            return;
        }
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

    /// Rolls the plant out from `x0` under the feedback `policy(x, u, ∂π/∂x)` over the plan's
    /// stages, with stage length `dt`: the states, the inputs the policy chose and the
    /// closed-loop sensitivities ([`rollout_closed_loop`]); the stage sensitivities are left as
    /// they are.
    pub fn rollout_policy<P, F>(
        &mut self,
        plant: &P,
        x0: &[f64],
        dt: f64,
        policy: F,
        work: &mut RolloutWork,
    ) where
        P: Plant + ?Sized,
        F: FnMut(&[f64], &mut [f64], &mut DMatrix<f64>),
    {
        self.stage_dt = dt;
        let stages = self.stages();
        self.grid = Grid::uniform(dt, stages);
        rollout_closed_loop(
            plant,
            x0,
            stages,
            dt,
            policy,
            &mut self.states,
            &mut self.inputs,
            &mut self.sensitivities,
            work,
        );
    }

    /// [`BackupPlan::rollout_policy`] with the closed-loop stage sensitivities `D_k` as well
    /// ([`rollout_closed_loop_stage_length`]).
    pub fn rollout_policy_stage_length<P, F>(
        &mut self,
        plant: &P,
        x0: &[f64],
        dt: f64,
        policy: F,
        work: &mut RolloutWork,
    ) where
        P: Plant + ?Sized,
        F: FnMut(&[f64], &mut [f64], &mut DMatrix<f64>),
    {
        self.stage_dt = dt;
        let stages = self.stages();
        self.grid = Grid::uniform(dt, stages);
        rollout_closed_loop_stage_length(
            plant,
            x0,
            stages,
            dt,
            policy,
            &mut self.states,
            &mut self.inputs,
            &mut self.sensitivities,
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
        let stages = self.stages();
        self.shift_from_grid(prev, plant, x0, t, Grid::uniform(dt, stages), work);
    }

    /// [`BackupPlan::shift_from`] onto `grid`.
    pub fn shift_from_grid<P: Plant + ?Sized>(
        &mut self,
        prev: &BackupPlan,
        plant: &P,
        x0: &[f64],
        t: f64,
        grid: Grid,
        work: &mut RolloutWork,
    ) {
        self.shift_inputs_from(prev, t, grid);
        self.rollout_grid(plant, x0, grid, work);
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
        grid: Grid,
    ) {
        self.shift_inputs_from(prev, t, grid);
        self.grid = grid;
        self.stage_dt = grid.dt;
        let (n, m) = (self.n, self.m);
        self.states[..n].copy_from_slice(x0);
        for k in 0..self.stages() {
            let (done, next) = self.states.split_at_mut((k + 1) * n);
            let (xk, next) = (&done[k * n..], &mut next[..n]);
            let length = grid.length(k);
            if length > 0.0 {
                plant.step(xk, &self.inputs[k * m..(k + 1) * m], length, next);
            } else {
                next.copy_from_slice(xk);
            }
        }
    }

    /// The inputs of `prev` shifted to start at `t` on `grid`: each stage takes `prev`'s input at
    /// its start (a zero-length stage the last stage's).
    fn shift_inputs_from(&mut self, prev: &BackupPlan, t: f64, grid: Grid) {
        let m = self.m;
        for k in 0..self.stages() {
            let tau = t + grid.offset(k) - prev.start_time;
            let u = prev.input_at(tau);
            self.inputs[k * m..(k + 1) * m].copy_from_slice(u);
        }
        self.start_time = t;
    }
}
