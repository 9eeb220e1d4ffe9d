//! The output tables as typed columns: each table's [`Schema`] (column names, kinds,
//! which may be empty) and [`Columns`], a block of rows stored column by column.
//!
//! Every table is written and read in blocks of rows, never whole: the runner fills a
//! block per finished chunk of curves, a writer (`csv`, `parquet`) turns it into bytes, a
//! reader gives blocks back (`--resume`, `bgn merge`, the plots). CSV and Parquet hold the
//! same tables with the same columns; CSV writes an empty cell where Parquet has a null.

/// What a column holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    U64,
    F64,
    Text,
    Bool,
}

/// One column of a table.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Column {
    pub name: &'static str,
    pub kind: Kind,
    /// Whether a cell may be empty (null).
    pub nullable: bool,
}

const fn dense(name: &'static str, kind: Kind) -> Column {
    Column {
        name,
        kind,
        nullable: false,
    }
}

const fn opt(name: &'static str, kind: Kind) -> Column {
    Column {
        name,
        kind,
        nullable: true,
    }
}

/// A table: its name (the file name without extension) and its columns. The first
/// column of every table is `curve_id`, and rows are sorted by it.
#[derive(Debug, PartialEq, Eq)]
pub struct Schema {
    pub name: &'static str,
    pub columns: &'static [Column],
}

impl Schema {
    /// The column names in order.
    pub fn names(&self) -> Vec<&'static str> {
        self.columns.iter().map(|c| c.name).collect()
    }

    /// The position of column `name`.
    pub fn index(&self, name: &str) -> Option<usize> {
        self.columns.iter().position(|c| c.name == name)
    }
}

use Kind::{Bool, F64, Text, U64};

/// The columns of `summary` in a sweep that sets no `flow` (see [`SUMMARY`]).
const SUMMARY_COLUMNS: [Column; 32] = [
    dense("curve_id", U64),
    dense("family", U64),
    dense("shape", Text),
    opt("radius", F64),
    opt("centre_x", F64),
    opt("centre_y", F64),
    opt("a", F64),
    opt("b", F64),
    opt("petals", U64),
    opt("amplitude", F64),
    opt("seed", U64),
    opt("modes", U64),
    opt("path", Text),
    opt("reverse", Bool),
    dense("nodes", U64),
    opt("tau", F64),
    opt("steps", U64),
    dense("status", Text),
    opt("t", F64),
    opt("area", F64),
    opt("length", F64),
    opt("mesh_ratio", F64),
    opt("max_mesh_ratio", F64),
    opt("area_law_error", F64),
    opt("extinction_time_estimate", F64),
    opt("a0_over_2pi", F64),
    dense("name", Text),
    opt("lambda", F64),
    dense("t_end", F64),
    opt("status_step", U64),
    opt("area0", F64),
    opt("max_curvature", F64),
];

/// The extra columns of `summary` in a sweep that sets `flow` (SPEC §7), after the others.
const FLOW_COLUMNS: [Column; 3] = [
    dense("flow", Text),
    opt("forcing", F64),
    opt("area_drift", F64),
];

/// [`SUMMARY_COLUMNS`] then [`FLOW_COLUMNS`].
const SUMMARY_FLOWS_COLUMNS: [Column; 35] = {
    let mut out = [dense("", U64); 35];
    let mut i = 0;
    while i < SUMMARY_COLUMNS.len() {
        out[i] = SUMMARY_COLUMNS[i];
        i += 1;
    }
    let mut k = 0;
    while k < FLOW_COLUMNS.len() {
        out[i + k] = FLOW_COLUMNS[k];
        k += 1;
    }
    out
};

/// `summary`: one row per curve. The documented core columns in their order, then extras;
/// shape parameters are empty where a shape has none, the state columns where a curve
/// never ran. This is the summary of a sweep in which no family sets `flow` or `forcing`
/// (every curve follows mean curvature flow): the schema it always had.
pub static SUMMARY: Schema = Schema {
    name: "summary",
    columns: &SUMMARY_COLUMNS,
};

