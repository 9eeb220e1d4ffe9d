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

use std::marker::PhantomData;
use std::sync::Arc;

use crate::backend::Engine;
use crate::backend::gpu::context::{ErrorScope, GpuContext, Pipelines};
use crate::kernels::sequence::{Dispatch, Sequence};
use crate::kernels::wgsl::{GpuCurve, GpuState, Kernel, Variant, WORKGROUP_SIZE, curve_real, diag};
use crate::model::curve::Batch;
use crate::model::error::{CurveProblem, Error, Result};
use crate::model::real::Real;
use crate::model::record::Limits;
use crate::model::state::{CurveParams, CurveState, Ensemble};
use crate::model::status::Status;

/// Device buffers of one chunk of whole curves (node indices local to the chunk).
struct Chunk {
    /// First curve of the chunk in the batch.
    first_curve: usize,
    curves_host: Vec<GpuCurve>,
    /// First node of the chunk in the batch.
    first_node: usize,
    nodes: usize,
    curves: wgpu::Buffer,
    curve_real: wgpu::Buffer,
    state: wgpu::Buffer,
    diagnostics: wgpu::Buffer,
    node_curve: wgpu::Buffer,
    x: wgpu::Buffer,
    diag: wgpu::Buffer,
    rhs: wgpu::Buffer,
    sinv: wgpu::Buffer,
    z: wgpu::Buffer,
    d: wgpu::Buffer,
    /// Indexed like [`Kernel::ALL`]; `None` for kernels the variant does not have.
    bind_groups: Vec<Option<wgpu::BindGroup>>,
}

impl Chunk {
    fn buffer(&self, name: &str) -> &wgpu::Buffer {
        match name {
            "curves" => &self.curves,
            "curve_real" => &self.curve_real,
            "state" => &self.state,
            "diagnostics" => &self.diagnostics,
            "node_curve" => &self.node_curve,
            "x" => &self.x,
            "diag" => &self.diag,
            "rhs" => &self.rhs,
            "sinv" => &self.sinv,
            "z" => &self.z,
            "d" => &self.d,
            other => unreachable!("no buffer named {other}"),
        }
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
#[derive(Clone, Debug, Default)]
pub struct Scratch<T, P = T> {
    pub x: Vec<[P; 2]>,
    pub diag: Vec<[T; 4]>,
    pub rhs: Vec<[T; 2]>,
    pub sinv: Vec<[T; 4]>,
    pub z: Vec<[T; 4]>,
    pub d: Vec<[T; 2]>,
}

/// The wgpu backend computing in precision `T` (`f32` or `f64`) with positions stored in
/// `P` (by default `T`; `GpuEngine<f32, f64>` is f32 arithmetic on f64 positions, see
/// `kernels::step`).
pub struct GpuEngine<T, P = T> {
    ctx: Arc<GpuContext>,
    pipes: Arc<Pipelines>,
    chunks: Vec<Chunk>,
    /// Host copy of the device states after the last read-back.
    states: Vec<GpuState>,
    offsets: Vec<u32>,
    /// Time steps recorded per command buffer.
    pub steps_per_submit: u32,
    /// The dispatches of one time step: [`Sequence::Fused`] (default) or
    /// [`Sequence::Unfused`].
    pub sequence: Sequence,
    /// Largest node count of one chunk (defaults to what the storage binding limit allows).
    pub max_chunk_nodes: usize,
    _real: PhantomData<(T, P)>,
}

fn real_size<T>() -> u64 {
    std::mem::size_of::<T>() as u64
}

impl<T: Real, P: Real> GpuEngine<T, P> {
    /// The kernel variant of `(T, P)`.
    pub fn variant() -> Result<Variant> {
        Variant::new(T::PRECISION, P::PRECISION).ok_or_else(|| {
            Error::Unsupported(format!(
                "the GPU has no {} kernels with {} positions",
                T::PRECISION,
                P::PRECISION
            ))
        })
    }

    /// An engine on the process-wide shared context.
    pub fn new() -> Result<Self> {
        Self::with_context(GpuContext::shared()?)
    }

    pub fn with_context(ctx: Arc<GpuContext>) -> Result<Self> {
        let pipes = ctx.pipelines(Self::variant()?)?;
        // The largest per-node buffers hold 4 reals or 2 positions per node.
        let binding = ctx
            .limits
            .max_storage_buffer_binding_size
            .min(ctx.limits.max_buffer_size);
        let per_node = (4 * real_size::<T>()).max(2 * real_size::<P>());
        let max_chunk_nodes = (binding / per_node).min(u32::MAX as u64) as usize;
        Ok(GpuEngine {
            ctx,
            pipes,
            chunks: Vec::new(),
            states: Vec::new(),
            offsets: vec![0],
            steps_per_submit: 128,
            sequence: Sequence::Fused,
            max_chunk_nodes,
            _real: PhantomData,
        })
    }

    pub fn context(&self) -> &Arc<GpuContext> {
        &self.ctx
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
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        })
    }

