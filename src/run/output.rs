//! The output directory of an ensemble run: its tables written chunk by chunk while the
//! run goes, the plots, the manifest, the saved state of an interrupted run (for
//! `--resume`), and the merge of shard outputs (`bgn merge`).
//!
//! Tables are curve-major (rows sorted by `curve_id`, then time), so chunks of
//! consecutive curves append in order, and the tables of shards merge into exactly the
//! tables of a single run. Every file is written under a temporary name and committed by
//! [`OutDir`] at the end (the old manifest removed first, the new one written last). An
//! interrupted run writes its tables too (finished chunks in full, the interrupted chunk's
//! rows so far, a summary row for every curve) and saves the interrupted chunk's exact
//! state in `resume/`; `--resume` copies the finished curves' rows and goes on from there.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use rayon::prelude::*;

use crate::backend::Backend;
use crate::backend::solver::{Flow, Solver};
use crate::model::real::{Positions, Precision};
use crate::model::shapes::Shape;
use crate::model::state::CurveState;
use crate::model::status::Status;
use crate::run::columns::{
    Cell, Columns, FINAL_POLYGONS, SNAPSHOTS, STATE, Schema, TABLES, TIMESERIES, is_summary,
    summary_schema,
};
use crate::run::csv;
use crate::run::ensemble::{
    self, Chunk, ChunkSize, Outcome, Plan, Progress, RunError, Saved, SavedCurve, SeriesRow, Shard,
    Snapshot, status_label,
};
pub use crate::run::manifest::{Manifest, OrMixed, RunRecord, ShardRecord, TableRecord};
pub use crate::run::outdir::OutDir;
use crate::run::plots::Sample;
use crate::run::sweep::{Format, Outputs, ShapeSpec, StepRule};
pub use crate::run::tables::*;
use crate::run::tables::{format_err, io_err};

/// Rows per block when tables are read, copied or merged.
const BLOCK: usize = 1 << 16;

/// Rows per block of `final_polygons` when a chunk is written (bounds the memory a
/// chunk's largest table needs beside its positions).
const POLYGON_BLOCK: usize = 1 << 20;

/// What the manifest says about how the run went (beside the sweep and the counts).
#[derive(Clone, Debug)]
pub struct RunInfo {
    pub backend: Backend,
    pub adapter: String,
    pub precision: Precision,
    pub positions: Positions,
    /// The sweep file as given, or "built-in default".
    pub sweep_file: String,
    pub format: Format,
    pub outputs: Outputs,
    /// Cuts the shard into chunks.
    pub chunk: ChunkSize,
}

/// What [`run`] did.
#[derive(Debug)]
pub struct Finished {
    pub outcome: Outcome,
    /// Curves per status (`failed: invalid input: ...` counted as one status), of the
    /// whole shard (finished curves of an earlier, resumed part included).
    pub counts: BTreeMap<String, u64>,
    /// The first [`REPORTED_FAILURES`] failed curves this run wrote, with their status
    /// (`failed: ...`), in the order written.
    pub failures: Vec<(u64, String)>,
    pub manifest: Manifest,
    pub files: Vec<PathBuf>,
}

/// How many failed curves [`Finished::failures`] names (the rest are counted).
pub const REPORTED_FAILURES: usize = 5;

/// The table writers of one run (the selected tables, under temporary names), what they
/// wrote, and the plots' sample.
struct Writers {
    format: Format,
    tables: Vec<(&'static Schema, TableWriter)>,
    /// The summary's schema (`SUMMARY`, or `SUMMARY_FLOWS` for a sweep that sets `flow`).
    summary: &'static Schema,
    sample: Option<Sample>,
    counts: BTreeMap<String, u64>,
    failures: Vec<(u64, String)>,
    curves: u64,
}

impl Writers {
    fn create(
        dir: &mut OutDir,
        format: Format,
        outputs: Outputs,
        sweep_curves: usize,
        summary: &'static Schema,
    ) -> Result<Writers, OutputError> {
        let mut tables = Vec::new();
        for schema in TABLES {
            let schema = if is_summary(schema) { summary } else { schema };
            if selected(outputs, schema) {
                let tmp = dir.temporary(&file_name(schema, format))?;
                tables.push((schema, TableWriter::create(&tmp, schema, format)?));
            }
        }
        Ok(Writers {
            format,
            tables,
            summary,
            sample: outputs.plots.then(|| Sample::new(sweep_curves)),
            counts: BTreeMap::new(),
            failures: Vec::new(),
            curves: 0,
        })
    }

    fn writes(&self, schema: &Schema) -> bool {
        self.tables.iter().any(|(s, _)| std::ptr::eq(*s, schema))
    }

    /// Writes a block to its table (if selected), counts the statuses of a summary block
    /// and feeds the plots' sample.
    fn write(&mut self, block: &Columns) -> Result<(), OutputError> {
        self.account(block);
        let Some((_, w)) = self
            .tables
            .iter_mut()
            .find(|(s, _)| std::ptr::eq(*s, block.schema))
        else {
            return Ok(());
        };
        w.write(block)
    }

    /// Writes one chunk's blocks as [`Self::write`] does, but each table on a thread of its
    /// own: the tables are separate files, and a million curves' final polygons take about
    /// as long to encode as all the rest. Each table gets its blocks in order, so the files
    /// are the same bytes.
    fn write_chunk(&mut self, blocks: &[Columns]) -> Result<(), OutputError> {
        for b in blocks {
            self.account(b);
        }
        std::thread::scope(|scope| {
            let running: Vec<_> = self
                .tables
                .iter_mut()
                .filter_map(|(schema, w)| {
                    let mine: Vec<&Columns> = blocks
                        .iter()
                        .filter(|b| std::ptr::eq(b.schema, *schema))
                        .collect();
                    (!mine.is_empty())
                        .then(|| scope.spawn(move || mine.into_iter().try_for_each(|b| w.write(b))))
                })
                .collect();
            running.into_iter().try_for_each(|t| {
                t.join()
                    .unwrap_or_else(|_| Err(OutputError::Merge("a table writer panicked".into())))
            })
        })
    }

