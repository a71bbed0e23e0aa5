//! The run's data files, written as the run goes (`RunWriter`, a `bcbf::sim::RunSink`):
//! `trajectory.csv`, `backups.csv`, `steps.csv` and `samples.csv`, with the monitor judging the
//! samples on the fly, so that a run's memory does not grow with its length. What the figures
//! need of the whole run is kept decimated (`PlotKeep`).

use crate::summary::{RunStats, RunTimings, StartUp};
use anyhow::{Context, Result};
use bcbf::monitor::OnlineMonitor;
use bcbf::sim::{BackupRecord, Run, RunEnd, RunSink, StepRecord};
use std::fs::File;
use std::io::Write;
use std::path::Path;

/// The most control steps the figures are drawn from; longer runs keep every `k`-th step and
/// sample, with `k = ceil(steps / MAX_PLOT_STEPS)`.
pub const MAX_PLOT_STEPS: usize = 20_000;

/// What the figures keep of a run: every `every`-th step and monitor sample, and the backups of
/// every `backup_every`-th kept step.
pub struct PlotKeep {
    /// The decimated run.
    pub run: Run,
    every: usize,
    backup_every: usize,
    samples_seen: usize,
    substeps: usize,
}

impl PlotKeep {
    /// Keeps what figures of a run of `steps` steps need, drawing backups every `backup_every`
    /// steps.
    pub fn new(
        state_names: &[String],
        input_names: &[String],
        steps: usize,
        substeps: usize,
        backup_every: usize,
    ) -> Self {
        let every = steps.div_ceil(MAX_PLOT_STEPS).max(1);
        PlotKeep {
            run: Run {
                state_names: state_names.to_vec(),
                input_names: input_names.to_vec(),
                steps: Vec::new(),
                final_state: Vec::new(),
                final_time: 0.0,
                sample_times: Vec::new(),
                samples: Vec::new(),
                backups: Vec::new(),
                fallbacks: Default::default(),
                window_start_violations: Vec::new(),
            },
            every,
            backup_every: if every > 1 { every * backup_every } else { 1 },
            samples_seen: 0,
            substeps,
        }
    }
}

/// Writes the data files of a run as it goes, into files or (`W = Vec<u8>`) into memory.
pub struct RunWriter<W: Write = File> {
    trajectory: csv::Writer<W>,
    backups: csv::Writer<W>,
    steps: csv::Writer<W>,
    samples: csv::Writer<W>,
    parts: Vec<(usize, bool)>,
    n: usize,
    m: usize,
    monitor: OnlineMonitor,
    timings: RunTimings,
    start_up: StartUp,
    modified: usize,
    plot: Option<PlotKeep>,
    progress: Option<indicatif::ProgressBar>,
    row: Vec<String>,
}

fn create(out: &Path, name: &str) -> Result<csv::Writer<File>> {
    let path = out.join(name);
    csv::Writer::from_path(&path).with_context(|| format!("cannot write {}", path.display()))
}

/// The four data files of a run written to memory ([`RunWriter::in_memory`]), as CSV text.
#[derive(Debug, Clone)]
pub struct RunTables {
    /// `trajectory.csv`.
    pub trajectory: String,
    /// `backups.csv`.
    pub backups: String,
    /// `steps.csv`.
    pub steps: String,
    /// `samples.csv`.
    pub samples: String,
}

impl RunTables {
    /// The tables from [`RunWriter::finish`]'s buffers (trajectory, backups, steps, samples).
    pub fn from_buffers(buffers: [Vec<u8>; 4]) -> Result<Self> {
        let [trajectory, backups, steps, samples] =
            buffers.map(|b| String::from_utf8(b).context("the run's CSV text is not UTF-8"));
        Ok(RunTables {
            trajectory: trajectory?,
            backups: backups?,
            steps: steps?,
            samples: samples?,
        })
    }
}

impl RunWriter<File> {
    /// Opens the four files in `out` and writes their headers.
    pub fn create(
        out: &Path,
        task: &bcbf::spec::Task,
        run_shape: (&[String], &[String]),
        plot: Option<PlotKeep>,
        progress: Option<indicatif::ProgressBar>,
    ) -> Result<Self> {
        let files = [
            create(out, "trajectory.csv")?,
            create(out, "backups.csv")?,
            create(out, "steps.csv")?,
            create(out, "samples.csv")?,
        ];
        RunWriter::with_writers(files, task, run_shape, plot, progress)
    }
}

impl RunWriter<Vec<u8>> {
    /// Writes the four tables into memory ([`RunTables`]), without figures.
    pub fn in_memory(
        task: &bcbf::spec::Task,
        run_shape: (&[String], &[String]),
        progress: Option<indicatif::ProgressBar>,
    ) -> Result<Self> {
        let buffers = [0; 4].map(|_| csv::Writer::from_writer(Vec::new()));
        RunWriter::with_writers(buffers, task, run_shape, None, progress)
    }
}

