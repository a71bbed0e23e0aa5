//! The jobs behind the `bcbf` command, as functions: run a scenario and write its files, check
//! it, judge a trace with the monitor, plan, sweep. The binary (`src/main.rs`) parses the command
//! line and calls these; the Python package (`crates/bcbf-py`) calls the same functions, so that
//! both give the same files and the same summaries.
//!
//! Errors are [`anyhow::Error`]s with the context a user needs (the file, the key, the row); this
//! crate is the application layer over the `bcbf` library, whose own errors are typed.

/// `print!` that ignores a closed standard output (`bcbf check | head -1`) instead of panicking;
/// the exit status stays the command's own.
macro_rules! print {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = write!(std::io::stdout(), $($t)*);
    }};
}

/// `println!` that ignores a closed standard output, as [`print!`] does.
macro_rules! println {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($t)*);
    }};
}

pub mod figures;
pub mod output;
pub mod plan;
pub mod summary;
pub mod sweep;
pub mod tables;
pub mod trace;

use anyhow::{Context, Result};
use bcbf::monitor;
use bcbf::scenario::Scenario;
use std::path::{Path, PathBuf};

/// Prints one line on standard output, ignoring a closed one (as the commands' own lines do).
pub fn say(line: &str) {
    println!("{line}");
}

/// The largest scenario file read (64 MiB): far beyond any real scenario, small enough that a
/// stray multi-gigabyte file is refused before it is read into memory.
pub const MAX_SCENARIO_BYTES: u64 = 64 << 20;

/// How messages name the scenario: its file, or the built-in default.
pub fn source_name(path: &Option<PathBuf>) -> String {
    path.as_ref().map_or_else(
        || "<built-in paper scenario>".to_string(),
        |p| p.display().to_string(),
    )
}

/// Reads a scenario or sweep file (`what`), refusing one over [`MAX_SCENARIO_BYTES`].
pub fn read_limited(p: &Path, what: &str) -> Result<String> {
    let size = std::fs::metadata(p)
        .with_context(|| format!("cannot read {what} {}", p.display()))?
        .len();
    anyhow::ensure!(
        size <= MAX_SCENARIO_BYTES,
        "{}: the file has {size} bytes; a {what} file must be ≤ {MAX_SCENARIO_BYTES} bytes",
        p.display()
    );
    std::fs::read_to_string(p).with_context(|| format!("cannot read {what} {}", p.display()))
}

/// Loads a scenario from a file or the built-in default, with overrides.
pub fn load_scenario(path: &Option<PathBuf>, set: &[String]) -> Result<Scenario> {
    Ok(match path {
        Some(p) => {
            let text = read_limited(p, "scenario")?;
            Scenario::from_toml(&text, &p.display().to_string(), set)?
        }
        None => Scenario::from_toml(bcbf::scenario::PAPER_TOML, "<built-in paper scenario>", set)?,
    })
}

/// `bcbf check`: everything `run` validates (including building the filter, which checks each
/// backup schedule), then the task and its schedule, without simulating.
pub fn check(path: Option<PathBuf>, set: &[String]) -> Result<()> {
    let scenario = load_scenario(&path, set)?;
    scenario.filter().with_context(|| source_name(&path))?;
    print!("{}", summary::schedule(&scenario));
    for w in scenario.initial_violations() {
        println!("warning: {w}");
    }
    Ok(())
}

/// The names a task given as text may use when these are the state names: every name, and `p` /
/// `v` stacking `px, py[, pz]` / `vx, vy[, vz]` where at least two of them are names and no name
/// is itself `p` / `v`.
pub fn stacked_variables<S: AsRef<str>>(names: &[S]) -> bcbf::lang::Variables {
    let names: Vec<&str> = names.iter().map(|c| c.as_ref()).collect();
    let mut vars = bcbf::lang::Variables::states(&names);
    for (name, axes) in [("p", ["px", "py", "pz"]), ("v", ["vx", "vy", "vz"])] {
        let present: Vec<&str> = axes
            .iter()
            .copied()
            .take_while(|a| names.contains(a))
            .collect();
        if present.len() >= 2 && !names.contains(&name) {
            vars = vars.with_vector(name, &present);
        }
    }
    vars
}

