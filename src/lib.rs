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
//!
//! # Example
//!
//! A circle of radius 1 under curve-shortening flow keeps its shape and loses area at the
//! rate `dA/dt = -2 pi` (SPEC §3); BGN keeps that law to `O(h^2)`:
//!
//! ```
//! use bgn_ensemble::{Backend, Batch, Ensemble, Precision, RunConfig, Shape, Solver};
//!
//! let mut batch = Batch::new();
//! batch.push(&Shape::Circle { radius: 1.0, centre: [0.0, 0.0] }.sample(64))?;
//! let mut ensemble = Ensemble::uniform(batch, 1e-3, 0.1)?;
//! Solver::new(Backend::Cpu, Precision::F64)?.run(&mut ensemble, &RunConfig::default())?;
//! let state = &ensemble.states[0];
//! // The area law A(t) = A(0) - 2 pi t holds up to O(h^2 + tau): 0.09% of the area lost
//! // here (0.15% at J = 128, 0.003% with tau halved). 1% of it is the bound; tests/reference.rs
//! // measures the rates.
//! let lost = 2.0 * std::f64::consts::PI * 0.1;
//! assert!((state.area - (state.area0 - lost)).abs() < 0.01 * lost);
//! assert_eq!(state.status, bgn_ensemble::Status::Done);
//! # Ok::<(), bgn_ensemble::Error>(())
//! ```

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