    /// The bookkeeping of a block besides its table: a summary block's statuses are
    /// counted, a block of a table that is written feeds the plots' sample.
    fn account(&mut self, block: &Columns) {
        if is_summary(block.schema) {
            let col = block.schema.index("status").unwrap_or(0);
            let id_col = block.schema.index("curve_id").unwrap_or(0);
            for r in 0..block.len() {
                let Cell::Text(label) = block.cell(col, r) else {
                    continue;
                };
                if label.starts_with("failed") && self.failures.len() < REPORTED_FAILURES {
                    let id = match block.cell(id_col, r) {
                        Cell::U64(id) => id,
                        _ => 0,
                    };
                    self.failures.push((id, label.to_string()));
                }
                let label = if label.starts_with("failed: invalid input") {
                    "failed: invalid input"
                } else {
                    label
                };
                *self.counts.entry(label.to_string()).or_insert(0) += 1;
            }
            self.curves += block.len() as u64;
        }
        if self.writes(block.schema)
            && let Some(s) = self.sample.as_mut()
        {
            s.feed(block);
        }
    }

    /// Completes every table file; returns their records by file name.
    fn finish(self) -> Result<(BTreeMap<String, TableRecord>, Option<Sample>), OutputError> {
        // The footers and the flushes to disk of all tables at once (the final polygons of a
        // million curves are 0.9 GB to sync).
        let format = self.format;
        let finished: Vec<_> = std::thread::scope(|scope| {
            let running: Vec<_> = self
                .tables
                .into_iter()
                .map(|(schema, w)| scope.spawn(move || (schema, w.finish())))
                .collect();
            running.into_iter().map(|t| t.join()).collect()
        });
        let mut records = BTreeMap::new();
        for t in finished {
            let (schema, done) =
                t.map_err(|_| OutputError::Merge("a table writer panicked".into()))?;
            let (rows, bytes) = done?;
            records.insert(file_name(schema, format), TableRecord { bytes, rows });
        }
        Ok((records, self.sample))
    }
}

fn selected(o: Outputs, schema: &Schema) -> bool {
    match schema.name {
        "summary" => o.summary,
        "timeseries" => o.timeseries,
        "final_polygons" => o.final_polygons,
        "snapshots" => o.snapshots,
        _ => false,
    }
}

/// The summary rows of `ids`: `state(i)` gives a curve's state where it has one;
/// `rejected` (by id) the curves whose polygon failed its checks when their chunk was built.
fn summary_block<'a>(
    plan: &Plan,
    ids: &[usize],
    state: impl Fn(usize) -> Option<&'a CurveState>,
    rejected: &[(usize, String)],
    interrupted: bool,
) -> Columns {
    let two_pi = 2.0 * std::f64::consts::PI;
    let schema = plan.summary;
    let flows = !std::ptr::eq(schema, &crate::run::columns::SUMMARY);
    let col = |k: &str| {
        schema
            .index(k)
            .unwrap_or_else(|| unreachable!("column {k}"))
    };
    let mut block = Columns::new(schema, ids.len());
    for &i in ids {
        let c = &plan.curves[i];
        let spec = &c.spec;
        let s = state(i);
        let status = match rejected.binary_search_by_key(&i, |r| r.0) {
            Ok(k) => format!("failed: {}", rejected[k].1),
            Err(_) => status_label(plan, i, s, interrupted),
        };
        let mut cells = vec![Cell::Null; schema.columns.len()];
        cells[col("curve_id")] = Cell::U64(i as u64);
        cells[col("family")] = Cell::U64(spec.family as u64);
        cells[col("name")] = Cell::Text(&spec.name);
        cells[col("shape")] = Cell::Text(spec.shape.kind());
        match &spec.shape {
            ShapeSpec::Smooth { shape, .. } => match *shape {
                Shape::Circle { radius, centre } => {
                    cells[col("radius")] = Cell::F64(radius);
                    cells[col("centre_x")] = Cell::F64(centre[0]);
                    cells[col("centre_y")] = Cell::F64(centre[1]);
                }
                Shape::Ellipse { a, b } => {
                    cells[col("a")] = Cell::F64(a);
                    cells[col("b")] = Cell::F64(b);
                }
                Shape::Flower {
                    radius,
                    amplitude,
                    petals,
                } => {
                    cells[col("radius")] = Cell::F64(radius);
                    cells[col("petals")] = Cell::U64(petals.into());
                    cells[col("amplitude")] = Cell::F64(amplitude);
                }
                Shape::Star {
                    seed,
                    modes,
                    amplitude,
                } => {
                    cells[col("amplitude")] = Cell::F64(amplitude);
                    cells[col("seed")] = Cell::U64(seed);
                    cells[col("modes")] = Cell::U64(modes.into());
                }
            },
            ShapeSpec::File { path, reverse } => {
                cells[col("path")] = Cell::Text(path);
                cells[col("reverse")] = Cell::Bool(*reverse);
            }
        }
        cells[col("nodes")] = Cell::U64(c.nodes as u64);
        if let StepRule::Lambda(l) = spec.step {
            cells[col("lambda")] = Cell::F64(l);
        }
        cells[col("t_end")] = Cell::F64(spec.t_end);
        if let Some(p) = c.params {
            cells[col("tau")] = Cell::F64(p.tau);
            cells[col("steps")] = Cell::U64(p.steps);
        }
        cells[col("status")] = Cell::Text(&status);
        let flow = spec.flow;
        if flows {
            cells[col("flow")] = Cell::Text(flow.name());
            if let Some(f) = flow.forcing() {
                cells[col("forcing")] = Cell::F64(f);
            }
        }
        if let (Some(s), Some(p)) = (s, c.params) {
            let t = s.t(&p);
            cells[col("status_step")] = Cell::U64(s.status_step);
            cells[col("t")] = Cell::F64(t);
            cells[col("area0")] = Cell::F64(s.area0);
            cells[col("area")] = Cell::F64(s.area);
            cells[col("length")] = Cell::F64(s.length);
            cells[col("mesh_ratio")] = Cell::F64(s.mesh_ratio());
            cells[col("max_mesh_ratio")] = Cell::F64(s.max_mesh_ratio);
            cells[col("max_curvature")] = Cell::F64(s.max_curvature);
            if flow.is_mcf() {
                // SPEC §3: dA/dt = -2 pi exactly for the smooth flow.
                cells[col("area_law_error")] = Cell::F64(s.area - (s.area0 - two_pi * t));
            }
            if flows && flow.keeps_area() {
                // SPEC §7: the area-preserving flows keep A(t) = A(0).
                cells[col("area_drift")] = Cell::F64(s.area - s.area0);
            }
            if s.status == Status::Extinct && flow.is_mcf() {
                // The flow removes area at rate 2 pi: what is left vanishes A / 2 pi later.
                cells[col("extinction_time_estimate")] = Cell::F64(t + s.area / two_pi);
                cells[col("a0_over_2pi")] = Cell::F64(s.area0 / two_pi);
            }
        }
        block.push(&cells);
    }
    block
}

