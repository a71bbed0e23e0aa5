//! `bcbf sweep`: a scenario family run in parallel, row by row into `runs.csv`, summarised in
//! `summary.json` and `sweep.html`; `bcbf sweep merge` joins shards; `bcbf sweep replay` writes
//! one run's scenario and runs it with the full outputs (docs/sweep.md).

use crate::summary::Histogram;
use anyhow::{bail, Context, Result};
use bcbf::spec::Temporal;
use bcbf::sweep::{RunRow, RunStatus, Sweep};
use serde_json::{json, Value};
use sha2::Digest;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The most runs kept for the figures (the first ones by run number; runs are independent
/// draws, so these are a random sample of the sweep).
const FIGURE_RUNS: usize = 20_000;
/// How many of the worst runs the summary lists.
const WORST_RUNS: usize = 10;

/// `--shard I/N`: this machine runs the runs `r` with `r mod N = I` (`I` counted from 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// This shard, `0..count`.
    pub index: usize,
    /// How many shards.
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || {
            format!(
                "`{s}`: expected I/N with 0 ≤ I < N, e.g. `--shard 0/4` (shards are counted from 0, as Slurm's --array=0-3 and Kubernetes' JOB_COMPLETION_INDEX count them)"
            )
        };
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let index: usize = i.trim().parse().map_err(|_| bad())?;
        let count: usize = n.trim().parse().map_err(|_| bad())?;
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// What `bcbf sweep FILE` was asked.
pub struct SweepOptions {
    /// The sweep file.
    pub file: PathBuf,
    /// `--runs`: random draws instead of the file's `runs`.
    pub runs: Option<usize>,
    /// `--seed`: instead of the file's `seed`.
    pub seed: Option<u64>,
    /// `--jobs`: worker threads (default: every core).
    pub jobs: Option<usize>,
    /// `--shard`.
    pub shard: Shard,
    /// `--out`.
    pub out: PathBuf,
    /// `--keep-trajectories`: each run's trajectory in `trajectories/run-N.csv`.
    pub keep_trajectories: bool,
    /// `--quiet`: no progress.
    pub quiet: bool,
    /// `--certify`: the planner's `plan` and `safety_plan` columns.
    pub certify: bool,
    /// Stop cleanly on Ctrl-C (SIGINT), keeping the finished rows: the command's behaviour. A
    /// host with its own SIGINT handling (the Python interpreter) leaves it off.
    pub handle_ctrl_c: bool,
}

/// A loaded sweep with what identifies it.
struct Loaded {
    sweep: Sweep,
    /// The sweep file's path as given, and made absolute.
    path: PathBuf,
    /// SHA-256 of the sweep file's text and of its scenario's text, with the seed and runs the
    /// command line set: two sweeps merge only when these are equal.
    hash: String,
}

fn sha256_hex(parts: &[&[u8]]) -> String {
    let mut h = sha2::Sha256::new();
    for p in parts {
        h.update((p.len() as u64).to_le_bytes());
        h.update(p);
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

fn load(path: &Path, runs: Option<usize>, seed: Option<u64>) -> Result<Loaded> {
    let text = crate::read_limited(path, "sweep")?;
    let name = path.display().to_string();
    let mut file = Sweep::parse(&text, &name)?;
    if let Some(r) = runs {
        file.runs = r;
    }
    if let Some(s) = seed {
        file.seed = s;
    }
    let scenario = match &file.scenario {
        Some(rel) => {
            let p = path.parent().unwrap_or(Path::new(".")).join(rel);
            let t = crate::read_limited(&p, "scenario").with_context(|| {
                format!("{name}: scenario = \"{rel}\" (relative to the sweep file)")
            })?;
            Some((t, p.display().to_string()))
        }
        None => None,
    };
    let hash = sha256_hex(&[
        text.as_bytes(),
        scenario
            .as_ref()
            .map_or(b"<built-in>".as_slice(), |s| s.0.as_bytes()),
        &file.runs.to_le_bytes(),
        &file.seed.to_le_bytes(),
    ]);
    let sweep = Sweep::new(
        file,
        &name,
        scenario.as_ref().map(|(t, n)| (t.as_str(), n.as_str())),
    )?;
    let abs = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
    Ok(Loaded {
        sweep,
        path: abs,
        hash,
    })
}

/// The columns of `runs.csv` for a sweep whose task has parts of kinds `ops`.
fn header(sweep: &Sweep, certify: bool) -> Vec<String> {
    let mut h = vec!["run".to_string(), "seed".to_string()];
    h.extend(sweep.value_columns());
    h.push("status".to_string());
    if certify {
        h.extend(["plan", "safety_plan"].map(String::from));
    }
    h.push("robustness".to_string());
    for (k, (op, _)) in sweep.parts().iter().enumerate() {
        let k = k + 1;
        h.push(format!("part{k}_robustness"));
        h.push(match op {
            Temporal::Eventually => format!("part{k}_reach_time"),
            Temporal::Always => format!("part{k}_min_h"),
        });
    }
    h.extend(
        bcbf::fallback::FallbackCounts::default()
            .entries()
            .map(|(n, _)| n.to_string()),
    );
    h.extend(["steps", "step_us_median", "step_us_max", "message"].map(String::from));
    h
}

/// A number's cell: empty for NaN (not judged).
fn num(x: f64) -> String {
    if x.is_nan() {
        String::new()
    } else {
        x.to_string()
    }
}

fn value_cells(v: &toml::Value, width: Option<usize>) -> Vec<String> {
    let cell = |v: &toml::Value| match v {
        toml::Value::Float(x) => num(*x),
        toml::Value::Integer(x) => x.to_string(),
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    };
    match (width, v) {
        (Some(w), toml::Value::Array(a)) => (0..w)
            .map(|i| a.get(i).map(cell).unwrap_or_default())
            .collect(),
        (Some(w), other) => {
            let mut c = vec![cell(other)];
            c.resize(w, String::new());
            c
        }
        (None, v) => vec![cell(v)],
    }
}

/// One run's `runs.csv` record.
fn record(sweep: &Sweep, row: &RunRow, certify: bool) -> Vec<String> {
    let mut r = vec![row.run.to_string(), row.seed.to_string()];
    for ((_, d), (_, v)) in sweep.vary.iter().zip(&row.values) {
        r.extend(value_cells(v, d.width()));
    }
    r.push(row.status.name().to_string());
    if certify {
        r.push(row.plan.clone().unwrap_or_default());
        r.push(row.safety_plan.clone().unwrap_or_default());
    }
    r.push(num(row.robustness));
    for k in 0..sweep.parts().len() {
        match row.parts.get(k) {
            Some(p) => {
                r.push(num(p.robustness));
                r.push(p.reach_time.or(p.min_h).map(num).unwrap_or_default());
            }
            None => r.extend([String::new(), String::new()]),
        }
    }
    r.extend(row.fallbacks.entries().map(|(_, c)| c.to_string()));
    r.push(row.steps.to_string());
    r.push(num(row.step_us_median));
    r.push(num(row.step_us_max));
    r.push(row.message.replace('\n', " "));
    r
}

/// The sweep's counts, built from `runs.csv` records (so that a merge recomputes exactly what the
/// shards computed), in memory independent of the number of runs but for the figure sample,
/// which holds at most [`FIGURE_RUNS`] runs.
#[derive(Default)]
struct Tally {
    header: Vec<String>,
    runs: usize,
    by_status: [usize; 4],
    /// Per part: runs in which it failed, and the worst robustness.
    part_failed: Vec<(usize, f64)>,
    fallbacks: Vec<usize>,
    runs_with_fallbacks: usize,
    steps: Histogram,
    /// `(run, status, robustness, drawn numbers)` of the figure sample.
    sample: Vec<(usize, RunStatus, f64, Vec<f64>)>,
    /// The worst runs by robustness (violated and error runs first).
    worst: Vec<(usize, RunStatus, f64)>,
    first_invalid: Option<(usize, String)>,
    /// With `--certify`: runs whose task has a certified plan, and how many of them the filter
    /// satisfied; runs whose Always parts have one, and how many of them violated an Always part.
    certified: Option<CertifiedCounts>,
}

/// The `--certify` counts of a sweep.
#[derive(Default, Clone, Copy)]
struct CertifiedCounts {
    plan: [usize; 3],
    safety_plan: [usize; 3],
    certified: usize,
    satisfied_among_certified: usize,
    safety_certified: usize,
    always_violated_among_safety_certified: usize,
}

impl Tally {
    fn new(header: Vec<String>, parts: usize) -> Self {
        Tally {
            part_failed: vec![(0, f64::INFINITY); parts],
            fallbacks: vec![0; bcbf::fallback::FallbackCounts::default().entries().len()],
            header,
            ..Default::default()
        }
    }

    fn add(&mut self, rec: &[String]) -> Result<()> {
        let header = std::mem::take(&mut self.header);
        let result = self.add_with(&header, rec);
        self.header = header;
        result
    }

    fn add_with(&mut self, header: &[String], rec: &[String]) -> Result<()> {
        let col = |name: &str| header.iter().position(|h| h == name);
        let get = |name: &str| col(name).and_then(|i| rec.get(i)).map(String::as_str);
        let parse = |s: Option<&str>| s.and_then(|s| s.parse::<f64>().ok()).unwrap_or(f64::NAN);
        let run: usize = get("run")
            .and_then(|s| s.parse().ok())
            .context("a row without a run number")?;
        let status = get("status")
            .and_then(RunStatus::from_name)
            .with_context(|| format!("run {run}: no valid status"))?;
        let robustness = parse(get("robustness"));
        if col("plan").is_some() {
            let c = self.certified.get_or_insert_with(CertifiedCounts::default);
            let index = |s: Option<&str>| match s {
                Some("certified") => Some(0),
                Some("not_found") => Some(1),
                Some("infeasible") => Some(2),
                _ => None,
            };
            let (plan, safety) = (get("plan"), get("safety_plan"));
            if let Some(i) = index(plan) {
                c.plan[i] += 1;
            }
            if let Some(i) = index(safety) {
                c.safety_plan[i] += 1;
            }
            let judged = matches!(status, RunStatus::Satisfied | RunStatus::Violated);
            if plan == Some("certified") && judged {
                c.certified += 1;
                c.satisfied_among_certified += usize::from(status == RunStatus::Satisfied);
            }
            if safety == Some("certified") && judged {
                c.safety_certified += 1;
                let always_violated = (0..self.part_failed.len()).any(|k| {
                    col(&format!("part{}_min_h", k + 1)).is_some()
                        && parse(get(&format!("part{}_robustness", k + 1))) < 0.0
                });
                c.always_violated_among_safety_certified += usize::from(always_violated);
            }
        }
        self.runs += 1;
        self.by_status[status as usize] += 1;
        if status == RunStatus::Invalid && self.first_invalid.is_none() {
            self.first_invalid = Some((run, get("message").unwrap_or("").to_string()));
        }
        for k in 0..self.part_failed.len() {
            let r = parse(get(&format!("part{}_robustness", k + 1)));
            if r < 0.0 {
                let f = &mut self.part_failed[k];
                f.0 += 1;
                f.1 = f.1.min(r);
            }
        }
        let names = bcbf::fallback::FallbackCounts::default().entries();
        let mut any = false;
        for (i, (name, _)) in names.iter().enumerate() {
            let c: usize = get(name).and_then(|s| s.parse().ok()).unwrap_or(0);
            self.fallbacks[i] += c;
            any |= c > 0;
        }
        self.runs_with_fallbacks += usize::from(any);
        if matches!(
            status,
            RunStatus::Satisfied | RunStatus::Violated | RunStatus::Error
        ) {
            let key = if robustness.is_nan() {
                f64::NEG_INFINITY
            } else {
                robustness
            };
            self.worst.push((run, status, key));
            self.worst
                .sort_by(|a, b| a.2.total_cmp(&b.2).then(a.0.cmp(&b.0)));
            self.worst.truncate(WORST_RUNS);
        }
        if run < FIGURE_RUNS {
            let first = col("seed").map_or(2, |i| i + 1);
            let last = col("status").unwrap_or(first);
            let values = (first..last)
                .map(|i| parse(rec.get(i).map(String::as_str)))
                .collect();
            self.sample.push((run, status, robustness, values));
        }
        Ok(())
    }

    fn judged(&self) -> usize {
        self.by_status[RunStatus::Satisfied as usize] + self.by_status[RunStatus::Violated as usize]
    }
}

/// The Wilson score interval at 95 % for `k` successes in `n` trials.
pub fn wilson(k: usize, n: usize) -> Option<(f64, f64)> {
    if n == 0 {
        return None;
    }
    let (k, n) = (k as f64, n as f64);
    let z = 1.959_963_984_540_054_f64;
    let p = k / n;
    let denom = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / denom;
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / denom;
    Some(((centre - half).max(0.0), (centre + half).min(1.0)))
}

/// What identifies a sweep's output directory, for merges and replays.
struct Identity {
    sweep_file: String,
    hash: String,
    runs_planned: usize,
    draws: usize,
    seed: u64,
    shards: Vec<Shard>,
}

fn summary_json(
    tally: &Tally,
    id: &Identity,
    parts: &[(Temporal, (f64, f64))],
    out: &Path,
    interrupted: bool,
) -> Value {
    let satisfied = tally.by_status[RunStatus::Satisfied as usize];
    let judged = tally.judged();
    let rate = (judged > 0).then(|| satisfied as f64 / judged as f64);
    let interval = wilson(satisfied, judged);
    let names = bcbf::fallback::FallbackCounts::default().entries();
    let fallbacks: serde_json::Map<String, Value> = names
        .iter()
        .zip(&tally.fallbacks)
        .map(|((n, _), c)| (n.to_string(), json!(c)))
        .collect();
    let part_list = |op: Temporal| -> Vec<Value> {
        parts
            .iter()
            .enumerate()
            .filter(|(_, p)| p.0 == op)
            .map(|(k, p)| {
                let (runs, worst) = tally.part_failed.get(k).copied().unwrap_or((0, f64::NAN));
                let mut v = json!({ "part": k + 1, "interval": [p.1 .0, p.1 .1], "runs": runs });
                if op == Temporal::Always {
                    v["worst_h"] = if runs > 0 { json!(worst) } else { Value::Null };
                }
                v
            })
            .collect()
    };
    let shards: Vec<String> = id.shards.iter().map(|s| s.to_string()).collect();
    json!({
        "sweep": id.sweep_file,
        "sweep_hash": id.hash,
        "bcbf_version": env!("CARGO_PKG_VERSION"),
        "runs_planned": id.runs_planned,
        "draws": id.draws,
        "seed": id.seed,
        "shards": shards,
        "interrupted": interrupted,
        "runs": tally.runs,
        "satisfied": satisfied,
        "violated": tally.by_status[RunStatus::Violated as usize],
        "invalid": tally.by_status[RunStatus::Invalid as usize],
        "error": tally.by_status[RunStatus::Error as usize],
        "satisfaction_rate": { "value": rate, "wilson95": interval.map(|(a, b)| vec![a, b]), "of": "satisfied / (satisfied + violated)" },
        "always_violated": part_list(Temporal::Always),
        "eventually_missed": part_list(Temporal::Eventually),
        "fallbacks": fallbacks,
        "runs_with_fallbacks": tally.runs_with_fallbacks,
        "step_us": {
            "median": tally.steps.quantile(0.5),
            "p99": tally.steps.quantile(0.99),
            "max": tally.steps.quantile(1.0),
        },
        "step_us_histogram": tally.steps.sparse(),
        "worst_runs": tally.worst.iter().map(|(run, status, r)| json!({
            "run": run,
            "status": status.name(),
            "robustness": if r.is_finite() { json!(r) } else { Value::Null },
            "replay": format!("bcbf sweep replay {} {run}", out.display()),
        })).collect::<Vec<_>>(),
        "first_invalid": tally.first_invalid.as_ref().map(|(run, m)| json!({"run": run, "message": m})),
        "certified": tally.certified.map(|c| {
            let rate = |k: usize, n: usize| {
                json!({ "runs": n, "count": k, "rate": (n > 0).then(|| k as f64 / n as f64), "wilson95": wilson(k, n).map(|(a, b)| vec![a, b]) })
            };
            json!({
                "plan": { "certified": c.plan[0], "not_found": c.plan[1], "infeasible": c.plan[2] },
                "safety_plan": { "certified": c.safety_plan[0], "not_found": c.safety_plan[1], "infeasible": c.safety_plan[2] },
                "satisfied_among_certified": rate(c.satisfied_among_certified, c.certified),
                "always_violated_among_safety_certified": rate(c.always_violated_among_safety_certified, c.safety_certified),
            })
        }),
    })
}

/// Progress on stderr: a bar with rate and ETA on a terminal, a plain line per 10 % otherwise.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    total: usize,
    done: usize,
    next_line: usize,
    started: Instant,
    quiet: bool,
}

impl Progress {
    fn new(total: usize, quiet: bool) -> Self {
        use std::io::IsTerminal;
        let bar = (!quiet && std::io::stderr().is_terminal()).then(|| {
            let bar = indicatif::ProgressBar::new(total as u64);
            if let Ok(style) = indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] {pos}/{len} runs ({per_sec}, {eta} left)",
            ) {
                bar.set_style(style.progress_chars("=> "));
            }
            bar
        });
        Progress {
            bar,
            total,
            done: 0,
            next_line: 1,
            started: Instant::now(),
            quiet,
        }
    }

    fn tick(&mut self) {
        self.done += 1;
        if let Some(bar) = &self.bar {
            bar.inc(1);
            return;
        }
        if self.quiet || self.total == 0 {
            return;
        }
        // The highest tenth reached: one line per run at most, when a sweep has fewer than 10.
        let tenth = (self.done * 10 / self.total).min(10);
        if tenth >= self.next_line {
            let secs = self.started.elapsed().as_secs_f64();
            let rate = self.done as f64 / secs.max(1e-9);
            eprintln!(
                "bcbf sweep: {} % ({}/{} runs, {:.1} runs/s, {:.0} s left)",
                tenth * 10,
                self.done,
                self.total,
                rate,
                self.total.saturating_sub(self.done) as f64 / rate.max(1e-9)
            );
            self.next_line = tenth + 1;
        }
    }

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

/// Ctrl-C sets this; workers start no new run once it is set.
static STOP: AtomicBool = AtomicBool::new(false);

/// Writes a kept run's trajectory (`trajectories/run-N.csv`, the columns of `trajectory.csv`:
/// one row per control step, then the final state).
struct TrajectorySink {
    writer: csv::Writer<std::fs::File>,
    last: (f64, Vec<f64>),
    error: Option<String>,
}

impl bcbf::sim::RunSink for TrajectorySink {
    fn sample(&mut self, t: f64, x: &[f64]) -> Result<(), String> {
        self.last.0 = t;
        self.last.1.clear();
        self.last.1.extend_from_slice(x);
        Ok(())
    }
    fn step(&mut self, _index: usize, r: &bcbf::sim::StepRecord) -> Result<(), String> {
        let mut rec = vec![r.t.to_string()];
        rec.extend(r.x.iter().map(|v| v.to_string()));
        rec.extend(r.u.iter().map(|v| v.to_string()));
        rec.extend(r.u_ref.iter().map(|v| v.to_string()));
        self.writer.write_record(&rec).map_err(|e| {
            let e = format!("cannot write the trajectory: {e}");
            self.error = Some(e.clone());
            e
        })
    }
    fn backup(&mut self, _r: &bcbf::sim::BackupRecord) -> Result<(), String> {
        Ok(())
    }
}

/// Runs `run`, writing its trajectory into `dir`.
fn keep_run(sweep: &Sweep, run: usize, dir: &Path, certify: bool) -> RunRow {
    let Ok(scenario) = sweep.scenario(run) else {
        return sweep.run_with(run, None, certify);
    };
    let path = dir.join(format!("run-{run}.csv"));
    let writer = match csv::Writer::from_path(&path) {
        Ok(w) => w,
        Err(e) => {
            let mut row = sweep.run_with(run, None, certify);
            row.message = format!("{} (cannot write {}: {e})", row.message, path.display());
            return row;
        }
    };
    let (states, inputs) = (scenario.plant.state_names(), scenario.plant.input_names());
    let mut head = vec!["t".to_string()];
    head.extend(states.iter().cloned());
    head.extend(inputs.iter().cloned());
    head.extend(inputs.iter().map(|u| format!("{u}_ref")));
    let mut sink = TrajectorySink {
        writer,
        last: (0.0, Vec::new()),
        error: None,
    };
    let _ = sink.writer.write_record(&head);
    let mut row = sweep.run_with(run, Some(&mut sink), certify);
    let mut last: Vec<String> = std::iter::once(sink.last.0)
        .chain(sink.last.1.iter().copied())
        .map(|v| v.to_string())
        .collect();
    last.extend(std::iter::repeat_n(String::new(), 2 * inputs.len()));
    let _ = sink.writer.write_record(&last);
    if let (Err(e), None) = (sink.writer.flush(), &sink.error) {
        sink.error = Some(format!("cannot write the trajectory: {e}"));
    }
    if let Some(e) = sink.error {
        row.message = format!("{} ({e})", row.message).trim().to_string();
    }
    row
}

/// `bcbf sweep FILE`: `Ok(true)` when every judged run is satisfied.
pub fn sweep(opts: &SweepOptions) -> Result<bool> {
    let loaded = load(&opts.file, opts.runs, opts.seed)?;
    let sweep = Arc::new(loaded.sweep);
    let total = sweep.run_count();
    let mine: Vec<usize> = (opts.shard.index..total)
        .step_by(opts.shard.count)
        .collect();
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("cannot create output directory {}", opts.out.display()))?;
    let traj_dir = opts.out.join("trajectories");
    if opts.keep_trajectories {
        std::fs::create_dir_all(&traj_dir)
            .with_context(|| format!("cannot create {}", traj_dir.display()))?;
    }
    let jobs = opts
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    if opts.handle_ctrl_c {
        let _ = ctrlc::set_handler(|| STOP.store(true, Ordering::SeqCst));
    }
    let runs_path = opts.out.join("runs.csv");
    let mut csv_out = csv::Writer::from_path(&runs_path)
        .with_context(|| format!("cannot write {}", runs_path.display()))?;
    let head = header(&sweep, opts.certify);
    csv_out.write_record(&head)?;
    csv_out.flush()?;
    let parts = sweep.parts().to_vec();
    let mut tally = Tally::new(head, parts.len());
    let (tx, rx) = std::sync::mpsc::sync_channel::<RunRow>(4 * jobs);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .build()
        .context("starting the worker threads")?;
    let worker_sweep = Arc::clone(&sweep);
    let keep = opts.keep_trajectories.then(|| traj_dir.clone());
    let certify = opts.certify;
    let work = std::thread::spawn(move || {
        use rayon::prelude::*;
        pool.install(|| {
            mine.par_iter().for_each_with(tx, |tx, &run| {
                if STOP.load(Ordering::SeqCst) {
                    return;
                }
                let row = match &keep {
                    Some(dir) => keep_run(&worker_sweep, run, dir, certify),
                    None => worker_sweep.run_with(run, None, certify),
                };
                let _ = tx.send(row);
            });
        });
    });
    let mut progress = Progress::new(total.div_ceil(opts.shard.count), opts.quiet);
    for row in rx {
        let rec = record(&sweep, &row, opts.certify);
        csv_out.write_record(&rec)?;
        csv_out.flush()?;
        for us in &row.step_us {
            tally
                .steps
                .push(Duration::from_secs_f64(f64::from(*us).max(0.0) * 1e-6));
        }
        tally.add(&rec)?;
        progress.tick();
    }
    let _ = work.join();
    progress.finish();
    let interrupted = STOP.load(Ordering::SeqCst);
    let id = Identity {
        sweep_file: loaded.path.display().to_string(),
        hash: loaded.hash,
        runs_planned: total,
        draws: sweep.file.runs,
        seed: sweep.file.seed,
        shards: vec![opts.shard],
    };
    finish(
        &opts.out,
        &tally,
        &id,
        &parts,
        &sweep,
        interrupted,
        opts.quiet,
    )?;
    if interrupted {
        bail!(
            "interrupted after {} runs; their rows are in {}",
            tally.runs,
            runs_path.display()
        );
    }
    Ok(tally.by_status[RunStatus::Violated as usize] == 0
        && tally.by_status[RunStatus::Error as usize] == 0)
}

