//! Parquet tables, written and read in blocks of rows ([`Columns`]), through the `parquet`
//! crate's arrow API.
//!
//! Columns map to arrow types one to one: `U64` -> `UInt64`, `F64` -> `Float64`, `Text`
//! -> `Utf8`, `Bool` -> `Boolean`, nullable exactly where the schema's column is; a null
//! is a Parquet null (CSV writes an empty cell). The fields carry no metadata; the file's
//! key-value metadata names the table (`bgn.table`) next to the arrow schema that the
//! `parquet` crate embeds (`ARROW:schema`), so pandas/pyarrow and arrow-rs read the same
//! types back. Floats are stored bit for bit (NaN, ±inf and -0.0 included).
//!
//! Layout (`final_polygons` measured with the test `measure_final_polygons`: 4Mi rows of
//! 64-node curves, ids repeating 64 times, smooth coordinates; sizes do not depend on the
//! build profile, speeds do and were not yet measured in a release build):
//!
//! - **Compression: snappy.** Uncompressed, Parquet's defaults give 73.1 MB (17.4 B/row,
//!   54% of the 134 MB in memory) and byte-stream-split floats 71.1 MB (17.0 B/row);
//!   snappy with byte-stream-split floats gives 13.5 B/row (on 64Ki rows of the same
//!   data: 6.6 B per x or y, 0.13 B/row for `curve_id`, 0.05 B/row for `node`), about a
//!   fifth smaller, for a codec that is pure Rust (`snap`) and cheap to build and run.
//!   zstd (C library `zstd-sys`) and lz4 are not enabled: not measured yet.
//! - **Encodings**: integer columns are `DELTA_BINARY_PACKED`: `curve_id` (runs of one
//!   id) and `node` (0, 1, ..., J-1 again and again) pack into a few bits per value, a
//!   little smaller than with Parquet's default dictionary and 12% faster to write
//!   (release build, `measure_final_polygons`: 0.258 against 0.292 s for 4Mi rows, reads
//!   the same); text columns keep the dictionary; float columns skip it (their values are
//!   all distinct, so it only costs time before falling back) and use `BYTE_STREAM_SPLIT`,
//!   which groups the exponent bytes of smooth values so snappy can compress them.
//! - **Row groups of at most [`ROW_GROUP_ROWS`] rows** (1Mi), whatever the size of the
//!   blocks written: the arrow writer buffers small blocks and splits large ones, and a
//!   large block is converted a slice at a time, so memory stays bounded.
//!
//! The reader checks the file's columns against the table's schema (names, order, types)
//! and names the first that differs; anything it cannot read, a file cut short included,
//! is an [`OutputError`] naming the file, never a panic.

use std::fs::File;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::cast::AsArray;
use arrow_array::types::{Float64Type, UInt64Type};
use arrow_array::{
    Array, ArrayRef, BooleanArray, Float64Array, RecordBatch, StringArray, UInt64Array,
};
use arrow_buffer::{BooleanBuffer, NullBuffer, ScalarBuffer};
use arrow_schema::{DataType, Field, SchemaRef};
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::{ParquetRecordBatchReader, ParquetRecordBatchReaderBuilder};
use parquet::basic::{Compression, Encoding};
use parquet::errors::ParquetError;
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use parquet::schema::types::ColumnPath;

use crate::run::columns::{ColumnData, Columns, Kind, Schema, Values};
use crate::run::tables::{OutputError, SyncBehind, format_err, io_err};

/// The most rows in one row group.
pub const ROW_GROUP_ROWS: usize = 1 << 20;

/// Rows of a block converted to arrow at a time (bounds the copy of a huge block).
const SLICE_ROWS: usize = 1 << 17;

/// Rows the reader decodes at a time.
const READ_BATCH_ROWS: usize = 1 << 16;

/// The key of the table's name in the file's key-value metadata.
pub const TABLE_KEY: &str = "bgn.table";

