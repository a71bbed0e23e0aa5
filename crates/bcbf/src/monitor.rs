//! The monitor: evaluates a task on a sampled trajectory, independently of the controller's code
//! path (it uses only the task's exact predicate values, never the barrier, backup or filter code,
//! nor any value the controller recorded). docs/method.md.
//!
//! Semantics, with the task evaluated at time 0 and closed windows, over the samples `(tₛ, xₛ)`:
//! - `ψ` at a sample: the minimum of its predicates' values (`+∞` for `True`);
//! - `G[a,b] ψ`: robustness `min { ψ(xₛ) : a ≤ tₛ ≤ b }`, satisfied when it is `≥ 0`;
//! - `F[a,b] ψ`: robustness `max { ψ(xₛ) : a ≤ tₛ ≤ b }`, satisfied when it is `≥ 0`; the reach time is
//!   the first sample time in the window with `ψ(xₛ) ≥ 0`;
//! - the task: the minimum over its parts.
//!
//! A window must contain at least one sample and the trace must reach the window's end; otherwise
//! [`evaluate`] returns an error rather than a vacuous verdict.

use crate::spec::{Task, Temporal};

/// Verdict on one part.
#[derive(Debug, Clone, PartialEq)]
pub struct PartVerdict {
    /// Index of the part in the task.
    pub part: usize,
    /// Operator.
    pub op: Temporal,
    /// Window `[a, b]`.
    pub interval: (f64, f64),
    /// Robustness (min for G, max for F, over the window's samples).
    pub robustness: f64,
    /// Boolean satisfaction (`robustness ≥ 0`).
    pub satisfied: bool,
    /// Eventually parts: first sample time in the window where `ψ` holds.
    pub reach_time: Option<f64>,
    /// Always parts: the minimum `h_ψ` over the window (equals the robustness).
    pub min_h: Option<f64>,
    /// Time of the worst sample for the part (the minimum for G, the best for F).
    pub critical_time: f64,
    /// Samples inside the window.
    pub samples: usize,
}

/// Verdict on a task.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    /// Whether every part holds.
    pub satisfied: bool,
    /// The task's robustness, the minimum over parts.
    pub robustness: f64,
    /// Per part, in task order.
    pub parts: Vec<PartVerdict>,
}

/// Why a trace cannot be evaluated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MonitorError {
    /// Times and states disagree in length, or a state has the wrong width.
    #[error("trace shape: {0}")]
    Shape(String),
    /// Times must be finite and non-decreasing.
    #[error("sample {index}: time {t} is not finite or goes backwards")]
    Time {
        /// Sample index.
        index: usize,
        /// Its time.
        t: f64,
    },
    /// A state value is NaN or infinite.
    #[error("sample {index} (t = {t}): non-finite state value")]
    NonFinite {
        /// Sample index.
        index: usize,
        /// Its time.
        t: f64,
    },
    /// The trace does not cover a part's window.
    #[error("part {part} has window [{a}, {b}] but the trace covers [{start}, {end}]")]
    NotCovered {
        /// 1-based part number.
        part: usize,
        /// Window start.
        a: f64,
        /// Window end.
        b: f64,
        /// First sample time.
        start: f64,
        /// Last sample time.
        end: f64,
    },
}

/// Tolerance on window ends when matching sample times.
const TIME_EPS: f64 = 1e-9;

/// Evaluates `task` on samples at `times` with states `states` (row-major, `n` per sample): an
/// [`OnlineMonitor`] fed every sample in order.
pub fn evaluate(task: &Task, times: &[f64], states: &[f64]) -> Result<Verdict, MonitorError> {
    let n = task.state_names().len();
    if !times.is_empty() && states.len() != times.len() * n {
        return Err(MonitorError::Shape(format!(
            "{} samples need {} state values ({n} each), got {}",
            times.len(),
            times.len() * n,
            states.len()
        )));
    }
    let mut monitor = OnlineMonitor::new(task);
    for (t, x) in times.iter().zip(states.chunks(n.max(1))) {
        monitor.push(*t, x)?;
    }
    monitor.finish()
}

/// One part's running verdict.
#[derive(Debug, Clone)]
struct PartState {
    robustness: f64,
    critical_time: f64,
    reach_time: Option<f64>,
    samples: usize,
    /// Always parts with predicates: whether the window's first sample was judged (Assumption 1).
    start_judged: bool,
}

/// The monitor on the fly: samples are pushed in time order and each part keeps only its running
/// minimum or maximum, its critical time, its reach time and its sample count, so memory does not
/// grow with the trace. [`finish`](OnlineMonitor::finish) gives exactly [`evaluate`]'s verdict on
/// the same samples, errors included, and [`violations`](OnlineMonitor::violations) exactly
/// [`window_start_violations`]'s (both are this monitor fed every sample).
#[derive(Debug, Clone)]
pub struct OnlineMonitor {
    task: Task,
    parts: Vec<PartState>,
    first: Option<f64>,
    last: f64,
    count: usize,
    violations: Vec<WindowStartViolation>,
}

impl OnlineMonitor {
    /// A monitor of `task` that has seen no sample yet.
    pub fn new(task: &Task) -> Self {
        let parts = task
            .parts()
            .iter()
            .map(|part| PartState {
                robustness: match part.op {
                    Temporal::Always => f64::INFINITY,
                    Temporal::Eventually => f64::NEG_INFINITY,
                },
                critical_time: part.a,
                reach_time: None,
                samples: 0,
                start_judged: part.op != Temporal::Always || part.formula.literals().is_empty(),
            })
            .collect();
        OnlineMonitor {
            task: task.clone(),
            parts,
            first: None,
            last: f64::NEG_INFINITY,
            count: 0,
            violations: Vec::new(),
        }
    }

