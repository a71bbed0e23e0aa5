//! The run's data files: `trajectory.csv` and `backups.csv`.

use anyhow::{Context, Result};
use bcbf::sim::Run;
use std::path::Path;

/// `t, <states>, <inputs>, <inputs>_ref`: one row per control step plus the final state (whose
/// input columns are empty).
pub fn write_trajectory(path: &Path, run: &Run) -> Result<()> {
    let mut w =
        csv::Writer::from_path(path).with_context(|| format!("cannot write {}", path.display()))?;
    let mut header = vec!["t".to_string()];
    header.extend(run.state_names.iter().cloned());
    header.extend(run.input_names.iter().cloned());
    header.extend(run.input_names.iter().map(|n| format!("{n}_ref")));
    w.write_record(&header)?;
    for s in &run.steps {
        let row: Vec<String> = std::iter::once(s.t)
            .chain(s.x.iter().copied())
            .chain(s.u.iter().copied())
            .chain(s.u_ref.iter().copied())
            .map(|v| v.to_string())
            .collect();
        w.write_record(&row)?;
    }
    let mut last: Vec<String> = std::iter::once(run.final_time)
        .chain(run.final_state.iter().copied())
        .map(|v| v.to_string())
        .collect();
    last.extend(std::iter::repeat_n(
        String::new(),
        2 * run.input_names.len(),
    ));
    w.write_record(&last)?;
    w.flush()
        .with_context(|| format!("cannot write {}", path.display()))
}

/// `step, t, part, stage, <states>`: every node of every backup trajectory; `part` is the task
/// part's number (1-based) or `brake` for the braking safety backup, `t` the node's time.
pub fn write_backups(path: &Path, run: &Run) -> Result<()> {
    let mut w =
        csv::Writer::from_path(path).with_context(|| format!("cannot write {}", path.display()))?;
    let n = run.state_names.len();
    let mut header: Vec<String> = ["step", "t", "part", "stage"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    header.extend(run.state_names.iter().cloned());
    w.write_record(&header)?;
    for b in &run.backups {
        let part = b
            .part
            .map_or_else(|| "brake".to_string(), |p| (p + 1).to_string());
        for (k, x) in b.states.chunks(n).enumerate() {
            let mut row = vec![
                b.step.to_string(),
                (b.start_time + k as f64 * b.stage_dt).to_string(),
                part.clone(),
                k.to_string(),
            ];
            row.extend(x.iter().map(|v| v.to_string()));
            w.write_record(&row)?;
        }
    }
    w.flush()
        .with_context(|| format!("cannot write {}", path.display()))
}

/// `steps.csv`: one row per control step with what the controller did — the active parts, every
/// part's `h` at the state, each Eventually backup's status and terminal `h`, whether the braking
/// backup ran, the QP's status and row count, and the wall time of each phase in microseconds.
pub fn write_steps(path: &Path, run: &Run, parts: &[(usize, bool)]) -> Result<()> {
    let mut w =
        csv::Writer::from_path(path).with_context(|| format!("cannot write {}", path.display()))?;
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
    w.write_record(&header)?;
    for (i, s) in run.steps.iter().enumerate() {
        let mut row = vec![
            i.to_string(),
            s.t.to_string(),
            s.active
                .iter()
                .map(|p| (p + 1).to_string())
                .collect::<Vec<_>>()
                .join(";"),
        ];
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
        w.write_record(&row)?;
    }
    w.flush()
        .with_context(|| format!("cannot write {}", path.display()))
}

/// `samples.csv`: `t` and the state at every plant integration substep — the samples the run's
/// own monitor judged, so that `bcbf monitor` on this file reproduces `summary.json` exactly.
pub fn write_samples(path: &Path, run: &Run) -> Result<()> {
    let mut w =
        csv::Writer::from_path(path).with_context(|| format!("cannot write {}", path.display()))?;
    let mut header = vec!["t".to_string()];
    header.extend(run.state_names.iter().cloned());
    w.write_record(&header)?;
    let n = run.state_names.len();
    for (t, x) in run.sample_times.iter().zip(run.samples.chunks(n)) {
        let row: Vec<String> = std::iter::once(*t)
            .chain(x.iter().copied())
            .map(|v| v.to_string())
            .collect();
        w.write_record(&row)?;
    }
    w.flush()
        .with_context(|| format!("cannot write {}", path.display()))
}
