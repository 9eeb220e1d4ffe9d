//! The time-stepping API shared by every backend: an [`Ensemble`] of curves, each with its
//! own time step and end time, advanced by a [`Solver`] to a list of output times.
//!
//! Callers (the CLI, tests, benches) never care which backend runs: the clear CPU
//! reference, the fast CPU backend, or the GPU. Each backend is an [`Engine`] that keeps
//! the state where it computes (GPU buffers, interleaved CPU chunks) and only hands back
//! per-curve diagnostics at output times, and full polygons when asked.

use std::time::{Duration, Instant};

use rayon::prelude::*;

use crate::cpu::update::{Limits, StepDiagnostics, classify, measure};
use crate::curve::Batch;
use crate::error::{Error, InvalidTau, Result};
use crate::real::{Precision, Real};
use crate::scheme::{SolveFailure, Workspace};
use crate::status::Status;

/// Which implementation advances the curves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// The clear CPU reference (`src/cpu/`), one curve after another on one thread.
    Reference,
    /// The fast CPU backend, all cores.
    Cpu,
    /// The wgpu backend.
    Gpu,
}

impl Backend {
    pub fn name(self) -> &'static str {
        match self {
            Backend::Reference => "reference",
            Backend::Cpu => "cpu",
            Backend::Gpu => "gpu",
        }
    }
}

impl std::str::FromStr for Backend {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "reference" => Ok(Backend::Reference),
            "cpu" => Ok(Backend::Cpu),
            "gpu" => Ok(Backend::Gpu),
            other => Err(format!(
                "unknown backend `{other}` (expected gpu, cpu or reference)"
            )),
        }
    }
}

impl std::fmt::Display for Backend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Time step and length of the run of one curve.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CurveParams {
    pub tau: f64,
    /// Number of steps to the end time: `ceil(t_end / tau)` (to within 1e-9 steps).
    pub steps: u64,
}

impl CurveParams {
    pub fn new(tau: f64, t_end: f64) -> std::result::Result<Self, InvalidTau> {
        if !(tau.is_finite() && tau > 0.0) {
            return Err(InvalidTau { tau });
        }
        let steps = (t_end / tau - 1e-9).ceil().max(0.0) as u64;
        Ok(CurveParams { tau, steps })
    }

    pub fn t_end(&self) -> f64 {
        self.steps as f64 * self.tau
    }
}

/// Where one curve stands.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CurveState {
    /// Completed steps.
    pub step: u64,
    #[serde(with = "status_serde")]
    pub status: Status,
    /// The step at which the status became final (0 while running).
    pub status_step: u64,
    pub area0: f64,
    pub area: f64,
    pub length: f64,
    pub min_edge: f64,
    pub max_edge: f64,
    /// `max_j |kappa_j|` of the last step's discrete curvature (0 before the first step).
    pub max_curvature: f64,
    /// Largest mesh ratio seen so far, initial polygon included.
    pub max_mesh_ratio: f64,
}

mod status_serde {
    use crate::status::Status;
    use serde::{Deserialize, Deserializer, Serializer};
    pub fn serialize<S: Serializer>(s: &Status, ser: S) -> Result<S::Ok, S::Error> {
        ser.serialize_str(s.label())
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(de: D) -> Result<Status, D::Error> {
        let s = String::deserialize(de)?;
        Status::from_label(&s).ok_or_else(|| serde::de::Error::custom(format!("bad status {s}")))
    }
}

impl CurveState {
    /// The state of a curve before its first step.
    pub fn initial(polygon: &[[f64; 2]]) -> Self {
        let d = measure(polygon, 0.0);
        CurveState {
            step: 0,
            status: Status::Running,
            status_step: 0,
            area0: d.area,
            area: d.area,
            length: d.length,
            min_edge: d.min_edge,
            max_edge: d.max_edge,
            max_curvature: 0.0,
            max_mesh_ratio: d.max_edge / d.min_edge,
        }
    }

    pub fn mesh_ratio(&self) -> f64 {
        self.max_edge / self.min_edge
    }

    /// Simulated time of the curve.
    pub fn t(&self, p: &CurveParams) -> f64 {
        self.step as f64 * p.tau
    }