impl<W: Write> RunWriter<W> {
    /// Writes the headers into the trajectory, backups, steps and samples writers.
    fn with_writers(
        writers: [csv::Writer<W>; 4],
        task: &bcbf::spec::Task,
        run_shape: (&[String], &[String]),
        plot: Option<PlotKeep>,
        progress: Option<indicatif::ProgressBar>,
    ) -> Result<Self> {
        let (states, inputs) = run_shape;
        let parts: Vec<(usize, bool)> = (task.parts().iter().enumerate())
            .map(|(i, p)| (i, p.op == bcbf::spec::Temporal::Eventually))
            .collect();
        let [trajectory, backups, steps, samples] = writers;
        let mut w = RunWriter {
            trajectory,
            backups,
            steps,
            samples,
            parts,
            n: states.len(),
            m: inputs.len(),
            monitor: OnlineMonitor::new(task),
            timings: RunTimings::default(),
            start_up: StartUp::default(),
            modified: 0,
            plot,
            progress,
            row: Vec::new(),
        };
        let mut header = vec!["t".to_string()];
        header.extend(states.iter().cloned());
        header.extend(inputs.iter().cloned());
        header.extend(inputs.iter().map(|n| format!("{n}_ref")));
        w.trajectory.write_record(&header)?;
        let mut header: Vec<String> = ["step", "t", "part", "stage"].map(String::from).to_vec();
        header.extend(states.iter().cloned());
        w.backups.write_record(&header)?;
        w.steps.write_record(steps_header(&w.parts))?;
        let mut header = vec!["t".to_string()];
        header.extend(states.iter().cloned());
        w.samples.write_record(&header)?;
        Ok(w)
    }

    /// Writes the trajectory's last row (the final state, its input columns empty), flushes every
    /// file and returns the monitor's verdict with the run's statistics, the decimated run and
    /// the four writers' insides (trajectory, backups, steps, samples).
    #[allow(clippy::type_complexity)]
    pub fn finish(
        mut self,
        end: RunEnd,
    ) -> Result<(bcbf::monitor::Verdict, RunStats, Option<Run>, [W; 4])> {
        let mut last: Vec<String> = std::iter::once(end.final_time)
            .chain(end.final_state.iter().copied())
            .map(|v| v.to_string())
            .collect();
        last.extend(std::iter::repeat_n(String::new(), 2 * self.m));
        self.trajectory.write_record(&last)?;
        for w in [
            &mut self.trajectory,
            &mut self.backups,
            &mut self.steps,
            &mut self.samples,
        ] {
            w.flush().context("cannot write the run's files")?;
        }
        if let Some(bar) = &self.progress {
            bar.finish_and_clear();
        }
        let verdict = self
            .monitor
            .finish()
            .context("monitoring the closed-loop trajectory")?;
        let plot = self.plot.map(|mut p| {
            p.run.final_state = end.final_state.clone();
            p.run.final_time = end.final_time;
            p.run.fallbacks = end.fallbacks;
            p.run.window_start_violations = end.window_start_violations.clone();
            p.run
        });
        let stats = RunStats {
            end,
            timings: self.timings,
            filter_modified_steps: self.modified,
            start_up: self.start_up,
        };
        let inner = |w: csv::Writer<W>| {
            w.into_inner()
                .map_err(|e| anyhow::anyhow!("cannot write the run's files: {}", e.error()))
        };
        let writers = [
            inner(self.trajectory)?,
            inner(self.backups)?,
            inner(self.steps)?,
            inner(self.samples)?,
        ];
        Ok((verdict, stats, plot, writers))
    }
}

/// `steps.csv`'s header: the step, its time and active parts, every part's `h`, each Eventually
/// backup's status, iterations and terminal `h`, the braking backup, the QP and the phase times.
fn steps_header(parts: &[(usize, bool)]) -> Vec<String> {
    let mut header: Vec<String> = vec!["step".into(), "t".into(), "active".into()];
    header.extend(parts.iter().map(|(p, _)| format!("h_{}", p + 1)));
    for (p, eventually) in parts {
        if *eventually {
            header.push(format!("backup_{}", p + 1));
            header.push(format!("iterations_{}", p + 1));
            header.push(format!("terminal_h_{}", p + 1));
        }
    }
    header.extend(["brake", "qp", "rows", "backup_us", "filter_us", "step_us"].map(String::from));
    header
}

