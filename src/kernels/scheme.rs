//! One BGN time step of one curve (SPEC §2, increment form), the clear reference: the
//! unfused [`Sequence`] (`assemble`, `solve`, `update`) played on one curve by the CPU
//! player of `kernels::sequence`. A thin API for tests and `paper`.

use crate::kernels::position::Position;
use crate::kernels::sequence::{Buffers, Sequence};
use crate::kernels::{assemble, solve};
use crate::model::real::Real;

pub use crate::kernels::solve::SolveFailure;
pub use crate::model::record::StepDiagnostics;

/// Per-node scratch of one curve, reused across steps: the buffers of a [`Sequence`]
/// besides the positions, named like the GPU buffers.
#[derive(Clone, Debug, Default)]
pub struct Workspace<T> {
    pub diag: Vec<[T; 4]>,
    pub rhs: Vec<[T; 2]>,
    pub sinv: Vec<[T; 4]>,
    pub z: Vec<[T; 4]>,
    pub d: Vec<[T; 2]>,
}

impl<T: Real> Workspace<T> {
    /// Scratch for a curve of `nodes` nodes.
    pub fn new(nodes: usize) -> Self {
        let mut w = Workspace {
            diag: Vec::new(),
            rhs: Vec::new(),
            sinv: Vec::new(),
            z: Vec::new(),
            d: Vec::new(),
        };
        w.resize(nodes);
        w
    }

    fn resize(&mut self, n: usize) {
        let z2 = [T::zero(); 2];
        let z4 = [T::zero(); 4];
        self.diag.resize(n, z4);
        self.rhs.resize(n, z2);
        self.sinv.resize(n, z4);
        self.z.resize(n, z4);
        self.d.resize(n, z2);
    }

    /// The buffers of the curve `x` (resized to its node count).
    pub fn buffers<'a, X: Position<T>>(&'a mut self, x: &'a mut [X]) -> Buffers<'a, T, X> {
        let n = x.len();
        self.resize(n);
        Buffers {
            x,
            diag: &mut self.diag[..n],
            rhs: &mut self.rhs[..n],
            sinv: &mut self.sinv[..n],
            z: &mut self.z[..n],
            d: &mut self.d[..n],
        }
    }

    /// Assembles and solves the BGN system on `x` for step `tau` (the first two kernels
    /// of [`Sequence::Unfused`]); the increment is left in `self.d`, and `x` is not
    /// changed.
    pub fn increment(&mut self, x: &[[T; 2]], tau: T) -> Result<&[[T; 2]], SolveFailure> {
        let n = x.len();
        self.resize(n);
        assemble::assemble(x, tau, &mut self.diag[..n], &mut self.rhs[..n]);
        solve::solve(
            &self.diag[..n],
            &self.rhs[..n],
            &mut self.sinv[..n],
            &mut self.z[..n],
            &mut self.d[..n],
        )?;
        Ok(&self.d[..n])
    }

    /// One full step of [`Sequence::Unfused`]: `x <- x + d`; returns the diagnostics of
    /// the new polygon.
    pub fn step(&mut self, x: &mut [[T; 2]], tau: T) -> Result<StepDiagnostics<T>, SolveFailure> {
        let prev_length = crate::model::record::measure(x, T::zero()).length;
        self.buffers(x).play(Sequence::Unfused, tau, prev_length)
    }
}

/// One BGN step of one curve with a fresh workspace (convenience for tests and examples).
pub fn step<T: Real>(x: &mut [[T; 2]], tau: T) -> Result<StepDiagnostics<T>, SolveFailure> {
    Workspace::new(x.len()).step(x, tau)
}
