//! Offline planning with a certificate: could *any* input trajectory within the bounds have met
//! the task from this start? (docs/plan.md)
//!
//! [`plan`] searches an open-loop input trajectory over the whole task from a scenario's initial
//! state, ignoring its reference, by sequential convex programming on the crate's conic machinery
//! ([`crate::solver::ConicProgram`]): one input held per block of control steps (about
//! [`PlanOptions::node_dt`] long), the states at the blocks' ends as decisions, the dynamics
//! linearized around the current plan's exact rollout (exact for linear plants), targets to be
//! inside kept exactly as second-order cones, obstacles linearized at the plan (a restriction of
//! the true constraint), every task row softened by a penalized slack, and steps accepted on the
//! true rollout's merit inside a trust region. Each Eventually part's reach time is a checkpoint
//! chosen from a small grid of its window ([`PlanOptions::reach_fractions`]); several
//! initializations pass each obstacle the plan first meets on either side.
//!
//! A plan counts only when it is **certified**: rolled out through the plant exactly as
//! [`crate::sim::simulate_with`] samples a run (the scenario's `controller.dt`, `sim.substeps`
//! steps per control period, the input held over each period) and judged satisfied by the
//! [`crate::monitor`]. The planner imposes its rows with a clearance margin
//! ([`PlanOptions::margins`]) and retries with the next margin when the monitor rejects the
//! rollout. `infeasible` is said only with a proof ([`Infeasibility`]): an Always part violated by
//! the start state inside its window, or a reachability bound (module `proof`, docs/plan.md).
//! Never because the search failed: that is [`PlanStatus::NotFound`].
//!
//! ```
//! use bcbf::plan::{plan, PlanOptions, PlanStatus};
//! use bcbf::scenario::Scenario;
//!
//! let scenario = Scenario::paper()?;
//! let outcome = plan(&scenario, &PlanOptions::default())?;
//! assert_eq!(outcome.status, PlanStatus::Certified);
//! assert!(outcome.verdict.as_ref().is_some_and(|v| v.satisfied));
//! let safety = plan(&scenario, &PlanOptions::default().with_safety_only(true))?;
//! assert_eq!(safety.status, PlanStatus::Certified);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! For a shrinking-horizon MPC, [`plan_from`] plans from any control instant and state, for the
//! parts still open, warm-started from a previous plan.

mod grid;
mod proof;
mod rows;
mod scp;

pub use proof::Infeasibility;

use crate::dynamics::Plant;
use crate::monitor::{self, Verdict};
use crate::scenario::Scenario;
use crate::spec::{Part, Task, Temporal};
use grid::Grid;
use scp::{PlanPart, Scp};
use std::time::{Duration, Instant};

/// Bad input to the planner.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// An option is out of its range.
    #[error("plan option {field}: {message}")]
    Options {
        /// The option's name.
        field: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The start (time or state) does not fit the scenario.
    #[error("plan start: {0}")]
    Start(String),
}

/// The planner's settings, with documented defaults ([`PlanOptions::default`]).
#[derive(Debug, Clone, PartialEq)]
pub struct PlanOptions {
    /// Plan for the Always parts only (`--safety-only`). Default `false`.
    pub safety_only: bool,
    /// Length of a block of control steps over which one input is held (rounded to a whole number
    /// of control periods, at least one). Default 0.1 s.
    pub node_dt: f64,
    /// Clearance margins δ tried in turn when the monitor rejects a plan, in the units of the
    /// predicates' components (docs/plan.md). Default `[0.01, 0.03, 0.1]`.
    pub margins: Vec<f64>,
    /// Where in each Eventually window the reach checkpoint is placed, as fractions of the window
    /// `a + f (b − a)`, tried in turn. Default `[0.6, 0.9, 0.3]`.
    pub reach_fractions: Vec<f64>,
    /// Convex solves per initialization and margin. Default 40.
    pub max_iterations: usize,
    /// Most initializations (reach schedules × obstacle sides) tried. Default 12.
    pub max_initializations: usize,
    /// Wall-time limit of the search (the certificate rollouts included); `None` for none. Default
    /// `None`, so that the answer does not depend on the machine's load: the search is bounded by
    /// [`PlanOptions::max_iterations`] and [`PlanOptions::max_initializations`].
    pub time_limit: Option<Duration>,
}