/// `steps.csv`'s row of step `i`.
fn steps_row(i: usize, s: &StepRecord, parts: &[(usize, bool)], row: &mut Vec<String>) {
    row.clear();
    row.push(i.to_string());
    row.push(s.t.to_string());
    row.push(
        s.active
            .iter()
            .map(|p| (p + 1).to_string())
            .collect::<Vec<_>>()
            .join(";"),
    );
    row.extend(s.h.iter().map(|h| h.to_string()));
    for (p, eventually) in parts {
        if *eventually {
            let status = s.backups.iter().find(|(q, _)| q == p).map(|(_, b)| b);
            row.push(status.map_or("", |b| b.name()).to_string());
            let iterations = status.and_then(|b| b.iterations());
            row.push(iterations.map_or(String::new(), |k| k.to_string()));
            let h = s
                .terminal_h
                .iter()
                .find(|(q, _)| q == p)
                .map(|(_, h)| h.to_string());
            row.push(h.unwrap_or_default());
        }
    }
    let us = |d: std::time::Duration| format!("{:.1}", d.as_secs_f64() * 1e6);
    row.extend([
        s.brake.to_string(),
        s.qp.name().to_string(),
        s.rows.to_string(),
        us(s.backup_time),
        us(s.filter_time),
        us(s.step_time),
    ]);
}

impl<W: Write> RunSink for RunWriter<W> {
    fn sample(&mut self, t: f64, x: &[f64]) -> Result<(), String> {
        self.monitor.push(t, x).map_err(|e| e.to_string())?;
        self.row.clear();
        self.row.push(t.to_string());
        self.row.extend(x.iter().map(|v| v.to_string()));
        self.samples
            .write_record(&self.row)
            .map_err(|e| format!("cannot write samples.csv: {e}"))?;
        if let Some(p) = &mut self.plot {
            // The initial sample, then the samples of every kept step.
            let step = p.samples_seen.saturating_sub(1) / p.substeps.max(1);
            if p.samples_seen == 0 || step % p.every == 0 {
                p.run.sample_times.push(t);
                p.run.samples.extend_from_slice(x);
            }
            p.samples_seen += 1;
        }
        Ok(())
    }

    fn step(&mut self, index: usize, s: &StepRecord) -> Result<(), String> {
        self.timings.push(s);
        self.start_up.push(s);
        if s.u.iter().zip(&s.u_ref).any(|(a, b)| (a - b).abs() > 1e-6) {
            self.modified += 1;
        }
        self.row.clear();
        self.row.push(s.t.to_string());
        self.row.extend(s.x.iter().map(|v| v.to_string()));
        self.row.extend(s.u.iter().map(|v| v.to_string()));
        self.row.extend(s.u_ref.iter().map(|v| v.to_string()));
        self.trajectory
            .write_record(&self.row)
            .map_err(|e| format!("cannot write trajectory.csv: {e}"))?;
        steps_row(index, s, &self.parts, &mut self.row);
        self.steps
            .write_record(&self.row)
            .map_err(|e| format!("cannot write steps.csv: {e}"))?;
        if let Some(p) = &mut self.plot {
            if index % p.every == 0 {
                p.run.steps.push(s.clone());
            }
        }
        if let Some(bar) = &self.progress {
            bar.set_position(index as u64 + 1);
        }
        Ok(())
    }

    fn backup(&mut self, b: &BackupRecord) -> Result<(), String> {
        let part = b
            .part
            .map_or_else(|| "brake".to_string(), |p| (p + 1).to_string());
        for (k, x) in b.states.chunks(self.n).enumerate() {
            self.row.clear();
            self.row.push(b.step.to_string());
            self.row
                .push((b.start_time + k as f64 * b.stage_dt).to_string());
            self.row.push(part.clone());
            self.row.push(k.to_string());
            self.row.extend(x.iter().map(|v| v.to_string()));
            self.backups
                .write_record(&self.row)
                .map_err(|e| format!("cannot write backups.csv: {e}"))?;
        }
        if let Some(p) = &mut self.plot {
            if b.step % p.backup_every == 0 {
                p.run.backups.push(b.clone());
            }
        }
        Ok(())
    }
}

/// A sink that keeps only a run's timings (the extra runs of `--repeat`).
#[derive(Default)]
pub struct TimingsOnly {
    /// The timings of the steps seen.
    pub timings: RunTimings,
}

impl RunSink for TimingsOnly {
    fn sample(&mut self, _t: f64, _x: &[f64]) -> Result<(), String> {
        Ok(())
    }
    fn step(&mut self, _index: usize, s: &StepRecord) -> Result<(), String> {
        self.timings.push(s);
        Ok(())
    }
    fn backup(&mut self, _b: &BackupRecord) -> Result<(), String> {
        Ok(())
    }
}
