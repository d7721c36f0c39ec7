//! A CSV file of numbers read back: whole, column by column ([`Table`]: the series as the
//! plots, `report` and a fault's outcome read them), or row by row, only the columns asked for
//! ([`CsvRows`]: what reads a long run's series in the memory of one row).

use std::fs::File;
use std::io::{self, BufRead, BufReader};
use std::path::{Path, PathBuf};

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

    /// Reads only the columns `wanted` of a CSV of numbers (a column it lacks is an error that
    /// names it): a table of a long run in a fraction of the memory of [`Table::read`].
    pub fn read_columns(path: &Path, wanted: &[&str]) -> io::Result<Self> {
        let mut rows = CsvRows::open(path, wanted)?;
        let mut columns = vec![Vec::new(); wanted.len()];
        while let Some(row) = rows.next_row()? {
            columns.iter_mut().zip(row).for_each(|(c, &v)| c.push(v));
        }
        Ok(Self { names: wanted.iter().map(|w| w.to_string()).collect(), columns })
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

/// A CSV file of numbers read row by row, only the columns asked for, each row into the same
/// buffer: an hour of 3 robots is 10.8 M rows of `robots.csv`, which [`Table::read`] holds
/// whole (2.8 GB, docs/BENCHMARKS.md "An hour under load").
pub struct CsvRows {
    reader: BufReader<File>,
    path: PathBuf,
    /// For each field of a line, where its value goes in the row (`None`: not asked for).
    slots: Vec<Option<usize>>,
    line: String,
    number: usize,
    row: Vec<f64>,
}

fn invalid(what: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidData, what)
}

impl CsvRows {
    /// Opens `path` for the columns `wanted`, which each row gives in that order; a column its
    /// header lacks is an error that names it.
    pub fn open(path: &Path, wanted: &[&str]) -> io::Result<Self> {
        let mut reader = BufReader::new(File::open(path)?);
        let mut header = String::new();
        if reader.read_line(&mut header)? == 0 {
            return Err(invalid(format!("{}: empty file", path.display())));
        }
        let names: Vec<&str> = header.trim_end().split(',').collect();
        let mut slots = vec![None; names.len()];
        for (k, w) in wanted.iter().enumerate() {
            let i = names
                .iter()
                .position(|n| n == w)
                .ok_or_else(|| invalid(format!("{}: no column {w}", path.display())))?;
            slots[i] = Some(k);
        }
        Ok(Self { reader, path: path.into(), slots, line: String::new(), number: 1, row: vec![0.0; wanted.len()] })
    }

    /// The next row's values of the wanted columns, or `None` at the end of the file. A row
    /// with more or fewer fields than the header, or a field that is not a number, is an
    /// error that names the file and the line.
    pub fn next_row(&mut self) -> io::Result<Option<&[f64]>> {
        self.line.clear();
        if self.reader.read_line(&mut self.line)? == 0 {
            return Ok(None);
        }
        self.number += 1;
        let mut fields = 0;
        for field in self.line.trim_end().split(',') {
            let Some(&slot) = self.slots.get(fields) else {
                return Err(invalid(format!("{}:{}: more fields than the header's", self.path.display(), self.number)));
            };
            fields += 1;
            if let Some(k) = slot {
                self.row[k] = field
                    .parse::<f64>()
                    .map_err(|e| invalid(format!("{}:{}: {e}", self.path.display(), self.number)))?;
            }
        }
        if fields != self.slots.len() {
            return Err(invalid(format!(
                "{}:{}: {fields} fields, the header has {}",
                self.path.display(),
                self.number,
                self.slots.len()
            )));
        }
        Ok(Some(&self.row))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_give_the_columns_asked_for_in_their_order_and_bad_rows_are_named() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("t.csv");
        std::fs::write(&p, "tick,a,b,c\n0,1.5,2,3\n1,-4,5e-3,NaN\n").unwrap();
        let mut rows = CsvRows::open(&p, &["c", "tick"]).unwrap();
        assert_eq!(rows.next_row().unwrap(), Some(&[3.0, 0.0][..]));
        let second = rows.next_row().unwrap().unwrap().to_vec();
        assert!(second[0].is_nan() && second[1] == 1.0);
        assert_eq!(rows.next_row().unwrap(), None);
        let t = Table::read_columns(&p, &["b", "tick"]).unwrap();
        assert_eq!((t.col("b"), t.col("tick")), (&[2.0, 5e-3][..], &[0.0, 1.0][..]));
        assert_eq!(t, Table { names: vec!["b".into(), "tick".into()], columns: vec![vec![2.0, 5e-3], vec![0.0, 1.0]] });
        let err = CsvRows::open(&p, &["d"]).err().unwrap().to_string();
        assert!(err.ends_with("t.csv: no column d"), "{err}");
        for (text, says) in [
            ("0,1,2\n", ":2: 3 fields, the header has 4"),
            ("0,1,2,3,4\n", ":2: more fields"),
            ("0,x,2,3\n", ":2: invalid float"),
        ] {
            std::fs::write(&p, format!("tick,a,b,c\n{text}")).unwrap();
            let err = CsvRows::open(&p, &["a"]).unwrap().next_row().err().unwrap().to_string();
            assert!(err.contains(says), "{text:?}: {err}");
        }
    }
}
