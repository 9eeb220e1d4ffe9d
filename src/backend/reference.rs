//! The clear CPU reference as an [`Engine`]: each curve stepped on its own by the CPU
//! player of a [`Sequence`] (`kernels::sequence`) over the kernel ports, in precision
//! `T`. Every other engine is tested against it; by default it plays the unfused
//! sequence, and [`ReferenceEngine::sequence`] may choose the fused `step` port instead.

use rayon::prelude::*;

use crate::backend::Engine;
use crate::kernels::position::Position;
use crate::kernels::scheme::Workspace;
use crate::kernels::sequence::Sequence;
use crate::model::curve::Batch;
use crate::model::error::{CurveProblem, Error, Result};
use crate::model::real::Real;
use crate::model::record::Limits;
use crate::model::state::{CurveParams, CurveState, Ensemble};

/// The CPU reference as an engine: each curve stepped by the CPU player of
/// [`Self::sequence`], in precision `T` with positions stored as `X`
/// (`kernels::position`, plainly in `T` by default); with `parallel`, curves are spread
/// over all cores.
pub struct ReferenceEngine<T, X = [T; 2]> {
    offsets: Vec<u32>,
    x: Vec<X>,
    params: Vec<CurveParams>,
    limits: Limits,
    parallel: bool,
    /// The time step played on every curve: [`Sequence::Unfused`] (the default, the
    /// clear reference) or [`Sequence::Fused`] (the port of the GPU's fused kernel).
    pub sequence: Sequence,
    _real: std::marker::PhantomData<T>,
}

impl<T: Real, X: Position<T>> ReferenceEngine<T, X> {
    /// The reference engine playing [`Sequence::Unfused`].
    pub fn new(parallel: bool) -> Self {
        ReferenceEngine {
            offsets: vec![0],
            x: Vec::new(),
            params: Vec::new(),
            limits: Limits::default(),
            parallel,
            sequence: Sequence::Unfused,
            _real: std::marker::PhantomData,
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

impl<T: Real, X: Position<T>> Engine for ReferenceEngine<T, X> {
    fn load(&mut self, ens: &Ensemble, limits: &Limits) -> Result<()> {
        self.x = positions_as(ens)?;
        self.offsets = ens.batch.offsets().to_vec();
        self.params = ens.params.clone();
        self.limits = *limits;
        Ok(())
    }

    fn advance(&mut self, stop: &[u64], states: &mut [CurveState]) -> Result<()> {
        let limits = self.limits;
        // Split the flat point array into one mutable slice per curve.
        let mut curves: Vec<&mut [X]> = Vec::with_capacity(states.len());
        let mut rest = self.x.as_mut_slice();
        for w in self.offsets.windows(2) {
            let (head, tail) = rest.split_at_mut((w[1] - w[0]) as usize);
            curves.push(head);
            rest = tail;
        }
        let (params, sequence) = (&self.params, self.sequence);
        let work = |i: usize, x: &mut [X], state: &mut CurveState| {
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
        for (dst, src) in batch.points_mut().iter_mut().zip(&self.x) {
            *dst = src.to_f64();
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

/// The ensemble's positions stored as `X`; a curve with a position `X` cannot hold (fixed
/// point beyond its range) is an error naming that curve.
pub fn positions_as<T: Real, X: Position<T>>(ens: &Ensemble) -> Result<Vec<X>> {
    let mut out = Vec::with_capacity(ens.batch.points().len());
    for i in 0..ens.len() {
        for (node, p) in ens.batch.curve(i).iter().enumerate() {
            out.push(X::from_f64(*p).ok_or(Error::Curve {
                curve: i,
                problem: CurveProblem::OutOfRange {
                    node,
                    value: p[0].abs().max(p[1].abs()),
                    limit: crate::kernels::position::FIXED_MAX_COORDINATE,
                    what: "fixed-point positions",
                },
            })?);
        }
    }
    Ok(out)
}
