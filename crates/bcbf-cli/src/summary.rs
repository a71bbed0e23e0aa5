//! The run's summary: `summary.json` and the printed human summary.

use bcbf::backup::BackupStatus;
use bcbf::fallback::FallbackCounts;
use bcbf::filter::SafetyFilter;
use bcbf::monitor::Verdict;
use bcbf::scenario::Scenario;
use bcbf::sim::Run;
use bcbf::spec::{Task, Temporal};
use serde_json::{json, Value};
use std::fmt::Write;
use std::path::Path;
use std::time::Duration;

/// `{median, p95, max}` of durations, in microseconds.
pub fn stats_us(samples: impl Iterator<Item = Duration>) -> Value {
    let mut v: Vec<f64> = samples.map(|d| d.as_secs_f64() * 1e6).collect();
    if v.is_empty() {
        return json!({ "median": null, "p95": null, "max": null });
    }
    v.sort_by(f64::total_cmp);
    let pick = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    json!({ "median": pick(0.5), "p95": pick(0.95), "max": v[v.len() - 1] })
}

/// The per-step phase timings of one closed-loop run.
pub struct RunTimings {
    step: Vec<Duration>,
    backup: Vec<Duration>,
    filter: Vec<Duration>,
}

impl RunTimings {
    /// The timings of `run`'s steps.
    pub fn of(run: &Run) -> Self {
        RunTimings {
            step: run.steps.iter().map(|s| s.step_time).collect(),
            backup: run.steps.iter().map(|s| s.backup_time).collect(),
            filter: run.steps.iter().map(|s| s.filter_time).collect(),
        }
    }

    fn phase(&self, phase: &str) -> &[Duration] {
        match phase {
            "step" => &self.step,
            "backup" => &self.backup,
            _ => &self.filter,
        }
    }
}

/// `timing_us.repeat` for `--repeat N`: per phase, the statistics of all steps of all runs pooled,
/// and the spread (min, median, max) of the runs' medians.
pub fn repeat_json(runs: &[RunTimings]) -> Value {
    let mut out = json!({ "runs": runs.len() });
    for phase in ["step", "backup", "filter"] {
        let pooled = stats_us(runs.iter().flat_map(|r| r.phase(phase).iter().copied()));
        let mut medians: Vec<f64> = runs
            .iter()
            .filter_map(|r| stats_us(r.phase(phase).iter().copied())["median"].as_f64())
            .collect();
        medians.sort_by(f64::total_cmp);
        let spread = match medians.as_slice() {
            [] => json!({ "min": null, "median": null, "max": null }),
            v => json!({ "min": v[0], "median": v[(v.len() - 1) / 2], "max": v[v.len() - 1] }),
        };
        out[phase] = json!({ "pooled": pooled, "run_medians": spread });
    }
    out
}

