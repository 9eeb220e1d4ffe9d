//! The GPU [`Engine`]: the whole ragged batch resident in device buffers, advanced by
//! playing a [`Sequence`] per time step: by default the fused `step` kernel (one dispatch
//! per step), or `assemble`, `solve`, `update` (three) with [`Sequence::Unfused`]. The
//! passes are recorded by iterating [`Sequence::dispatches`]; each dispatch binds the
//! chunk's buffers by the names of [`Kernel::bindings`].
//!
//! `advance` uploads only the per-curve stop steps, records up to
//! [`GpuEngine::steps_per_submit`] time steps per command buffer, submits them all, and
//! reads back only the per-curve state and diagnostics; `positions` reads the polygons
//! only when asked. There is no host round trip per step: curves that are frozen or have
//! reached their stop step are skipped by every kernel, so one dispatch sequence serves
//! curves with different `J`, `tau` and end times.
//!
//! A batch larger than one storage binding allows is split into chunks of whole curves,
//! each with its own buffers, all recorded into the same command buffers.
//!
//! With [`NodeStorage::Textures`] (software adapters, f32 arithmetic) the step kernels
//! bind `x`, `sinv` and `d` as storage textures ([`NodeTexture`]); `x` keeps its buffer
//! too, for the upload, the read-back and the kernels that bind buffers, and a copy
//! before a dispatch or a read brings whichever form is behind up to date.
//!
//! One engine plays the dispatches of one flow kind ([`Sequence::dispatches_for`]; the
//! kind of the loaded curves); a batch that mixes flows is split by kind into one engine
//! each by `backend::flows::FlowGroups`, so mean curvature flow runs exactly the kernels it
//! ran before the other flows existed.

use std::marker::PhantomData;
use std::sync::Arc;

use crate::backend::gpu::context::{ErrorScope, GpuContext, Pipelines};
use crate::backend::gpu::node_texture::NodeTexture;
use crate::backend::gpu::profile::Profiler;
use crate::backend::reference::positions_as;
use crate::backend::{Engine, KernelTimes};
use crate::kernels::layout::Layout;
use crate::kernels::position::Position;
use crate::kernels::sequence::{Dispatch, Sequence};
use crate::kernels::wgsl::{
    GpuCurve, GpuState, Kernel, NODE_TEXTURE_WIDTH, NodeStorage, Variant, WORKGROUP_SIZE,
    curve_real, diag,
};
use crate::model::curve::Batch;
use crate::model::error::{CurveProblem, Error, Result};
use crate::model::flow::FlowKind;
use crate::model::real::Real;
use crate::model::record::Limits;
use crate::model::state::{CurveParams, CurveState, Ensemble};
use crate::model::status::Status;

/// Device buffers of one chunk of whole groups of curves (`kernels::layout`; node indices
/// local to the chunk).
struct Chunk {
    /// First curve of the chunk in device order (`Layout::order`).
    first_curve: usize,
    curves_host: Vec<GpuCurve>,
    nodes: usize,
    curves: wgpu::Buffer,
    curve_real: wgpu::Buffer,
    state: wgpu::Buffer,
    diagnostics: wgpu::Buffer,
    node_curve: wgpu::Buffer,
    x: wgpu::Buffer,
    /// The scratch buffers `diag`, `rhs`, `sinv`, `z`, `d`, `dw`, `elim` (indexed like
    /// [`SCRATCH`]), allocated only once a kernel that binds them is played.
    scratch: [Option<wgpu::Buffer>; SCRATCH.len()],
    /// Indexed like [`Kernel::ALL`]; `None` until the kernel is first played.
    bind_groups: Vec<Option<wgpu::BindGroup>>,
    /// Read-back buffers by source buffer name, made on the first read and reused.
    staging: Vec<(&'static str, wgpu::Buffer)>,
    /// The node arrays that a kernel played so far binds as storage textures.
    textures: Vec<NodeTexture>,
}

/// The per-node scratch buffers and their reals per node.
/// `dw` is the area-preserving flow's second solution (`conserve`), `elim` the 3x3-block
/// elimination of curve diffusion (`diffusion`: six `real4` per node).
const SCRATCH: [(&str, u64); 7] = [
    ("diag", 4),
    ("rhs", 2),
    ("sinv", 4),
    ("z", 4),
    ("d", 2),
    ("dw", 2),
    ("elim", ELIM_REALS),
];

/// Reals per node of the curve-diffusion scratch `elim`.
const ELIM_REALS: u64 = 24;

/// Submissions between two looks at the per-curve states during an `advance`.
const CHECK_EVERY: u64 = 4;

impl Chunk {
    fn staging_buffer(&self, name: &str) -> &wgpu::Buffer {
        &self
            .staging
            .iter()
            .find(|(n, _)| *n == name)
            .expect("staging buffer made")
            .1
    }

    fn buffer(&self, name: &str) -> &wgpu::Buffer {
        match name {
            "curves" => &self.curves,
            "curve_real" => &self.curve_real,
            "state" => &self.state,
            "diagnostics" => &self.diagnostics,
            "node_curve" => &self.node_curve,
            "x" => &self.x,
            other => self
                .scratch_slot(other)
                .as_ref()
                .expect("scratch buffer allocated"),
        }
    }

    /// Whether buffer `name` exists (the scratch buffers only once bound by a kernel).
    fn has(&self, name: &str) -> bool {
        SCRATCH.iter().all(|(s, _)| *s != name) || self.scratch_slot(name).is_some()
    }

    /// Whether node array or buffer `name` exists in either form.
    fn has_data(&self, name: &str) -> bool {
        self.has(name) || self.texture(name).is_some()
    }

