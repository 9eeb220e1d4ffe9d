//! The output tables of a run: file names, the writer and reader of either format, and
//! a by-name CSV reader for small files.
//!
//! The tables' columns are in [`columns`](crate::run::columns); CSV is in
//! [`csv`](crate::run::csv), Parquet in [`parquet`](crate::run::parquet).

use std::fs;
use std::io;
use std::path::{Path, PathBuf};

use crate::run::columns::{Columns, Schema};
use crate::run::csv::{CsvReader, CsvWriter};
use crate::run::parquet::{ParquetReader, ParquetWriter};
use crate::run::sweep::Format;

/// Errors reading or writing outputs.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// The I/O error is part of the message, not a `source` (a chain would say it twice).
    #[error("{path}: {error}")]
    Io { path: PathBuf, error: io::Error },
    #[error("{path}: {reason}")]
    Format { path: PathBuf, reason: String },
    #[error("{0}")]
    Merge(String),
    #[error("{path} is in use by {holder}: wait for it to finish, or choose another directory")]
    Locked { path: PathBuf, holder: String },
}

/// Flushes a table file's bytes to disk on a thread of its own while more are written,
/// so that the sync when the table is finished finds little left to do. The final
/// polygons of a million curves are about 1 GB, which took 1.5 s of a 13 s run to sync
/// at the end alone (`bgn run` of issue 12's million stars, debug log "tables finished
/// and synced"); synced behind, the disk works while the solver does. Small tables never
/// start the thread.
pub(crate) struct SyncBehind {
    path: PathBuf,
    file: Option<fs::File>,
    wake: Option<std::sync::mpsc::SyncSender<()>>,
    thread: Option<std::thread::JoinHandle<io::Result<()>>>,
    /// File size at the last request.
    requested: u64,
}

impl SyncBehind {
    /// Bytes written between two requests.
    const EVERY: u64 = 64 << 20;

    /// For `file` at `path`: a duplicate handle, which the thread takes when it starts.
    pub fn new(file: &fs::File, path: &Path) -> Result<SyncBehind, OutputError> {
        Ok(SyncBehind {
            path: path.to_path_buf(),
            file: Some(file.try_clone().map_err(io_err(path))?),
            wake: None,
            thread: None,
            requested: 0,
        })
    }

    /// The file now has `size` bytes: every [`Self::EVERY`] bytes the thread is asked to
    /// flush what is there (a request while it is still flushing is dropped: the next
    /// one covers it).
    pub fn written(&mut self, size: u64) {
        if size < self.requested + Self::EVERY {
            return;
        }
        self.requested = size;
        if self.wake.is_none()
            && let Some(file) = self.file.take()
        {
            let (wake, woken) = std::sync::mpsc::sync_channel::<()>(1);
            self.thread = Some(std::thread::spawn(move || {
                for () in woken {
                    file.sync_data()?;
                }
                Ok(())
            }));
            self.wake = Some(wake);
        }
        if let Some(w) = &self.wake {
            let _ = w.try_send(());
        }
    }

    /// Waits for the thread; its error, if it had one (the caller syncs the whole file
    /// next, which reports the same error again if the disk still refuses).
    pub fn finish(mut self) -> Result<(), OutputError> {
        self.wake = None;
        match self.thread.take() {
            Some(t) => t
                .join()
                .unwrap_or_else(|_| Err(io::Error::other("the sync thread panicked")))
                .map_err(io_err(&self.path)),
            None => Ok(()),
        }
    }
}

pub(crate) fn io_err(path: &Path) -> impl FnOnce(io::Error) -> OutputError + '_ {
    move |error| OutputError::Io {
        path: path.to_path_buf(),
        error,
    }
}

