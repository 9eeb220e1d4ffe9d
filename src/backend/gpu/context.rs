//! Getting a device: the adapter chosen from the environment, the device with the
//! features a run needs, and the compiled pipelines, kept for the life of the process.
//!
//! Environment (the names wgpu itself uses):
//! - `WGPU_BACKEND`: a comma list of backends (`vulkan`, `gl`, `metal`, `dx12`);
//! - `WGPU_ADAPTER_NAME`: a case-insensitive substring of the adapter name, e.g. `llvmpipe`;
//! - `WGPU_POWER_PREF`: `low` or `high`, when no name is given.
//!
//! The device is created with `SHADER_F64` and `SHADER_INT64` when the adapter has both
//! (the f64 kernels test finiteness on the 64-bit pattern), and with `TIMESTAMP_QUERY` when
//! the adapter has it (used only by profiling, `engine::GpuEngine` with a profiler; a
//! feature that is enabled but unused costs nothing). Kernel execution lives in
//! `engine.rs`; this module never runs a kernel.

use std::sync::{Arc, Mutex, Once, OnceLock};

use crate::kernels::wgsl::{self, Kernel, NodeStorage, TexelFormat, Variant};
use crate::model::error::{Error, Result};

/// One bind group layout and compute pipeline per kernel, for one variant (every variant
/// has every kernel: they are written against `real` and the position functions) and one
/// node storage, each built on its first use: a run of mean curvature flow compiles no
/// kernel of the other flows.
pub struct Pipelines {
    pub variant: Variant,
    pub storage: NodeStorage,
    device: wgpu::Device,
    /// Indexed like [`Kernel::ALL`].
    built: Vec<OnceLock<Built>>,
}

struct Built {
    layout: wgpu::BindGroupLayout,
    pipeline: wgpu::ComputePipeline,
}

impl Pipelines {
    fn new(device: &wgpu::Device, variant: Variant, storage: NodeStorage) -> Self {
        Pipelines {
            variant,
            storage,
            device: device.clone(),
            built: Kernel::ALL.iter().map(|_| OnceLock::new()).collect(),
        }
    }

    pub fn layout(&self, k: Kernel) -> Result<&wgpu::BindGroupLayout> {
        Ok(&self.get(k)?.layout)
    }

    pub fn pipeline(&self, k: Kernel) -> Result<&wgpu::ComputePipeline> {
        Ok(&self.get(k)?.pipeline)
    }

    fn get(&self, k: Kernel) -> Result<&Built> {
        let slot = &self.built[k as usize];
        if let Some(b) = slot.get() {
            return Ok(b);
        }
        let b = self.build(k)?;
        // Another thread may have built it meanwhile: either is the same pipeline.
        Ok(slot.get_or_init(|| b))
    }

    fn build(&self, k: Kernel) -> Result<Built> {
        let (device, variant, storage) = (&self.device, self.variant, self.storage);
        let scope = ErrorScope::push(device);
        let entries: Vec<wgpu::BindGroupLayoutEntry> = k
            .bindings()
            .iter()
            .enumerate()
            .map(|(i, b)| wgpu::BindGroupLayoutEntry {
                binding: i as u32,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: match k.texel_format(b.name, variant, storage) {
                    Some(f) => wgpu::BindingType::StorageTexture {
                        access: if b.read_only {
                            wgpu::StorageTextureAccess::ReadOnly
                        } else {
                            wgpu::StorageTextureAccess::ReadWrite
                        },
                        format: texture_format(f),
                        view_dimension: wgpu::TextureViewDimension::D2,
                    },
                    None => wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Storage {
                            read_only: b.read_only,
                        },
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                },
                count: None,
            })
            .collect();
        let label = format!("{} {variant} ({})", k.name(), storage.name());
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some(&label),
            entries: &entries,
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some(&label),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let src = wgsl::source_with(k, variant, storage);
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(k.file()),
            source: wgpu::ShaderSource::Wgsl(src.into()),
        });
        let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(&label),
            layout: Some(&pipeline_layout),
            module: &module,
            entry_point: Some("main"),
            compilation_options: wgpu::PipelineCompilationOptions::default(),
            cache: None,
        });
        scope.pop(&format!("building the {} pipeline ({variant})", k.name()))?;
        Ok(Built { layout, pipeline })
    }
}

