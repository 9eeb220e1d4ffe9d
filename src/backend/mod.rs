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
    /// Starts recording the device time of each kernel in every later `advance`
    /// (`bgn bench --profile`), or says why this engine cannot. Off by default: an
    /// engine that is never asked records nothing and runs as fast as it can.
    fn enable_profiling(&mut self) -> std::result::Result<(), String> {
        Err("this backend has no device timestamps (only the GPU backend is profiled)".into())
    }
    /// The kernel times of each `advance` since profiling was enabled or last taken, one
    /// entry per `advance`, oldest first (empty when not profiling).
    fn take_profile(&mut self) -> Vec<KernelTimes> {
        Vec::new()
    }
}

/// Device time of one kernel over one `advance`, from GPU timestamp queries.
#[derive(Clone, Debug, PartialEq)]
pub struct KernelTime {
    /// The kernel's name (`step`, or `assemble`, `solve`, `update`).
    pub kernel: &'static str,
    /// Summed device time of its dispatches (each over every active chunk).
    pub seconds: f64,
    /// Timed dispatches (one per time step per kernel of the sequence).
    pub dispatches: u64,
}

/// The kernels' device times over one `advance`, in order of first dispatch.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct KernelTimes {
    pub kernels: Vec<KernelTime>,
}

impl KernelTimes {
    /// Summed device time of all kernels.
    pub fn seconds(&self) -> f64 {
        self.kernels.iter().map(|k| k.seconds).sum()
    }
}

/// The fastest correct backend for this machine when none is asked for, and a one-line
/// reason for the user: [`Backend::Gpu`] on a hardware adapter (discrete, integrated or a
/// host GPU behind a hypervisor), else [`Backend::Cpu`]. A software adapter (llvmpipe /
/// lavapipe, SwiftShader, WARP) runs the same kernels on the CPU cores through an
/// emulated device and is slower than the batched CPU backend (docs: PLATFORM.md), so it
/// is never the default; `--backend gpu` still forces it.
///
/// Looks at the adapter [`gpu::GpuContext::from_env`] would pick (`WGPU_BACKEND`,
/// `WGPU_ADAPTER_NAME`, `WGPU_POWER_PREF` are honoured) without creating a device.
pub fn default_backend() -> (Backend, String) {
    choose_default(gpu::context::probe_adapter().as_ref())
}

/// The decision of [`default_backend`] over the adapter found (`None`: no adapter).
pub fn choose_default(adapter: Option<&wgpu::AdapterInfo>) -> (Backend, String) {
    use wgpu::DeviceType;
    let Some(info) = adapter else {
        return (
            Backend::Cpu,
            "no GPU adapter found; running on the CPU backend".into(),
        );
    };
    let name = format!("{} ({:?}, {:?})", info.name, info.backend, info.device_type);
    if gpu::context::is_software(info) {
        return (
            Backend::Cpu,
            format!(
                "GPU adapter {name} is a software renderer, slower than the CPU backend; \
                 running on the CPU (force it with --backend gpu)"
            ),
        );
    }
    match info.device_type {
        DeviceType::DiscreteGpu | DeviceType::IntegratedGpu | DeviceType::VirtualGpu => {
            (Backend::Gpu, format!("running on the GPU adapter {name}"))
        }
        DeviceType::Cpu | DeviceType::Other => (
            Backend::Cpu,
            format!(
                "GPU adapter {name} is not known to be hardware; running on the CPU \
                 (force it with --backend gpu)"
            ),
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info(name: &str, device_type: wgpu::DeviceType) -> wgpu::AdapterInfo {
        wgpu::AdapterInfo {
            name: name.into(),
            vendor: 0,
            device: 0,
            device_type,
            device_pci_bus_id: String::new(),
            driver: String::new(),
            driver_info: String::new(),
            backend: wgpu::Backend::Vulkan,
            subgroup_min_size: 4,
            subgroup_max_size: 128,
            transient_saves_memory: None,
            limit_bucket: None,
        }
    }

    #[test]
    fn hardware_adapters_pick_the_gpu() {
        use wgpu::DeviceType::*;
        for (name, t) in [
            ("NVIDIA H100 80GB HBM3", DiscreteGpu),
            ("AMD Radeon 780M (RADV PHOENIX)", IntegratedGpu),
            ("Intel(R) UHD Graphics 770", IntegratedGpu),
            ("Virtio-GPU Venus (NVIDIA A10)", VirtualGpu),
        ] {
            let (b, why) = choose_default(Some(&info(name, t)));
            assert_eq!(b, Backend::Gpu, "{name}: {why}");
            assert!(why.contains(name), "{why}");
        }
    }

    #[test]
    fn software_or_missing_adapters_pick_the_cpu() {
        use wgpu::DeviceType::*;
        for (name, t) in [
            ("llvmpipe (LLVM 15.0.6, 256 bits)", Cpu),
            ("SwiftShader Device (Subzero)", Cpu),
            ("Microsoft Basic Render Driver", Cpu),
            // A software renderer that reports another type is still caught by its name.
            ("llvmpipe (LLVM 15.0.6, 256 bits)", Other),
            ("SwiftShader Device (LLVM 10.0.0)", IntegratedGpu),
            ("some unknown adapter", Other),
        ] {
            let (b, why) = choose_default(Some(&info(name, t)));
            assert_eq!(b, Backend::Cpu, "{name}: {why}");
            assert!(why.contains(name) && why.contains("--backend gpu"), "{why}");
            assert!(!why.contains('\n'), "{why}");
        }
        let (b, why) = choose_default(None);
        assert_eq!(b, Backend::Cpu);
        assert!(why.contains("no GPU adapter"), "{why}");
    }
}
