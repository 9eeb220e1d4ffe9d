//! A BGN time step described once: the ordered dispatches of one step, each a [`Kernel`]
//! over the named buffers of its bindings, apart from where it runs (as vello's
//! `Recording` is a list of commands played by separate engines).
//!
//! A step is one of two [`Sequence`]s: [`Sequence::Unfused`] = `[assemble, solve,
//! update]` or [`Sequence::Fused`] = `[step]`, for mean curvature flow; the other flows of
//! SPEC §7 have their own dispatches ([`Sequence::dispatches_for`]): forced
//! `[assemble_forced, solve, update]` or `[step_forced]`, area-preserving `[assemble, solve,
//! conserve, update]`, curve diffusion `[diffusion]`. The GPU engine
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
use crate::model::flow::{Flow, FlowKind};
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

    /// The dispatches of one time step of a curve of flow `kind`: [`Self::dispatches`]
    /// for mean curvature flow; the forced flow has the same two forms with the forcing
    /// term; the area-preserving correction and the curve-diffusion step are single forms
    /// (`conserve` needs the factorisation `solve` leaves in memory, `diffusion` fuses its
    /// whole step), whatever `self`.
    pub fn dispatches_for(self, kind: FlowKind) -> &'static [Dispatch] {
        const fn d(kernel: Kernel) -> Dispatch {
            Dispatch { kernel }
        }
        const FORCED_UNFUSED: &[Dispatch] = &[
            d(Kernel::AssembleForced),
            d(Kernel::Solve),
            d(Kernel::Update),
        ];
        const FORCED_FUSED: &[Dispatch] = &[d(Kernel::StepForced)];
        const AREA_PRESERVING: &[Dispatch] = &[
            d(Kernel::Assemble),
            d(Kernel::Solve),
            d(Kernel::Conserve),
            d(Kernel::Update),
        ];
        const CURVE_DIFFUSION: &[Dispatch] = &[d(Kernel::Diffusion)];
        match (kind, self) {
            (FlowKind::Mcf, _) => self.dispatches(),
            (FlowKind::Forced, Sequence::Unfused) => FORCED_UNFUSED,
            (FlowKind::Forced, Sequence::Fused) => FORCED_FUSED,
            (FlowKind::AreaPreserving, _) => AREA_PRESERVING,
            (FlowKind::CurveDiffusion, _) => CURVE_DIFFUSION,
        }
    }

    /// The kernels of [`Self::dispatches_for`], in order.
    pub fn kernels_for(self, kind: FlowKind) -> impl Iterator<Item = Kernel> {
        self.dispatches_for(kind).iter().map(|d| d.kernel)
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
    /// Runs kernel `k`'s CPU port on a curve of mean curvature flow: `Some` diagnostics
    /// from the kernel that writes them (`update`, `step`), an error from a failed solve.
    /// `prev_length` is the curve's length after its previous step (its diagnostics).
    pub fn run_kernel(
        &mut self,
        k: Kernel,
        tau: T,
        prev_length: T,
    ) -> Result<Option<StepDiagnostics<T>>, SolveFailure> {
        let mut offset = T::zero();
        let mut scratch = FlowScratch::default();
        self.run_flow_kernel(k, tau, &mut offset, prev_length, &mut scratch)
    }

    /// Runs kernel `k`'s CPU port on a curve of any flow. `offset` is the curve's
    /// curvature offset, the host mirror of `CurveReal.offset`: `F` of the forced flow,
    /// the `kbar` that `conserve` writes and `update` reads for the area-preserving flow,
    /// 0 for mean curvature flow. `scratch` holds what the flows beyond mean curvature flow
    /// need besides the buffers.
    pub fn run_flow_kernel(
        &mut self,
        k: Kernel,
        tau: T,
        offset: &mut T,
        prev_length: T,
        scratch: &mut FlowScratch<T>,
    ) -> Result<Option<StepDiagnostics<T>>, SolveFailure> {
        let f = *offset;
        let n = self.x.len();
        match k {
            Kernel::Assemble => {
                assemble::assemble(self.x, tau, self.diag, self.rhs);
                Ok(None)
            }
            Kernel::AssembleForced => {
                assemble::assemble_forced(self.x, tau, f, self.diag, self.rhs);
                Ok(None)
            }
            Kernel::Solve => {
                solve::solve(self.diag, self.rhs, self.sinv, self.z, self.d)?;
                Ok(None)
            }
            Kernel::Conserve => {
                scratch.w.resize(n, [T::zero(); 2]);
                scratch.dw.resize(n, [T::zero(); 2]);
                *offset = conserve::conserve(
                    self.x,
                    self.diag,
                    self.sinv,
                    self.z,
                    self.d,
                    &mut scratch.w[..n],
                    &mut scratch.dw[..n],
                )?;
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
            Kernel::Step => step::step(self.x, tau, prev_length, self.sinv, self.d).map(Some),
            Kernel::StepForced => {
                step::step_forced(self.x, tau, f, prev_length, self.sinv, self.d).map(Some)
            }
            Kernel::Diffusion => {
                diffusion::step(self.x, tau, prev_length, &mut scratch.diffusion).map(Some)
            }
        }
    }

    /// Plays one time step of `seq` of mean curvature flow: `x <- x + d`; returns the
    /// diagnostics of the new polygon. On failure `x` is unchanged.
    pub fn play(
        &mut self,
        seq: Sequence,
        tau: T,
        prev_length: T,
    ) -> Result<StepDiagnostics<T>, SolveFailure> {
        self.play_flow(
            seq,
            Flow::Mcf,
            tau,
            prev_length,
            &mut FlowScratch::default(),
        )
    }

    /// Plays one time step of `seq` of a curve of `flow` (SPEC §7), the dispatches of
    /// [`Sequence::dispatches_for`] through the CPU ports; returns the diagnostics of the
    /// new polygon. On failure `x` is unchanged.
    pub fn play_flow(
        &mut self,
        seq: Sequence,
        flow: Flow,
        tau: T,
        prev_length: T,
        scratch: &mut FlowScratch<T>,
    ) -> Result<StepDiagnostics<T>, SolveFailure> {
        let mut offset = T::of(flow.forcing().unwrap_or(0.0));
        let mut out = None;
        for k in seq.kernels_for(flow.kind()) {
            out = self
                .run_flow_kernel(k, tau, &mut offset, prev_length, scratch)?
                .or(out);
        }
        Ok(out.expect("every sequence ends with a kernel that writes the diagnostics"))
    }

    /// Kernel `k` on the curve under the per-curve rules: skipped unless the curve takes
    /// a step towards `stop`; a failed solve freezes it; diagnostics are recorded.
    /// `offset` and `scratch` as in [`Self::run_flow_kernel`].
    #[allow(
        clippy::too_many_arguments,
        reason = "the per-curve rules and the flow's state"
    )]
    pub fn run_kernel_on(
        &mut self,
        k: Kernel,
        params: &CurveParams,
        state: &mut CurveState,
        stop: u64,
        limits: &Limits,
        offset: &mut T,
        scratch: &mut FlowScratch<T>,
    ) {
        if !state.takes_step(params, stop) {
            return;
        }
        let (tau, prev) = (T::of(params.tau), T::of(state.length));
        match self.run_flow_kernel(k, tau, offset, prev, scratch) {
            Ok(None) => {}
            Ok(Some(d)) => state.record(&d, self.x.len(), params, limits),
            Err(_) => state.fail_solve(),
        }
    }

    /// Advances the curve until it has completed `stop` steps or is frozen, one time step
    /// of `seq` for its flow ([`Sequence::dispatches_for`]) after another (the loop of the
    /// reference engine).
    pub fn advance(
        &mut self,
        seq: Sequence,
        params: &CurveParams,
        state: &mut CurveState,
        stop: u64,
        limits: &Limits,
    ) {
        let mut scratch = FlowScratch::default();
        let mut offset = T::of(params.flow.forcing().unwrap_or(0.0));
        while state.takes_step(params, stop) {
            for k in seq.kernels_for(params.flow.kind()) {
                self.run_kernel_on(k, params, state, stop, limits, &mut offset, &mut scratch);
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
    /// Per curve the curvature offset, the mirror of the device's `CurveReal.offset`
    /// (`F`, or `kbar` of the last `conserve`; 0 for mean curvature flow).
    pub curvature_offsets: Vec<T>,
    pub scratch: FlowScratch<T>,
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
            curvature_offsets: ens
                .params
                .iter()
                .map(|p| T::of(p.flow.forcing().unwrap_or(0.0)))
                .collect(),
            scratch: FlowScratch::default(),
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

    /// One dispatch of kernel `k` over every curve, `stop[i]` the stop step of curve `i`
    /// (a batch of one flow kind, as the GPU engine's).
    pub fn run_kernel(&mut self, k: Kernel, stop: &[u64]) {
        let limits = self.limits;
        let mut scratch = std::mem::take(&mut self.scratch);
        for (i, &stop) in stop.iter().enumerate().take(self.params.len()) {
            let (params, mut state, mut offset) =
                (self.params[i], self.states[i], self.curvature_offsets[i]);
            self.curve(i).run_kernel_on(
                k,
                &params,
                &mut state,
                stop,
                &limits,
                &mut offset,
                &mut scratch,
            );
            self.states[i] = state;
            self.curvature_offsets[i] = offset;
        }
        self.scratch = scratch;
    }

    /// One time step of `seq` for flow `kind` over every curve.
    pub fn play(&mut self, seq: Sequence, kind: FlowKind, stop: &[u64]) {
        for k in seq.kernels_for(kind) {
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
            for kind in FlowKind::ALL {
                let ds = seq.dispatches_for(kind);
                let last = *ds.last().unwrap();
                assert!(last.writes().any(|b| b == "diagnostics"), "{seq} {kind:?}");
                // Only the last dispatch writes the diagnostics and advances the state's
                // step (solve and conserve may only freeze a curve).
                for d in &ds[..ds.len() - 1] {
                    assert!(!d.writes().any(|b| b == "diagnostics"), "{seq} {kind:?}");
                }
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
