//! The remaining-task supervisor (docs/method.md, "Remaining-task supervisor").
//!
//! The backups of the construction guarantee one Eventually part at a time; none of them sees the
//! whole remaining task, so the filter can enter target `i` in a state from which target `i + 1`
//! is out of reach, or lose a plan it cannot find again. The supervisor closes that gap the way a
//! backup closes it for one part, with a backup for the *whole remaining task*: it keeps a
//! **committed plan**, an input for every control step to the task's end ([`planned_duration`])
//! whose rollout through the model, sampled exactly as [`crate::sim::simulate_with`] samples a
//! run, meets every part still open (every Always part, every Eventually part not yet reached).
//! Each step it checks the filter's input `u_f`:
//!
//! 1. `u_f` followed by the committed plan (each later input corrected by a tracking gain towards
//!    the plan's states) is rolled out and judged with the monitor's semantics; if it meets the
//!    remaining task, `u_f` is applied and that rollout becomes the committed plan;
//! 2. else, at most once every [`Supervisor::REPLAN_EVERY`] steps, the planner
//!    ([`crate::plan::plan_problem`], warm-started from the committed plan) looks for a new plan
//!    from the state `u_f` leads to; a certified one makes `u_f` acceptable (counted as
//!    `supervisor_replanned`);
//! 3. else `u_c + λ (u_f − u_c)` is tried for λ = ½, ¼ (`supervisor_blended`), `u_c` the
//!    committed plan's input;
//! 4. else `u_c` itself is applied (`supervisor_plan_input`): it meets the remaining task by
//!    construction when the state is the one the plan predicted.
//!
//! So, for a plant that is the model, once a certified plan is committed the run meets every part
//! still open at that moment, whatever the filter does (recursive feasibility of the remaining
//! task). When no certified plan of the whole remaining task is found, one of its Always parts
//! alone is kept the same way (safety before liveness); when none is, the filter's input is
//! applied unsupervised (`supervisor_no_plan`) and a plan is looked for again later.

use crate::dynamics::Plant;
use crate::plan::{plan_problem, Plan, PlanOptions, PlanStatus, Problem, Start};
use crate::settings::{InputBounds, SolverSettings};
use crate::spec::{Task, Temporal};
use nalgebra::DMatrix;

/// The monitor's time tolerance at a window's ends.
const TIME_EPS: f64 = 1e-9;

/// What the supervisor did at one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action {
    /// Nothing to supervise (no part open, or past the planned end).
    Idle,
    /// The filter's input kept: the remaining task stays certified with it.
    Kept,
    /// The filter's input kept after a new certified plan was found for it.
    Replanned,
    /// The filter's input moved towards the committed plan's; `λ` of the difference kept.
    Blended(f64),
    /// The committed plan's input applied.
    PlanInput,
    /// No certified plan: the filter's input applied unsupervised.
    NoPlan,
}

/// What the supervisor's checks cost over a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SupervisorStats {
    /// Candidates accepted by the quick check (rejoin segment only).
    pub quick_accepted: usize,
    /// Candidates rolled out to the planned end.
    pub full_rollouts: usize,
    /// Planner searches.
    pub searches: usize,
}

/// What the committed plan guarantees.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    /// Every part still open.
    Task,
    /// The Always parts alone (no plan of the whole remaining task was found).
    Safety,
}

/// A plan on the run's control grid: inputs of steps `s..`, states at instants `s..=steps`, and,
/// once judged, each part's extreme value over each step's samples inside its window and those
/// extremes accumulated to the planned end ([`planned_duration`]).
#[derive(Debug, Clone)]
struct Track {
    inputs: Vec<f64>,
    states: Vec<f64>,
    /// Per step and part: the least `h` (Always) or the greatest (Eventually) over the step's
    /// samples inside the part's window; `+∞` / `−∞` where none is.
    values: Vec<f64>,
    /// Per instant `k` and part: `values` accumulated over steps `k..`.
    suffix: Vec<f64>,
    /// Whether `values` and `suffix` describe `states`.
    judged: bool,
}

impl Track {
    fn new(steps: usize, n: usize, m: usize, parts: usize) -> Self {
        Track {
            inputs: vec![0.0; steps * m],
            states: vec![0.0; (steps + 1) * n],
            values: vec![0.0; steps * parts],
            suffix: vec![0.0; (steps + 1) * parts],
            judged: false,
        }
    }
}

/// The neutral value of a part's extreme: `+∞` for Always (a minimum), `−∞` for Eventually.
fn neutral(op: Temporal) -> f64 {
    match op {
        Temporal::Always => f64::INFINITY,
        Temporal::Eventually => f64::NEG_INFINITY,
    }
}

