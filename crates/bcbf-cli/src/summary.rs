//! The run's summary: `summary.json` and the printed human summary.

use bcbf::backup::BackupStatus;
use bcbf::fallback::FallbackCounts;
use bcbf::filter::SafetyFilter;
use bcbf::monitor::Verdict;
use bcbf::scenario::Scenario;
use bcbf::sim::RunEnd;
use bcbf::spec::{Task, Temporal};
use serde_json::{json, Value};
use std::fmt::Write;
use std::path::Path;
use std::time::Duration;

/// Per-step wall times of one phase in a histogram of fixed size, so that a run's timing
/// statistics take the same memory however long it runs: logarithmic bins of 0.1 % from 0.01 µs
/// to 100 s (any quantile within 0.05 % of the exact one), and the exact maximum.
#[derive(Debug, Clone)]
pub struct Histogram {
    counts: Vec<u32>,
    total: u64,
    max: f64,
}

/// The histogram's lowest bin edge (µs) and its bin ratio.
const BIN_LOW_US: f64 = 0.01;
const BIN_RATIO: f64 = 1.001;
const BINS: usize = 23_030; // ln(1e10) / ln(1.001): up to 1e8 µs

impl Default for Histogram {
    fn default() -> Self {
        Histogram {
            counts: vec![0; BINS],
            total: 0,
            max: f64::NEG_INFINITY,
        }
    }
}

impl Histogram {
    /// Adds one duration.
    pub fn push(&mut self, d: Duration) {
        let us = d.as_secs_f64() * 1e6;
        let bin = (us / BIN_LOW_US).ln() / BIN_RATIO.ln();
        let bin = if bin.is_finite() {
            // Float checked: a finite bin clamped into 0..BINS before the conversion.
            bin.clamp(0.0, (BINS - 1) as f64) as usize
        } else {
            0
        };
        self.counts[bin] = self.counts[bin].saturating_add(1);
        self.total += 1;
        self.max = self.max.max(us);
    }

    /// Adds every count of `other`.
    pub fn merge(&mut self, other: &Histogram) {
        for (c, o) in self.counts.iter_mut().zip(&other.counts) {
            *c = c.saturating_add(*o);
        }
        self.total += other.total;
        self.max = self.max.max(other.max);
    }

    /// The `q`-quantile (µs): the centre of the bin holding the sample of rank
    /// `round((count − 1) q)`, or `None` when empty.
    pub fn quantile(&self, q: f64) -> Option<f64> {
        if self.total == 0 {
            return None;
        }
        let rank = ((self.total - 1) as f64 * q.clamp(0.0, 1.0)).round();
        let mut seen = 0.0;
        for (i, &c) in self.counts.iter().enumerate() {
            seen += f64::from(c);
            if seen > rank {
                let centre = BIN_LOW_US * BIN_RATIO.powf(i as f64 + 0.5);
                return Some(centre.min(self.max));
            }
        }
        Some(self.max)
    }

    /// The non-empty bins as `[[bin, count], ...]` with the maximum last as `["max", µs]`, for
    /// files that are merged later ([`Histogram::from_sparse`]).
    pub fn sparse(&self) -> Value {
        let mut bins: Vec<Value> = self
            .counts
            .iter()
            .enumerate()
            .filter(|(_, &c)| c > 0)
            .map(|(i, &c)| json!([i, c]))
            .collect();
        if self.total > 0 {
            bins.push(json!(["max", self.max]));
        }
        Value::Array(bins)
    }

    /// A histogram from [`Histogram::sparse`]; entries it does not recognise are skipped.
    pub fn from_sparse(value: &Value) -> Histogram {
        let mut h = Histogram::default();
        for entry in value.as_array().into_iter().flatten() {
            match (entry[0].as_u64(), entry[1].as_u64(), entry[1].as_f64()) {
                (Some(bin), Some(count), _) if (bin as usize) < BINS => {
                    let count = u32::try_from(count).unwrap_or(u32::MAX);
                    h.counts[bin as usize] = h.counts[bin as usize].saturating_add(count);
                    h.total += u64::from(count);
                }
                (None, _, Some(max)) if entry[0] == "max" => h.max = h.max.max(max),
                _ => {}
            }
        }
        h
    }

