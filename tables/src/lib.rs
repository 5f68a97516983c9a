//! Every table hgbench prints or writes: built row by row, rendered as markdown (for reports and
//! the terminal) and, where kept, written as CSV and Parquet through polars (for other tools).

use std::path::Path;

use polars::prelude::*;

/// One cell of a row; a column's type is that of its first non-empty cell.
#[derive(Debug, Clone)]
pub enum Cell {
    Text(String),
    Number(Option<f64>),
    Count(Option<u64>),
}

impl From<&str> for Cell {
    fn from(s: &str) -> Cell {
        Cell::Text(s.to_string())
    }
}
impl From<String> for Cell {
    fn from(s: String) -> Cell {
        Cell::Text(s)
    }
}
impl From<f64> for Cell {
    fn from(v: f64) -> Cell {
        Cell::Number(v.is_finite().then_some(v))
    }
}
impl From<Option<f64>> for Cell {
    fn from(v: Option<f64>) -> Cell {
        Cell::Number(v.filter(|v| v.is_finite()))
    }
}
impl From<usize> for Cell {
    fn from(v: usize) -> Cell {
        Cell::Count(Some(v as u64))
    }
}
impl From<Option<usize>> for Cell {
    fn from(v: Option<usize>) -> Cell {
        Cell::Count(v.map(|v| v as u64))
    }
}

pub struct TableBuilder {
    names: Vec<String>,
    rows: Vec<Vec<Cell>>,
}

impl TableBuilder {
    pub fn new(names: &[&str]) -> TableBuilder {
        TableBuilder {
            names: names.iter().map(|s| s.to_string()).collect(),
            rows: Vec::new(),
        }
    }

    pub fn row(&mut self, cells: Vec<Cell>) {
        assert_eq!(cells.len(), self.names.len(), "a row has one cell per column");
        self.rows.push(cells);
    }

    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// The table in markdown, a missing value as "-" and numbers to four significant digits.
    pub fn markdown(&self) -> String {
        let mut s = format!("| {} |\n|{}\n", self.names.join(" | "), "---|".repeat(self.names.len()));
        for row in &self.rows {
            let cells: Vec<String> = row.iter().map(plain).collect();
            s += &format!("| {} |\n", cells.join(" | "));
        }
        s
    }

    pub fn build(self) -> PolarsResult<DataFrame> {
        let height = self.rows.len();
        let mut columns = Vec::with_capacity(self.names.len());
        for (k, name) in self.names.iter().enumerate() {
            let cells: Vec<&Cell> = self.rows.iter().map(|r| &r[k]).collect();
            let text = cells.iter().any(|c| matches!(c, Cell::Text(_)));
            let count = !text && cells.iter().all(|c| matches!(c, Cell::Count(_)));
            let column = if text {
                let v: Vec<String> = cells
                    .iter()
                    .map(|c| match c {
                        Cell::Text(s) => s.clone(),
                        other => plain(other),
                    })
                    .collect();
                Column::new(name.into(), v)
            } else if count {
                let v: Vec<Option<u64>> = cells
                    .iter()
                    .map(|c| if let Cell::Count(v) = c { *v } else { None })
                    .collect();
                Column::new(name.into(), v)
            } else {
                let v: Vec<Option<f64>> = cells
                    .iter()
                    .map(|c| match c {
                        Cell::Number(v) => *v,
                        Cell::Count(v) => v.map(|v| v as f64),
                        Cell::Text(_) => None,
                    })
                    .collect();
                Column::new(name.into(), v)
            };
            columns.push(column);
        }
        DataFrame::new(height, columns)
    }
}

fn plain(c: &Cell) -> String {
    match c {
        Cell::Text(s) => s.clone(),
        Cell::Number(v) => v.map_or("-".into(), number),
        Cell::Count(v) => v.map_or("-".into(), |v| v.to_string()),
    }
}

/// Four significant digits, scientific where small or large.
pub fn number(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 {
        "0".into()
    } else if !(1e-3..1e5).contains(&a) {
        format!("{v:.3e}")
    } else if a >= 100.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.4}")
            .trim_end_matches('0')
            .trim_end_matches('.')
            .to_string()
    }
}

/// Writes `<dir>/<name>.csv` and `<dir>/<name>.parquet`; returns the markdown.
pub fn write(table: TableBuilder, dir: &Path, name: &str) -> PolarsResult<String> {
    let md = table.markdown();
    let mut df = table.build()?;
    std::fs::create_dir_all(dir)?;
    let mut csv = std::fs::File::create(dir.join(format!("{name}.csv")))?;
    CsvWriter::new(&mut csv).finish(&mut df)?;
    let parquet = std::fs::File::create(dir.join(format!("{name}.parquet")))?;
    ParquetWriter::new(parquet).finish(&mut df)?;
    Ok(md)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_table_round_trips_through_csv_and_renders_missing_values_as_dashes() {
        let mut t = TableBuilder::new(&["model", "ms", "frames"]);
        t.row(vec!["hgn".into(), 110.9.into(), 17usize.into()]);
        t.row(vec!["gns".into(), Cell::Number(None), Cell::Count(None)]);
        let dir = tempfile::tempdir().unwrap();
        let md = write(t, dir.path(), "timing").unwrap();
        assert_eq!(
            md,
            "| model | ms | frames |\n|---|---|---|\n| hgn | 110.9 | 17 |\n| gns | - | - |\n"
        );
        let back = CsvReadOptions::default()
            .try_into_reader_with_file_path(Some(dir.path().join("timing.csv")))
            .unwrap()
            .finish()
            .unwrap();
        assert_eq!(back.height(), 2);
        assert_eq!(back.column("ms").unwrap().f64().unwrap().get(0), Some(110.9));
        assert!(dir.path().join("timing.parquet").metadata().unwrap().len() > 0);
    }
}
