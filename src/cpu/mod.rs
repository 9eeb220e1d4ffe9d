//! CPU ports of the WGSL kernels in `shaders/`, one file per kernel with the same name,
//! the same buffers in the same (binding) order and the same loop structure.
//!
//! They are the reference: written for clarity, index loops and all, so that a reader can
//! hold `shaders/solve.wgsl` and `src/cpu/solve.rs` side by side. Every GPU test compares
//! against them, and the clear reference backend is nothing but these three kernels run
//! curve after curve. Fast variants live elsewhere and must never change these.

pub mod assemble;
pub mod solve;
pub mod step;
pub mod update;