impl Default for PlanOptions {
    fn default() -> Self {
        PlanOptions {
            safety_only: false,
            node_dt: 0.1,
            margins: vec![0.01, 0.03, 0.1],
            reach_fractions: vec![0.6, 0.9, 0.3],
            max_iterations: 40,
            max_initializations: 12,
            time_limit: None,
        }
    }
}

impl PlanOptions {
    /// These options, planning for the Always parts only when `on`.
    #[must_use]
    pub fn with_safety_only(mut self, on: bool) -> Self {
        self.safety_only = on;
        self
    }

    /// These options with a block length of `node_dt` seconds.
    #[must_use]
    pub fn with_node_dt(mut self, node_dt: f64) -> Self {
        self.node_dt = node_dt;
        self
    }

    /// These options with a time limit (`None`: none).
    #[must_use]
    pub fn with_time_limit(mut self, limit: Option<Duration>) -> Self {
        self.time_limit = limit;
        self
    }

    /// Checks every option's range.
    pub fn validate(&self) -> Result<(), PlanError> {
        let fail = |field, message: String| Err(PlanError::Options { field, message });
        if !(self.node_dt.is_finite() && self.node_dt > 0.0) {
            return fail("node_dt", format!("must be positive, got {}", self.node_dt));
        }
        if self.margins.is_empty() || self.margins.iter().any(|d| !(d.is_finite() && *d > 0.0)) {
            return fail("margins", "must be one or more positive numbers".into());
        }
        if self.reach_fractions.is_empty()
            || self
                .reach_fractions
                .iter()
                .any(|f| !(0.0..=1.0).contains(f))
        {
            return fail(
                "reach_fractions",
                "must be one or more numbers in [0, 1]".into(),
            );
        }
        if self.max_iterations == 0 || self.max_initializations == 0 {
            return fail(
                "max_iterations",
                "iterations and initializations must be at least 1".into(),
            );
        }
        Ok(())
    }
}

/// Where a plan starts: a control instant, the state there, and the Eventually parts already met
/// (left out of the plan).
#[derive(Debug, Clone, PartialEq)]
pub struct Start {
    /// The start time, a multiple of `controller.dt`.
    pub time: f64,
    /// The state at `time`.
    pub state: Vec<f64>,
    /// Indices (into the task's parts) of Eventually parts already met.
    pub reached: Vec<usize>,
}

impl Start {
    /// The scenario's own start: time 0, its initial state, nothing met.
    pub fn initial(scenario: &Scenario) -> Self {
        Start {
            time: 0.0,
            state: scenario.initial_state.clone(),
            reached: Vec::new(),
        }
    }
}

/// What the planner concluded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlanStatus {
    /// A plan whose rollout at the scenario's sampling the monitor judged satisfied.
    Certified,
    /// No certified plan was found; the task may still be feasible.
    NotFound,
    /// Proven infeasible ([`PlanOutcome::infeasibility`] says why).
    Infeasible,
}

impl PlanStatus {
    /// `certified`, `not_found` or `infeasible`.
    pub fn name(self) -> &'static str {
        match self {
            PlanStatus::Certified => "certified",
            PlanStatus::NotFound => "not_found",
            PlanStatus::Infeasible => "infeasible",
        }
    }
}

/// A plan: one input per control step, and its rollout at every monitor sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The control instants `t_s`.
    pub step_times: Vec<f64>,
    /// The input of every control step (`m` each, row-major), held over the step.
    pub inputs: Vec<f64>,
    /// Every monitor sample's time: the start, then every substep.
    pub sample_times: Vec<f64>,
    /// The states at `sample_times` (`n` each, row-major).
    pub samples: Vec<f64>,
    /// The planner's block length in control steps.
    pub steps_per_block: usize,
}

