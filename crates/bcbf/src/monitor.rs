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

/// Evaluates `task` on samples at `times` with states `states` (row-major, `n` per sample).
pub fn evaluate(task: &Task, times: &[f64], states: &[f64]) -> Result<Verdict, MonitorError> {
    let n = task.state_names().len();
    check_trace(times, states, n)?;
    let (start, end) = (times[0], times[times.len() - 1]);
    let mut parts = Vec::with_capacity(task.parts().len());
    for (index, part) in task.parts().iter().enumerate() {
        if part.a < start - TIME_EPS || part.b > end + TIME_EPS {
            return Err(MonitorError::NotCovered {
                part: index + 1,
                a: part.a,
                b: part.b,
                start,
                end,
            });
        }
        let mut robustness = match part.op {
            Temporal::Always => f64::INFINITY,
            Temporal::Eventually => f64::NEG_INFINITY,
        };
        let (mut critical_time, mut reach_time, mut samples) = (part.a, None, 0);
        for (s, &t) in times.iter().enumerate() {
            if t < part.a - TIME_EPS || t > part.b + TIME_EPS {
                continue;
            }
            samples += 1;
            let h = part.formula.value(&states[s * n..(s + 1) * n]);
            let better = match part.op {
                Temporal::Always => h < robustness,
                Temporal::Eventually => h > robustness,
            };
            if better {
                robustness = h;
                critical_time = t;
            }
            if part.op == Temporal::Eventually && reach_time.is_none() && h >= 0.0 {
                reach_time = Some(t);
            }
        }
        if samples == 0 {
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
            robustness,
            satisfied: robustness >= 0.0,
            reach_time,
            min_h: (part.op == Temporal::Always).then_some(robustness),
            critical_time,
            samples,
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

fn check_trace(times: &[f64], states: &[f64], n: usize) -> Result<(), MonitorError> {
    if times.is_empty() {
        return Err(MonitorError::Shape("the trace has no samples".into()));
    }
    if states.len() != times.len() * n {
        return Err(MonitorError::Shape(format!(
            "{} samples need {} state values ({n} each), got {}",
            times.len(),
            times.len() * n,
            states.len()
        )));
    }
    let mut prev = f64::NEG_INFINITY;
    for (index, &t) in times.iter().enumerate() {
        if !t.is_finite() || t < prev {
            return Err(MonitorError::Time { index, t });
        }
        prev = t;
        if states[index * n..(index + 1) * n]
            .iter()
            .any(|v| !v.is_finite())
        {
            return Err(MonitorError::NonFinite { index, t });
        }
    }
    Ok(())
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
    let mut out = Vec::new();
    if times.is_empty() {
        return out;
    }
    let n = states.len() / times.len();
    for (i, part) in task.parts().iter().enumerate() {
        if part.op != Temporal::Always || part.formula.literals().is_empty() {
            continue;
        }
        let Some(s) = times.iter().position(|&t| t >= part.a - 1e-9) else {
            continue;
        };
        if times[s] > part.b + 1e-9 {
            continue;
        }
        let value = part.formula.value(&states[s * n..(s + 1) * n]);
        if value < 0.0 {
            out.push(WindowStartViolation {
                part: i,
                interval: (part.a, part.b),
                time: times[s],
                value,
            });
        }
    }
    out
}
