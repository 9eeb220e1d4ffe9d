//! CSV tables, written and read in blocks of rows ([`Columns`]).
//!
//! One header row; floats in Rust's shortest round-trip representation (`{:?}`), so
//! reading a number back gives the very same `f64`; text quoted as RFC 4180 says; a null
//! is an empty field. Blocks are formatted in parallel and written in order. The reader
//! checks the header against the table's schema, parses every field by its column's kind
//! and names the file, the line and the column of anything it cannot read, a last line
//! cut short included.

use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

use rayon::prelude::*;

use crate::run::columns::{Cell, Columns, Kind, Schema, write_cell};
use crate::run::tables::{OutputError, SyncBehind, format_err, io_err, split_csv_line};

/// Rows formatted by one task.
const BLOCK_ROWS: usize = 8192;

/// Writes one table as CSV.
pub struct CsvWriter {
    path: PathBuf,
    out: BufWriter<File>,
    schema: &'static Schema,
    rows: u64,
    /// Bytes written so far (header included).
    bytes: u64,
    behind: SyncBehind,
}

impl CsvWriter {
    /// Creates `path` (replacing any file there) and writes the header.
    pub fn create(path: &Path, schema: &'static Schema) -> Result<CsvWriter, OutputError> {
        let file = File::create(path).map_err(io_err(path))?;
        let behind = SyncBehind::new(&file, path)?;
        let mut out = BufWriter::with_capacity(1 << 20, file);
        let mut head = schema.names().join(",");
        head.push('\n');
        out.write_all(head.as_bytes()).map_err(io_err(path))?;
        Ok(CsvWriter {
            path: path.to_path_buf(),
            out,
            schema,
            rows: 0,
            bytes: head.len() as u64,
            behind,
        })
    }

    /// Appends the rows of a block.
    pub fn write(&mut self, block: &Columns) -> Result<(), OutputError> {
        assert!(std::ptr::eq(block.schema, self.schema));
        let n = block.len();
        // Format a bounded number of blocks at a time (memory), each block by one task.
        let starts: Vec<usize> = (0..n).step_by(BLOCK_ROWS).collect();
        for group in starts.chunks(4 * rayon::current_num_threads().max(1)) {
            let texts: Vec<String> = group
                .par_iter()
                .map(|&a| format_rows(block, a, (a + BLOCK_ROWS).min(n)))
                .collect();
            for t in texts {
                self.out
                    .write_all(t.as_bytes())
                    .map_err(io_err(&self.path))?;
                self.bytes += t.len() as u64;
            }
            self.behind.written(self.bytes);
        }
        self.rows += n as u64;
        Ok(())
    }

    /// Flushes the file to disk; returns the rows written and the file's size in bytes.
    pub fn finish(self) -> Result<(u64, u64), OutputError> {
        let path = self.path;
        let file = self
            .out
            .into_inner()
            .map_err(|e| io_err(&path)(e.into_error()))?;
        self.behind.finish()?;
        file.sync_all().map_err(io_err(&path))?;
        let bytes = file.metadata().map_err(io_err(&path))?.len();
        Ok((self.rows, bytes))
    }
}

fn format_rows(block: &Columns, a: usize, b: usize) -> String {
    let cols = block.columns.len();
    let mut s = String::with_capacity((b - a) * 24 * cols);
    for row in a..b {
        for (c, col) in block.columns.iter().enumerate() {
            if c > 0 {
                s.push(',');
            }
            write_cell(&mut s, col.cell(row));
        }
        s.push('\n');
    }
    s
}

/// Reads one CSV table in blocks of rows.
pub struct CsvReader {
    path: PathBuf,
    input: BufReader<File>,
    schema: &'static Schema,
    /// The number of the last line read (1-based; the header is line 1).
    line: usize,
    buf: String,
}

