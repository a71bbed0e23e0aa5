//! Reading a trace (CSV) for `bcbf monitor`.
//!
//! The trace needs a column `t` and a column for every state component the task uses; other columns
//! are ignored, the order of columns does not matter, and samples may be spaced unevenly: the task
//! is judged at the samples themselves (no interpolation between them), with closed windows. A
//! used cell that is not a finite number is an error that names its row and column.

use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};

/// A trace as read: its header, its rows and the sample times.
pub struct Trace {
    path: PathBuf,
    header: csv::StringRecord,
    records: Vec<csv::StringRecord>,
    /// Sample times (column `t`).
    pub times: Vec<f64>,
}

impl Trace {
    /// Reads the trace and its `t` column.
    pub fn read(path: &Path) -> Result<Trace> {
        let mut reader = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .from_path(path)
            .with_context(|| format!("cannot read trace {}", path.display()))?;
        let header = match reader.headers() {
            Ok(h) => h.clone(),
            Err(e) if matches!(e.kind(), csv::ErrorKind::Utf8 { .. }) => bail!(
                "{}: the header is not UTF-8 text; save the trace as UTF-8 ({e})",
                path.display()
            ),
            Err(e) => bail!("{}: cannot read the header row: {e}", path.display()),
        };
        if header.is_empty() || (header.len() == 1 && header.get(0) == Some("")) {
            bail!("{}: no header row", path.display());
        }
        let mut seen = std::collections::HashMap::new();
        for (i, name) in header.iter().enumerate() {
            if let Some(j) = seen.insert(name, i) {
                bail!(
                    "{}: column `{}` appears twice in the header (columns {} and {}); each column must be named once",
                    path.display(),
                    bcbf::messages::shorten(name),
                    j + 1,
                    i + 1
                );
            }
        }
        let Some(t_col) = header.iter().position(|h| h == "t") else {
            bail!(
                "{}: the header has no column `t` (columns: {})",
                path.display(),
                bcbf::messages::shorten(&header.iter().collect::<Vec<_>>().join(", "))
            );
        };
        let mut records = Vec::new();
        let mut times = Vec::new();
        for (row, record) in reader.records().enumerate() {
            let record = record.with_context(|| format!("{}: row {}", path.display(), row + 2))?;
            let t = cell(&record, t_col)
                .with_context(|| format!("{}: row {}, column `t`", path.display(), row + 2))?;
            times.push(t);
            records.push(record);
        }
        if times.is_empty() {
            bail!("{}: the trace has no samples", path.display());
        }
        Ok(Trace {
            path: path.to_path_buf(),
            header,
            records,
            times,
        })
    }

    /// The column names other than `t`, in file order.
    pub fn columns(&self) -> Vec<String> {
        self.header
            .iter()
            .filter(|h| *h != "t")
            .map(String::from)
            .collect()
    }

    /// The values of `names` at every sample, row-major, for the monitor. A name in `used` must be
    /// a column with a finite number in every row; the others are filled with 0 (nothing reads them).
    pub fn states(&self, names: &[String], used: &[bool]) -> Result<Vec<f64>> {
        let path = self.path.display();
        let mut cols = Vec::with_capacity(names.len());
        for (name, &is_used) in names.iter().zip(used) {
            let col = self.header.iter().position(|h| h == name);
            if is_used && col.is_none() {
                bail!(
                    "{path}: the task uses `{name}` but the trace has no such column (columns: {})",
                    self.header.iter().collect::<Vec<_>>().join(", ")
                );
            }
            cols.push(col.filter(|_| is_used));
        }
        let mut rows = Vec::with_capacity(self.records.len() * names.len());
        for (row, record) in self.records.iter().enumerate() {
            for (name, col) in names.iter().zip(&cols) {
                rows.push(match col {
                    Some(c) => cell(record, *c)
                        .with_context(|| format!("{path}: row {}, column `{name}`", row + 2))?,
                    None => 0.0,
                });
            }
        }
        Ok(rows)
    }
}

fn cell(record: &csv::StringRecord, col: usize) -> Result<f64> {
    let text = record.get(col).unwrap_or("");
    let shown = || bcbf::messages::shorten(text);
    let v: f64 = text
        .parse()
        .with_context(|| format!("`{}` is not a number", shown()))?;
    if !v.is_finite() {
        bail!("`{}` is not a finite number", shown());
    }
    Ok(v)
}
