//! The wgpu backend: WGSL kernels in `shaders/` that advance a whole ragged batch of
//! curves, one dispatch sequence per time step, with the data resident on the device.
//!
//! - [`context`]: adapter and device from the environment, compiled pipelines;
//! - [`shaders`]: kernel sources, the f32/f64 preamble, bind group layouts, shared structs;
//! - [`engine`]: [`GpuEngine`], the `solver::Engine` that runs the kernels.
//!
//! Every kernel has a CPU port of the same name in `src/cpu/` (same bindings, same loops);
//! `tests/gpu.rs` checks one against the other.

pub mod context;
pub mod engine;
pub mod shaders;

pub use context::GpuContext;
pub use engine::{GpuEngine, Scratch};