/// `timeseries` rows of curves with their series.
fn series_block<'a>(curves: impl Iterator<Item = (usize, &'a [SeriesRow])>) -> Columns {
    let mut b = Columns::new(&TIMESERIES, 0);
    for (id, rows) in curves {
        for r in rows {
            b.u64s(0).push(id as u64);
            for (c, v) in [r.t, r.area, r.length, r.mesh_ratio, r.max_curvature]
                .into_iter()
                .enumerate()
            {
                b.f64s(c + 1).push(v);
            }
        }
    }
    b
}

/// The `(curve_id, polygon)` of every valid curve of a chunk.
fn chunk_polygons(ch: &Chunk) -> Vec<(usize, &[[f64; 2]])> {
    let e = &ch.ensemble;
    ch.valid
        .iter()
        .enumerate()
        .map(|(k, &i)| (i, e.batch.curve(k)))
        .collect()
}

/// `final_polygons` rows of curves with their polygons, in blocks of [`POLYGON_BLOCK`]
/// rows (the last one shorter; a curve may span two blocks). The blocks are built in
/// parallel, each from its own range of rows, and come out in row order: the same blocks
/// as one pass over the curves would make.
fn polygon_blocks(curves: &[(usize, &[[f64; 2]])]) -> Vec<Columns> {
    // `starts[k]`: the first row of curve k.
    let mut starts = Vec::with_capacity(curves.len() + 1);
    let mut rows = 0usize;
    for (_, p) in curves {
        starts.push(rows);
        rows += p.len();
    }
    starts.push(rows);
    (0..rows.div_ceil(POLYGON_BLOCK))
        .into_par_iter()
        .map(|block| {
            let (lo, hi) = (
                block * POLYGON_BLOCK,
                ((block + 1) * POLYGON_BLOCK).min(rows),
            );
            let n = hi - lo;
            let (mut ids, mut nodes) = (Vec::with_capacity(n), Vec::with_capacity(n));
            let (mut xs, mut ys) = (Vec::with_capacity(n), Vec::with_capacity(n));
            // The curve holding row `lo`, then the curves after it up to row `hi`.
            let mut k = starts.partition_point(|&s| s <= lo) - 1;
            let mut row = lo;
            while row < hi {
                let (id, poly) = curves[k];
                let (a, b) = (row - starts[k], (hi - starts[k]).min(poly.len()));
                ids.extend(std::iter::repeat_n(id as u64, b - a));
                nodes.extend((a..b).map(|j| j as u64));
                xs.extend(poly[a..b].iter().map(|p| p[0]));
                ys.extend(poly[a..b].iter().map(|p| p[1]));
                row += b - a;
                k += 1;
            }
            let mut c = Columns::new(&FINAL_POLYGONS, 0);
            *c.u64s(0) = ids;
            *c.u64s(1) = nodes;
            *c.f64s(2) = xs;
            *c.f64s(3) = ys;
            c
        })
        .collect()
}

/// `snapshots` rows of curves with their snapshots.
fn snapshot_block<'a>(curves: impl Iterator<Item = (usize, &'a [Snapshot])>) -> Columns {
    let mut b = Columns::new(&SNAPSHOTS, 0);
    for (id, snaps) in curves {
        for s in snaps {
            for (j, p) in s.points.iter().enumerate() {
                b.u64s(0).push(id as u64);
                b.f64s(1).push(s.t);
                b.u64s(2).push(j as u64);
                b.f64s(3).push(p[0]);
                b.f64s(4).push(p[1]);
            }
        }
    }
    b
}

/// `state` rows (an interrupted chunk's exact states).
fn state_block<'a>(curves: impl Iterator<Item = (usize, &'a CurveState)>) -> Columns {
    let mut b = Columns::new(&STATE, 0);
    for (id, s) in curves {
        b.push(&[
            Cell::U64(id as u64),
            Cell::U64(s.step),
            Cell::Text(s.status.label()),
            Cell::U64(s.status_step),
            Cell::F64(s.area0),
            Cell::F64(s.area),
            Cell::F64(s.length),
            Cell::F64(s.min_edge),
            Cell::F64(s.max_edge),
            Cell::F64(s.max_curvature),
            Cell::F64(s.max_mesh_ratio),
        ]);
    }
    b
}

/// One chunk's rows as blocks, in the order they are written: snapshots first (the plots'
/// sample needs to know the snapshot curves before their summary rows), then summary,
/// timeseries and final polygons; only the tables in `outputs` (and always the summary).
fn chunk_blocks(outputs: Outputs, plan: &Plan, ch: &Chunk) -> Vec<Columns> {
    let e = &ch.ensemble;
    let interrupted = ch.interrupted_at.is_some();
    // The final polygons (most of the rows, built in parallel themselves) beside the other
    // tables.
    let (mut blocks, polygons) = rayon::join(
        || {
            let mut blocks = Vec::new();
            if outputs.snapshots {
                let snaps = ch
                    .valid
                    .iter()
                    .zip(&ch.snapshots)
                    .filter_map(|(&i, s)| s.as_ref().map(|s| (i, s.as_slice())));
                blocks.push(snapshot_block(snaps));
            }
            let index: BTreeMap<usize, usize> =
                ch.valid.iter().enumerate().map(|(k, &i)| (i, k)).collect();
            blocks.push(summary_block(
                plan,
                &ch.ids,
                |i| index.get(&i).map(|&k| &e.states[k]),
                &ch.rejected,
                interrupted,
            ));
            if outputs.timeseries {
                let series = ch
                    .valid
                    .iter()
                    .zip(&ch.series)
                    .map(|(&i, s)| (i, s.as_slice()));
                blocks.push(series_block(series));
            }
            blocks
        },
        || {
            if !outputs.final_polygons {
                return Vec::new();
            }
            polygon_blocks(&chunk_polygons(ch))
        },
    );
    blocks.extend(polygons);
    blocks
}

