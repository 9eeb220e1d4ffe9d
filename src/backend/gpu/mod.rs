//! The wgpu backend: WGSL kernels in `shaders/` that advance a whole ragged batch of
//! curves, one [`Sequence`](crate::kernels::sequence::Sequence) of dispatches per time
//! step, with the data resident on the device.
//!
//! - [`context`]: adapter and device from the environment, compiled pipelines;
//! - [`engine`]: [`GpuEngine`], the [`Engine`](crate::backend::Engine) that plays the
//!   sequence of one flow kind;
//! - [`flows`]: [`FlowGroups`], the engine the solver uses: one `GpuEngine` per flow kind
//!   of the batch;
//! - [`node_texture`]: the step kernels' node arrays in storage textures on software
//!   adapters (`NodeStorage::Textures`) and the copies to and from their buffers;
//! - [`profile`]: per-kernel device time from timestamp queries (`bgn bench --profile`).
//!
//! Kernel sources, the include step, the f32/f64 preamble, bind group lists and shared
//! structs are in `kernels::wgsl`; every kernel has a CPU port of the same name in
//! `src/kernels/` (same bindings, same loops), and `tests/gpu.rs` checks one against the
//! other. A time step is one dispatch of the fused `step` kernel (`kernels::step`), or,
//! with `GpuEngine::sequence = Sequence::Unfused`, the three dispatches `assemble`,
//! `solve`, `update`. The other flows (SPEC §7) have their kernels: `assemble_forced` and
//! `step_forced`, `conserve` (area-preserving, between `solve` and `update`), `diffusion`
//! (the whole curve-diffusion step). Kernels are built in the variants of [`Variant`]:
//! f32, f64, and f32 arithmetic on f64 or fixed-point positions.

pub mod context;
pub mod engine;
pub mod flows;
pub mod node_texture;
pub mod profile;

pub use crate::kernels::wgsl::{Kernel, Variant};
pub use context::GpuContext;
pub use engine::{GpuEngine, Scratch};
pub use flows::FlowGroups;
