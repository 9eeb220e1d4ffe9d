//! The clear CPU reference as an [`Engine`]: each curve stepped on its own by the kernel
//! ports (`kernels::scheme::Workspace`), in precision `T`. Every other engine is tested
//! against it.

use rayon::prelude::*;

use crate::backend::Engine;
use crate::kernels::scheme::Workspace;
use crate::model::curve::Batch;
use crate::model::error::Result;
use crate::model::real::Real;
use crate::model::record::Limits;
use crate::model::state::{CurveParams, CurveState, Ensemble};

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
    while state.takes_step(params, stop) {
        match ws.step(x, tau) {
            Ok(d) => state.record(&d, x.len(), params, limits),
            Err(_) => state.fail_solve(),
        }
    }
    state.finish_at_end(params.steps);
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