    /// `{median, p95, max}` in microseconds (`null` when empty).
    pub fn stats(&self) -> Value {
        if self.total == 0 {
            return json!({ "median": null, "p95": null, "max": null });
        }
        json!({ "median": self.quantile(0.5), "p95": self.quantile(0.95), "max": self.max })
    }
}

/// The per-step phase timings of one closed-loop run.
#[derive(Debug, Clone, Default)]
pub struct RunTimings {
    step: Histogram,
    backup: Histogram,
    filter: Histogram,
}

impl RunTimings {
    /// Adds one control step's phase times.
    pub fn push(&mut self, record: &bcbf::sim::StepRecord) {
        self.step.push(record.step_time);
        self.backup.push(record.backup_time);
        self.filter.push(record.filter_time);
    }

    fn phase(&self, phase: &str) -> &Histogram {
        match phase {
            "step" => &self.step,
            "backup" => &self.backup,
            _ => &self.filter,
        }
    }

    /// `timing_us`: `{step, backup, filter}`, each `{median, p95, max}`.
    pub fn json(&self) -> Value {
        json!({
            "step": self.step.stats(),
            "backup": self.backup.stats(),
            "filter": self.filter.stats(),
        })
    }
}

/// The timings of `--repeat N`: all steps of all runs pooled, and each run's medians.
#[derive(Debug, Clone, Default)]
pub struct RepeatTimings {
    runs: usize,
    pooled: RunTimings,
    medians: [Vec<f64>; 3],
}

impl RepeatTimings {
    /// Adds one run.
    pub fn add(&mut self, run: &RunTimings) {
        self.runs += 1;
        for (k, phase) in ["step", "backup", "filter"].iter().enumerate() {
            if let Some(m) = run.phase(phase).quantile(0.5) {
                self.medians[k].push(m);
            }
        }
        self.pooled.step.merge(&run.step);
        self.pooled.backup.merge(&run.backup);
        self.pooled.filter.merge(&run.filter);
    }
}

/// `timing_us.repeat` for `--repeat N`: per phase, the statistics of all steps of all runs pooled,
/// and the spread (min, median, max) of the runs' medians.
pub fn repeat_json(runs: &RepeatTimings) -> Value {
    let mut out = json!({ "runs": runs.runs });
    for (k, phase) in ["step", "backup", "filter"].iter().enumerate() {
        let pooled = runs.pooled.phase(phase).stats();
        let mut medians = runs.medians[k].clone();
        medians.sort_by(f64::total_cmp);
        let spread = match medians.as_slice() {
            [] => json!({ "min": null, "median": null, "max": null }),
            v => json!({ "min": v[0], "median": v[(v.len() - 1) / 2], "max": v[v.len() - 1] }),
        };
        out[*phase] = json!({ "pooled": pooled, "run_medians": spread });
    }
    out
}

/// The printed lines for `--repeat N`.
pub fn repeat_lines(runs: &RepeatTimings) -> String {
    let v = repeat_json(runs);
    let mut s = format!("over {} runs (µs per step):\n", runs.runs);
    for phase in ["step", "backup", "filter"] {
        let (p, m) = (&v[phase]["pooled"], &v[phase]["run_medians"]);
        let f = |x: &Value, k: &str| x[k].as_f64().unwrap_or(f64::NAN);
        let _ = writeln!(
            s,
            "  {phase:<6} median {:.1}, p95 {:.1}, max {:.1}; run medians {:.1} … {:.1}",
            f(p, "median"),
            f(p, "p95"),
            f(p, "max"),
            f(m, "min"),
            f(m, "max"),
        );
    }
    s
}

