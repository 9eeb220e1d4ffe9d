//! The backends: engines that advance an [`Ensemble`] of curves, and the [`Solver`] that
//! picks one.
//!
//! - [`reference`](mod@reference): the clear CPU reference, one curve at a time, playing a
//!   [`Sequence`](crate::kernels::sequence::Sequence) through the kernel ports;
//! - [`batched`]: the fast CPU backend, interleaved chunks of curves on all cores;
//! - [`gpu`]: the wgpu backend, the WGSL kernels of `shaders/`;
//! - [`solver`]: [`Solver`], one API over all of them.
//!
//! Every engine obeys the same per-curve rules (`model::state`) and plays the kernels of
//! `kernels/` (the GPU and reference engines through `kernels::sequence`); an engine never
//! reaches into another.

pub mod batched;
pub mod gpu;
pub mod reference;
pub mod solver;

use crate::model::curve::Batch;
use crate::model::error::Result;
use crate::model::record::Limits;
use crate::model::state::{CurveState, Ensemble};

pub use solver::Solver;

/// Which implementation advances the curves.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// The clear CPU reference (`backend::reference`, the kernel ports of `src/kernels/`),
    /// one curve after another on one thread.
    Reference,
    /// The fast CPU backend, all cores.
    Cpu,
    /// The wgpu backend.
    Gpu,
}

impl Backend {
    pub fn name(self) -> &'static str {
        match self {
            Backend::Reference => "reference",
            Backend::Cpu => "cpu",
            Backend::Gpu => "gpu",
        }
    }
}

impl std::str::FromStr for Backend {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "reference" => Ok(Backend::Reference),
            "cpu" => Ok(Backend::Cpu),
            "gpu" => Ok(Backend::Gpu),
            other => Err(format!(
                "unknown backend `{other}` (expected gpu, cpu or reference)"
            )),
        }
    }
}

impl std::fmt::Display for Backend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A backend: owns the curves' state while it runs.
pub trait Engine {
    /// Takes the ensemble's current state (positions and states).
    fn load(&mut self, ens: &Ensemble, limits: &Limits) -> Result<()>;
    /// Advances every running curve `i` until it has completed `stop[i]` steps or is
    /// frozen; writes the new per-curve states into `states`.
    fn advance(&mut self, stop: &[u64], states: &mut [CurveState]) -> Result<()>;
    /// Writes the current polygons into `batch` (same layout as loaded).
    fn positions(&mut self, batch: &mut Batch<f64>) -> Result<()>;
    /// The device this engine runs on.
    fn device(&self) -> String;
}
