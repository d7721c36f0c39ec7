//! A CSV file of numbers read back column by column: the series (`load.csv`, `robots.csv`,
//! `timing.csv`) as the summary, the incidents, the plots and `report` read them.

use std::fs::File;
use std::io::{self, BufRead, BufReader};
use std::path::Path;

/// A CSV table read back, column by column.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Table {
    /// Column names.
    pub names: Vec<String>,
    /// Columns.
    pub columns: Vec<Vec<f64>>,
}

impl Table {
    /// Reads a CSV of numbers with a header line.
    pub fn read(path: &Path) -> io::Result<Self> {
        let mut lines = BufReader::new(File::open(path)?).lines();
        let header = lines.next().ok_or_else(|| io::Error::new(io::ErrorKind::InvalidData, "empty file"))??;
        let names: Vec<String> = header.split(',').map(str::to_string).collect();
        let mut columns = vec![Vec::new(); names.len()];
        for (n, line) in lines.enumerate() {
            let line = line?;
            for (c, field) in line.split(',').enumerate() {
                let v = field.parse::<f64>().map_err(|e| {
                    io::Error::new(io::ErrorKind::InvalidData, format!("{}:{}: {e}", path.display(), n + 2))
                })?;
                columns.get_mut(c).ok_or_else(|| io::Error::new(io::ErrorKind::InvalidData, "extra field"))?.push(v);
            }
        }
        Ok(Self { names, columns })
    }

    /// Whether the table has a column called `name`.
    pub fn has(&self, name: &str) -> bool {
        self.names.iter().any(|n| n == name)
    }

    /// The column called `name`.
    pub fn col(&self, name: &str) -> &[f64] {
        let i = self.names.iter().position(|n| n == name).unwrap_or_else(|| panic!("no column {name}"));
        &self.columns[i]
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.columns.first().map_or(0, Vec::len)
    }
}