/// `summary` of a sweep in which some family sets `flow` or `forcing`: the columns of
/// [`SUMMARY`], then `flow` (the curve's flow by name), `forcing` (the constant `F` of
/// the forced flow, empty for the others) and `area_drift` (`A(t) - A(0)`, of the flows
/// that keep the area: area_preserving and curve_diffusion). There `area_law_error`,
/// `extinction_time_estimate` and `a0_over_2pi` (laws of mean curvature flow) are empty
/// for curves of other flows.
pub static SUMMARY_FLOWS: Schema = Schema {
    name: "summary",
    columns: &SUMMARY_FLOWS_COLUMNS,
};

/// The summary schema of a sweep: [`SUMMARY_FLOWS`] when some family sets `flow` or
/// `forcing` (`flows`), else [`SUMMARY`].
pub fn summary_schema(flows: bool) -> &'static Schema {
    if flows { &SUMMARY_FLOWS } else { &SUMMARY }
}

/// Whether `schema` is a summary schema (either of them).
pub fn is_summary(schema: &Schema) -> bool {
    schema.name == "summary"
}

/// `timeseries`: every curve's diagnostics at `t = 0` and at each output time it was
/// running before (its last row is where it stopped).
pub static TIMESERIES: Schema = Schema {
    name: "timeseries",
    columns: &[
        dense("curve_id", U64),
        dense("t", F64),
        dense("area", F64),
        dense("length", F64),
        dense("mesh_ratio", F64),
        dense("max_curvature", F64),
    ],
};

/// `final_polygons`: the nodes of every curve that ran, where it stopped.
pub static FINAL_POLYGONS: Schema = Schema {
    name: "final_polygons",
    columns: &[
        dense("curve_id", U64),
        dense("node", U64),
        dense("x", F64),
        dense("y", F64),
    ],
};

/// `snapshots`: the plotted curves' polygons at every output time.
pub static SNAPSHOTS: Schema = Schema {
    name: "snapshots",
    columns: &[
        dense("curve_id", U64),
        dense("t", F64),
        dense("node", U64),
        dense("x", F64),
        dense("y", F64),
    ],
};

/// `state` (of an interrupted run only): the exact per-curve state to continue from.
pub static STATE: Schema = Schema {
    name: "state",
    columns: &[
        dense("curve_id", U64),
        dense("step", U64),
        dense("status", Text),
        dense("status_step", U64),
        dense("area0", F64),
        dense("area", F64),
        dense("length", F64),
        dense("min_edge", F64),
        dense("max_edge", F64),
        dense("max_curvature", F64),
        dense("max_mesh_ratio", F64),
    ],
};

/// The four tables a run writes, in the order they are written.
pub static TABLES: [&Schema; 4] = [&SUMMARY, &TIMESERIES, &FINAL_POLYGONS, &SNAPSHOTS];

/// The values of one column.
#[derive(Clone, Debug, PartialEq)]
pub enum Values {
    U64(Vec<u64>),
    F64(Vec<f64>),
    Text(Vec<String>),
    Bool(Vec<bool>),
}

impl Values {
    fn empty(kind: Kind, rows: usize) -> Values {
        match kind {
            U64 => Values::U64(Vec::with_capacity(rows)),
            F64 => Values::F64(Vec::with_capacity(rows)),
            Text => Values::Text(Vec::with_capacity(rows)),
            Bool => Values::Bool(Vec::with_capacity(rows)),
        }
    }

