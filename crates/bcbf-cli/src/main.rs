//! `bcbf`: simulate a scenario under the backup-CBF safety filter, verify it with the monitor, and
//! write the trajectory, the backup trajectories, a summary, the figures and an HTML report.
//!
//! Exit status: 0 when the run completed and the monitor says the task holds, 1 when it completed
//! and the task is violated, 2 on bad input or an internal failure. `bcbf plan` exits 0 when its
//! plan is certified and 1 when none is found or the task is proven infeasible.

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

mod figures;
mod output;
mod plan;
mod summary;
mod sweep;
mod trace;

use anyhow::{Context, Result};
use bcbf::monitor;
use bcbf::scenario::Scenario;
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "bcbf",
    version,
    about = "Backup-CBF safety filter for timed reach-avoid tasks"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Simulate a scenario (default: the paper's Section V), verify it and write the results.
    Run {
        /// Scenario file (TOML); without it the built-in paper scenario runs.
        scenario: Option<PathBuf>,
        /// Output directory for trajectory.csv, backups.csv, steps.csv, samples.csv, summary.json,
        /// the figures and report.html.
        #[arg(long, default_value = "bcbf-out")]
        out: PathBuf,
        /// Override a scenario field by its dotted TOML path, e.g. `--set input.upper=[10,10]`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Print only the verdict line.
        #[arg(long)]
        quiet: bool,
        /// Do not draw the figures (SVG and PNG) nor report.html.
        #[arg(long)]
        no_plots: bool,
        /// Draw the backup trajectories of every K-th control step in backups.svg/.png.
        #[arg(long, value_name = "K", default_value_t = 5,
              value_parser = clap::value_parser!(u64).range(1..))]
        backup_every: u64,
        /// Rerun the closed loop N times in all (fresh filter each time) and report the
        /// distribution of the per-step timings over the runs; the outputs are those of the first run.
        #[arg(long, value_name = "N", default_value_t = 1,
              value_parser = clap::value_parser!(u64).range(1..=10_000))]
        repeat: u64,
    },
    /// Validate a scenario without simulating: print the parsed task, its Always and Eventually
    /// parts, and each Eventually part's backup schedule.
    Check {
        /// Scenario file (TOML); without it the built-in paper scenario.
        scenario: Option<PathBuf>,
        /// Override a scenario field by its dotted TOML path, as for `run`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
    },
    /// Run a scenario family under uncertainty in parallel (docs/sweep.md): `bcbf sweep FILE`,
    /// `bcbf sweep merge DIR... --out DIR`, `bcbf sweep replay DIR RUN`.
    #[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
    Sweep {
        #[command(subcommand)]
        action: Option<SweepAction>,
        /// The sweep file (TOML).
        #[arg(required = true)]
        file: Option<PathBuf>,
        /// Random draws, instead of the file's `runs` (each combined with every grid point).
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
        runs: Option<u64>,
        /// Seed of the draws, instead of the file's `seed`.
        #[arg(long)]
        seed: Option<u64>,
        /// Worker threads; default every core.
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..=1024))]
        jobs: Option<u64>,
        /// Run only shard I of N (I counted from 0): the runs r with r mod N = I. Merge the
        /// shards' directories with `bcbf sweep merge`.
        #[arg(long, value_name = "I/N", default_value = "0/1")]
        shard: sweep::Shard,
        /// Output directory for runs.csv, summary.json, sweep.html and the figures.
        #[arg(long, default_value = "bcbf-sweep")]
        out: PathBuf,
        /// Keep each run's trajectory in trajectories/run-N.csv.
        #[arg(long)]
        keep_trajectories: bool,
        /// No progress and no summary lines.
        #[arg(long)]
        quiet: bool,
        /// Ask the planner (bcbf plan) of every run whether its task, and its Always parts
        /// alone, have a certified plan: the `plan` and `safety_plan` columns, and the rates
        /// among certified runs in summary.json.
        #[arg(long)]
        certify: bool,
    },
    /// Search an input trajectory for the whole task from the initial state, within the input
    /// bounds and ignoring the reference, and certify it with the monitor (docs/plan.md). Exit 0
    /// when certified, 1 when not found or proven infeasible, 2 on bad input.
    Plan {
        /// Scenario file (TOML); without it the built-in paper scenario.
        scenario: Option<PathBuf>,
        /// Output directory for plan.json, plan.csv and plan.svg/.png.
        #[arg(long, default_value = "bcbf-out")]
        out: PathBuf,
        /// Override a scenario field by its dotted TOML path, as for `run`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Print plan.json on standard output instead of the summary.
        #[arg(long)]
        json: bool,
        /// Plan for the Always parts only: is there a trajectory that keeps every Always part?
        #[arg(long)]
        safety_only: bool,
        /// Do not draw the trajectory figure.
        #[arg(long)]
        no_plots: bool,
    },
    /// Evaluate a task on a recorded trace (CSV with a column `t` and one per variable).
    Monitor {
        /// The trace; columns not used by the task are ignored, samples may be uneven.
        trace: PathBuf,
        /// The task in the task language, e.g. `G[0,6] (norm(p - [5,2])^2 >= 1.5^2)`; its variables
        /// are the trace's columns, and `p`/`v` stack `px, py[, pz]`/`vx, vy[, vz]` where present.
        #[arg(long, conflicts_with = "scenario")]
        task: Option<String>,
        /// Take the task (and its variables) from a scenario file instead.
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Print the verdict as JSON.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
enum SweepAction {
    /// Join the output directories of a sweep's shards: rows in run order, summary and page
    /// recomputed.
    Merge {
        /// The shards' output directories.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Output directory of the merged sweep.
        #[arg(long)]
        out: PathBuf,
        /// No summary lines.
        #[arg(long)]
        quiet: bool,
    },
    /// Write one run's scenario as a TOML file (every drawn value written in) and run it with
    /// the full outputs and figures, as `bcbf run` does.
    Replay {
        /// The sweep's output directory.
        dir: PathBuf,
        /// The run number (the `run` column of runs.csv).
        run: usize,
        /// Output directory; default DIR/replay-RUN.
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Run {
            scenario,
            out,
            set,
            quiet,
            no_plots,
            backup_every,
            repeat,
        } => match run(
            scenario,
            &out,
            &set,
            quiet,
            usize::try_from(repeat).unwrap_or(1),
            (!no_plots).then_some(Plots {
                backup_every: usize::try_from(backup_every).unwrap_or(usize::MAX),
            }),
        ) {
            Ok(true) => ExitCode::from(0),
            Ok(false) => ExitCode::from(1),
            Err(e) => {
                eprintln!("bcbf: error: {e:#}");
                ExitCode::from(2)
            }
        },
        Command::Check { scenario, set } => match check(scenario, &set) {
            Ok(()) => ExitCode::from(0),
            Err(e) => {
                eprintln!("bcbf: error: {e:#}");
                ExitCode::from(2)
            }
        },
        Command::Sweep {
            action,
            file,
            runs,
            seed,
            jobs,
            shard,
            out,
            keep_trajectories,
            quiet,
            certify,
        } => {
            let result = match action {
                Some(SweepAction::Merge { dirs, out, quiet }) => sweep::merge(&dirs, &out, quiet),
                Some(SweepAction::Replay { dir, run: n, out }) => sweep::replay(&dir, n, out)
                    .and_then(|(scenario, out)| {
                        println!("wrote {}", scenario.display());
                        run(
                            Some(scenario),
                            &out,
                            &[],
                            false,
                            1,
                            Some(Plots { backup_every: 5 }),
                        )
                    }),
                None => match file {
                    Some(file) => sweep::sweep(&sweep::SweepOptions {
                        file,
                        runs: runs.and_then(|r| usize::try_from(r).ok()),
                        seed,
                        jobs: jobs.and_then(|j| usize::try_from(j).ok()),
                        shard,
                        out,
                        keep_trajectories,
                        quiet,
                        certify,
                    }),
                    None => Err(anyhow::anyhow!("sweep needs a sweep file: bcbf sweep FILE")),
                },
            };
            match result {
                Ok(true) => ExitCode::from(0),
                Ok(false) => ExitCode::from(1),
                Err(e) => {
                    eprintln!("bcbf: error: {e:#}");
                    ExitCode::from(2)
                }
            }
        }
        Command::Plan {
            scenario,
            out,
            set,
            json,
            safety_only,
            no_plots,
        } => {
            let args = plan::PlanArgs {
                out: &out,
                json,
                safety_only,
                no_plots,
            };
            match load_scenario(&scenario, &set).and_then(|s| {
                s.filter().with_context(|| source_name(&scenario))?;
                plan::plan(&s, &args)
            }) {
                Ok(bcbf::plan::PlanStatus::Certified) => ExitCode::from(0),
                Ok(_) => ExitCode::from(1),
                Err(e) => {
                    eprintln!("bcbf: error: {e:#}");
                    ExitCode::from(2)
                }
            }
        }
        Command::Monitor {
            trace,
            task,
            scenario,
            json,
        } => match monitor_trace(&trace, task, scenario, json) {
            Ok(true) => ExitCode::from(0),
            Ok(false) => ExitCode::from(1),
            Err(e) => {
                eprintln!("bcbf: error: {e:#}");
                ExitCode::from(2)
            }
        },
    }
}

/// The largest scenario file read (64 MiB): far beyond any real scenario, small enough that a
/// stray multi-gigabyte file is refused before it is read into memory.
const MAX_SCENARIO_BYTES: u64 = 64 << 20;

/// How messages name the scenario: its file, or the built-in default.
fn source_name(path: &Option<PathBuf>) -> String {
    path.as_ref().map_or_else(
        || "<built-in paper scenario>".to_string(),
        |p| p.display().to_string(),
    )
}

/// Reads a scenario or sweep file (`what`), refusing one over [`MAX_SCENARIO_BYTES`].
fn read_limited(p: &std::path::Path, what: &str) -> Result<String> {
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
fn load_scenario(path: &Option<PathBuf>, set: &[String]) -> Result<Scenario> {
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
fn check(path: Option<PathBuf>, set: &[String]) -> Result<()> {
    let scenario = load_scenario(&path, set)?;
    scenario.filter().with_context(|| source_name(&path))?;
    print!("{}", summary::schedule(&scenario));
    for w in scenario.initial_violations() {
        println!("warning: {w}");
    }
    Ok(())
}

/// `bcbf monitor`: `Ok(satisfied)` when the trace could be judged.
fn monitor_trace(
    path: &std::path::Path,
    task: Option<String>,
    scenario: Option<PathBuf>,
    json: bool,
) -> Result<bool> {
    let trace = trace::Trace::read(path)?;
    let task = match (task, scenario) {
        (Some(text), _) => {
            let columns = trace.columns();
            let mut vars = bcbf::lang::Variables::states(&columns).of_trace();
            for (name, axes) in [("p", ["px", "py", "pz"]), ("v", ["vx", "vy", "vz"])] {
                let present: Vec<&str> = axes
                    .iter()
                    .copied()
                    .take_while(|a| columns.iter().any(|c| c == a))
                    .collect();
                if present.len() >= 2 && !columns.iter().any(|c| c == name) {
                    vars = vars.with_vector(name, &present);
                }
            }
            bcbf::lang::parse_task(&text, &vars).map_err(|e| anyhow::anyhow!("--task: {e}"))?
        }
        (None, Some(file)) => {
            let text = std::fs::read_to_string(&file)
                .with_context(|| format!("cannot read scenario {}", file.display()))?;
            Scenario::from_toml::<&str>(&text, &file.display().to_string(), &[])?.task
        }
        (None, None) => anyhow::bail!("{}", monitor_needs_a_task(path)),
    };
    let names = task.state_names().to_vec();
    let used: Vec<bool> = names
        .iter()
        .map(|n| {
            task.parts().iter().any(|p| {
                p.formula
                    .literals()
                    .iter()
                    .any(|mu| mu.components().contains(n))
            })
        })
        .collect();
    let states = trace.states(&names, &used)?;
    let verdict = monitor::evaluate(&task, &trace.times, &states)
        .with_context(|| format!("monitoring {}", path.display()))?;
    if json {
        let text = serde_json::to_string_pretty(&summary::verdict_json(
            &task,
            &verdict,
            trace.times.len(),
        ))
        .context("serializing the verdict")?;
        println!("{text}");
    } else {
        print!("{}", summary::verdict_human(&task, &verdict));
    }
    Ok(verdict.satisfied)
}

/// `bcbf monitor TRACE` without a task: what to give, with an example of each way.
fn monitor_needs_a_task(trace: &std::path::Path) -> String {
    let trace = trace.display();
    format!(
        "monitor needs a task: give it as text with --task or take a scenario's with --scenario, e.g.\n  \
         bcbf monitor {trace} --task 'G[0,6] (norm(p - [5,2])^2 >= 1.5^2)'\n  \
         bcbf monitor {trace} --scenario scenarios/paper.toml"
    )
}

/// What to draw after the data files are written.
struct Plots {
    backup_every: usize,
}

/// Runs a scenario; `Ok(satisfied)` when it completed. The data files are written as the run
/// goes and the monitor judges its samples on the fly, so memory does not grow with the run's
/// length; the figures are drawn from a decimated copy (`output::PlotKeep`).
fn run(
    path: Option<PathBuf>,
    out: &std::path::Path,
    set: &[String],
    quiet: bool,
    repeat: usize,
    plots: Option<Plots>,
) -> Result<bool> {
    let scenario = load_scenario(&path, set)?;
    let mut filter = scenario.filter().with_context(|| source_name(&path))?;
    std::fs::create_dir_all(out)
        .with_context(|| format!("cannot create output directory {}", out.display()))?;
    let steps = bcbf::sim::step_count(
        scenario.duration,
        scenario.settings.dt,
        bcbf::sim::MAX_STEPS,
    )
    .map_err(|e| anyhow::anyhow!("duration: {e}"))?;
    let plant = scenario.plant.as_ref();
    let keep = plots.as_ref().map(|p| {
        output::PlotKeep::new(
            plant.state_names(),
            plant.input_names(),
            steps,
            scenario.settings.substeps,
            p.backup_every,
        )
    });
    let mut writer = output::RunWriter::create(
        out,
        &scenario.task,
        (plant.state_names(), plant.input_names()),
        keep,
        progress_bar(steps, quiet),
    )?;
    let end = scenario
        .simulate_with(&mut filter, &mut writer)
        .with_context(|| format!("{}: simulating", source_name(&path)))?;
    for w in &end.window_start_violations {
        eprintln!("bcbf: warning: {w}");
    }
    let final_state = end.final_state.clone();
    let (verdict, stats, plot_run) = writer.finish(end)?;
    let mut timings = summary::RepeatTimings::default();
    timings.add(&stats.timings);
    for _ in 1..repeat {
        let mut sink = output::TimingsOnly::default();
        let again = scenario.simulate_with(&mut scenario.filter()?, &mut sink)?;
        anyhow::ensure!(
            again.final_state == final_state,
            "a repeated run ended elsewhere ({:?} against {:?}): the closed loop is not deterministic",
            again.final_state,
            final_state
        );
        timings.add(&sink.timings);
    }
    let mut json = summary::json(&scenario, &stats, &verdict);
    json["solver"] = summary::solver_json(&filter, &scenario.task).into();
    if repeat > 1 {
        json["timing_us"]["repeat"] = summary::repeat_json(&timings);
    }
    let text = serde_json::to_string_pretty(&json).context("serializing the summary")?;
    std::fs::write(out.join("summary.json"), text + "\n")
        .with_context(|| format!("cannot write {}", out.join("summary.json").display()))?;
    if quiet {
        println!("{}", summary::verdict_line(&verdict));
    } else {
        print!("{}", summary::human(&scenario, &stats, &verdict, out));
        if repeat > 1 {
            print!("{}", summary::repeat_lines(&timings));
        }
    }
    if let (Some(plots), Some(run)) = (plots, plot_run) {
        let data = bcbf_plot::RunData {
            name: &scenario.name,
            task: &scenario.task,
            run: &run,
            verdict: &verdict,
            bounds: &scenario.bounds,
            position: scenario.plant.position(),
        };
        figures::write(out, &data, &json, plots.backup_every, quiet);
    }
    Ok(verdict.satisfied)
}

/// A progress bar on stderr for a run of `steps` control steps, when stderr is a terminal, the
/// run is long enough to watch (over 10,000 steps) and not `--quiet`.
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