/// Builds the rows of finished chunks and writes them on a thread of its own while the
/// solver runs the next chunk (row building, formatting and compressing overlap the
/// computation); at most one chunk waits for it, so besides the chunk it works on and the
/// one queued, only the chunk running and the one being built are in memory.
struct Background<'scope> {
    queue: Option<std::sync::mpsc::SyncSender<Chunk>>,
    thread: Option<std::thread::ScopedJoinHandle<'scope, Result<Writers, OutputError>>>,
}

impl<'scope> Background<'scope> {
    fn start<'env>(
        scope: &'scope std::thread::Scope<'scope, 'env>,
        mut w: Writers,
        plan: &'env Plan,
        outputs: Outputs,
    ) -> Background<'scope> {
        let (queue, jobs) = std::sync::mpsc::sync_channel::<Chunk>(1);
        let thread = scope.spawn(move || {
            for ch in jobs {
                let building = std::time::Instant::now();
                let blocks = chunk_blocks(outputs, plan, &ch);
                // The positions go before the rows are written.
                drop(ch);
                let writing = std::time::Instant::now();
                w.write_chunk(&blocks)?;
                log::debug!(
                    "chunk rows: built in {:.2} s, written in {:.2} s",
                    (writing - building).as_secs_f64(),
                    writing.elapsed().as_secs_f64()
                );
            }
            Ok(w)
        });
        Background {
            queue: Some(queue),
            thread: Some(thread),
        }
    }

    /// Queues a chunk; an error of the writer comes back here (or from [`Self::finish`]).
    fn send(&mut self, chunk: Chunk) -> Result<(), OutputError> {
        let sent = self.queue.as_ref().is_some_and(|q| q.send(chunk).is_ok());
        if sent {
            Ok(())
        } else {
            // The writer stopped: its error says why.
            self.finish().map(|_| ())
        }
    }

    /// Waits for every queued block to be written and gives the writers back.
    fn finish(&mut self) -> Result<Writers, OutputError> {
        self.queue = None;
        let thread = self
            .thread
            .take()
            .ok_or_else(|| OutputError::Merge("the table writer already stopped".into()))?;
        thread
            .join()
            .unwrap_or_else(|_| Err(OutputError::Merge("the table writer panicked".into())))
    }
}

impl Drop for Background<'_> {
    fn drop(&mut self) {
        if self.thread.is_some() {
            let _ = self.finish();
        }
    }
}

/// Saves an interrupted chunk's exact state in `resume/` (always CSV: floats round-trip).
fn save_chunk(dir: &mut OutDir, ch: &Chunk) -> Result<(), OutputError> {
    let e = &ch.ensemble;
    let polygons = polygon_blocks(&chunk_polygons(ch));
    let tables = [
        (
            &STATE,
            vec![state_block(
                ch.valid.iter().zip(&e.states).map(|(&i, s)| (i, s)),
            )],
        ),
        (
            &TIMESERIES,
            vec![series_block(
                ch.valid
                    .iter()
                    .zip(&ch.series)
                    .map(|(&i, s)| (i, s.as_slice())),
            )],
        ),
        (
            &SNAPSHOTS,
            vec![snapshot_block(
                ch.valid
                    .iter()
                    .zip(&ch.snapshots)
                    .filter_map(|(&i, s)| s.as_ref().map(|s| (i, s.as_slice()))),
            )],
        ),
        (&FINAL_POLYGONS, polygons),
    ];
    for (schema, blocks) in tables {
        let tmp = dir.temporary(&format!("{RESUME}/{}.csv", schema.name))?;
        let mut w = csv::CsvWriter::create(&tmp, schema)?;
        for b in &blocks {
            w.write(b)?;
        }
        w.finish()?;
    }
    Ok(())
}

/// Copies the rows of curves before `first` from the tables of the interrupted run in
/// `dir` (the finished curves) into the new tables.
fn copy_finished(
    dir: &Path,
    format: Format,
    w: &mut Writers,
    first: usize,
) -> Result<(), OutputError> {
    // Snapshots first, as a chunk is written (the plots' sample).
    for schema in [&SNAPSHOTS, w.summary, &TIMESERIES, &FINAL_POLYGONS] {
        if !is_summary(schema) && !w.writes(schema) {
            continue;
        }
        let path = dir.join(file_name(schema, format));
        let mut r = TableReader::open(&path, schema, format)?;
        while let Some(b) = r.next_block(BLOCK)? {
            let keep = (0..b.len())
                .take_while(|&k| (b.curve_id(k) as usize) < first)
                .count();
            if keep == b.len() {
                w.write(&b)?;
            } else {
                let mut part = Columns::new(schema, keep);
                for k in 0..keep {
                    part.push_from(&b, k);
                }
                w.write(&part)?;
                break;
            }
        }
    }
    Ok(())
}

