//! The closed loop: the filter runs every `dt`, and the plant is integrated between control instants
//! with `substeps` steps of its own discretization (exact for the double integrator, RK4 for plants
//! without one). Every substep state is kept for the monitor; every control step is recorded with
//! its input, reference, active parts, `h` values, solver statuses and phase timings.

use crate::backup::BackupStatus;
use crate::dynamics::Plant;
use crate::fallback::FallbackCounts;
use crate::filter::{QpStatus, SafetyFilter};
use crate::spec::Temporal;
use std::time::{Duration, Instant};

/// A reference input `u_ref(t, x)`.
pub trait Reference {
    /// Writes `u_ref(t, x)` into `out`.
    fn eval(&self, t: f64, x: &[f64], out: &mut [f64]);
}

impl<F: Fn(f64, &[f64], &mut [f64])> Reference for F {
    fn eval(&self, t: f64, x: &[f64], out: &mut [f64]) {
        self(t, x, out)
    }
}

/// `u_ref,i(t) = offsetᵢ + amplitudeᵢ sin(ωᵢ t + phaseᵢ)`; the paper's reference is
/// `offset = [2.5, 2.5]`, `amplitude = [1, 1]`, `ω = [π, π]`, `phase = [0, π/2]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Sinusoid {
    /// Offsets.
    pub offset: Vec<f64>,
    /// Amplitudes.
    pub amplitude: Vec<f64>,
    /// Angular frequencies (rad/s).
    pub frequency: Vec<f64>,
    /// Phases (rad).
    pub phase: Vec<f64>,
}

impl Sinusoid {
    /// The paper's `u_ref = [2.5 + sin πt, 2.5 + cos πt]`.
    pub fn paper() -> Self {
        let pi = std::f64::consts::PI;
        Sinusoid {
            offset: vec![2.5, 2.5],
            amplitude: vec![1.0, 1.0],
            frequency: vec![pi, pi],
            phase: vec![0.0, pi / 2.0],
        }
    }
}

impl Reference for Sinusoid {
    fn eval(&self, t: f64, _x: &[f64], out: &mut [f64]) {
        for (i, o) in out.iter_mut().enumerate() {
            *o = self.offset[i] + self.amplitude[i] * (self.frequency[i] * t + self.phase[i]).sin();
        }
    }
}

/// One control step of a run.
#[derive(Debug, Clone)]
pub struct StepRecord {
    /// Control instant.
    pub t: f64,
    /// State at `t`.
    pub x: Vec<f64>,
    /// Applied input.
    pub u: Vec<f64>,
    /// Reference input.
    pub u_ref: Vec<f64>,
    /// Task parts active at `t`: Always parts inside their window, Eventually parts whose backup runs.
    pub active: Vec<usize>,
    /// Exact `h_ψ(x)` of every part (the part's formula at the current state).
    pub h: Vec<f64>,
    /// Terminal `h_ψ(x_K)` of each Eventually backup with a plan.
    pub terminal_h: Vec<(usize, f64)>,
    /// MPC status of each Eventually backup that ran.
    pub backups: Vec<(usize, BackupStatus)>,
    /// Whether the braking backup was used.
    pub brake: bool,
    /// Filter QP status.
    pub qp: QpStatus,
    /// Filter rows.
    pub rows: usize,
    /// Wall time of backups and sensitivities.
    pub backup_time: Duration,
    /// Wall time of the filter.
    pub filter_time: Duration,
    /// Wall time of the whole control step.
    pub step_time: Duration,
}

/// One backup trajectory as recorded at a control step.
#[derive(Debug, Clone)]
pub struct BackupRecord {
    /// Control step index.
    pub step: usize,
    /// Task part index, `None` for the braking backup.
    pub part: Option<usize>,
    /// Time of node 0.
    pub start_time: f64,
    /// Stage length `Δ`.
    pub stage_dt: f64,
    /// States `x_0..x_K`, row-major.
    pub states: Vec<f64>,
}

/// A finished run.
#[derive(Debug, Clone)]
pub struct Run {
    /// State names.
    pub state_names: Vec<String>,
    /// Input names.
    pub input_names: Vec<String>,
    /// One record per control step.
    pub steps: Vec<StepRecord>,
    /// The final state at the end time.
    pub final_state: Vec<f64>,
    /// The end time.
    pub final_time: f64,
    /// Times of every integration substep (and the control instants), for the monitor.
    pub sample_times: Vec<f64>,
    /// States at `sample_times`, row-major.
    pub samples: Vec<f64>,
    /// Every backup trajectory.
    pub backups: Vec<BackupRecord>,
    /// Fallback events over the run.
    pub fallbacks: FallbackCounts,
    /// Always parts violated at their window's start (Assumption 1), judged on the samples.
    pub window_start_violations: Vec<crate::monitor::WindowStartViolation>,
}