/// A device and queue with what was learnt about the adapter.
pub struct GpuContext {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    /// The device was created with `SHADER_F64` (and `SHADER_INT64`).
    pub has_f64: bool,
    /// The device was created with `TIMESTAMP_QUERY` (per-kernel times can be measured).
    pub has_timestamps: bool,
    pub limits: wgpu::Limits,
    /// The device can keep the step kernels' node arrays in storage textures
    /// ([`NodeStorage::Textures`]): read-write storage of every [`TexelFormat`] and
    /// textures at least [`wgsl::NODE_TEXTURE_WIDTH`] wide.
    pub has_node_textures: bool,
    /// Compiled on first use, one set per variant and node storage (indexed by
    /// [`Variant::index`] and the index in [`NodeStorage::ALL`]).
    pipelines: [Mutex<Option<Arc<Pipelines>>>; 2 * Variant::ALL.len()],
}

/// The wgpu format of a node texture's texels.
pub fn texture_format(f: TexelFormat) -> wgpu::TextureFormat {
    match f {
        TexelFormat::Rg32Float => wgpu::TextureFormat::Rg32Float,
        TexelFormat::Rgba32Float => wgpu::TextureFormat::Rgba32Float,
        TexelFormat::Rgba32Uint => wgpu::TextureFormat::Rgba32Uint,
    }
}

fn no_adapter(why: &str) -> Error {
    Error::Gpu(format!(
        "no GPU adapter found ({why}). On Debian/Ubuntu, install software Vulkan (lavapipe): \
         `apt-get install -y mesa-vulkan-drivers`; or run on the CPU with `--backend cpu`."
    ))
}

/// Keeps Mesa's Vulkan device-select layer from probing the window system when that
/// probe can only fail.
///
/// Mesa's implicit `VK_LAYER_MESA_device_select` connects to Wayland/X11 inside every
/// `vkCreateInstance` to rank the devices; without a valid `XDG_RUNTIME_DIR` (a headless
/// CI box, a container, a Slurm job) libwayland prints `error: XDG_RUNTIME_DIR is invalid
/// or not set in the environment.` twice on stderr. A compute-only run presents nothing
/// and picks its adapter through wgpu (`WGPU_ADAPTER_NAME`, `WGPU_POWER_PREF`), so the
/// layer has nothing to add: when the user has not configured it (`NODEVICE_SELECT`,
/// `MESA_VK_DEVICE_SELECT` unset) and `XDG_RUNTIME_DIR` is not a directory, this sets
/// `NODEVICE_SELECT=1`, the layer's own off switch (the Vulkan loader reads it at
/// instance creation). With a valid `XDG_RUNTIME_DIR` nothing is printed and nothing is
/// changed. wgpu (30 and 31) has no option to disable an implicit layer.
///
/// Runs once per process, from [`compute_instance`], the only place this crate creates a
/// `wgpu::Instance`.
fn quiet_device_select() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let set = |k: &str| std::env::var_os(k).is_some_and(|v| !v.is_empty());
        let runtime_dir_ok = std::env::var_os("XDG_RUNTIME_DIR")
            .is_some_and(|d| !d.is_empty() && std::path::Path::new(&d).is_dir());
        if set("NODEVICE_SELECT") || set("MESA_VK_DEVICE_SELECT") || runtime_dir_ok {
            return;
        }
        // SAFETY: `set_var` is unsound only when another thread reads or writes the
        // environment at the same time without std's environment lock, i.e. from C code
        // calling `getenv`. Every std reader (`std::env::var`, `Command`) takes the same
        // lock as `set_var`. The C code that reads the environment in this process is the
        // Vulkan loader, Mesa and EGL, which first run inside `wgpu::Instance::new`; that
        // call comes after this one, on this thread, and every instance of this crate is
        // made through `compute_instance`, so none of that C code is running yet. (The
        // crate's rayon pool and the test harness's threads read no environment from C.)
        unsafe { std::env::set_var("NODEVICE_SELECT", "1") };
    });
}

/// The wgpu instance for compute (backends from `WGPU_BACKEND`, no display handle), and
/// the backends it was asked for. The one place this crate creates an instance.
pub(crate) fn compute_instance() -> (wgpu::Instance, wgpu::Backends) {
    quiet_device_select();
    let desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
    let backends = desc.backends;
    (wgpu::Instance::new(desc), backends)
}

/// The adapter a run would use: the first whose name contains `WGPU_ADAPTER_NAME`, else
/// wgpu's choice for `WGPU_POWER_PREF`, among the backends of `WGPU_BACKEND`.
async fn choose_adapter() -> Result<wgpu::Adapter> {
    let (instance, backends) = compute_instance();
    let adapter = match std::env::var("WGPU_ADAPTER_NAME") {
        Ok(wanted) if !wanted.is_empty() => {
            let adapters = instance.enumerate_adapters(backends).await;
            let names: Vec<String> = adapters
                .iter()
                .map(|a| {
                    let i = a.get_info();
                    format!("{} ({:?})", i.name, i.backend)
                })
                .collect();
            let lower = wanted.to_lowercase();
            let found = adapters
                .into_iter()
                .find(|a| a.get_info().name.to_lowercase().contains(&lower));
            match found {
                Some(a) => a,
                None if names.is_empty() => {
                    return Err(no_adapter(&format!("WGPU_ADAPTER_NAME={wanted}")));
                }
                None => {
                    return Err(Error::Gpu(format!(
                        "WGPU_ADAPTER_NAME={wanted} matches none of the adapters: {}",
                        names.join(", ")
                    )));
                }
            }
        }
        _ => instance
            .request_adapter(&wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::from_env().unwrap_or_default(),
                ..Default::default()
            })
            .await
            .map_err(|e| no_adapter(&e.to_string()))?,
    };
    Ok(adapter)
}

