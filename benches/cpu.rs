//! Criterion benches of the full BGN step (SPEC §6) on the CPU backends, through the
//! public `Solver` API: the clear reference and the fast batched backend, f32 and f64.
//! Throughput is in node-steps. The timed region is `Solver::run_observed` between two
//! checkpoints (data resident in the backend, loading excluded; see `bgn_ensemble::run::bench`).
//!
//! `BGN_BENCH_SMOKE=1` shrinks every size so CI can run the benches once as a smoke test:
//! `BGN_BENCH_SMOKE=1 cargo bench --bench cpu -- --test`.

use bgn_ensemble::model::flow::Flow;
use std::time::Duration;

use bgn_ensemble::run::bench;
use bgn_ensemble::{Backend, Precision, Solver};
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};

fn sizes(backend: Backend) -> Vec<(usize, usize)> {
    if std::env::var_os("BGN_BENCH_SMOKE").is_some() {
        return vec![(4, 8)];
    }
    match backend {
        // One thread, one curve after another: ~5 M node-steps/s.
        Backend::Reference => vec![(64, 256), (1024, 256)],
        _ => vec![(1024, 64), (4096, 256), (16384, 64), (256, 1024)],
    }
}

/// `iters` steps of `curves` x `nodes` on fresh curves, in runs short enough to stay
/// within `bench::T_BUDGET` of simulated time; returns the summed timed intervals.
fn timed_steps(solver: &mut Solver, curves: usize, nodes: usize, iters: u64) -> Duration {
    let tau = 1.0 / (nodes * nodes) as f64;
    let room = bench::room(nodes);
    let mut left = iters;
    let mut total = Duration::ZERO;
    while left > 0 {
        let steps = left.min(room);
        let mut ens = bench::ensemble(curves, nodes, tau, 0, Flow::Mcf).expect("benchmark curves");
        let runs = bench::time_steps(solver, &mut ens, steps, 1).expect("benchmark run");
        total += runs[0].wall;
        left -= steps;
    }
    total
}

fn step(c: &mut Criterion) {
    for backend in [Backend::Reference, Backend::Cpu, Backend::Gpu] {
        for precision in [Precision::F32, Precision::F64] {
            let mut solver = match Solver::new(backend, precision) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("{backend} {precision}: unavailable ({e})");
                    continue;
                }
            };
            let mut group = c.benchmark_group(format!("step/{backend}/{precision}"));
            group
                .sample_size(10)
                .warm_up_time(Duration::from_millis(500))
                .measurement_time(Duration::from_secs(2));
            for (curves, nodes) in sizes(backend) {
                group.throughput(Throughput::Elements((curves * nodes) as u64));
                group.bench_with_input(
                    BenchmarkId::from_parameter(format!("B{curves}xJ{nodes}")),
                    &(curves, nodes),
                    |b, &(curves, nodes)| {
                        b.iter_custom(|iters| timed_steps(&mut solver, curves, nodes, iters))
                    },
                );
            }
            group.finish();
        }
    }
}

criterion_group!(benches, step);
criterion_main!(benches);
