//! The ensemble runner: an expanded sweep becomes a [`Plan`] (one initial polygon, time
//! step and step count per curve), a [`Shard`] of it is cut into chunks of consecutive
//! curves, and [`run`] advances chunk after chunk through the [`Solver`] API, handing each
//! finished chunk (its final states and polygons, a time series per curve at every output
//! time, snapshots of a few curves for the plots) to the caller, which writes it and lets
//! it go; the next chunk is built while one runs. Memory is bounded by a few chunks (the
//! one built, the one run, and what the caller still holds), whatever the number of
//! curves or output times.
//!
//! The runner never writes files (that is `output`) and never decides how progress is
//! shown or when to stop (the caller's observer does). Results depend only on the sweep,
//! the backend and the precision: not on sharding or chunking, nor on interruption and
//! resumption (the engines keep no state besides positions and `CurveState`, both saved
//! exactly, and every curve is computed on its own).

use std::cmp::Reverse;
use std::collections::{BTreeMap, BinaryHeap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use rayon::prelude::*;

use crate::backend::solver::{Checkpoint, Flow, Report, RunConfig, Solver};
use crate::model::curve::{Batch, reverse_orientation, validate_polygon, validate_star_shaped};
use crate::model::state::{CurveParams, CurveState, Ensemble};
use crate::model::status::Status;
use crate::run::sweep::{CurveSpec, ShapeSpec, Sweep};
use crate::run::tables::OutputError;

/// Errors of the runner.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("invalid shard `{0}`: expected K/N with 1 <= K <= N (e.g. --shard 3/8)")]
    Shard(String),
    #[error("cannot resume: {0}")]
    Resume(String),
    #[error(transparent)]
    Solver(#[from] crate::model::error::Error),
    #[error(transparent)]
    Output(#[from] OutputError),
}

/// One curve of a plan.
#[derive(Clone, Debug, PartialEq)]
pub struct Planned {
    pub spec: CurveSpec,
    /// Node count `J` (of the file polygon for file curves; 0 if it cannot be read).
    pub nodes: usize,
    /// Time step and step count (`None` when `J` is too small to give a time step).
    pub params: Option<CurveParams>,
    /// Why the curve cannot run (`invalid input: ...`), or `None` for a valid polygon.
    pub invalid: Option<String>,
}

impl Planned {
    /// Estimated cost in node-steps (SPEC §6): `J * steps`; 0 for an invalid curve.
    pub fn cost(&self) -> u64 {
        match (&self.invalid, self.params) {
            (None, Some(p)) => self.nodes as u64 * p.steps,
            _ => 0,
        }
    }

    pub fn is_valid(&self) -> bool {
        self.invalid.is_none() && self.params.is_some()
    }
}

/// Every curve of a sweep, ready to run.
#[derive(Clone, Debug)]
pub struct Plan {
    pub sweep: Sweep,
    /// Directory that file curves' paths are relative to.
    pub base_dir: PathBuf,
    /// Indexed by `curve_id`.
    pub curves: Vec<Planned>,
    /// The schema of its `summary` table: `SUMMARY`, or `SUMMARY_FLOWS` when some family
    /// sets `flow` or `forcing` (see [`Sweep::sets_flow`]).
    pub summary: &'static crate::run::columns::Schema,
    /// The polygons of the file curves, each file read once (smooth shapes are sampled
    /// again when their chunk is built, so a plan holds no positions).
    files: FilePolygons,
}

/// The polygon of every file a sweep names, or why it cannot be read, by path.
type FilePolygons = HashMap<String, Result<Arc<Vec<[f64; 2]>>, String>>;

impl Plan {
    /// Samples every smooth curve, reads every file curve (each file once) and checks each
    /// initial polygon, in parallel. A curve that fails its checks is kept, with its
    /// reason: it is reported as `failed: invalid input: ...` and never run, and the other
    /// curves go on.
    pub fn new(sweep: Sweep, base_dir: &Path) -> Plan {
        let started = std::time::Instant::now();
        let specs = sweep.expand();
        let expanded = started.elapsed();
        let mut files = FilePolygons::new();
        for spec in &specs {
            if let ShapeSpec::File { path, .. } = &spec.shape {
                files.entry(path.clone()).or_insert_with(|| {
                    crate::model::shapes::read_polygon_csv(&base_dir.join(path))
                        .map(Arc::new)
                        .map_err(|e| e.to_string())
                });
            }
        }
        let curves: Vec<Planned> = specs
            .into_par_iter()
            .map(|spec| {
                // A smooth shape is a polar curve r(theta) > 0 (the sweep's constraints)
                // sampled at increasing angles 2 pi j / J with J >= 3: a star-shaped
                // polygon, so simple and counterclockwise. What rounding can still break
                // is checked once, when its chunk is built (`validate_star_shaped`:
                // sampling is most of the cost of a plan of a million curves); a file
                // polygon is checked here, in full.
                let (nodes, invalid) = match &spec.shape {
                    ShapeSpec::Smooth { nodes, .. } => (*nodes, None),
                    ShapeSpec::File { .. } => {
                        let polygon = initial_polygon(&spec.shape, &files);
                        let nodes = polygon.as_ref().map_or(0, Vec::len);
                        let invalid = polygon
                            .and_then(|p| check(&p))
                            .err()
                            .map(|e| format!("invalid input: {e}"));
                        (nodes, invalid)
                    }
                };
                let params = if nodes == 0 {
                    None
                } else {
                    CurveParams::new(spec.step.tau(nodes), spec.t_end)
                        .ok()
                        .map(|p| p.with_flow(spec.flow))
                };
                Planned {
                    spec,
                    nodes,
                    params,
                    invalid,
                }
            })
            .collect();
        log::debug!(
            "plan: {} curves expanded in {:.2} s, checked in {:.2} s",
            curves.len(),
            expanded.as_secs_f64(),
            (started.elapsed() - expanded).as_secs_f64()
        );
        Plan {
            summary: crate::run::columns::summary_schema(sweep.sets_flow()),
            sweep,
            base_dir: base_dir.to_path_buf(),
            curves,
            files,
        }
    }

    /// The initial polygon of curve `id` (as checked by [`Plan::new`]).
    pub fn polygon(&self, id: usize) -> Result<Vec<[f64; 2]>, String> {
        initial_polygon(&self.curves[id].spec.shape, &self.files)
    }

    pub fn len(&self) -> usize {
        self.curves.len()
    }

    pub fn is_empty(&self) -> bool {
        self.curves.is_empty()
    }

    /// The curve ids of one shard, ascending.
    ///
    /// Balanced by estimated cost `J * steps` with the longest-processing-time rule:
    /// curves in decreasing cost (ties by id) each go to the shard with the least cost so
    /// far (ties by shard index). It depends only on the sweep, so every shard computes
    /// the same split, and it keeps the largest shard within one curve's cost of the mean.
    pub fn shard_ids(&self, shard: Shard) -> Vec<usize> {
        if shard.count == 1 {
            return (0..self.len()).collect();
        }
        let mut order: Vec<usize> = (0..self.len()).collect();
        order.sort_by_key(|&i| (Reverse(self.curves[i].cost()), i));
        let mut heap: BinaryHeap<Reverse<(u64, usize)>> =
            (0..shard.count).map(|k| Reverse((0, k))).collect();
        let mut mine = Vec::new();
        for i in order {
            let Some(Reverse((load, k))) = heap.pop() else {
                break;
            };
            if k + 1 == shard.index {
                mine.push(i);
            }
            heap.push(Reverse((load + self.curves[i].cost(), k)));
        }
        mine.sort_unstable();
        mine
    }

    /// A handful of curves across the sweep whose snapshots are plotted: about six,
    /// spread evenly over the valid curves of every family.
    pub fn snapshot_ids(&self) -> Vec<usize> {
        let families = self.sweep.families.len().max(1);
        let per_family = 6usize.div_ceil(families).max(1);
        let mut ids = Vec::new();
        for f in 0..self.sweep.families.len() {
            let valid: Vec<usize> = (0..self.len())
                .filter(|&i| self.curves[i].spec.family == f && self.curves[i].is_valid())
                .collect();
            let n = valid.len();
            let m = per_family.min(n);
            for k in 0..m {
                // Evenly spread, shifted by k so that the fastest-varying key varies too.
                let pos = ((2 * k + 1) * n / (2 * m) + k).min(n - 1);
                ids.push(valid[pos]);
            }
        }
        ids.truncate(12);
        ids.sort_unstable();
        ids.dedup();
        ids
    }

    /// Planned node-steps of some curves.
    pub fn work(&self, ids: &[usize]) -> u64 {
        ids.iter().map(|&i| self.curves[i].cost()).sum()
    }
}

/// The checks of an initial polygon (`validate_polygon`), as the outputs word them.
fn check(p: &[[f64; 2]]) -> Result<(), String> {
    validate_polygon(p).map_err(|e| format!("polygon {e}"))
}

/// A curve's initial polygon: a smooth shape sampled, or a file's polygon (reversed if
/// asked).
fn initial_polygon(shape: &ShapeSpec, files: &FilePolygons) -> Result<Vec<[f64; 2]>, String> {
    match shape {
        ShapeSpec::Smooth { shape, nodes } => Ok(shape.sample(*nodes)),
        ShapeSpec::File { path, reverse } => {
            let read = files
                .get(path)
                .cloned()
                .unwrap_or_else(|| Err(format!("{path}: not read")))?;
            let mut p = read.as_ref().clone();
            if *reverse {
                reverse_orientation(&mut p);
            }
            Ok(p)
        }
    }
}

/// The `K`-th of `N` slices of a sweep (1-based, as `--shard K/N`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// The whole sweep.
    pub const WHOLE: Shard = Shard { index: 1, count: 1 };
}

impl std::str::FromStr for Shard {
    type Err = RunError;
    fn from_str(s: &str) -> Result<Self, RunError> {
        let bad = || RunError::Shard(s.to_string());
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let k: usize = k.trim().parse().map_err(|_| bad())?;
        let n: usize = n.trim().parse().map_err(|_| bad())?;
        if k == 0 || n == 0 || k > n {
            return Err(bad());
        }
        Ok(Shard { index: k, count: n })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// Written as `"K/N"`, the spelling of `--shard K/N`.
impl serde::Serialize for Shard {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> serde::Deserialize<'de> for Shard {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let text = String::deserialize(d)?;
        text.parse().map_err(serde::de::Error::custom)
    }
}

/// Diagnostics of one curve at one output time (a row of `timeseries.csv`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SeriesRow {
    /// The curve's own simulated time `step * tau`.
    pub t: f64,
    pub area: f64,
    pub length: f64,
    pub mesh_ratio: f64,
    pub max_curvature: f64,
}

impl SeriesRow {
    fn of(s: &CurveState, p: &CurveParams) -> SeriesRow {
        SeriesRow {
            t: s.t(p),
            area: s.area,
            length: s.length,
            mesh_ratio: s.mesh_ratio(),
            max_curvature: s.max_curvature,
        }
    }
}

/// A polygon at one output time.
#[derive(Clone, Debug, PartialEq)]
pub struct Snapshot {
    pub t: f64,
    pub points: Vec<[f64; 2]>,
}

/// What an interrupted run saved of one curve of its interrupted chunk.
#[derive(Clone, Debug, PartialEq)]
pub struct SavedCurve {
    pub state: CurveState,
    /// Current polygon.
    pub polygon: Vec<[f64; 2]>,
    pub series: Vec<SeriesRow>,
    pub snapshots: Vec<Snapshot>,
}

/// The state an interrupted run leaves behind, enough to continue it exactly: the valid
/// curves of the chunk it stopped in. The shard's curves before them are finished (their
/// rows are in the tables), those after them have not started.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Saved {
    /// Number of output times (checkpoints) the interrupted chunk had recorded.
    pub checkpoints: usize,
    /// The first `curve_id` of the interrupted chunk: every curve of the shard before it
    /// is finished.
    pub first: usize,
    pub curves: BTreeMap<usize, SavedCurve>,
}

