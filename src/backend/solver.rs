//! The time-stepping API shared by every backend: an [`Ensemble`] of curves, each with its
//! own time step and end time, advanced by a [`Solver`] to a list of output times.
//!
//! Callers (the CLI, tests, benches) never care which backend runs: the clear CPU
//! reference, the fast CPU backend, or the GPU. Each backend is an [`Engine`] that keeps
//! the state where it computes (GPU buffers, interleaved CPU chunks) and only hands back
//! per-curve diagnostics at output times, and full polygons when asked.

use std::time::{Duration, Instant};

use rayon::prelude::*;

use crate::backend::reference::ReferenceEngine;
use crate::backend::{Backend, Engine};
use crate::model::error::{Error, Result};
use crate::model::real::{Positions, Precision};
use crate::model::record::Limits;
use crate::model::state::Ensemble;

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

/// How [`Solver::new`] stores positions on `backend` in `precision`: plainly, except f32
/// arithmetic on the GPU, which gets f64 positions where the adapter has f64 and
/// fixed-point positions where it has not ([`accurate_f32_positions`]).
pub fn default_positions(backend: Backend, precision: Precision) -> Result<Positions> {
    Ok(match (backend, precision) {
        (Backend::Gpu, Precision::F32) => {
            accurate_f32_positions(crate::backend::gpu::GpuContext::shared()?.has_f64)
        }
        _ => Positions::plain(precision),
    })
}

/// The accurate storage for f32 arithmetic on a device with or without f64: f64, or the
/// portable fixed point.
pub fn accurate_f32_positions(device_has_f64: bool) -> Positions {
    if device_has_f64 {
        Positions::F64
    } else {
        Positions::Fixed
    }
}

/// The front door: one API for every backend and precision.
///
/// A circle of radius `R0` shrinks under curve-shortening flow with radius
/// `R(t) = sqrt(R0^2 - 2t)`. Here `J = 64` nodes and `tau = 1e-3` to `t = 0.1`:
///
/// ```
/// use bgn_ensemble::{Backend, Batch, Ensemble, Precision, RunConfig, Shape, Solver, Status};
///
/// let (r0, t_end) = (1.0, 0.1);
/// let mut batch = Batch::new();
/// batch.push(&Shape::Circle { radius: r0, centre: [0.5, -0.25] }.sample(64))?;
/// let mut ens = Ensemble::uniform(batch, 1e-3, t_end)?;
/// let mut solver = Solver::new(Backend::Reference, Precision::F64)?;
/// solver.run(&mut ens, &RunConfig::default())?;
/// assert_eq!(ens.states[0].status, Status::Done);
///
/// // The radius from the mean distance of the nodes to the centre.
/// let x = ens.batch.curve(0);
/// let r = x.iter().map(|p| (p[0] - 0.5).hypot(p[1] + 0.25)).sum::<f64>() / x.len() as f64;
/// let exact = (r0 * r0 - 2.0 * t_end).sqrt();
/// // The scheme is O(h^2) in space and O(tau) in time: with h = 2 pi R / J ~ 0.09 and
/// // tau = 1e-3 neither error exceeds about 1e-3 relative (measured: 9e-5, the polygon
/// // stays equidistributed on a circle). A wrong rate (R^2 = R0^2 - c t, c != 2) would
/// // miss by 1e-2 or more.
/// assert!((r - exact).abs() <= 1e-3 * exact, "r = {r}, exact {exact}");
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct Solver {
    backend: Backend,
    precision: Precision,
    positions: Positions,
    engine: Box<dyn Engine>,
    /// Asked between slices of steps: `true` stops the run ([`Solver::set_interrupt`]).
    interrupt: Option<fn() -> bool>,
    /// Steps per slice, adapted so that a slice takes about [`SLICE_S`].
    slice_steps: u64,
}

/// The wall time of one slice of steps when the solver can be interrupted: how long a
/// stop request waits at most (plus one slice's variation).
pub const SLICE_S: f64 = 0.1;

impl Solver {
    /// A solver on `backend` computing in `precision`, with positions stored as
    /// [`default_positions`] says: plainly, except f32 on the GPU, which keeps positions,
    /// area and length in f64 where the adapter has f64 and in fixed point where not.
    pub fn new(backend: Backend, precision: Precision) -> Result<Self> {
        Self::with_positions(backend, precision, default_positions(backend, precision)?)
    }