impl CsvReader {
    /// Opens `path`, whose header must be exactly the schema's columns.
    pub fn open(path: &Path, schema: &'static Schema) -> Result<CsvReader, OutputError> {
        let file = File::open(path).map_err(io_err(path))?;
        let mut r = CsvReader {
            path: path.to_path_buf(),
            input: BufReader::with_capacity(1 << 20, file),
            schema,
            line: 0,
            buf: String::new(),
        };
        let head = match r.next_line()? {
            Some(h) => split_csv_line(&h),
            None => return Err(format_err(path, "empty file (no header)")),
        };
        if head != schema.names() {
            return Err(format_err(
                path,
                format!(
                    "unexpected header `{}` (expected `{}`)",
                    head.join(","),
                    schema.names().join(",")
                ),
            ));
        }
        Ok(r)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The next line without its line end; an error for a last line cut short.
    fn next_line(&mut self) -> Result<Option<String>, OutputError> {
        self.buf.clear();
        let n = self
            .input
            .read_line(&mut self.buf)
            .map_err(io_err(&self.path))?;
        if n == 0 {
            return Ok(None);
        }
        self.line += 1;
        if !self.buf.ends_with('\n') {
            return Err(format_err(
                &self.path,
                format!("line {}: cut short (the file ends inside it)", self.line),
            ));
        }
        let text = self.buf.trim_end_matches(['\n', '\r']).to_string();
        Ok(Some(text))
    }

    /// The next block of at most `rows` rows (`None` at the end of the file).
    pub fn next_block(&mut self, rows: usize) -> Result<Option<Columns>, OutputError> {
        let mut block = Columns::new(self.schema, rows.min(1 << 16));
        let mut cells: Vec<Parsed> = Vec::with_capacity(self.schema.columns.len());
        while block.len() < rows {
            let Some(line) = self.next_line()? else {
                break;
            };
            let fields = split_csv_line(&line);
            if fields.len() != self.schema.columns.len() {
                return Err(format_err(
                    &self.path,
                    format!(
                        "line {}: {} fields, expected {}",
                        self.line,
                        fields.len(),
                        self.schema.columns.len()
                    ),
                ));
            }
            cells.clear();
            for (f, col) in fields.iter().zip(self.schema.columns) {
                cells.push(parse_cell(f, col.kind, col.nullable).map_err(|why| {
                    format_err(
                        &self.path,
                        format!("line {}: column `{}`: {why}", self.line, col.name),
                    )
                })?);
            }
            let row: Vec<Cell<'_>> = cells.iter().map(Parsed::cell).collect();
            block.push(&row);
        }
        Ok((!block.is_empty()).then_some(block))
    }
}

/// A parsed field, owning its text.
enum Parsed {
    Null,
    U64(u64),
    F64(f64),
    Text(String),
    Bool(bool),
}

impl Parsed {
    fn cell(&self) -> Cell<'_> {
        match self {
            Parsed::Null => Cell::Null,
            Parsed::U64(x) => Cell::U64(*x),
            Parsed::F64(x) => Cell::F64(*x),
            Parsed::Text(s) => Cell::Text(s),
            Parsed::Bool(b) => Cell::Bool(*b),
        }
    }
}

fn parse_cell(f: &str, kind: Kind, nullable: bool) -> Result<Parsed, String> {
    if f.is_empty() && kind != Kind::Text {
        return if nullable {
            Ok(Parsed::Null)
        } else {
            Err("empty".into())
        };
    }
    match kind {
        Kind::U64 => f
            .parse()
            .map(Parsed::U64)
            .map_err(|_| format!("`{f}` is not a non-negative integer")),
        Kind::F64 => f
            .parse()
            .map(Parsed::F64)
            .map_err(|_| format!("`{f}` is not a number")),
        Kind::Bool => match f {
            "true" => Ok(Parsed::Bool(true)),
            "false" => Ok(Parsed::Bool(false)),
            _ => Err(format!("`{f}` is not true or false")),
        },
        // An empty text field is a null where the column may be empty, else "".
        Kind::Text if f.is_empty() && nullable => Ok(Parsed::Null),
        Kind::Text => Ok(Parsed::Text(f.to_string())),
    }
}

/// Every row of a CSV table in one block (small tables and tests).
pub fn read_all(path: &Path, schema: &'static Schema) -> Result<Columns, OutputError> {
    let mut r = CsvReader::open(path, schema)?;
    let mut all = Columns::new(schema, 0);
    while let Some(b) = r.next_block(1 << 16)? {
        for row in 0..b.len() {
            all.push_from(&b, row);
        }
    }
    Ok(all)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::columns::{SUMMARY, TIMESERIES};

    #[test]
    fn blocks_round_trip_and_damage_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("timeseries.csv");
        let mut b = Columns::new(&TIMESERIES, 0);
        for i in 0..20_000u64 {
            let x = i as f64 / 3.0;
            b.push(&[
                Cell::U64(i),
                Cell::F64(x),
                Cell::F64(-x * 1e-300),
                Cell::F64(f64::NAN),
                Cell::F64(f64::INFINITY),
                Cell::F64(1e16 + x),
            ]);
        }
        let mut w = CsvWriter::create(&path, &TIMESERIES).unwrap();
        w.write(&b).unwrap();
        let (rows, bytes) = w.finish().unwrap();
        assert_eq!(rows, 20_000);
        assert_eq!(bytes, std::fs::metadata(&path).unwrap().len());
        let back = read_all(&path, &TIMESERIES).unwrap();
        assert_eq!(back.len(), b.len());
        for r in [0, 1, 9999, 19_999] {
            for c in 0..6 {
                let (x, y) = (b.cell(c, r), back.cell(c, r));
                match (x, y) {
                    (Cell::F64(p), Cell::F64(q)) => {
                        assert!(p.to_bits() == q.to_bits() || p.is_nan() && q.is_nan())
                    }
                    _ => assert_eq!(x, y),
                }
            }
        }
        // A file cut inside its last line, and a value that does not parse, are named.
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::write(&path, &text[..text.len() - 3]).unwrap();
        let e = read_all(&path, &TIMESERIES).unwrap_err().to_string();
        assert!(e.contains("line 20001: cut short"), "{e}");
        std::fs::write(&path, text.replacen("\n5,", "\n5x,", 1)).unwrap();
        let e = read_all(&path, &TIMESERIES).unwrap_err().to_string();
        assert!(
            e.contains("line 7: column `curve_id`: `5x` is not a non-negative integer"),
            "{e}"
        );
        let e = read_all(&path, &SUMMARY).unwrap_err().to_string();
        assert!(e.contains("unexpected header"), "{e}");
    }
}