    fn texture(&self, name: &str) -> Option<&NodeTexture> {
        self.textures.iter().find(|t| t.name == name)
    }

    /// Brings the node arrays that `k` binds up to date in the form `k` binds them
    /// (`pipes` decides which are textures): a copy from the other form where that one is
    /// current.
    fn sync_for(&mut self, enc: &mut wgpu::CommandEncoder, k: Kernel, pipes: &Pipelines) {
        for b in k.bindings() {
            let wants_texture = k
                .texel_format(b.name, pipes.variant, pipes.storage)
                .is_some();
            let Some(i) = self.textures.iter().position(|t| t.name == b.name) else {
                continue;
            };
            // A kernel that binds buffers has them allocated (`prepare_kernel`); a scratch
            // array the texture kernel binds may have no buffer (nothing to copy then).
            let (t, has_buffer) = (&self.textures[i], self.has(b.name));
            if wants_texture && !t.current && has_buffer {
                t.copy_from(enc, self.buffer(b.name), self.nodes);
            } else if !wants_texture && t.current && has_buffer {
                t.copy_to(enc, self.buffer(b.name), self.nodes);
            }
            // Both forms are equal now where a copy was made; the one bound is current.
            self.textures[i].current = wants_texture || (t.current && !has_buffer);
        }
    }

    /// After `k` ran: the arrays it writes are current in the form it binds.
    fn written_by(&mut self, k: Kernel, pipes: &Pipelines) {
        for b in k.bindings().iter().filter(|b| !b.read_only) {
            let in_texture = k
                .texel_format(b.name, pipes.variant, pipes.storage)
                .is_some();
            if let Some(t) = self.textures.iter_mut().find(|t| t.name == b.name) {
                t.current = in_texture;
            }
        }
    }

    fn scratch_slot(&self, name: &str) -> &Option<wgpu::Buffer> {
        match SCRATCH.iter().position(|(s, _)| *s == name) {
            Some(i) => &self.scratch[i],
            None => unreachable!("no buffer named {name}"),
        }
    }

    /// Whether some curve of the chunk still takes a step (by the host copy `states` of
    /// the device states, indexed by batch curve).
    fn active(&self, states: &[GpuState]) -> bool {
        self.curves_host.iter().enumerate().any(|(j, c)| {
            let s = states[self.first_curve + j];
            s.status == Status::Running.code() && s.step < c.stop
        })
    }

    fn invocations(&self, k: Kernel) -> usize {
        if k.per_node() {
            self.nodes
        } else {
            self.curves_host.len()
        }
    }
}

/// The per-node scratch of the last step, read back for tests and diagnosis.
#[derive(Clone, Debug)]
pub struct Scratch<T, X = [T; 2]> {
    pub x: Vec<X>,
    pub diag: Vec<[T; 4]>,
    pub rhs: Vec<[T; 2]>,
    pub sinv: Vec<[T; 4]>,
    pub z: Vec<[T; 4]>,
    pub d: Vec<[T; 2]>,
    /// The area-preserving flow's second solution (`conserve`).
    pub dw: Vec<[T; 2]>,
}

/// The wgpu backend computing in precision `T` (`f32` or `f64`) with positions stored as
/// `X` (`kernels::position`; by default plainly in `T`; `GpuEngine<f32, [f64; 2]>` is f32
/// arithmetic on f64 positions, `GpuEngine<f32, Fixed>` on fixed-point positions).
pub struct GpuEngine<T, X = [T; 2]> {
    ctx: Arc<GpuContext>,
    pipes: Arc<Pipelines>,
    chunks: Vec<Chunk>,
    /// Host copy of the device states after the last read-back, in device order.
    states: Vec<GpuState>,
    offsets: Vec<u32>,
    /// Where the loaded batch's curves and nodes are on the device.
    layout: Layout,
    /// Curves per group of the layout (`Layout::grouped`): by default the adapter's
    /// subgroup size (8 on lavapipe, 32 on NVIDIA), 1 for the curve-contiguous layout.
    /// Takes effect at the next `load`.
    pub group_width: usize,
    /// Time steps recorded per command buffer.
    pub steps_per_submit: u32,
    /// The dispatches of one time step: [`Sequence::Fused`] (default) or
    /// [`Sequence::Unfused`].
    pub sequence: Sequence,
    /// Largest node count of one chunk (defaults to what the storage binding limit allows
    /// for the largest buffer of mean curvature flow; curve diffusion, whose `elim` holds
    /// 24 reals per node, takes at most what the limit allows for that).
    pub max_chunk_nodes: usize,
    /// The largest storage binding of the device, in bytes.
    binding_bytes: u64,
    /// The flow kind of the loaded curves, whose dispatches the engine plays.
    kind: FlowKind,
    /// What the loaded curves are called in error messages: their indices in the batch the
    /// user gave (`FlowGroups` loads part of it); `None`: their own indices.
    pub curve_ids: Option<Vec<usize>>,
    /// Per-kernel timestamps (`None`, the default: one untimed pass per submission).
    profiler: Option<Profiler>,
    _real: PhantomData<(T, X)>,
}

/// The first `n` elements of a read-back buffer (none for a buffer never allocated).
fn nodes_of<X: bytemuck::Pod>(bytes: &[u8], n: usize) -> Vec<X> {
    if bytes.is_empty() {
        return Vec::new();
    }
    bytemuck::pod_collect_to_vec::<u8, X>(bytes)[..n].to_vec()
}

/// Curves per layout group on `info`: its subgroup size (lanes that run in lockstep),
/// between 1 and 64, or `BGN_GPU_GROUP_WIDTH` where set (to measure other widths; 1 is
/// the curve-contiguous layout).
pub fn default_group_width(info: &wgpu::AdapterInfo) -> usize {
    let asked = std::env::var("BGN_GPU_GROUP_WIDTH")
        .ok()
        .and_then(|v| v.trim().parse::<usize>().ok());
    asked
        .unwrap_or(info.subgroup_max_size as usize)
        .clamp(1, WORKGROUP_SIZE as usize)
}

fn real_size<T>() -> u64 {
    std::mem::size_of::<T>() as u64
}

impl<T: Real, X: Position<T>> GpuEngine<T, X> {
    /// The kernel variant of `(T, X)`.
    pub fn variant() -> Result<Variant> {
        Variant::new(T::PRECISION, X::KIND).ok_or_else(|| {
            Error::Unsupported(format!(
                "the GPU has no {} kernels with {} positions",
                T::PRECISION,
                X::KIND
            ))
        })
    }

