//! A batch that mixes flows on the GPU: one [`GpuEngine`] per flow kind, each playing its
//! kind's dispatches (`Sequence::dispatches_for`) over its own chunks, with one
//! [`Engine`] in front.
//!
//! The kernels of one dispatch are the same for every curve of a chunk, so curves of
//! different kinds cannot share chunks; and a mean-curvature kernel that also carried the
//! other flows' terms would change mean curvature flow's last bits (measured on lavapipe).
//! Splitting by kind keeps mean curvature flow on exactly its own kernels. A batch of one
//! kind (the usual case) is handed to one engine as it is, without copies.
//!
//! The parts are advanced one after the other; each waits for its device work, so a
//! mixed batch costs the sum of its parts.

use std::sync::Arc;

use crate::backend::gpu::context::GpuContext;
use crate::backend::gpu::engine::GpuEngine;
use crate::backend::{Engine, KernelTimes};
use crate::kernels::position::Position;
use crate::model::curve::Batch;
use crate::model::error::Result;
use crate::model::flow::FlowKind;
use crate::model::real::Real;
use crate::model::record::Limits;
use crate::model::state::{CurveState, Ensemble};

/// The curves of one flow kind and their engine.
struct Part<T, X> {
    /// Batch indices of the part's curves, in batch order; `None`: the whole batch.
    curves: Option<Vec<usize>>,
    engine: GpuEngine<T, X>,
    /// The part's polygons, read back by `positions` (empty for the whole batch).
    batch: Batch<f64>,
}

/// The GPU [`Engine`] for batches of any flows (see the module documentation).
pub struct FlowGroups<T, X = [T; 2]> {
    ctx: Arc<GpuContext>,
    parts: Vec<Part<T, X>>,
    profiling: bool,
    /// The adapter and node storage, as the engines report them.
    device: String,
}

impl<T: Real, X: Position<T>> FlowGroups<T, X> {
    pub fn new() -> Result<Self> {
        Self::with_context(GpuContext::shared()?)
    }

    /// Fails as [`GpuEngine::with_context`] does where the variant cannot run.
    pub fn with_context(ctx: Arc<GpuContext>) -> Result<Self> {
        let device = GpuEngine::<T, X>::with_context(ctx.clone())?.device();
        Ok(FlowGroups {
            ctx,
            parts: Vec::new(),
            profiling: false,
            device,
        })
    }

    fn engine(&self) -> Result<GpuEngine<T, X>> {
        let mut e = GpuEngine::with_context(self.ctx.clone())?;
        if self.profiling {
            e.enable_profiling()
                .map_err(crate::model::error::Error::Gpu)?;
        }
        Ok(e)
    }
}

impl<T: Real, X: Position<T>> Engine for FlowGroups<T, X> {
    fn load(&mut self, ens: &Ensemble, limits: &Limits) -> Result<()> {
        self.parts.clear();
        let mut kinds: Vec<FlowKind> = ens.params.iter().map(|p| p.flow.kind()).collect();
        kinds.sort();
        kinds.dedup();
        if kinds.len() <= 1 {
            let mut engine = self.engine()?;
            engine.load(ens, limits)?;
            self.parts.push(Part {
                curves: None,
                engine,
                batch: Batch::new(),
            });
            return Ok(());
        }
        for kind in kinds {
            let curves: Vec<usize> = (0..ens.len())
                .filter(|&i| ens.params[i].flow.kind() == kind)
                .collect();
            let mut batch = Batch::new();
            for &i in &curves {
                // The polygons were validated when the ensemble was made.
                batch.push_unchecked(ens.batch.curve(i));
            }
            let sub = Ensemble {
                batch: batch.clone(),
                params: curves.iter().map(|&i| ens.params[i]).collect(),
                states: curves.iter().map(|&i| ens.states[i]).collect(),
            };
            let mut engine = self.engine()?;
            engine.curve_ids = Some(curves.clone());
            engine.load(&sub, limits)?;
            self.parts.push(Part {
                curves: Some(curves),
                engine,
                batch,
            });
        }
        Ok(())
    }

    fn advance(&mut self, stop: &[u64], states: &mut [CurveState]) -> Result<()> {
        for part in &mut self.parts {
            let Some(curves) = &part.curves else {
                part.engine.advance(stop, states)?;
                continue;
            };
            let sub_stop: Vec<u64> = curves.iter().map(|&i| stop[i]).collect();
            let mut sub: Vec<CurveState> = curves.iter().map(|&i| states[i]).collect();
            part.engine.advance(&sub_stop, &mut sub)?;
            for (&i, s) in curves.iter().zip(sub) {
                states[i] = s;
            }
        }
        Ok(())
    }

    fn positions(&mut self, batch: &mut Batch<f64>) -> Result<()> {
        for part in &mut self.parts {
            let Some(curves) = &part.curves else {
                part.engine.positions(batch)?;
                continue;
            };
            part.engine.positions(&mut part.batch)?;
            for (k, &i) in curves.iter().enumerate() {
                batch.curve_mut(i).copy_from_slice(part.batch.curve(k));
            }
        }
        Ok(())
    }

    fn device(&self) -> String {
        self.device.clone()
    }

    fn enable_profiling(&mut self) -> std::result::Result<(), String> {
        for part in &mut self.parts {
            part.engine.enable_profiling()?;
        }
        self.profiling = true;
        Ok(())
    }

    /// The parts' kernel times, advance by advance (every part is advanced in every
    /// `advance`), the parts' kernels one after the other.
    fn take_profile(&mut self) -> Vec<KernelTimes> {
        let mut out: Vec<KernelTimes> = Vec::new();
        for part in &mut self.parts {
            for (k, times) in part.engine.take_profile().into_iter().enumerate() {
                if k == out.len() {
                    out.push(KernelTimes::default());
                }
                out[k].kernels.extend(times.kernels);
            }
        }
        out
    }
}
