//! The fast CPU backend (`Backend::Cpu`): the reference algorithm run across curves.
//!
//! Curves are grouped by node count `J` into chunks of `W` curves stored interleaved
//! (structure of arrays, node-major, lane = curve: `x[j][l]` is node `j` of the chunk's
//! curve `l`), so that every operation of a step is one SIMD instruction over `W` curves
//! ([`step`]). A partial chunk is padded with inactive lanes (a regular polygon that is
//! never moved). Chunks go to all cores with rayon; a chunk runs every step up to its stop
//! step in one go, so its state and scratch stay in cache: the working set of a chunk is
//! `14 W J` values (positions, edge lengths and the solve's scratch): 224 KiB at `J = 256`
//! (f64, `W = 8`, or f32, `W = 16`), within the 1 MiB L2 of this machine's cores up to
//! `J ~ 1100`.
//!
//! Mean curvature flow and forced flow share chunks; area-preserving curves and
//! curve-diffusion curves have chunks of their own (`Kind`). Curve diffusion takes its
//! own step ([`diffusion`]: the 3x3-block system, the port's elimination with fewer
//! operations per lane, `19 W J` values of scratch a chunk).
//!
//! Within a `J` group curves are ordered by their number of steps, so a chunk's lanes
//! finish at about the same time; a lane that is frozen (done, failed, extinct) or has
//! reached its stop step keeps being computed with the others but is never changed, and
//! nothing crosses lanes, so it cannot affect them. Statuses are decided per lane after
//! every step by `CurveState::record`, exactly as the reference does.
//!
//! The step kernel ([`step`]) is compiled three times, for AVX-512, AVX2+FMA and the
//! baseline, and picked at run time ([`Isa::detect`]), so the crate needs no
//! `-C target-cpu`. The results do not depend on the choice, nor on a curve's lane: the
//! arithmetic is the same IEEE operations in the same order in every variant.
//!
//! This module must never change the clear reference (the ports in `src/kernels/`).

pub mod diffusion;
pub mod step;

use std::sync::Mutex;

use rayon::prelude::*;

use crate::backend::Engine;
use crate::model::curve::Batch;
use crate::model::error::{CurveProblem, Error, Result};
use crate::model::flow::Flow;
use crate::model::real::Real;
use crate::model::record::{Limits, StepDiagnostics};
use crate::model::state::{CurveParams, CurveState};
use step::Row;

/// The instruction set the step kernel is compiled for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Isa {
    /// `avx512f` (with `avx2`, `fma`): 512-bit vectors.
    Avx512,
    /// `avx2` and `fma`: 256-bit vectors.
    Avx2,
    /// Whatever the target is compiled for (SSE2 on x86-64).
    Baseline,
}

impl Isa {
    /// The widest variant this CPU runs.
    pub fn detect() -> Isa {
        [Isa::Avx512, Isa::Avx2]
            .into_iter()
            .find(|i| i.available())
            .unwrap_or(Isa::Baseline)
    }

    /// Whether this CPU can run the variant.
    pub fn available(self) -> bool {
        match self {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => {
                is_x86_feature_detected!("avx512f")
                    && is_x86_feature_detected!("avx2")
                    && is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"),
            #[cfg(not(target_arch = "x86_64"))]
            Isa::Avx512 | Isa::Avx2 => false,
            Isa::Baseline => true,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Isa::Avx512 => "avx512f",
            Isa::Avx2 => "avx2+fma",
            Isa::Baseline => "baseline",
        }
    }
}

/// `W` curves with the same node count, interleaved.
struct Chunk<T, const W: usize> {
    /// Curve index of each lane; `None` for padding.
    curves: [Option<u32>; W],
    tau: Row<T, W>,
    /// The forced flow's `F` of its lanes.
    force: step::Forcing<T, W>,
    /// Which step every lane takes.
    kind: Kind,
    x: Vec<Row<T, W>>,
    y: Vec<Row<T, W>>,
}

/// The step of a chunk: mean curvature flow and forced flow share chunks (`step::step`);
/// the area-preserving flow (`step::step` with its second right-hand side) and curve
/// diffusion (`diffusion::step`, the 3x3-block system) have chunks of their own.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Kind {
    Mcf,
    AreaPreserving,
    Diffusion,
}