/// Two extremes of a part combined.
fn combine(op: Temporal, a: f64, b: f64) -> f64 {
    match op {
        Temporal::Always => a.min(b),
        Temporal::Eventually => a.max(b),
    }
}

/// The margin the committed plan's values must keep beyond the segment a candidate judges
/// sample by sample (the candidate rejoins the plan there to rounding, see `quick`).
const REJOIN_MARGIN: f64 = 1e-6;

/// How far the supervisor plans in a run of `duration` seconds: to the run's end or to the
/// task's last window end on the control grid (`⌈b/dt⌉·dt`), whichever comes first. Nothing is
/// open after the task's end, so a run longer than its task costs no more per step, and the
/// plans' memory is that of the task's length, not the run's.
pub fn planned_duration(task: &Task, dt: f64, duration: f64) -> f64 {
    let end = task.parts().iter().map(|p| p.b).fold(0.0, f64::max);
    let grid_end = (end / dt - 1e-9).ceil().max(1.0) * dt;
    duration.min(grid_end)
}

/// The remaining-task supervisor of one run (see the module docs).
#[derive(Debug, Clone)]
pub struct Supervisor {
    task: Task,
    bounds: InputBounds,
    solver: SolverSettings,
    dt: f64,
    substeps: usize,
    /// How far it plans ([`planned_duration`]).
    duration: f64,
    /// The run's own duration, which sets the length of its steps (`min(dt, duration − t)`), so
    /// that the supervisor's rollouts are sampled exactly as the run is.
    run_duration: f64,
    steps: usize,
    n: usize,
    m: usize,
    /// Tracking gain `u = u_plan + K (x − x_plan)` (`m × n`) for linear plants; `None` otherwise.
    gain: Option<DMatrix<f64>>,
    /// For linear plants: the least-norm input corrections over the [`Supervisor::REJOIN_STEPS`]
    /// steps after a deviation `e` that bring the state back onto the plan, `δ = M e`
    /// (`REJOIN_STEPS·m × n`); `None` otherwise.
    rejoin: Option<DMatrix<f64>>,
    /// The quick candidate's inputs, states and values over its rejoin segment.
    quick_inputs: Vec<f64>,
    quick_states: Vec<f64>,
    quick_values: Vec<f64>,
    delta: Vec<f64>,
    deviation: Vec<f64>,
    options: PlanOptions,
    reached: Vec<bool>,
    committed: Track,
    candidate: Track,
    fresh: Track,
    /// The committed plan covers steps `from..` (`None`: no plan).
    from: Option<usize>,
    level: Level,
    last_attempt: Option<usize>,
    /// Plans searched from a state of the run (not counting those after a candidate input).
    searched: usize,
    /// Eventually parts the candidate reaches within its first control step.
    first_reach: Vec<bool>,
    committed_reach: Vec<bool>,
    closed: Vec<bool>,
    judged_parts: Vec<bool>,
    stats: SupervisorStats,
    x: Vec<f64>,
    next: Vec<f64>,
    first: Vec<f64>,
    u_plan: Vec<f64>,
}

impl Supervisor {
    /// Most steps between two searches for a new plan for the filter's input.
    pub const REPLAN_EVERY: usize = 5;

    /// Control steps over which a linear plant's candidate is brought back onto the committed
    /// plan by the least-norm correction (the quick check).
    pub const REJOIN_STEPS: usize = 10;

    /// A supervisor for `task` on `plant`, for a run of `duration` seconds sampled at `dt` with
    /// `substeps` integration steps per period (it plans to [`planned_duration`]).
    pub fn new<P: Plant + ?Sized>(
        plant: &P,
        task: Task,
        bounds: InputBounds,
        solver: SolverSettings,
        dt: f64,
        substeps: usize,
        duration: f64,
    ) -> Self {
        let (n, m) = (plant.state_dim(), plant.input_dim());
        let run_duration = duration;
        let duration = planned_duration(&task, dt, duration);
        let steps = crate::sim::step_count(duration, dt, crate::sim::MAX_STEPS).unwrap_or(0);
        let parts = task.parts().len();
        let rejoin_steps = Self::REJOIN_STEPS;
        Supervisor {
            gain: plant
                .is_linear()
                .then(|| tracking_gain(plant, dt, substeps))
                .flatten(),
            rejoin: plant
                .is_linear()
                .then(|| rejoin_operator(plant, dt, substeps, rejoin_steps))
                .flatten(),
            quick_inputs: vec![0.0; (rejoin_steps + 1) * m],
            quick_states: vec![0.0; (rejoin_steps + 2) * n],
            quick_values: vec![0.0; (rejoin_steps + 1) * parts],
            delta: vec![0.0; rejoin_steps * m],
            deviation: vec![0.0; n],
            task,
            bounds,
            solver,
            dt,
            substeps: substeps.max(1),
            duration,
            run_duration,
            steps,
            n,
            m,
            options: PlanOptions {
                margins: vec![0.01, 0.03],
                max_iterations: 12,
                max_initializations: 2,
                ..PlanOptions::default()
            },
            reached: vec![false; parts],
            committed: Track::new(steps, n, m, parts),
            candidate: Track::new(steps, n, m, parts),
            fresh: Track::new(steps, n, m, parts),
            from: None,
            level: Level::Task,
            last_attempt: None,
            searched: 0,
            first_reach: vec![false; parts],
            committed_reach: vec![false; parts],
            closed: vec![false; parts],
            judged_parts: vec![false; parts],
            stats: SupervisorStats::default(),
            x: vec![0.0; n],
            next: vec![0.0; n],
            first: vec![0.0; m],
            u_plan: vec![0.0; m],
        }
    }

