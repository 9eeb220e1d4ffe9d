//! # bgn-ensemble
//!
//! The original Barrett–Garcke–Nürnberg parametric finite element method for
//! curve-shortening (mean curvature) flow of closed plane curves, for thousands of curves
//! at once, on the GPU (wgpu) and on the CPU. The mathematics is in `shared/SPEC.md` and
//! the paper `shared/paper/bgn-convergence.tex`; equation names in comments are the
//! paper's labels.
//!
//! Layout:
//! - [`curve`], [`shapes`]: ragged batches of polygons and the initial curve families;
//! - [`cpu`]: CPU ports of the WGSL kernels (`assemble`, `solve`, `update`), the reference;
//! - [`scheme`]: one BGN step of one curve, built from those kernels;
//! - [`batched`]: the fast CPU backend, the same step across interleaved chunks of curves;
//! - [`solver`]: the [`solver::Solver`] API over all backends;
//! - [`diagnostics`]: area, length, mesh ratio, curvature, manifold distance;
//! - [`gpu`]: the wgpu backend (WGSL kernels in `shaders/`);
//! - [`sweep`], [`ensemble`], [`output`], [`plots`]: sweep files, the ensemble runner, its
//!   output files and SVG plots (`bgn run`).

pub mod batched;
pub mod bench;
pub mod cpu;
pub mod curve;
pub mod diagnostics;
pub mod ensemble;
pub mod error;
pub mod expansions;
pub mod gpu;
pub mod measures;
pub mod output;
pub mod paper;
pub mod plots;
pub mod real;
pub mod reference_flow;
pub mod reference_flow_y2;
pub mod scheme;
pub mod shapes;
pub mod solver;
pub mod status;
pub mod sweep;

pub use curve::Batch;
pub use error::{Error, Result};
pub use real::{Precision, Real};
pub use shapes::Shape;
pub use solver::{Backend, CurveParams, Ensemble, RunConfig, Solver};
pub use status::Status;