/// Reads what an interrupted run saved in `dir` (its manifest already read).
pub fn read_saved(dir: &Path, manifest: &Manifest) -> Result<Saved, OutputError> {
    let mpath = dir.join(MANIFEST);
    if manifest.complete {
        return Err(format_err(
            &mpath,
            "this run is complete: there is nothing to resume",
        ));
    }
    let first = manifest.resume_from.ok_or_else(|| {
        format_err(
            &mpath,
            "no `resume_from`: this interrupted run was written by an older bgn (rerun it)",
        )
    })? as usize;
    let checkpoints = manifest
        .checkpoints
        .ok_or_else(|| format_err(&mpath, "no `checkpoints`"))?;
    let rdir = dir.join(RESUME);
    let mut curves: BTreeMap<usize, SavedCurve> = BTreeMap::new();
    if !rdir.join("state.csv").exists() {
        // Stopped between chunks: nothing started is unfinished.
        return Ok(Saved {
            checkpoints,
            first,
            curves,
        });
    }
    let text = |b: &Columns, k: &str, r: usize| match b.get(k, r) {
        Cell::Text(s) => s.to_string(),
        _ => String::new(),
    };
    let u = |b: &Columns, k: &str, r: usize| match b.get(k, r) {
        Cell::U64(x) => x,
        _ => 0,
    };
    let f = |b: &Columns, k: &str, r: usize| match b.get(k, r) {
        Cell::F64(x) => x,
        _ => f64::NAN,
    };
    let spath = rdir.join("state.csv");
    let b = csv::read_all(&spath, &STATE)?;
    for r in 0..b.len() {
        let label = text(&b, "status", r);
        let state = CurveState {
            step: u(&b, "step", r),
            status: Status::from_label(&label)
                .ok_or_else(|| format_err(&spath, format!("bad status `{label}`")))?,
            status_step: u(&b, "status_step", r),
            area0: f(&b, "area0", r),
            area: f(&b, "area", r),
            length: f(&b, "length", r),
            min_edge: f(&b, "min_edge", r),
            max_edge: f(&b, "max_edge", r),
            max_curvature: f(&b, "max_curvature", r),
            max_mesh_ratio: f(&b, "max_mesh_ratio", r),
        };
        curves.insert(
            b.curve_id(r) as usize,
            SavedCurve {
                state,
                polygon: Vec::new(),
                series: Vec::new(),
                snapshots: Vec::new(),
            },
        );
    }
    fn curve<'c>(
        curves: &'c mut BTreeMap<usize, SavedCurve>,
        path: &Path,
        id: u64,
    ) -> Result<&'c mut SavedCurve, OutputError> {
        curves
            .get_mut(&(id as usize))
            .ok_or_else(|| format_err(path, format!("curve {id} is not in the saved state")))
    }
    let path = rdir.join("final_polygons.csv");
    let b = csv::read_all(&path, &FINAL_POLYGONS)?;
    for r in 0..b.len() {
        curve(&mut curves, &path, b.curve_id(r))?
            .polygon
            .push([f(&b, "x", r), f(&b, "y", r)]);
    }
    let path = rdir.join("timeseries.csv");
    let b = csv::read_all(&path, &TIMESERIES)?;
    for r in 0..b.len() {
        curve(&mut curves, &path, b.curve_id(r))?
            .series
            .push(SeriesRow {
                t: f(&b, "t", r),
                area: f(&b, "area", r),
                length: f(&b, "length", r),
                mesh_ratio: f(&b, "mesh_ratio", r),
                max_curvature: f(&b, "max_curvature", r),
            });
    }
    let path = rdir.join("snapshots.csv");
    let b = csv::read_all(&path, &SNAPSHOTS)?;
    for r in 0..b.len() {
        let t = f(&b, "t", r);
        let p = [f(&b, "x", r), f(&b, "y", r)];
        let first_node = u(&b, "node", r) == 0;
        let c = curve(&mut curves, &path, b.curve_id(r))?;
        match c.snapshots.last_mut() {
            Some(s) if s.t == t && !first_node => s.points.push(p),
            _ => c.snapshots.push(Snapshot { t, points: vec![p] }),
        }
    }
    Ok(Saved {
        checkpoints,
        first,
        curves,
    })
}

/// Reads `manifest.json` of an output directory.
pub fn read_manifest(dir: &Path) -> Result<Manifest, OutputError> {
    Manifest::read(dir)
}

/// Every table and plot name either format may leave in a directory, and `resume/`.
fn known_outputs() -> Vec<String> {
    let mut v: Vec<String> = [Format::Csv, Format::Parquet]
        .into_iter()
        .flat_map(|f| TABLES.iter().map(move |s| file_name(s, f)))
        .collect();
    v.extend(
        [
            "plots/snapshots.svg",
            "plots/area.svg",
            "plots/area_law_error.svg",
            "plots/mesh_ratio.svg",
            "state.csv",
        ]
        .map(String::from),
    );
    v
}

/// Runs one shard of a plan into the locked directory `dir`, writing its tables chunk by
/// chunk, and commits the outputs. `earlier` is the manifest of the interrupted run that
/// `saved` continues (its finished curves' rows are copied from its tables).
#[allow(clippy::too_many_arguments)]
pub fn run(
    dir: &mut OutDir,
    solver: &mut Solver,
    plan: &Plan,
    shard: Shard,
    resume: Option<(Manifest, Saved)>,
    info: &RunInfo,
    started: std::time::Instant,
    observe: &mut dyn FnMut(&Progress) -> Flow,
) -> Result<Finished, RunError> {
    let mut w = Writers::create(dir, info.format, info.outputs, plan.len(), plan.summary)?;
    let (earlier, saved) = match resume {
        Some((m, s)) => (Some(m), Some(s)),
        None => (None, None),
    };
    // Node-steps of the finished curves an earlier part ran (the earlier total less the
    // interrupted chunk's, which this run counts again from t = 0).
    let mut earlier_steps = 0u64;
    if let (Some(m), Some(s)) = (&earlier, &saved) {
        copy_finished(dir.path(), m.format(), &mut w, s.first)?;
        let partial: u64 = s
            .curves
            .values()
            .map(|c| c.state.step * c.polygon.len() as u64)
            .sum();
        earlier_steps = m.node_steps.saturating_sub(partial);
    }
    let mut saved_chunk = false;
    let (outcome, mut w) = std::thread::scope(|scope| -> Result<_, RunError> {
        let mut background = Background::start(scope, w, plan, info.outputs);
        let dir_ref = &mut *dir;
        let saved_ref = &mut saved_chunk;
        let bg = &mut background;
        let mut write = |ch: Chunk| -> Result<(), RunError> {
            if ch.interrupted_at.is_some() {
                save_chunk(dir_ref, &ch)?;
                *saved_ref = true;
            }
            let waiting = std::time::Instant::now();
            bg.send(ch)?;
            log::debug!(
                "chunk handed to the writer after {:.2} s waiting for it",
                waiting.elapsed().as_secs_f64()
            );
            Ok(())
        };
        let outcome = ensemble::run(solver, plan, shard, info.chunk, saved, observe, &mut write);
        let finishing = std::time::Instant::now();
        // The run's error first: the writer's, if it stopped first, is in it.
        let w = background.finish();
        log::debug!(
            "writer drained {:.2} s after the last chunk",
            finishing.elapsed().as_secs_f64()
        );
        Ok((outcome?, w?))
    })?;
    if !outcome.pending.is_empty() {
        w.write(&summary_block(plan, &outcome.pending, |_| None, &[], true))?;
    }
    let counts = w.counts.clone();
    let failures = std::mem::take(&mut w.failures);
    let curves = w.curves;
    let syncing = std::time::Instant::now();
    let (tables, sample) = w.finish()?;
    log::debug!(
        "tables finished and synced in {:.2} s",
        syncing.elapsed().as_secs_f64()
    );
    let drawing = std::time::Instant::now();
    if let Some(sample) = sample {
        for (name, svg) in sample
            .draw()
            .map_err(|e| format_err(&dir.path().join("plots"), e))?
        {
            dir.write(name, svg.as_bytes())?;
        }
    }
    log::debug!("plots drawn in {:.2} s", drawing.elapsed().as_secs_f64());
    let interrupted = outcome.interrupted_at.is_some();
    let resume_from = outcome.resume_from.map(|i| i as u64);
    let r = &outcome.report;
    let mut runs = earlier
        .as_ref()
        .and_then(|m| m.runs.clone())
        .unwrap_or_default();
    runs.push(RunRecord {
        interrupted_at: outcome.interrupted_at,
        node_steps: r.node_steps,
        node_steps_per_s: r.node_steps_per_s(),
        solver_wall_s: r.wall.as_secs_f64(),
        wall_s: started.elapsed().as_secs_f64(),
    });
    // The sweep as run: its own settings with the defaults, and the backend, precision,
    // format and outputs that actually ran (flags and defaults included).
    let mut sweep = plan.sweep.record();
    sweep.backend = Some(info.backend);
    sweep.precision = Some(info.precision);
    sweep.positions = Some(info.positions);
    sweep.format = Some(info.format);
    let manifest = Manifest {
        adapter: info.adapter.clone(),
        backend: OrMixed::One(info.backend),
        checkpoints: Some(outcome.checkpoints),
        complete: !interrupted,
        counts: counts.clone(),
        curves,
        format: Some(info.format),
        interrupted_at: outcome.interrupted_at,
        merged_from: None,
        node_steps: earlier_steps + outcome.node_steps,
        node_steps_per_s: r.node_steps_per_s(),
        outputs: Some(info.outputs.names().iter().map(|s| s.to_string()).collect()),
        precision: info.precision,
        positions: Some(info.positions),
        program: crate::run::manifest::PROGRAM.to_string(),
        resume_from,
        runs: Some(runs),
        shard: outcome.shard,
        sweep,
        sweep_curves: plan.len() as u64,
        sweep_dir: plan.base_dir.display().to_string(),
        sweep_file: info.sweep_file.clone(),
        sweep_toml: plan.sweep.source.clone(),
        tables,
        version: env!("CARGO_PKG_VERSION").to_string(),
        wall_s: started.elapsed().as_secs_f64(),
    };
    let text = manifest.to_text(dir.path())?;
    let mut stale: Vec<String> = known_outputs();
    if !saved_chunk {
        // Complete, or stopped between chunks: an older saved chunk must not stay.
        stale.push(RESUME.to_string());
    }
    let stale: Vec<&str> = stale.iter().map(String::as_str).collect();
    let committing = std::time::Instant::now();
    let files = dir.commit(&stale, &text)?;
    log::debug!("committed in {:.2} s", committing.elapsed().as_secs_f64());
    Ok(Finished {
        outcome,
        counts,
        failures,
        manifest,
        files,
    })
}