fn finish(
    out: &Path,
    tally: &Tally,
    id: &Identity,
    parts: &[(Temporal, (f64, f64))],
    sweep: &Sweep,
    interrupted: bool,
    quiet: bool,
) -> Result<()> {
    let summary = summary_json(tally, id, parts, out, interrupted);
    let path = out.join("summary.json");
    std::fs::write(&path, serde_json::to_string_pretty(&summary)? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))?;
    let columns: Vec<String> = sweep.value_columns();
    let sample: Vec<bcbf_plot::sweep::SampleRun> = tally
        .sample
        .iter()
        .map(|(run, status, r, values)| bcbf_plot::sweep::SampleRun {
            run: *run,
            satisfied: *status == RunStatus::Satisfied,
            judged: matches!(status, RunStatus::Satisfied | RunStatus::Violated),
            robustness: *r,
            values: values.clone(),
        })
        .collect();
    let page = bcbf_plot::sweep::SweepPage {
        title: &id.sweep_file,
        summary: &summary,
        columns: &columns,
        sample: &sample,
        sampled_all: tally.runs <= FIGURE_RUNS,
    };
    bcbf_plot::sweep::write(out, &page).context("drawing the sweep's figures")?;
    if !quiet {
        println!("{}", summary_line(&summary));
        println!("wrote {}", out.display());
    }
    Ok(())
}

