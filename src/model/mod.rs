//! The model: what every other layer talks about and nothing below it.
//!
//! - [`real`]: the arithmetic precisions (`f32`, `f64`) behind one trait;
//! - [`curve`]: ragged batches of closed polygons and their validation;
//! - [`shapes`]: the initial curve families (circle, ellipse, flower, star, CSV file);
//! - [`input_file`]: an input file read as untrusted data (regular file, size limit,
//!   encoding);
//! - [`polygon_file`]: the CSV polygon file and its rules;
//! - [`status`]: where a curve stands (codes shared with the WGSL kernels);
//! - [`record`]: what a step reports and the status rules ([`record::classify`]);
//! - [`flow`]: which flow a curve follows (mean curvature, forced, area-preserving,
//!   curve diffusion; SPEC §7);
//! - [`state`]: per-curve time step, state and the [`state::Ensemble`];
//! - [`diagnostics`]: area, length, mesh ratio, curvature, manifold distance;
//! - [`error`]: the library's typed errors.
//!
//! This layer never imports another module of the crate.

pub mod curve;
pub mod diagnostics;
pub mod error;
pub mod flow;
pub mod input_file;
pub mod polygon_file;
pub mod real;
pub mod record;
pub mod shapes;
pub mod state;
pub mod status;
