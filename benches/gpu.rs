//! Throughput of the BGN step in node-steps per second (SPEC §6): GPU f32, GPU f64 (fused
//! `step` kernel; f32 also with the three unfused kernels and with f64 positions at
//! J = 256), the CPU reference
//! (one thread) and the CPU backend (all cores), for B curves of J nodes.
//!
//! The data stay where the engine keeps them; one iteration is one `advance` by `k` steps,
//! which ends after the queue has finished and the per-curve states are read back, so the
//! timed region covers the whole pipeline (assemble, solve, update, diagnostics).
//!
//! `BGN_BENCH_QUICK=1` shrinks the sizes to a smoke test; `BGN_BENCH_CPU=0` skips the CPU
//! engines; `BGN_BENCH_B` / `BGN_BENCH_J` (comma lists) pick the sizes.

use std::time::{Duration, Instant};

use bgn_ensemble::backend::Engine;
use bgn_ensemble::backend::gpu::GpuEngine;
use bgn_ensemble::backend::reference::ReferenceEngine;
use bgn_ensemble::kernels::sequence::Sequence;
use bgn_ensemble::model::record::Limits;
use bgn_ensemble::model::state::{CurveParams, Ensemble};
use bgn_ensemble::{Batch, Shape};
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};

fn list(var: &str, default: &[usize]) -> Vec<usize> {
    std::env::var(var)
        .ok()
        .map(|s| s.split(',').filter_map(|x| x.trim().parse().ok()).collect())
        .unwrap_or_else(|| default.to_vec())
}

/// B random smooth star-shaped curves of J nodes, tau = h^2, far from their end time.
fn ensemble(b: usize, j: usize) -> Ensemble {
    let mut batch = Batch::new();
    for i in 0..b {
        let shape = Shape::Star {
            seed: i as u64,
            modes: 5,
            amplitude: 0.2,
        };
        batch.push(&shape.sample(j)).expect("valid star");
    }
    let h = 1.0 / j as f64;
    let params = vec![
        CurveParams {
            tau: 1e-6f64.min(h * h),
            steps: u32::MAX as u64,
            flow: bgn_ensemble::model::flow::Flow::Mcf,
        };
        b
    ];
    Ensemble::new(batch, params).expect("valid ensemble")
}

/// Steps per iteration: about 2^22 node-steps, at least 1, at most 256.
fn steps_per_iter(b: usize, j: usize) -> u64 {
    ((1usize << 22) / (b * j)).clamp(1, 256) as u64
}

fn bench_engine(
    c: &mut Criterion,
    group: &str,
    make: &dyn Fn() -> Option<Box<dyn Engine>>,
    sizes: &[(usize, usize)],
    max_node_steps_per_iter: usize,
) {
    let mut g = c.benchmark_group(group);
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    for &(b, j) in sizes {
        let k = steps_per_iter(b, j);
        if b * j * k as usize > max_node_steps_per_iter {
            continue;
        }
        let Some(mut engine) = make() else { return };
        let ens = ensemble(b, j);
        if let Err(e) = engine.load(&ens, &Limits::default()) {
            eprintln!("{group} B={b} J={j}: skipped ({e})");
            continue;
        }
        let mut states = ens.states.clone();
        let mut stop = 0u64;
        g.throughput(Throughput::Elements(b as u64 * j as u64 * k));
        g.bench_function(
            BenchmarkId::new(format!("J={j}"), format!("B={b}")),
            |bench| {
                bench.iter_custom(|iters| {
                    let start = Instant::now();
                    for _ in 0..iters {
                        stop += k;
                        engine
                            .advance(&vec![stop; b], &mut states)
                            .expect("advance");
                    }
                    start.elapsed()
                })
            },
        );
    }
    g.finish();
}

fn benches(c: &mut Criterion) {
    let quick = std::env::var("BGN_BENCH_QUICK").is_ok_and(|v| v != "0");
    let (bs, js) = if quick {
        (list("BGN_BENCH_B", &[1, 64]), list("BGN_BENCH_J", &[64]))
    } else {
        (
            list("BGN_BENCH_B", &[1, 1024, 16384]),
            list("BGN_BENCH_J", &[64, 256, 1024]),
        )
    };
    let sizes: Vec<(usize, usize)> = js
        .iter()
        .flat_map(|&j| bs.iter().map(move |&b| (b, j)))
        .collect();
    let gpu32 = || match GpuEngine::<f32>::new() {
        Ok(e) => Some(Box::new(e) as Box<dyn Engine>),
        Err(e) => {
            eprintln!("GPU f32 skipped: {e}");
            None
        }
    };
    let gpu64 = || match GpuEngine::<f64>::new() {
        Ok(e) => Some(Box::new(e) as Box<dyn Engine>),
        Err(e) => {
            eprintln!("GPU f64 skipped: {e}");
            None
        }
    };
    if let Ok(e) = GpuEngine::<f32>::new() {
        eprintln!("GPU: {}", e.device());
    }
    let unlimited = usize::MAX;
    bench_engine(c, "gpu-f32", &gpu32, &sizes, unlimited);
    bench_engine(c, "gpu-f64", &gpu64, &sizes, unlimited);
    // The three-kernel path, to show what the fused `step` kernel gains.
    let unfused = || match GpuEngine::<f32>::new() {
        Ok(mut e) => {
            e.sequence = Sequence::Unfused;
            Some(Box::new(e) as Box<dyn Engine>)
        }
        Err(_) => None,
    };
    let key: Vec<(usize, usize)> = sizes
        .iter()
        .copied()
        .filter(|&(b, j)| j == 256 && b >= 1024)
        .collect();
    bench_engine(c, "gpu-f32-unfused", &unfused, &key, unlimited);
    // f32 arithmetic on f64 positions (the accuracy fix for plain f32, see tests/gpu.rs).
    let mixed = || match GpuEngine::<f32, [f64; 2]>::new() {
        Ok(e) => Some(Box::new(e) as Box<dyn Engine>),
        Err(e) => {
            eprintln!("GPU f32 with f64 positions skipped: {e}");
            None
        }
    };
    bench_engine(c, "gpu-f32-f64pos", &mixed, &key, unlimited);
    if std::env::var("BGN_BENCH_CPU").is_ok_and(|v| v == "0") {
        return;
    }
    // The single-threaded reference at ~30 M node-steps/s: skip iterations over ~2^25
    // node-steps (B = 16384 at J = 1024 with one step is 2^24 and still runs).
    let reference = || Some(Box::new(ReferenceEngine::<f64>::new(false)) as Box<dyn Engine>);
    bench_engine(c, "reference-f64", &reference, &sizes, 1 << 25);
    let cpu = || Some(Box::new(ReferenceEngine::<f64>::new(true)) as Box<dyn Engine>);
    bench_engine(c, "cpu-f64", &cpu, &sizes, 1 << 25);
}

criterion_group!(gpu_benches, benches);
criterion_main!(gpu_benches);
