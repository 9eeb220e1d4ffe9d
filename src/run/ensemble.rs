//! The ensemble runner: an expanded sweep becomes a [`Plan`] (one initial polygon, time
//! step and step count per curve), a [`Shard`] of it becomes an [`Ensemble`], and
//! [`run`] advances it through the [`Solver`] API while recording what the outputs need:
//! a time series per curve at every output time, snapshots of a few curves for the plots,
//! the final polygons and states.
//!
//! The runner never writes files (that is `output`) and never decides how progress is
//! shown or when to stop (the caller's observer does). Results depend only on the sweep,
//! the backend and the precision: not on sharding, nor on interruption and resumption
//! (the engines keep no state besides positions and `CurveState`, both saved exactly).

use std::cmp::Reverse;
use std::collections::{BTreeMap, BinaryHeap, HashMap};
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::backend::solver::{Checkpoint, Flow, Report, RunConfig, Solver};
use crate::model::curve::{Batch, reverse_orientation, validate_polygon};
use crate::model::state::{CurveParams, CurveState, Ensemble};
use crate::model::status::Status;
use crate::run::sweep::{CurveSpec, ShapeSpec, Sweep};

/// Errors of the runner.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("invalid shard `{0}`: expected K/N with 1 <= K <= N (e.g. --shard 3/8)")]
    Shard(String),
    #[error("cannot resume: {0}")]
    Resume(String),
    #[error(transparent)]
    Solver(#[from] crate::model::error::Error),
}

/// One curve of a plan.
#[derive(Clone, Debug, PartialEq)]
pub struct Planned {
    pub spec: CurveSpec,
    /// Node count `J` (of the file polygon for file curves; 0 if it cannot be read).
    pub nodes: usize,
    /// Time step and step count (`None` when `J` is too small to give a time step).
    pub params: Option<CurveParams>,
    /// The validated initial polygon, or why there is none (`invalid input: ...`).
    pub initial: Result<Vec<[f64; 2]>, String>,
}

impl Planned {
    /// Estimated cost in node-steps (SPEC §6): `J * steps`; 0 for an invalid curve.
    pub fn cost(&self) -> u64 {
        match (&self.initial, self.params) {
            (Ok(_), Some(p)) => self.nodes as u64 * p.steps,
            _ => 0,
        }
    }