/// Checks that the manifests of `dirs` are complete shards of one run, all of them once.
fn check_shards(dirs: &[PathBuf], manifests: &[Manifest]) -> Result<(), OutputError> {
    let first = &manifests[0];
    let mut seen = BTreeMap::new();
    for (d, m) in dirs.iter().zip(manifests) {
        if !m.complete {
            return Err(OutputError::Merge(format!(
                "{} is not a complete run (resume it first with --resume)",
                d.display()
            )));
        }
        let differs = if m.sweep_toml != first.sweep_toml {
            Some("sweep_toml")
        } else if m.precision != first.precision {
            Some("precision")
        } else if m.positions != first.positions {
            Some("positions")
        } else if m.format() != first.format() {
            Some("format")
        } else if m.outputs != first.outputs {
            Some("outputs")
        } else {
            None
        };
        if let Some(key) = differs {
            return Err(OutputError::Merge(format!(
                "{} and {} come from different runs (`{key}` differs)",
                dirs[0].display(),
                d.display()
            )));
        }
        let shard = m.shard;
        if let Some(other) = seen.insert(shard.index, (shard.count, d.clone())) {
            return Err(OutputError::Merge(format!(
                "{} and {} are both shard {}",
                other.1.display(),
                d.display(),
                shard
            )));
        }
    }
    let count = seen.values().next().map_or(0, |v| v.0);
    if seen.values().any(|v| v.0 != count) || seen.len() != count {
        let have: Vec<String> = seen.iter().map(|(k, v)| format!("{k}/{}", v.0)).collect();
        return Err(OutputError::Merge(format!(
            "the shards do not make up a whole sweep: have {}, need 1/{count} .. {count}/{count}",
            have.join(", ")
        )));
    }
    Ok(())
}

/// What a shard's summary says of one curve, to check its other tables' rows against.
#[derive(Clone, Copy, Debug)]
struct Facts {
    shard: usize,
    nodes: u64,
    /// The time the curve stopped at (`None` for a curve that never ran).
    t: Option<f64>,
}

/// A shard's table being merged: its reader and the block it is in.
struct Cursor {
    reader: TableReader,
    block: Option<Columns>,
    row: usize,
    rows: u64,
    last_id: Option<u64>,
}

impl Cursor {
    fn open(path: &Path, schema: &'static Schema, format: Format) -> Result<Cursor, OutputError> {
        let mut c = Cursor {
            reader: TableReader::open(path, schema, format)?,
            block: None,
            row: 0,
            rows: 0,
            last_id: None,
        };
        c.fill()?;
        Ok(c)
    }

    /// Loads the next block once the current one is used up.
    fn fill(&mut self) -> Result<(), OutputError> {
        if self.block.as_ref().is_none_or(|b| self.row >= b.len()) {
            self.block = self.reader.next_block(BLOCK)?;
            self.row = 0;
        }
        Ok(())
    }

    fn id(&self) -> Option<u64> {
        self.block.as_ref().map(|b| b.curve_id(self.row))
    }
}