/// One chunk of consecutive curves of a shard, finished or stopped: what the writer needs.
/// The writer owns it, so that its rows can be built and written while the next chunk
/// runs.
pub struct Chunk {
    /// The chunk's curves, ascending ids, invalid ones included.
    pub ids: Vec<usize>,
    /// The valid curves of the chunk, in id order (`valid[k]` is curve `k` of `ensemble`).
    pub valid: Vec<usize>,
    /// Curves whose polygon failed its checks when the chunk was built, with the reason
    /// (`invalid input: polygon ...`), in id order.
    pub rejected: Vec<(usize, String)>,
    pub ensemble: Ensemble,
    /// Per valid curve: its diagnostics at `t = 0` and every output time it ran to.
    pub series: Vec<Vec<SeriesRow>>,
    /// Per valid curve: its snapshots, for the plotted curves only.
    pub snapshots: Vec<Option<Vec<Snapshot>>>,
    /// Output times the chunk recorded (for a later resume).
    pub checkpoints: usize,
    /// `Some(t)` when the run stopped at output time `t` before the chunk finished.
    pub interrupted_at: Option<f64>,
}

/// The outcome of [`run`].
#[derive(Clone, Debug)]
pub struct Outcome {
    pub shard: Shard,
    /// The shard's curves that this invocation ran or left pending, ascending (on a
    /// resume, those after the finished ones).
    pub ids: Vec<usize>,
    /// `Some(t)` when the run was stopped at output time `t` before every curve finished.
    pub interrupted_at: Option<f64>,
    /// The curves never started because the run stopped first (ascending).
    pub pending: Vec<usize>,
    /// Of an interrupted run: the first curve not finished (of the interrupted chunk, or
    /// the first pending one).
    pub resume_from: Option<usize>,
    /// Output times the interrupted chunk recorded (0 when none was interrupted).
    pub checkpoints: usize,
    /// Chunks run (by this invocation).
    pub chunks: usize,
    /// This run's report (its node-steps and wall time exclude earlier, resumed parts;
    /// the wall time is the solver's, summed over chunks).
    pub report: Report,
    /// Node-steps of the shard's curves from `t = 0` that this invocation ran or resumed
    /// (curves finished before a resume are counted by the earlier run).
    pub node_steps: u64,
}