/// The names a task given as text may use on a trace with these columns (not counting `t`):
/// [`stacked_variables`], with messages that speak of the trace's columns.
pub fn trace_variables<S: AsRef<str>>(columns: &[S]) -> bcbf::lang::Variables {
    stacked_variables(columns).of_trace()
}

/// The state names the task's predicates read (a trace needs these columns, and only these).
pub fn used_columns(task: &bcbf::spec::Task) -> Vec<String> {
    (task.state_names().iter())
        .filter(|n| {
            task.parts().iter().any(|p| {
                p.formula
                    .literals()
                    .iter()
                    .any(|mu| mu.components().contains(n))
            })
        })
        .cloned()
        .collect()
}

/// The monitor's verdict on `trace` for `task`, with `bcbf monitor --json`'s JSON.
pub fn judge_trace(
    task: &bcbf::spec::Task,
    trace: &trace::Trace,
) -> Result<(monitor::Verdict, serde_json::Value)> {
    let names = task.state_names().to_vec();
    let used_names = used_columns(task);
    let used: Vec<bool> = names.iter().map(|n| used_names.contains(n)).collect();
    let states = trace.states(&names, &used)?;
    let verdict = monitor::evaluate(task, &trace.times, &states)
        .with_context(|| format!("monitoring {}", trace.source()))?;
    let json = summary::verdict_json(task, &verdict, trace.times.len());
    Ok((verdict, json))
}

/// `bcbf monitor`: `Ok(satisfied)` when the trace could be judged.
pub fn monitor_trace(
    path: &Path,
    task: Option<String>,
    scenario: Option<PathBuf>,
    json: bool,
) -> Result<bool> {
    let trace = trace::Trace::read(path)?;
    let task = match (task, scenario) {
        (Some(text), _) => bcbf::lang::parse_task(&text, &trace_variables(&trace.columns()))
            .map_err(|e| anyhow::anyhow!("--task: {e}"))?,
        (None, Some(file)) => {
            let text = std::fs::read_to_string(&file)
                .with_context(|| format!("cannot read scenario {}", file.display()))?;
            Scenario::from_toml::<&str>(&text, &file.display().to_string(), &[])?.task
        }
        (None, None) => anyhow::bail!("{}", monitor_needs_a_task(path)),
    };
    let (verdict, verdict_json) = judge_trace(&task, &trace)?;
    if json {
        let text =
            serde_json::to_string_pretty(&verdict_json).context("serializing the verdict")?;
        println!("{text}");
    } else {
        print!("{}", summary::verdict_human(&task, &verdict));
    }
    Ok(verdict.satisfied)
}

/// `bcbf monitor TRACE` without a task: what to give, with an example of each way.
fn monitor_needs_a_task(trace: &Path) -> String {
    let trace = trace.display();
    format!(
        "monitor needs a task: give it as text with --task or take a scenario's with --scenario, e.g.\n  \
         bcbf monitor {trace} --task 'G[0,6] (norm(p - [5,2])^2 >= 1.5^2)'\n  \
         bcbf monitor {trace} --scenario scenarios/paper.toml"
    )
}

/// What to draw after the data files are written.
#[derive(Debug, Clone, Copy)]
pub struct Plots {
    /// Draw the backups of every `backup_every`-th control step.
    pub backup_every: usize,
}

/// Where a run's four data files (`trajectory.csv`, `backups.csv`, `steps.csv`, `samples.csv`)
/// go.
#[derive(Debug, Clone, Copy)]
pub enum RunFiles<'a> {
    /// Into this directory (created if missing), with `summary.json` and the figures.
    Dir(&'a Path),
    /// Into memory: the run's [`RunOutcome::tables`].
    Memory,
}