/// How a file is laid out (tuning knobs; [`Layout::default`] is what `create` writes).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Layout {
    pub compression: Compression,
    /// The encoding of `F64` columns (`None`: Parquet's default, dictionary then plain).
    pub float_encoding: Option<Encoding>,
    /// The encoding of `U64` columns (`None`: Parquet's default, dictionary).
    pub int_encoding: Option<Encoding>,
    pub row_group_rows: usize,
}

impl Default for Layout {
    fn default() -> Layout {
        Layout {
            compression: Compression::SNAPPY,
            float_encoding: Some(Encoding::BYTE_STREAM_SPLIT),
            // Ids and node indices ascend or repeat: deltas pack them into a few bits,
            // and encode 12% faster than dictionaries (`measure_final_polygons`).
            int_encoding: Some(Encoding::DELTA_BINARY_PACKED),
            row_group_rows: ROW_GROUP_ROWS,
        }
    }
}

fn data_type(kind: Kind) -> DataType {
    match kind {
        Kind::U64 => DataType::UInt64,
        Kind::F64 => DataType::Float64,
        Kind::Text => DataType::Utf8,
        Kind::Bool => DataType::Boolean,
    }
}

/// The arrow schema of a table: one field per column, no metadata.
fn arrow_schema(schema: &Schema) -> SchemaRef {
    let fields: Vec<Field> = schema
        .columns
        .iter()
        .map(|c| Field::new(c.name, data_type(c.kind), c.nullable))
        .collect();
    Arc::new(arrow_schema::Schema::new(fields))
}

/// A Parquet error as an output error: an I/O error stays one.
fn pq_err(path: &Path) -> impl FnOnce(ParquetError) -> OutputError + '_ {
    move |e| match e {
        ParquetError::External(inner) => match inner.downcast::<std::io::Error>() {
            Ok(io) => io_err(path)(*io),
            Err(other) => format_err(path, format!("parquet: {other}")),
        },
        e => format_err(path, format!("parquet: {e}")),
    }
}

/// Writes one table as Parquet.
pub struct ParquetWriter {
    path: PathBuf,
    schema: &'static Schema,
    arrow: SchemaRef,
    out: ArrowWriter<File>,
    rows: u64,
    behind: SyncBehind,
}

impl ParquetWriter {
    /// Creates `path` (replacing any file there).
    pub fn create(path: &Path, schema: &'static Schema) -> Result<ParquetWriter, OutputError> {
        ParquetWriter::create_with(path, schema, Layout::default())
    }

    pub(crate) fn create_with(
        path: &Path,
        schema: &'static Schema,
        layout: Layout,
    ) -> Result<ParquetWriter, OutputError> {
        let mut props = WriterProperties::builder()
            .set_compression(layout.compression)
            .set_max_row_group_row_count(Some(layout.row_group_rows))
            .set_key_value_metadata(Some(vec![KeyValue::new(
                TABLE_KEY.to_string(),
                schema.name.to_string(),
            )]));
        for c in schema.columns {
            let encoding = match c.kind {
                Kind::F64 => layout.float_encoding,
                Kind::U64 => layout.int_encoding,
                Kind::Text | Kind::Bool => None,
            };
            if let Some(e) = encoding {
                props = props
                    .set_column_dictionary_enabled(ColumnPath::from(c.name), false)
                    .set_column_encoding(ColumnPath::from(c.name), e);
            }
        }
        let file = File::create(path).map_err(io_err(path))?;
        let behind = SyncBehind::new(&file, path)?;
        let arrow = arrow_schema(schema);
        let out =
            ArrowWriter::try_new(file, arrow.clone(), Some(props.build())).map_err(pq_err(path))?;
        Ok(ParquetWriter {
            path: path.to_path_buf(),
            schema,
            arrow,
            out,
            rows: 0,
            behind,
        })
    }