/// A JSON number, or `null` for a non-finite value.
fn num(v: f64) -> Value {
    if v.is_finite() {
        json!(v)
    } else {
        Value::Null
    }
}

/// Per part: kind, interval, formula, robustness, satisfaction, the time of the sample that decides
/// the robustness (the worst for G, the best for F), and `reach_time` (F) or `min_h` (G).
fn parts_json(task: &Task, verdict: &Verdict) -> Vec<Value> {
    verdict
        .parts
        .iter()
        .map(|p| {
            let part = &task.parts()[p.part];
            let mut o = json!({
                "part": p.part + 1,
                "kind": part.op.name(),
                "interval": [p.interval.0, p.interval.1],
                "formula": part.formula.to_string(),
                "robustness": num(p.robustness),
                "satisfied": p.satisfied,
                "critical_time": p.critical_time,
                "critical_value": num(p.robustness),
            });
            match p.op {
                Temporal::Eventually => {
                    o["reach_time"] = p.reach_time.map_or(Value::Null, |t| json!(t))
                }
                Temporal::Always => o["min_h"] = p.min_h.map_or(Value::Null, num),
            }
            o
        })
        .collect()
}

/// The verdict of `bcbf monitor --json`.
pub fn verdict_json(task: &Task, verdict: &Verdict, samples: usize) -> Value {
    json!({
        "task": task.to_string(),
        "satisfied": verdict.satisfied,
        "robustness": num(verdict.robustness),
        "parts": parts_json(task, verdict),
        "samples": samples,
    })
}

/// The fallback events of each Eventually backup before its first solved plan: start-up
/// behaviour, counted as the run goes.
#[derive(Debug, Clone, Default)]
pub struct StartUp {
    planned: Vec<usize>,
    counts: FallbackCounts,
}

/// What a streamed run leaves for its summary.
#[derive(Debug, Clone)]
pub struct RunStats {
    /// How the run ended.
    pub end: RunEnd,
    /// Its per-step timings.
    pub timings: RunTimings,
    /// Steps where the filter changed the reference input (by more than 1e-6).
    pub filter_modified_steps: usize,
    /// The start-up share of the fallback events.
    pub start_up: StartUp,
}

/// The content of `summary.json`.
pub fn json(scenario: &Scenario, run: &RunStats, verdict: &Verdict) -> Value {
    let parts = parts_json(&scenario.task, verdict);
    let fallbacks: serde_json::Map<String, Value> = run
        .end
        .fallbacks
        .entries()
        .iter()
        .map(|(k, v)| (k.to_string(), json!(v)))
        .collect();
    json!({
        "scenario": scenario.name,
        "model": scenario.plant.name(),
        "task": scenario.task.to_string(),
        "satisfied": verdict.satisfied,
        "robustness": num(verdict.robustness),
        "parts": parts,
        "fallbacks": fallbacks,
        "warnings": run.end.window_start_violations.iter().map(|w| json!({
            "part": w.part + 1,
            "kind": "window_start_violation",
            "time": w.time,
            "value": w.value,
            "message": w.to_string(),
        })).collect::<Vec<_>>(),
        "timing_us": run.timings.json(),
        "steps": run.end.steps,
        "dt": scenario.settings.dt,
        "duration": scenario.duration,
        "monitor_samples": run.end.samples,
        "filter_modified_steps": run.filter_modified_steps,
        "final_state": run.end.final_state,
    })
}