/// What the observer sees at every output time.
#[derive(Clone, Copy, Debug)]
pub struct Progress {
    /// The output time just reached (in the current chunk).
    pub t: f64,
    pub t_end: f64,
    /// Curves finished (any final status, invalid ones included) out of `curves`.
    pub finished: usize,
    pub curves: usize,
    /// Planned node-steps done and in all (curves that stop early never reach theirs).
    pub work_done: u64,
    pub work_total: u64,
    /// The current chunk (1-based) and the number of chunks.
    pub chunk: usize,
    pub chunks: usize,
}

/// How a shard is cut into chunks of consecutive curves.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ChunkSize {
    /// At most this many nodes per chunk (a chunk holds at least one curve).
    pub nodes: usize,
    /// At most this many time-series rows per chunk (curves times output times).
    pub rows: usize,
}

impl Default for ChunkSize {
    /// 2^23 nodes: 128 MiB of f64 positions, enough to keep every core (or a GPU of
    /// 100k threads) busy, little beside the 1 GB positions of a million curves at J = 64.
    fn default() -> ChunkSize {
        ChunkSize {
            nodes: 1 << 23,
            rows: 1 << 23,
        }
    }
}

impl ChunkSize {
    /// The default, with `BGN_CHUNK_NODES` (a positive integer) as the node budget if set.
    pub fn from_env() -> Result<ChunkSize, String> {
        let mut c = ChunkSize::default();
        if let Ok(v) = std::env::var("BGN_CHUNK_NODES") {
            c.nodes = v
                .trim()
                .parse()
                .ok()
                .filter(|&n: &usize| n > 0)
                .ok_or_else(|| format!("BGN_CHUNK_NODES=`{v}`: expected a positive integer"))?;
        }
        Ok(c)
    }