    /// The run's duration. The supervisor plans to its end or to the task's last window end on
    /// the control grid, whichever comes first ([`planned_duration`]).
    pub fn set_duration(&mut self, duration: f64) {
        self.run_duration = duration;
        let duration = planned_duration(&self.task, self.dt, duration);
        let steps = crate::sim::step_count(duration, self.dt, crate::sim::MAX_STEPS).unwrap_or(0);
        self.duration = duration;
        self.steps = steps;
        let parts = self.task.parts().len();
        for track in [&mut self.committed, &mut self.candidate, &mut self.fresh] {
            *track = Track::new(steps, self.n, self.m, parts);
        }
        self.reset();
    }

    /// The control steps the supervisor plans over ([`planned_duration`] on the control grid).
    pub fn planned_steps(&self) -> usize {
        self.steps
    }

    /// What the checks cost so far.
    pub fn stats(&self) -> SupervisorStats {
        self.stats
    }

    /// What the committed plan guarantees (`None`: no plan).
    pub fn level(&self) -> Option<Level> {
        self.from.map(|_| self.level)
    }

    /// Forgets the committed plan and the parts reached (a new run).
    pub fn reset(&mut self) {
        self.from = None;
        self.level = Level::Task;
        self.last_attempt = None;
        self.searched = 0;
        self.stats = SupervisorStats::default();
        self.reached.iter_mut().for_each(|r| *r = false);
    }

    /// Checks the filter's input `u` at time `t` and state `x`, and changes it if the remaining
    /// task needs it (see the module docs).
    pub fn supervise(&mut self, plant: &dyn Plant, t: f64, x: &[f64], u: &mut [f64]) -> Action {
        let Some(s) = self.step_index(t) else {
            return Action::Idle;
        };
        // The parts the last accepted input reached on its way here (when the state is the one
        // it predicted), and those reached at this instant.
        if self.from == Some(s) && self.on_plan(s, x) {
            for (r, &c) in self.reached.iter_mut().zip(&self.committed_reach) {
                *r |= c;
            }
        }
        self.mark_reached(t, x);
        if !self.any_open(t) {
            return Action::Idle;
        }
        if self.from != Some(s) {
            self.from = None;
            if !self.may_search(s) || !self.plan_here(plant, s, x) {
                return Action::NoPlan;
            }
        }
        // 1. The filter's input, the committed plan after it.
        self.first.copy_from_slice(u);
        if self.check(plant, s, x) {
            return Action::Kept;
        }
        // 2. A new plan after the filter's input.
        if self.may_search(s) {
            self.last_attempt = Some(s);
            if s + 1 < self.steps
                && self.plan_after_first(plant, s, x)
                && self.judge(plant, s, x, true)
            {
                self.accept(s);
                return Action::Replanned;
            }
        }
        // 3. Part of the way towards the plan's input.
        self.plan_input(s, x);
        for lambda in [0.5, 0.25] {
            for ((f, &p), &uf) in self.first.iter_mut().zip(&self.u_plan).zip(u.iter()) {
                *f = p + lambda * (uf - p);
            }
            self.bounds.clamp(&mut self.first);
            if self.check(plant, s, x) {
                u.copy_from_slice(&self.first);
                return Action::Blended(lambda);
            }
        }
        // 4. The plan's own input.
        self.first.copy_from_slice(&self.u_plan);
        if self.check(plant, s, x) {
            u.copy_from_slice(&self.first);
            return Action::PlanInput;
        }
        // The state left the plan (a plant unlike the model, a disturbance): a plan from here.
        if self.plan_here(plant, s, x) {
            self.first
                .copy_from_slice(&self.committed.inputs[s * self.m..(s + 1) * self.m]);
            if self.judge(plant, s, x, false) {
                self.accept(s);
                u.copy_from_slice(&self.first);
                return Action::PlanInput;
            }
        }
        self.from = None;
        Action::NoPlan
    }

