//! Probe: what one element loaded (and stored) at a lane-varying address costs on the
//! adapter, by kind of resource: the measurement behind `NodeStorage::Textures`
//! (docs/gpu.md, "Storage textures on software adapters").
//!
//! `cargo run --release --example lavapipe_loads` (on wgpu's default adapter). Each kernel runs B = 4096 invocations, one per lane, that walk J = 256
//! nodes R = 8 times and load K elements per node, node-major (lane l of node j at
//! `(j K + k) B + l`, the layout of the step kernels), from
//! - `buf`: a read-write storage buffer, stored in a forward sweep and loaded in a
//!   backward one (the step's scratch pattern); `buf_ro`: a read-only buffer, loads only;
//! - `tex`: a sampled texture (`textureLoad` of `texture_2d<f32>`), loads only;
//! - `stex`: a read-write `r32float` storage texture, stored then loaded like `buf`;
//!   `stex_ro`: read-only, loads only; `stex4`: `rgba32float`, four elements a texel.
//!
//! It prints the best of three dispatches per kernel in ns per lane and node (wall time);
//! the difference between two K over their difference is the cost of one element. Only
//! the timing is of interest: the sums are not checked.
use std::time::Instant;

const B: u32 = 4096;
const J: u32 = 256;
const R: u32 = 8;

fn src(kind: &str, k: u32) -> String {
    let k = if kind == "stex4" { k / 4 } else { k };
    let (decl, load, store) = match kind {
        "buf" => (
            "@group(0) @binding(0) var<storage, read_write> src: array<f32>;",
            "src[(j * KK + k) * BB + lane]",
            "src[(j * KK + k) * BB + lane] = v;",
        ),
        "tex" => (
            "@group(0) @binding(0) var src: texture_2d<f32>;",
            "textureLoad(src, vec2<u32>(lane, j * KK + k), 0).x",
            "",
        ),
        "stex" => (
            "@group(0) @binding(0) var src: texture_storage_2d<r32float, read_write>;",
            "textureLoad(src, vec2<u32>(lane, j * KK + k)).x",
            "textureStore(src, vec2<u32>(lane, j * KK + k), vec4<f32>(v, 0.0, 0.0, 0.0));",
        ),
        "buf_ro" => (
            "@group(0) @binding(0) var<storage, read> src: array<f32>;",
            "src[(j * KK + k) * BB + lane]",
            "",
        ),
        "stex_ro" => (
            "@group(0) @binding(0) var src: texture_storage_2d<r32float, read>;",
            "textureLoad(src, vec2<u32>(lane, j * KK + k)).x",
            "",
        ),
        "stex4" => (
            "@group(0) @binding(0) var src: texture_storage_2d<rgba32float, read_write>;",
            "dot(textureLoad(src, vec2<u32>(lane, j * KK + k)), vec4<f32>(1.0))",
            "textureStore(src, vec2<u32>(lane, j * KK + k), vec4<f32>(v, v, v, v));",
        ),
        _ => unreachable!(),
    };
    let roundtrip = !store.is_empty();
    let fwd = if roundtrip {
        format!(
            "for (var j = 0u; j < JJ; j++) {{ for (var k = 0u; k < KK; k++) {{ let v = acc * 0.5 + f32(j + k); acc = acc * 0.999 + v; {store} }} }}"
        )
    } else {
        String::new()
    };
    format!(
        r#"
{decl}
@group(0) @binding(1) var<storage, read_write> dst: array<f32>;
const BB: u32 = {B}u; const JJ: u32 = {J}u; const KK: u32 = {k}u;
@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) g: vec3<u32>) {{
  let lane = g.x;
  var acc = f32(lane);
  for (var r = 0u; r < {R}u; r++) {{
    {fwd}
    for (var jj = 0u; jj < JJ; jj++) {{
      let j = JJ - 1u - jj;
      var s = acc;
      for (var k = 0u; k < KK; k++) {{ s = s * 0.999 + {load}; }}
      acc = s * 0.75 + 0.25;
    }}
  }}
  dst[lane] = acc;
}}
"#
    )
}

