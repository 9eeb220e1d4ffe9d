//! The clear CPU reference as an [`Engine`]: each curve stepped on its own by the CPU
//! player of a [`Sequence`] (`kernels::sequence`) over the kernel ports, in precision
//! `T`. Every other engine is tested against it; by default it plays the unfused
//! sequence, and [`ReferenceEngine::sequence`] may choose the fused `step` port instead.

use rayon::prelude::*;

use crate::backend::Engine;
use crate::kernels::scheme::Workspace;
use crate::kernels::sequence::Sequence;
use crate::model::curve::Batch;
use crate::model::error::Result;
use crate::model::real::Real;
use crate::model::record::Limits;
use crate::model::state::{CurveParams, CurveState, Ensemble};

/// The CPU reference as an engine: each curve stepped by the CPU player of
/// [`Self::sequence`], in precision `T`; with `parallel`, curves are spread over all
/// cores.
pub struct ReferenceEngine<T> {
    batch: Batch<T>,
    params: Vec<CurveParams>,
    limits: Limits,
    parallel: bool,
    /// The time step played on every curve: [`Sequence::Unfused`] (the default, the
    /// clear reference) or [`Sequence::Fused`] (the port of the GPU's fused kernel).
    pub sequence: Sequence,
}

impl<T: Real> ReferenceEngine<T> {
    /// The reference engine playing [`Sequence::Unfused`].
    pub fn new(parallel: bool) -> Self {
        ReferenceEngine {
            batch: Batch::new(),
            params: Vec::new(),
            limits: Limits::default(),
            parallel,
            sequence: Sequence::Unfused,
        }
    }

    /// The reference engine playing `sequence`.
    pub fn with_sequence(parallel: bool, sequence: Sequence) -> Self {
        ReferenceEngine {
            sequence,
            ..Self::new(parallel)
        }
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
        let (params, sequence) = (&self.params, self.sequence);
        let work = |i: usize, x: &mut [[T; 2]], state: &mut CurveState| {
            let mut ws = Workspace::new(x.len());
            ws.buffers(x)
                .advance(sequence, &params[i], state, stop[i], &limits);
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
        let threads = if self.parallel {
            format!("{} threads", rayon::current_num_threads())
        } else {
            "1 thread".into()
        };
        match self.sequence {
            Sequence::Unfused => format!("cpu ({threads})"),
            Sequence::Fused => format!("cpu ({threads}, fused step)"),
        }
    }
}