/// Why a run stopped early.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// A NaN or infinity appeared.
    #[error("non-finite {what} at step {step} (t = {t}): {values:?}")]
    NonFinite {
        /// `state`, `reference input` or `filtered input`.
        what: &'static str,
        /// Step index.
        step: usize,
        /// Time.
        t: f64,
        /// The offending vector.
        values: Vec<f64>,
    },
    /// Wrong initial state length or a bad duration.
    #[error("{0}")]
    Setup(String),
}

/// Runs the closed loop from `x0` for `duration` seconds.
pub fn simulate<P: Plant + ?Sized, R: Reference + ?Sized>(
    plant: &P,
    filter: &mut SafetyFilter,
    reference: &R,
    x0: &[f64],
    duration: f64,
) -> Result<Run, SimError> {
    let (n, m) = (plant.state_dim(), plant.input_dim());
    if x0.len() != n {
        return Err(SimError::Setup(format!(
            "initial state has {} entries, the model has {n} states",
            x0.len()
        )));
    }
    if !(duration.is_finite() && duration > 0.0) {
        return Err(SimError::Setup(format!(
            "duration must be positive and finite, got {duration}"
        )));
    }
    check_finite("state", 0, 0.0, x0)?;
    let dt = filter.settings().dt;
    let substeps = filter.settings().substeps;
    let steps = (duration / dt - 1e-9).ceil() as usize;
    let mut run = Run {
        state_names: plant.state_names().to_vec(),
        input_names: plant.input_names().to_vec(),
        steps: Vec::with_capacity(steps),
        final_state: Vec::new(),
        final_time: 0.0,
        sample_times: Vec::with_capacity(steps * substeps + 1),
        samples: Vec::with_capacity((steps * substeps + 1) * n),
        backups: Vec::new(),
        fallbacks: FallbackCounts::default(),
        window_start_violations: Vec::new(),
    };
    let mut x = x0.to_vec();
    let (mut u, mut u_ref, mut next) = (vec![0.0; m], vec![0.0; m], vec![0.0; n]);
    run.sample_times.push(0.0);
    run.samples.extend_from_slice(&x);
    for step in 0..steps {
        let t = step as f64 * dt;
        let h = (dt).min(duration - t);
        reference.eval(t, &x, &mut u_ref);
        check_finite("reference input", step, t, &u_ref)?;
        let started = Instant::now();
        let report = filter.step(plant, t, &x, &u_ref, &mut u);
        let step_time = started.elapsed();
        check_finite("filtered input", step, t, &u)?;
        run.fallbacks.add(&report.events);
        record_backups(&mut run, filter, step, t, report.brake);
        run.steps.push(StepRecord {
            t,
            x: x.clone(),
            u: u.clone(),
            u_ref: u_ref.clone(),
            active: active_parts(filter, t),
            h: filter
                .task()
                .parts()
                .iter()
                .map(|p| p.formula.value(&x))
                .collect(),
            terminal_h: report.terminal_h,
            backups: report.backups,
            brake: report.brake,
            qp: report.qp,
            rows: report.rows,
            backup_time: report.backup_time,
            filter_time: report.filter_time,
            step_time,
        });
        let sub = h / substeps as f64;
        for s in 0..substeps {
            plant.step(&x, &u, sub, &mut next);
            std::mem::swap(&mut x, &mut next);
            check_finite("state", step + 1, t + (s + 1) as f64 * sub, &x)?;
            run.sample_times.push(if s + 1 == substeps {
                t + h
            } else {
                t + (s + 1) as f64 * sub
            });
            run.samples.extend_from_slice(&x);
        }
    }
    run.final_time = run.sample_times.last().copied().unwrap_or(0.0);
    run.window_start_violations =
        crate::monitor::window_start_violations(filter.task(), &run.sample_times, &run.samples);
    run.final_state = x;
    Ok(run)
}

fn check_finite(what: &'static str, step: usize, t: f64, v: &[f64]) -> Result<(), SimError> {
    if v.iter().all(|c| c.is_finite()) {
        Ok(())
    } else {
        Err(SimError::NonFinite {
            what,
            step,
            t,
            values: v.to_vec(),
        })
    }
}

fn active_parts(filter: &SafetyFilter, t: f64) -> Vec<usize> {
    let mut active: Vec<usize> = filter
        .task()
        .parts()
        .iter()
        .enumerate()
        .filter(|(_, p)| p.op == Temporal::Always && p.in_window(t))
        .map(|(i, _)| i)
        .collect();
    active.extend(
        filter
            .backups()
            .iter()
            .filter(|b| filter.is_running(b, t))
            .map(|b| b.part),
    );
    active.sort_unstable();
    active
}

fn record_backups(run: &mut Run, filter: &SafetyFilter, step: usize, t: f64, brake: bool) {
    let mut push = |part: Option<usize>, plan: &crate::backup::BackupPlan| {
        run.backups.push(BackupRecord {
            step,
            part,
            start_time: plan.start_time,
            stage_dt: plan.stage_dt,
            states: plan.states.clone(),
        })
    };
    for b in filter.backups() {
        if let (true, Some(plan)) = (filter.is_running(b, t), b.plan()) {
            push(Some(b.part), plan);
        }
    }
    if brake {
        push(None, filter.brake_plan());
    }
}