/// The printed lines for `--repeat N`.
pub fn repeat_lines(runs: &[RunTimings]) -> String {
    let v = repeat_json(runs);
    let mut s = format!("over {} runs (µs per step):\n", runs.len());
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

/// The content of `summary.json`.
pub fn json(scenario: &Scenario, run: &Run, verdict: &Verdict) -> Value {
    let parts = parts_json(&scenario.task, verdict);
    let fallbacks: serde_json::Map<String, Value> = run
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
        "warnings": run.window_start_violations.iter().map(|w| json!({
            "part": w.part + 1,
            "kind": "window_start_violation",
            "time": w.time,
            "value": w.value,
            "message": w.to_string(),
        })).collect::<Vec<_>>(),
        "timing_us": {
            "step": stats_us(run.steps.iter().map(|s| s.step_time)),
            "backup": stats_us(run.steps.iter().map(|s| s.backup_time)),
            "filter": stats_us(run.steps.iter().map(|s| s.filter_time)),
        },
        "steps": run.steps.len(),
        "dt": scenario.settings.dt,
        "duration": scenario.duration,
        "monitor_samples": run.sample_times.len(),
        "filter_modified_steps": run.steps.iter().filter(|s| s.u.iter().zip(&s.u_ref).any(|(a, b)| (a - b).abs() > 1e-6)).count(),
        "final_state": run.final_state,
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
pub fn human(scenario: &Scenario, run: &Run, verdict: &Verdict, out: &Path) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "scenario {} ({}): {} steps of {} s, monitor on {} samples",
        scenario.name,
        scenario.plant.name(),
        run.steps.len(),
        scenario.settings.dt,
        run.sample_times.len()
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
fn start_up_events(run: &Run) -> FallbackCounts {
    let mut counts = FallbackCounts::default();
    let mut planned: Vec<usize> = Vec::new();
    for (part, status) in run.steps.iter().flat_map(|s| &s.backups) {
        if planned.contains(part) {
            continue;
        }
        match status {
            BackupStatus::Solved { .. } => planned.push(*part),
            BackupStatus::ShiftedPrevious => counts.backup_infeasible += 1,
            BackupStatus::Recovery { .. } => counts.backup_recovery += 1,
            BackupStatus::Infeasible => counts.backup_start_infeasible += 1,
            BackupStatus::NotConverged { .. } => counts.scp_not_converged += 1,
            BackupStatus::Expired => {}
        }
    }
    counts
}

/// What a fallback event does, in a few words (docs/method.md, "Fallbacks", has the whole story).
fn what_it_does(event: &str) -> &'static str {
    match event {
        "qp_infeasible" => "filter QP infeasible: the backup's first input applied",
        "backup_infeasible" => "no new plan: the previous one kept, shifted",
        "backup_recovery" => "no plan reaches the target: a recovery plan steers back",
        "backup_start_infeasible" => "no plan keeps the Always set: the braking backup guards it",
        "scp_not_converged" => "SCP at its iteration limit: its feasible last iterate used",
        "uncontrollable_row" => "a violated row that no input acts on, dropped",
        _ => "docs/method.md",
    }
}

/// `fallbacks: …` and, when there were any, which of them are start-up behaviour (a backup's
/// steps before its first solved plan, expected) and which are not, with what those do.
fn fallback_lines(run: &Run) -> String {
    let all = event_list(&run.fallbacks);
    if all.is_empty() {
        return "fallbacks: none\n".into();
    }
    let mut s = format!("fallbacks: {all}\n");
    let start_up = start_up_events(run);
    if start_up.total() > 0 {
        let _ = writeln!(
            s,
            "  start-up, expected (a backup's steps before its first solved plan): {}",
            event_list(&start_up)
        );
    }
    let rest: Vec<String> = (run.fallbacks.entries().iter())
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

/// The output of `bcbf check`: the scenario's model, the task as text, its parts, and each Eventually
/// part's backup (MPC or feedback, `controller.feedback_parts`) and its schedule (`t₀`, the
/// contraction start `b − T`, the deadline `b`).
pub fn schedule(scenario: &Scenario) -> String {
    let mut s = String::new();
    let settings = &scenario.settings;
    let _ = writeln!(
        s,
        "scenario {} ({}): valid; states {}; inputs {}",
        scenario.name,
        scenario.plant.name(),
        scenario.plant.state_names().join(", "),
        scenario.plant.input_names().join(", ")
    );
    let _ = writeln!(s, "task: {}", bcbf::lang::print_task(&scenario.task));
    let _ = writeln!(
        s,
        "parts (T = {} s, K = {} stages):",
        settings.horizon, settings.stages
    );
    for (i, part) in scenario.task.parts().iter().enumerate() {
        let formula = bcbf::lang::print_state_formula(&part.formula);
        match part.op {
            Temporal::Always => {
                let _ = writeln!(
                    s,
                    "  part {} always     [{}, {}]  {formula}",
                    i + 1,
                    part.a,
                    part.b
                );
            }
            Temporal::Eventually => {
                let lead = part.lead.unwrap_or(settings.lead);
                let sched = bcbf::backup::Schedule::new(part.a, part.b, lead, settings.horizon);
                let _ = writeln!(
                    s,
                    "  part {} eventually [{}, {}]  {formula}",
                    i + 1,
                    part.a,
                    part.b
                );
                let kind = if settings.feedback_parts.contains(&(i + 1)) {
                    let goal = bcbf::backup::target_centre(scenario.plant.as_ref(), &part.formula)
                        .map(|g| {
                            let g: Vec<String> = g.iter().map(|v| v.to_string()).collect();
                            format!("[{}]", g.join(", "))
                        })
                        .unwrap_or_default();
                    format!("feedback backup (go-to-goal towards {goal})")
                } else {
                    "MPC backup".to_string()
                };
                let _ = writeln!(
                    s,
                    "         {kind} from t0 = {} s (lead {} s), horizon contracts from b - T = {} s, deadline b = {} s",
                    sched.t0,
                    lead,
                    sched.contraction_start().max(sched.t0),
                    part.b
                );
            }
        }
    }
    s
}
