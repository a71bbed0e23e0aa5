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