/// What a run leaves: the monitor's verdict, the content of `summary.json`, and the data files'
/// text when they were written to memory.
pub struct RunOutcome {
    /// The monitor's verdict on the closed-loop samples.
    pub verdict: monitor::Verdict,
    /// The run's statistics (fallbacks, timings, start-up events).
    pub stats: summary::RunStats,
    /// The content of `summary.json`.
    pub summary: serde_json::Value,
    /// The CSV text of `trajectory.csv`, `backups.csv`, `steps.csv` and `samples.csv`, for
    /// [`RunFiles::Memory`].
    pub tables: Option<output::RunTables>,
    /// The per-step timings of each of the `repeat` runs.
    pub timings: summary::RepeatTimings,
    /// What the figures need of the run, decimated (with [`RunOptions::plots`] and
    /// [`RunFiles::Dir`]); [`write_figures`] draws them.
    pub plot_run: Option<bcbf::sim::Run>,
}

/// Options of [`run_scenario`].
#[derive(Debug, Clone, Copy)]
pub struct RunOptions {
    /// Keep what the figures need ([`write_figures`] draws them; only with [`RunFiles::Dir`]).
    pub plots: Option<Plots>,
    /// Run the closed loop this many times in all (≥ 1; a fresh filter each time); the outputs
    /// are the first run's and the timings are pooled.
    pub repeat: usize,
    /// Say nothing on the terminal (no progress bar, no figure lines). The warnings about Always
    /// parts violated at their window's start are in the summary's `warnings`; `bcbf run` prints
    /// them too.
    pub quiet: bool,
}

/// Runs a scenario; the data files are written as the run goes and the monitor judges its
/// samples on the fly, so memory does not grow with the run's length when the files go to a
/// directory; the figures are drawn from a decimated copy (`output::PlotKeep`). `source` names
/// the scenario in messages.
pub fn run_scenario(
    scenario: &Scenario,
    source: &str,
    files: RunFiles<'_>,
    options: &RunOptions,
) -> Result<RunOutcome> {
    let mut filter = scenario.filter().with_context(|| source.to_string())?;
    let steps = bcbf::sim::step_count(
        scenario.duration,
        scenario.settings.dt,
        bcbf::sim::MAX_STEPS,
    )
    .map_err(|e| anyhow::anyhow!("duration: {e}"))?;
    let plant = scenario.plant.as_ref();
    let shape = (plant.state_names(), plant.input_names());
    let plots = match files {
        RunFiles::Dir(_) => options.plots,
        RunFiles::Memory => None,
    };
    let keep = plots.map(|p| {
        output::PlotKeep::new(
            shape.0,
            shape.1,
            steps,
            scenario.settings.substeps,
            p.backup_every,
        )
    });
    let progress = progress_bar(steps, options.quiet);
    let (verdict, stats, plot_run, tables) = match files {
        RunFiles::Dir(out) => {
            std::fs::create_dir_all(out)
                .with_context(|| format!("cannot create output directory {}", out.display()))?;
            let writer = output::RunWriter::create(out, &scenario.task, shape, keep, progress)?;
            let (verdict, stats, plot_run, _) = stream(scenario, source, &mut filter, writer)?;
            (verdict, stats, plot_run, None)
        }
        RunFiles::Memory => {
            let writer = output::RunWriter::in_memory(&scenario.task, shape, progress)?;
            let (verdict, stats, plot_run, buffers) =
                stream(scenario, source, &mut filter, writer)?;
            let tables = output::RunTables::from_buffers(buffers)?;
            (verdict, stats, plot_run, Some(tables))
        }
    };
    let mut timings = summary::RepeatTimings::default();
    timings.add(&stats.timings);
    for _ in 1..options.repeat {
        let mut sink = output::TimingsOnly::default();
        let again = scenario.simulate_with(&mut scenario.filter()?, &mut sink)?;
        anyhow::ensure!(
            again.final_state == stats.end.final_state,
            "a repeated run ended elsewhere ({:?} against {:?}): the closed loop is not deterministic",
            again.final_state,
            stats.end.final_state
        );
        timings.add(&sink.timings);
    }
    let mut json = summary::json(scenario, &stats, &verdict);
    json["solver"] = summary::solver_json(&filter, &scenario.task).into();
    if options.repeat > 1 {
        json["timing_us"]["repeat"] = summary::repeat_json(&timings);
    }
    if let RunFiles::Dir(out) = files {
        let text = serde_json::to_string_pretty(&json).context("serializing the summary")?;
        std::fs::write(out.join("summary.json"), text + "\n")
            .with_context(|| format!("cannot write {}", out.join("summary.json").display()))?;
    }
    Ok(RunOutcome {
        verdict,
        stats,
        summary: json,
        tables,
        timings,
        plot_run,
    })
}

