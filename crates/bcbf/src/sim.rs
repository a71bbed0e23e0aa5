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
    /// The run's sink failed (e.g. a file could not be written).
    #[error("{0}")]
    Sink(String),
}

/// The most control steps one run may have (`ceil(duration / dt)`), and the most monitor samples
/// (`steps · substeps + 1`): beyond them a scenario is refused when it is loaded, and
/// [`simulate_with`] refuses to start. A streamed run keeps none of its steps in memory, so these
/// bound its time and its files rather than its memory.
pub const MAX_STEPS: usize = 100_000_000;
/// See [`MAX_STEPS`].
pub const MAX_SAMPLES: usize = 1_000_000_000;
/// The most control steps a run collected in memory ([`simulate`], [`Run`]) may have: about 0.85 kB
/// each, so about 1.7 GB at the limit. Longer runs stream ([`simulate_with`]).
pub const MAX_COLLECTED_STEPS: usize = 2_000_000;

/// The number of control steps of a run of `duration` seconds at period `dt`, `ceil(duration /
/// dt)`, checked: both must be positive and finite, and the count at most `limit`.
pub fn step_count(duration: f64, dt: f64, limit: usize) -> Result<usize, String> {
    use crate::messages::number;
    if !(duration.is_finite() && duration > 0.0) {
        return Err(format!(
            "must be positive and finite, got {}",
            number(duration)
        ));
    }
    if !(dt.is_finite() && dt > 0.0) {
        return Err(format!(
            "controller.dt must be positive and finite, got {}",
            number(dt)
        ));
    }
    let steps = (duration / dt - 1e-9).ceil();
    if steps.is_nan() || steps > limit as f64 {
        return Err(format!(
            "{} s at controller.dt = {} s is {} control steps; must be ≤ {limit}",
            number(duration),
            number(dt),
            number(steps),
        ));
    }
    // Float checked: a finite count in 0..=limit (above).
    Ok(steps as usize)
}

/// Receives a run as it goes ([`simulate_with`]): every monitor sample, every control step and
/// every backup trajectory, in time order. A sink that fails (a full disk) stops the run with
/// [`SimError::Sink`].
pub trait RunSink {
    /// A monitor sample: the state `x` at time `t` (the initial state, then every integration
    /// substep).
    fn sample(&mut self, t: f64, x: &[f64]) -> Result<(), String>;
    /// A control step, after the filter ran and before the plant moves.
    fn step(&mut self, index: usize, record: &StepRecord) -> Result<(), String>;
    /// A backup trajectory of the step just reported.
    fn backup(&mut self, record: &BackupRecord) -> Result<(), String>;
}

/// How a streamed run ended ([`simulate_with`]).
#[derive(Debug, Clone, PartialEq)]
pub struct RunEnd {
    /// Control steps run.
    pub steps: usize,
    /// Monitor samples sent.
    pub samples: usize,
    /// The final state at the end time.
    pub final_state: Vec<f64>,
    /// The end time.
    pub final_time: f64,
    /// Fallback events over the run.
    pub fallbacks: FallbackCounts,
    /// Always parts violated at their window's start (Assumption 1), judged on the samples.
    pub window_start_violations: Vec<crate::monitor::WindowStartViolation>,
}

/// Runs the closed loop from `x0` for `duration` seconds and returns it whole. Runs of more than
/// [`MAX_COLLECTED_STEPS`] control steps are refused; stream them with [`simulate_with`].
pub fn simulate<P: Plant + ?Sized, R: Reference + ?Sized>(
    plant: &P,
    filter: &mut SafetyFilter,
    reference: &R,
    x0: &[f64],
    duration: f64,
) -> Result<Run, SimError> {
    simulate_under(
        plant,
        filter,
        reference,
        x0,
        duration,
        &Uncertainty::default(),
    )
}

/// [`simulate`] under [`Uncertainty`] ([`simulate_uncertain`], collected).
pub fn simulate_under<P: Plant + ?Sized, R: Reference + ?Sized>(
    plant: &P,
    filter: &mut SafetyFilter,
    reference: &R,
    x0: &[f64],
    duration: f64,
    uncertainty: &Uncertainty<'_>,
) -> Result<Run, SimError> {
    let steps = step_count(duration, filter.settings().dt, MAX_COLLECTED_STEPS).map_err(|e| {
        SimError::Setup(format!(
            "{e} in a run kept in memory; stream longer runs (sim::simulate_with)"
        ))
    })?;
    let substeps = filter.settings().substeps;
    let mut run = Run {
        state_names: plant.state_names().to_vec(),
        input_names: plant.input_names().to_vec(),
        steps: Vec::with_capacity(steps),
        final_state: Vec::new(),
        final_time: 0.0,
        sample_times: Vec::with_capacity(steps * substeps + 1),
        samples: Vec::with_capacity((steps * substeps + 1) * plant.state_dim()),
        backups: Vec::new(),
        fallbacks: FallbackCounts::default(),
        window_start_violations: Vec::new(),
    };
    let end = simulate_uncertain(
        plant,
        filter,
        reference,
        x0,
        duration,
        uncertainty,
        &mut run,
    )?;
    run.final_state = end.final_state;
    run.final_time = end.final_time;
    run.fallbacks = end.fallbacks;
    run.window_start_violations = end.window_start_violations;
    Ok(run)
}