    /// The next sample: the state `x` at time `t`. Times must be finite and non-decreasing and
    /// states finite, with one value per state of the task.
    pub fn push(&mut self, t: f64, x: &[f64]) -> Result<(), MonitorError> {
        let n = self.task.state_names().len();
        if x.len() != n {
            return Err(MonitorError::Shape(format!(
                "sample {} has {} state values, the task has {n}",
                self.count,
                x.len()
            )));
        }
        if !t.is_finite() || t < self.last {
            return Err(MonitorError::Time {
                index: self.count,
                t,
            });
        }
        if x.iter().any(|v| !v.is_finite()) {
            return Err(MonitorError::NonFinite {
                index: self.count,
                t,
            });
        }
        self.first.get_or_insert(t);
        self.last = t;
        self.count += 1;
        for (index, (part, state)) in self.task.parts().iter().zip(&mut self.parts).enumerate() {
            if !state.start_judged && t >= part.a - TIME_EPS {
                state.start_judged = true;
                let value = part.formula.value(x);
                if t <= part.b + TIME_EPS && value < 0.0 {
                    self.violations.push(WindowStartViolation {
                        part: index,
                        interval: (part.a, part.b),
                        time: t,
                        value,
                    });
                }
            }
            if t < part.a - TIME_EPS || t > part.b + TIME_EPS {
                continue;
            }
            state.samples += 1;
            let h = part.formula.value(x);
            let better = match part.op {
                Temporal::Always => h < state.robustness,
                Temporal::Eventually => h > state.robustness,
            };
            if better {
                state.robustness = h;
                state.critical_time = t;
            }
            if part.op == Temporal::Eventually && state.reach_time.is_none() && h >= 0.0 {
                state.reach_time = Some(t);
            }
        }
        Ok(())
    }

    /// Samples pushed so far.
    pub fn samples(&self) -> usize {
        self.count
    }

    /// The Always parts violated at their window's start so far (Assumption 1), in the order
    /// their windows opened.
    pub fn violations(&self) -> &[WindowStartViolation] {
        &self.violations
    }

    /// The verdict on every sample pushed. Errors if there was none, or if a part's window is
    /// not covered by the samples or holds none of them.
    pub fn finish(&self) -> Result<Verdict, MonitorError> {
        let Some(start) = self.first else {
            return Err(MonitorError::Shape("the trace has no samples".into()));
        };
        let end = self.last;
        let mut parts = Vec::with_capacity(self.parts.len());
        for (index, (part, state)) in self.task.parts().iter().zip(&self.parts).enumerate() {
            let uncovered = part.a < start - TIME_EPS || part.b > end + TIME_EPS;
            if uncovered || state.samples == 0 {
                return Err(MonitorError::NotCovered {
                    part: index + 1,
                    a: part.a,
                    b: part.b,
                    start,
                    end,
                });
            }
            parts.push(PartVerdict {
                part: index,
                op: part.op,
                interval: (part.a, part.b),
                robustness: state.robustness,
                satisfied: state.robustness >= 0.0,
                reach_time: state.reach_time,
                min_h: (part.op == Temporal::Always).then_some(state.robustness),
                critical_time: state.critical_time,
                samples: state.samples,
            });
        }
        let robustness = parts
            .iter()
            .map(|p| p.robustness)
            .fold(f64::INFINITY, f64::min);
        Ok(Verdict {
            satisfied: parts.iter().all(|p| p.satisfied),
            robustness,
            parts,
        })
    }
}

/// An Always part whose formula is violated at its window's start: Assumption 1 of the paper
/// (`h_ψ(x(a)) ≥ 0` for every `G[a,b] ψ`) fails, and no filter can make the part hold. A warning,
/// not an error: the run goes on and the monitor reports the part violated.
#[derive(Debug, Clone, PartialEq)]
pub struct WindowStartViolation {
    /// Index of the part in the task.
    pub part: usize,
    /// Window `[a, b]`.
    pub interval: (f64, f64),
    /// Time of the sample judged: the first at or after `a`.
    pub time: f64,
    /// `h_ψ` there (negative).
    pub value: f64,
}

impl std::fmt::Display for WindowStartViolation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (a, b) = self.interval;
        write!(
            f,
            "part {} G[{a}, {b}] is violated at its window's start: h = {:.6} < 0 at t = {} \
             (Assumption 1: the state must satisfy the part's formula when its window opens; \
             no filter can make this part hold)",
            self.part + 1,
            self.value,
            self.time
        )
    }
}

/// Assumption 1 at each Always part's window start, on samples `(tₛ, xₛ)` (`states` row-major):
/// the part's exact `h_ψ` at the first sample with `tₛ ≥ a` (within `1e-9`), when that sample is
/// inside the window. With a single sample at `t = 0` (an initial state) only windows opening at 0
/// are judged.
pub fn window_start_violations(
    task: &Task,
    times: &[f64],
    states: &[f64],
) -> Vec<WindowStartViolation> {
    let mut monitor = OnlineMonitor::new(task);
    if !times.is_empty() {
        let n = states.len() / times.len();
        for (t, x) in times.iter().zip(states.chunks(n.max(1))) {
            if monitor.push(*t, x).is_err() {
                break;
            }
        }
    }
    monitor.violations
}