    /// Makes the run's first plan from `x` at time `t` ahead of the control loop (the planner's
    /// whole search, which can take long: milliseconds on the paper scenario, up to seconds on
    /// harder tasks), so that the first control step does not; [`crate::sim`] calls it before a
    /// run's first step. Returns whether a plan is committed (or nothing is left to plan for).
    /// Without it, the first [`Supervisor::supervise`] makes that plan.
    pub fn prepare(&mut self, plant: &dyn Plant, t: f64, x: &[f64]) -> bool {
        let Some(s) = self.step_index(t) else {
            return false;
        };
        self.mark_reached(t, x);
        if !self.any_open(t) || self.from == Some(s) {
            return true;
        }
        self.plan_here(plant, s, x)
    }

    /// Marks the Eventually parts whose target holds at `x`, inside their window at `t`.
    fn mark_reached(&mut self, t: f64, x: &[f64]) {
        for (k, part) in self.task.parts().iter().enumerate() {
            if part.op == Temporal::Eventually
                && t >= part.a - TIME_EPS
                && t <= part.b + TIME_EPS
                && part.formula.value(x) >= 0.0
            {
                self.reached[k] = true;
            }
        }
    }

    /// The control step of `t`, if it is one of the run's.
    fn step_index(&self, t: f64) -> Option<usize> {
        let s = (t / self.dt).round();
        if !(s.is_finite() && s >= 0.0) {
            return None;
        }
        // Float checked: finite, non-negative, a whole number.
        let s = s as usize;
        (s < self.steps).then_some(s)
    }

    /// Whether `x` is the committed plan's state at step `s`.
    fn on_plan(&self, s: usize, x: &[f64]) -> bool {
        let planned = &self.committed.states[s * self.n..(s + 1) * self.n];
        planned
            .iter()
            .zip(x)
            .all(|(p, v)| (p - v).abs() <= 1e-9 * (1.0 + p.abs()))
    }

    /// Whether some part is still open at `t` for the current level.
    fn any_open(&self, t: f64) -> bool {
        self.task.parts().iter().enumerate().any(|(k, part)| {
            part.b + TIME_EPS >= t
                && match part.op {
                    Temporal::Always => true,
                    Temporal::Eventually => !self.reached[k],
                }
        })
    }

    fn may_search(&self, s: usize) -> bool {
        self.last_attempt
            .is_none_or(|last| s >= last + Self::REPLAN_EVERY || s < last)
    }

    /// The committed plan's input at step `s`, corrected towards its state.
    fn plan_input(&mut self, s: usize, x: &[f64]) {
        let (n, m) = (self.n, self.m);
        self.u_plan
            .copy_from_slice(&self.committed.inputs[s * m..(s + 1) * m]);
        if let Some(k) = &self.gain {
            let planned = &self.committed.states[s * n..(s + 1) * n];
            for i in 0..m {
                self.u_plan[i] += (0..n).map(|j| k[(i, j)] * (x[j] - planned[j])).sum::<f64>();
            }
        }
        self.bounds.clamp(&mut self.u_plan);
    }

    fn accept(&mut self, s: usize) {
        std::mem::swap(&mut self.committed, &mut self.candidate);
        self.committed_reach.copy_from_slice(&self.first_reach);
        self.from = Some(s + 1);
    }

    /// The planner's problem for this run.
    fn problem<'a>(&'a self, plant: &'a dyn Plant) -> Problem<'a> {
        Problem {
            plant,
            model_kind: None,
            task: &self.task,
            bounds: &self.bounds,
            dt: self.dt,
            substeps: self.substeps,
            duration: self.duration,
            solver: &self.solver,
        }
    }

    /// The start of a plan at step `s` from `x`.
    fn start(&self, s: usize, x: &[f64]) -> Start {
        Start {
            time: s as f64 * self.dt,
            state: x.to_vec(),
            reached: (0..self.reached.len())
                .filter(|&k| self.reached[k])
                .collect(),
        }
    }

    /// The committed plan as a warm start from step `s` on.
    fn warm(&self, s: usize) -> Option<Plan> {
        let from = self.from?.min(s);
        let m = self.m;
        Some(Plan {
            step_times: (from..self.steps).map(|k| k as f64 * self.dt).collect(),
            inputs: self.committed.inputs[from * m..].to_vec(),
            sample_times: Vec::new(),
            samples: Vec::new(),
            steps_per_block: 1,
        })
    }