impl RunSink for Run {
    fn sample(&mut self, t: f64, x: &[f64]) -> Result<(), String> {
        self.sample_times.push(t);
        self.samples.extend_from_slice(x);
        Ok(())
    }
    fn step(&mut self, _index: usize, record: &StepRecord) -> Result<(), String> {
        self.steps.push(record.clone());
        Ok(())
    }
    fn backup(&mut self, record: &BackupRecord) -> Result<(), String> {
        self.backups.push(record.clone());
        Ok(())
    }
}

/// A random perturbation of each state component: uniform on `[-bound, bound]` or zero-mean
/// Gaussian.
#[derive(Debug, Clone, PartialEq)]
pub enum Perturbation {
    /// Uniform on `[-bᵢ, bᵢ]` per component.
    Uniform(Vec<f64>),
    /// Zero-mean Gaussian with standard deviation `σᵢ` per component.
    Gaussian(Vec<f64>),
}

impl Perturbation {
    /// The number of components it perturbs.
    pub fn len(&self) -> usize {
        match self {
            Perturbation::Uniform(v) | Perturbation::Gaussian(v) => v.len(),
        }
    }

    /// Whether it perturbs no component.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn draw(&self, rng: &mut rand::rngs::ChaCha8Rng, out: &mut [f64]) {
        use rand::RngExt;
        match self {
            Perturbation::Uniform(b) => {
                for (o, &b) in out.iter_mut().zip(b) {
                    *o = if b > 0.0 {
                        rng.random_range(-b..=b)
                    } else {
                        0.0
                    };
                }
            }
            Perturbation::Gaussian(s) => {
                for (o, &s) in out.iter_mut().zip(s) {
                    let z: f64 = rng.sample(rand_distr::StandardNormal);
                    *o = s * z;
                }
            }
        }
    }
}

/// What makes a simulated run differ from the controller's world: a plant other than the
/// filter's model (mismatch), a disturbance added to `ẋ`, noise on the state the filter sees.
/// The monitor always judges the true state.
///
/// The disturbance `w` is drawn once per control period and held over its integration substeps;
/// each substep of length `δ` adds `w·δ` to the state after the plant's own step (first order in
/// `δ`). The noise `v` is drawn once per control step: the filter and the reference see `x + v`.
/// Both come from one seeded generator (ChaCha8), so a run is reproducible from its seed.
#[derive(Clone, Copy, Default)]
pub struct Uncertainty<'a> {
    /// The simulated plant, where it differs from the filter's model.
    pub plant: Option<&'a dyn Plant>,
    /// The disturbance on `ẋ`.
    pub disturbance: Option<&'a Perturbation>,
    /// The measurement noise.
    pub noise: Option<&'a Perturbation>,
    /// The generator's seed.
    pub seed: u64,
}

impl std::fmt::Debug for Uncertainty<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Uncertainty")
            .field("plant", &self.plant.map(|p| p.name().to_string()))
            .field("disturbance", &self.disturbance)
            .field("noise", &self.noise)
            .field("seed", &self.seed)
            .finish()
    }
}

/// Runs the closed loop from `x0` for `duration` seconds, handing every sample, step and backup
/// trajectory to `sink` as it goes; nothing of the run is kept here but the current state, so
/// memory does not grow with the run's length. Assumption 1 is judged on the fly
/// ([`crate::monitor::OnlineMonitor`]).
pub fn simulate_with<P: Plant + ?Sized, R: Reference + ?Sized>(
    plant: &P,
    filter: &mut SafetyFilter,
    reference: &R,
    x0: &[f64],
    duration: f64,
    sink: &mut dyn RunSink,
) -> Result<RunEnd, SimError> {
    simulate_uncertain(
        plant,
        filter,
        reference,
        x0,
        duration,
        &Uncertainty::default(),
        sink,
    )
}