/// The scenario's closed loop with `filter`, streamed into `writer`, and what the writer leaves.
#[allow(clippy::type_complexity)]
fn stream<W: std::io::Write>(
    scenario: &Scenario,
    source: &str,
    filter: &mut bcbf::filter::SafetyFilter,
    mut writer: output::RunWriter<W>,
) -> Result<(
    monitor::Verdict,
    summary::RunStats,
    Option<bcbf::sim::Run>,
    [W; 4],
)> {
    let end = scenario
        .simulate_with(filter, &mut writer)
        .with_context(|| format!("{source}: simulating"))?;
    writer.finish(end)
}

/// Draws the figures and `report.html` of a run written to `out` by [`run_scenario`] with
/// [`RunOptions::plots`] set (without it there is nothing to draw from).
pub fn write_figures(
    scenario: &Scenario,
    out: &Path,
    outcome: &RunOutcome,
    plots: Plots,
    quiet: bool,
) {
    if let Some(run) = &outcome.plot_run {
        let data = bcbf_plot::RunData {
            name: &scenario.name,
            task: &scenario.task,
            run,
            verdict: &outcome.verdict,
            bounds: &scenario.bounds,
            position: scenario.plant.position(),
        };
        figures::write(out, &data, &outcome.summary, plots.backup_every, quiet);
    }
}

/// `bcbf run`: runs a scenario, writes its files into `out` and prints its summary;
/// `Ok(satisfied)` when it completed.
pub fn run(
    path: Option<PathBuf>,
    out: &Path,
    set: &[String],
    quiet: bool,
    repeat: usize,
    plots: Option<Plots>,
) -> Result<bool> {
    let scenario = load_scenario(&path, set)?;
    let options = RunOptions {
        plots,
        repeat,
        quiet,
    };
    let outcome = run_scenario(&scenario, &source_name(&path), RunFiles::Dir(out), &options)?;
    for w in &outcome.stats.end.window_start_violations {
        eprintln!("bcbf: warning: {w}");
    }
    if quiet {
        println!("{}", summary::verdict_line(&outcome.verdict));
    } else {
        print!(
            "{}",
            summary::human(&scenario, &outcome.stats, &outcome.verdict, out)
        );
        if repeat > 1 {
            print!("{}", summary::repeat_lines(&outcome.timings));
        }
    }
    // The figures come after the summary lines, as they take longest.
    if let Some(plots) = plots {
        write_figures(&scenario, out, &outcome, plots, quiet);
    }
    Ok(outcome.verdict.satisfied)
}

/// A progress bar on stderr for a run of `steps` control steps, when stderr is a terminal, the
/// run is long enough to watch (over 10,000 steps) and not `quiet`.
fn progress_bar(steps: usize, quiet: bool) -> Option<indicatif::ProgressBar> {
    use std::io::IsTerminal;
    if quiet || steps <= 10_000 || !std::io::stderr().is_terminal() {
        return None;
    }
    let bar = indicatif::ProgressBar::new(steps as u64);
    let style = indicatif::ProgressStyle::with_template(
        "{elapsed_precise} [{bar:40}] {pos}/{len} steps ({per_sec}, {eta} left)",
    )
    .map(|s| s.progress_chars("=> "));
    if let Ok(style) = style {
        bar.set_style(style);
    }
    Some(bar)
}