    /// An engine on the process-wide shared context.
    pub fn new() -> Result<Self> {
        Self::with_context(GpuContext::shared()?)
    }

    pub fn with_context(ctx: Arc<GpuContext>) -> Result<Self> {
        let pipes = ctx.pipelines(Self::variant()?, ctx.node_storage()?)?;
        let binding = ctx
            .limits
            .max_storage_buffer_binding_size
            .min(ctx.limits.max_buffer_size);
        let max_chunk_nodes = Self::chunk_cap(&ctx, binding, pipes.storage);
        let group_width = default_group_width(&ctx.info);
        Ok(GpuEngine {
            ctx,
            pipes,
            chunks: Vec::new(),
            states: Vec::new(),
            offsets: vec![0],
            layout: Layout::contiguous(&[]),
            group_width,
            steps_per_submit: 128,
            sequence: Sequence::Fused,
            max_chunk_nodes,
            binding_bytes: binding,
            kind: FlowKind::Mcf,
            curve_ids: None,
            profiler: None,
            _real: PhantomData,
        })
    }

    pub fn context(&self) -> &Arc<GpuContext> {
        &self.ctx
    }

    /// Nodes a chunk may hold: what one storage binding of `binding` bytes allows for the
    /// largest per-node buffers (4 reals or 2 positions per node), and with node textures
    /// also what one texture holds.
    fn chunk_cap(ctx: &GpuContext, binding: u64, storage: NodeStorage) -> usize {
        let by_binding = binding / (4 * real_size::<T>()).max(real_size::<X>());
        let by_texture = match storage {
            NodeStorage::Buffers => u64::MAX,
            NodeStorage::Textures => {
                u64::from(NODE_TEXTURE_WIDTH) * u64::from(ctx.limits.max_texture_dimension_2d)
            }
        };
        by_binding.min(by_texture).min(u32::MAX as u64) as usize
    }

    /// Where the step kernels keep `x`, `sinv` and `d` ([`GpuContext::node_storage`] by
    /// default).
    pub fn node_storage(&self) -> NodeStorage {
        self.pipes.storage
    }

    /// Chooses the node storage of the step kernels; before [`Engine::load`] (an engine
    /// with a batch loaded keeps its storage). f64 arithmetic has buffers only
    /// ([`GpuContext::pipelines`]).
    pub fn set_node_storage(&mut self, storage: NodeStorage) -> Result<()> {
        if !self.chunks.is_empty() {
            return Err(Error::Gpu(
                "set_node_storage: a batch is loaded; choose the storage before load".into(),
            ));
        }
        self.pipes = self.ctx.pipelines(self.pipes.variant, storage)?;
        self.max_chunk_nodes = Self::chunk_cap(&self.ctx, self.binding_bytes, self.pipes.storage);
        Ok(())
    }