    /// Runs the planner from step `s` at `x`; a certified plan is written into `fresh` from step
    /// `s` on. Tries the whole remaining task, then, if `lowest` is [`Level::Safety`], its Always
    /// parts alone. `options` replaces the online search's limits.
    fn search(
        &mut self,
        plant: &dyn Plant,
        s: usize,
        x: &[f64],
        lowest: Level,
        options: Option<&PlanOptions>,
    ) -> Option<Level> {
        let start = self.start(s, x);
        let warm = self.warm(s);
        let levels: &[Level] = match lowest {
            Level::Task => &[Level::Task],
            Level::Safety => &[Level::Task, Level::Safety],
        };
        for &level in levels {
            self.stats.searches += 1;
            let options = options
                .unwrap_or(&self.options)
                .clone()
                .with_safety_only(level == Level::Safety);
            let Ok(outcome) = plan_problem(&self.problem(plant), &start, &options, warm.as_ref())
            else {
                continue;
            };
            if outcome.status != PlanStatus::Certified {
                continue;
            }
            let Some(plan) = outcome.plan else { continue };
            let (n, m) = (self.n, self.m);
            let count = plan.step_times.len();
            if s + count != self.steps || plan.inputs.len() != count * m {
                continue;
            }
            self.fresh.judged = false;
            self.fresh.inputs[s * m..].copy_from_slice(&plan.inputs);
            for k in 0..=count {
                let sample = k * self.substeps;
                if let Some(state) = plan.samples.get(sample * n..(sample + 1) * n) {
                    self.fresh.states[(s + k) * n..(s + k + 1) * n].copy_from_slice(state);
                }
            }
            return Some(level);
        }
        None
    }

    /// A plan from step `s` at `x` becomes the committed plan.
    fn plan_here(&mut self, plant: &dyn Plant, s: usize, x: &[f64]) -> bool {
        self.last_attempt = Some(s);
        // The run's first plan gets the planner's whole search; later ones its online limits.
        let full = (self.searched == 0).then(PlanOptions::default);
        self.searched += 1;
        match self.search(plant, s, x, Level::Safety, full.as_ref()) {
            Some(level) => {
                std::mem::swap(&mut self.committed, &mut self.fresh);
                self.level = level;
                self.from = Some(s);
                true
            }
            None => false,
        }
    }

    /// A plan from the state the candidate first input leads to (into `fresh`, from step `s + 1`),
    /// at the level already held.
    fn plan_after_first(&mut self, plant: &dyn Plant, s: usize, x: &[f64]) -> bool {
        self.x.copy_from_slice(x);
        let t = s as f64 * self.dt;
        let sub = self.dt.min(self.run_duration - t) / self.substeps as f64;
        for _ in 0..self.substeps {
            plant.step(&self.x, &self.first, sub, &mut self.next);
            std::mem::swap(&mut self.x, &mut self.next);
        }
        let next = self.x.clone();
        let level = self.level;
        self.search(plant, s + 1, &next, level, None) == Some(level)
    }

    /// Whether the candidate (`first` at step `s`, then the committed plan) meets the remaining
    /// task; if so it becomes the committed plan from step `s + 1` on. The quick check first, then
    /// the whole rollout.
    fn check(&mut self, plant: &dyn Plant, s: usize, x: &[f64]) -> bool {
        if self.quick(plant, s, x) {
            self.stats.quick_accepted += 1;
            return true;
        }
        self.stats.full_rollouts += 1;
        if self.judge(plant, s, x, false) {
            self.accept(s);
            return true;
        }
        false
    }

    /// Sets up a candidate's judgement: which parts are judged (Always parts always, Eventually
    /// parts not reached yet when the plan is of the whole task), none closed but the Eventually
    /// parts not judged, nothing reached in the first step yet.
    fn begin_judging(&mut self) {
        for (p, part) in self.task.parts().iter().enumerate() {
            let judged = match part.op {
                Temporal::Always => true,
                Temporal::Eventually => !self.reached[p] && self.level == Level::Task,
            };
            self.judged_parts[p] = judged;
            self.closed[p] = !judged;
            self.first_reach[p] = false;
        }
    }

