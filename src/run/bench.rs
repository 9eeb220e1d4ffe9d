//! Throughput of the full BGN step (SPEC §6) for every backend and precision, as
//! node-steps per second, measured through the public [`Solver`] API: what `bgn bench`
//! prints and what `benches/cpu.rs` reuses.
//!
//! A point `(backend, precision, B, J)` runs `B` curves of `J` nodes (the paper's flower
//! and ellipse, alternating) with the paper's `tau = h^2`. A run covers at most
//! [`T_BUDGET`] of simulated time from the initial curves, so they stay smooth; a point
//! that needs more steps than that restarts from the initial curves.
//! Timing uses the checkpoints of [`Solver::run_observed`]: the first checkpoint, one step
//! after the start, absorbs loading the curves into the backend; after it, each of the
//! `repeats` intervals between checkpoints is `steps` whole steps (assembly, solve,
//! update, diagnostics and statuses) on data resident in the backend, and the point's rate
//! is the median interval's. The observer's own bookkeeping is outside the intervals.
//!
//! Every point is time-boxed: the number of steps per repeat is sized from a short
//! calibration run so that a repeat takes about [`BenchConfig::repeat_s`] (but is at least
//! [`MIN_STEPS`] steps), and a point whose repeat of [`MIN_STEPS`] steps is predicted to
//! take longer than [`BenchConfig::max_repeat_s`] is skipped and reported as such.
//!
//! With [`BenchConfig::profile`] the GPU backend also times every kernel dispatch with
//! timestamp queries (`backend::gpu::profile`) and a GPU record carries the device time
//! per kernel ([`KernelProfile`]). That recording puts each dispatch in a pass of its own,
//! so the rate of a profiled run is that of the profiled recording; the default run never
//! profiles.

use std::time::{Duration, Instant};

use crate::backend::solver::{self, RunConfig, Solver, default_positions};
use crate::backend::{Backend, KernelTimes};
use crate::model::curve::Batch;
use crate::model::error::{Error, Result};
use crate::model::flow::Flow;
use crate::model::real::{Positions, Precision};
use crate::model::shapes::Shape;
use crate::model::state::{CurveParams, CurveState, Ensemble};
use crate::model::status::Status;

/// What to measure and how long to spend on it.
#[derive(Clone, Debug)]
pub struct BenchConfig {
    pub backends: Vec<Backend>,
    pub precisions: Vec<Precision>,
    pub curves: Vec<usize>,
    pub nodes: Vec<usize>,
    /// Target wall time of one repeat.
    pub repeat_s: f64,
    /// Timed repeats per point (the median is reported).
    pub repeats: usize,
    /// A point whose shortest repeat ([`MIN_STEPS`] steps) is predicted to take longer is
    /// skipped.
    pub max_repeat_s: f64,
    /// A point with more nodes than this in all is skipped (memory and set-up time).
    pub max_total_nodes: usize,
    /// Time each GPU kernel with timestamp queries (`bgn bench --profile`).
    pub profile: bool,
    /// How positions are stored (`None`: each backend's default,
    /// `backend::solver::default_positions`: f64 or fixed point for f32 on the GPU,
    /// plain elsewhere). A backend without the asked representation skips its points
    /// with the reason.
    pub positions: Option<Positions>,
    /// The flows measured (SPEC §7), each at every point: [`BENCH_FLOWS`] by default.
    pub flows: Vec<Flow>,
}

/// The flows of the default grid: mean curvature flow, forced flow with `F = 1` (a flower
/// and an ellipse about the size of the unit circle, which that forcing nearly holds), the
/// area-preserving flow and curve diffusion.
pub const BENCH_FLOWS: [Flow; 4] = [
    Flow::Mcf,
    Flow::Forced { forcing: 1.0 },
    Flow::AreaPreserving,
    Flow::CurveDiffusion,
];

impl BenchConfig {
    /// The full benchmark grid (B = 1 .. 65536, plus the target point B = 4096;
    /// J = 64, 256, 1024), every backend and precision.
    pub fn full() -> Self {
        BenchConfig {
            backends: vec![Backend::Reference, Backend::Cpu, Backend::Gpu],
            precisions: vec![Precision::F32, Precision::F64],
            curves: vec![1, 64, 1024, 4096, 16384, 65536],
            nodes: vec![64, 256, 1024],
            repeat_s: 0.25,
            repeats: 5,
            max_repeat_s: 10.0,
            max_total_nodes: 1 << 26,
            profile: false,
            positions: None,
            flows: BENCH_FLOWS.to_vec(),
        }
    }