fn main() {
    let instance =
        wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    let adapter =
        pollster::block_on(instance.request_adapter(&Default::default())).expect("adapter");
    println!("{:?}", adapter.get_info().name);
    let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        required_limits: adapter.limits(),
        required_features: adapter.features()
            & wgpu::Features::TEXTURE_ADAPTER_SPECIFIC_FORMAT_FEATURES,
        ..Default::default()
    }))
    .expect("device");
    let dst = device.create_buffer(&wgpu::BufferDescriptor {
        label: None,
        size: (B * 4) as u64,
        usage: wgpu::BufferUsages::STORAGE,
        mapped_at_creation: false,
    });
    for k in [0u32, 1, 4, 8] {
        for kind in ["buf", "buf_ro", "tex", "stex", "stex_ro", "stex4"] {
            if kind == "stex4" && k % 4 != 0 {
                continue;
            }
            let kk = k.max(1);
            let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: None,
                source: wgpu::ShaderSource::Wgsl(src(kind, k).into()),
            });
            let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: None,
                layout: None,
                module: &module,
                entry_point: Some("main"),
                compilation_options: Default::default(),
                cache: None,
            });
            let res = if kind.starts_with("buf") {
                let b = device.create_buffer(&wgpu::BufferDescriptor {
                    label: None,
                    size: (B * J * kk * 4) as u64,
                    usage: wgpu::BufferUsages::STORAGE,
                    mapped_at_creation: false,
                });
                (Some(b), None)
            } else {
                let t = device.create_texture(&wgpu::TextureDescriptor {
                    label: None,
                    size: wgpu::Extent3d {
                        width: B,
                        height: J * kk,
                        depth_or_array_layers: 1,
                    },
                    mip_level_count: 1,
                    sample_count: 1,
                    dimension: wgpu::TextureDimension::D2,
                    format: if kind == "stex4" {
                        wgpu::TextureFormat::Rgba32Float
                    } else {
                        wgpu::TextureFormat::R32Float
                    },
                    usage: wgpu::TextureUsages::TEXTURE_BINDING
                        | wgpu::TextureUsages::STORAGE_BINDING,
                    view_formats: &[],
                    texture_binding_view_dimension: None,
                });
                (None, Some(t.create_view(&Default::default())))
            };
            let r0 = match (&res.0, &res.1) {
                (Some(b), _) => b.as_entire_binding(),
                (_, Some(v)) => wgpu::BindingResource::TextureView(v),
                _ => unreachable!(),
            };
            let bg = device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: None,
                layout: &pipeline.get_bind_group_layout(0),
                entries: &[
                    wgpu::BindGroupEntry {
                        binding: 0,
                        resource: r0,
                    },
                    wgpu::BindGroupEntry {
                        binding: 1,
                        resource: dst.as_entire_binding(),
                    },
                ],
            });
            let mut best = f64::INFINITY;
            for rep in 0..4 {
                let mut enc = device.create_command_encoder(&Default::default());
                {
                    let mut pass = enc.begin_compute_pass(&Default::default());
                    pass.set_pipeline(&pipeline);
                    pass.set_bind_group(0, &bg, &[]);
                    pass.dispatch_workgroups(B / 64, 1, 1);
                }
                let t = Instant::now();
                queue.submit([enc.finish()]);
                device
                    .poll(wgpu::PollType::wait_indefinitely())
                    .expect("poll");
                let s = t.elapsed().as_secs_f64();
                if rep > 0 {
                    best = best.min(s);
                }
            }
            let per_node = best / (B as f64 * J as f64 * R as f64) * 1e9;
            println!("{kind:5} K={k}: {best:.4} s, {per_node:.2} ns per lane-node");
        }
    }
}