    /// The quick check, for linear plants: `first` at step `s`, then over the next
    /// [`Supervisor::REJOIN_STEPS`] steps the committed inputs plus the least-norm correction that
    /// brings the state back onto the committed plan, judged sample by sample; beyond that the
    /// state is the plan's to rounding (checked to `1e-12` relative), so the plan's own values,
    /// kept from when it was judged, decide, with a margin of `1e-6` for the rounding. Accepts the
    /// candidate in place when it holds.
    fn quick(&mut self, plant: &dyn Plant, s: usize, x: &[f64]) -> bool {
        let l = Self::REJOIN_STEPS;
        let (n, m, parts) = (self.n, self.m, self.task.parts().len());
        if !self.committed.judged || s + 1 + l > self.steps {
            return false;
        }
        self.begin_judging();
        let Some(rejoin) = &self.rejoin else {
            return false;
        };
        // Every step of the segment a whole control period (the rejoin operator's).
        let last = (s + l) as f64 * self.dt;
        if self.dt.min(self.run_duration - last) != self.dt {
            return false;
        }
        let task = &self.task;
        self.quick_states[..n].copy_from_slice(x);
        self.x.copy_from_slice(x);
        for j in 0..=l {
            let k = s + j;
            let u = &mut self.quick_inputs[j * m..(j + 1) * m];
            if j == 0 {
                u.copy_from_slice(&self.first);
            } else {
                if j == 1 {
                    for (d, (xi, pi)) in self.deviation.iter_mut().zip(
                        self.x
                            .iter()
                            .zip(&self.committed.states[k * n..(k + 1) * n]),
                    ) {
                        *d = xi - pi;
                    }
                    for (r, d) in self.delta.iter_mut().enumerate() {
                        *d = (0..n)
                            .map(|c| rejoin[(r, c)] * self.deviation[c])
                            .sum::<f64>();
                    }
                }
                for (i, ui) in u.iter_mut().enumerate() {
                    let v = self.committed.inputs[k * m + i] + self.delta[(j - 1) * m + i];
                    if !(self.bounds.lower[i]..=self.bounds.upper[i]).contains(&v) {
                        return false;
                    }
                    *ui = v;
                }
            }
            let t = k as f64 * self.dt;
            let sub = self.dt / self.substeps as f64;
            let values = &mut self.quick_values[j * parts..(j + 1) * parts];
            for (v, part) in values.iter_mut().zip(task.parts()) {
                *v = neutral(part.op);
            }
            for i in 0..self.substeps {
                plant.step(&self.x, u, sub, &mut self.next);
                std::mem::swap(&mut self.x, &mut self.next);
                let ts = if i + 1 == self.substeps {
                    t + self.dt
                } else {
                    t + (i + 1) as f64 * sub
                };
                for (p, part) in task.parts().iter().enumerate() {
                    if !self.judged_parts[p] || ts < part.a - TIME_EPS || ts > part.b + TIME_EPS {
                        continue;
                    }
                    let value = part.formula.value(&self.x);
                    values[p] = combine(part.op, values[p], value);
                    match part.op {
                        Temporal::Always if value < 0.0 => return false,
                        Temporal::Eventually if value >= 0.0 && !self.closed[p] => {
                            self.closed[p] = true;
                            if j == 0 {
                                self.first_reach[p] = true;
                            }
                        }
                        _ => {}
                    }
                }
            }
            self.quick_states[(j + 1) * n..(j + 2) * n].copy_from_slice(&self.x);
        }
        // Back on the plan?
        let end = s + 1 + l;
        let planned = &self.committed.states[end * n..(end + 1) * n];
        if !planned
            .iter()
            .zip(&self.x)
            .all(|(p, v)| (p - v).abs() <= 1e-12 * (1.0 + p.abs()))
        {
            return false;
        }
        // Beyond the segment: the plan's own values, with the rounding margin.
        for (p, part) in task.parts().iter().enumerate() {
            let rest = self.committed.suffix[end * parts + p];
            let holds = match part.op {
                Temporal::Always => rest >= REJOIN_MARGIN,
                Temporal::Eventually => self.closed[p] || rest >= REJOIN_MARGIN,
            };
            if !holds {
                return false;
            }
        }
        // Accepted: the segment replaces the plan's, the accumulated values are redone over it.
        let c = &mut self.committed;
        c.inputs[s * m..(end) * m].copy_from_slice(&self.quick_inputs[..(l + 1) * m]);
        c.states[s * n..end * n].copy_from_slice(&self.quick_states[..(l + 1) * n]);
        c.values[s * parts..end * parts].copy_from_slice(&self.quick_values[..(l + 1) * parts]);
        for k in (s..end).rev() {
            for (p, part) in task.parts().iter().enumerate() {
                c.suffix[k * parts + p] = combine(
                    part.op,
                    c.values[k * parts + p],
                    c.suffix[(k + 1) * parts + p],
                );
            }
        }
        self.committed_reach.copy_from_slice(&self.first_reach);
        self.from = Some(s + 1);
        true
    }