    /// The same grid with short repeats and a tight time box (`bgn bench --quick`).
    pub fn quick() -> Self {
        BenchConfig {
            repeat_s: 0.1,
            repeats: 3,
            max_repeat_s: 1.2,
            max_total_nodes: 1 << 24,
            ..Self::full()
        }
    }
}

/// One measured point (a `records` entry of the JSON).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Record {
    /// The flow stepped (`mcf`, `forced`, `area_preserving`, `curve_diffusion`).
    pub flow: &'static str,
    /// `F` of the forced flow (absent for the others).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub forcing: Option<f64>,
    pub backend: Backend,
    pub precision: Precision,
    /// How positions were stored (`Solver::positions`).
    pub positions: Positions,
    pub curves: usize,
    pub nodes: usize,
    pub node_steps_per_s: f64,
    /// Node-steps per CPU-second of the process (all threads), over all repeats (absent
    /// where they took under 50 ms in all: CPU time is accounted at scheduler ticks).
    pub node_steps_per_cpu_s: Option<f64>,
    /// This rate over the reference's at the same flow, precision, B and J in the same run.
    pub ratio_vs_reference: Option<f64>,
    /// This rate over mean curvature flow's on the same backend, precision, B and J in the
    /// same run: what a node-step of this flow costs against one of the paper's scheme is
    /// its inverse.
    pub ratio_vs_mcf: Option<f64>,
    /// Median wall time of one repeat, and all of them.
    pub median_s: f64,
    pub repeat_s: Vec<f64>,
    pub steps_per_repeat: u64,
    pub tau: f64,
    /// `Solver::device()`: which engine and device ran.
    pub device: String,
    /// Device time per kernel over the timed repeats (GPU with `--profile` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub profile: Option<Vec<KernelProfile>>,
}

/// One kernel's device time at one point, from GPU timestamp queries over the timed
/// repeats (the `profile` entries of a JSON record).
#[derive(Clone, Debug, serde::Serialize)]
pub struct KernelProfile {
    /// `step` (the fused sequence) or `assemble`, `solve`, `update`.
    pub kernel: String,
    /// Device time per node-step (summed over the repeats, over their node-steps).
    pub ns_per_node_step: f64,
    /// Device time over the wall time of the same repeats.
    pub fraction_of_wall: f64,
    /// Timed dispatches in all repeats (one per step).
    pub dispatches: u64,
    /// Device time in each repeat, in the order of `repeat_s`.
    pub repeat_s: Vec<f64>,
}

/// A point that was not measured, and why.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Skipped {
    pub flow: &'static str,
    pub backend: Backend,
    pub precision: Precision,
    pub positions: Positions,
    pub curves: usize,
    pub nodes: usize,
    pub reason: String,
}

/// Everything `bgn bench --json` writes.
#[derive(Clone, Debug, serde::Serialize)]
pub struct BenchReport {
    pub records: Vec<Record>,
    pub skipped: Vec<Skipped>,
    /// CPU model and core count.
    pub machine: String,
    /// The GPU adapter, or why there is none.
    pub adapter: String,
    /// With `--profile`: why the GPU kernels could not be timed (absent when they were,
    /// or when not asked).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub profile_unavailable: Option<String>,
    /// Threads of the fast CPU backend (rayon); the reference runs on one.
    pub threads: usize,
    pub quick: bool,
}

/// `model name` (with family and model) of `/proc/cpuinfo` and the number of cores
/// available to this process.
pub fn machine() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let field = |name: &str| {
        info.lines()
            .find(|l| l.split(':').next().is_some_and(|k| k.trim() == name))
            .and_then(|l| l.split(':').nth(1))
            .map(|m| m.trim().to_string())
    };
    let mut model = field("model name").unwrap_or_else(|| std::env::consts::ARCH.to_string());
    if let (Some(f), Some(m)) = (field("cpu family"), field("model")) {
        model = format!("{model} (family {f}, model {m})");
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    format!("{model}, {cores} cores")
}

