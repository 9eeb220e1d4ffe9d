//! The output tables of a run: file names, columns, and CSV reading and writing.
//!
//! CSVs have one header row; floats are written with Rust's shortest round-trip
//! representation (`{:?}`), so reading a number back gives the very same `f64`. Every
//! file is written to a temporary name in its directory and renamed when complete.

use std::fs;
use std::io;
use std::path::{Path, PathBuf};

/// Errors reading or writing outputs.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: io::Error },
    #[error("{path}: {reason}")]
    Format { path: PathBuf, reason: String },
    #[error("{0}")]
    Merge(String),
}

pub(crate) fn io_err(path: &Path) -> impl FnOnce(io::Error) -> OutputError + '_ {
    move |source| OutputError::Io {
        path: path.to_path_buf(),
        source,
    }
}

pub(crate) fn format_err(path: &Path, reason: impl Into<String>) -> OutputError {
    OutputError::Format {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

pub const SUMMARY: &str = "summary.csv";
pub const TIMESERIES: &str = "timeseries.csv";
pub const FINAL_POLYGONS: &str = "final_polygons.csv";
pub const SNAPSHOTS: &str = "snapshots.csv";
pub const MANIFEST: &str = "manifest.json";
/// Exact per-curve states of an interrupted run (removed once a run completes).
pub const STATE: &str = "state.csv";

/// The columns of `summary.csv`: the documented core columns in their order, then extras.
pub const SUMMARY_COLUMNS: &[&str] = &[
    "curve_id",
    "family",
    "shape",
    // Shape parameters (empty where a shape has none).
    "radius",
    "centre_x",
    "centre_y",
    "a",
    "b",
    "petals",
    "amplitude",
    "seed",
    "modes",
    "path",
    "reverse",
    "nodes",
    "tau",
    "steps",
    "status",
    "t",
    "area",
    "length",
    "mesh_ratio",
    "max_mesh_ratio",
    "area_law_error",
    "extinction_time_estimate",
    "a0_over_2pi",
    "name",
    "lambda",
    "t_end",
    "status_step",
    "area0",
    "max_curvature",
];
pub const TIMESERIES_COLUMNS: &[&str] = &[
    "curve_id",
    "t",
    "area",
    "length",
    "mesh_ratio",
    "max_curvature",
];
pub const FINAL_POLYGONS_COLUMNS: &[&str] = &["curve_id", "node", "x", "y"];
pub const SNAPSHOTS_COLUMNS: &[&str] = &["curve_id", "t", "node", "x", "y"];
pub(crate) const STATE_COLUMNS: &[&str] = &[
    "curve_id",
    "step",
    "status",
    "status_step",
    "area0",
    "area",
    "length",
    "min_edge",
    "max_edge",
    "max_curvature",
    "max_mesh_ratio",
];

/// A float in its shortest representation that parses back to the same `f64`.
pub fn num(x: f64) -> String {
    format!("{x:?}")
}

/// A CSV field, quoted (RFC 4180) when it holds a comma, a quote or a line break.
pub fn field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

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

/// Writes `bytes` to `dir/name` through a temporary file and a rename.
pub fn write_atomic(dir: &Path, name: &str, bytes: &[u8]) -> Result<PathBuf, OutputError> {
    let path = dir.join(name);
    let parent = path.parent().unwrap_or(dir);
    fs::create_dir_all(parent).map_err(io_err(parent))?;
    let file_name = path
        .file_name()
        .map_or_else(|| name.to_string(), |f| f.to_string_lossy().into_owned());
    let tmp = parent.join(format!(".{file_name}.tmp-{}", std::process::id()));
    fs::write(&tmp, bytes).map_err(io_err(&tmp))?;
    fs::rename(&tmp, &path).map_err(io_err(&path))?;
    Ok(path)
}

pub(crate) fn header(cols: &[&str]) -> String {
    let mut s = cols.join(",");
    s.push('\n');
    s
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