impl Plan {
    /// The input held at time `t` (the last step's before the end, the first's before the
    /// start); `None` for an empty plan.
    pub fn input_at(&self, t: f64) -> Option<&[f64]> {
        let steps = self.step_times.len();
        if steps == 0 {
            return None;
        }
        let m = self.inputs.len() / steps;
        let s = self
            .step_times
            .partition_point(|&ts| ts <= t + 1e-12)
            .saturating_sub(1);
        Some(&self.inputs[s * m..(s + 1) * m])
    }
}

/// What the search did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlanStats {
    /// Convex solves.
    pub solves: usize,
    /// Initializations tried.
    pub initializations: usize,
    /// Monitor judgements of rollouts.
    pub certificates_tried: usize,
    /// The clearance margin δ of the certified plan (or the last tried).
    pub margin: f64,
    /// Blocks (planner nodes) and their length in control steps.
    pub blocks: usize,
    /// Control steps per block.
    pub steps_per_block: usize,
    /// Wall time of the whole call.
    pub elapsed: Duration,
}

/// The planner's answer.
#[derive(Debug, Clone)]
pub struct PlanOutcome {
    /// Certified, not found, or infeasible.
    pub status: PlanStatus,
    /// The task judged: the scenario's, its Always parts with `safety_only`, or the parts still
    /// open from a later start (windows clipped to start there).
    pub task: Task,
    /// The index in the scenario's task of each part of [`PlanOutcome::task`].
    pub task_parts: Vec<usize>,
    /// The monitor's verdict on the certified plan's rollout; for `not_found`, on the last
    /// rollout judged (if any).
    pub verdict: Option<Verdict>,
    /// The certified plan (for `not_found`, the last plan judged, if any).
    pub plan: Option<Plan>,
    /// The planned reach time of every Eventually part planned for, `(part, time)`, the part
    /// indexing the scenario's task.
    pub reach_times: Vec<(usize, f64)>,
    /// The proof, for `infeasible`.
    pub infeasibility: Option<Infeasibility>,
    /// What the search did.
    pub stats: PlanStats,
}

impl PlanOutcome {
    /// The task's robustness on the certified plan (`None` unless certified).
    pub fn robustness(&self) -> Option<f64> {
        match self.status {
            PlanStatus::Certified => self.verdict.as_ref().map(|v| v.robustness),
            _ => None,
        }
    }

    /// One line for a user: what was concluded, and why for `infeasible`.
    pub fn message(&self) -> String {
        match self.status {
            PlanStatus::Certified => format!(
                "certified plan: the monitor says satisfied (robustness {:.4})",
                self.robustness().unwrap_or(f64::NAN)
            ),
            PlanStatus::NotFound => {
                "no certified plan found; the task may still be feasible".to_string()
            }
            PlanStatus::Infeasible => format!(
                "infeasible: {}",
                self.infeasibility
                    .as_ref()
                    .map_or_else(String::new, |p| p.message.clone())
            ),
        }
    }
}

/// Plans `scenario` from its initial state at time 0 (see the module docs).
pub fn plan(scenario: &Scenario, options: &PlanOptions) -> Result<PlanOutcome, PlanError> {
    plan_from(scenario, &Start::initial(scenario), options, None)
}

/// Plans `scenario` from `start` to the scenario's end (its `duration`), for the parts still open
/// there: Always parts whose window has not ended (their windows clipped to start at
/// `start.time`) and Eventually parts neither ended nor listed in `start.reached`. `warm` (a
/// previous plan) is tried first as the initial guess.
pub fn plan_from(
    scenario: &Scenario,
    start: &Start,
    options: &PlanOptions,
    warm: Option<&Plan>,
) -> Result<PlanOutcome, PlanError> {
    let problem = Problem {
        plant: scenario.plant.as_ref(),
        model_kind: Some(&scenario.file.model.kind),
        task: &scenario.task,
        bounds: &scenario.bounds,
        dt: scenario.settings.dt,
        substeps: scenario.settings.substeps,
        duration: scenario.duration,
        solver: &scenario.settings.solver,
    };
    plan_problem(&problem, start, options, warm)
}