/// `curves` benchmark curves of `nodes` nodes: the paper's flower and ellipse, alternating,
/// each validated once; every curve runs with step `tau` for `steps` steps.
pub fn ensemble(curves: usize, nodes: usize, tau: f64, steps: u64, flow: Flow) -> Result<Ensemble> {
    let shapes = [Shape::paper_flower(), Shape::paper_ellipse()];
    let mut protos = Vec::new();
    for s in &shapes {
        let p = s.sample(nodes);
        Batch::new().push(&p)?;
        let st = CurveState::initial(&p);
        protos.push((p, st));
    }
    let mut batch = Batch::new();
    let mut states = Vec::with_capacity(curves);
    for i in 0..curves {
        let (p, st) = &protos[i % protos.len()];
        batch.push_unchecked(p);
        states.push(*st);
    }
    Ok(Ensemble {
        batch,
        params: vec![CurveParams { tau, steps, flow }; curves],
        states,
    })
}

/// CPU time of this process so far (all threads, from `/proc/self/task/*/schedstat`, in
/// ns resolution), or `None` where that is not available. On a machine shared with other
/// work the wall time of a point includes the time its threads wait for a core; node-steps
/// per CPU-second shows what the backend does while it runs.
pub fn process_cpu_time() -> Option<Duration> {
    let mut ns: u64 = 0;
    for task in std::fs::read_dir("/proc/self/task").ok()? {
        let path = task.ok()?.path().join("schedstat");
        let text = std::fs::read_to_string(path).ok()?;
        ns += text.split_whitespace().next()?.parse::<u64>().ok()?;
    }
    Some(Duration::from_nanos(ns))
}

/// One timed interval: wall time, CPU time of the process (if known), node-steps done,
/// and the device time per kernel of the `advance` inside it (when profiling).
#[derive(Clone, Debug)]
pub struct Interval {
    pub wall: Duration,
    pub cpu: Option<Duration>,
    pub node_steps: u64,
    pub kernels: Option<KernelTimes>,
}

/// Runs `ens` through `solver` for one warm-up step and then `repeats` intervals of
/// `steps` steps each; returns each interval. Every curve must still be running at the
/// end (else the point says so).
pub fn time_steps(
    solver: &mut Solver,
    ens: &mut Ensemble,
    steps: u64,
    repeats: usize,
) -> Result<Vec<Interval>> {
    // Curves that finished a previous call run on.
    for s in &mut ens.states {
        if s.status == Status::Done {
            s.status = Status::Running;
            s.status_step = 0;
        }
    }
    let step0 = ens.states.iter().map(|s| s.step).min().unwrap_or(0);
    let total = step0 + 1 + steps * repeats as u64;
    for p in &mut ens.params {
        p.steps = total;
    }
    let tau = ens.params.first().map_or(1.0, |p| p.tau);
    let times: Vec<f64> = (0..=repeats)
        .map(|k| (step0 + 1 + steps * k as u64) as f64 * tau)
        .collect();
    let cfg = RunConfig {
        output_times: times,
        ..RunConfig::default()
    };
    let nodes: Vec<u64> = (0..ens.len()).map(|i| ens.batch.nodes(i) as u64).collect();
    let mut out = Vec::with_capacity(repeats);
    let mut last: Option<(Instant, Option<Duration>, u64)> = None;
    let mut stopped_early = None;
    solver.run_observed(ens, &cfg, &mut |cp| {
        let enter = Instant::now();
        let cpu_enter = process_cpu_time();
        let done: u64 = cp
            .ensemble
            .states
            .iter()
            .zip(&nodes)
            .map(|(s, n)| s.step * n)
            .sum();
        if let Some((t, c, d)) = last {
            out.push(Interval {
                wall: enter - t,
                cpu: cpu_enter.zip(c).map(|(a, b)| a.saturating_sub(b)),
                node_steps: done - d,
                kernels: None,
            });
        }
        if let Some(s) =
            cp.ensemble.states.iter().find(|s| {
                s.status != Status::Running && !(s.status == Status::Done && s.step == total)
            })
        {
            stopped_early = Some(s.status);
        }
        let cpu_exit = process_cpu_time();
        last = Some((Instant::now(), cpu_exit, done));
        solver::Flow::Continue
    })?;
    if let Some(status) = stopped_early {
        return Err(Error::Unsupported(format!(
            "a benchmark curve stopped early with status `{status}`"
        )));
    }
    // `run_observed` calls `advance` once before each checkpoint, so advance `k + 1` is
    // the one inside interval `k` (interval k runs from checkpoint k to k + 1). A final
    // advance to the end time, if the end time is not the last checkpoint's, has no
    // interval.
    let profile = solver.take_profile();
    if !profile.is_empty() {
        for (interval, times) in out.iter_mut().zip(profile.into_iter().skip(1)) {
            interval.kernels = Some(times);
        }
    }
    Ok(out)
}