    /// Cuts `ids` (ascending) into chunks of consecutive curves within the budgets. When
    /// the curves need more than one chunk, each of the `alone` curves (the snapshot curves,
    /// ascending) gets a chunk of its own: the positions of a chunk with a snapshot curve
    /// are read back at every output time, which is cheap for one curve only.
    fn cut(
        &self,
        plan: &Plan,
        ids: &[usize],
        outputs: usize,
        alone: &[usize],
    ) -> Vec<std::ops::Range<usize>> {
        let total: usize = ids.iter().map(|&i| plan.curves[i].nodes).sum();
        let alone = if total > self.nodes { alone } else { &[] };
        let mut chunks = Vec::new();
        let (mut start, mut nodes, mut rows) = (0usize, 0usize, 0usize);
        for (k, &i) in ids.iter().enumerate() {
            let c = &plan.curves[i];
            let (n, r) = if c.is_valid() {
                (c.nodes, outputs + 1)
            } else {
                (0, 0)
            };
            let single = alone.binary_search(&i).is_ok();
            let after_single = k > 0 && alone.binary_search(&ids[k - 1]).is_ok();
            if k > start
                && (nodes + n > self.nodes || rows + r > self.rows || single || after_single)
            {
                chunks.push(start..k);
                (start, nodes, rows) = (k, 0, 0);
            }
            nodes += n;
            rows += r;
        }
        if start < ids.len() {
            chunks.push(start..ids.len());
        }
        chunks
    }
}