impl Kind {
    fn of(flow: Flow) -> Kind {
        match flow {
            Flow::Mcf | Flow::Forced { .. } => Kind::Mcf,
            Flow::AreaPreserving => Kind::AreaPreserving,
            Flow::CurveDiffusion => Kind::Diffusion,
        }
    }
}

/// The scratch of one thread: the BGN step's and curve diffusion's.
struct Scratch<T, const W: usize> {
    bgn: step::Scratch<T, W>,
    diffusion: diffusion::Scratch<T, W>,
}

impl<T: Real, const W: usize> Default for Scratch<T, W> {
    fn default() -> Self {
        Scratch {
            bgn: step::Scratch::default(),
            diffusion: diffusion::Scratch::default(),
        }
    }
}

/// What one lane carries through an `advance` call.
#[derive(Clone, Copy, Debug)]
struct Lane {
    params: CurveParams,
    state: CurveState,
    stop: u64,
}

/// The fast batched CPU engine in precision `T` with `W` lanes per chunk, a multiple of
/// the SIMD width. `Solver` uses one 512-bit register per row: `W = 8` for f64, 16 for
/// f32. The step streams its scratch through L2, so a smaller chunk is faster than a wider
/// one that would hide more latency: measured here, f64 at `W = 8` did 170-180 M
/// node-steps per CPU-second against 140-155 at `W = 16` (J = 64 .. 1024), f32 at
/// `W = 16` 345-375 against 270-320 at `W = 32`.
pub struct BatchedEngine<T, const W: usize> {
    isa: Isa,
    chunks: Vec<Chunk<T, W>>,
    /// One scratch per rayon thread, kept across calls (allocated and zeroed once).
    scratch: Vec<Mutex<Scratch<T, W>>>,
    params: Vec<CurveParams>,
    offsets: Vec<u32>,
    limits: Limits,
}

impl<T: Real, const W: usize> Default for BatchedEngine<T, W> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: Real, const W: usize> BatchedEngine<T, W> {
    /// The engine with the widest kernel variant this CPU runs.
    pub fn new() -> Self {
        Self::with_isa(Isa::detect()).expect("the detected variant is available")
    }

    /// The engine with a given kernel variant (for tests and benchmarks), or an error if
    /// this CPU cannot run it.
    pub fn with_isa(isa: Isa) -> Result<Self> {
        if !isa.available() {
            return Err(Error::Unsupported(format!(
                "this CPU cannot run the {} kernels",
                isa.name()
            )));
        }
        Ok(BatchedEngine {
            isa,
            chunks: Vec::new(),
            scratch: Vec::new(),
            params: Vec::new(),
            offsets: vec![0],
            limits: Limits::default(),
        })
    }

    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// Bytes of the engine's own copy of the curves (positions, padding included).
    pub fn state_bytes(&self) -> usize {
        self.chunks
            .iter()
            .map(|c| 2 * c.x.len() * W * std::mem::size_of::<T>())
            .sum()
    }
}

/// The curves in chunk order: grouped by node count and by the step their flow takes
/// ([`Kind`]: the area-preserving flow and curve diffusion have chunks of their own), then
/// by decreasing number of steps, then by index (a stable sort, so equal curves keep the
/// caller's order).
fn chunk_order(offsets: &[u32], params: &[CurveParams]) -> Vec<u32> {
    let mut order: Vec<u32> = (0..params.len() as u32).collect();
    let nodes = |i: u32| offsets[i as usize + 1] - offsets[i as usize];
    let kind = |i: u32| Kind::of(params[i as usize].flow);
    order.sort_by_key(|&i| {
        (
            nodes(i),
            kind(i),
            std::cmp::Reverse(params[i as usize].steps),
        )
    });
    order
}