/// The per-kernel profile of timed repeats, or `None` unless every repeat has one.
fn kernel_profile(runs: &[Interval]) -> Option<Vec<KernelProfile>> {
    let times: Vec<&KernelTimes> = runs
        .iter()
        .map(|i| i.kernels.as_ref())
        .collect::<Option<_>>()?;
    let wall: f64 = runs.iter().map(|i| i.wall.as_secs_f64()).sum();
    let node_steps: u64 = runs.iter().map(|i| i.node_steps).sum();
    let mut names: Vec<&'static str> = Vec::new();
    for t in &times {
        for k in &t.kernels {
            if !names.contains(&k.kernel) {
                names.push(k.kernel);
            }
        }
    }
    let profile = names
        .into_iter()
        .map(|name| {
            let of = |t: &KernelTimes| t.kernels.iter().find(|k| k.kernel == name).cloned();
            let repeat_s: Vec<f64> = times
                .iter()
                .map(|t| of(t).map_or(0.0, |k| k.seconds))
                .collect();
            let dispatches = times
                .iter()
                .filter_map(|t| of(t))
                .map(|k| k.dispatches)
                .sum();
            let total: f64 = repeat_s.iter().sum();
            KernelProfile {
                kernel: name.to_string(),
                ns_per_node_step: total * 1e9 / (node_steps.max(1) as f64),
                fraction_of_wall: total / wall.max(1e-12),
                dispatches,
                repeat_s,
            }
        })
        .collect();
    Some(profile)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// A first guess of node-steps/s before anything was measured (only sizes the
/// calibration run).
fn guess(backend: Backend) -> f64 {
    match backend {
        Backend::Reference => 5e6,
        Backend::Cpu => 1e8,
        Backend::Gpu => 2e7,
    }
}

/// Simulated time a benchmark run may cover from the initial curves: a tenth of the
/// flower's lifetime `A_0 / (2 pi) ~ 0.5`, so the curves stay smooth and far from
/// extinction; a point that needs more steps restarts from the initial curves.
pub const T_BUDGET: f64 = 0.05;

/// Fewest steps in one timed repeat (where the time budget allows): a backend streams its
/// resident state through the cache once per `advance` call, which a single step per call
/// would exaggerate; a real run advances many steps per output time.
pub const MIN_STEPS: u64 = 5;

/// Steps after the warm-up step that fit into the time budget of one run at `tau = h^2`.
pub fn room(nodes: usize) -> u64 {
    ((T_BUDGET * (nodes as f64).powi(2))
        .floor()
        .min(u64::MAX as f64) as u64)
        .saturating_sub(1)
        .max(1)
}

/// Measures one point; `rate` is the best current estimate of this backend's rate.
fn measure(
    solver: &mut Solver,
    cfg: &BenchConfig,
    curves: usize,
    nodes: usize,
    rate: f64,
    flow: Flow,
) -> Result<Record> {
    let work = curves as f64 * nodes as f64;
    let h = 1.0 / nodes as f64;
    let tau = h * h;
    let room = room(nodes);
    // Calibration: a warm-up step and about a quarter of a repeat.
    let c = ((0.25 * cfg.repeat_s * rate / work).round() as u64).clamp(1, room);
    let mut ens = ensemble(curves, nodes, tau, 0, flow)?;
    let cal = time_steps(solver, &mut ens, c, 1)?;
    drop(ens);
    let r = cal[0].node_steps as f64 / cal[0].wall.as_secs_f64().max(1e-9);
    let steps = ((cfg.repeat_s * r / work).round() as u64).clamp(MIN_STEPS.min(room), room);
    let per_run = ((room / steps) as usize).max(1);
    let mut runs = Vec::with_capacity(cfg.repeats);
    while runs.len() < cfg.repeats {
        let k = per_run.min(cfg.repeats - runs.len());
        let mut ens = ensemble(curves, nodes, tau, 0, flow)?;
        runs.extend(time_steps(solver, &mut ens, steps, k)?);
    }
    let secs: Vec<f64> = runs.iter().map(|i| i.wall.as_secs_f64()).collect();
    let med = median(secs.clone());
    let node_steps = runs[0].node_steps;
    // CPU time is accounted at scheduler ticks: only trust it summed over >= 50 ms.
    let cpu: Option<f64> = runs.iter().map(|i| i.cpu.map(|c| c.as_secs_f64())).sum();
    let total_steps: u64 = runs.iter().map(|i| i.node_steps).sum();
    let node_steps_per_cpu_s = cpu
        .filter(|_| secs.iter().sum::<f64>() >= 0.05)
        .map(|c| total_steps as f64 / c.max(1e-12));
    Ok(Record {
        flow: flow.name(),
        forcing: flow.forcing(),
        backend: solver.backend(),
        precision: solver.precision(),
        positions: solver.positions(),
        curves,
        nodes,
        node_steps_per_s: node_steps as f64 / med.max(1e-12),
        node_steps_per_cpu_s,
        ratio_vs_reference: None,
        ratio_vs_mcf: None,
        median_s: med,
        repeat_s: secs,
        steps_per_repeat: steps,
        tau,
        device: solver.device(),
        profile: kernel_profile(&runs),
    })
}

/// One line of progress or of the table.
pub enum Row<'a> {
    Measured(&'a Record),
    Skipped(&'a Skipped),
    /// A remark that is not a point (e.g. why `--profile` times nothing).
    Note(&'a str),
}

/// Measures the grid of `cfg`; `progress` sees every point as soon as it is done.
pub fn run(cfg: &BenchConfig, progress: &mut dyn FnMut(Row)) -> BenchReport {
    let mut records: Vec<Record> = Vec::new();
    let mut skipped = Vec::new();
    let mut adapter = String::from("none (the GPU backend was not asked for)");
    let mut profile_unavailable: Option<String> = None;
    let mut skip = |s: Skipped, progress: &mut dyn FnMut(Row)| {
        progress(Row::Skipped(&s));
        skipped.push(s);
    };
    for &precision in &cfg.precisions {
        for &backend in &cfg.backends {
            let positions = cfg.positions.unwrap_or_else(|| {
                default_positions(backend, precision).unwrap_or(Positions::plain(precision))
            });
            let at = |flow: Flow, curves, nodes, reason| Skipped {
                flow: flow.name(),
                backend,
                precision,
                positions,
                curves,
                nodes,
                reason,
            };
            let mut solver = match Solver::with_positions(backend, precision, positions) {
                Ok(s) => s,
                Err(e) => {
                    if backend == Backend::Gpu {
                        adapter = format!("unavailable: {e}");
                    }
                    for &flow in &cfg.flows {
                        for &curves in &cfg.curves {
                            for &nodes in &cfg.nodes {
                                let reason = format!("backend unavailable: {e}");
                                skip(at(flow, curves, nodes, reason), progress);
                            }
                        }
                    }
                    continue;
                }
            };
            if backend == Backend::Gpu {
                adapter = solver.device();
                if cfg.profile
                    && let Err(why) = solver.enable_profiling()
                    && profile_unavailable.is_none()
                {
                    // Said once; the points are measured as without --profile.
                    progress(Row::Note(&format!("--profile: {why}; benching without it")));
                    profile_unavailable = Some(why);
                }
            }
            for &flow in &cfg.flows {
                let mut rate = guess(backend);
                for &nodes in &cfg.nodes {
                    for &curves in &cfg.curves {
                        // Saturating: any product over the limit is skipped, none wraps.
                        let work = curves.saturating_mul(nodes);
                        let step_s = work as f64 / rate;
                        let repeat_s = step_s * MIN_STEPS.min(room(nodes)) as f64;
                        let reason = if work > cfg.max_total_nodes {
                            Some(format!(
                                "{work} nodes exceed this mode's {} node limit",
                                cfg.max_total_nodes
                            ))
                        } else if repeat_s > cfg.max_repeat_s {
                            Some(format!(
                                "a repeat would take ~{repeat_s:.1} s (> {} s time box)",
                                cfg.max_repeat_s
                            ))
                        } else {
                            None
                        };
                        if let Some(reason) = reason {
                            skip(at(flow, curves, nodes, reason), progress);
                            continue;
                        }
                        match measure(&mut solver, cfg, curves, nodes, rate, flow) {
                            Ok(mut rec) => {
                                rate = rec.node_steps_per_s;
                                let same = |r: &&Record| {
                                    r.precision == precision
                                        && r.positions == positions
                                        && r.curves == curves
                                        && r.nodes == nodes
                                };
                                if backend == Backend::Reference {
                                    rec.ratio_vs_reference = Some(1.0);
                                } else if let Some(r) = records.iter().find(|r| {
                                    same(r) && r.backend == Backend::Reference && r.flow == rec.flow
                                }) {
                                    rec.ratio_vs_reference =
                                        Some(rec.node_steps_per_s / r.node_steps_per_s);
                                }
                                if flow.is_mcf() {
                                    rec.ratio_vs_mcf = Some(1.0);
                                } else if let Some(r) = records.iter().find(|r| {
                                    same(r) && r.backend == backend && r.flow == Flow::Mcf.name()
                                }) {
                                    rec.ratio_vs_mcf =
                                        Some(rec.node_steps_per_s / r.node_steps_per_s);
                                }
                                progress(Row::Measured(&rec));
                                records.push(rec);
                            }
                            Err(e) => {
                                skip(at(flow, curves, nodes, format!("failed: {e}")), progress)
                            }
                        }
                    }
                }
            }
        }
    }
    BenchReport {
        records,
        skipped,
        machine: machine(),
        adapter,
        profile_unavailable,
        threads: rayon::current_num_threads(),
        quick: false,
    }
}

/// The header of the table.
pub fn table_header() -> String {
    format!(
        "{:<15} {:<10} {:<7} {:>6} {:>5} {:>12} {:>9} {:>8} {:>10} {:>7} {:>9}  {}",
        "flow",
        "backend",
        "prec",
        "B",
        "J",
        "M nodestep/s",
        "vs ref",
        "vs mcf",
        "M/CPU-s",
        "steps",
        "median s",
        "device / note"
    )
}

/// One line of the table (a profiled GPU point adds one indented line per kernel).
pub fn table_row(row: &Row) -> String {
    match row {
        Row::Measured(r) => {
            let mut line = measured_row(r);
            for k in r.profile.iter().flatten() {
                line.push_str(&format!(
                    "\n{:<10} {:>7.2} ns/node-step on the device, {:5.1}% of wall  ({} dispatches timed)",
                    format!("  {}", k.kernel),
                    k.ns_per_node_step,
                    100.0 * k.fraction_of_wall,
                    k.dispatches
                ));
            }
            line
        }
        Row::Note(n) => n.to_string(),
        Row::Skipped(s) => format!(
            "{:<15} {:<10} {:<7} {:>6} {:>5} {:>12} {:>9} {:>8} {:>10} {:>7} {:>9}  skipped: {}",
            s.flow,
            s.backend.name(),
            precision_label(s.precision, s.positions),
            s.curves,
            s.nodes,
            "-",
            "-",
            "-",
            "-",
            "-",
            "-",
            s.reason
        ),
    }
}

fn measured_row(r: &Record) -> String {
    format!(
        "{:<15} {:<10} {:<7} {:>6} {:>5} {:>12.2} {:>9} {:>8} {:>10} {:>7} {:>9.4}  {}",
        r.flow,
        r.backend.name(),
        precision_label(r.precision, r.positions),
        r.curves,
        r.nodes,
        r.node_steps_per_s / 1e6,
        r.ratio_vs_reference
            .map_or("-".to_string(), |x| format!("{x:.2}x")),
        r.ratio_vs_mcf
            .map_or("-".to_string(), |x| format!("{x:.2}x")),
        r.node_steps_per_cpu_s
            .map_or("-".to_string(), |x| format!("{:.2}", x / 1e6)),
        r.steps_per_repeat,
        r.median_s,
        r.device
    )
}

/// `f32`, `f64`, or `f32/f64`, `f32/fixed` for f32 arithmetic on f64 or fixed-point
/// positions.
fn precision_label(precision: Precision, positions: Positions) -> String {
    if positions.is_plain(precision) {
        precision.name().to_string()
    } else {
        format!("{}/{}", precision.name(), positions.name())
    }
}