    /// Rolls out the candidate (`first` at step `s`, then the committed plan, or the `fresh` one,
    /// each input corrected by the tracking gain) from `x`, into `candidate`, and judges the parts
    /// still open with the monitor's semantics on every sample after `t`, recording each step's
    /// values (`Track::values`, `Track::suffix`).
    fn judge(&mut self, plant: &dyn Plant, s: usize, x: &[f64], fresh: bool) -> bool {
        let (n, m) = (self.n, self.m);
        self.begin_judging();
        let parts = self.task.parts();
        let count = parts.len();
        let judged = &self.judged_parts;
        let base = if fresh { &self.fresh } else { &self.committed };
        let cand = &mut self.candidate;
        cand.judged = false;
        cand.states[s * n..(s + 1) * n].copy_from_slice(x);
        self.x.copy_from_slice(x);
        for k in s..self.steps {
            let u = &mut cand.inputs[k * m..(k + 1) * m];
            if k == s {
                u.copy_from_slice(&self.first);
            } else {
                u.copy_from_slice(&base.inputs[k * m..(k + 1) * m]);
                if let Some(gain) = &self.gain {
                    let planned = &base.states[k * n..(k + 1) * n];
                    for (i, ui) in u.iter_mut().enumerate() {
                        *ui += (0..n)
                            .map(|j| gain[(i, j)] * (self.x[j] - planned[j]))
                            .sum::<f64>();
                    }
                    self.bounds.clamp(u);
                }
            }
            let t = k as f64 * self.dt;
            let h = self.dt.min(self.run_duration - t);
            let sub = h / self.substeps as f64;
            let values = &mut cand.values[k * count..(k + 1) * count];
            for (v, part) in values.iter_mut().zip(parts) {
                *v = neutral(part.op);
            }
            for j in 0..self.substeps {
                plant.step(&self.x, u, sub, &mut self.next);
                std::mem::swap(&mut self.x, &mut self.next);
                let ts = if j + 1 == self.substeps {
                    t + h
                } else {
                    t + (j + 1) as f64 * sub
                };
                for (p, part) in parts.iter().enumerate() {
                    if !judged[p] || ts < part.a - TIME_EPS || ts > part.b + TIME_EPS {
                        if ts > part.b + TIME_EPS && !self.closed[p] {
                            if part.op == Temporal::Eventually {
                                return false;
                            }
                            self.closed[p] = true;
                        }
                        continue;
                    }
                    let value = part.formula.value(&self.x);
                    values[p] = combine(part.op, values[p], value);
                    match part.op {
                        Temporal::Always if value < 0.0 => return false,
                        Temporal::Eventually if value >= 0.0 && !self.closed[p] => {
                            self.closed[p] = true;
                            if k == s {
                                self.first_reach[p] = true;
                            }
                        }
                        _ => {}
                    }
                }
            }
            cand.states[(k + 1) * n..(k + 2) * n].copy_from_slice(&self.x);
        }
        if !parts
            .iter()
            .zip(&self.closed)
            .all(|(p, &c)| c || p.op == Temporal::Always)
        {
            return false;
        }
        let end = self.steps;
        for (p, part) in parts.iter().enumerate() {
            cand.suffix[end * count + p] = neutral(part.op);
        }
        for k in (s..end).rev() {
            for (p, part) in parts.iter().enumerate() {
                cand.suffix[k * count + p] = combine(
                    part.op,
                    cand.values[k * count + p],
                    cand.suffix[(k + 1) * count + p],
                );
            }
        }
        cand.judged = true;
        true
    }
}

/// The least-norm corrections `δ₁ … δ_L` (stacked, `L·m`) of the inputs over `L` control periods
/// after a deviation `e` of a linear plant's state that bring it back to zero deviation,
/// `Σ_j A^{L−j} B δ_j = −A^L e`: `δ = M e` with `M = −Cᵀ (C Cᵀ)⁻¹ A^L`, `C = [A^{L−1}B … AB B]`;
/// `None` if the plant is not controllable in `L` steps.
fn rejoin_operator<P: Plant + ?Sized>(
    plant: &P,
    dt: f64,
    substeps: usize,
    l: usize,
) -> Option<DMatrix<f64>> {
    let (a, b) = period_matrices(plant, dt, substeps);
    let (n, m) = (b.nrows(), b.ncols());
    let mut c = DMatrix::zeros(n, l * m);
    let mut power = DMatrix::<f64>::identity(n, n);
    for j in (0..l).rev() {
        c.view_mut((0, j * m), (n, m)).copy_from(&(&power * &b));
        power = &a * &power;
    }
    let gram = &c * c.transpose();
    let chol = gram.cholesky()?;
    let m_op = -(c.transpose() * chol.solve(&power));
    m_op.iter().all(|v| v.is_finite()).then_some(m_op)
}

/// A linear plant's one-period matrices `x⁺ = A x + B u` over `substeps` substeps of `dt`.
fn period_matrices<P: Plant + ?Sized>(
    plant: &P,
    dt: f64,
    substeps: usize,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let (n, m) = (plant.state_dim(), plant.input_dim());
    let substeps = substeps.max(1);
    let (x, u) = (vec![0.0; n], vec![0.0; m]);
    let (mut a_sub, mut b_sub) = (DMatrix::zeros(n, n), DMatrix::zeros(n, m));
    plant.step_jacobians(&x, &u, dt / substeps as f64, &mut a_sub, &mut b_sub);
    let (mut a, mut b) = (DMatrix::identity(n, n), DMatrix::zeros(n, m));
    for _ in 0..substeps {
        b = &a_sub * &b + &b_sub;
        a = &a_sub * &a;
    }
    (a, b)
}