pub(crate) fn format_err(path: &Path, reason: impl Into<String>) -> OutputError {
    OutputError::Format {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

pub const MANIFEST: &str = "manifest.json";
/// The directory of an interrupted run's saved chunk (removed once a run completes).
pub const RESUME: &str = "resume";

/// The file name of a table in a format: `summary.csv`, `summary.parquet`.
pub fn file_name(schema: &Schema, format: Format) -> String {
    format!("{}.{}", schema.name, format.extension())
}

/// Writes one table in either format.
pub enum TableWriter {
    Csv(CsvWriter),
    Parquet(Box<ParquetWriter>),
}

impl TableWriter {
    /// Creates the table file `path` (its header, for CSV).
    pub fn create(
        path: &Path,
        schema: &'static Schema,
        format: Format,
    ) -> Result<TableWriter, OutputError> {
        match format {
            Format::Csv => Ok(TableWriter::Csv(CsvWriter::create(path, schema)?)),
            Format::Parquet => Ok(TableWriter::Parquet(Box::new(ParquetWriter::create(
                path, schema,
            )?))),
        }
    }

    /// Appends the rows of a block.
    pub fn write(&mut self, block: &Columns) -> Result<(), OutputError> {
        match self {
            TableWriter::Csv(w) => w.write(block),
            TableWriter::Parquet(w) => w.write(block),
        }
    }

    /// Completes the file on disk; returns its rows and bytes.
    pub fn finish(self) -> Result<(u64, u64), OutputError> {
        match self {
            TableWriter::Csv(w) => w.finish(),
            TableWriter::Parquet(w) => w.finish(),
        }
    }
}

/// Reads one table of either format in blocks of rows.
pub enum TableReader {
    Csv(CsvReader),
    Parquet(ParquetReader),
}

impl TableReader {
    /// Opens the table file `path`, checking its columns against the schema.
    pub fn open(
        path: &Path,
        schema: &'static Schema,
        format: Format,
    ) -> Result<TableReader, OutputError> {
        match format {
            Format::Csv => Ok(TableReader::Csv(CsvReader::open(path, schema)?)),
            Format::Parquet => Ok(TableReader::Parquet(ParquetReader::open(path, schema)?)),
        }
    }

    pub fn path(&self) -> &Path {
        match self {
            TableReader::Csv(r) => r.path(),
            TableReader::Parquet(r) => r.path(),
        }
    }

    /// The next block of at most `rows` rows (`None` at the end).
    pub fn next_block(&mut self, rows: usize) -> Result<Option<Columns>, OutputError> {
        match self {
            TableReader::Csv(r) => r.next_block(rows),
            TableReader::Parquet(r) => r.next_block(rows),
        }
    }
}

pub use crate::run::columns::{field, num};

/// Splits one CSV line into fields (RFC 4180 quoting).
pub fn split_csv_line(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut quoted = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match (quoted, c) {
            (true, '"') if chars.peek() == Some(&'"') => {
                cur.push('"');
                chars.next();
            }
            (true, '"') => quoted = false,
            (false, '"') => quoted = true,
            (false, ',') => out.push(std::mem::take(&mut cur)),
            (_, c) => cur.push(c),
        }
    }
    out.push(cur);
    out
}

/// A CSV table read back: its header and its rows, every field looked up by the name of
/// its column (never by position), so that a reader does not depend on the column order.
#[derive(Clone, Debug)]
pub struct Table {
    pub path: PathBuf,
    pub head: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

impl Table {
    /// Reads `dir/name`; every row must have as many fields as the header.
    pub fn read(dir: &Path, name: &str) -> Result<Table, OutputError> {
        let path = dir.join(name);
        let text = fs::read_to_string(&path).map_err(io_err(&path))?;
        let mut lines = text.lines();
        let head = split_csv_line(lines.next().unwrap_or(""));
        let rows: Vec<Vec<String>> = lines.map(split_csv_line).collect();
        for (n, r) in rows.iter().enumerate() {
            if r.len() != head.len() {
                return Err(format_err(
                    &path,
                    format!(
                        "line {}: {} fields, expected {}",
                        n + 2,
                        r.len(),
                        head.len()
                    ),
                ));
            }
        }
        Ok(Table { path, head, rows })
    }

    /// Reads `dir/name`, which must have exactly the columns `cols` (a file this program
    /// writes and reads back).
    pub fn read_exact(dir: &Path, name: &str, cols: &[&str]) -> Result<Table, OutputError> {
        let t = Table::read(dir, name)?;
        if t.head != cols {
            return Err(format_err(
                &t.path,
                format!("unexpected header `{}`", t.head.join(",")),
            ));
        }
        Ok(t)
    }

    /// The position of column `name`.
    pub fn column(&self, name: &str) -> Result<usize, OutputError> {
        self.head
            .iter()
            .position(|h| h == name)
            .ok_or_else(|| format_err(&self.path, format!("no column `{name}`")))
    }

    /// Whether the table has column `name`.
    pub fn has(&self, name: &str) -> bool {
        self.head.iter().any(|h| h == name)
    }

    /// The rows, each read by column name.
    pub fn iter(&self) -> impl Iterator<Item = Row<'_>> {
        self.rows.iter().map(move |fields| Row {
            table: self,
            fields,
        })
    }
}

/// One row of a [`Table`].
#[derive(Clone, Copy, Debug)]
pub struct Row<'a> {
    table: &'a Table,
    fields: &'a [String],
}

impl<'a> Row<'a> {
    /// The field of column `name`.
    pub fn str(&self, name: &str) -> Result<&'a str, OutputError> {
        Ok(&self.fields[self.table.column(name)?])
    }

    /// The field of column `name`, parsed.
    pub fn get<T: std::str::FromStr>(&self, name: &str) -> Result<T, OutputError> {
        parse(&self.table.path, self.str(name)?, name)
    }

    /// The field of column `name` as a float, NaN when it is empty or not a number (for
    /// the plots, which skip what is not finite).
    pub fn float_or_nan(&self, name: &str) -> Result<f64, OutputError> {
        Ok(self.str(name)?.parse().unwrap_or(f64::NAN))
    }
}

/// Reads a CSV file as its header and rows (public for the tests).
pub fn read_table(dir: &Path, name: &str) -> Result<(Vec<String>, Vec<Vec<String>>), OutputError> {
    let t = Table::read(dir, name)?;
    Ok((t.head, t.rows))
}

pub(crate) fn parse<T: std::str::FromStr>(
    path: &Path,
    s: &str,
    what: &str,
) -> Result<T, OutputError> {
    s.parse()
        .map_err(|_| format_err(path, format!("bad {what} `{s}`")))
}
