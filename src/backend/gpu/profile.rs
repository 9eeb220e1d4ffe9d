//! Device time per kernel from timestamp queries (`bgn bench --profile`).
//!
//! When profiling is on, the engine records every timed dispatch (one kernel of the
//! [`Sequence`](crate::kernels::sequence::Sequence) over every active chunk) in a compute
//! pass of its own whose `timestamp_writes` mark its start and end; this module owns the
//! query sets and buffers, resolves them after each submission and converts ticks to
//! seconds with `Queue::get_timestamp_period`. It needs only `Features::TIMESTAMP_QUERY`
//! (core WebGPU), not the optional timestamps inside passes.
//!
//! It must never be on the default path: an engine without a [`Profiler`] records one pass
//! per submission, as before, and touches no query set.

use crate::backend::gpu::context::GpuContext;
use crate::backend::{KernelTime, KernelTimes};
use crate::kernels::wgsl::Kernel;
use crate::model::error::{Error, Result};

/// Query sets, resolve and read-back buffers for one submission, reused across advances.
struct Slot {
    set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    read: wgpu::Buffer,
    /// Queries the set holds (two per timed pass).
    capacity: u32,
    /// The kernel of each timed pass recorded into this slot, in order.
    kernels: Vec<Kernel>,
}

/// Records timed passes and sums their device time per kernel, per `advance`.
pub struct Profiler {
    /// Nanoseconds per timestamp tick.
    period_ns: f64,
    slots: Vec<Slot>,
    /// Slots holding recorded but not yet read passes.
    used: usize,
    /// Sums of the advance being recorded: kernel, seconds, timed passes.
    current: Vec<(Kernel, f64, u64)>,
    /// Finished advances, oldest first, until taken.
    done: Vec<KernelTimes>,
}

impl Profiler {
    /// Timed passes per submission at most: a query set holds at most
    /// `wgpu::QUERY_SET_MAX_QUERIES` timestamps, two per pass.
    pub const MAX_PASSES: u32 = wgpu::QUERY_SET_MAX_QUERIES / 2;

    /// A profiler for `ctx`, or why there can be none.
    pub fn new(ctx: &GpuContext) -> std::result::Result<Self, String> {
        if !ctx.has_timestamps {
            return Err(format!(
                "the GPU adapter {} has no TIMESTAMP_QUERY feature; no per-kernel times",
                ctx.adapter_name()
            ));
        }
        Ok(Profiler {
            period_ns: ctx.queue.get_timestamp_period() as f64,
            slots: Vec::new(),
            used: 0,
            current: Vec::new(),
            done: Vec::new(),
        })
    }

    /// Starts a submission of at most `passes` timed passes; returns its slot.
    pub fn begin_submission(&mut self, device: &wgpu::Device, passes: u32) -> usize {
        let queries = 2 * passes.clamp(1, Self::MAX_PASSES);
        let i = self.used;
        if self.slots.get(i).is_none_or(|s| s.capacity < queries) {
            let bytes = queries as u64 * 8;
            let buffer = |label, usage| {
                device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(label),
                    size: bytes,
                    usage,
                    mapped_at_creation: false,
                })
            };
            let slot = Slot {
                set: device.create_query_set(&wgpu::QuerySetDescriptor {
                    label: Some("kernel timestamps"),
                    ty: wgpu::QueryType::Timestamp,
                    count: queries,
                }),
                resolve: buffer(
                    "timestamp resolve",
                    wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                ),
                read: buffer(
                    "timestamp read-back",
                    wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                ),
                capacity: queries,
                kernels: Vec::new(),
            };
            if i < self.slots.len() {
                self.slots[i] = slot;
            } else {
                self.slots.push(slot);
            }
        }
        self.slots[i].kernels.clear();
        self.used += 1;
        i
    }

    /// The timestamp writes of the next pass of `slot`, which runs `kernel`. At most the
    /// `passes` given to [`Self::begin_submission`] may be asked for.
    pub fn pass(&mut self, slot: usize, kernel: Kernel) -> wgpu::ComputePassTimestampWrites<'_> {
        let s = &mut self.slots[slot];
        let n = s.kernels.len() as u32;
        debug_assert!(2 * n + 1 < s.capacity, "more timed passes than begun");
        s.kernels.push(kernel);
        wgpu::ComputePassTimestampWrites {
            query_set: &s.set,
            beginning_of_pass_write_index: Some(2 * n),
            end_of_pass_write_index: Some(2 * n + 1),
        }
    }

    /// Resolves the timestamps of `slot` and copies them where the host can map them, at
    /// the end of the submission's encoder.
    pub fn end_submission(&self, enc: &mut wgpu::CommandEncoder, slot: usize) {
        let s = &self.slots[slot];
        let queries = 2 * s.kernels.len() as u32;
        if queries == 0 {
            return;
        }
        enc.resolve_query_set(&s.set, 0..queries, &s.resolve, 0);
        enc.copy_buffer_to_buffer(&s.resolve, 0, &s.read, 0, queries as u64 * 8);
    }

    /// Reads the timestamps of every submitted slot into the sums of the current advance
    /// (waits for the device).
    pub fn drain(&mut self, device: &wgpu::Device) -> Result<()> {
        let used = std::mem::take(&mut self.used);
        let slots = &self.slots[..used];
        let (tx, rx) = std::sync::mpsc::channel();
        for s in slots.iter().filter(|s| !s.kernels.is_empty()) {
            let tx = tx.clone();
            let bytes = s.kernels.len() as u64 * 16;
            s.read
                .slice(..bytes)
                .map_async(wgpu::MapMode::Read, move |r| drop(tx.send(r)));
        }
        drop(tx);
        device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::Gpu(format!("waiting for the GPU timestamps: {e}")))?;
        for r in rx.iter() {
            r.map_err(|e| Error::Gpu(format!("reading back GPU timestamps: {e}")))?;
        }
        for s in slots.iter().filter(|s| !s.kernels.is_empty()) {
            let bytes = s.kernels.len() as u64 * 16;
            let ticks: Vec<u64> = {
                let view = s
                    .read
                    .slice(..bytes)
                    .get_mapped_range()
                    .map_err(|e| Error::Gpu(format!("reading back GPU timestamps: {e}")))?;
                bytemuck::pod_collect_to_vec(&view)
            };
            s.read.unmap();
            for (k, pair) in s.kernels.iter().zip(ticks.chunks_exact(2)) {
                // A pass whose end reads before its start (a counter reset, or a driver
                // that does not order them) counts as zero rather than as a huge number.
                let secs = pair[1].saturating_sub(pair[0]) as f64 * self.period_ns * 1e-9;
                match self.current.iter_mut().find(|(c, _, _)| c == k) {
                    Some(e) => {
                        e.1 += secs;
                        e.2 += 1;
                    }
                    None => self.current.push((*k, secs, 1)),
                }
            }
        }
        Ok(())
    }

    /// Ends an advance: its sums become one [`KernelTimes`]. Slots not drained (an
    /// advance that failed half-way) are dropped, so they are not counted in the next.
    pub fn finish_advance(&mut self) {
        self.used = 0;
        let kernels = std::mem::take(&mut self.current)
            .into_iter()
            .map(|(k, seconds, dispatches)| KernelTime {
                kernel: k.name(),
                seconds,
                dispatches,
            })
            .collect();
        self.done.push(KernelTimes { kernels });
    }

    /// The finished advances since the last call, oldest first.
    pub fn take(&mut self) -> Vec<KernelTimes> {
        std::mem::take(&mut self.done)
    }
}