/// A discrete LQR gain `K` (`m × n`, `u = −K x` stabilizing; returned negated, so that
/// `u_plan + K (x − x_plan)` tracks) for the linear plant over one control period, `Q = I`,
/// `R = 0.1 I`, from the Riccati recursion run to convergence; `None` if it does not converge.
fn tracking_gain<P: Plant + ?Sized>(plant: &P, dt: f64, substeps: usize) -> Option<DMatrix<f64>> {
    let (a, b) = period_matrices(plant, dt, substeps);
    let (n, m) = (b.nrows(), b.ncols());
    let q = DMatrix::<f64>::identity(n, n);
    let r = DMatrix::<f64>::identity(m, m) * 0.1;
    let mut p = q.clone();
    for _ in 0..20_000 {
        let bt_p = b.transpose() * &p;
        let gain = (&r + &bt_p * &b).lu().solve(&(&bt_p * &a))?;
        let next = &q + a.transpose() * &p * &a - a.transpose() * &p * &b * &gain;
        let change = (&next - &p).abs().max();
        p = next;
        if change <= 1e-10 * (1.0 + p.abs().max()) {
            return Some(-gain);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;

    /// Along a paper run whose inputs are the reference's (the supervisor alone, no filter),
    /// every candidate the quick check accepts is accepted by the whole rollout too, and the run
    /// the supervisor steers is satisfied.
    #[test]
    fn quick_check_accepts_only_what_the_whole_rollout_accepts() {
        let scenario = Scenario::paper().unwrap();
        let plant = scenario.plant.as_ref();
        let s = &scenario.settings;
        let mut sup = Supervisor::new(
            plant,
            scenario.task.clone(),
            scenario.bounds.clone(),
            s.solver.clone(),
            s.dt,
            s.substeps,
            scenario.duration,
        );
        let mut x = scenario.initial_state.clone();
        let (mut u, mut next) = (vec![0.0; 2], vec![0.0; 4]);
        let (mut times, mut samples) = (vec![0.0], x.clone());
        let (mut quick, mut compared) = (0, 0);
        for step in 0..sup.steps {
            let t = step as f64 * s.dt;
            crate::sim::Reference::eval(&scenario.reference, t, &x, &mut u);
            if sup.from == Some(step) {
                let mut probe = sup.clone();
                probe.first.copy_from_slice(&u);
                if probe.quick(plant, step, &x) {
                    quick += 1;
                    let mut whole = sup.clone();
                    whole.first.copy_from_slice(&u);
                    assert!(whole.judge(plant, step, &x, false), "step {step}");
                    // The quick check's own plan, rolled out open loop, meets every open part.
                    let mut y = x.clone();
                    let mut met = vec![false; scenario.task.parts().len()];
                    for k in step..sup.steps {
                        let input = &probe.committed.inputs[k * 2..(k + 1) * 2];
                        for j in 0..s.substeps {
                            plant.step(&y, input, s.dt / s.substeps as f64, &mut next);
                            std::mem::swap(&mut y, &mut next);
                            let ts = if j + 1 == s.substeps {
                                (k + 1) as f64 * s.dt
                            } else {
                                k as f64 * s.dt + (j + 1) as f64 * s.dt / s.substeps as f64
                            };
                            for (p, part) in scenario.task.parts().iter().enumerate() {
                                if part.in_window(ts) && part.formula.value(&y) >= 0.0 {
                                    met[p] = true;
                                }
                                if part.op == Temporal::Always && part.in_window(ts) {
                                    assert!(part.formula.value(&y) >= 0.0, "step {step}: {k}");
                                }
                            }
                        }
                    }
                    for (p, part) in scenario.task.parts().iter().enumerate() {
                        if part.op == Temporal::Eventually && !sup.reached[p] {
                            assert!(met[p], "step {step}: part {p} not met");
                        }
                    }
                    compared += 1;
                }
            }
            sup.supervise(plant, t, &x, &mut u);
            let sub = s.dt / s.substeps as f64;
            for j in 0..s.substeps {
                plant.step(&x, &u, sub, &mut next);
                std::mem::swap(&mut x, &mut next);
                times.push(t + (j + 1) as f64 * sub);
                samples.extend_from_slice(&x);
            }
            *times.last_mut().unwrap() = t + s.dt;
        }
        assert!(quick > 10, "{quick} quick acceptances");
        assert_eq!(quick, compared);
        let verdict = crate::monitor::evaluate(&scenario.task, &times, &samples).unwrap();
        assert!(verdict.satisfied, "{verdict:?}");
    }
}