    /// Appends the rows of a block (of any size: row groups keep their size).
    pub fn write(&mut self, block: &Columns) -> Result<(), OutputError> {
        assert!(std::ptr::eq(block.schema, self.schema));
        let n = block.len();
        for a in (0..n).step_by(SLICE_ROWS) {
            let b = (a + SLICE_ROWS).min(n);
            let arrays: Vec<ArrayRef> = block.columns.iter().map(|c| to_arrow(c, a, b)).collect();
            let batch = RecordBatch::try_new(self.arrow.clone(), arrays)
                .map_err(|e| format_err(&self.path, format!("arrow: {e}")))?;
            self.out.write(&batch).map_err(pq_err(&self.path))?;
            self.behind.written(self.out.bytes_written() as u64);
        }
        self.rows += n as u64;
        Ok(())
    }

    /// Writes the footer and flushes the file to disk; returns the rows written and the
    /// file's size in bytes.
    pub fn finish(self) -> Result<(u64, u64), OutputError> {
        let path = self.path;
        let file = self.out.into_inner().map_err(pq_err(&path))?;
        self.behind.finish()?;
        file.sync_all().map_err(io_err(&path))?;
        let bytes = file.metadata().map_err(io_err(&path))?.len();
        Ok((self.rows, bytes))
    }
}

/// Rows `a..b` of a column as an arrow array (nulls only where a cell is empty).
fn to_arrow(c: &ColumnData, a: usize, b: usize) -> ArrayRef {
    let nulls = c
        .valid
        .as_ref()
        .map(|v| &v[a..b])
        .filter(|v| v.iter().any(|p| !p))
        .map(NullBuffer::from);
    match &c.values {
        Values::U64(v) => Arc::new(UInt64Array::new(
            ScalarBuffer::from(v[a..b].to_vec()),
            nulls,
        )),
        Values::F64(v) => Arc::new(Float64Array::new(
            ScalarBuffer::from(v[a..b].to_vec()),
            nulls,
        )),
        Values::Bool(v) => Arc::new(BooleanArray::new(BooleanBuffer::from(&v[a..b]), nulls)),
        Values::Text(v) => Arc::new(match &nulls {
            None => StringArray::from_iter_values(&v[a..b]),
            Some(n) => v[a..b]
                .iter()
                .zip(n.iter())
                .map(|(s, p)| p.then_some(s.as_str()))
                .collect(),
        }),
    }
}

/// Reads one Parquet table in blocks of rows.
pub struct ParquetReader {
    path: PathBuf,
    schema: &'static Schema,
    batches: ParquetRecordBatchReader,
    /// The batch being handed out and how many of its rows have been.
    pending: Option<(RecordBatch, usize)>,
    /// Rows handed out so far.
    rows: u64,
    /// Set once decoding failed: every later call fails too.
    broken: bool,
}

