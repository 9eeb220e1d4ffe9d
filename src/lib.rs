//! # bgn-ensemble
//!
//! The original Barrett–Garcke–Nürnberg parametric finite element method for
//! curve-shortening (mean curvature) flow of closed plane curves, for thousands of curves
//! at once, on the GPU (wgpu) and on the CPU. The mathematics is in `shared/SPEC.md` and
//! the paper `shared/paper/bgn-convergence.tex`; equation names in comments are the
//! paper's labels.
//!
//! The crate is layered; each layer imports only the layers below it:
//!
//! | layer | module | what it holds |
//! | --- | --- | --- |
//! | front ends | `bgn` binary (`src/cli/`) | one file per subcommand |
//! | runs, paper | [`run`], [`paper`] | sweeps, outputs, plots, bench; reference flows and tables |
//! | backends | [`backend`] | [`Solver`] and its engines: reference, batched CPU, GPU |
//! | kernels | [`kernels`] | the WGSL kernels' bindings and records, and their CPU ports |
//! | model | [`model`] | curves, shapes, status rules, per-curve state, errors |
//!
//! `docs/architecture.md` draws the layers and a time step.

pub mod backend;
pub mod kernels;
pub mod model;
pub mod paper;
pub mod run;

pub use backend::solver::RunConfig;
pub use backend::{Backend, Solver};
pub use model::curve::{self, Batch};
pub use model::error::{Error, Result};
pub use model::real::{Precision, Real};
pub use model::shapes::{self, Shape};
pub use model::state::{CurveParams, Ensemble};
pub use model::status::Status;