/// `runs 1000: satisfied 912 (91.2 %, 95 % CI 89.3–92.8 %), violated 88, invalid 0, error 0`,
/// and with `--certify` the rates among certified runs.
fn summary_line(s: &Value) -> String {
    let mut line = summary_counts(s);
    let c = &s["certified"];
    if !c.is_null() {
        let part = |v: &Value, what: &str| format!("{what} {} of {}", v["count"], v["runs"]);
        line += &format!(
            "\ncertified plans {} (not found {}, infeasible {}); {}; {}",
            c["plan"]["certified"],
            c["plan"]["not_found"],
            c["plan"]["infeasible"],
            part(
                &c["satisfied_among_certified"],
                "satisfied among certified:"
            ),
            part(
                &c["always_violated_among_safety_certified"],
                "Always violated among safety-certified:"
            ),
        );
    }
    line
}

fn summary_counts(s: &Value) -> String {
    let pct = |v: &Value| {
        v.as_f64()
            .map_or("–".to_string(), |x| format!("{:.1}", 100.0 * x))
    };
    let ci = &s["satisfaction_rate"]["wilson95"];
    format!(
        "runs {}: satisfied {} ({} %, 95 % CI {}–{} %), violated {}, invalid {}, error {}; Always parts violated in {} run(s)",
        s["runs"],
        s["satisfied"],
        pct(&s["satisfaction_rate"]["value"]),
        pct(&ci[0]),
        pct(&ci[1]),
        s["violated"],
        s["invalid"],
        s["error"],
        s["always_violated"]
            .as_array()
            .map_or(0, |a| a.iter().filter_map(|p| p["runs"].as_u64()).sum::<u64>()),
    )
}