    /// Records the diagnostics of a completed step and decides the status (shared by the
    /// CPU backends; the GPU's `update` kernel does the same).
    pub fn record<T: Real>(
        &mut self,
        d: &StepDiagnostics<T>,
        nodes: usize,
        params: &CurveParams,
        limits: &Limits,
    ) {
        self.step += 1;
        self.area = d.area.f64();
        self.length = d.length.f64();
        self.min_edge = d.min_edge.f64();
        self.max_edge = d.max_edge.f64();
        self.max_curvature = d.max_curvature.f64();
        let ratio = self.max_edge / self.min_edge;
        if ratio > self.max_mesh_ratio {
            self.max_mesh_ratio = ratio;
        }
        let status = classify(d, nodes, T::of(self.area0), T::of(params.tau), limits);
        if let Some(s) = status {
            self.freeze(s);
        } else if self.step >= params.steps {
            self.freeze(Status::Done);
        }
    }

    /// Marks a failed solve at the step being attempted.
    pub fn fail_solve(&mut self, f: SolveFailure) {
        let _ = f;
        self.status = Status::Singular;
        self.status_step = self.step + 1;
    }

    fn freeze(&mut self, s: Status) {
        self.status = s;
        self.status_step = self.step;
    }
}

/// Curves with their time steps and states; positions are kept in f64 on the host.
#[derive(Clone, Debug, PartialEq)]
pub struct Ensemble {
    pub batch: Batch<f64>,
    pub params: Vec<CurveParams>,
    pub states: Vec<CurveState>,
}

impl Ensemble {
    /// An ensemble of validated curves, each with its own `tau` and end time.
    pub fn new(batch: Batch<f64>, params: Vec<CurveParams>) -> Result<Self> {
        assert_eq!(batch.len(), params.len(), "one CurveParams per curve");
        for (curve, p) in params.iter().enumerate() {
            if !(p.tau.is_finite() && p.tau > 0.0) {
                return Err(Error::Tau {
                    curve,
                    source: InvalidTau { tau: p.tau },
                });
            }
        }
        let states = batch.iter().map(CurveState::initial).collect();
        Ok(Ensemble {
            batch,
            params,
            states,
        })
    }

    /// Every curve with the same `tau` and end time.
    pub fn uniform(batch: Batch<f64>, tau: f64, t_end: f64) -> Result<Self> {
        let p = CurveParams::new(tau, t_end).map_err(|source| Error::Tau { curve: 0, source })?;
        let n = batch.len();
        Self::new(batch, vec![p; n])
    }

    pub fn len(&self) -> usize {
        self.batch.len()
    }

    pub fn is_empty(&self) -> bool {
        self.batch.is_empty()
    }

    /// The latest end time of all curves.
    pub fn t_end(&self) -> f64 {
        self.params
            .iter()
            .map(CurveParams::t_end)
            .fold(0.0, f64::max)
    }

    /// Steps curve `i` has to have completed at time `t`.
    pub fn steps_at(&self, i: usize, t: f64) -> u64 {
        let p = &self.params[i];
        ((t / p.tau + 1e-9).floor().max(0.0) as u64).min(p.steps)
    }

    pub fn running(&self) -> usize {
        self.states
            .iter()
            .filter(|s| s.status == Status::Running)
            .count()
    }
}

/// What a run records and how it checks curves.
#[derive(Clone, Debug, Default)]
pub struct RunConfig {
    /// Times at which the observer sees the ensemble (the end time is always added).
    pub output_times: Vec<f64>,
    /// Read back full polygons at every output time.
    pub positions_at_outputs: bool,
    pub limits: Limits,
}

impl RunConfig {
    /// Output times `k * every` up to `t_end`, plus `t_end`.
    pub fn every(every: Option<f64>, t_end: f64) -> Vec<f64> {
        let mut v = Vec::new();
        if let Some(dt) = every.filter(|d| *d > 0.0 && d.is_finite()) {
            let mut k = 1u64;
            while (k as f64) * dt < t_end * (1.0 - 1e-12) {
                v.push(k as f64 * dt);
                k += 1;
            }
        }
        v.push(t_end);
        v
    }
}

/// What the observer sees at an output time.
pub struct Checkpoint<'a> {
    pub t: f64,
    pub ensemble: &'a Ensemble,
    /// `true` when `ensemble.batch` holds the current polygons.
    pub positions_current: bool,
}

/// The observer's answer at a checkpoint.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Flow {
    Continue,
    /// Stop now; curves keep their state (status `Running` where unfinished).
    Stop,
}

/// A summary of a run.
#[derive(Clone, Debug)]
pub struct Report {
    pub backend: Backend,
    pub precision: Precision,
    /// The device that ran (adapter name for the GPU, "cpu" otherwise).
    pub device: String,
    pub wall: Duration,
    /// Node-steps done in this run (SPEC §6).
    pub node_steps: u64,
    pub stopped: bool,
}

