//! One run of a sweep: its scenario, the closed loop, and the monitor's verdict on the true state.

use super::Sweep;
use crate::fallback::FallbackCounts;
use crate::monitor::OnlineMonitor;
use crate::sim::{BackupRecord, RunSink, StepRecord};

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunStatus {
    /// The monitor says the task holds.
    Satisfied,
    /// The monitor says the task is violated.
    Violated,
    /// A drawn value made the scenario invalid (the loader's or the filter's message).
    Invalid,
    /// The run stopped early (a non-finite state or input).
    Error,
}

impl RunStatus {
    /// `satisfied`, `violated`, `invalid` or `error`.
    pub fn name(self) -> &'static str {
        match self {
            RunStatus::Satisfied => "satisfied",
            RunStatus::Violated => "violated",
            RunStatus::Invalid => "invalid",
            RunStatus::Error => "error",
        }
    }

    /// The status of a name written by [`RunStatus::name`].
    pub fn from_name(name: &str) -> Option<RunStatus> {
        [
            RunStatus::Satisfied,
            RunStatus::Violated,
            RunStatus::Invalid,
            RunStatus::Error,
        ]
        .into_iter()
        .find(|s| s.name() == name)
    }
}

/// One part's result in a run.
#[derive(Debug, Clone, PartialEq)]
pub struct PartResult {
    /// The monitor's robustness of the part.
    pub robustness: f64,
    /// Eventually parts: the first time the part's formula held inside its window.
    pub reach_time: Option<f64>,
    /// Always parts: the least `h` over the window.
    pub min_h: Option<f64>,
}

/// One run's row of `runs.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct RunRow {
    /// The run number.
    pub run: usize,
    /// The run's simulation seed (`sim.seed`).
    pub seed: u64,
    /// Each varied key's drawn value.
    pub values: Vec<(String, toml::Value)>,
    /// How the run ended.
    pub status: RunStatus,
    /// Why, for `invalid` and `error`.
    pub message: String,
    /// The task's robustness (NaN when not judged).
    pub robustness: f64,
    /// Each part's result (empty when not judged).
    pub parts: Vec<PartResult>,
    /// Fallback events.
    pub fallbacks: FallbackCounts,
    /// Control steps run.
    pub steps: usize,
    /// Median control step time (µs).
    pub step_us_median: f64,
    /// Longest control step (µs).
    pub step_us_max: f64,
    /// Every control step's time (µs), for the sweep's percentiles; not written to `runs.csv`.
    pub step_us: Vec<f32>,
    /// With `--certify`: the planner's answer for the whole task (`certified`, `not_found`,
    /// `infeasible`, or `error` with the planner's message).
    pub plan: Option<String>,
    /// With `--certify`: the planner's answer for the Always parts alone.
    pub safety_plan: Option<String>,
}

impl RunRow {
    fn new(run: usize, seed: u64, values: Vec<(String, toml::Value)>) -> Self {
        RunRow {
            run,
            seed,
            values,
            status: RunStatus::Invalid,
            message: String::new(),
            robustness: f64::NAN,
            parts: Vec::new(),
            fallbacks: FallbackCounts::default(),
            steps: 0,
            step_us_median: f64::NAN,
            step_us_max: f64::NAN,
            step_us: Vec::new(),
            plan: None,
            safety_plan: None,
        }
    }
}

/// Judges the samples as they come, keeps the step times, and hands everything on.
struct Judge<'a> {
    monitor: OnlineMonitor,
    monitor_error: Option<String>,
    step_us: Vec<f32>,
    inner: Option<&'a mut dyn RunSink>,
}

impl RunSink for Judge<'_> {
    fn sample(&mut self, t: f64, x: &[f64]) -> Result<(), String> {
        if let Err(e) = self.monitor.push(t, x) {
            self.monitor_error.get_or_insert(e.to_string());
        }
        match &mut self.inner {
            Some(sink) => sink.sample(t, x),
            None => Ok(()),
        }
    }
    fn step(&mut self, index: usize, record: &StepRecord) -> Result<(), String> {
        self.step_us.push(record.step_time.as_secs_f32() * 1e6);
        match &mut self.inner {
            Some(sink) => sink.step(index, record),
            None => Ok(()),
        }
    }
    fn backup(&mut self, record: &BackupRecord) -> Result<(), String> {
        match &mut self.inner {
            Some(sink) => sink.backup(record),
            None => Ok(()),
        }
    }
}

/// The planner's answer for a run's scenario (the nominal model: the plan ignores the sweep's
/// disturbance, noise and plant mismatch).
fn certify(scenario: &crate::scenario::Scenario, safety_only: bool) -> String {
    let options = crate::plan::PlanOptions::default().with_safety_only(safety_only);
    match crate::plan::plan(scenario, &options) {
        Ok(outcome) => outcome.status.name().to_string(),
        Err(_) => "error".to_string(),
    }
}

pub(super) fn run_one(
    sweep: &Sweep,
    run: usize,
    sink: Option<&mut dyn RunSink>,
    certified: bool,
) -> RunRow {
    let (values, seed) = sweep.draw(run);
    let mut row = RunRow::new(run, seed, values);
    let scenario = match sweep.scenario(run) {
        Ok(s) => s,
        Err(e) => {
            row.message = e.to_string();
            return row;
        }
    };
    let mut filter = match scenario.filter() {
        Ok(f) => f,
        Err(e) => {
            row.message = e.to_string();
            return row;
        }
    };
    if certified {
        row.plan = Some(certify(&scenario, false));
        row.safety_plan = Some(if scenario.task.always_indices().next().is_some() {
            certify(&scenario, true)
        } else {
            // No Always part: every trajectory keeps them all.
            crate::plan::PlanStatus::Certified.name().to_string()
        });
    }
    let mut judge = Judge {
        monitor: OnlineMonitor::new(&scenario.task),
        monitor_error: None,
        step_us: Vec::new(),
        inner: sink,
    };
    let end = scenario.simulate_with(&mut filter, &mut judge);
    let mut step_us = std::mem::take(&mut judge.step_us);
    row.steps = step_us.len();
    if !step_us.is_empty() {
        let mut sorted = step_us.clone();
        sorted.sort_unstable_by(f32::total_cmp);
        row.step_us_median = f64::from(sorted[sorted.len() / 2]);
        row.step_us_max = f64::from(sorted[sorted.len() - 1]);
    }
    row.step_us = std::mem::take(&mut step_us);
    match end {
        Err(e) => {
            row.status = RunStatus::Error;
            row.message = e.to_string();
        }
        Ok(end) => {
            row.fallbacks = end.fallbacks;
            let verdict = match judge.monitor_error.take() {
                Some(e) => Err(e),
                None => judge.monitor.finish().map_err(|e| e.to_string()),
            };
            match verdict {
                Err(e) => {
                    row.status = RunStatus::Error;
                    row.message = e;
                }
                Ok(v) => {
                    row.status = if v.satisfied {
                        RunStatus::Satisfied
                    } else {
                        RunStatus::Violated
                    };
                    row.robustness = v.robustness;
                    row.parts = v
                        .parts
                        .iter()
                        .map(|p| PartResult {
                            robustness: p.robustness,
                            reach_time: p.reach_time,
                            min_h: p.min_h,
                        })
                        .collect();
                }
            }
        }
    }
    row
}