/// Checks one curve's rows of `timeseries` or `final_polygons` against its summary row.
fn check_curve(
    path: &Path,
    schema: &Schema,
    id: u64,
    facts: Facts,
    rows: &Columns,
) -> Result<(), OutputError> {
    let bad = |why: String| Err(format_err(path, format!("curve {id}: {why}")));
    match schema.name {
        "timeseries" => {
            let Some(t_end) = facts.t else {
                return bad("has time-series rows but never ran (summary)".into());
            };
            let t = |r: usize| match rows.get("t", r) {
                Cell::F64(t) => t,
                _ => f64::NAN,
            };
            let (first, last) = (t(0), t(rows.len() - 1));
            if first != 0.0 || last.to_bits() != t_end.to_bits() {
                return bad(format!(
                    "time series runs from t = {first} to {last}; the summary says 0 to {t_end}"
                ));
            }
        }
        "final_polygons" => {
            if facts.t.is_none() || rows.len() as u64 != facts.nodes {
                return bad(format!(
                    "{} polygon rows; the summary gives {} nodes{}",
                    rows.len(),
                    facts.nodes,
                    if facts.t.is_none() { " and no run" } else { "" }
                ));
            }
            for r in 0..rows.len() {
                if rows.get("node", r) != Cell::U64(r as u64) {
                    return bad(format!("polygon row {r} is not node {r}"));
                }
            }
        }
        _ => {}
    }
    Ok(())
}

/// Merges one table of every shard into `w` by `curve_id`, checking every shard's rows:
/// sorted, parseable, of curves of its own summary, as many as its manifest says, and
/// (through [`check_curve`]) consistent with its summary.
fn merge_table(
    dirs: &[PathBuf],
    manifests: &[Manifest],
    schema: &'static Schema,
    facts: &mut BTreeMap<u64, Facts>,
    snapshot_curves: &mut Vec<(u64, usize)>,
    w: &mut Writers,
) -> Result<(), OutputError> {
    let format = manifests[0].format();
    let name = file_name(schema, format);
    let paths: Vec<PathBuf> = dirs.iter().map(|d| d.join(&name)).collect();
    let mut cursors: Vec<Cursor> = paths
        .iter()
        .map(|p| Cursor::open(p, schema, format))
        .collect::<Result<_, _>>()?;
    let summary = is_summary(schema);
    let mut curves_seen = vec![0u64; dirs.len()];
    let mut out = Columns::new(schema, BLOCK);
    let mut group = Columns::new(schema, 0);
    // The shard whose next curve comes first, until every shard is read.
    while let Some((k, id)) = cursors
        .iter()
        .enumerate()
        .filter_map(|(k, c)| c.id().map(|id| (k, id)))
        .min_by_key(|&(_, id)| id)
    {
        let c = &mut cursors[k];
        if c.last_id.is_some_and(|l| l >= id) {
            return Err(format_err(
                &paths[k],
                format!(
                    "curve {id} comes after curve {:?}: rows are not sorted by curve",
                    c.last_id.unwrap_or(0)
                ),
            ));
        }
        c.last_id = Some(id);
        curves_seen[k] += 1;
        // Every row of this curve (a curve may span blocks).
        group = Columns::new(schema, group.len());
        while c.id() == Some(id) {
            let b = c.block.as_ref().unwrap_or_else(|| unreachable!());
            group.push_from(b, c.row);
            c.row += 1;
            c.rows += 1;
            c.fill()?;
        }
        if summary {
            if group.len() != 1 {
                return Err(format_err(
                    &paths[k],
                    format!("curve {id} has {} summary rows", group.len()),
                ));
            }
            let nodes = match group.get("nodes", 0) {
                Cell::U64(n) => n,
                _ => 0,
            };
            let t = match group.get("t", 0) {
                Cell::F64(t) => Some(t),
                _ => None,
            };
            if let Some(f) = facts.insert(id, Facts { shard: k, nodes, t }) {
                return Err(OutputError::Merge(format!(
                    "curve {id} is in two shards: {} and {}",
                    dirs[f.shard].display(),
                    dirs[k].display()
                )));
            }
        } else if std::ptr::eq(schema, &SNAPSHOTS) {
            snapshot_curves.push((id, k));
        } else {
            let f = facts.get(&id).filter(|f| f.shard == k).ok_or_else(|| {
                format_err(
                    &paths[k],
                    format!("curve {id} is not in the summary of this shard"),
                )
            })?;
            check_curve(&paths[k], schema, id, *f, &group)?;
        }
        for r in 0..group.len() {
            out.push_from(&group, r);
        }
        if out.len() >= BLOCK {
            w.write(&out)?;
            out = Columns::new(schema, BLOCK);
        }
    }
    if !out.is_empty() {
        w.write(&out)?;
    }
    // Row counts against the manifests (a table cut at a line end reads cleanly).
    for ((c, m), p) in cursors.iter().zip(manifests).zip(&paths) {
        if let Some(rec) = m.tables.get(&name)
            && rec.rows != c.rows
        {
            return Err(format_err(
                p,
                format!(
                    "{} rows, its manifest says {} (cut short or changed after the run)",
                    c.rows, rec.rows
                ),
            ));
        }
    }
    if matches!(schema.name, "timeseries" | "final_polygons") {
        for (k, p) in paths.iter().enumerate() {
            let ran = facts
                .values()
                .filter(|f| f.shard == k && f.t.is_some())
                .count() as u64;
            if curves_seen[k] != ran {
                return Err(format_err(
                    p,
                    format!(
                        "rows of {} curves; the summary has {ran} curves that ran",
                        curves_seen[k]
                    ),
                ));
            }
        }
    }
    if summary {
        for (k, m) in manifests.iter().enumerate() {
            let n = facts.values().filter(|f| f.shard == k).count() as u64;
            if n != m.curves {
                return Err(format_err(
                    &paths[k],
                    format!("{n} curves, its manifest says {}", m.curves),
                ));
            }
        }
    }
    Ok(())
}