impl Report {
    pub fn node_steps_per_s(&self) -> f64 {
        self.node_steps as f64 / self.wall.as_secs_f64().max(1e-12)
    }
}

/// A backend: owns the curves' state while it runs.
pub trait Engine {
    /// Takes the ensemble's current state (positions and states).
    fn load(&mut self, ens: &Ensemble, limits: &Limits) -> Result<()>;
    /// Advances every running curve `i` until it has completed `stop[i]` steps or is
    /// frozen; writes the new per-curve states into `states`.
    fn advance(&mut self, stop: &[u64], states: &mut [CurveState]) -> Result<()>;
    /// Writes the current polygons into `batch` (same layout as loaded).
    fn positions(&mut self, batch: &mut Batch<f64>) -> Result<()>;
    /// The device this engine runs on.
    fn device(&self) -> String;
}

/// The front door: one API for every backend and precision.
pub struct Solver {
    backend: Backend,
    precision: Precision,
    positions: Precision,
    engine: Box<dyn Engine>,
}

impl Solver {
    pub fn new(backend: Backend, precision: Precision) -> Result<Self> {
        let engine: Box<dyn Engine> = match (backend, precision) {
            (Backend::Reference, Precision::F64) => Box::new(ReferenceEngine::<f64>::new(false)),
            (Backend::Reference, Precision::F32) => Box::new(ReferenceEngine::<f32>::new(false)),
            (Backend::Cpu, Precision::F64) => {
                Box::new(crate::batched::BatchedEngine::<f64, 8>::new())
            }
            (Backend::Cpu, Precision::F32) => {
                Box::new(crate::batched::BatchedEngine::<f32, 16>::new())
            }
            (Backend::Gpu, Precision::F64) => Box::new(crate::gpu::GpuEngine::<f64>::new()?),
            (Backend::Gpu, Precision::F32) => Box::new(crate::gpu::GpuEngine::<f32>::new()?),
        };
        Ok(Solver {
            backend,
            precision,
            positions: precision,
            engine,
        })
    }

    /// Arithmetic in `precision`, node positions stored and accumulated in `positions`.
    ///
    /// f32 arithmetic with f64 positions keeps the paper's finest L2 entry to three digits
    /// where plain f32 moves it by a few percent (the increment is solved in f32, the
    /// position update `X += d` and the edges are formed in f64; README, GPU backend). It
    /// exists on the GPU backend, which is where f32 pays; the CPU backends run f64 directly.
    pub fn with_positions(
        backend: Backend,
        precision: Precision,
        positions: Precision,
    ) -> Result<Self> {
        if positions == precision {
            return Self::new(backend, precision);
        }
        let engine: Box<dyn Engine> = match (backend, precision, positions) {
            (Backend::Gpu, Precision::F32, Precision::F64) => {
                Box::new(crate::gpu::GpuEngine::<f32, f64>::new()?)
            }
            _ => {
                return Err(Error::Unsupported(format!(
                    "{} arithmetic with {} positions is not available on the {} backend \
                     (only f32 arithmetic with f64 positions, on the GPU backend)",
                    precision, positions, backend
                )));
            }
        };
        Ok(Solver {
            backend,
            precision,
            positions,
            engine,
        })
    }

    /// The precision node positions are stored in (usually the arithmetic precision).
    pub fn positions(&self) -> Precision {
        self.positions
    }

    pub fn backend(&self) -> Backend {
        self.backend
    }

    pub fn precision(&self) -> Precision {
        self.precision
    }

    pub fn device(&self) -> String {
        self.engine.device()
    }

