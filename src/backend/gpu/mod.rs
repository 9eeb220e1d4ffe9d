//! The wgpu backend: WGSL kernels in `shaders/` that advance a whole ragged batch of
//! curves, one dispatch sequence per time step, with the data resident on the device.
//!
//! - [`context`]: adapter and device from the environment, compiled pipelines;
//! - [`shaders`]: kernel sources, the f32/f64 preamble, bind group layouts, shared structs;
//! - [`engine`]: [`GpuEngine`], the `solver::Engine` that runs the kernels.
//!
//! Every kernel has a CPU port of the same name in `src/cpu/` (same bindings, same loops);
//! `tests/gpu.rs` checks one against the other. A time step is one dispatch of the fused
//! `step` kernel (`cpu::step`), or, with `GpuEngine::fused = false`, the three dispatches
//! `assemble`, `solve`, `update`. Kernels are built in the variants of
//! [`shaders::Variant`]: f32, f64, and f32 arithmetic on f64 positions (`step` only).

pub mod context;
pub mod engine;

pub use crate::kernels::wgsl::{Kernel, Variant};
pub use context::GpuContext;
pub use engine::{GpuEngine, Scratch};