    /// Positions stored plainly in `precision`.
    fn plain(backend: Backend, precision: Precision) -> Result<Self> {
        let engine: Box<dyn Engine> = match (backend, precision) {
            (Backend::Reference, Precision::F64) => Box::new(ReferenceEngine::<f64>::new(false)),
            (Backend::Reference, Precision::F32) => Box::new(ReferenceEngine::<f32>::new(false)),
            (Backend::Cpu, Precision::F64) => {
                Box::new(crate::backend::batched::BatchedEngine::<f64, 8>::new())
            }
            (Backend::Cpu, Precision::F32) => {
                Box::new(crate::backend::batched::BatchedEngine::<f32, 16>::new())
            }
            (Backend::Gpu, Precision::F64) => {
                Box::new(crate::backend::gpu::FlowGroups::<f64>::new()?)
            }
            (Backend::Gpu, Precision::F32) => {
                Box::new(crate::backend::gpu::FlowGroups::<f32>::new()?)
            }
        };
        Ok(Solver {
            backend,
            precision,
            positions: Positions::plain(precision),
            engine,
            interrupt: None,
            slice_steps: 1,
        })
    }

    /// Arithmetic in `precision`, node positions stored (and area and length summed) as
    /// `positions` says (`kernels::position`).
    ///
    /// With f32 arithmetic, f64 or fixed-point positions keep the paper's finest L2 entry
    /// to three digits where plain f32 moves it by a few percent (the increment is solved
    /// in f32; the position update `X += d`, the edges, area and length are exact or f64).
    /// They exist on the GPU, where f32 pays, and on the reference backend, which checks
    /// them; the fast CPU backend runs f32 plainly or f64 directly.
    pub fn with_positions(
        backend: Backend,
        precision: Precision,
        positions: Positions,
    ) -> Result<Self> {
        use crate::backend::gpu::FlowGroups;
        use crate::kernels::position::Fixed;
        if positions.is_plain(precision) {
            return Self::plain(backend, precision);
        }
        let engine: Box<dyn Engine> = match (backend, precision, positions) {
            (Backend::Gpu, Precision::F32, Positions::F64) => {
                Box::new(FlowGroups::<f32, [f64; 2]>::new()?)
            }
            (Backend::Gpu, Precision::F32, Positions::Fixed) => {
                Box::new(FlowGroups::<f32, Fixed>::new()?)
            }
            (Backend::Reference, Precision::F32, Positions::F64) => {
                Box::new(ReferenceEngine::<f32, [f64; 2]>::new(false))
            }
            (Backend::Reference, Precision::F32, Positions::Fixed) => {
                Box::new(ReferenceEngine::<f32, Fixed>::new(false))
            }
            _ => {
                return Err(Error::Unsupported(format!(
                    "{precision} arithmetic with {positions} positions is not available on the \
                     {backend} backend (f32 arithmetic with f64 or fixed positions runs on the \
                     gpu and reference backends)"
                )));
            }
        };
        Ok(Solver {
            backend,
            precision,
            positions,
            engine,
            interrupt: None,
            slice_steps: 1,
        })
    }

    /// At an output time: a curve-diffusion curve that is running, or took its last step
    /// since `before` (its steps at the previous output time), and whose polygon
    /// intersects itself is frozen as `failed: self-intersection` (that flow does not keep
    /// curves embedded; the others do). Fetches the positions when there is such a curve
    /// and says so.
    fn check_embedded(&mut self, ens: &mut Ensemble, before: &[u64]) -> Result<bool> {
        use crate::model::{flow::Flow, status::Status};
        let watched: Vec<usize> = (0..ens.len())
            .filter(|&i| {
                let s = &ens.states[i];
                ens.params[i].flow == Flow::CurveDiffusion
                    && (s.status == Status::Running
                        || (s.status == Status::Done && s.step > before[i]))
            })
            .collect();
        if watched.is_empty() {
            return Ok(false);
        }
        self.engine.positions(&mut ens.batch)?;
        // On all cores: one curve's test takes O(J log J) and there may be many curves.
        let batch = &ens.batch;
        let crossed: Vec<usize> = watched
            .into_par_iter()
            .filter(|&i| crate::model::curve::first_self_intersection(batch.curve(i)).is_some())
            .collect();
        for i in crossed {
            ens.states[i].fail_self_intersection();
        }
        Ok(true)
    }

    /// From now on, runs advance in slices of about [`SLICE_S`] seconds and ask `asked`
    /// between them; when it says `true` the run stops there, between output times, with
    /// every curve's state and positions current (`Report::stopped`). The engines keep no
    /// state besides positions and `CurveState`, so a run continued from there gives the
    /// same numbers as one never stopped (tests/hostile.rs checks it on every backend).
    pub fn set_interrupt(&mut self, asked: fn() -> bool) {
        self.interrupt = Some(asked);
    }

    /// How node positions are stored (usually plainly in the arithmetic precision).
    pub fn positions(&self) -> Positions {
        self.positions
    }

