//! `bcbf`: simulate a scenario under the backup-CBF safety filter, verify it with the monitor, and
//! write the trajectory, the backup trajectories, a summary, the figures and an HTML report.
//!
//! Exit status: 0 when the run completed and the monitor says the task holds, 1 when it completed
//! and the task is violated, 2 on bad input or an internal failure. `bcbf plan` exits 0 when its
//! plan is certified and 1 when none is found or the task is proven infeasible.

use anyhow::Context;
use bcbf_cli::{check, load_scenario, monitor_trace, plan, run, source_name, sweep, Plots};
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
                        bcbf_cli::say(&format!("wrote {}", scenario.display()));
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
                        handle_ctrl_c: true,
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