    pub fn len(&self) -> usize {
        match self {
            Values::U64(v) => v.len(),
            Values::F64(v) => v.len(),
            Values::Text(v) => v.len(),
            Values::Bool(v) => v.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// One cell.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Cell<'a> {
    Null,
    U64(u64),
    F64(f64),
    Text(&'a str),
    Bool(bool),
}

/// One column of a block: its values and, for a nullable column, which are present (a
/// null holds a placeholder value: 0, NaN, "" or false).
#[derive(Clone, Debug, PartialEq)]
pub struct ColumnData {
    pub values: Values,
    /// `None`: every value is present.
    pub valid: Option<Vec<bool>>,
}

impl ColumnData {
    pub fn is_valid(&self, row: usize) -> bool {
        self.valid.as_ref().is_none_or(|v| v[row])
    }

    pub fn cell(&self, row: usize) -> Cell<'_> {
        if !self.is_valid(row) {
            return Cell::Null;
        }
        match &self.values {
            Values::U64(v) => Cell::U64(v[row]),
            Values::F64(v) => Cell::F64(v[row]),
            Values::Text(v) => Cell::Text(&v[row]),
            Values::Bool(v) => Cell::Bool(v[row]),
        }
    }

    /// Appends a cell; a cell of another kind than the column's is a programming error.
    fn push(&mut self, cell: Cell<'_>, column: &Column) {
        let present = !matches!(cell, Cell::Null);
        assert!(
            present || column.nullable,
            "column `{}` cannot be empty",
            column.name
        );
        match (&mut self.values, cell) {
            (Values::U64(v), Cell::U64(x)) => v.push(x),
            (Values::U64(v), Cell::Null) => v.push(0),
            (Values::F64(v), Cell::F64(x)) => v.push(x),
            (Values::F64(v), Cell::Null) => v.push(f64::NAN),
            (Values::Text(v), Cell::Text(x)) => v.push(x.to_string()),
            (Values::Text(v), Cell::Null) => v.push(String::new()),
            (Values::Bool(v), Cell::Bool(x)) => v.push(x),
            (Values::Bool(v), Cell::Null) => v.push(false),
            (_, c) => panic!("column `{}` cannot hold {c:?}", column.name),
        }
        let n = self.values.len();
        match (&mut self.valid, present) {
            (Some(valid), _) => valid.push(present),
            (None, true) => {}
            (None, false) => {
                let mut valid = vec![true; n - 1];
                valid.push(false);
                self.valid = Some(valid);
            }
        }
    }
}

/// A block of rows of one table, stored column by column.
#[derive(Clone, Debug, PartialEq)]
pub struct Columns {
    pub schema: &'static Schema,
    pub columns: Vec<ColumnData>,
}

impl Columns {
    /// An empty block with room for `rows` rows.
    pub fn new(schema: &'static Schema, rows: usize) -> Columns {
        let columns = schema
            .columns
            .iter()
            .map(|c| ColumnData {
                values: Values::empty(c.kind, rows),
                valid: None,
            })
            .collect();
        Columns { schema, columns }
    }

    /// A block from its columns, checked against the schema (what a reader builds).
    pub fn from_columns(
        schema: &'static Schema,
        columns: Vec<ColumnData>,
    ) -> Result<Columns, String> {
        if columns.len() != schema.columns.len() {
            return Err(format!(
                "{} columns, the table `{}` has {}",
                columns.len(),
                schema.name,
                schema.columns.len()
            ));
        }
        let rows = columns.first().map_or(0, |c| c.values.len());
        for (c, col) in columns.iter().zip(schema.columns) {
            let kind = match c.values {
                Values::U64(_) => U64,
                Values::F64(_) => F64,
                Values::Text(_) => Text,
                Values::Bool(_) => Bool,
            };
            if kind != col.kind {
                return Err(format!(
                    "column `{}` holds {kind:?}, expected {:?}",
                    col.name, col.kind
                ));
            }
            if c.values.len() != rows || c.valid.as_ref().is_some_and(|v| v.len() != rows) {
                return Err(format!("column `{}` has a different length", col.name));
            }
            if !col.nullable && c.valid.as_ref().is_some_and(|v| v.iter().any(|p| !p)) {
                return Err(format!("column `{}` has an empty cell", col.name));
            }
        }
        Ok(Columns { schema, columns })
    }

    pub fn len(&self) -> usize {
        self.columns.first().map_or(0, |c| c.values.len())
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Appends one row, a cell per column.
    pub fn push(&mut self, cells: &[Cell<'_>]) {
        assert_eq!(cells.len(), self.columns.len(), "{}", self.schema.name);
        for ((c, &cell), col) in self.columns.iter_mut().zip(cells).zip(self.schema.columns) {
            c.push(cell, col);
        }
    }

    /// Appends row `row` of `other` (a block of the same table).
    pub fn push_from(&mut self, other: &Columns, row: usize) {
        assert!(std::ptr::eq(self.schema, other.schema));
        for ((c, o), col) in self
            .columns
            .iter_mut()
            .zip(&other.columns)
            .zip(self.schema.columns)
        {
            c.push(o.cell(row), col);
        }
    }

    /// The cell at `row` of column `col`.
    pub fn cell(&self, col: usize, row: usize) -> Cell<'_> {
        self.columns[col].cell(row)
    }

    /// The cell at `row` of the column named `name` (`Null` if there is no such column).
    pub fn get(&self, name: &str, row: usize) -> Cell<'_> {
        self.schema
            .index(name)
            .map_or(Cell::Null, |c| self.cell(c, row))
    }

    /// The `curve_id` of a row (the first column of every table).
    pub fn curve_id(&self, row: usize) -> u64 {
        match &self.columns[0].values {
            Values::U64(v) => v[row],
            _ => unreachable!("the first column of every table is curve_id"),
        }
    }

    /// The dense values of a `u64` column, to append to directly (for the large tables);
    /// the column must not have nulls.
    pub fn u64s(&mut self, col: usize) -> &mut Vec<u64> {
        match &mut self.columns[col] {
            ColumnData {
                values: Values::U64(v),
                valid: None,
            } => v,
            _ => panic!("column {col} of `{}` is not dense u64", self.schema.name),
        }
    }

    /// The dense values of an `f64` column, to append to directly.
    pub fn f64s(&mut self, col: usize) -> &mut Vec<f64> {
        match &mut self.columns[col] {
            ColumnData {
                values: Values::F64(v),
                valid: None,
            } => v,
            _ => panic!("column {col} of `{}` is not dense f64", self.schema.name),
        }
    }
}

/// A float as the CSV writes it: the shortest text that parses back to the same `f64`.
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

/// A cell as CSV text: shortest round-trip floats, text quoted (RFC 4180) when it holds a
/// comma, a quote or a line break, an empty field for a null.
pub fn write_cell(out: &mut String, cell: Cell<'_>) {
    use std::fmt::Write as _;
    match cell {
        Cell::Null => {}
        Cell::U64(x) => {
            let _ = write!(out, "{x}");
        }
        Cell::F64(x) => {
            let _ = write!(out, "{x:?}");
        }
        Cell::Text(s) if s.contains([',', '"', '\n', '\r']) => out.push_str(&field(s)),
        Cell::Text(s) => out.push_str(s),
        Cell::Bool(b) => out.push_str(if b { "true" } else { "false" }),
    }
}

/// A cell as CSV text (see [`write_cell`]).
pub fn cell_text(cell: Cell<'_>) -> String {
    let mut s = String::new();
    write_cell(&mut s, cell);
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nulls_and_kinds_round_trip_through_cells() {
        let mut b = Columns::new(&SUMMARY, 2);
        let mut cells = vec![Cell::Null; SUMMARY.columns.len()];
        for (i, c) in SUMMARY.columns.iter().enumerate() {
            if !c.nullable {
                cells[i] = match c.kind {
                    U64 => Cell::U64(7),
                    F64 => Cell::F64(0.1),
                    Text => Cell::Text("a, \"b\""),
                    Bool => Cell::Bool(true),
                };
            }
        }
        b.push(&cells);
        cells[3] = Cell::F64(2.5);
        b.push(&cells);
        assert_eq!(b.len(), 2);
        assert_eq!(b.get("radius", 0), Cell::Null);
        assert_eq!(b.get("radius", 1), Cell::F64(2.5));
        assert_eq!(cell_text(b.get("shape", 0)), "\"a, \"\"b\"\"\"");
        assert_eq!(cell_text(b.get("t_end", 1)), "0.1");
        let mut c = Columns::new(&SUMMARY, 1);
        c.push_from(&b, 1);
        assert_eq!(c.get("radius", 0), Cell::F64(2.5));
        assert!(Columns::from_columns(&SUMMARY, b.columns.clone()).is_ok());
        assert!(Columns::from_columns(&TIMESERIES, b.columns).is_err());
    }
}
