//! The figures and `report.html`, drawn after the data files are written. Plotting never fails a
//! run: whatever could not be drawn or written is reported on stderr, and the exit status is the
//! run's own.

use bcbf_plot::{Options, RunData};
use std::path::Path;
use std::time::Instant;

/// Writes every figure and the report into `out`, printing what was written (unless `quiet`) and
/// each failure as a warning on stderr.
pub fn write(
    out: &Path,
    data: &RunData<'_>,
    summary: &serde_json::Value,
    every: usize,
    quiet: bool,
) {
    let started = Instant::now();
    let written = bcbf_plot::write_all(
        out,
        data,
        summary,
        &Options {
            backup_every: every,
        },
    );
    let elapsed = started.elapsed();
    for e in &written.errors {
        eprintln!("bcbf: warning: {e}");
    }
    if !written.errors.is_empty() {
        eprintln!(
            "bcbf: warning: {} figure file(s) not written; the run's data files are complete",
            written.errors.len()
        );
    }
    if quiet || written.files.is_empty() {
        return;
    }
    let names: Vec<String> = written
        .files
        .iter()
        .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        .collect();
    println!(
        "wrote {}/{{{}}} in {:.0} ms",
        out.display(),
        names.join(", "),
        elapsed.as_secs_f64() * 1e3
    );
}