/// [`simulate_with`] under [`Uncertainty`]: `model` is the filter's model, the plant integrated
/// is `uncertainty.plant` (or the model), and the filter sees the state with noise.
pub fn simulate_uncertain<P: Plant + ?Sized, R: Reference + ?Sized>(
    model: &P,
    filter: &mut SafetyFilter,
    reference: &R,
    x0: &[f64],
    duration: f64,
    uncertainty: &Uncertainty<'_>,
    sink: &mut dyn RunSink,
) -> Result<RunEnd, SimError> {
    use rand::SeedableRng;
    let (n, m) = (model.state_dim(), model.input_dim());
    for (what, p) in [
        ("disturbance", uncertainty.disturbance),
        ("noise", uncertainty.noise),
    ] {
        if let Some(p) = p.filter(|p| p.len() != n) {
            return Err(SimError::Setup(format!(
                "the {what} has {} components, the model has {n} states",
                p.len()
            )));
        }
    }
    if let Some(p) = uncertainty
        .plant
        .filter(|p| p.state_dim() != n || p.input_dim() != m)
    {
        return Err(SimError::Setup(format!(
            "the simulated plant has {} states and {} inputs, the model {n} and {m}",
            p.state_dim(),
            p.input_dim()
        )));
    }
    let mut disturbance_rng = rand::rngs::ChaCha8Rng::seed_from_u64(uncertainty.seed);
    disturbance_rng.set_stream(1);
    let mut noise_rng = rand::rngs::ChaCha8Rng::seed_from_u64(uncertainty.seed);
    noise_rng.set_stream(2);
    let (mut w, mut v, mut seen) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    if x0.len() != n {
        return Err(SimError::Setup(format!(
            "initial state has {} entries, the model has {n} states",
            x0.len()
        )));
    }
    let dt = filter.settings().dt;
    let substeps = filter.settings().substeps;
    let steps = step_count(duration, dt, MAX_STEPS)
        .map_err(|e| SimError::Setup(format!("duration: {e}")))?;
    if steps.saturating_mul(substeps) >= MAX_SAMPLES {
        return Err(SimError::Setup(format!(
            "{steps} control steps of {substeps} substeps are too many monitor samples; must be < {MAX_SAMPLES}"
        )));
    }
    check_finite("state", 0, 0.0, x0)?;
    let sink_err = SimError::Sink;
    let mut starts = crate::monitor::OnlineMonitor::new(filter.task());
    let mut fallbacks = FallbackCounts::default();
    let mut x = x0.to_vec();
    let (mut u, mut u_ref, mut next) = (vec![0.0; m], vec![0.0; m], vec![0.0; n]);
    let mut samples = 1;
    let mut final_time = 0.0;
    starts
        .push(0.0, &x)
        .map_err(|e| SimError::Setup(e.to_string()))?;
    sink.sample(0.0, &x).map_err(sink_err)?;
    // The supervisor's first plan, before the loop (as a real-time loop would make it).
    filter.prepare(model, 0.0, &x);
    for step in 0..steps {
        let t = step as f64 * dt;
        let h = (dt).min(duration - t);
        let measured: &[f64] = match uncertainty.noise {
            Some(noise) => {
                noise.draw(&mut noise_rng, &mut v);
                for ((s, &xi), &vi) in seen.iter_mut().zip(&x).zip(&v) {
                    *s = xi + vi;
                }
                &seen
            }
            None => &x,
        };
        reference.eval(t, measured, &mut u_ref);
        check_finite("reference input", step, t, &u_ref)?;
        let started = Instant::now();
        let report = filter.step(model, t, measured, &u_ref, &mut u);
        let step_time = started.elapsed();
        check_finite("filtered input", step, t, &u)?;
        fallbacks.add(&report.events);
        let record = StepRecord {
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
        };
        sink.step(step, &record).map_err(sink_err)?;
        send_backups(sink, filter, step, t, report.brake).map_err(sink_err)?;
        let sub = h / substeps as f64;
        if let Some(d) = uncertainty.disturbance {
            d.draw(&mut disturbance_rng, &mut w);
        }
        for s in 0..substeps {
            match uncertainty.plant {
                Some(plant) => plant.step(&x, &u, sub, &mut next),
                None => model.step(&x, &u, sub, &mut next),
            }
            if uncertainty.disturbance.is_some() {
                for (xi, &wi) in next.iter_mut().zip(&w) {
                    *xi += wi * sub;
                }
            }
            std::mem::swap(&mut x, &mut next);
            check_finite("state", step + 1, t + (s + 1) as f64 * sub, &x)?;
            let ts = if s + 1 == substeps {
                t + h
            } else {
                t + (s + 1) as f64 * sub
            };
            starts
                .push(ts, &x)
                .map_err(|e| SimError::Setup(e.to_string()))?;
            sink.sample(ts, &x).map_err(sink_err)?;
            samples += 1;
            final_time = ts;
        }
    }
    Ok(RunEnd {
        steps,
        samples,
        final_state: x,
        final_time,
        fallbacks,
        window_start_violations: starts.violations().to_vec(),
    })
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

/// The task parts active at `t` after the filter's step at `t` (0-based, in task order): Always
/// parts inside their window and Eventually parts whose backup runs ([`StepRecord::active`]).
pub fn active_parts(filter: &SafetyFilter, t: f64) -> Vec<usize> {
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

fn send_backups(
    sink: &mut dyn RunSink,
    filter: &SafetyFilter,
    step: usize,
    t: f64,
    brake: bool,
) -> Result<(), String> {
    let record = |part: Option<usize>, plan: &crate::backup::BackupPlan| BackupRecord {
        step,
        part,
        start_time: plan.start_time,
        stage_dt: plan.stage_dt,
        states: plan.states.clone(),
    };
    for b in filter.backups() {
        if let (true, Some(plan)) = (filter.is_running(b, t), b.plan()) {
            sink.backup(&record(Some(b.part), plan))?;
        }
    }
    if brake {
        sink.backup(&record(None, filter.brake_plan()))?;
    }
    Ok(())
}