/// `solver` in `summary.json`: per Eventually part with an MPC backup, its structured solver's
/// counters over the run (feedback backups solve no program and are left out).
pub fn solver_json(filter: &SafetyFilter, task: &Task) -> Vec<Value> {
    let eventually =
        (task.parts().iter().enumerate()).filter(|(_, p)| p.op == Temporal::Eventually);
    eventually
        .zip(filter.backups())
        .filter_map(|((i, _), backup)| {
            let c = backup.as_mpc()?.program().counters().ipm;
            Some(json!({
                "part": i + 1,
                "warm_starts": c.warm_starts,
                "cold_restarts": c.warm_restarts,
                "hot_starts": c.hot_starts,
                "polishes": c.polishes,
                "polished": c.polished,
                "factorizations": c.factorizations,
                "partial_factorizations": c.partial_factorizations,
                "predicted_rows": c.predicted,
                "prediction_misses": c.prediction_misses,
                "analyses": c.analyses,
                "refinements": c.refinements,
            }))
        })
        .collect()
}

/// One line: satisfied or violated, with the robustness.
pub fn verdict_line(verdict: &Verdict) -> String {
    let word = if verdict.satisfied {
        "satisfied"
    } else {
        "VIOLATED"
    };
    format!("{word} (robustness {:.4})", verdict.robustness)
}

/// The printed summary.
pub fn human(scenario: &Scenario, run: &RunStats, verdict: &Verdict, out: &Path) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "scenario {} ({}): {} steps of {} s, monitor on {} samples",
        scenario.name,
        scenario.plant.name(),
        run.end.steps,
        scenario.settings.dt,
        run.end.samples
    );
    let _ = writeln!(s, "task: {}", scenario.task);
    let _ = writeln!(s, "{}", verdict_line(verdict));
    s.push_str(&part_lines(&scenario.task, verdict));
    s.push_str(&fallback_lines(run));
    let t = |v: &Value, k: &str| v[k]["median"].as_f64().unwrap_or(f64::NAN);
    let timing = json(scenario, run, verdict)["timing_us"].clone();
    let _ = writeln!(
        s,
        "time per step: median {:.0} µs (backup {:.0} µs, filter {:.0} µs), p95 {:.0} µs, max {:.0} µs",
        t(&timing, "step"),
        t(&timing, "backup"),
        t(&timing, "filter"),
        timing["step"]["p95"].as_f64().unwrap_or(f64::NAN),
        timing["step"]["max"].as_f64().unwrap_or(f64::NAN),
    );
    let _ = writeln!(
        s,
        "wrote {}/{{trajectory.csv, backups.csv, steps.csv, samples.csv, summary.json}}",
        out.display()
    );
    s
}

/// `name count` of the events that happened, joined by `, `.
fn event_list(counts: &FallbackCounts) -> String {
    let events: Vec<String> = (counts.entries().iter())
        .filter(|e| e.1 > 0)
        .map(|(k, v)| format!("{k} {v}"))
        .collect();
    events.join(", ")
}

/// The fallback events of each Eventually backup before its first solved plan: a backup that
/// starts far from its target (or, for a nonlinear model, without a plan to start its SCP from)
/// needs a few steps before a plan reaches the target, and the braking backup keeps the Always
/// set meanwhile (docs/method.md, "Fallbacks").
impl StartUp {
    /// Counts the backup statuses of one control step that come before each part's first solved
    /// plan.
    pub fn push(&mut self, step: &bcbf::sim::StepRecord) {
        for (part, status) in &step.backups {
            if self.planned.contains(part) {
                continue;
            }
            match status {
                BackupStatus::Solved { .. } => self.planned.push(*part),
                BackupStatus::ShiftedPrevious => self.counts.backup_infeasible += 1,
                BackupStatus::Recovery { .. } => self.counts.backup_recovery += 1,
                BackupStatus::Infeasible => self.counts.backup_start_infeasible += 1,
                BackupStatus::NotConverged { .. } => self.counts.scp_not_converged += 1,
                BackupStatus::Expired => {}
            }
        }
    }
}

