//! `bcbf`: simulate a scenario under the backup-CBF safety filter, verify it with the monitor, and
//! write the trajectory, the backup trajectories, a summary, the figures and an HTML report.
//!
//! Exit status: 0 when the run completed and the monitor says the task holds, 1 when it completed
//! and the task is violated, 2 on bad input or an internal failure.

mod figures;
mod output;
mod summary;

use anyhow::{Context, Result};
use bcbf::filter::SafetyFilter;
use bcbf::monitor;
use bcbf::scenario::Scenario;
use bcbf::sim::simulate;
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
        /// Output directory for trajectory.csv, backups.csv, steps.csv and summary.json.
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
        } => match run(
            scenario,
            &out,
            &set,
            quiet,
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
    }
}

/// What to draw after the data files are written.
struct Plots {
    backup_every: usize,
}

/// Runs a scenario; `Ok(satisfied)` when it completed.
fn run(
    path: Option<PathBuf>,
    out: &std::path::Path,
    set: &[String],
    quiet: bool,
    plots: Option<Plots>,
) -> Result<bool> {
    let scenario = match &path {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("cannot read scenario {}", p.display()))?;
            Scenario::from_toml(&text, &p.display().to_string(), set)?
        }
        None => Scenario::from_toml(bcbf::scenario::PAPER_TOML, "<built-in paper scenario>", set)?,
    };
    let plant = scenario.plant.as_ref();
    let mut filter = SafetyFilter::new(
        plant,
        scenario.task.clone(),
        scenario.settings.clone(),
        scenario.bounds.clone(),
    )
    .with_context(|| format!("scenario {}", scenario.name))?;
    let run = simulate(
        plant,
        &mut filter,
        &scenario.reference,
        &scenario.initial_state,
        scenario.duration,
    )
    .with_context(|| format!("simulating scenario {}", scenario.name))?;
    let verdict = monitor::evaluate(&scenario.task, &run.sample_times, &run.samples)
        .context("monitoring the closed-loop trajectory")?;
    std::fs::create_dir_all(out)
        .with_context(|| format!("cannot create output directory {}", out.display()))?;
    output::write_trajectory(&out.join("trajectory.csv"), &run)?;
    output::write_backups(&out.join("backups.csv"), &run)?;
    let parts: Vec<(usize, bool)> = (scenario.task.parts().iter().enumerate())
        .map(|(i, p)| (i, p.op == bcbf::spec::Temporal::Eventually))
        .collect();
    output::write_steps(&out.join("steps.csv"), &run, &parts)?;
    let json = summary::json(&scenario, &run, &verdict);
    let text = serde_json::to_string_pretty(&json).context("serializing the summary")?;
    std::fs::write(out.join("summary.json"), text + "\n")
        .with_context(|| format!("cannot write {}", out.join("summary.json").display()))?;
    if quiet {
        println!("{}", summary::verdict_line(&verdict));
    } else {
        print!("{}", summary::human(&scenario, &run, &verdict, out));
    }
    if let Some(plots) = plots {
        let data = bcbf_plot::RunData {
            name: &scenario.name,
            task: &scenario.task,
            run: &run,
            verdict: &verdict,
            bounds: &scenario.bounds,
            position: plant.position(),
        };
        figures::write(out, &data, &json, plots.backup_every, quiet);
    }
    Ok(verdict.satisfied)
}
