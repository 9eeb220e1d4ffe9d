//! A BGN time step described once: the ordered dispatches of one step, each a [`Kernel`]
//! over the named buffers of its bindings, apart from where it runs (as vello's
//! `Recording` is a list of commands played by separate engines).
//!
//! A step is one of two [`Sequence`]s: [`Sequence::Unfused`] = `[assemble, solve,
//! update]` or [`Sequence::Fused`] = `[step]`. The GPU engine
//! (`backend::gpu::engine`) records its passes by iterating [`Sequence::dispatches`];
//! the CPU player here plays the same list through the kernels' CPU ports over host
//! buffers named like the GPU buffers ([`Buffers`], one curve; [`HostBatch`], a whole
//! batch laid out like the GPU's), so a CPU/GPU cross-check plays one sequence on both
//! and compares each buffer.
//!
//! The player follows the kernels' per-curve rules (`model::state`): a kernel skips a
//! curve that does not take a step; a failed solve freezes it; the kernel that writes
//! `diagnostics` records the step.

use crate::kernels::position::Position;
use crate::kernels::wgsl::{Binding, Kernel};
use crate::kernels::{assemble, conserve, diffusion, solve, step, update};
use crate::model::flow::Flow;
use crate::model::real::Real;
use crate::model::record::{Limits, StepDiagnostics};
use crate::model::state::{CurveParams, CurveState, Ensemble};

pub use crate::kernels::solve::SolveFailure;

/// One dispatch of a step: a kernel, over the buffers its bindings name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dispatch {
    pub kernel: Kernel,
}

impl Dispatch {
    /// The buffers of group 0, in `@binding` order ([`Kernel::bindings`]).
    pub fn bindings(self) -> &'static [Binding] {
        self.kernel.bindings()
    }

    /// The names of the buffers the dispatch writes.
    pub fn writes(self) -> impl Iterator<Item = &'static str> {
        self.bindings()
            .iter()
            .filter(|b| !b.read_only)
            .map(|b| b.name)
    }
}

/// The dispatches of one BGN time step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Sequence {
    /// `assemble`, `solve`, `update`: three dispatches, the system and the increment in
    /// memory between them (the clear reference).
    Unfused,
    /// The fused `step` kernel: one dispatch, only the forward scratch in memory (the
    /// GPU's default).
    #[default]
    Fused,
}

impl Sequence {
    pub const ALL: [Sequence; 2] = [Sequence::Unfused, Sequence::Fused];

    /// The dispatches, in order.
    pub fn dispatches(self) -> &'static [Dispatch] {
        const UNFUSED: &[Dispatch] = &[
            Dispatch {
                kernel: Kernel::Assemble,
            },
            Dispatch {
                kernel: Kernel::Solve,
            },
            Dispatch {
                kernel: Kernel::Update,
            },
        ];
        const FUSED: &[Dispatch] = &[Dispatch {
            kernel: Kernel::Step,
        }];
        match self {
            Sequence::Unfused => UNFUSED,
            Sequence::Fused => FUSED,
        }
    }

    /// The kernels of the dispatches, in order.
    pub fn kernels(self) -> impl Iterator<Item = Kernel> {
        self.dispatches().iter().map(|d| d.kernel)
    }

    pub fn name(self) -> &'static str {
        match self {
            Sequence::Unfused => "unfused",
            Sequence::Fused => "fused",
        }
    }

    /// Every buffer a dispatch names, in order of first use.
    pub fn buffers(self) -> Vec<&'static str> {
        let mut v: Vec<&'static str> = Vec::new();
        for d in self.dispatches() {
            for b in d.bindings() {
                if !v.contains(&b.name) {
                    v.push(b.name);
                }
            }
        }
        v
    }
}

impl std::fmt::Display for Sequence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The node buffers of one curve, named like the GPU buffers (`x`, `diag`, `rhs`, `sinv`,
/// `z`, `d`; each one entry per node). Positions are stored as `X` (`kernels::position`;
/// plainly in `T` by default).
pub struct Buffers<'a, T, X = [T; 2]> {
    pub x: &'a mut [X],
    pub diag: &'a mut [[T; 4]],
    pub rhs: &'a mut [[T; 2]],
    pub sinv: &'a mut [[T; 4]],
    pub z: &'a mut [[T; 4]],
    pub d: &'a mut [[T; 2]],
}