/// The adapter [`GpuContext::from_env`] would pick, without creating a device (for
/// choosing a default backend); `None` when there is none.
pub fn probe_adapter() -> Option<wgpu::AdapterInfo> {
    pollster::block_on(choose_adapter())
        .ok()
        .map(|a| a.get_info())
}

/// Whether an adapter is a software rasteriser running on the CPU (llvmpipe/lavapipe,
/// SwiftShader, WARP): its device type says so, or its name does (drivers that report
/// `Other`).
pub fn is_software(info: &wgpu::AdapterInfo) -> bool {
    let name = info.name.to_lowercase();
    info.device_type == wgpu::DeviceType::Cpu
        || [
            "llvmpipe",
            "lavapipe",
            "swiftshader",
            "softpipe",
            "basic render driver",
        ]
        .iter()
        .any(|s| name.contains(s))
}

impl GpuContext {
    /// Picks the adapter from the environment and creates the device.
    pub fn from_env() -> Result<Self> {
        pollster::block_on(Self::from_env_async())
    }

    async fn from_env_async() -> Result<Self> {
        let adapter = choose_adapter().await?;
        let info = adapter.get_info();
        let f64_features = wgpu::Features::SHADER_F64 | wgpu::Features::SHADER_INT64;
        let has_f64 = adapter.features().contains(f64_features);
        let has_timestamps = adapter.features().contains(wgpu::Features::TIMESTAMP_QUERY);
        let yes = |b: bool| if b { "yes" } else { "no" };
        log::info!(
            "GPU adapter: {} ({:?}, {:?}, driver {} {}), f64: {}, timestamps: {}",
            info.name,
            info.backend,
            info.device_type,
            info.driver,
            info.driver_info,
            yes(has_f64),
            yes(has_timestamps)
        );
        let mut required_features = wgpu::Features::empty();
        if has_f64 {
            required_features |= f64_features;
        }
        // Asked for only where offered: requesting a feature the adapter lacks fails
        // device creation.
        if has_timestamps {
            required_features |= wgpu::Features::TIMESTAMP_QUERY;
        }
        // Read-write storage of rg32float, rgba32float and rgba32uint is an
        // adapter-specific format feature (WebGPU guarantees it for r32 formats only).
        let specific = wgpu::Features::TEXTURE_ADAPTER_SPECIFIC_FORMAT_FEATURES;
        let limits = adapter.limits();
        let has_node_textures = adapter.features().contains(specific)
            && limits.max_texture_dimension_2d >= wgsl::NODE_TEXTURE_WIDTH
            && limits.max_storage_textures_per_shader_stage >= 3
            && TexelFormat::ALL.iter().all(|&f| {
                adapter
                    .get_texture_format_features(texture_format(f))
                    .flags
                    .contains(wgpu::TextureFormatFeatureFlags::STORAGE_READ_WRITE)
            });
        if has_node_textures {
            required_features |= specific;
        }
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("bgn"),
                required_features,
                required_limits: limits.clone(),
                default_queue: wgpu::QueueDescriptor {
                    label: Some("bgn queue"),
                },
                experimental_features: wgpu::ExperimentalFeatures::disabled(),
                memory_hints: wgpu::MemoryHints::Performance,
                trace: wgpu::Trace::Off,
            })
            .await
            .map_err(|e| {
                Error::Gpu(format!(
                    "adapter {}: cannot create a device: {e}",
                    info.name
                ))
            })?;
        Ok(GpuContext {
            device,
            queue,
            info,
            has_f64,
            has_timestamps,
            limits,
            has_node_textures,
            pipelines: std::array::from_fn(|_| Mutex::new(None)),
        })
    }

    /// The context shared by everything in this process (created on first use). Device
    /// creation and, on lavapipe, pipeline compilation at first dispatch cost seconds, so
    /// solvers, tests and benches share one.
    pub fn shared() -> Result<Arc<GpuContext>> {
        static SHARED: OnceLock<Mutex<Option<Arc<GpuContext>>>> = OnceLock::new();
        let mut slot = SHARED
            .get_or_init(|| Mutex::new(None))
            .lock()
            .map_err(|_| Error::Gpu("GPU context lock poisoned".into()))?;
        if let Some(ctx) = slot.as_ref() {
            return Ok(ctx.clone());
        }
        let ctx = Arc::new(GpuContext::from_env()?);
        *slot = Some(ctx.clone());
        Ok(ctx)
    }

    /// `name (backend)` of the adapter.
    pub fn adapter_name(&self) -> String {
        format!("{} ({:?})", self.info.name, self.info.backend)
    }

    /// Fails with a clear message when `variant` cannot run on this adapter.
    pub fn check_variant(&self, variant: Variant) -> Result<()> {
        if variant.needs_f64() && !self.has_f64 {
            return Err(Error::Unsupported(format!(
                "{variant} was requested, but the GPU adapter {} has no SHADER_F64 + SHADER_INT64; \
                 use --precision f32, another adapter (WGPU_ADAPTER_NAME), or --backend cpu",
                self.adapter_name()
            )));
        }
        Ok(())
    }

    /// The node storage the step kernels use by default on this adapter: storage textures
    /// on a software adapter that has them ([`is_software`], [`Self::has_node_textures`]),
    /// else buffers. `BGN_GPU_NODE_STORAGE=buffers|textures` chooses (to measure either;
    /// textures where the device has none is an error). [`Self::pipelines`] gives f64
    /// arithmetic buffers whatever this says.
    pub fn node_storage(&self) -> Result<NodeStorage> {
        match std::env::var("BGN_GPU_NODE_STORAGE") {
            Ok(v) => {
                let s = NodeStorage::parse(&v).ok_or_else(|| {
                    Error::Gpu(format!(
                        "BGN_GPU_NODE_STORAGE={v}: expected `buffers` or `textures`"
                    ))
                })?;
                if s == NodeStorage::Textures && !self.has_node_textures {
                    return Err(Error::Unsupported(format!(
                        "BGN_GPU_NODE_STORAGE=textures, but the GPU adapter {} has no \
                         read-write storage textures of rg32float, rgba32float and rgba32uint",
                        self.adapter_name()
                    )));
                }
                Ok(s)
            }
            Err(_) if self.has_node_textures && is_software(&self.info) => {
                Ok(NodeStorage::Textures)
            }
            Err(_) => Ok(NodeStorage::Buffers),
        }
    }

    /// The pipelines of one variant and node storage, compiled on first use. f64
    /// arithmetic has no node textures (no f64 texel formats): it gets the buffer pipelines
    /// whatever `storage` says, and [`Pipelines::storage`] says so.
    pub fn pipelines(&self, variant: Variant, storage: NodeStorage) -> Result<Arc<Pipelines>> {
        self.check_variant(variant)?;
        let storage = match variant.real {
            crate::model::real::Precision::F32 => storage,
            crate::model::real::Precision::F64 => NodeStorage::Buffers,
        };
        if storage == NodeStorage::Textures && !self.has_node_textures {
            return Err(Error::Unsupported(format!(
                "node textures were asked for, but the GPU adapter {} has no read-write \
                 storage textures of rg32float, rgba32float and rgba32uint",
                self.adapter_name()
            )));
        }
        let at = 2 * variant.index() + usize::from(storage == NodeStorage::Textures);
        let mut slot = self.pipelines[at]
            .lock()
            .map_err(|_| Error::Gpu("pipeline cache lock poisoned".into()))?;
        if let Some(p) = slot.as_ref() {
            return Ok(p.clone());
        }
        let p = Arc::new(Pipelines::new(&self.device, variant, storage));
        *slot = Some(p.clone());
        Ok(p)
    }
}

/// Validation and out-of-memory error scopes around a piece of GPU work, turned into an
/// [`Error::Gpu`] when popped.
pub struct ErrorScope {
    // Fields drop in this order when the scope is dropped unpopped (an early return): the
    // inner scope first, as wgpu 31 requires (it panics on any other order).
    validation: wgpu::ErrorScopeGuard,
    oom: wgpu::ErrorScopeGuard,
}

impl ErrorScope {
    pub fn push(device: &wgpu::Device) -> Self {
        let oom = device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let validation = device.push_error_scope(wgpu::ErrorFilter::Validation);
        ErrorScope { oom, validation }
    }

    /// Pops both scopes (innermost first); `what` says what the work was.
    pub fn pop(self, what: &str) -> Result<()> {
        let validation = pollster::block_on(self.validation.pop());
        let oom = pollster::block_on(self.oom.pop());
        if let Some(e) = validation.or(oom) {
            return Err(Error::Gpu(format!("GPU error while {what}: {e}")));
        }
        Ok(())
    }
}
