//! A run's CSV tables read back as columns (the Python package's `RunResult.trajectory`,
//! `.samples`, `.steps`): a column whose every cell is a number or empty is a column of numbers
//! (an empty cell is NaN, e.g. the trajectory's last row, which has no input); any other column
//! is a column of text (`steps.csv`'s `active`, `qp`, backup statuses).

use anyhow::{Context, Result};

/// One column of a table.
#[derive(Debug, Clone, PartialEq)]
pub enum Column {
    /// Numbers, NaN for an empty cell.
    Numbers(Vec<f64>),
    /// Text.
    Text(Vec<String>),
}

/// The columns of a CSV table with a header row, in header order, each with its name.
pub fn columns(csv_text: &str) -> Result<Vec<(String, Column)>> {
    let mut reader = csv::Reader::from_reader(csv_text.as_bytes());
    let header: Vec<String> = reader
        .headers()
        .context("reading a table's header")?
        .iter()
        .map(String::from)
        .collect();
    let mut cells: Vec<Vec<String>> = vec![Vec::new(); header.len()];
    for record in reader.records() {
        let record = record.context("reading a table's row")?;
        for (column, cell) in cells.iter_mut().zip(record.iter()) {
            column.push(cell.to_string());
        }
    }
    Ok(header
        .into_iter()
        .zip(cells)
        .map(|(name, cells)| {
            let numbers: Option<Vec<f64>> = cells
                .iter()
                .map(|c| {
                    if c.is_empty() {
                        Some(f64::NAN)
                    } else {
                        c.parse().ok()
                    }
                })
                .collect();
            let column = match numbers {
                // A column of only empty cells stays text: it holds no number to read.
                Some(v) if cells.iter().any(|c| !c.is_empty()) || cells.is_empty() => {
                    Column::Numbers(v)
                }
                _ => Column::Text(cells),
            };
            (name, column)
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_text_and_empty_cells() {
        let table = columns("t,u,qp,active,none\n0,1.5,solved,1;2,\n0.1,,infeasible,,\n").unwrap();
        let names: Vec<&str> = table.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["t", "u", "qp", "active", "none"]);
        assert_eq!(table[0].1, Column::Numbers(vec![0.0, 0.1]));
        match &table[1].1 {
            Column::Numbers(v) => assert!(v[0] == 1.5 && v[1].is_nan()),
            other => panic!("u should be numbers, got {other:?}"),
        }
        assert_eq!(
            table[2].1,
            Column::Text(vec!["solved".into(), "infeasible".into()])
        );
        assert_eq!(table[3].1, Column::Text(vec!["1;2".into(), String::new()]));
        assert_eq!(table[4].1, Column::Text(vec![String::new(), String::new()]));
    }
}