/// What the planner plans for, without a [`Scenario`]: the plant, the task, the input bounds and
/// the run's sampling (the online supervisor, [`crate::supervisor`], plans from this).
#[derive(Clone, Copy)]
pub struct Problem<'a> {
    /// The plant.
    pub plant: &'a dyn Plant,
    /// The model's kind as scenario files name it (`double_integrator`, …), for the
    /// reachability proofs; `None` skips them.
    pub model_kind: Option<&'a str>,
    /// The whole task (parts reached or ended are left out from a later start).
    pub task: &'a Task,
    /// The input bounds.
    pub bounds: &'a crate::settings::InputBounds,
    /// The control period.
    pub dt: f64,
    /// Integration (and monitor) substeps per control period.
    pub substeps: usize,
    /// The run's end time.
    pub duration: f64,
    /// The conic solver's settings.
    pub solver: &'a crate::settings::SolverSettings,
}

/// [`plan_from`] for a [`Problem`].
pub fn plan_problem(
    problem: &Problem<'_>,
    start: &Start,
    options: &PlanOptions,
    warm: Option<&Plan>,
) -> Result<PlanOutcome, PlanError> {
    let started = Instant::now();
    options.validate()?;
    let plant = problem.plant;
    let n = plant.state_dim();
    if start.state.len() != n || start.state.iter().any(|v| !v.is_finite()) {
        return Err(PlanError::Start(format!(
            "the state must be {n} finite numbers ({}), got {:?}",
            plant.state_names().join(", "),
            start.state
        )));
    }
    let dt = problem.dt;
    let steps = crate::sim::step_count(problem.duration, dt, crate::sim::MAX_STEPS).unwrap_or(1);
    // node_dt and dt are positive and finite (validated); the ratio is clamped to 1..=steps.
    let ratio = (options.node_dt / dt)
        .round()
        .clamp(1.0, steps.max(1) as f64);
    // Float checked: `ratio` is a whole number in 1..=steps.
    let per_block = ratio as usize;
    let grid = Grid::new(
        start.time,
        problem.duration,
        dt,
        problem.substeps,
        per_block,
    )
    .map_err(PlanError::Start)?;
    let (task, kept) = open_task(problem.task, start, options.safety_only)?;
    let mut outcome = PlanOutcome {
        status: PlanStatus::NotFound,
        task: task.clone(),
        task_parts: kept.clone(),
        verdict: None,
        plan: None,
        reach_times: Vec::new(),
        infeasibility: None,
        stats: PlanStats {
            blocks: grid.blocks(),
            steps_per_block: per_block,
            margin: options.margins[0],
            ..PlanStats::default()
        },
    };
    let skip: Vec<bool> = (0..problem.task.parts().len())
        .map(|k| !kept.contains(&k))
        .collect();
    let bounds = (&problem.bounds.lower[..], &problem.bounds.upper[..]);
    if let Some(proof) = problem.model_kind.and_then(|kind| {
        proof::prove(
            kind,
            plant,
            problem.task.parts(),
            &skip,
            (start.time, &start.state),
            bounds,
        )
    }) {
        outcome.status = PlanStatus::Infeasible;
        outcome.infeasibility = Some(proof);
        outcome.stats.elapsed = started.elapsed();
        return Ok(outcome);
    }
    let deadline = options.time_limit.map(|d| started + d);
    let parts = plan_parts(&task, &grid);
    let mut scp = Scp::new(
        plant,
        &grid,
        &start.state,
        problem.bounds,
        parts,
        problem.solver,
    );
    let guess = initial_guess(plant, &grid, &start.state, problem.bounds, warm);
    let search = Search {
        task: &task,
        options,
        deadline,
    };
    let found = search.run(&mut scp, &guess, &mut outcome.stats);
    outcome.stats.solves = scp.solves;
    outcome.reach_times = scp
        .parts
        .iter()
        .zip(task.parts())
        .enumerate()
        .filter(|(_, (_, p))| p.op == Temporal::Eventually)
        .map(|(k, (pp, _))| (kept[k], grid.time(pp.reach)))
        .collect();
    if let Some((verdict, plan)) = found {
        outcome.status = if verdict.satisfied {
            PlanStatus::Certified
        } else {
            PlanStatus::NotFound
        };
        outcome.verdict = Some(verdict);
        outcome.plan = Some(plan);
    }
    outcome.stats.elapsed = started.elapsed();
    Ok(outcome)
}