impl<T: Real, X: Position<T>> Buffers<'_, T, X> {
    /// Runs kernel `k`'s CPU port on the curve: `Some` diagnostics from the kernel that
    /// writes them (`update`, `step`), an error from a failed solve. `prev_length` is the
    /// curve's length after its previous step (its diagnostics).
    pub fn run_kernel(
        &mut self,
        k: Kernel,
        tau: T,
        prev_length: T,
    ) -> Result<Option<StepDiagnostics<T>>, SolveFailure> {
        self.run_kernel_forced(k, tau, T::zero(), prev_length)
    }

    /// [`Self::run_kernel`] for a curve of forcing `F` (the forced flow, SPEC §7; `F = 0`
    /// is mean curvature flow), through the same kernels' ports.
    pub fn run_kernel_forced(
        &mut self,
        k: Kernel,
        tau: T,
        forcing: T,
        prev_length: T,
    ) -> Result<Option<StepDiagnostics<T>>, SolveFailure> {
        let f = forcing;
        match k {
            Kernel::Assemble => {
                assemble::assemble_forced(self.x, tau, f, self.diag, self.rhs);
                Ok(None)
            }
            Kernel::Solve => {
                solve::solve(self.diag, self.rhs, self.sinv, self.z, self.d)?;
                Ok(None)
            }
            Kernel::Update => {
                let max_curvature = update::max_curvature(self.x, self.d, tau, Some(f));
                Ok(Some(update::apply(
                    self.x,
                    self.d,
                    prev_length,
                    max_curvature,
                )))
            }
            Kernel::Step => {
                step::step_forced(self.x, tau, f, prev_length, self.sinv, self.d).map(Some)
            }
        }
    }

    /// Plays one time step of `seq`: `x <- x + d`; returns the diagnostics of the new
    /// polygon. On failure `x` is unchanged.
    pub fn play(
        &mut self,
        seq: Sequence,
        tau: T,
        prev_length: T,
    ) -> Result<StepDiagnostics<T>, SolveFailure> {
        let mut out = None;
        for k in seq.kernels() {
            out = self.run_kernel(k, tau, prev_length)?.or(out);
        }
        Ok(out.expect("every sequence ends with a kernel that writes the diagnostics"))
    }

    /// Kernel `k` on the curve under the per-curve rules: skipped unless the curve takes
    /// a step towards `stop`; a failed solve freezes it; diagnostics are recorded.
    pub fn run_kernel_on(
        &mut self,
        k: Kernel,
        params: &CurveParams,
        state: &mut CurveState,
        stop: u64,
        limits: &Limits,
    ) {
        if !state.takes_step(params, stop) {
            return;
        }
        let forcing = T::of(params.flow.forcing().unwrap_or(0.0));
        match self.run_kernel_forced(k, T::of(params.tau), forcing, T::of(state.length)) {
            Ok(None) => {}
            Ok(Some(d)) => state.record(&d, self.x.len(), params, limits),
            Err(_) => state.fail_solve(),
        }
    }

    /// One time step of a flow other than mean curvature flow (SPEC §7) through the CPU
    /// ports: forced = `assemble` with the forcing term, `solve`, `update`;
    /// area-preserving = `assemble`, `solve`, `conserve`, `update`; curve diffusion = the
    /// 3x3-block `diffusion` step. Mean curvature flow is [`Self::play`].
    pub fn play_flow(
        &mut self,
        flow: Flow,
        tau: T,
        prev_length: T,
        scratch: &mut FlowScratch<T>,
    ) -> Result<StepDiagnostics<T>, SolveFailure> {
        let n = self.x.len();
        match flow {
            Flow::Mcf => self.play(Sequence::Unfused, tau, prev_length),
            Flow::Forced { forcing } => {
                let f = T::of(forcing);
                assemble::assemble_forced(self.x, tau, f, self.diag, self.rhs);
                solve::solve(self.diag, self.rhs, self.sinv, self.z, self.d)?;
                let max_curvature = update::max_curvature(self.x, self.d, tau, Some(f));
                Ok(update::apply(self.x, self.d, prev_length, max_curvature))
            }
            Flow::AreaPreserving => {
                assemble::assemble(self.x, tau, self.diag, self.rhs);
                solve::solve(self.diag, self.rhs, self.sinv, self.z, self.d)?;
                scratch.w.resize(n, [T::zero(); 2]);
                scratch.dw.resize(n, [T::zero(); 2]);
                let kbar = conserve::conserve(
                    self.x,
                    self.diag,
                    self.sinv,
                    self.z,
                    self.d,
                    &mut scratch.w[..n],
                    &mut scratch.dw[..n],
                )?;
                let max_curvature = update::max_curvature(self.x, self.d, tau, Some(kbar));
                Ok(update::apply(self.x, self.d, prev_length, max_curvature))
            }
            Flow::CurveDiffusion => {
                diffusion::step(self.x, tau, prev_length, &mut scratch.diffusion)
            }
        }
    }

    /// Advances the curve until it has completed `stop` steps or is frozen, one time step
    /// of `seq` after another (the loop of the reference engine); a forced curve plays `seq`
    /// with its forcing, an area-preserving or curve-diffusion curve is stepped by
    /// [`Self::play_flow`] whatever `seq`.
    pub fn advance(
        &mut self,
        seq: Sequence,
        params: &CurveParams,
        state: &mut CurveState,
        stop: u64,
        limits: &Limits,
    ) {
        // Forced flow plays the sequence with its forcing (`run_kernel_forced`), as the GPU.
        if matches!(params.flow, Flow::AreaPreserving | Flow::CurveDiffusion) {
            let mut scratch = FlowScratch::default();
            while state.takes_step(params, stop) {
                let (tau, prev) = (T::of(params.tau), T::of(state.length));
                match self.play_flow(params.flow, tau, prev, &mut scratch) {
                    Ok(d) => state.record(&d, self.x.len(), params, limits),
                    Err(_) => state.fail_solve(),
                }
            }
            state.finish_at_end(params.steps);
            return;
        }
        while state.takes_step(params, stop) {
            for k in seq.kernels() {
                self.run_kernel_on(k, params, state, stop, limits);
            }
        }
        state.finish_at_end(params.steps);
    }
}