    /// Runs every curve to its end time, stopping at each output time for the observer.
    pub fn run_observed(
        &mut self,
        ens: &mut Ensemble,
        cfg: &RunConfig,
        observer: &mut dyn FnMut(&Checkpoint) -> Flow,
    ) -> Result<Report> {
        let start = Instant::now();
        self.engine.load(ens, &cfg.limits)?;
        let mut times: Vec<f64> = cfg
            .output_times
            .iter()
            .copied()
            .filter(|t| t.is_finite())
            .collect();
        times.push(ens.t_end());
        times.sort_by(f64::total_cmp);
        times.dedup();
        let nodes: Vec<u64> = (0..ens.len()).map(|i| ens.batch.nodes(i) as u64).collect();
        let steps_before: u64 = ens.states.iter().zip(&nodes).map(|(s, n)| s.step * n).sum();
        let mut stopped = false;
        for &t in &times {
            let stop: Vec<u64> = (0..ens.len()).map(|i| ens.steps_at(i, t)).collect();
            self.engine.advance(&stop, &mut ens.states)?;
            if cfg.positions_at_outputs {
                self.engine.positions(&mut ens.batch)?;
            }
            let cp = Checkpoint {
                t,
                ensemble: ens,
                positions_current: cfg.positions_at_outputs,
            };
            if observer(&cp) == Flow::Stop {
                stopped = true;
                break;
            }
        }
        self.engine.positions(&mut ens.batch)?;
        let steps_after: u64 = ens.states.iter().zip(&nodes).map(|(s, n)| s.step * n).sum();
        Ok(Report {
            backend: self.backend,
            precision: self.precision,
            device: self.engine.device(),
            wall: start.elapsed(),
            node_steps: steps_after - steps_before,
            stopped,
        })
    }

    /// Runs every curve to its end time.
    pub fn run(&mut self, ens: &mut Ensemble, cfg: &RunConfig) -> Result<Report> {
        self.run_observed(ens, cfg, &mut |_| Flow::Continue)
    }
}

/// The CPU reference as an engine: each curve stepped by `scheme::Workspace`, in
/// precision `T`; with `parallel`, curves are spread over all cores.
pub struct ReferenceEngine<T> {
    batch: Batch<T>,
    params: Vec<CurveParams>,
    limits: Limits,
    parallel: bool,
}

impl<T: Real> ReferenceEngine<T> {
    pub fn new(parallel: bool) -> Self {
        ReferenceEngine {
            batch: Batch::new(),
            params: Vec::new(),
            limits: Limits::default(),
            parallel,
        }
    }
}

/// Advances one curve (the reference loop shared by both CPU engines).
pub fn advance_curve<T: Real>(
    x: &mut [[T; 2]],
    ws: &mut Workspace<T>,
    params: &CurveParams,
    state: &mut CurveState,
    stop: u64,
    limits: &Limits,
) {
    let tau = T::of(params.tau);
    while state.status == Status::Running && state.step < stop.min(params.steps) {
        match ws.step(x, tau) {
            Ok(d) => state.record(&d, x.len(), params, limits),
            Err(f) => state.fail_solve(f),
        }
    }
    if state.status == Status::Running && state.step >= params.steps {
        state.status = Status::Done;
        state.status_step = state.step;
    }
}

impl<T: Real> Engine for ReferenceEngine<T> {
    fn load(&mut self, ens: &Ensemble, limits: &Limits) -> Result<()> {
        self.batch = ens.batch.convert();
        self.params = ens.params.clone();
        self.limits = *limits;
        Ok(())
    }

    fn advance(&mut self, stop: &[u64], states: &mut [CurveState]) -> Result<()> {
        let offsets = self.batch.offsets().to_vec();
        let limits = self.limits;
        // Split the flat point array into one mutable slice per curve.
        let mut curves: Vec<&mut [[T; 2]]> = Vec::with_capacity(states.len());
        let mut rest = self.batch.points_mut();
        for w in offsets.windows(2) {
            let (head, tail) = rest.split_at_mut((w[1] - w[0]) as usize);
            curves.push(head);
            rest = tail;
        }
        let params = &self.params;
        let work = |i: usize, x: &mut [[T; 2]], state: &mut CurveState| {
            let mut ws = Workspace::new(x.len());
            advance_curve(x, &mut ws, &params[i], state, stop[i], &limits);
        };
        if self.parallel {
            curves
                .par_iter_mut()
                .zip(states.par_iter_mut())
                .enumerate()
                .for_each(|(i, (x, state))| work(i, x, state));
        } else {
            for (i, (x, state)) in curves.iter_mut().zip(states.iter_mut()).enumerate() {
                work(i, x, state);
            }
        }
        Ok(())
    }

    fn positions(&mut self, batch: &mut Batch<f64>) -> Result<()> {
        for (dst, src) in batch.points_mut().iter_mut().zip(self.batch.points()) {
            *dst = [src[0].f64(), src[1].f64()];
        }
        Ok(())
    }

    fn device(&self) -> String {
        if self.parallel {
            format!("cpu ({} threads)", rayon::current_num_threads())
        } else {
            "cpu (1 thread)".into()
        }
    }
}