    fn storage(&self, label: &str, bytes: &[u8], extra: wgpu::BufferUsages) -> wgpu::Buffer {
        // Exactly the data (kernels use `arrayLength`); every element is a multiple of 4
        // bytes, and an empty binding is invalid.
        let size = (bytes.len() as u64).max(4);
        let buf = self.ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size,
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_DST
                | wgpu::BufferUsages::COPY_SRC
                | extra,
            mapped_at_creation: false,
        });
        if !bytes.is_empty() {
            self.ctx.queue.write_buffer(&buf, 0, bytes);
        }
        buf
    }

    fn scratch_buffer(&self, label: &str, nodes: usize, reals_per_node: u64) -> wgpu::Buffer {
        let size = (nodes as u64 * reals_per_node * real_size::<T>()).max(16);
        self.ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size,
            // COPY_DST: a node texture may be copied into it (`Chunk::sync_for`).
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_SRC
                | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        })
    }

    /// The chunk of device curves `first_curve..end_curve` (whole groups); `positions`
    /// is the whole batch in the device layout.
    fn build_chunk(
        &self,
        ens: &Ensemble,
        positions: &[X],
        limits: &Limits,
        first_curve: usize,
        end_curve: usize,
    ) -> Result<Chunk> {
        let layout = &self.layout;
        let first_node = layout.first_node(first_curve);
        let nodes = layout.first_node(end_curve) - first_node;
        let mut curves_host = Vec::with_capacity(end_curve - first_curve);
        let mut reals: Vec<T> = Vec::with_capacity((end_curve - first_curve) * curve_real::LEN);
        let mut states = Vec::with_capacity(end_curve - first_curve);
        let mut diags: Vec<T> = Vec::with_capacity((end_curve - first_curve) * diag::LEN);
        let mut node_curve = vec![0u32; nodes];
        for dev in first_curve..end_curve {
            let i = layout.order[dev];
            let p: &CurveParams = &ens.params[i];
            let s: &CurveState = &ens.states[i];
            let id = self.id(i);
            let too_big = |what: &'static str, value: u64| Error::Parameter {
                curve: id,
                what,
                value: value as f64,
                why: "the GPU backend counts steps in 32 bits (at most 4294967295)",
            };
            let steps = u32::try_from(p.steps).map_err(|_| too_big("steps", p.steps))?;
            let step = u32::try_from(s.step).map_err(|_| too_big("step", s.step))?;
            let status_step =
                u32::try_from(s.status_step).map_err(|_| too_big("status_step", s.status_step))?;
            curves_host.push(GpuCurve {
                offset: (layout.offset[dev] - first_node) as u32,
                stride: layout.stride[dev] as u32,
                nodes: layout.nodes[dev] as u32,
                steps,
                stop: 0,
            });
            for j in 0..layout.nodes[dev] {
                node_curve[layout.index(dev, j) - first_node] = (dev - first_curve) as u32;
            }
            // As in model::record::classify, in the run's precision; a curve of a flow that
            // keeps its area is never extinct.
            let tau = T::of(p.tau);
            let extinct_below = if p.flow.can_vanish() {
                (T::of(limits.extinction_area_fraction) * T::of(s.area0))
                    .max(T::of(4.0) * T::PI() * tau)
            } else {
                T::of(f64::NEG_INFINITY)
            };
            let mut r = [T::zero(); curve_real::LEN];
            r[curve_real::TAU] = tau;
            r[curve_real::EXTINCT_BELOW] = extinct_below;
            r[curve_real::MIN_EDGE_FRACTION] = T::of(limits.min_edge_fraction);
            r[curve_real::OFFSET] = T::of(p.flow.forcing().unwrap_or(0.0));
            reals.extend_from_slice(&r);
            states.push(GpuState {
                step,
                status: s.status.code(),
                status_step,
                pad: 0,
            });
            let mut dg = [T::zero(); diag::LEN];
            dg[diag::AREA] = T::of(s.area);
            dg[diag::LENGTH] = T::of(s.length);
            dg[diag::MIN_EDGE] = T::of(s.min_edge);
            dg[diag::MAX_EDGE] = T::of(s.max_edge);
            dg[diag::MAX_CURVATURE] = T::of(s.max_curvature);
            dg[diag::MAX_MESH_RATIO] = T::of(s.max_mesh_ratio);
            diags.extend_from_slice(&dg);
        }
        let x: Vec<X> = positions[first_node..first_node + nodes].to_vec();
        let none = wgpu::BufferUsages::empty();
        let mut chunk = Chunk {
            first_curve,
            nodes,
            curves: self.storage("curves", bytemuck::cast_slice(&curves_host), none),
            curve_real: self.storage("curve_real", bytemuck::cast_slice(&reals), none),
            state: self.storage("state", bytemuck::cast_slice(&states), none),
            diagnostics: self.storage("diagnostics", bytemuck::cast_slice(&diags), none),
            node_curve: self.storage("node_curve", bytemuck::cast_slice(&node_curve), none),
            x: self.storage("x", bytemuck::cast_slice(&x), none),
            scratch: Default::default(),
            curves_host,
            bind_groups: vec![None; Kernel::ALL.len()],
            staging: Vec::new(),
            textures: Vec::new(),
        };
        for d in self.dispatches() {
            self.prepare_kernel(&mut chunk, d.kernel)?;
        }
        Ok(chunk)
    }

    /// The name of loaded curve `i` in messages ([`Self::curve_ids`]).
    fn id(&self, i: usize) -> usize {
        self.curve_ids
            .as_ref()
            .and_then(|ids| ids.get(i).copied())
            .unwrap_or(i)
    }

    /// The dispatches of one time step of the loaded curves' flow.
    fn dispatches(&self) -> &'static [Dispatch] {
        self.sequence.dispatches_for(self.kind)
    }

    /// Allocates the scratch buffers kernel `k` binds and its bind group, if not yet made
    /// (and builds the kernel's pipeline on its first use).
    fn prepare_kernel(&self, chunk: &mut Chunk, k: Kernel) -> Result<()> {
        if chunk.bind_groups[k as usize].is_some() {
            return Ok(());
        }
        let layout = self.pipes.layout(k)?;
        let (variant, storage) = (self.pipes.variant, self.pipes.storage);
        for b in k.bindings() {
            if let Some(format) = k.texel_format(b.name, variant, storage) {
                if chunk.texture(b.name).is_none() {
                    let t = NodeTexture::new(&self.ctx.device, b.name, format, chunk.nodes);
                    chunk.textures.push(t);
                }
            } else if let Some(i) = SCRATCH.iter().position(|(s, _)| *s == b.name)
                && chunk.scratch[i].is_none()
            {
                chunk.scratch[i] = Some(self.scratch_buffer(b.name, chunk.nodes, SCRATCH[i].1));
            }
        }
        let bg = {
            let chunk = &*chunk;
            let entries: Vec<wgpu::BindGroupEntry> = k
                .bindings()
                .iter()
                .enumerate()
                .map(|(i, b)| wgpu::BindGroupEntry {
                    binding: i as u32,
                    resource: match k.texel_format(b.name, variant, storage) {
                        Some(_) => match chunk.texture(b.name) {
                            Some(t) => wgpu::BindingResource::TextureView(&t.view),
                            None => unreachable!("node texture {} made above", b.name),
                        },
                        None => chunk.buffer(b.name).as_entire_binding(),
                    },
                })
                .collect();
            self.ctx
                .device
                .create_bind_group(&wgpu::BindGroupDescriptor {
                    label: Some(k.name()),
                    layout,
                    entries: &entries,
                })
        };
        chunk.bind_groups[k as usize] = Some(bg);
        Ok(())
    }

    /// [`Self::prepare_kernel`] on every chunk.
    fn prepare(&mut self, k: Kernel) -> Result<()> {
        let mut chunks = std::mem::take(&mut self.chunks);
        let r = chunks
            .iter_mut()
            .try_for_each(|c| self.prepare_kernel(c, k));
        self.chunks = chunks;
        r
    }

    /// Sets the per-curve stop steps (`min(stop, steps)`) on the device.
    pub fn set_stops(&mut self, stop: &[u64]) -> Result<()> {
        if stop.len() != self.states.len() {
            return Err(Error::Gpu(format!(
                "advance got {} stop steps for {} curves",
                stop.len(),
                self.states.len()
            )));
        }
        for chunk in &mut self.chunks {
            for (k, c) in chunk.curves_host.iter_mut().enumerate() {
                let s = stop[self.layout.order[chunk.first_curve + k]].min(c.steps as u64);
                c.stop = s as u32;
            }
            self.ctx
                .queue
                .write_buffer(&chunk.curves, 0, bytemuck::cast_slice(&chunk.curves_host));
        }
        Ok(())
    }

    /// Records one dispatch over every chunk. Chunks with `active[c]` false are left out
    /// (none of their curves takes a step).
    fn dispatch(&self, pass: &mut wgpu::ComputePass<'_>, dispatch: Dispatch, active: &[bool]) {
        let k = dispatch.kernel;
        let Ok(pipeline) = self.pipes.pipeline(k) else {
            // Built by `prepare` before any dispatch is recorded.
            return;
        };
        pass.set_pipeline(pipeline);
        for (chunk, _) in self.chunks.iter().zip(active).filter(|(_, a)| **a) {
            let n = chunk.invocations(k) as u32;
            if n == 0 {
                continue;
            }
            let groups = n.div_ceil(WORKGROUP_SIZE);
            let gx = groups.min(self.ctx.limits.max_compute_workgroups_per_dimension);
            let gy = groups.div_ceil(gx);
            pass.set_bind_group(0, chunk.bind_groups[k as usize].as_ref(), &[]);
            pass.dispatch_workgroups(gx, gy, 1);
        }
    }

    /// The most steps a curve still takes (by the host copy of the states), and per chunk
    /// whether any of its curves does.
    fn steps_left(&self) -> (u64, Vec<bool>) {
        let mut k = 0u64;
        for chunk in &self.chunks {
            for (j, c) in chunk.curves_host.iter().enumerate() {
                let s = self.states[chunk.first_curve + j];
                if s.status == Status::Running.code() && s.step < c.stop {
                    k = k.max((c.stop - s.step) as u64);
                }
            }
        }
        let active = self.chunks.iter().map(|c| c.active(&self.states)).collect();
        (k, active)
    }

    /// Records and submits time steps of [`Self::sequence`] until every curve has reached
    /// its stop step or is frozen. Every [`CHECK_EVERY`] submissions it waits for the
    /// device and reads the per-curve states back: once no curve takes a step nothing more
    /// is submitted, and chunks whose curves are all done are no longer dispatched (the
    /// kernels would skip those curves anyway, so the results are the same).
    ///
    /// With a profiler ([`Engine::enable_profiling`]) every dispatch gets a compute pass of
    /// its own with timestamps at its start and end, and the submissions are capped so
    /// that their timestamps fit one query set; the profiler's sums for this advance are
    /// complete when this returns. Without one, all the steps of a submission share one
    /// untimed pass, as before: the default path gets no extra pass boundaries and no
    /// query writes.
    fn submit_steps(&mut self) -> Result<()> {
        // Taken out for the loop (the passes borrow it while `self.dispatch` borrows
        // `self`), and put back whatever the outcome.
        let mut profiler = self.profiler.take();
        let r = self.submit_steps_with(profiler.as_mut());
        if let Some(p) = profiler.as_mut() {
            p.finish_advance();
        }
        self.profiler = profiler;
        r
    }

    fn submit_steps_with(&mut self, mut profiler: Option<&mut Profiler>) -> Result<()> {
        let dispatches = self.dispatches();
        self.check_one_form(dispatches)?;
        for d in dispatches {
            self.prepare(d.kernel)?;
        }
        let (mut left, mut active) = self.steps_left();
        let mut submissions = 0u64;
        let mut per_submit = self.steps_per_submit.max(1) as u64;
        if profiler.is_some() {
            per_submit = per_submit.min((Profiler::MAX_PASSES as usize / dispatches.len()) as u64);
        }
        while left > 0 {
            let m = left.min(per_submit);
            let mut enc = self
                .ctx
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("steps"),
                });
            self.sync_for(&mut enc, dispatches);
            if let Some(prof) = profiler.as_deref_mut() {
                let slot =
                    prof.begin_submission(&self.ctx.device, (m as usize * dispatches.len()) as u32);
                for _ in 0..m {
                    for &d in dispatches {
                        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                            label: Some(d.kernel.name()),
                            timestamp_writes: Some(prof.pass(slot, d.kernel)),
                        });
                        self.dispatch(&mut pass, d, &active);
                    }
                }
                prof.end_submission(&mut enc, slot);
            } else {
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("bgn steps"),
                    timestamp_writes: None,
                });
                for _ in 0..m {
                    for &d in dispatches {
                        self.dispatch(&mut pass, d, &active);
                    }
                }
            }
            self.written_by(dispatches);
            self.ctx.queue.submit([enc.finish()]);
            left -= m;
            submissions += 1;
            // This also bounds the queue of a very long advance (the device is busy
            // anyway; the host only waits).
            if submissions.is_multiple_of(CHECK_EVERY) && left > 0 {
                let states = self.read_gpu_states()?;
                self.states = states;
                if let Some(prof) = profiler.as_deref_mut() {
                    // The device is idle now: reading the timestamps costs no wait, and
                    // the slots can be reused.
                    prof.drain(&self.ctx.device)?;
                }
                let (still, now_active) = self.steps_left();
                left = left.min(still);
                active = now_active;
            }
        }
        if let Some(prof) = profiler {
            prof.drain(&self.ctx.device)?;
        }
        Ok(())
    }

    /// Runs one kernel once over the batch, as one dispatch of a [`Sequence`] (for the
    /// per-kernel cross-checks). The stop steps of [`Self::set_stops`] decide which
    /// curves are active.
    pub fn run_kernel(&mut self, k: Kernel) -> Result<()> {
        let scope = ErrorScope::push(&self.ctx.device);
        self.prepare(k)?;
        let all = vec![true; self.chunks.len()];
        let mut enc = self
            .ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some(k.name()),
            });
        self.sync_for(&mut enc, &[Dispatch { kernel: k }]);
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(k.name()),
                timestamp_writes: None,
            });
            self.dispatch(&mut pass, Dispatch { kernel: k }, &all);
        }
        self.written_by(&[Dispatch { kernel: k }]);
        self.ctx.queue.submit([enc.finish()]);
        scope.pop(&format!("running {}", k.name()))
    }

    /// The dispatches of one pass must agree on the form (texture or buffer) of every node
    /// array they share, since nothing can be copied inside a pass; the sequences do (the
    /// step kernels, the only ones with textures, are played alone).
    fn check_one_form(&self, dispatches: &[Dispatch]) -> Result<()> {
        let pipes = &self.pipes;
        let form = |k: Kernel, name: &str| k.texel_format(name, pipes.variant, pipes.storage);
        for (i, a) in dispatches.iter().enumerate() {
            for b in &dispatches[i + 1..] {
                for x in a.kernel.bindings() {
                    let both = b.kernel.bindings().iter().any(|y| y.name == x.name);
                    if both && form(a.kernel, x.name).is_some() != form(b.kernel, x.name).is_some()
                    {
                        return Err(Error::Gpu(format!(
                            "internal: {} and {} bind `{}` in different forms in one pass",
                            a.kernel.name(),
                            b.kernel.name(),
                            x.name
                        )));
                    }
                }
            }
        }
        Ok(())
    }

    /// Records, before a pass of `dispatches` ([`Self::check_one_form`]), the copies that
    /// bring every node array they bind up to date in the form they bind it
    /// (`Chunk::sync_for`).
    fn sync_for(&mut self, enc: &mut wgpu::CommandEncoder, dispatches: &[Dispatch]) {
        let pipes = self.pipes.clone();
        for chunk in &mut self.chunks {
            for d in dispatches {
                chunk.sync_for(enc, d.kernel, &pipes);
            }
        }
    }

    /// After a pass of `dispatches`: what they wrote is current in their form.
    fn written_by(&mut self, dispatches: &[Dispatch]) {
        let pipes = self.pipes.clone();
        for chunk in &mut self.chunks {
            for d in dispatches {
                chunk.written_by(d.kernel, &pipes);
            }
        }
    }

    /// Copies the buffers `names` of every chunk to the host, in one submission (an empty
    /// vector for a scratch buffer that was never allocated). The read-back buffers are
    /// made on first use and kept with the chunk.
    fn read(&mut self, names: &[&'static str]) -> Result<Vec<Vec<Vec<u8>>>> {
        let ctx = self.ctx.clone();
        let mut enc = ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("read"),
            });
        for chunk in &mut self.chunks {
            for &name in names {
                if !chunk.has_data(name) {
                    continue;
                }
                // From the texture where it holds the current values (whole rows), else
                // from the buffer; a staging buffer too small for that (made before the
                // texture existed) is made again.
                let texture = chunk
                    .texture(name)
                    .filter(|t| t.current || !chunk.has(name))
                    .map(|t| t.size(chunk.nodes));
                let size = texture.unwrap_or_else(|| chunk.buffer(name).size());
                let fits = |(n, st): &(&str, wgpu::Buffer)| *n == name && st.size() >= size;
                if !chunk.staging.iter().any(fits) {
                    let st = ctx.device.create_buffer(&wgpu::BufferDescriptor {
                        label: Some("staging"),
                        size,
                        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                        mapped_at_creation: false,
                    });
                    chunk.staging.retain(|(n, _)| *n != name);
                    chunk.staging.push((name, st));
                }
                let st = chunk.staging_buffer(name);
                match chunk.texture(name).filter(|_| texture.is_some()) {
                    Some(t) => t.copy_rows_to(&mut enc, st, chunk.nodes),
                    None => enc.copy_buffer_to_buffer(chunk.buffer(name), 0, st, 0, size),
                }
            }
        }
        ctx.queue.submit([enc.finish()]);
        let (tx, rx) = std::sync::mpsc::channel();
        for chunk in &self.chunks {
            for &name in names.iter().filter(|n| chunk.has_data(n)) {
                let tx = tx.clone();
                chunk
                    .staging_buffer(name)
                    .slice(..)
                    .map_async(wgpu::MapMode::Read, move |r| drop(tx.send(r)));
            }
        }
        drop(tx);
        ctx.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::Gpu(format!("waiting for the GPU: {e}")))?;
        for r in rx.iter() {
            r.map_err(|e| Error::Gpu(format!("reading back GPU buffers: {e}")))?;
        }
        let mut out = Vec::new();
        for chunk in &self.chunks {
            let mut v = Vec::new();
            for &name in names {
                if !chunk.has_data(name) {
                    v.push(Vec::new());
                    continue;
                }
                let st = chunk.staging_buffer(name);
                let bytes = st
                    .slice(..)
                    .get_mapped_range()
                    .map_err(|e| Error::Gpu(format!("reading back GPU buffers: {e}")))?
                    .to_vec();
                st.unmap();
                v.push(bytes);
            }
            out.push(v);
        }
        Ok(out)
    }

    /// The device states of the whole batch (waits for the device).
    fn read_gpu_states(&mut self) -> Result<Vec<GpuState>> {
        let data = self.read(&["state"])?;
        let mut out = Vec::with_capacity(self.states.len());
        for (chunk, bufs) in self.chunks.iter().zip(&data) {
            let st: &[GpuState] = bytemuck::cast_slice(&bufs[0]);
            out.extend_from_slice(&st[..chunk.curves_host.len()]);
        }
        Ok(out)
    }

    /// Reads back the per-curve states and diagnostics into `states` (area0 is kept).
    pub fn read_states(&mut self, states: &mut [CurveState]) -> Result<()> {
        let data = self.read(&["state", "diagnostics"])?;
        for (chunk, bufs) in self.chunks.iter().zip(&data) {
            let n = chunk.curves_host.len();
            let st: &[GpuState] = bytemuck::cast_slice(&bufs[0]);
            let dg: &[T] = bytemuck::cast_slice(&bufs[1]);
            for k in 0..n {
                let dev = chunk.first_curve + k;
                let i = self.layout.order[dev];
                let g = st[k];
                let status = Status::from_code(g.status).ok_or_else(|| {
                    Error::Gpu(format!(
                        "curve {}: the GPU wrote status code {}",
                        self.id(i),
                        g.status
                    ))
                })?;
                let d = &dg[k * diag::LEN..(k + 1) * diag::LEN];
                let s = &mut states[i];
                s.step = g.step as u64;
                s.status = status;
                s.status_step = g.status_step as u64;
                s.area = d[diag::AREA].f64();
                s.length = d[diag::LENGTH].f64();
                s.min_edge = d[diag::MIN_EDGE].f64();
                s.max_edge = d[diag::MAX_EDGE].f64();
                s.max_curvature = d[diag::MAX_CURVATURE].f64();
                s.max_mesh_ratio = d[diag::MAX_MESH_RATIO].f64();
                self.states[dev] = g;
            }
        }
        Ok(())
    }

    /// Tells the device about curves the caller has frozen since the last read-back
    /// (`states[i]` no longer running where the device copy still is, as the solver's
    /// self-intersection check does): they take no further step.
    fn freeze_stopped(&mut self, states: &[CurveState]) -> Result<()> {
        if states.len() != self.states.len() {
            return Err(Error::Gpu(format!(
                "advance got {} states for {} curves",
                states.len(),
                self.states.len()
            )));
        }
        for chunk in &self.chunks {
            for j in 0..chunk.curves_host.len() {
                let dev = chunk.first_curve + j;
                let host = &states[self.layout.order[dev]];
                let g = &mut self.states[dev];
                if g.status == Status::Running.code() && host.status != Status::Running {
                    g.status = host.status.code();
                    g.status_step = host.status_step as u32;
                    self.ctx.queue.write_buffer(
                        &chunk.state,
                        (j * std::mem::size_of::<GpuState>()) as u64,
                        bytemuck::bytes_of(g),
                    );
                }
            }
        }
        Ok(())
    }

    /// The per-node scratch and positions of the whole batch, in batch order (curve
    /// after curve, whatever the device layout; a scratch buffer that no kernel played so
    /// far binds is not allocated and comes back empty).
    pub fn scratch(&mut self) -> Result<Scratch<T, X>> {
        let data = self.read(&["x", "diag", "rhs", "sinv", "z", "d", "dw"])?;
        fn field<V: bytemuck::Pod + Default>(
            engine_chunks: &[Chunk],
            data: &[Vec<Vec<u8>>],
            k: usize,
            layout: &Layout,
            offsets: &[u32],
        ) -> Vec<V> {
            let mut flat = Vec::new();
            for (chunk, bufs) in engine_chunks.iter().zip(data) {
                flat.extend_from_slice(&nodes_of::<V>(&bufs[k], chunk.nodes));
            }
            if flat.is_empty() {
                return flat;
            }
            let mut out = vec![V::default(); flat.len()];
            layout.gather(offsets, &flat, &mut out);
            out
        }
        let (c, l, o) = (&self.chunks, &self.layout, &self.offsets);
        Ok(Scratch {
            x: field(c, &data, 0, l, o),
            diag: field(c, &data, 1, l, o),
            rhs: field(c, &data, 2, l, o),
            sinv: field(c, &data, 3, l, o),
            z: field(c, &data, 4, l, o),
            d: field(c, &data, 5, l, o),
            dw: field(c, &data, 6, l, o),
        })
    }

    /// The layout of the loaded batch on the device.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// Bytes of device memory allocated for the batch (storage buffers, including the
    /// scratch of the kernels played so far, and node textures; read-back buffers not
    /// counted).
    pub fn device_bytes(&self) -> u64 {
        self.chunks
            .iter()
            .map(|c| {
                [
                    &c.curves,
                    &c.curve_real,
                    &c.state,
                    &c.diagnostics,
                    &c.node_curve,
                    &c.x,
                ]
                .iter()
                .map(|b| b.size())
                .sum::<u64>()
                    + c.scratch.iter().flatten().map(|b| b.size()).sum::<u64>()
                    + c.textures.iter().map(|t| t.size(c.nodes)).sum::<u64>()
            })
            .sum()
    }

    /// Number of chunks the batch was split into.
    pub fn chunks(&self) -> usize {
        self.chunks.len()
    }
}