impl<T: Real, const W: usize> Engine for BatchedEngine<T, W> {
    fn load(&mut self, ens: &crate::model::state::Ensemble, limits: &Limits) -> Result<()> {
        let batch = &ens.batch;
        let offsets = batch.offsets();
        for i in 0..batch.len() {
            let nodes = batch.nodes(i);
            if nodes < 3 {
                return Err(Error::Curve {
                    curve: i,
                    problem: CurveProblem::TooFewNodes { nodes },
                });
            }
        }
        let order = chunk_order(offsets, &ens.params);
        let mut chunks = Vec::with_capacity(order.len().div_ceil(W));
        let mut k = 0;
        while k < order.len() {
            let n = batch.nodes(order[k] as usize);
            let mut lanes = Vec::with_capacity(W);
            let kind_of = |i: u32| Kind::of(ens.params[i as usize].flow);
            let kind = kind_of(order[k]);
            while lanes.len() < W
                && k < order.len()
                && batch.nodes(order[k] as usize) == n
                && kind_of(order[k]) == kind
            {
                lanes.push(order[k]);
                k += 1;
            }
            chunks.push(build_chunk::<T, W>(batch, &ens.params, &lanes, n));
        }
        self.chunks = chunks;
        self.params = ens.params.clone();
        self.offsets = offsets.to_vec();
        self.limits = *limits;
        Ok(())
    }

    fn advance(&mut self, stop: &[u64], states: &mut [CurveState]) -> Result<()> {
        // Gather each lane's state (padding lanes get a placeholder that never runs).
        let mut lanes: Vec<Option<Lane>> = Vec::with_capacity(self.chunks.len() * W);
        for c in &self.chunks {
            for &curve in &c.curves {
                lanes.push(curve.map(|i| Lane {
                    params: self.params[i as usize],
                    state: states[i as usize],
                    stop: stop[i as usize],
                }));
            }
        }
        let (isa, limits) = (self.isa, self.limits);
        let threads = rayon::current_num_threads();
        if self.scratch.len() < threads {
            self.scratch
                .resize_with(threads, || Mutex::new(Scratch::default()));
        }
        let pool = &self.scratch;
        self.chunks
            .par_iter_mut()
            .zip(lanes.par_chunks_mut(W))
            .for_each(|(chunk, lanes)| {
                // Each thread has its own entry, so the lock is never contended; a poisoned
                // lock only means another chunk panicked, and scratch holds no invariant.
                let i = rayon::current_thread_index().unwrap_or(0) % pool.len();
                let mut scratch = pool[i].lock().unwrap_or_else(|e| e.into_inner());
                advance_chunk(isa, chunk, &mut scratch, lanes, &limits);
            });
        for (c, l) in self.chunks.iter().zip(lanes.chunks(W)) {
            for (curve, lane) in c.curves.iter().zip(l) {
                if let (Some(i), Some(lane)) = (curve, lane) {
                    states[*i as usize] = lane.state;
                }
            }
        }
        Ok(())
    }

    fn positions(&mut self, batch: &mut Batch<f64>) -> Result<()> {
        for c in &self.chunks {
            for (l, curve) in c.curves.iter().enumerate() {
                let Some(i) = *curve else { continue };
                let dst = batch.curve_mut(i as usize);
                for (j, p) in dst.iter_mut().enumerate() {
                    *p = [c.x[j][l].f64(), c.y[j][l].f64()];
                }
            }
        }
        Ok(())
    }

    fn device(&self) -> String {
        // Every flow runs in SIMD chunks (curve diffusion by `diffusion::step`).
        format!(
            "cpu batched ({}, {} lanes, {} threads)",
            self.isa.name(),
            W,
            rayon::current_num_threads()
        )
    }
}

/// Interleaves the curves `lanes` (all with `n` nodes) into one chunk, padded with a
/// regular `n`-gon on the unit circle with `tau = h^2`.
fn build_chunk<T: Real, const W: usize>(
    batch: &Batch<f64>,
    params: &[CurveParams],
    lanes: &[u32],
    n: usize,
) -> Chunk<T, W> {
    let zero = [T::zero(); W];
    let mut c = Chunk {
        curves: [None; W],
        tau: [T::of(1.0 / (n * n) as f64); W],
        force: step::Forcing::default(),
        kind: lanes
            .first()
            .map_or(Kind::Mcf, |&i| Kind::of(params[i as usize].flow)),
        x: vec![zero; n],
        y: vec![zero; n],
    };
    for l in 0..W {
        match lanes.get(l) {
            Some(&i) => {
                c.curves[l] = Some(i);
                c.tau[l] = T::of(params[i as usize].tau);
                if let Some(f) = params[i as usize].flow.forcing() {
                    c.force.f[l] = T::of(f);
                    c.force.on[l] = true;
                }
                for (j, p) in batch.curve(i as usize).iter().enumerate() {
                    c.x[j][l] = T::of(p[0]);
                    c.y[j][l] = T::of(p[1]);
                }
            }
            None => {
                for j in 0..n {
                    let th = std::f64::consts::TAU * j as f64 / n as f64;
                    c.x[j][l] = T::of(th.cos());
                    c.y[j][l] = T::of(th.sin());
                }
            }
        }
    }
    c
}