    fn build_chunk(
        &self,
        ens: &Ensemble,
        limits: &Limits,
        first_curve: usize,
        end_curve: usize,
    ) -> Result<Chunk> {
        let offsets = ens.batch.offsets();
        let first_node = offsets[first_curve] as usize;
        let nodes = offsets[end_curve] as usize - first_node;
        let mut curves_host = Vec::with_capacity(end_curve - first_curve);
        let mut reals: Vec<T> = Vec::with_capacity((end_curve - first_curve) * curve_real::LEN);
        let mut states = Vec::with_capacity(end_curve - first_curve);
        let mut diags: Vec<T> = Vec::with_capacity((end_curve - first_curve) * diag::LEN);
        let mut node_curve = Vec::with_capacity(nodes);
        #[allow(clippy::needless_range_loop, reason = "i names the curve in errors")]
        for i in first_curve..end_curve {
            let p: &CurveParams = &ens.params[i];
            let s: &CurveState = &ens.states[i];
            let too_big = |what: &'static str, value: u64| Error::Parameter {
                curve: i,
                what,
                value: value as f64,
                why: "the GPU backend counts steps in 32 bits (at most 4294967295)",
            };
            let steps = u32::try_from(p.steps).map_err(|_| too_big("steps", p.steps))?;
            let step = u32::try_from(s.step).map_err(|_| too_big("step", s.step))?;
            let status_step =
                u32::try_from(s.status_step).map_err(|_| too_big("status_step", s.status_step))?;
            let local = (offsets[i] as usize - first_node) as u32;
            curves_host.push(GpuCurve {
                offset: local,
                nodes: ens.batch.nodes(i) as u32,
                steps,
                stop: 0,
            });
            node_curve.extend(std::iter::repeat_n(
                (i - first_curve) as u32,
                ens.batch.nodes(i),
            ));
            // As in model::record::classify, in the run's precision.
            let tau = T::of(p.tau);
            let extinct_below = (T::of(limits.extinction_area_fraction) * T::of(s.area0))
                .max(T::of(4.0) * T::PI() * tau);
            let mut r = [T::zero(); curve_real::LEN];
            r[curve_real::TAU] = tau;
            r[curve_real::EXTINCT_BELOW] = extinct_below;
            r[curve_real::MIN_EDGE_FRACTION] = T::of(limits.min_edge_fraction);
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
        let x: Vec<[P; 2]> = ens.batch.points()[first_node..first_node + nodes]
            .iter()
            .map(|p| [P::of(p[0]), P::of(p[1])])
            .collect();
        let none = wgpu::BufferUsages::empty();
        let mut chunk = Chunk {
            first_curve,
            first_node,
            nodes,
            curves: self.storage("curves", bytemuck::cast_slice(&curves_host), none),
            curve_real: self.storage("curve_real", bytemuck::cast_slice(&reals), none),
            state: self.storage("state", bytemuck::cast_slice(&states), none),
            diagnostics: self.storage("diagnostics", bytemuck::cast_slice(&diags), none),
            node_curve: self.storage("node_curve", bytemuck::cast_slice(&node_curve), none),
            x: self.storage("x", bytemuck::cast_slice(&x), none),
            diag: self.scratch_buffer("diag", nodes, 4),
            rhs: self.scratch_buffer("rhs", nodes, 2),
            sinv: self.scratch_buffer("sinv", nodes, 4),
            z: self.scratch_buffer("z", nodes, 4),
            d: self.scratch_buffer("d", nodes, 2),
            curves_host,
            bind_groups: Vec::new(),
        };
        for k in Kernel::ALL {
            let Some(layout) = self.pipes.layout(k) else {
                chunk.bind_groups.push(None);
                continue;
            };
            let entries: Vec<wgpu::BindGroupEntry> = k
                .bindings()
                .iter()
                .enumerate()
                .map(|(i, b)| wgpu::BindGroupEntry {
                    binding: i as u32,
                    resource: chunk.buffer(b.name).as_entire_binding(),
                })
                .collect();
            let bg = self
                .ctx
                .device
                .create_bind_group(&wgpu::BindGroupDescriptor {
                    label: Some(k.name()),
                    layout,
                    entries: &entries,
                });
            chunk.bind_groups.push(Some(bg));
        }
        Ok(chunk)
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
                let s = stop[chunk.first_curve + k].min(c.steps as u64);
                c.stop = s as u32;
            }
            self.ctx
                .queue
                .write_buffer(&chunk.curves, 0, bytemuck::cast_slice(&chunk.curves_host));
        }
        Ok(())
    }

    /// Fails unless this engine's variant has kernel `k`.
    fn check_kernel(&self, k: Kernel) -> Result<()> {
        if self.pipes.pipeline(k).is_none() {
            return Err(Error::Unsupported(format!(
                "the {} variant has no `{}` kernel (only the fused `step`)",
                self.pipes.variant,
                k.name()
            )));
        }
        Ok(())
    }

    /// Records one dispatch over every chunk (its kernel checked by
    /// [`Self::check_kernel`]).
    fn dispatch(&self, pass: &mut wgpu::ComputePass<'_>, dispatch: Dispatch) {
        let k = dispatch.kernel;
        let Some(pipeline) = self.pipes.pipeline(k) else {
            return;
        };
        pass.set_pipeline(pipeline);
        for chunk in &self.chunks {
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

    /// Records and submits `steps` time steps of [`Self::sequence`] (no waiting).
    fn submit_steps(&self, steps: u64) -> Result<()> {
        let dispatches = self.sequence.dispatches();
        for d in dispatches {
            self.check_kernel(d.kernel)?;
        }
        let mut left = steps;
        let mut submissions = 0u64;
        while left > 0 {
            let m = left.min(self.steps_per_submit.max(1) as u64);
            let mut enc = self
                .ctx
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("steps"),
                });
            {
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("bgn steps"),
                    timestamp_writes: None,
                });
                for _ in 0..m {
                    for &d in dispatches {
                        self.dispatch(&mut pass, d);
                    }
                }
            }
            self.ctx.queue.submit([enc.finish()]);
            left -= m;
            submissions += 1;
            // Bound the queue of a very long advance: every 16 submissions, let the
            // device catch up (it is busy anyway; the host only waits).
            if submissions.is_multiple_of(16) && left > 0 {
                self.ctx
                    .device
                    .poll(wgpu::PollType::wait_indefinitely())
                    .map_err(|e| Error::Gpu(format!("waiting for the GPU: {e}")))?;
            }
        }
        Ok(())
    }

    /// Runs one kernel once over the batch, as one dispatch of a [`Sequence`] (for the
    /// per-kernel cross-checks). The stop steps of [`Self::set_stops`] decide which
    /// curves are active.
    pub fn run_kernel(&mut self, k: Kernel) -> Result<()> {
        self.check_kernel(k)?;
        let scope = ErrorScope::push(&self.ctx.device);
        let mut enc = self
            .ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some(k.name()),
            });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(k.name()),
                timestamp_writes: None,
            });
            self.dispatch(&mut pass, Dispatch { kernel: k });
        }
        self.ctx.queue.submit([enc.finish()]);
        scope.pop(&format!("running {}", k.name()))
    }

    /// Copies `(buffer name, bytes)` of every chunk to the host, in one submission.
    fn read(&self, names: &[&str]) -> Result<Vec<Vec<Vec<u8>>>> {
        let mut enc = self
            .ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("read"),
            });
        let mut staging = Vec::new();
        for chunk in &self.chunks {
            let mut per = Vec::new();
            for name in names {
                let src = chunk.buffer(name);
                let st = self.ctx.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("staging"),
                    size: src.size(),
                    usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                });
                enc.copy_buffer_to_buffer(src, 0, &st, 0, src.size());
                per.push(st);
            }
            staging.push(per);
        }
        self.ctx.queue.submit([enc.finish()]);
        let (tx, rx) = std::sync::mpsc::channel();
        for per in &staging {
            for st in per {
                let tx = tx.clone();
                st.slice(..)
                    .map_async(wgpu::MapMode::Read, move |r| drop(tx.send(r)));
            }
        }
        drop(tx);
        self.ctx
            .device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::Gpu(format!("waiting for the GPU: {e}")))?;
        for r in rx.iter() {
            r.map_err(|e| Error::Gpu(format!("reading back GPU buffers: {e}")))?;
        }
        let mut out = Vec::new();
        for per in staging {
            let mut v = Vec::new();
            for st in per {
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

    /// Reads back the per-curve states and diagnostics into `states` (area0 is kept).
    pub fn read_states(&mut self, states: &mut [CurveState]) -> Result<()> {
        let data = self.read(&["state", "diagnostics"])?;
        for (chunk, bufs) in self.chunks.iter().zip(&data) {
            let n = chunk.curves_host.len();
            let st: &[GpuState] = bytemuck::cast_slice(&bufs[0]);
            let dg: &[T] = bytemuck::cast_slice(&bufs[1]);
            for k in 0..n {
                let i = chunk.first_curve + k;
                let g = st[k];
                let status = Status::from_code(g.status).ok_or_else(|| {
                    Error::Gpu(format!("curve {i}: the GPU wrote status code {}", g.status))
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
                self.states[i] = g;
            }
        }
        Ok(())
    }

    /// The per-node scratch and positions of the whole batch.
    pub fn scratch(&mut self) -> Result<Scratch<T, P>> {
        let data = self.read(&["x", "diag", "rhs", "sinv", "z", "d"])?;
        let mut s = Scratch::default();
        for (chunk, bufs) in self.chunks.iter().zip(&data) {
            let n = chunk.nodes;
            s.x.extend_from_slice(&bytemuck::cast_slice::<u8, [P; 2]>(&bufs[0])[..n]);
            s.diag
                .extend_from_slice(&bytemuck::cast_slice::<u8, [T; 4]>(&bufs[1])[..n]);
            s.rhs
                .extend_from_slice(&bytemuck::cast_slice::<u8, [T; 2]>(&bufs[2])[..n]);
            s.sinv
                .extend_from_slice(&bytemuck::cast_slice::<u8, [T; 4]>(&bufs[3])[..n]);
            s.z.extend_from_slice(&bytemuck::cast_slice::<u8, [T; 4]>(&bufs[4])[..n]);
            s.d.extend_from_slice(&bytemuck::cast_slice::<u8, [T; 2]>(&bufs[5])[..n]);
        }
        Ok(s)
    }

    /// Number of chunks the batch was split into.
    pub fn chunks(&self) -> usize {
        self.chunks.len()
    }
}

impl<T: Real, P: Real> Engine for GpuEngine<T, P> {
    fn load(&mut self, ens: &Ensemble, limits: &Limits) -> Result<()> {
        for i in 0..ens.len() {
            let nodes = ens.batch.nodes(i);
            if nodes < 3 {
                return Err(Error::Curve {
                    curve: i,
                    problem: CurveProblem::TooFewNodes { nodes },
                });
            }
            if nodes > self.max_chunk_nodes {
                return Err(Error::Unsupported(format!(
                    "curve {i} has {nodes} nodes; one curve on {} may have at most {}",
                    self.ctx.adapter_name(),
                    self.max_chunk_nodes
                )));
            }
        }
        let scope = ErrorScope::push(&self.ctx.device);
        let mut chunks = Vec::new();
        let mut start = 0;
        while start < ens.len() {
            let base = ens.batch.offsets()[start] as usize;
            let mut end = start;
            while end < ens.len()
                && ens.batch.offsets()[end + 1] as usize - base <= self.max_chunk_nodes
            {
                end += 1;
            }
            chunks.push(self.build_chunk(ens, limits, start, end)?);
            start = end;
        }
        self.chunks = chunks;
        self.offsets = ens.batch.offsets().to_vec();
        self.states = ens
            .states
            .iter()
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
        let scope = ErrorScope::push(&self.ctx.device);
        self.set_stops(stop)?;
        // Steps needed by the curve that is furthest from its stop.
        let mut k = 0u64;
        for chunk in &self.chunks {
            for (j, c) in chunk.curves_host.iter().enumerate() {
                let s = self.states[chunk.first_curve + j];
                if s.status == Status::Running.code() && s.step < c.stop {
                    k = k.max((c.stop - s.step) as u64);
                }
            }
        }
        let submitted = self.submit_steps(k);
        scope.pop("advancing the batch")?;
        submitted?;
        self.read_states(states)?;
        // A running curve at its end is done (only reachable here for curves with 0
        // steps; the update kernel decides all others): the same rule, told to the device.
        for chunk in &self.chunks {
            for (j, c) in chunk.curves_host.iter().enumerate() {
                let i = chunk.first_curve + j;
                if states[i].finish_at_end(c.steps as u64) {
                    let g = &mut self.states[i];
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
        let points = batch.points_mut();
        for (chunk, bufs) in self.chunks.iter().zip(&data) {
            let x: &[[P; 2]] = bytemuck::cast_slice(&bufs[0]);
            for (dst, src) in points[chunk.first_node..chunk.first_node + chunk.nodes]
                .iter_mut()
                .zip(x)
            {
                *dst = [src[0].f64(), src[1].f64()];
            }
        }
        Ok(())
    }

    fn device(&self) -> String {
        self.ctx.adapter_name()
    }
}