impl<T: Real, X: Position<T>> Engine for GpuEngine<T, X> {
    fn load(&mut self, ens: &Ensemble, limits: &Limits) -> Result<()> {
        for i in 0..ens.len() {
            let nodes = ens.batch.nodes(i);
            if nodes < 3 {
                return Err(Error::Curve {
                    curve: self.id(i),
                    problem: CurveProblem::TooFewNodes { nodes },
                });
            }
        }
        let kind = ens.params.first().map_or(FlowKind::Mcf, |p| p.flow.kind());
        if let Some(i) = ens.params.iter().position(|p| p.flow.kind() != kind) {
            return Err(Error::Unsupported(format!(
                "curve {} follows the {} flow and curve {} the {} flow: one GpuEngine plays \
                 one flow's kernels (backend::gpu::FlowGroups splits a mixed batch)",
                self.id(i),
                ens.params[i].flow.name(),
                self.id(0),
                kind.name()
            )));
        }
        self.kind = kind;
        let max_chunk_nodes = match kind {
            FlowKind::CurveDiffusion => {
                let per_node = ELIM_REALS * real_size::<T>();
                self.max_chunk_nodes
                    .min((self.binding_bytes / per_node).min(u32::MAX as u64) as usize)
            }
            _ => self.max_chunk_nodes,
        };
        for i in 0..ens.len() {
            let nodes = ens.batch.nodes(i);
            if nodes > max_chunk_nodes {
                return Err(Error::Unsupported(format!(
                    "curve {} has {nodes} nodes; one curve of the {} flow on {} may have at \
                     most {max_chunk_nodes}",
                    self.id(i),
                    kind.name(),
                    self.ctx.adapter_name(),
                )));
            }
        }
        let nodes: Vec<usize> = (0..ens.len()).map(|i| ens.batch.nodes(i)).collect();
        let steps: Vec<u64> = ens.params.iter().map(|p| p.steps).collect();
        let per_block = (WORKGROUP_SIZE as usize / self.group_width.max(1)).max(1);
        self.layout = Layout::grouped(&nodes, &steps, self.group_width, max_chunk_nodes, per_block);
        self.offsets = ens.batch.offsets().to_vec();
        let positions: Vec<X> = self.layout.scatter(&self.offsets, &positions_as(ens)?);
        let scope = ErrorScope::push(&self.ctx.device);
        // Chunks of whole groups, each within one storage binding.
        let mut chunks = Vec::new();
        let groups = self.layout.groups.clone();
        let mut g = 0;
        while g + 1 < groups.len() {
            let base = self.layout.first_node(groups[g]);
            let mut end = g + 1;
            while end + 1 < groups.len()
                && self.layout.first_node(groups[end + 1]) - base <= max_chunk_nodes
            {
                end += 1;
            }
            chunks.push(self.build_chunk(ens, &positions, limits, groups[g], groups[end])?);
            g = end;
        }
        self.chunks = chunks;
        let order = self.layout.order.clone();
        self.states = order
            .iter()
            .map(|&i| &ens.states[i])
            .map(|s| GpuState {
                step: s.step as u32,
                status: s.status.code(),
                status_step: s.status_step as u32,
                pad: 0,
            })
            .collect();
        scope.pop("uploading the batch")
    }