/// Runs one shard of a plan, chunk after chunk; `write` gets every chunk when it has
/// finished (or stopped) and may drop it afterwards. With `saved`, continues an
/// interrupted run from the state it saved: its first chunk is the interrupted one, and
/// the result equals that of an uninterrupted run. `observe` is called at every output
/// time and may stop the run there; a stop also keeps the later chunks from starting.
pub fn run(
    solver: &mut Solver,
    plan: &Plan,
    shard: Shard,
    size: ChunkSize,
    saved: Option<Saved>,
    observe: &mut dyn FnMut(&Progress) -> Flow,
    write: &mut dyn FnMut(Chunk) -> Result<(), RunError>,
) -> Result<Outcome, RunError> {
    let all = plan.shard_ids(shard);
    let start = saved
        .as_ref()
        .map_or(0, |s| all.partition_point(|&i| i < s.first));
    let ids = &all[start..];
    let outputs = plan.sweep.output_times();
    let snap_ids = plan.snapshot_ids();
    let (skip, mut saved_curves) = match saved {
        Some(s) => (s.checkpoints, s.curves),
        None => (0, BTreeMap::new()),
    };
    // The interrupted chunk (its saved curves and the invalid ones among them) comes
    // first, the rest is cut afresh.
    let resumed = saved_curves
        .keys()
        .next_back()
        .map_or(0, |&last| ids.partition_point(|&i| i <= last));
    let mut ranges: Vec<std::ops::Range<usize>> = Vec::new();
    if resumed > 0 {
        ranges.push(0..resumed);
    }
    ranges.extend(
        size.cut(plan, &ids[resumed..], outputs.len(), &snap_ids)
            .into_iter()
            .map(|r| r.start + resumed..r.end + resumed),
    );
    let work_total = plan.work(ids);
    let t_last = outputs.last().copied().unwrap_or(0.0);
    let mut report = Report {
        backend: solver.backend(),
        precision: solver.precision(),
        device: solver.device(),
        wall: Duration::ZERO,
        node_steps: 0,
        stopped: false,
    };
    let mut finished_before = 0usize;
    let mut work_before = 0u64;
    let mut node_steps = 0u64;
    let mut interrupted_at = None;
    let mut pending = Vec::new();
    let mut chunk_stopped = false;
    let mut resume_from = None;
    let mut stopped_checkpoints = 0;
    // The chunk's curves: the saved state, or the initial polygons (sampled, checked
    // and measured in parallel). A polygon that fails its checks here is rejected
    // like an invalid file polygon.
    struct Start {
        polygon: Vec<[f64; 2]>,
        state: CurveState,
        series: Vec<SeriesRow>,
        snapshots: Option<Vec<Snapshot>>,
    }
    let fresh = |i: usize| -> Result<Start, String> {
        let polygon = plan.polygon(i)?;
        // A file polygon was checked by the plan; a smooth one is star-shaped.
        if let ShapeSpec::Smooth { .. } = plan.curves[i].spec.shape {
            validate_star_shaped(&polygon).map_err(|e| format!("invalid input: polygon {e}"))?;
        }
        let p = plan.curves[i].params.expect("valid curves have parameters");
        let measured = crate::model::diagnostics::measure_with_curvature(&polygon);
        let state = CurveState::initial_measured(&measured);
        let mut row = SeriesRow::of(&state, &p);
        // The t = 0 row; later rows take the curvature the step recovers (SPEC §2).
        row.max_curvature = measured.max_curvature;
        let snapshots = snap_ids.binary_search(&i).is_ok().then(|| {
            vec![Snapshot {
                t: 0.0,
                points: polygon.clone(),
            }]
        });
        Ok(Start {
            polygon,
            state,
            series: vec![row],
            snapshots,
        })
    };
    // The valid curves of a chunk, and their starts (for a chunk that is not resumed).
    let valid_of = |chunk_ids: &[usize]| -> Vec<usize> {
        chunk_ids
            .iter()
            .copied()
            .filter(|&i| plan.curves[i].is_valid())
            .collect()
    };
    let build = |chunk_ids: &[usize]| {
        let planned = valid_of(chunk_ids);
        let started: Vec<Result<Start, String>> = planned.par_iter().map(|&i| fresh(i)).collect();
        (planned, started)
    };
    let chunks = ranges.len();
    std::thread::scope(|scope| -> Result<Outcome, RunError> {
        // The next chunk is sampled, checked and measured while this one runs (on the same
        // threads: it fills what the solver's serial parts leave idle).
        let mut next: Option<std::thread::ScopedJoinHandle<'_, _>> = None;
        for (c, range) in ranges.iter().cloned().enumerate() {
            let chunk_ids = &ids[range.clone()];
            if report.stopped {
                pending.extend_from_slice(&ids[range.start..]);
                resume_from = pending.first().copied();
                break;
            }
            let first_chunk = c == 0 && resumed > 0;
            let building = std::time::Instant::now();
            let (planned, started) = if first_chunk {
                let planned = valid_of(chunk_ids);
                let started: Vec<Result<Start, String>> = planned
                    .iter()
                    .map(|&i| {
                        let c = &plan.curves[i];
                        let Some(r) = saved_curves.remove(&i) else {
                            // Not saved: rejected when the chunk was built, so again now.
                            return match fresh(i) {
                                Err(why) => Ok(Err(why)),
                                Ok(_) => Err(RunError::Resume(format!(
                                    "the saved state has no curve {i}"
                                ))),
                            };
                        };
                        if r.polygon.len() != c.nodes {
                            return Err(RunError::Resume(format!(
                                "curve {i} has {} saved nodes, the sweep gives {}",
                                r.polygon.len(),
                                c.nodes
                            )));
                        }
                        let want = snap_ids.binary_search(&i).is_ok();
                        Ok(Ok(Start {
                            polygon: r.polygon,
                            state: r.state,
                            series: r.series,
                            snapshots: want.then_some(r.snapshots),
                        }))
                    })
                    .collect::<Result<_, RunError>>()?;
                (planned, started)
            } else if let Some(built) = next.take() {
                built
                    .join()
                    .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
            } else {
                build(chunk_ids)
            };
            if let Some(r) = ranges.get(c + 1) {
                let next_ids = &ids[r.clone()];
                next = Some(scope.spawn(move || build(next_ids)));
            }
            if first_chunk && let Some(&i) = saved_curves.keys().next() {
                return Err(RunError::Resume(format!(
                    "curve {i} was saved as valid but is not valid now"
                )));
            }
            let mut valid = Vec::with_capacity(planned.len());
            let mut rejected = Vec::new();
            let mut starts = Vec::with_capacity(planned.len());
            for (st, &i) in started.into_iter().zip(&planned) {
                match st {
                    Ok(st) => {
                        valid.push(i);
                        starts.push(st);
                    }
                    Err(why) => rejected.push((i, why)),
                }
            }
            let mut batch = Batch::<f64>::new();
            let mut params = Vec::with_capacity(valid.len());
            let mut states = Vec::with_capacity(valid.len());
            let mut series = Vec::with_capacity(valid.len());
            let mut snaps = Vec::with_capacity(valid.len());
            for (st, &i) in starts.into_iter().zip(&valid) {
                batch.push_unchecked(&st.polygon);
                params.push(plan.curves[i].params.expect("valid curves have parameters"));
                states.push(st.state);
                series.push(st.series);
                snaps.push(st.snapshots);
            }
            let mut ens = Ensemble::with_states(batch, params, states)?;

            let nodes: Vec<u64> = (0..ens.len()).map(|i| ens.batch.nodes(i) as u64).collect();
            let invalid = chunk_ids.len() - valid.len();
            let chunk_skip = if first_chunk { skip } else { 0 };
            let cfg = RunConfig {
                output_times: outputs.clone(),
                positions_at_outputs: snaps.iter().any(Option::is_some),
                limits: plan.sweep.settings.limits,
            };
            let mut prev_running: Vec<bool> = ens
                .states
                .iter()
                .map(|s| s.status == Status::Running)
                .collect();
            let mut checkpoints = 0usize;
            let mut last_t = 0.0;
            let mut record = |cp: &Checkpoint| -> Flow {
                checkpoints += 1;
                last_t = cp.t;
                let e = cp.ensemble;
                // Output times an interrupted chunk had recorded are passed again, without
                // rows and without the observer (a stop there would repeat the last one).
                if checkpoints <= chunk_skip {
                    return Flow::Continue;
                }
                {
                    for (i, running) in prev_running.iter_mut().enumerate() {
                        if !*running {
                            continue;
                        }
                        let s = &e.states[i];
                        *running = s.status == Status::Running;
                        // Output times closer than the curve's `tau` meet it at the same
                        // step: one row per step (deduplicated against the step grid).
                        let row = SeriesRow::of(s, &e.params[i]);
                        if series[i].last().is_some_and(|last| last.t == row.t) {
                            continue;
                        }
                        series[i].push(row);
                        if let Some(sn) = snaps[i].as_mut() {
                            sn.push(Snapshot {
                                t: s.t(&e.params[i]),
                                points: e.batch.curve(i).to_vec(),
                            });
                        }
                    }
                }
                let work_done: u64 = e.states.iter().zip(&nodes).map(|(s, n)| s.step * n).sum();
                observe(&Progress {
                    t: cp.t,
                    t_end: t_last,
                    finished: finished_before + invalid + e.states.len() - e.running(),
                    curves: ids.len(),
                    work_done: work_before + work_done,
                    work_total,
                    chunk: c + 1,
                    chunks,
                })
            };
            let built = building.elapsed();
            let solving = std::time::Instant::now();
            let stopped = if ens.is_empty() {
                false
            } else {
                let r = solver.run_observed(&mut ens, &cfg, &mut record)?;
                report.wall += r.wall;
                report.node_steps += r.node_steps;
                report.device = r.device;
                r.stopped
            };
            let chunk_interrupted = (stopped && ens.running() > 0).then_some(last_t);
            let steps: u64 = ens.states.iter().zip(&nodes).map(|(s, n)| s.step * n).sum();
            node_steps += steps;
            let solved = solving.elapsed();
            let writing = std::time::Instant::now();
            write(Chunk {
                ids: chunk_ids.to_vec(),
                valid,
                rejected,
                ensemble: ens,
                series,
                snapshots: snaps,
                checkpoints,
                interrupted_at: chunk_interrupted,
            })?;
            log::debug!(
                "chunk {}/{chunks}: {} curves built in {:.2} s, solved in {:.2} s, written in {:.2} s",
                c + 1,
                chunk_ids.len(),
                built.as_secs_f64(),
                solved.as_secs_f64(),
                writing.elapsed().as_secs_f64()
            );
            finished_before += chunk_ids.len();
            work_before += plan.work(chunk_ids);
            if stopped {
                report.stopped = true;
                interrupted_at = Some(last_t);
                if chunk_interrupted.is_some() {
                    chunk_stopped = true;
                    resume_from = chunk_ids.first().copied();
                    stopped_checkpoints = checkpoints;
                    pending.extend_from_slice(&ids[range.end..]);
                    break;
                }
            }
        }
        // A stop after the last curve of the shard finished leaves nothing to resume.
        if pending.is_empty() && !chunk_stopped {
            interrupted_at = None;
            resume_from = None;
        }
        Ok(Outcome {
            shard,
            ids: ids.to_vec(),
            interrupted_at,
            pending,
            resume_from,
            checkpoints: stopped_checkpoints,
            chunks,
            report,
            node_steps,
        })
    })
}