    pub fn is_valid(&self) -> bool {
        self.initial.is_ok() && self.params.is_some()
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
}

impl Plan {
    /// Samples every smooth curve, reads every file curve (each file once) and checks each
    /// initial polygon. A curve that fails its checks is kept, with its reason: it is
    /// reported as `failed: invalid input: ...` and never run, and the other curves go on.
    pub fn new(sweep: Sweep, base_dir: &Path) -> Plan {
        let mut files: HashMap<String, Result<Vec<[f64; 2]>, String>> = HashMap::new();
        let curves = sweep
            .expand()
            .into_iter()
            .map(|spec| {
                let polygon = match &spec.shape {
                    ShapeSpec::Smooth { shape, nodes } => Ok(shape.sample(*nodes)),
                    ShapeSpec::File { path, reverse } => {
                        let read = files
                            .entry(path.clone())
                            .or_insert_with(|| {
                                crate::model::shapes::read_polygon_csv(&base_dir.join(path))
                                    .map_err(|e| e.to_string())
                            })
                            .clone();
                        read.map(|mut p| {
                            if *reverse {
                                reverse_orientation(&mut p);
                            }
                            p
                        })
                    }
                };
                let nodes = polygon.as_ref().map_or(0, Vec::len);
                let initial = polygon
                    .and_then(|p| {
                        validate_polygon(&p)
                            .map(|()| p)
                            .map_err(|e| format!("polygon {e}"))
                    })
                    .map_err(|e| format!("invalid input: {e}"));
                let params = if nodes == 0 {
                    None
                } else {
                    CurveParams::new(spec.step.tau(nodes), spec.t_end).ok()
                };
                Planned {
                    spec,
                    nodes,
                    params,
                    initial,
                }
            })
            .collect();
        Plan {
            sweep,
            base_dir: base_dir.to_path_buf(),
            curves,
        }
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

/// What one curve's run produced.
#[derive(Clone, Debug, PartialEq)]
pub struct CurveResult {
    pub id: usize,
    /// `None` for an invalid curve (never run).
    pub state: Option<CurveState>,
    /// Current polygon (empty for an invalid curve).
    pub polygon: Vec<[f64; 2]>,
    pub series: Vec<SeriesRow>,
    pub snapshots: Vec<Snapshot>,
}

/// The state an interrupted run leaves behind, enough to continue it exactly.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Saved {
    /// Number of output times (checkpoints) the interrupted run had recorded.
    pub checkpoints: usize,
    pub curves: BTreeMap<usize, CurveResult>,
}

/// The outcome of [`run`].
#[derive(Clone, Debug)]
pub struct Outcome {
    pub shard: Shard,
    /// The shard's curves, ascending ids, invalid ones included.
    pub results: Vec<CurveResult>,
    /// `Some(t)` when the run was stopped at output time `t` before every curve finished.
    pub interrupted_at: Option<f64>,
    /// Checkpoints recorded so far (for a later resume).
    pub checkpoints: usize,
    /// This run's report (its node-steps and wall time exclude earlier, resumed parts).
    pub report: Report,
    /// Node-steps of all curves from `t = 0` (the resumed parts included).
    pub node_steps_total: u64,
}

/// What the observer sees at every output time.
#[derive(Clone, Copy, Debug)]
pub struct Progress {
    /// The output time just reached.
    pub t: f64,
    pub t_end: f64,
    /// Curves finished (any final status, invalid ones included) out of `curves`.
    pub finished: usize,
    pub curves: usize,
    /// Planned node-steps done and in all (curves that stop early never reach theirs).
    pub work_done: u64,
    pub work_total: u64,
}

/// Maximum `|kappa_j|` of a polygon's discrete curvature (for the `t = 0` rows; later rows
/// take the curvature that the step recovers, SPEC §2).
fn initial_curvature(p: &[[f64; 2]]) -> f64 {
    crate::model::diagnostics::curvature(p)
        .into_iter()
        .fold(0.0, |m, k| {
            if k.abs() > m || k.is_nan() {
                k.abs()
            } else {
                m
            }
        })
}

/// Runs one shard of a plan. With `saved`, continues an interrupted run from the state it
/// saved; the result equals that of an uninterrupted run. `observe` is called at every
/// output time and may stop the run there.
pub fn run(
    solver: &mut Solver,
    plan: &Plan,
    shard: Shard,
    saved: Option<Saved>,
    observe: &mut dyn FnMut(&Progress) -> Flow,
) -> Result<Outcome, RunError> {
    let ids = plan.shard_ids(shard);
    let valid: Vec<usize> = ids
        .iter()
        .copied()
        .filter(|&i| plan.curves[i].is_valid())
        .collect();
    let snap_ids = plan.snapshot_ids();
    let skip = saved.as_ref().map_or(0, |s| s.checkpoints);
    let mut saved_curves = saved.map(|s| s.curves);

    // The ensemble of the shard's valid curves: initial polygons, or the saved state.
    let mut batch = Batch::<f64>::new();
    let mut params = Vec::with_capacity(valid.len());
    let mut states = Vec::with_capacity(valid.len());
    let mut series: Vec<Vec<SeriesRow>> = Vec::with_capacity(valid.len());
    let mut snaps: Vec<Option<Vec<Snapshot>>> = Vec::with_capacity(valid.len());
    for &i in &valid {
        let c = &plan.curves[i];
        let p = c.params.expect("valid curves have parameters");
        let want_snaps = snap_ids.binary_search(&i).is_ok();
        match saved_curves.as_mut() {
            Some(saved) => {
                let r = saved
                    .remove(&i)
                    .ok_or_else(|| RunError::Resume(format!("the saved state has no curve {i}")))?;
                let state = r.state.ok_or_else(|| {
                    RunError::Resume(format!("curve {i} is valid now but was not saved as valid"))
                })?;
                if r.polygon.len() != c.nodes {
                    return Err(RunError::Resume(format!(
                        "curve {i} has {} saved nodes, the sweep gives {}",
                        r.polygon.len(),
                        c.nodes
                    )));
                }
                batch.push_unchecked(&r.polygon);
                states.push(state);
                series.push(r.series);
                snaps.push(want_snaps.then_some(r.snapshots));
            }
            None => {
                let Ok(poly) = &c.initial else { unreachable!() };
                batch.push_unchecked(poly);
                let s = CurveState::initial(poly);
                let mut row = SeriesRow::of(&s, &p);
                row.max_curvature = initial_curvature(poly);
                states.push(s);
                series.push(vec![row]);
                snaps.push(want_snaps.then(|| {
                    vec![Snapshot {
                        t: 0.0,
                        points: poly.clone(),
                    }]
                }));
            }
        }
        params.push(p);
    }
    let mut ens = Ensemble::new(batch, params)?;
    ens.states = states;

    let nodes: Vec<u64> = (0..ens.len()).map(|i| ens.batch.nodes(i) as u64).collect();
    let work_total = plan.work(&ids);
    let invalid = ids.len() - valid.len();
    // The last time any curve of the shard runs to (`steps * tau`, just past its t_end).
    let t_end = if ens.is_empty() {
        plan.sweep.output_times().last().copied().unwrap_or(0.0)
    } else {
        ens.t_end()
    };
    let cfg = RunConfig {
        output_times: plan.sweep.output_times(),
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
        if checkpoints > skip {
            for (i, running) in prev_running.iter_mut().enumerate() {
                if !*running {
                    continue;
                }
                let s = &e.states[i];
                series[i].push(SeriesRow::of(s, &e.params[i]));
                if let Some(sn) = snaps[i].as_mut() {
                    sn.push(Snapshot {
                        t: s.t(&e.params[i]),
                        points: e.batch.curve(i).to_vec(),
                    });
                }
                *running = s.status == Status::Running;
            }
        }
        let work_done = e.states.iter().zip(&nodes).map(|(s, n)| s.step * n).sum();
        observe(&Progress {
            t: cp.t,
            t_end,
            finished: invalid + e.states.len() - e.running(),
            curves: ids.len(),
            work_done,
            work_total,
        })
    };
    let report = if ens.is_empty() {
        let _ = record(&Checkpoint {
            t: t_end,
            ensemble: &ens,
            positions_current: true,
        });
        Report {
            backend: solver.backend(),
            precision: solver.precision(),
            device: solver.device(),
            wall: Duration::ZERO,
            node_steps: 0,
            stopped: false,
        }
    } else {
        solver.run_observed(&mut ens, &cfg, &mut record)?
    };
    let interrupted_at = (report.stopped && ens.running() > 0).then_some(last_t);
    let node_steps_total = ens.states.iter().zip(&nodes).map(|(s, n)| s.step * n).sum();

    let mut results = Vec::with_capacity(ids.len());
    let mut k = 0;
    let mut series = series.into_iter();
    let mut snaps = snaps.into_iter();
    for &i in &ids {
        if plan.curves[i].is_valid() {
            results.push(CurveResult {
                id: i,
                state: Some(ens.states[k]),
                polygon: ens.batch.curve(k).to_vec(),
                series: series.next().unwrap_or_default(),
                snapshots: snaps.next().flatten().unwrap_or_default(),
            });
            k += 1;
        } else {
            results.push(CurveResult {
                id: i,
                state: None,
                polygon: Vec::new(),
                series: Vec::new(),
                snapshots: Vec::new(),
            });
        }
    }
    Ok(Outcome {
        shard,
        results,
        interrupted_at,
        checkpoints,
        report,
        node_steps_total,
    })
}

/// The status text of a result in the outputs: `done`, `extinct`, `failed: <reason>`,
/// `interrupted` (a curve still running when the run stopped), or `failed: invalid input:
/// ...` for a curve that never ran.
pub fn status_label(plan: &Plan, r: &CurveResult, interrupted: bool) -> String {
    match (&r.state, &plan.curves[r.id].initial) {
        (Some(s), _) if s.status == Status::Running && interrupted => {
            Status::Interrupted.label().to_string()
        }
        (Some(s), _) => s.status.label().to_string(),
        (None, Err(reason)) => format!("failed: {reason}"),
        (None, Ok(_)) => "failed: invalid input: no time step".to_string(),
    }
}