    fn advance(&mut self, stop: &[u64], states: &mut [CurveState]) -> Result<()> {
        self.freeze_stopped(states)?;
        let scope = ErrorScope::push(&self.ctx.device);
        self.set_stops(stop)?;
        let submitted = self.submit_steps();
        scope.pop("advancing the batch")?;
        submitted?;
        self.read_states(states)?;
        // A running curve at its end is done (only reachable here for curves with 0
        // steps; the update kernel decides all others): the same rule, told to the device.
        for chunk in &self.chunks {
            for (j, c) in chunk.curves_host.iter().enumerate() {
                let dev = chunk.first_curve + j;
                if states[self.layout.order[dev]].finish_at_end(c.steps as u64) {
                    let g = &mut self.states[dev];
                    g.status = Status::Done.code();
                    g.status_step = g.step;
                    self.ctx.queue.write_buffer(
                        &chunk.state,
                        (j * std::mem::size_of::<GpuState>()) as u64,
                        bytemuck::bytes_of(g),
                    );
                }
            }
        }
        Ok(())
    }

    fn positions(&mut self, batch: &mut Batch<f64>) -> Result<()> {
        if batch.offsets() != self.offsets.as_slice() {
            return Err(Error::Gpu(
                "positions: the batch does not have the layout that was loaded".into(),
            ));
        }
        let data = self.read(&["x"])?;
        let mut flat: Vec<[f64; 2]> = Vec::with_capacity(batch.points().len());
        for (chunk, bufs) in self.chunks.iter().zip(&data) {
            let x: Vec<X> = nodes_of(&bufs[0], chunk.nodes);
            flat.extend(x.into_iter().map(|p| p.to_f64()));
        }
        self.layout.gather(&self.offsets, &flat, batch.points_mut());
        Ok(())
    }

    fn device(&self) -> String {
        match self.pipes.storage {
            NodeStorage::Buffers => self.ctx.adapter_name(),
            NodeStorage::Textures => format!("{}, node textures", self.ctx.adapter_name()),
        }
    }

    fn enable_profiling(&mut self) -> std::result::Result<(), String> {
        if self.profiler.is_none() {
            self.profiler = Some(Profiler::new(&self.ctx)?);
        }
        Ok(())
    }

    fn take_profile(&mut self) -> Vec<KernelTimes> {
        self.profiler.as_mut().map_or_else(Vec::new, Profiler::take)
    }
}