/// What a fallback event does, in a few words (docs/method.md, "Fallbacks", has the whole story).
fn what_it_does(event: &str) -> &'static str {
    match event {
        "qp_infeasible" => "filter QP infeasible: solved again by priority (below), or the backup's first input (paper construction)",
        "reach_relaxed" => "Always rows kept, reach rows relaxed with the least violation",
        "safety_reduced" => "one backup's Always rows kept, reach rows relaxed",
        "brake_input" => "no Always rows could be kept: the braking input applied",
        "backup_infeasible" => "no new plan: the previous one kept, shifted",
        "backup_recovery" => "no plan reaches the target: a recovery plan steers back",
        "backup_start_infeasible" => "no plan keeps the Always set: the braking backup guards it",
        "scp_not_converged" => "SCP at its iteration limit: its feasible last iterate used",
        "uncontrollable_row" => "a violated row that no input acts on, dropped",
        "supervisor_replanned" => "supervisor: the filter's input kept with a new plan of the remaining task",
        "supervisor_blended" => "supervisor: the filter's input moved part of the way to the plan's",
        "supervisor_plan_input" => "supervisor: the plan of the remaining task's input applied",
        "supervisor_no_plan" => "supervisor: no certified plan, the filter's input unsupervised",
        _ => "docs/method.md",
    }
}

/// `fallbacks: …` and, when there were any, which of them are start-up behaviour (a backup's
/// steps before its first solved plan, expected) and which are not, with what those do.
fn fallback_lines(run: &RunStats) -> String {
    let all = event_list(&run.end.fallbacks);
    if all.is_empty() {
        return "fallbacks: none\n".into();
    }
    let mut s = format!("fallbacks: {all}\n");
    let start_up = run.start_up.counts;
    if start_up.total() > 0 {
        let _ = writeln!(
            s,
            "  start-up, expected (a backup's steps before its first solved plan): {}",
            event_list(&start_up)
        );
    }
    let rest: Vec<String> = (run.end.fallbacks.entries().iter())
        .zip(start_up.entries())
        .map(|(&(name, count), (_, early))| (name, count - early))
        .filter(|&(_, count)| count > 0)
        .map(|(name, count)| format!("{name} {count} ({})", what_it_does(name)))
        .collect();
    if !rest.is_empty() {
        let _ = writeln!(s, "  not start-up: {}", rest.join(", "));
    }
    s
}

/// One line per part: its window, whether it holds, and its reach time or clearance.
fn part_lines(task: &Task, verdict: &Verdict) -> String {
    let mut s = String::new();
    for p in &verdict.parts {
        let part = &task.parts()[p.part];
        let head = format!(
            "  part {} {}[{}, {}]",
            p.part + 1,
            if p.op == Temporal::Always { "G" } else { "F" },
            part.a,
            part.b
        );
        let mark = if p.satisfied { "ok" } else { "FAILS" };
        match p.op {
            Temporal::Always => {
                let _ = writeln!(
                    s,
                    "{head}  {mark}  clearance min h = {:.4} at t = {:.3} s",
                    p.robustness, p.critical_time
                );
            }
            Temporal::Eventually => match p.reach_time {
                Some(t) => {
                    let _ = writeln!(
                        s,
                        "{head}  {mark}  reached at t = {t:.3} s (robustness {:.4})",
                        p.robustness
                    );
                }
                None => {
                    let _ = writeln!(
                        s,
                        "{head}  {mark}  not reached (best h = {:.4} at t = {:.3} s)",
                        p.robustness, p.critical_time
                    );
                }
            },
        }
    }
    s
}

/// The printed verdict of `bcbf monitor`.
pub fn verdict_human(task: &Task, verdict: &Verdict) -> String {
    format!(
        "task: {task}\n{}\n{}",
        verdict_line(verdict),
        part_lines(task, verdict)
    )
}