/// The scratch of the flows beyond mean curvature flow, besides a curve's [`Buffers`]:
/// the second right-hand side of the area-preserving flow and its solution, the 3x3-block
/// elimination of curve diffusion.
#[derive(Clone, Debug, Default)]
pub struct FlowScratch<T> {
    pub w: Vec<[T; 2]>,
    pub dw: Vec<[T; 2]>,
    pub diffusion: diffusion::Scratch<T>,
}

/// A whole batch on the host, laid out like the GPU's buffers (flat node arrays in curve
/// order, per-curve states): the CPU player of a [`Sequence`] for cross-checks.
#[derive(Clone, Debug)]
pub struct HostBatch<T, X = [T; 2]> {
    pub offsets: Vec<u32>,
    pub x: Vec<X>,
    pub diag: Vec<[T; 4]>,
    pub rhs: Vec<[T; 2]>,
    pub sinv: Vec<[T; 4]>,
    pub z: Vec<[T; 4]>,
    pub d: Vec<[T; 2]>,
    pub params: Vec<CurveParams>,
    pub states: Vec<CurveState>,
    pub limits: Limits,
}

impl<T: Real, X: Position<T>> HostBatch<T, X> {
    /// The ensemble's positions (rounded to `X`) and states, with zeroed scratch; `None`
    /// where a position has no value in `X` (fixed point beyond its range).
    pub fn new(ens: &Ensemble, limits: &Limits) -> Option<Self> {
        let x = ens
            .batch
            .points()
            .iter()
            .map(|p| X::from_f64(*p))
            .collect::<Option<Vec<X>>>()?;
        let n = x.len();
        Some(HostBatch {
            offsets: ens.batch.offsets().to_vec(),
            x,
            diag: vec![[T::zero(); 4]; n],
            rhs: vec![[T::zero(); 2]; n],
            sinv: vec![[T::zero(); 4]; n],
            z: vec![[T::zero(); 4]; n],
            d: vec![[T::zero(); 2]; n],
            params: ens.params.clone(),
            states: ens.states.clone(),
            limits: *limits,
        })
    }

    /// The node range of curve `i`.
    pub fn range(&self, i: usize) -> std::ops::Range<usize> {
        self.offsets[i] as usize..self.offsets[i + 1] as usize
    }

    /// The buffers of curve `i`.
    pub fn curve(&mut self, i: usize) -> Buffers<'_, T, X> {
        let r = self.range(i);
        Buffers {
            x: &mut self.x[r.clone()],
            diag: &mut self.diag[r.clone()],
            rhs: &mut self.rhs[r.clone()],
            sinv: &mut self.sinv[r.clone()],
            z: &mut self.z[r.clone()],
            d: &mut self.d[r],
        }
    }

    /// One dispatch of kernel `k` over every curve, `stop[i]` the stop step of curve `i`.
    pub fn run_kernel(&mut self, k: Kernel, stop: &[u64]) {
        let limits = self.limits;
        for (i, &stop) in stop.iter().enumerate().take(self.params.len()) {
            let (params, mut state) = (self.params[i], self.states[i]);
            self.curve(i)
                .run_kernel_on(k, &params, &mut state, stop, &limits);
            self.states[i] = state;
        }
    }

    /// One time step of `seq` over every curve.
    pub fn play(&mut self, seq: Sequence, stop: &[u64]) {
        for k in seq.kernels() {
            self.run_kernel(k, stop);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_sequence_ends_with_the_kernel_that_records_the_step() {
        for seq in Sequence::ALL {
            let last = *seq.dispatches().last().unwrap();
            assert!(last.writes().any(|b| b == "diagnostics"), "{seq}");
            // Only the last dispatch writes the diagnostics and advances the state's
            // step (solve may only freeze a curve).
            for d in &seq.dispatches()[..seq.dispatches().len() - 1] {
                assert!(!d.writes().any(|b| b == "diagnostics"), "{seq}");
            }
        }
        assert_eq!(
            Sequence::Unfused.buffers(),
            [
                "curves",
                "curve_real",
                "state",
                "node_curve",
                "x",
                "diag",
                "rhs",
                "sinv",
                "z",
                "d",
                "diagnostics"
            ]
        );
    }
}
