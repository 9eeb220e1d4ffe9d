//! The kernels of one BGN time step and their CPU ports.
//!
//! Each WGSL kernel in `shaders/` has a CPU port of the same name here, with the same
//! bindings and loops: [`assemble`], [`solve`], [`update`] and the fused [`step`]. The
//! ports are the reference every GPU test compares against. [`wgsl`] holds the kernel
//! list, each kernel's bindings, the `#[repr(C)]` records shared with WGSL and the
//! f32/f64 preprocessing with the include step for `shaders/shared/`; [`sequence`]
//! describes a time step once, as the ordered dispatches that every engine plays (and
//! plays it on the CPU ports); [`position`] is how positions are stored and the area and
//! length summed (`shaders/shared/position_*.wgsl`); [`layout`] is where each node lives
//! in the flat node arrays (curves grouped by J, node-major); [`scheme`] is the unfused step of one curve, a thin API
//! over that player.
//!
//! The flows beyond mean curvature flow (SPEC §7) have CPU ports of their own:
//! [`conserve`] (the area-preserving flow's second right-hand side and `kbar`) and
//! [`diffusion`] (the curve-diffusion step with its 3x3-block system); forced flow is
//! `assemble` with one more term. Each is the port of its WGSL kernel (`conserve.wgsl`,
//! `diffusion.wgsl`; `assemble.wgsl` and `step.wgsl` built with `shared/flow_forced.wgsl`).
//!
//! This layer depends only on `model`.

pub mod assemble;
pub mod conserve;
pub mod diffusion;
pub mod layout;
pub mod position;
pub mod scheme;
pub mod sequence;
pub mod solve;
pub mod step;
pub mod update;
pub mod wgsl;