/// The status text of a curve in the outputs: `done`, `extinct`, `failed: <reason>`,
/// `interrupted` (still running, or not started, when the run stopped; `state` is `None`
/// for one not started), or `failed: invalid input: ...` for a curve that never ran.
pub fn status_label(
    plan: &Plan,
    id: usize,
    state: Option<&CurveState>,
    interrupted: bool,
) -> String {
    let c = &plan.curves[id];
    match (state, &c.invalid) {
        (Some(s), _) if s.status == Status::Running && interrupted => {
            Status::Interrupted.label().to_string()
        }
        (Some(s), _) if s.status == Status::Singular && s.status_step == 1 => {
            // A healthy polygon (it passed its checks) whose very first system is
            // singular: `tau` is far outside the scale h^2 of its mesh.
            let h = s.length / c.nodes.max(1) as f64;
            let tau = c.params.map_or(f64::NAN, |p| p.tau);
            if tau < h * h {
                "failed: singular system at the first step: tau too small".to_string()
            } else {
                "failed: singular system at the first step: tau too large".to_string()
            }
        }
        (Some(s), _) => s.status.label().to_string(),
        (None, Some(reason)) => format!("failed: {reason}"),
        (None, None) if c.params.is_none() => "failed: invalid input: no time step".to_string(),
        (None, None) => Status::Interrupted.label().to_string(),
    }
}