/// Reads a sweep output directory's `summary.json`.
fn read_summary(dir: &Path) -> Result<Value> {
    let path = dir.join("summary.json");
    let text = std::fs::read_to_string(&path).with_context(|| {
        format!(
            "cannot read {}: not a sweep output directory (bcbf sweep writes runs.csv and summary.json)",
            path.display()
        )
    })?;
    serde_json::from_str(&text).with_context(|| format!("{}: not valid JSON", path.display()))
}

/// `bcbf sweep merge DIR... --out DIR`: the shards' rows in run order, and the summary and page
/// recomputed from them.
pub fn merge(dirs: &[PathBuf], out: &Path, quiet: bool) -> Result<bool> {
    let Some(first) = dirs.first() else {
        bail!("merge needs at least one sweep output directory");
    };
    let s0 = read_summary(first)?;
    let hash = s0["sweep_hash"].as_str().unwrap_or_default().to_string();
    let sweep_file = s0["sweep"].as_str().unwrap_or_default().to_string();
    let mut shards = Vec::new();
    let mut rows: Vec<(usize, Vec<String>)> = Vec::new();
    let mut header: Option<Vec<String>> = None;
    let mut histogram = Histogram::default();
    let mut interrupted = false;
    for dir in dirs {
        let s = read_summary(dir)?;
        interrupted |= s["interrupted"].as_bool().unwrap_or(false);
        let h = s["sweep_hash"].as_str().unwrap_or_default();
        if h != hash {
            bail!(
                "{} is a sweep of {} (hash {}), {} of {} (hash {}): only shards of the same sweep file, scenario, runs and seed merge",
                dir.display(),
                s["sweep"].as_str().unwrap_or("?"),
                short(h),
                first.display(),
                sweep_file,
                short(&hash)
            );
        }
        for sh in s["shards"].as_array().into_iter().flatten() {
            if let Some(sh) = sh.as_str().and_then(|t| t.parse::<Shard>().ok()) {
                shards.push(sh);
            }
        }
        histogram.merge(&Histogram::from_sparse(&s["step_us_histogram"]));
        let path = dir.join("runs.csv");
        let mut reader = csv::Reader::from_path(&path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let head: Vec<String> = reader.headers()?.iter().map(String::from).collect();
        match &header {
            None => header = Some(head),
            Some(h) if *h != head => bail!(
                "{}: its columns differ from {}'s",
                path.display(),
                first.display()
            ),
            Some(_) => {}
        }
        for rec in reader.records() {
            let rec = rec.with_context(|| format!("reading {}", path.display()))?;
            let rec: Vec<String> = rec.iter().map(String::from).collect();
            let run = rec
                .first()
                .and_then(|r| r.parse().ok())
                .with_context(|| format!("{}: a row without a run number", path.display()))?;
            rows.push((run, rec));
        }
    }
    rows.sort_by_key(|r| r.0);
    if let Some(w) = rows.windows(2).find(|w| w[0].0 == w[1].0) {
        bail!(
            "run {} appears twice: the same shard was given twice",
            w[0].0
        );
    }
    let header = header.unwrap_or_default();
    std::fs::create_dir_all(out)
        .with_context(|| format!("cannot create output directory {}", out.display()))?;
    let runs_path = out.join("runs.csv");
    let mut w = csv::Writer::from_path(&runs_path)
        .with_context(|| format!("cannot write {}", runs_path.display()))?;
    w.write_record(&header)?;
    let loaded = reload(&s0)?;
    let parts_count = header
        .iter()
        .filter(|h| h.ends_with("_robustness") && h.starts_with("part"))
        .count();
    let mut tally = Tally::new(header.clone(), parts_count);
    for (_, rec) in &rows {
        w.write_record(rec)?;
        tally.add(rec)?;
    }
    w.flush()?;
    tally.steps = histogram;
    shards.sort_by_key(|s| (s.count, s.index));
    shards.dedup();
    let id = Identity {
        sweep_file: sweep_file.clone(),
        hash,
        runs_planned: loaded.sweep.run_count(),
        draws: loaded.sweep.file.runs,
        seed: loaded.sweep.file.seed,
        shards,
    };
    let parts = loaded.sweep.parts().to_vec();
    finish(out, &tally, &id, &parts, &loaded.sweep, interrupted, quiet)?;
    Ok(tally.by_status[RunStatus::Violated as usize] == 0
        && tally.by_status[RunStatus::Error as usize] == 0)
}

fn short(h: &str) -> &str {
    &h[..h.len().min(12)]
}

/// The sweep a summary describes, loaded again with its draws and seed; refused when the sweep
/// file or its scenario changed since (its hash differs).
fn reload(summary: &Value) -> Result<Loaded> {
    let file = summary["sweep"]
        .as_str()
        .context("summary.json names no sweep file")?;
    let draws = summary["draws"].as_u64().map(|d| d as usize);
    let seed = summary["seed"].as_u64();
    let loaded = load(Path::new(file), draws, seed)
        .with_context(|| format!("reloading the sweep file {file}"))?;
    if loaded.hash != summary["sweep_hash"].as_str().unwrap_or_default() {
        bail!(
            "{file} or its scenario changed since the sweep was run: its runs could not be reproduced"
        );
    }
    Ok(loaded)
}

/// `bcbf sweep replay DIR RUN`: writes the run's scenario as a TOML file (every drawn value and
/// the simulation seed written in) and returns its path and the output directory for `bcbf run`.
pub fn replay(dir: &Path, run: usize, out: Option<PathBuf>) -> Result<(PathBuf, PathBuf)> {
    let s = read_summary(dir)?;
    let loaded = reload(&s)?;
    let planned = loaded.sweep.run_count();
    if run >= planned {
        bail!("the sweep has runs 0..{planned}; there is no run {run}");
    }
    let table = loaded.sweep.run_table(run)?;
    let out = out.unwrap_or_else(|| dir.join(format!("replay-{run}")));
    std::fs::create_dir_all(&out)
        .with_context(|| format!("cannot create output directory {}", out.display()))?;
    let path = out.join("scenario.toml");
    let text = format!(
        "# Run {run} of the sweep {}: every drawn value written in.\n\n{}",
        loaded.path.display(),
        toml::to_string(&table)?
    );
    std::fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))?;
    Ok((path, out))
}