impl ParquetReader {
    /// Opens `path`, whose columns must be exactly the schema's (names, order, types).
    pub fn open(path: &Path, schema: &'static Schema) -> Result<ParquetReader, OutputError> {
        let file = File::open(path).map_err(io_err(path))?;
        let builder = catch_unwind(AssertUnwindSafe(|| {
            ParquetRecordBatchReaderBuilder::try_new(file)
        }))
        .map_err(|_| format_err(path, "not a readable Parquet file (the reader panicked)"))?
        .map_err(|e| format_err(path, format!("not a readable Parquet file: {e}")))?;
        check_columns(path, schema, builder.schema())?;
        let table = builder
            .metadata()
            .file_metadata()
            .key_value_metadata()
            .and_then(|kv| kv.iter().find(|k| k.key == TABLE_KEY))
            .and_then(|k| k.value.clone());
        if let Some(t) = table.filter(|t| t != schema.name) {
            return Err(format_err(
                path,
                format!("holds the table `{t}`, not `{}`", schema.name),
            ));
        }
        let batches = builder
            .with_batch_size(READ_BATCH_ROWS)
            .build()
            .map_err(|e| format_err(path, format!("not a readable Parquet file: {e}")))?;
        Ok(ParquetReader {
            path: path.to_path_buf(),
            schema,
            batches,
            pending: None,
            rows: 0,
            broken: false,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The next decoded batch (`None` at the end of the file).
    fn next_batch(&mut self) -> Result<Option<RecordBatch>, OutputError> {
        let fail = |r: &mut ParquetReader, why: String| {
            r.broken = true;
            format_err(&r.path, format!("after row {}: {why}", r.rows))
        };
        if self.broken {
            return Err(fail(self, "the file could not be read".into()));
        }
        match catch_unwind(AssertUnwindSafe(|| self.batches.next())) {
            Ok(None) => Ok(None),
            Ok(Some(Ok(b))) => Ok(Some(b)),
            Ok(Some(Err(e))) => Err(fail(self, e.to_string())),
            Err(_) => Err(fail(self, "damaged data (the reader panicked)".into())),
        }
    }

    /// The next block of at most `rows` rows, in file order (`None` at the end).
    pub fn next_block(&mut self, rows: usize) -> Result<Option<Columns>, OutputError> {
        let cap = rows.min(1 << 20);
        let mut cols: Vec<ColumnData> = Columns::new(self.schema, cap).columns;
        let mut got = 0;
        while got < rows {
            let (batch, done) = match self.pending.take() {
                Some((b, d)) if d < b.num_rows() => (b, d),
                _ => match self.next_batch()? {
                    Some(b) => (b, 0),
                    None => break,
                },
            };
            let take = (rows - got).min(batch.num_rows() - done);
            for (i, c) in cols.iter_mut().enumerate() {
                append(c, batch.column(i).as_ref(), done, take)
                    .map_err(|why| format_err(&self.path, why))?;
            }
            got += take;
            self.rows += take as u64;
            self.pending = Some((batch, done + take));
        }
        if got == 0 {
            return Ok(None);
        }
        Columns::from_columns(self.schema, cols)
            .map(Some)
            .map_err(|why| format_err(&self.path, format!("before row {}: {why}", self.rows)))
    }
}

/// The file's columns must be the schema's: names, order and arrow types. A column the
/// file allows to be null where the schema does not is accepted (pyarrow writes every
/// column nullable); a null in it is an error when read.
fn check_columns(
    path: &Path,
    schema: &Schema,
    file: &arrow_schema::Schema,
) -> Result<(), OutputError> {
    let names: Vec<&str> = file.fields().iter().map(|f| f.name().as_str()).collect();
    let differ = |why: String| {
        format_err(
            path,
            format!(
                "unexpected columns `{}` (expected `{}`): {why}",
                names.join(","),
                schema.names().join(",")
            ),
        )
    };
    for (i, col) in schema.columns.iter().enumerate() {
        let Some(f) = file.fields().get(i) else {
            return Err(differ(format!("column `{}` is missing", col.name)));
        };
        if f.name() != col.name {
            return Err(differ(format!(
                "column {} is `{}`, expected `{}`",
                i + 1,
                f.name(),
                col.name
            )));
        }
        let want = data_type(col.kind);
        if f.data_type() != &want {
            return Err(differ(format!(
                "column `{}` is {}, expected {want}",
                col.name,
                f.data_type()
            )));
        }
    }
    if let Some(f) = file.fields().get(schema.columns.len()) {
        return Err(differ(format!("extra column `{}`", f.name())));
    }
    Ok(())
}

/// Appends rows `at..at + n` of an arrow array to a column (a null gets the placeholder
/// value [`Columns`] uses: 0, NaN, "" or false).
fn append(c: &mut ColumnData, array: &dyn Array, at: usize, n: usize) -> Result<(), String> {
    let before = c.values.len();
    let wrong = || format!("a column holds {}", array.data_type());
    match &mut c.values {
        Values::U64(v) => {
            let a = array.as_primitive_opt::<UInt64Type>().ok_or_else(wrong)?;
            v.extend_from_slice(&a.values()[at..at + n]);
        }
        Values::F64(v) => {
            let a = array.as_primitive_opt::<Float64Type>().ok_or_else(wrong)?;
            v.extend_from_slice(&a.values()[at..at + n]);
        }
        Values::Text(v) => {
            let a = array.as_string_opt::<i32>().ok_or_else(wrong)?;
            v.extend((at..at + n).map(|i| a.value(i).to_string()));
        }
        Values::Bool(v) => {
            let a = array.as_boolean_opt().ok_or_else(wrong)?;
            v.extend((at..at + n).map(|i| a.value(i)));
        }
    }
    let Some(nulls) = array.nulls().filter(|m| m.null_count() > 0) else {
        if let Some(valid) = &mut c.valid {
            valid.resize(before + n, true);
        }
        return Ok(());
    };
    let valid = c.valid.get_or_insert_with(|| vec![true; before]);
    for i in 0..n {
        let present = nulls.is_valid(at + i);
        valid.push(present);
        if !present {
            let r = before + i;
            match &mut c.values {
                Values::U64(v) => v[r] = 0,
                Values::F64(v) => v[r] = f64::NAN,
                Values::Text(v) => v[r].clear(),
                Values::Bool(v) => v[r] = false,
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::columns::{
        Cell, Column, FINAL_POLYGONS, SNAPSHOTS, STATE, SUMMARY, TIMESERIES,
    };
    use std::time::Instant;

    /// Every row of a file, read in blocks of `rows`.
    fn read_all(path: &Path, schema: &'static Schema, rows: usize) -> Columns {
        let mut r = ParquetReader::open(path, schema).unwrap();
        let mut all = Columns::new(schema, 0);
        while let Some(b) = r.next_block(rows).unwrap() {
            assert!(b.len() <= rows);
            for row in 0..b.len() {
                all.push_from(&b, row);
            }
        }
        all
    }

    fn same(x: Cell<'_>, y: Cell<'_>) -> bool {
        match (x, y) {
            (Cell::F64(p), Cell::F64(q)) => p.to_bits() == q.to_bits(),
            _ => x == y,
        }
    }

    fn assert_same(a: &Columns, b: &Columns) {
        assert_eq!(a.len(), b.len(), "{}", a.schema.name);
        for c in 0..a.columns.len() {
            for r in 0..a.len() {
                assert!(
                    same(a.cell(c, r), b.cell(c, r)),
                    "{} row {r} column `{}`: {:?} vs {:?}",
                    a.schema.name,
                    a.schema.columns[c].name,
                    a.cell(c, r),
                    b.cell(c, r)
                );
            }
        }
    }

    const FLOATS: [f64; 8] = [
        0.0,
        -0.0,
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        1e-310,
        0.1,
        -1.0e300,
    ];
    const TEXTS: [&str; 6] = [
        "",
        "a,b",
        "say \"hi\"",
        "line\nbreak",
        "ünï©ødé ∮ 曲線",
        "x",
    ];

    /// A block of `n` rows of any table: every odd kind of value, nulls in every nullable
    /// column on a pattern that leaves some blocks without any.
    fn sample(schema: &'static Schema, n: usize) -> Columns {
        let mut b = Columns::new(schema, n);
        for r in 0..n {
            let cells: Vec<Cell<'_>> = schema
                .columns
                .iter()
                .enumerate()
                .map(|(i, c): (usize, &Column)| {
                    if c.nullable && (r + i) % 5 == 0 && r > 3 {
                        return Cell::Null;
                    }
                    match c.kind {
                        Kind::U64 if i == 0 => Cell::U64(r as u64 / 3),
                        Kind::U64 => Cell::U64(if r % 7 == 0 { u64::MAX } else { r as u64 * 31 }),
                        Kind::F64 => Cell::F64(FLOATS[(r + i) % FLOATS.len()]),
                        Kind::Text => Cell::Text(TEXTS[(r + i) % TEXTS.len()]),
                        Kind::Bool => Cell::Bool(r % 3 == 0),
                    }
                })
                .collect();
            b.push(&cells);
        }
        b
    }

    #[test]
    fn every_table_round_trips_bit_for_bit() {
        let dir = tempfile::tempdir().unwrap();
        for schema in [&SUMMARY, &TIMESERIES, &FINAL_POLYGONS, &SNAPSHOTS, &STATE] {
            let path = dir.path().join(format!("{}.parquet", schema.name));
            let b = sample(schema, 1000);
            let mut w = ParquetWriter::create(&path, schema).unwrap();
            // A tiny block, an empty one, then the rest.
            let mut head = Columns::new(schema, 1);
            head.push_from(&b, 0);
            w.write(&head).unwrap();
            w.write(&Columns::new(schema, 0)).unwrap();
            let mut tail = Columns::new(schema, 999);
            for r in 1..1000 {
                tail.push_from(&b, r);
            }
            w.write(&tail).unwrap();
            let (rows, bytes) = w.finish().unwrap();
            assert_eq!(rows, 1000);
            assert_eq!(bytes, std::fs::metadata(&path).unwrap().len());
            for chunk in [1, 7, 1000, 1 << 20] {
                assert_same(&b, &read_all(&path, schema, chunk));
            }
            // -0.0 stays negative (the bits are compared above; this says it plainly).
            if schema.columns.iter().any(|c| c.kind == Kind::F64) {
                let all = read_all(&path, schema, 64);
                let col = schema
                    .columns
                    .iter()
                    .position(|c| c.kind == Kind::F64)
                    .unwrap();
                let negz = (0..all.len()).any(
                    |r| matches!(all.cell(col, r), Cell::F64(x) if x == 0.0 && x.is_sign_negative()),
                );
                assert!(negz, "{}", schema.name);
            }
            let r = ParquetReader::open(&path, schema).unwrap();
            assert_eq!(r.path(), path);
        }
    }

    #[test]
    fn large_blocks_split_into_row_groups() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("final_polygons.parquet");
        let layout = Layout {
            row_group_rows: 10_000,
            ..Layout::default()
        };
        let b = polygons(45_000);
        let mut w = ParquetWriter::create_with(&path, &FINAL_POLYGONS, layout).unwrap();
        w.write(&b).unwrap();
        // Small blocks after a large one fill the row groups to their size too.
        for r in 0..100 {
            let mut one = Columns::new(&FINAL_POLYGONS, 1);
            one.push_from(&b, r);
            w.write(&one).unwrap();
        }
        assert_eq!(w.finish().unwrap().0, 45_100);
        let file = File::open(&path).unwrap();
        let meta = ParquetRecordBatchReaderBuilder::try_new(file).unwrap();
        let sizes: Vec<i64> = meta
            .metadata()
            .row_groups()
            .iter()
            .map(|g| g.num_rows())
            .collect();
        assert_eq!(sizes, [10_000, 10_000, 10_000, 10_000, 5_100]);
        let back = read_all(&path, &FINAL_POLYGONS, 12_345);
        assert_eq!(back.len(), 45_100);
        let mut want = b.clone();
        for r in 0..100 {
            want.push_from(&b, r);
        }
        assert_same(&want, &back);

        // The default size: a block of 2.5Mi rows gives groups of 1Mi rows.
        let path = dir.path().join("big.parquet");
        let big = polygons(ROW_GROUP_ROWS * 5 / 2);
        let mut w = ParquetWriter::create(&path, &FINAL_POLYGONS).unwrap();
        w.write(&big).unwrap();
        w.finish().unwrap();
        let file = File::open(&path).unwrap();
        let meta = ParquetRecordBatchReaderBuilder::try_new(file).unwrap();
        let sizes: Vec<i64> = meta
            .metadata()
            .row_groups()
            .iter()
            .map(|g| g.num_rows())
            .collect();
        let g = ROW_GROUP_ROWS as i64;
        assert_eq!(sizes, [g, g, g / 2]);
        assert_same(&big, &read_all(&path, &FINAL_POLYGONS, 1 << 20));
    }

    #[test]
    fn damage_and_the_wrong_table_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("timeseries.parquet");
        let mut w = ParquetWriter::create(&path, &TIMESERIES).unwrap();
        w.write(&sample(&TIMESERIES, 5000)).unwrap();
        w.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let name = path.display().to_string();

        let e = ParquetReader::open(&path, &SUMMARY)
            .err()
            .unwrap()
            .to_string();
        assert!(e.starts_with(&name), "{e}");
        assert!(e.contains("column 2 is `t`, expected `family`"), "{e}");
        let e = ParquetReader::open(&path, &SNAPSHOTS)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("column 3 is `area`, expected `node`"), "{e}");

        // Cut short anywhere, even by one byte, or emptied: the footer is gone.
        for keep in [0, 3, 100, bytes.len() / 2, bytes.len() - 9, bytes.len() - 1] {
            std::fs::write(&path, &bytes[..keep]).unwrap();
            let e = ParquetReader::open(&path, &TIMESERIES)
                .err()
                .unwrap()
                .to_string();
            assert!(
                e.starts_with(&name) && e.contains("not a readable Parquet file"),
                "{e}"
            );
        }
        // Data pages overwritten with noise: an error naming the file, not a panic (the
        // footer still parses, so the damage shows while reading or as wrong values).
        for at in [4usize, 200, bytes.len() / 3] {
            let mut bad = bytes.clone();
            for (k, b) in bad[at..at + 64].iter_mut().enumerate() {
                *b ^= 0x5a ^ (k as u8);
            }
            std::fs::write(&path, &bad).unwrap();
            if let Ok(mut r) = ParquetReader::open(&path, &TIMESERIES) {
                loop {
                    match r.next_block(1000) {
                        Ok(Some(_)) => {}
                        Ok(None) => break,
                        Err(e) => {
                            assert!(e.to_string().starts_with(&name), "{e}");
                            break;
                        }
                    }
                }
            }
        }
        let e = ParquetReader::open(&dir.path().join("none.parquet"), &TIMESERIES)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("none.parquet"), "{e}");
    }

    /// `n` rows of `final_polygons`: curves of 64 nodes on smooth, slightly wobbly
    /// circles, as a run leaves them.
    fn polygons(n: usize) -> Columns {
        let mut b = Columns::new(&FINAL_POLYGONS, n);
        for r in 0..n {
            let (id, node) = ((r / 64) as u64, (r % 64) as u64);
            let th = node as f64 * std::f64::consts::TAU / 64.0;
            let rad = 0.3 + 0.01 * (id % 97) as f64 + 0.02 * (3.0 * th + id as f64).sin();
            let (cx, cy) = ((id % 128) as f64, (id / 128) as f64);
            b.u64s(0).push(id);
            b.u64s(1).push(node);
            b.f64s(2).push(cx + rad * th.cos());
            b.f64s(3).push(cy + rad * th.sin());
        }
        b
    }

    /// Sizes and speeds of `final_polygons` (4Mi rows) per layout, written twice and read
    /// twice: `cargo test --release --lib run::parquet::tests::measure -- --ignored
    /// --nocapture`.
    #[test]
    #[ignore]
    fn measure_final_polygons() {
        let dir = tempfile::tempdir_in(env!("CARGO_MANIFEST_DIR")).unwrap();
        let n = 4 << 20;
        let b = polygons(n);
        let raw = (n * 32) as f64 / 1e6;
        let mut layouts = vec![
            (
                "uncompressed, defaults",
                Layout {
                    compression: Compression::UNCOMPRESSED,
                    float_encoding: None,
                    int_encoding: None,
                    ..Layout::default()
                },
            ),
            (
                "uncompressed, floats BSS",
                Layout {
                    compression: Compression::UNCOMPRESSED,
                    ..Layout::default()
                },
            ),
            (
                "snappy, defaults",
                Layout {
                    float_encoding: None,
                    int_encoding: None,
                    ..Layout::default()
                },
            ),
            (
                "snappy, floats plain",
                Layout {
                    float_encoding: Some(Encoding::PLAIN),
                    ..Layout::default()
                },
            ),
            (
                "snappy, floats BSS, ints dictionary",
                Layout {
                    int_encoding: None,
                    ..Layout::default()
                },
            ),
            ("snappy, BSS, ints delta (chosen)", Layout::default()),
        ];
        if std::env::var_os("BGN_PQ_MORE").is_some() {
            layouts.push((
                "lz4, floats BSS",
                Layout {
                    compression: Compression::LZ4_RAW,
                    ..Layout::default()
                },
            ));
            layouts.push((
                "zstd(1), floats BSS",
                Layout {
                    compression: Compression::ZSTD(Default::default()),
                    ..Layout::default()
                },
            ));
            layouts.push((
                "zstd(1), floats plain",
                Layout {
                    compression: Compression::ZSTD(Default::default()),
                    float_encoding: Some(Encoding::PLAIN),
                    ..Layout::default()
                },
            ));
        }
        println!("final_polygons, {n} rows, {raw:.1} MB in memory");
        for (what, layout) in layouts {
            let path = dir.path().join("final_polygons.parquet");
            let mut times = vec![];
            let mut size = 0;
            for _ in 0..2 {
                let t = Instant::now();
                let mut w = ParquetWriter::create_with(&path, &FINAL_POLYGONS, layout).unwrap();
                for a in (0..n).step_by(1 << 16) {
                    // Blocks of 1024 curves, as the runner fills them.
                    let mut blk = Columns::new(&FINAL_POLYGONS, 1 << 16);
                    for c in 0..2 {
                        blk.u64s(c)
                            .extend_from_slice(&u64s(&b, c)[a..(a + (1 << 16)).min(n)]);
                    }
                    for c in 2..4 {
                        blk.f64s(c)
                            .extend_from_slice(&f64s(&b, c)[a..(a + (1 << 16)).min(n)]);
                    }
                    w.write(&blk).unwrap();
                }
                size = w.finish().unwrap().1;
                times.push(t.elapsed().as_secs_f64());
            }
            let mut reads = vec![];
            for _ in 0..2 {
                let t = Instant::now();
                let mut r = ParquetReader::open(&path, &FINAL_POLYGONS).unwrap();
                let mut rows = 0;
                while let Some(blk) = r.next_block(1 << 16).unwrap() {
                    rows += blk.len();
                }
                assert_eq!(rows, n);
                reads.push(t.elapsed().as_secs_f64());
            }
            let f = |t: &Vec<f64>| {
                t.iter()
                    .map(|s| {
                        format!(
                            "{s:.3} s = {:.1} Mrows/s = {:.0} MB/s",
                            n as f64 / s / 1e6,
                            raw / s
                        )
                    })
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            println!(
                "{what:30} {:7.2} MB ({:4.1} B/row, {:.0}% of raw)\n    write: {}\n    read:  {}",
                size as f64 / 1e6,
                size as f64 / n as f64,
                100.0 * size as f64 / 1e6 / raw,
                f(&times),
                f(&reads)
            );
        }
    }

    /// Writes `summary.parquet` (1000 sample rows, nulls included) and
    /// `final_polygons.parquet` (64Ki rows) into `$BGN_PQ_OUT`, to read with other tools
    /// (pyarrow, pandas, duckdb).
    #[test]
    #[ignore]
    fn sample_files() {
        let dir = PathBuf::from(std::env::var_os("BGN_PQ_OUT").expect("BGN_PQ_OUT"));
        for (schema, b) in [
            (&SUMMARY, sample(&SUMMARY, 1000)),
            (&FINAL_POLYGONS, polygons(1 << 16)),
        ] {
            let mut w =
                ParquetWriter::create(&dir.join(format!("{}.parquet", schema.name)), schema)
                    .unwrap();
            w.write(&b).unwrap();
            w.finish().unwrap();
        }
    }

    fn u64s(b: &Columns, c: usize) -> &[u64] {
        match &b.columns[c].values {
            Values::U64(v) => v,
            _ => unreachable!(),
        }
    }

    fn f64s(b: &Columns, c: usize) -> &[f64] {
        match &b.columns[c].values {
            Values::F64(v) => v,
            _ => unreachable!(),
        }
    }
}