/// Merges the outputs of the shards of one sweep into the locked directory `out`, every
/// shard's tables checked against its manifest on the way (sizes, row counts, every value
/// parsed, every curve's rows against its summary row): the tables come out identical to
/// those of a single run (rows by `curve_id`), the plots are drawn from them, and the
/// manifest adds up the counts and lists the shards.
pub fn merge(dirs: &[PathBuf], out: &mut OutDir) -> Result<Vec<PathBuf>, OutputError> {
    if dirs.is_empty() {
        return Err(OutputError::Merge(
            "give the output directories of the shards".into(),
        ));
    }
    let manifests: Vec<Manifest> = dirs
        .iter()
        .map(|d| read_manifest(d))
        .collect::<Result<_, _>>()?;
    check_shards(dirs, &manifests)?;
    let first = &manifests[0];
    let format = first.format();
    // Sizes first: a shard whose files changed after its manifest was written is refused
    // before anything is read.
    for (d, m) in dirs.iter().zip(&manifests) {
        for (name, rec) in &m.tables {
            let p = d.join(name);
            let len = fs::metadata(&p).map_err(io_err(&p))?.len();
            if len != rec.bytes {
                return Err(format_err(
                    &p,
                    format!(
                        "{len} bytes, its manifest says {} (cut short or changed after the run)",
                        rec.bytes
                    ),
                ));
            }
        }
    }
    let outputs = match &first.outputs {
        Some(names) => Outputs::from_names(names.iter().map(String::as_str))
            .map_err(|e| format_err(&dirs[0].join(MANIFEST), e))?,
        None => Outputs::default(),
    };
    // Shards of one sweep (checked above): the sweep says which summary schema they have.
    let summary = summary_schema(first.sweep.sets_flow());
    let mut w = Writers::create(out, format, outputs, first.sweep_curves as usize, summary)?;
    let mut facts = BTreeMap::new();
    // Snapshots first, as a run writes its chunks (the plots' sample learns the snapshot
    // curves before their summary rows); their curves are checked against the summaries
    // once those are read. Then the summary, against which the other tables are checked.
    let mut snapshot_curves = Vec::new();
    for schema in [&SNAPSHOTS, summary, &TIMESERIES, &FINAL_POLYGONS] {
        if !selected(outputs, schema) {
            continue;
        }
        merge_table(
            dirs,
            &manifests,
            schema,
            &mut facts,
            &mut snapshot_curves,
            &mut w,
        )?;
        if is_summary(schema) {
            for &(id, k) in &snapshot_curves {
                if facts.get(&id).is_none_or(|f| f.shard != k) {
                    let p = dirs[k].join(file_name(&SNAPSHOTS, format));
                    return Err(format_err(
                        &p,
                        format!("curve {id} is not in the summary of this shard"),
                    ));
                }
            }
        }
    }
    let counts = w.counts.clone();
    let mut expected: BTreeMap<String, u64> = BTreeMap::new();
    for m in &manifests {
        for (k, v) in &m.counts {
            *expected.entry(k.clone()).or_insert(0) += v;
        }
    }
    if counts != expected {
        return Err(OutputError::Merge(format!(
            "the shards' summaries count {counts:?}, their manifests {expected:?}"
        )));
    }
    let curves = w.curves;
    let (tables, sample) = w.finish()?;
    if let Some(sample) = sample {
        for (name, svg) in sample
            .draw()
            .map_err(|e| format_err(&out.path().join("plots"), e))?
        {
            out.write(name, svg.as_bytes())?;
        }
    }
    let node_steps: u64 = manifests.iter().map(|m| m.node_steps).sum();
    let wall = manifests.iter().map(|m| m.wall_s).fold(0.0, f64::max);
    let adapter = if manifests.iter().all(|m| m.adapter == manifests[0].adapter) {
        manifests[0].adapter.clone()
    } else {
        OrMixed::<String>::MIXED.to_string()
    };
    let shards = dirs
        .iter()
        .zip(&manifests)
        .map(|(d, m)| ShardRecord {
            adapter: m.adapter.clone(),
            backend: m.backend.clone(),
            curves: m.curves,
            dir: d.display().to_string(),
            node_steps: m.node_steps,
            node_steps_per_s: m.node_steps_per_s,
            shard: m.shard,
            wall_s: m.wall_s,
        })
        .collect();
    let manifest = Manifest {
        adapter,
        backend: OrMixed::common(manifests.iter().map(|m| &m.backend)),
        checkpoints: None,
        complete: true,
        counts,
        curves,
        format: first.format,
        interrupted_at: None,
        merged_from: Some(shards),
        node_steps,
        node_steps_per_s: node_steps as f64 / wall.max(1e-12),
        outputs: first.outputs.clone(),
        precision: first.precision,
        positions: first.positions,
        program: crate::run::manifest::PROGRAM.to_string(),
        resume_from: None,
        runs: None,
        shard: Shard::WHOLE,
        sweep: first.sweep.clone(),
        sweep_curves: first.sweep_curves,
        sweep_dir: first.sweep_dir.clone(),
        sweep_file: first.sweep_file.clone(),
        sweep_toml: first.sweep_toml.clone(),
        tables,
        version: env!("CARGO_PKG_VERSION").to_string(),
        wall_s: wall,
    };
    let text = manifest.to_text(out.path())?;
    let mut stale = known_outputs();
    stale.push(RESUME.to_string());
    let stale: Vec<&str> = stale.iter().map(String::as_str).collect();
    out.commit(&stale, &text)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Blocks built in parallel from row ranges hold every row once, in order, in blocks of
    /// exactly POLYGON_BLOCK rows but the last, also where a curve spans two blocks and
    /// where curves are of different sizes.
    #[test]
    fn polygon_blocks_cut_rows_in_order() {
        let sizes = [1000usize, 3, 77, 1 << 17, 5000];
        let polys: Vec<Vec<[f64; 2]>> = (0..100)
            .map(|k| {
                let n = sizes[k % sizes.len()];
                (0..n).map(|j| [k as f64, j as f64 + 0.5]).collect()
            })
            .collect();
        let curves: Vec<(usize, &[[f64; 2]])> = polys
            .iter()
            .enumerate()
            .map(|(k, p)| (10 * k + 1, p.as_slice()))
            .collect();
        let total: usize = polys.iter().map(Vec::len).sum();
        let blocks = polygon_blocks(&curves);
        assert_eq!(blocks.len(), total.div_ceil(POLYGON_BLOCK));
        let mut expected = curves
            .iter()
            .flat_map(|&(id, p)| p.iter().enumerate().map(move |(j, q)| (id, j, *q)));
        for (b, block) in blocks.iter().enumerate() {
            let want = POLYGON_BLOCK.min(total - b * POLYGON_BLOCK);
            assert_eq!(block.len(), want, "block {b}");
            for r in 0..block.len() {
                let (id, j, q) = expected.next().expect("no more rows than curves have");
                assert_eq!(block.curve_id(r), id as u64);
                assert!(matches!(block.cell(1, r), Cell::U64(n) if n == j as u64));
                assert!(matches!(block.cell(2, r), Cell::F64(x) if x == q[0]));
                assert!(matches!(block.cell(3, r), Cell::F64(y) if y == q[1]));
            }
        }
        assert!(expected.next().is_none(), "every row is written");
    }
}