/// The task planned for and judged from `start`, with the index in the scenario's task of each of
/// its parts.
fn open_task(
    task: &Task,
    start: &Start,
    safety_only: bool,
) -> Result<(Task, Vec<usize>), PlanError> {
    let mut builder = Task::builder(task.state_names());
    let mut kept = Vec::new();
    for (k, part) in task.parts().iter().enumerate() {
        let open = part.b >= start.time - 1e-9
            && !(part.op == Temporal::Eventually && (safety_only || start.reached.contains(&k)));
        if open {
            let a = part.a.max(start.time);
            builder = builder.part(part.op, a, part.b.max(a), part.formula.clone(), part.lead);
            kept.push(k);
        }
    }
    let task = builder
        .build()
        .map_err(|e| PlanError::Start(format!("the open task: {e}")))?;
    Ok((task, kept))
}

/// The parts as the SCP imposes them: an Always part at every checkpoint whose control step meets
/// its window (and at the start, if the window holds it); an Eventually part with its candidate
/// reach checkpoints (the checkpoints inside its window).
fn plan_parts<'t>(task: &'t Task, grid: &Grid) -> Vec<PlanPart<'t>> {
    const EPS: f64 = 1e-9;
    task.parts()
        .iter()
        .map(|part: &'t Part| {
            let inside = |c: usize| {
                let t = grid.time(c);
                part.a - EPS <= t && t <= part.b + EPS
            };
            let checkpoints: Vec<usize> = (0..grid.checkpoints())
                .filter(|&c| match part.op {
                    Temporal::Eventually => inside(c),
                    Temporal::Always => {
                        inside(c)
                            || (c > 0 && grid.time(c - 1) < part.b - EPS && grid.time(c) > part.a)
                    }
                })
                .collect();
            PlanPart {
                op: part.op,
                formula: &part.formula,
                reach: checkpoints.first().copied().unwrap_or(0),
                checkpoints,
            }
        })
        .collect()
}

/// The first plan: a warm plan's inputs where given; else, for a nonlinear plant with a braking
/// policy, that policy's input at each block's start along its own rollout; else zero clamped into
/// the bounds.
fn initial_guess(
    plant: &dyn Plant,
    grid: &Grid,
    x0: &[f64],
    bounds: &crate::settings::InputBounds,
    warm: Option<&Plan>,
) -> Vec<f64> {
    let (n, m) = (plant.state_dim(), plant.input_dim());
    let blocks = grid.blocks();
    let mut inputs = vec![0.0; blocks * m];
    if let Some(warm) = warm {
        for b in 0..blocks {
            let t = grid.steps[grid.block_start[b]].0;
            if let Some(u) = warm.input_at(t) {
                inputs[b * m..(b + 1) * m].copy_from_slice(u);
            }
        }
    } else if let (false, Some(brake)) = (plant.is_linear(), plant.braking()) {
        let mut x = x0.to_vec();
        let mut jac = nalgebra::DMatrix::zeros(m, n);
        let mut next = vec![0.0; n];
        for b in 0..blocks {
            let u = &mut inputs[b * m..(b + 1) * m];
            brake.braking_input(&x, &bounds.lower, &bounds.upper, u, &mut jac);
            for s in grid.block_start[b]..grid.block_start[b + 1] {
                let sub = grid.steps[s].1 / grid.substeps as f64;
                for _ in 0..grid.substeps {
                    plant.step(&x, u, sub, &mut next);
                    std::mem::swap(&mut x, &mut next);
                }
            }
        }
    }
    for u in inputs.chunks_mut(m) {
        bounds.clamp(u);
    }
    inputs
}

/// The search over initializations and margins.
struct Search<'a> {
    task: &'a Task,
    options: &'a PlanOptions,
    deadline: Option<Instant>,
}