    /// The backend that runs.
    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// The arithmetic precision.
    pub fn precision(&self) -> Precision {
        self.precision
    }

    /// The device the engine runs on.
    pub fn device(&self) -> String {
        self.engine.device()
    }

    /// Records the device time of each kernel from now on (GPU timestamp queries), or says
    /// why not (a CPU backend, an adapter without `TIMESTAMP_QUERY`). Profiling changes how
    /// the GPU engine records its passes (one per dispatch), so a profiled rate is not
    /// the unprofiled one.
    pub fn enable_profiling(&mut self) -> std::result::Result<(), String> {
        self.engine.enable_profiling()
    }

    /// The kernel times of each `advance` of the engine since the last call, oldest first
    /// (one per output time of a run, including the final end time; empty when not
    /// profiling).
    pub fn take_profile(&mut self) -> Vec<crate::backend::KernelTimes> {
        self.engine.take_profile()
    }

    /// Hands `ens` to the engine (on the GPU: uploads it) for [`Solver::advance_loaded`], so
    /// that a loop driven from outside the crate (the Python `Solver`) steps a resident
    /// batch without loading it again. `ens.batch` is stale from then on until
    /// [`Solver::fetch_positions`]; `ens.states` stays current.
    pub fn load(&mut self, ens: &Ensemble, limits: &Limits) -> Result<()> {
        self.engine.load(ens, limits)
    }

    /// Advances every running curve of the batch last loaded (by [`Solver::load`] or a run)
    /// until it has completed `stop[i]` steps or is frozen, with `ens.states` current after.
    /// With an interrupt set ([`Solver::set_interrupt`]) it goes in slices and returns
    /// `true` when asked to stop.
    pub fn advance_loaded(&mut self, ens: &mut Ensemble, stop: &[u64]) -> Result<bool> {
        match self.interrupt {
            None => self.engine.advance(stop, &mut ens.states).map(|()| false),
            Some(asked) => self.advance_in_slices(stop, ens, asked),
        }
    }

    /// Writes the loaded batch's current polygons into `ens.batch`.
    pub fn fetch_positions(&mut self, ens: &mut Ensemble) -> Result<()> {
        self.engine.positions(&mut ens.batch)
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
        // Steps at the previous output time, kept only where curve diffusion runs.
        let diffusion = crate::model::flow::Flow::CurveDiffusion;
        let mut before: Option<Vec<u64>> = ens
            .params
            .iter()
            .any(|p| p.flow == diffusion)
            .then(|| ens.states.iter().map(|s| s.step).collect());
        for &t in &times {
            let stop: Vec<u64> = (0..ens.len()).map(|i| ens.steps_at(i, t)).collect();
            if self.advance_loaded(ens, &stop)? {
                stopped = true;
                break;
            }
            let checked = match &mut before {
                Some(b) => {
                    let checked = self.check_embedded(ens, b)?;
                    b.iter_mut().zip(&ens.states).for_each(|(b, s)| *b = s.step);
                    checked
                }
                None => false,
            };
            if cfg.positions_at_outputs && !checked {
                self.engine.positions(&mut ens.batch)?;
            }
            let cp = Checkpoint {
                t,
                ensemble: ens,
                positions_current: cfg.positions_at_outputs || checked,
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

    /// Advances every curve to `stop` in slices of about [`SLICE_S`] seconds, asking
    /// `asked` before each; returns whether it asked to stop.
    fn advance_in_slices(
        &mut self,
        stop: &[u64],
        ens: &mut Ensemble,
        asked: fn() -> bool,
    ) -> Result<bool> {
        loop {
            let left = ens
                .states
                .iter()
                .zip(&ens.params)
                .zip(stop)
                .any(|((s, p), &stop)| s.takes_step(p, stop));
            if !left {
                return Ok(false);
            }
            if asked() {
                return Ok(true);
            }
            let n = self.slice_steps;
            let target: Vec<u64> = ens
                .states
                .iter()
                .zip(stop)
                .map(|(s, &stop)| stop.min(s.step.saturating_add(n)))
                .collect();
            let started = Instant::now();
            self.engine.advance(&target, &mut ens.states)?;
            let took = started.elapsed().as_secs_f64();
            // Aim at SLICE_S, changing by at most 4x per slice (timings are noisy).
            let scale = (SLICE_S / took.max(1e-6)).clamp(0.25, 4.0);
            self.slice_steps = ((n as f64 * scale) as u64).max(1);
        }
    }

    /// Runs every curve to its end time.
    pub fn run(&mut self, ens: &mut Ensemble, cfg: &RunConfig) -> Result<Report> {
        self.run_observed(ens, cfg, &mut |_| Flow::Continue)
    }
}
