//! Reading a trace (CSV) for `bcbf monitor`.
//!
//! The trace needs a column `t` and a column for every state component the task uses; other columns
//! are ignored, the order of columns does not matter, and samples may be spaced unevenly: the task
//! is judged at the samples themselves (no interpolation between them), with closed windows. A
//! used cell that is not a finite number is an error that names its row and column.
//!
//! A trace can also be given as columns already in memory ([`Trace::from_columns`], the Python
//! package's `bcbf.monitor`), with the same rules.

use anyhow::{bail, Context, Result};
use std::path::Path;

/// A trace as read: its header, its rows and the sample times.
pub struct Trace {
    source: String,
    header: Vec<String>,
    cells: Cells,
    /// Sample times (column `t`).
    pub times: Vec<f64>,
}

/// The trace's values: a CSV file's rows, read as numbers when a column is used, or numbers.
enum Cells {
    Records(Vec<csv::StringRecord>),
    Columns(Vec<Vec<f64>>),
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
            source: path.display().to_string(),
            header: header.iter().map(String::from).collect(),
            cells: Cells::Records(records),
            times,
        })
    }

    /// A trace from columns in memory, named `source` in messages: `names[i]` is `columns[i]`'s
    /// name, one of them `t`; every column has the same length, at least 1.
    pub fn from_columns(source: &str, names: Vec<String>, columns: Vec<Vec<f64>>) -> Result<Trace> {
        let mut seen = std::collections::HashSet::new();
        for name in &names {
            if !seen.insert(name.as_str()) {
                bail!(
                    "{source}: column `{}` is given twice",
                    bcbf::messages::shorten(name)
                );
            }
        }
        let Some(t_col) = names.iter().position(|h| h == "t") else {
            bail!(
                "{source}: there is no column `t` (columns: {})",
                bcbf::messages::shorten(&names.join(", "))
            );
        };
        let len = columns[t_col].len();
        if len == 0 {
            bail!("{source}: the trace has no samples");
        }
        for (name, column) in names.iter().zip(&columns) {
            if column.len() != len {
                bail!(
                    "{source}: column `{}` has {} samples and `t` has {len}; every column must have as many as `t`",
                    bcbf::messages::shorten(name),
                    column.len()
                );
            }
        }
        let times = columns[t_col].clone();
        if let Some(i) = times.iter().position(|v| !v.is_finite()) {
            bail!(
                "{source}: sample {i}, column `t`: `{}` is not a finite number",
                times[i]
            );
        }
        Ok(Trace {
            source: source.to_string(),
            header: names,
            cells: Cells::Columns(columns),
            times,
        })
    }

    /// What the trace is called in messages: its file, or the name it was given.
    pub fn source(&self) -> &str {
        &self.source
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
        let path = &self.source;
        let mut cols = Vec::with_capacity(names.len());
        for (name, &is_used) in names.iter().zip(used) {
            let col = self.header.iter().position(|h| h == name);
            if is_used && col.is_none() {
                bail!(
                    "{path}: the task uses `{name}` but the trace has no such column (columns: {})",
                    self.header.join(", ")
                );
            }
            cols.push(col.filter(|_| is_used));
        }
        let mut rows = Vec::with_capacity(self.times.len() * names.len());
        match &self.cells {
            Cells::Records(records) => {
                for (row, record) in records.iter().enumerate() {
                    for (name, col) in names.iter().zip(&cols) {
                        rows.push(match col {
                            Some(c) => cell(record, *c).with_context(|| {
                                format!("{path}: row {}, column `{name}`", row + 2)
                            })?,
                            None => 0.0,
                        });
                    }
                }
            }
            Cells::Columns(columns) => {
                // Sample i of every used column (each as long as `t`, checked on creation).
                #[allow(clippy::needless_range_loop)]
                for i in 0..self.times.len() {
                    for (name, col) in names.iter().zip(&cols) {
                        rows.push(match col {
                            Some(c) => {
                                let v = columns[*c][i];
                                if !v.is_finite() {
                                    bail!("{path}: sample {i}, column `{name}`: `{v}` is not a finite number");
                                }
                                v
                            }
                            None => 0.0,
                        });
                    }
                }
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