impl Search<'_> {
    fn out_of_time(&self) -> bool {
        self.deadline.is_some_and(|d| Instant::now() > d)
    }

    /// Tries the initializations in turn; returns the first certified plan's verdict and plan, or
    /// the last judged one.
    fn run(
        &self,
        scp: &mut Scp<'_>,
        guess: &[f64],
        stats: &mut PlanStats,
    ) -> Option<(Verdict, Plan)> {
        let mut last = None;
        let iterations = self.options.max_iterations;
        for &fraction in &self.options.reach_fractions {
            for part in &mut scp.parts {
                if part.op == Temporal::Eventually && !part.checkpoints.is_empty() {
                    let (a, b) = (
                        scp.grid.time(part.checkpoints[0]),
                        scp.grid.time(*part.checkpoints.last().unwrap_or(&0)),
                    );
                    let want = a + fraction * (b - a);
                    part.reach = *part
                        .checkpoints
                        .iter()
                        .min_by(|&&x, &&y| {
                            (scp.grid.time(x) - want)
                                .abs()
                                .total_cmp(&(scp.grid.time(y) - want).abs())
                        })
                        .unwrap_or(&0);
                }
            }
            // The relaxed phase: the targets (and the convex Always literals) only.
            scp.delta = self.options.margins[0];
            scp.set_inputs(guess);
            scp.iterate(true, iterations, self.deadline);
            let relaxed = scp.inputs.clone();
            let crossings = scp.crossings();
            // Natural linearization first, then each obstacle the relaxed plan enters passed on
            // either side (at most 3 obstacles' combinations).
            let combos = 1usize << crossings.len().min(3);
            let variants = std::iter::once(None).chain((0..combos).map(Some));
            for variant in variants {
                if stats.initializations >= self.options.max_initializations || self.out_of_time() {
                    return last;
                }
                stats.initializations += 1;
                scp.set_inputs(&relaxed);
                scp.hints = match variant {
                    None => Vec::new(),
                    Some(bits) => crossings
                        .iter()
                        .take(3)
                        .enumerate()
                        .map(|(k, h)| {
                            let mut h = h.clone();
                            h.side = if bits >> k & 1 == 0 { 1.0 } else { -1.0 };
                            h
                        })
                        .collect(),
                };
                for &delta in &self.options.margins {
                    scp.delta = delta;
                    stats.margin = delta;
                    if !scp.iterate(false, iterations, self.deadline) {
                        break;
                    }
                    stats.certificates_tried += 1;
                    let judged = certify(scp, self.task);
                    let satisfied = judged.as_ref().is_some_and(|(v, _)| v.satisfied);
                    if judged.is_some() {
                        last = judged;
                    }
                    if satisfied {
                        return last;
                    }
                }
                if crossings.is_empty() && variant.is_none() {
                    break;
                }
            }
        }
        last
    }
}

/// The certificate: the current plan rolled out at every monitor sample and judged by the monitor.
fn certify(scp: &Scp<'_>, task: &Task) -> Option<(Verdict, Plan)> {
    let grid = scp.grid;
    let (n, m) = (scp.plant.state_dim(), scp.plant.input_dim());
    let mut times = Vec::with_capacity(grid.steps.len() * grid.substeps + 1);
    let mut samples = Vec::with_capacity(times.capacity() * n);
    grid.samples(scp.plant, scp.x0, &scp.inputs, |_, t, x| {
        times.push(t);
        samples.extend_from_slice(x);
    });
    let verdict = monitor::evaluate(task, &times, &samples).ok()?;
    let mut inputs = Vec::with_capacity(grid.steps.len() * m);
    for &b in &grid.step_block {
        inputs.extend_from_slice(&scp.inputs[b * m..(b + 1) * m]);
    }
    let plan = Plan {
        step_times: grid.steps.iter().map(|s| s.0).collect(),
        inputs,
        sample_times: times,
        samples,
        steps_per_block: grid.block_start.get(1).copied().unwrap_or(1),
    };
    Some((verdict, plan))
}