/// What `bcbf check` finds, as JSON: the scenario's name, model, states and inputs, the task as
/// text, the horizon `T` and stages `K`, each part (kind, window, formula and, for an Eventually
/// part, its backup — `mpc` or `feedback` towards `goal`, `controller.feedback_parts` — and its
/// schedule: `t0`, `lead`, the contraction start `max(t0, b − T)`, the deadline `b`), and the
/// warnings about the initial state.
pub fn check_json(scenario: &Scenario) -> Value {
    let settings = &scenario.settings;
    let parts: Vec<Value> = (scenario.task.parts().iter().enumerate())
        .map(|(i, part)| {
            let mut o = json!({
                "part": i + 1,
                "kind": part.op.name(),
                "interval": [part.a, part.b],
                "formula": bcbf::lang::print_state_formula(&part.formula),
            });
            if part.op == Temporal::Eventually {
                let lead = part.lead.unwrap_or(settings.lead);
                let sched = bcbf::backup::Schedule::new(part.a, part.b, lead, settings.horizon);
                let feedback = settings.feedback_parts.contains(&(i + 1));
                o["backup"] = json!(if feedback { "feedback" } else { "mpc" });
                o["goal"] = if feedback {
                    bcbf::backup::target_centre(scenario.plant.as_ref(), &part.formula)
                        .map_or(Value::Null, |g| json!(g))
                } else {
                    Value::Null
                };
                o["t0"] = json!(sched.t0);
                o["lead"] = json!(lead);
                o["contraction_start"] = json!(sched.contraction_start().max(sched.t0));
                o["deadline"] = json!(part.b);
            }
            o
        })
        .collect();
    json!({
        "scenario": scenario.name,
        "model": scenario.plant.name(),
        "states": scenario.plant.state_names(),
        "inputs": scenario.plant.input_names(),
        "task": bcbf::lang::print_task(&scenario.task),
        "horizon": settings.horizon,
        "stages": settings.stages,
        "parts": parts,
        "warnings": scenario
            .initial_violations()
            .iter()
            .map(|w| w.to_string())
            .collect::<Vec<_>>(),
    })
}

/// The output of `bcbf check` (without its warnings, printed after it): [`check_json`] as lines.
pub fn schedule(scenario: &Scenario) -> String {
    let c = check_json(scenario);
    // Numbers print as Rust prints an f64 (`9`, not JSON's `9.0`).
    let text = |v: &Value| match v {
        Value::String(s) => s.clone(),
        Value::Number(n) => n.as_f64().map_or_else(|| n.to_string(), |f| f.to_string()),
        other => other.to_string(),
    };
    let names = |v: &Value| {
        (v.as_array().into_iter().flatten())
            .map(text)
            .collect::<Vec<_>>()
            .join(", ")
    };
    let mut s = String::new();
    let _ = writeln!(
        s,
        "scenario {} ({}): valid; states {}; inputs {}",
        text(&c["scenario"]),
        text(&c["model"]),
        names(&c["states"]),
        names(&c["inputs"])
    );
    let _ = writeln!(s, "task: {}", text(&c["task"]));
    let _ = writeln!(
        s,
        "parts (T = {} s, K = {} stages):",
        text(&c["horizon"]),
        text(&c["stages"])
    );
    for part in c["parts"].as_array().into_iter().flatten() {
        let (i, a, b) = (
            text(&part["part"]),
            text(&part["interval"][0]),
            text(&part["interval"][1]),
        );
        let formula = text(&part["formula"]);
        if part["kind"] == "always" {
            let _ = writeln!(s, "  part {i} always     [{a}, {b}]  {formula}");
            continue;
        }
        let _ = writeln!(s, "  part {i} eventually [{a}, {b}]  {formula}");
        let kind = if part["backup"] == "feedback" {
            let goal = match &part["goal"] {
                Value::Null => String::new(),
                g => format!("[{}]", names(g)),
            };
            format!("feedback backup (go-to-goal towards {goal})")
        } else {
            "MPC backup".to_string()
        };
        let _ = writeln!(
            s,
            "         {kind} from t0 = {} s (lead {} s), horizon contracts from b - T = {} s, deadline b = {b} s",
            text(&part["t0"]),
            text(&part["lead"]),
            text(&part["contraction_start"])
        );
    }
    s
}