/// Runs the chunk until every lane has reached its stop step or is frozen, with the kernel
/// variant `isa`.
fn advance_chunk<T: Real, const W: usize>(
    isa: Isa,
    chunk: &mut Chunk<T, W>,
    scratch: &mut Scratch<T, W>,
    lanes: &mut [Option<Lane>],
    limits: &Limits,
) {
    match isa {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Isa::Avx512` is only constructed after `Isa::available` checked it.
        Isa::Avx512 => unsafe { advance_avx512(chunk, scratch, lanes, limits) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above, for AVX2 and FMA.
        Isa::Avx2 => unsafe { advance_avx2(chunk, scratch, lanes, limits) },
        _ => advance_impl(chunk, scratch, lanes, limits),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
fn advance_avx512<T: Real, const W: usize>(
    chunk: &mut Chunk<T, W>,
    scratch: &mut Scratch<T, W>,
    lanes: &mut [Option<Lane>],
    limits: &Limits,
) {
    advance_impl(chunk, scratch, lanes, limits)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn advance_avx2<T: Real, const W: usize>(
    chunk: &mut Chunk<T, W>,
    scratch: &mut Scratch<T, W>,
    lanes: &mut [Option<Lane>],
    limits: &Limits,
) {
    advance_impl(chunk, scratch, lanes, limits)
}

/// Whether lane `l` takes the next step (`CurveState::takes_step`).
#[inline(always)]
fn runs(lane: &Option<Lane>) -> bool {
    lane.as_ref()
        .is_some_and(|l| l.state.takes_step(&l.params, l.stop))
}

#[inline(always)]
fn advance_impl<T: Real, const W: usize>(
    chunk: &mut Chunk<T, W>,
    scratch: &mut Scratch<T, W>,
    lanes: &mut [Option<Lane>],
    limits: &Limits,
) {
    let n = chunk.x.len();
    let mut active = [false; W];
    for l in 0..W {
        active[l] = runs(&lanes[l]);
    }
    if active.contains(&true) {
        match chunk.kind {
            Kind::Diffusion => diffusion::prepare(&chunk.x, &chunk.y, &mut scratch.diffusion),
            _ => step::prepare(&chunk.x, &chunk.y, &mut scratch.bgn),
        }
    }
    while active.contains(&true) {
        let (x, y, tau, force) = (&mut chunk.x, &mut chunk.y, &chunk.tau, &chunk.force);
        let out = match chunk.kind {
            Kind::Mcf => step::step::<T, W, false>(x, y, &mut scratch.bgn, tau, force, &active),
            Kind::AreaPreserving => {
                step::step::<T, W, true>(x, y, &mut scratch.bgn, tau, force, &active)
            }
            Kind::Diffusion => diffusion::step(x, y, &mut scratch.diffusion, tau, &active),
        };
        for l in 0..W {
            if !active[l] {
                continue;
            }
            let Some(lane) = lanes[l].as_mut() else {
                continue;
            };
            if out.failed[l] {
                lane.state.fail_solve();
            } else {
                let d = StepDiagnostics {
                    area: out.area[l],
                    length: out.length[l],
                    min_edge: out.min_edge[l],
                    max_edge: out.max_edge[l],
                    max_curvature: out.max_curvature[l],
                };
                lane.state.record(&d, n, &lane.params, limits);
            }
            active[l] = runs(&lanes[l]);
        }
    }
    for lane in lanes.iter_mut().flatten() {
        lane.state.finish_at_end(lane.params.steps);
    }
}
