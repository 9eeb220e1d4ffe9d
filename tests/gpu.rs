//! The GPU backend against its CPU ports. Every kernel is compared with the CPU
//! port of the same name on the same input; whole runs are compared with the reference
//! engine. Every tolerance is derived in a comment.
//!
//! Under `CI=true` a missing adapter (or a missing f64 feature) fails these tests; outside
//! CI they print a loud skip. All tests share one device (pipelines compile once per
//! binary on lavapipe), and every GPU call sits in validation/out-of-memory error scopes
//! (inside the engine, plus [`scoped`] here), so a validation error fails the test.

#![allow(
    clippy::needless_range_loop,
    reason = "node loops read like the kernels"
)]

use std::sync::Arc;

use bgn_ensemble::backend::Engine;
use bgn_ensemble::backend::gpu::context::ErrorScope;
use bgn_ensemble::backend::gpu::{GpuContext, GpuEngine};
use bgn_ensemble::backend::solver::{RunConfig, Solver, accurate_f32_positions, default_positions};
use bgn_ensemble::kernels::position::{Fixed, Position};
use bgn_ensemble::kernels::sequence::{HostBatch, Sequence};
use bgn_ensemble::kernels::wgsl::{Kernel, NodeStorage};
use bgn_ensemble::kernels::{assemble, diffusion, solve, step, update};
use bgn_ensemble::model::curve::Batch;
use bgn_ensemble::model::flow::{Flow, FlowKind};
use bgn_ensemble::model::real::Positions;
use bgn_ensemble::model::record::{Limits, StepDiagnostics};
use bgn_ensemble::model::state::{CurveParams, CurveState, Ensemble};
use bgn_ensemble::{Backend, Precision, Real, Shape, Status};
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{Rng, SeedableRng};

// ---------------------------------------------------------------------------------------
// Device and helpers

/// The shared context, or `None` (with a loud message) when there is no adapter outside CI.
fn context(need_f64: bool) -> Option<Arc<GpuContext>> {
    let ci = std::env::var("CI").is_ok_and(|v| v == "true" || v == "1");
    match GpuContext::shared() {
        Ok(ctx) => {
            if need_f64 && !ctx.has_f64 {
                assert!(!ci, "CI: adapter {} has no SHADER_F64", ctx.adapter_name());
                eprintln!("SKIPPED: adapter {} has no SHADER_F64", ctx.adapter_name());
                return None;
            }
            eprintln!("adapter: {}", ctx.adapter_name());
            Some(ctx)
        }
        Err(e) => {
            assert!(!ci, "CI: no GPU adapter: {e}");
            eprintln!("\n*** SKIPPED: no GPU adapter: {e} ***\n");
            None
        }
    }
}

/// `GPU_TRACE=1` prints the measured numbers of the flow kernel checks.
fn trace() -> bool {
    std::env::var_os("GPU_TRACE").is_some()
}

/// Runs `f` inside validation/out-of-memory error scopes; a GPU error fails the test.
fn scoped<R>(ctx: &GpuContext, what: &str, f: impl FnOnce() -> R) -> R {
    let scope = ErrorScope::push(&ctx.device);
    let r = f();
    scope.pop(what).unwrap();
    r
}

fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * ((rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
}

/// A seeded random ragged batch: star-shaped curves with random shape, size and centre,
/// with the given node counts.
fn random_batch(seed: u64, nodes: &[usize]) -> Batch<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut b = Batch::new();
    for &n in nodes {
        let shape = Shape::Star {
            seed: rng.next_u64(),
            modes: 1 + (rng.next_u64() % 6) as u32,
            amplitude: uniform(&mut rng, 0.0, 0.4),
        };
        let scale = uniform(&mut rng, 0.5, 2.0);
        let c = [uniform(&mut rng, -2.0, 2.0), uniform(&mut rng, -2.0, 2.0)];
        let p: Vec<[f64; 2]> = shape
            .sample(n)
            .iter()
            .map(|q| [c[0] + scale * q[0], c[1] + scale * q[1]])
            .collect();
        b.push(&p).unwrap();
    }
    b
}

/// Node counts from 3 to 1024 mixed: small, odd, non-powers of two, powers of two, and
/// random ones.
fn mixed_nodes(seed: u64, random: usize) -> Vec<usize> {
    let mut v = vec![
        3, 4, 5, 7, 16, 31, 64, 100, 127, 256, 257, 511, 1000, 1023, 1024,
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for _ in 0..random {
        v.push(3 + (rng.next_u64() % 1022) as usize);
    }
    v
}

/// Largest `|a - b|` over a batch relative to the largest `|b|` (the polygons' scale).
fn max_rel_dev<A: Real, B: Real>(a: &[[A; 2]], b: &[[B; 2]]) -> f64 {
    let mut dev = 0.0f64;
    let mut scale = 0.0f64;
    for (p, q) in a.iter().zip(b) {
        for c in 0..2 {
            let d = (p[c].f64() - q[c].f64()).abs();
            assert!(!d.is_nan(), "NaN in a compared position");
            dev = dev.max(d);
            scale = scale.max(q[c].f64().abs());
        }
    }
    dev / scale
}

/// `A v` for the periodic block-tridiagonal matrix in the `assemble` layout.
fn matvec(diag: &[[f64; 4]], v: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let n = diag.len();
    (0..n)
        .map(|j| {
            let (p, q) = ((j + n - 1) % n, (j + 1) % n);
            let (dj, an) = (diag[j], diag[q][3]);
            [
                dj[0] * v[j][0] + dj[1] * v[j][1] - dj[3] * v[p][0] - an * v[q][0],
                dj[1] * v[j][0] + dj[2] * v[j][1] - dj[3] * v[p][1] - an * v[q][1],
            ]
        })
        .collect()
}

fn norm(v: &[[f64; 2]]) -> f64 {
    v.iter()
        .map(|p| p[0] * p[0] + p[1] * p[1])
        .sum::<f64>()
        .sqrt()
}

/// Estimates `lambda_max` and `lambda_min` of the SPD system by power iteration on `A`
/// and on `A^{-1}` (with the CPU solve); 60 iterations give both to a few per cent,
/// which is all a tolerance needs.
fn extreme_eigenvalues(diag: &[[f64; 4]]) -> (f64, f64) {
    let n = diag.len();
    let mut rng = ChaCha8Rng::seed_from_u64(n as u64);
    let start: Vec<[f64; 2]> = (0..n)
        .map(|_| [uniform(&mut rng, -1.0, 1.0), uniform(&mut rng, -1.0, 1.0)])
        .collect();
    let mut v = start.clone();
    let mut lmax = 0.0;
    for _ in 0..60 {
        let w = matvec(diag, &v);
        lmax = norm(&w) / norm(&v);
        let s = 1.0 / norm(&w);
        v = w.iter().map(|p| [p[0] * s, p[1] * s]).collect();
    }
    let mut v = start;
    let mut inv_lmin = 0.0;
    let (mut sinv, mut z, mut d) = (vec![[0.0; 4]; n], vec![[0.0; 4]; n], vec![[0.0; 2]; n]);
    for _ in 0..60 {
        solve::solve(diag, &v, &mut sinv, &mut z, &mut d).unwrap();
        inv_lmin = norm(&d) / norm(&v);
        let s = 1.0 / norm(&d);
        v = d.iter().map(|p| [p[0] * s, p[1] * s]).collect();
    }
    (lmax, 1.0 / inv_lmin)
}

fn ensemble(batch: Batch<f64>, params: Vec<CurveParams>) -> Ensemble {
    Ensemble::new(batch, params).unwrap()
}

/// `tau = min(h^2, cap)` and `steps` for every curve.
fn params_h2(batch: &Batch<f64>, cap: f64, steps: u64) -> Vec<CurveParams> {
    (0..batch.len())
        .map(|i| {
            let h = 1.0 / batch.nodes(i) as f64;
            CurveParams {
                tau: (h * h).min(cap),
                steps,
                flow: bgn_ensemble::model::flow::Flow::Mcf,
            }
        })
        .collect()
}

/// Runs an ensemble on `backend` to its end; returns the final ensemble.
/// Runs `ens` on `Solver::new(backend, precision)` (positions as the solver chooses).
fn run(backend: Backend, precision: Precision, mut ens: Ensemble) -> Ensemble {
    let mut solver = Solver::new(backend, precision).unwrap();
    solver.run(&mut ens, &RunConfig::default()).unwrap();
    ens
}

/// Runs `ens` with positions stored as `positions`.
fn run_with(
    backend: Backend,
    precision: Precision,
    positions: Positions,
    mut ens: Ensemble,
) -> Ensemble {
    let mut solver = Solver::with_positions(backend, precision, positions).unwrap();
    assert_eq!(solver.positions(), positions);
    solver.run(&mut ens, &RunConfig::default()).unwrap();
    ens
}

// ---------------------------------------------------------------------------------------
// Every kernel against its CPU port, one step, f64

#[test]
fn kernels_match_cpu_ports_f64_on_a_random_ragged_batch() {
    let Some(ctx) = context(true) else { return };
    let nodes = mixed_nodes(11, 10);
    let batch = random_batch(7, &nodes);
    let params = params_h2(&batch, 1e-3, 5);
    let ens = ensemble(batch.clone(), params.clone());
    let limits = Limits::default();
    let mut gpu = GpuEngine::<f64>::with_context(ctx.clone()).unwrap();
    let eps = f64::EPSILON;
    let (x0, assembled, solved) = scoped(&ctx, "one step kernel by kernel", || {
        gpu.load(&ens, &limits).unwrap();
        gpu.set_stops(&vec![1; ens.len()]).unwrap();
        gpu.run_kernel(Kernel::Assemble).unwrap();
        let a = gpu.scratch().unwrap();
        gpu.run_kernel(Kernel::Solve).unwrap();
        let s = gpu.scratch().unwrap();
        gpu.run_kernel(Kernel::Update).unwrap();
        (a.x.clone(), a, s)
    });
    assert_eq!(x0, batch.points(), "upload is exact in f64");
    let mut states = ens.states.clone();
    gpu.read_states(&mut states).unwrap();
    let mut after = batch.clone();
    gpu.positions(&mut after).unwrap();

    let (mut worst_assemble, mut worst_solve, mut worst_update) = (0.0f64, 0.0f64, 0.0f64);
    for i in 0..batch.len() {
        let r = batch.offsets()[i] as usize..batch.offsets()[i + 1] as usize;
        let n = r.len();
        let tau = params[i].tau;

        // assemble: each entry is a handful of flops on O(1) data, so it is within a few
        // ulps of the entry's scale (|D| for diag, the unit tangents for rhs; the rhs is
        // a difference of unit vectors and may cancel). 16 eps covers sqrt, division and
        // the sums, with room for a different but correctly rounded order.
        let (mut diag, mut rhs) = (vec![[0.0; 4]; n], vec![[0.0; 2]; n]);
        assemble::assemble(batch.curve(i), tau, &mut diag, &mut rhs);
        for j in 0..n {
            let (g, c) = (assembled.diag[r.start + j], diag[j]);
            let scale = c[0].abs() + c[2].abs();
            for k in 0..3 {
                let e = (g[k] - c[k]).abs() / scale;
                worst_assemble = worst_assemble.max(e);
                assert!(
                    e <= 16.0 * eps,
                    "curve {i} node {j} diag[{k}]: {} vs {} ({e:e})",
                    g[k],
                    c[k]
                );
            }
            let e = (g[3] - c[3]).abs() / c[3];
            assert!(
                e <= 16.0 * eps,
                "curve {i} node {j} a_j: {} vs {}",
                g[3],
                c[3]
            );
            for k in 0..2 {
                let e = (assembled.rhs[r.start + j][k] - rhs[j][k]).abs();
                worst_assemble = worst_assemble.max(e);
                assert!(e <= 16.0 * eps, "curve {i} node {j} rhs[{k}]: {e:e}");
            }
        }

        // solve on the GPU's own system: both are the same backward-stable elimination
        // with different rounding, so each is within cond(A) * c J eps of the exact
        // solution (relative); their difference is bounded by twice that. c = 4 for the
        // few flops per node and entry; cond(A) from power iteration.
        let gdiag = &assembled.diag[r.clone()];
        let grhs = &assembled.rhs[r.clone()];
        let (mut sinv, mut z, mut d) = (vec![[0.0; 4]; n], vec![[0.0; 4]; n], vec![[0.0; 2]; n]);
        solve::solve(gdiag, grhs, &mut sinv, &mut z, &mut d).unwrap();
        let (lmax, lmin) = extreme_eigenvalues(gdiag);
        let cond = lmax / lmin;
        let gd = &solved.d[r.clone()];
        let diff: Vec<[f64; 2]> = gd
            .iter()
            .zip(&d)
            .map(|(a, b)| [a[0] - b[0], a[1] - b[1]])
            .collect();
        let e = norm(&diff) / norm(&d);
        let bound = 2.0 * cond * 4.0 * n as f64 * eps;
        worst_solve = worst_solve.max(e);
        assert!(
            e <= bound,
            "curve {i} (J={n}): solve differs by {e:e} > {bound:e} (cond {cond:e})"
        );

        // update on the GPU's own x and d: x + d is one correctly rounded add (exact
        // agreement up to 1 ulp); the diagnostics are sums of n terms (error <= n eps
        // times the sum of |terms|, twice for two implementations).
        let mut x = batch.curve(i).to_vec();
        let cd: StepDiagnostics<f64> = update::update(&mut x, gd, tau, ens.states[i].length);
        let e = max_rel_dev(after.curve(i), &x);
        assert!(e <= 2.0 * eps, "curve {i}: x + d differs by {e:e}");
        let s = &states[i];
        let tol = 2.0 * n as f64 * eps;
        let area_scale: f64 = (0..n)
            .map(|j| {
                let (a, b) = (x[(j + n - 1) % n], x[j]);
                (a[0] * b[1]).abs() + (a[1] * b[0]).abs()
            })
            .sum::<f64>()
            / 2.0;
        let checks = [
            ("area", s.area, cd.area, area_scale),
            ("length", s.length, cd.length, cd.length),
            ("min_edge", s.min_edge, cd.min_edge, cd.min_edge),
            ("max_edge", s.max_edge, cd.max_edge, cd.max_edge),
        ];
        for (what, g, c, scale) in checks {
            let e = (g - c).abs() / scale;
            worst_update = worst_update.max(e);
            assert!(e <= tol, "curve {i}: {what} {g} vs {c} ({e:e} > {tol:e})");
        }
        // kappa_j = -(d.w)/(tau l) on the same d and old x: each kappa_j is within a few
        // eps of |d_j| |w_j| / (tau l_j) (the dot product may cancel; the rounding of the
        // 2-term dot, the edge lengths and the division are bounded by that scale), so the
        // maxima differ by at most 8 eps times the largest such scale.
        let x_old = batch.curve(i);
        let kappa_scale = (0..n)
            .map(|j| {
                let (p, h, q) = (x_old[(j + n - 1) % n], x_old[j], x_old[(j + 1) % n]);
                let w = 0.5 * (q[0] - p[0]).hypot(q[1] - p[1]);
                let l = 0.5 * ((h[0] - p[0]).hypot(h[1] - p[1]) + (q[0] - h[0]).hypot(q[1] - h[1]));
                gd[j][0].hypot(gd[j][1]) * w / (tau * l)
            })
            .fold(0.0, f64::max);
        let e = (s.max_curvature - cd.max_curvature).abs() / kappa_scale;
        worst_update = worst_update.max(e);
        assert!(
            e <= 8.0 * eps,
            "curve {i}: max_curvature {} vs {} ({e:e} of the scale)",
            s.max_curvature,
            cd.max_curvature
        );
        assert_eq!((s.step, s.status), (1, Status::Running), "curve {i}");
    }
    eprintln!(
        "one step, f64 GPU vs CPU port: assemble {worst_assemble:.2e} (of the entry scale), \
         solve {worst_solve:.2e} (relative), update diagnostics {worst_update:.2e}"
    );
}

/// Loads `ens`, runs one dispatch of kernel `k` (stop step 1) and reads the states and the
/// positions back.
fn one_dispatch<T: Real, X: Position<T>>(
    ctx: &Arc<GpuContext>,
    ens: &Ensemble,
    k: Kernel,
) -> (GpuEngine<T, X>, Vec<CurveState>, Batch<f64>) {
    let mut gpu = GpuEngine::<T, X>::with_context(ctx.clone()).unwrap();
    let mut states = ens.states.clone();
    let mut after = ens.batch.clone();
    scoped(ctx, &format!("one {} dispatch", k.name()), || {
        gpu.load(ens, &Limits::default()).unwrap();
        gpu.set_stops(&vec![1; ens.len()]).unwrap();
        gpu.run_kernel(k).unwrap();
        gpu.read_states(&mut states).unwrap();
        gpu.positions(&mut after).unwrap();
    });
    (gpu, states, after)
}

fn sub(a: &[[f64; 2]], b: &[[f64; 2]]) -> Vec<[f64; 2]> {
    a.iter()
        .zip(b)
        .map(|(p, q)| [p[0] - q[0], p[1] - q[1]])
        .collect()
}

/// `2 cond(A) * 4 J eps`: two backward-stable solves of the system of curve `x` (the
/// same elimination with different rounding, each within cond * c J eps of the exact
/// solution, c = 4 for the few flops per node and entry) differ by at most this,
/// relative; cond from power iteration on the CPU-assembled system.
fn two_solves_bound(x: &[[f64; 2]], tau: f64, eps: f64) -> f64 {
    let n = x.len();
    let (mut diag, mut rhs) = (vec![[0.0; 4]; n], vec![[0.0; 2]; n]);
    assemble::assemble(x, tau, &mut diag, &mut rhs);
    let (lmax, lmin) = extreme_eigenvalues(&diag);
    2.0 * lmax / lmin * 4.0 * n as f64 * eps
}

/// The fused `step` kernel (the default) against its CPU port `kernels::step`, one step,
/// f64.
#[test]
fn fused_step_kernel_matches_cpu_port_f64() {
    let Some(ctx) = context(true) else { return };
    let batch = random_batch(17, &mixed_nodes(13, 10));
    let params = params_h2(&batch, 1e-3, 5);
    let ens = ensemble(batch.clone(), params.clone());
    let (_, states, after) = one_dispatch::<f64, [f64; 2]>(&ctx, &ens, Kernel::Step);
    let eps = f64::EPSILON;
    let mut worst = 0.0f64;
    for i in 0..batch.len() {
        let n = batch.nodes(i);
        let mut x = batch.curve(i).to_vec();
        let (mut sinv, mut d) = (vec![[0.0; 4]; n], vec![[0.0; 2]; n]);
        let prev_length = ens.states[i].length;
        let cd = step::step(&mut x, params[i].tau, prev_length, &mut sinv, &mut d).unwrap();
        // The two increments agree to `two_solves_bound`; both are recovered from the
        // positions here, which adds the rounding of x + d (eps |x| per node, twice).
        let inc = sub(&x, batch.curve(i));
        let e = norm(&sub(after.curve(i), &x)) / norm(&inc);
        let bound = two_solves_bound(batch.curve(i), params[i].tau, eps)
            + 4.0 * eps * norm(batch.curve(i)) / norm(&inc);
        worst = worst.max(e);
        assert!(
            e <= bound,
            "curve {i} (J={n}): increment differs by {e:e} > {bound:e}"
        );
        let s = &states[i];
        // The two new polygons differ by the increments' difference (cond * 4 J eps
        // relative to |d|, <= 1e-13 here: the solve test above) plus the rounding of
        // x + d; area, length, extreme edges and max |kappa| are sums of J terms on them:
        // J eps = 2.3e-13 at J = 1024, so 1e-12 relative with a factor 4.
        let tol = 1e-12;
        for (what, g, c) in [
            ("area", s.area, cd.area),
            ("length", s.length, cd.length),
            ("min_edge", s.min_edge, cd.min_edge),
            ("max_edge", s.max_edge, cd.max_edge),
            ("max_curvature", s.max_curvature, cd.max_curvature),
        ] {
            assert!(
                (g - c).abs() <= tol * c.abs(),
                "curve {i}: {what} {g} vs {c}"
            );
        }
        assert_eq!((s.step, s.status), (1, Status::Running), "curve {i}");
    }
    eprintln!(
        "one fused step, f64 GPU vs kernels::step: worst increment difference {worst:.2e} (relative)"
    );
}

/// One step of the fused port `kernels::step::<f32, X>` (f32 arithmetic, positions stored
/// as `X`) of a curve whose previous length was `prev_length`.
fn port_step<X: Position<f32>>(x0: &[X], tau: f64, prev_length: f64) -> Vec<X> {
    let n = x0.len();
    let mut x = x0.to_vec();
    let (mut sinv, mut d) = (vec![[0.0f32; 4]; n], vec![[0.0f32; 2]; n]);
    step::step::<f32, X>(&mut x, tau as f32, prev_length as f32, &mut sinv, &mut d).unwrap();
    x
}

/// Curve `i` after one GPU step against the port's `port` from `x0`: the increments
/// differ by at most `bound(|port - x0|)` relative to the port's, and the curve is still
/// running at step 1. Returns the relative difference.
fn check_one_step(
    i: usize,
    gpu: &[[f64; 2]],
    port: &[[f64; 2]],
    x0: &[[f64; 2]],
    state: &CurveState,
    bound: impl Fn(f64) -> f64,
) -> f64 {
    let inc = norm(&sub(port, x0));
    let e = norm(&sub(gpu, port)) / inc;
    let bound = bound(inc);
    assert!(e <= bound, "curve {i} (J={}): {e:e} > {bound:e}", gpu.len());
    assert_eq!(
        (state.step, state.status),
        (1, Status::Running),
        "curve {i}"
    );
    e
}

fn to_f64<const N: usize>(v: &[[f32; N]]) -> Vec<[f64; N]> {
    v.iter().map(|a| a.map(|t| t as f64)).collect()
}

/// Plain f32 (f32 arithmetic, f32 positions): the fused `step` kernel against its CPU
/// port `kernels::step::<f32, f32>`, one step.
#[test]
fn fused_step_kernel_matches_cpu_port_f32() {
    let Some(ctx) = context(false) else { return };
    let batch = random_batch(41, &mixed_nodes(43, 10));
    let params = params_h2(&batch, 1e-3, 5);
    let ens = ensemble(batch.clone(), params.clone());
    let (_, states, after) = one_dispatch::<f32, [f32; 2]>(&ctx, &ens, Kernel::Step);
    let eps = f32::EPSILON as f64;
    let mut worst = 0.0f64;
    for i in 0..batch.len() {
        // The upload rounds positions to f32 exactly as this does (`as f32`).
        let x0: Vec<[f32; 2]> = batch.curve(i).iter().map(|p| p.map(|t| t as f32)).collect();
        let x = port_step(&x0, params[i].tau, ens.states[i].length);
        // Model: both increments are f32 solves of the same f32 system, so they agree to
        // `two_solves_bound` in eps_f32 (cond from the f64 assembly, which differs from
        // the f32 one's by O(eps_f32)); each new position is x + d rounded to f32, which
        // adds eps_f32 |x| per node to the recovered increment, for each side: 4 eps |x|
        // / |d| with a factor 2. One step, so no growth over steps.
        let (x0, x) = (to_f64(&x0), to_f64(&x));
        let solves = two_solves_bound(&x0, params[i].tau, eps);
        let rounding = 4.0 * eps * norm(&x0);
        let e = check_one_step(i, after.curve(i), &x, &x0, &states[i], |inc| {
            solves + rounding / inc
        });
        worst = worst.max(e);
    }
    eprintln!(
        "one fused step, plain f32 GPU vs kernels::step: worst increment difference {worst:.2e}"
    );
}

/// Plain f32: the unfused kernels `assemble`, `solve`, `update` one by one against their
/// f32 CPU ports, each on the GPU's own input.
#[test]
fn unfused_kernels_match_cpu_ports_f32() {
    let Some(ctx) = context(false) else { return };
    let nodes = mixed_nodes(47, 10);
    let batch = random_batch(53, &nodes);
    let params = params_h2(&batch, 1e-3, 5);
    let ens = ensemble(batch.clone(), params.clone());
    let mut gpu = GpuEngine::<f32>::with_context(ctx.clone()).unwrap();
    gpu.sequence = Sequence::Unfused;
    let eps = f32::EPSILON as f64;
    let (assembled, solved) = scoped(&ctx, "one f32 step kernel by kernel", || {
        gpu.load(&ens, &Limits::default()).unwrap();
        gpu.set_stops(&vec![1; ens.len()]).unwrap();
        gpu.run_kernel(Kernel::Assemble).unwrap();
        let a = gpu.scratch().unwrap();
        gpu.run_kernel(Kernel::Solve).unwrap();
        let s = gpu.scratch().unwrap();
        gpu.run_kernel(Kernel::Update).unwrap();
        (a, s)
    });
    let mut after = batch.clone();
    gpu.positions(&mut after).unwrap();
    for i in 0..batch.len() {
        let r = batch.offsets()[i] as usize..batch.offsets()[i + 1] as usize;
        let n = r.len();
        let tau = params[i].tau as f32;
        let x0 = &assembled.x[r.clone()];
        // assemble: a handful of flops per entry on O(1) data: within 16 eps_f32 of the
        // entry's scale (as in the f64 test, same argument in eps_f32).
        let (mut diag, mut rhs) = (vec![[0.0f32; 4]; n], vec![[0.0f32; 2]; n]);
        assemble::assemble::<f32, [f32; 2]>(x0, tau, &mut diag, &mut rhs);
        for j in 0..n {
            let (g, c) = (assembled.diag[r.start + j], diag[j]);
            let scale = (c[0].abs() + c[2].abs()).max(c[3]) as f64;
            for k in 0..4 {
                let e = (g[k] - c[k]).abs() as f64 / scale;
                assert!(e <= 16.0 * eps, "curve {i} node {j} diag[{k}]: {e:e}");
            }
            for k in 0..2 {
                let e = (assembled.rhs[r.start + j][k] - rhs[j][k]).abs() as f64;
                assert!(e <= 16.0 * eps, "curve {i} node {j} rhs[{k}]: {e:e}");
            }
        }
        // solve on the GPU's own system: two backward-stable eliminations, each within
        // cond * 4 J eps_f32 of the exact solution: they differ by at most twice that.
        let gdiag = &assembled.diag[r.clone()];
        let grhs = &assembled.rhs[r.clone()];
        let (mut sinv, mut z, mut d) = (
            vec![[0.0f32; 4]; n],
            vec![[0.0f32; 4]; n],
            vec![[0.0f32; 2]; n],
        );
        solve::solve::<f32>(gdiag, grhs, &mut sinv, &mut z, &mut d).unwrap();
        let (lmax, lmin) = extreme_eigenvalues(&to_f64(gdiag));
        let gd = &solved.d[r.clone()];
        let e = norm(&sub(&to_f64(gd), &to_f64(&d))) / norm(&to_f64(&d));
        let bound = 2.0 * lmax / lmin * 4.0 * n as f64 * eps;
        assert!(e <= bound, "curve {i} (J={n}): solve {e:e} > {bound:e}");
        // update on the GPU's own x and d: x + d is one correctly rounded f32 add on each
        // side, so the positions agree to 1 ulp (2 eps_f32 relative).
        let mut x = x0.to_vec();
        update::update::<f32, [f32; 2]>(&mut x, gd, tau, ens.states[i].length as f32);
        let e = max_rel_dev(after.curve(i), &x);
        assert!(e <= 2.0 * eps, "curve {i}: x + d differs by {e:e}");
    }
}

/// The f32 kernel with f64 positions against its CPU port `kernels::step::<f32, f64>`.
#[test]
fn f64_positions_variant_matches_cpu_port() {
    let Some(ctx) = context(true) else { return };
    let batch = random_batch(23, &mixed_nodes(29, 4));
    let params = params_h2(&batch, 1e-3, 5);
    let ens = ensemble(batch.clone(), params.clone());
    let (_, states, after) = one_dispatch::<f32, [f64; 2]>(&ctx, &ens, Kernel::Step);
    let eps = f32::EPSILON as f64;
    let mut worst = 0.0f64;
    for i in 0..batch.len() {
        let x = port_step(batch.curve(i), params[i].tau, ens.states[i].length);
        // Both increments are f32 solves of the same f32 system (edges from the same f64
        // positions): they agree to `two_solves_bound` in eps_f32.
        let bound = two_solves_bound(batch.curve(i), params[i].tau, eps);
        let e = check_one_step(i, after.curve(i), &x, batch.curve(i), &states[i], |_| bound);
        worst = worst.max(e);
    }
    eprintln!(
        "one step, f32 with f64 positions, GPU vs kernels::step: worst increment difference {worst:.2e}"
    );
}

/// f32 arithmetic on fixed-point positions (the representation for adapters without f64,
/// forced here on lavapipe): both sequences, fused and unfused, one step on the GPU
/// against the CPU player over the ports (`HostBatch<f32, Fixed>`).
#[test]
fn fixed_positions_variant_matches_cpu_ports_in_both_sequences() {
    let Some(ctx) = context(false) else { return };
    let batch = random_batch(31, &mixed_nodes(37, 6));
    let params = params_h2(&batch, 1e-3, 5);
    let ens = ensemble(batch.clone(), params.clone());
    let eps = f32::EPSILON as f64;
    let stop = vec![1; ens.len()];
    for seq in Sequence::ALL {
        let mut gpu = GpuEngine::<f32, Fixed>::with_context(ctx.clone()).unwrap();
        gpu.sequence = seq;
        let mut states = ens.states.clone();
        let mut after = ens.batch.clone();
        scoped(&ctx, &format!("one fixed-point {seq} step"), || {
            gpu.load(&ens, &Limits::default()).unwrap();
            gpu.advance(&stop, &mut states).unwrap();
            gpu.positions(&mut after).unwrap();
        });
        let mut host = HostBatch::<f32, Fixed>::new(&ens, &Limits::default()).unwrap();
        host.play(seq, FlowKind::Mcf, &stop);
        let mut worst = 0.0f64;
        for i in 0..batch.len() {
            let x: Vec<[f64; 2]> = host.x[host.range(i)].iter().map(|p| p.to_f64()).collect();
            // Both increments are f32 solves of the same f32 system (edges formed exactly
            // from the same fixed-point positions, then rounded once): they agree to
            // `two_solves_bound` in eps_f32; X += d adds one rounding to the 2^-40 grid.
            let bound = two_solves_bound(batch.curve(i), params[i].tau, eps);
            let e = check_one_step(i, after.curve(i), &x, batch.curve(i), &states[i], |inc| {
                bound + 2f64.powi(-40) * (x.len() as f64).sqrt() / inc
            });
            worst = worst.max(e);
            // The area and length are exact sums of f32 terms on both sides: equal to the
            // rounding of the terms, which follows the positions (relative 4 eps_f32 per
            // term on a sum of like-signed terms, as in `kernels::position`'s tests).
            let (g, c) = (&states[i], &host.states[i]);
            assert_eq!((g.step, g.status), (c.step, c.status), "curve {i}");
            for (what, a, b) in [("area", g.area, c.area), ("length", g.length, c.length)] {
                assert!(
                    (a - b).abs() <= (8.0 * eps + e) * b.abs(),
                    "curve {i}: {what} {a} vs {b}"
                );
            }
        }
        eprintln!("one {seq} step, f32 on fixed-point positions, GPU vs ports: {worst:.2e}");
    }
}

/// The grouped layout (curves sorted by (J, steps) into groups of W, node-major) changes
/// where nodes are, not what is computed: every curve's arithmetic is the same sequence of
/// operations in every layout, so 40 steps of a ragged batch (repeated and odd J, curves
/// with different end times) give bit-identical states and polygons, in curve order, for
/// W = 1 (curve after curve), 3 (odd strides, partial groups), 8 (lavapipe's subgroup)
/// and 32, in both sequences.
#[test]
fn every_layout_gives_bit_identical_results() {
    let Some(ctx) = context(false) else { return };
    let mut nodes = mixed_nodes(61, 6);
    nodes.extend([64, 64, 64, 5, 64, 5, 127, 64, 64, 64, 64, 64, 64, 64]);
    let batch = random_batch(67, &nodes);
    let mut params = params_h2(&batch, 1e-3, 40);
    for (i, p) in params.iter_mut().enumerate() {
        p.steps = 25 + (i as u64 * 7) % 16;
    }
    let ens = ensemble(batch.clone(), params);
    for seq in Sequence::ALL {
        let mut results = Vec::new();
        for width in [1usize, 3, 8, 32] {
            let mut gpu = GpuEngine::<f32, [f64; 2]>::with_context(ctx.clone()).unwrap();
            gpu.group_width = width;
            gpu.sequence = seq;
            let out = scoped(&ctx, &format!("{seq} layout W = {width}"), || {
                run_engine(&mut gpu, ens.clone())
            });
            let groups = gpu.layout().groups.len() - 1;
            results.push((width, groups, out));
        }
        let (_, _, first) = &results[0];
        for (width, groups, r) in &results[1..] {
            assert!(*groups < batch.len(), "W = {width}: no curves were grouped");
            assert_eq!(r.states, first.states, "{seq}, W = {width}: states");
            assert_eq!(
                r.batch.points(),
                first.batch.points(),
                "{seq}, W = {width}: positions"
            );
        }
    }
}

/// The step kernels with `x`, `sinv` and `d` in storage textures (`NodeStorage::Textures`,
/// the default on software adapters) give the bits of the storage-buffer form: the same
/// f32 operations on the same values, only loaded and stored another way. Exact equality
/// is the criterion. The batch is ragged (J = 3 to 4,100, so chunks have partial and
/// several texture rows), split into several chunks, has a curve that fails (a zero
/// edge) and one that goes extinct, takes mean curvature and forced flow, every f32
/// position form (plain, f64, fixed point), and is read back halfway (the texture ->
/// staging copy, then more steps) and, for `x`, through a kernel that binds buffers
/// (`update` after the fused steps: the texture -> buffer copy).
#[test]
fn node_textures_give_the_bits_of_node_buffers() {
    let Some(ctx) = context(false) else { return };
    let ci = std::env::var("CI").is_ok_and(|v| v == "true" || v == "1");
    if !ctx.has_node_textures {
        assert!(
            !ci,
            "CI: adapter {} has no node textures",
            ctx.adapter_name()
        );
        eprintln!(
            "SKIPPED: adapter {} has no node textures",
            ctx.adapter_name()
        );
        return;
    }
    let mut nodes = mixed_nodes(29, 5);
    nodes.extend([3, 4100, 64, 4096, 17]);
    let mut batch = random_batch(71, &nodes);
    batch.push_unchecked(&[[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 1.0]]);
    batch.push_unchecked(
        &Shape::Circle {
            radius: 0.02,
            centre: [3.0, 0.0],
        }
        .sample(16),
    );
    let base = params_h2(&batch, 1e-3, 30);
    fn case<X: Position<f32>>(ctx: &Arc<GpuContext>, ens: &Ensemble, what: &str) {
        let mut results = Vec::new();
        for storage in NodeStorage::ALL {
            let mut gpu = GpuEngine::<f32, X>::with_context(ctx.clone()).unwrap();
            gpu.set_node_storage(storage).unwrap();
            assert_eq!(gpu.node_storage(), storage);
            gpu.max_chunk_nodes = 9000;
            let mut e = ens.clone();
            let half: Vec<u64> = e.params.iter().map(|p| p.steps / 2).collect();
            let stop: Vec<u64> = e.params.iter().map(|p| p.steps).collect();
            let (mid, end) = scoped(ctx, &format!("{what}, node {}", storage.name()), || {
                gpu.load(&e, &Limits::default()).unwrap();
                gpu.advance(&half, &mut e.states).unwrap();
                let mut mid = e.batch.clone();
                gpu.positions(&mut mid).unwrap();
                gpu.advance(&stop, &mut e.states).unwrap();
                gpu.positions(&mut e.batch).unwrap();
                (mid, e)
            });
            assert!(gpu.chunks() > 1, "{what}: one chunk");
            results.push((storage, mid, end));
        }
        let (_, mid0, end0) = &results[0];
        let (storage, mid, end) = &results[1];
        let s = storage.name();
        assert_eq!(
            mid.points(),
            mid0.points(),
            "{what}, {s}: positions halfway"
        );
        assert_eq!(end.states, end0.states, "{what}, {s}: states");
        assert_eq!(
            end.batch.points(),
            end0.batch.points(),
            "{what}, {s}: positions"
        );
        let statuses: Vec<Status> = end.states.iter().map(|c| c.status).collect();
        assert!(statuses.contains(&Status::Singular), "{what}: {statuses:?}");
        assert!(statuses.contains(&Status::Extinct), "{what}: {statuses:?}");
    }
    for flow in [Flow::Mcf, Flow::Forced { forcing: -0.7 }] {
        let mut params = base.clone();
        for (i, p) in params.iter_mut().enumerate() {
            p.flow = flow;
            p.steps = 24 + (i as u64 * 5) % 13;
        }
        let ens = ensemble(batch.clone(), params);
        case::<[f32; 2]>(&ctx, &ens, &format!("{flow}, f32 positions"));
        case::<Fixed>(&ctx, &ens, &format!("{flow}, fixed positions"));
        if ctx.has_f64 {
            case::<[f64; 2]>(&ctx, &ens, &format!("{flow}, f64 positions"));
        } else {
            assert!(!ci, "CI: adapter {} has no SHADER_F64", ctx.adapter_name());
        }
    }

    // x current in the texture after fused steps, then a kernel that binds buffers: the
    // texture -> buffer copy gives `update` the positions the steps left.
    let ens = ensemble(batch.clone(), params_h2(&batch, 1e-3, 3));
    let mut after = Vec::new();
    for storage in NodeStorage::ALL {
        let mut gpu = GpuEngine::<f32>::with_context(ctx.clone()).unwrap();
        gpu.set_node_storage(storage).unwrap();
        let mut e = ens.clone();
        scoped(&ctx, "steps then update", || {
            gpu.load(&e, &Limits::default()).unwrap();
            gpu.advance(&vec![2; e.len()], &mut e.states).unwrap();
            gpu.set_stops(&vec![3; e.len()]).unwrap();
            for k in [Kernel::Assemble, Kernel::Solve, Kernel::Update] {
                gpu.run_kernel(k).unwrap();
            }
            gpu.positions(&mut e.batch).unwrap();
        });
        after.push(e.batch);
    }
    assert_eq!(after[1].points(), after[0].points(), "steps then update");

    // The other way round: an engine of the unfused sequence reads the positions back (its
    // staging buffer made for the buffer), then plays the fused step, whose texture is
    // read back through the same staging buffer (whole rows: more bytes).
    let mut after = Vec::new();
    for storage in NodeStorage::ALL {
        let mut gpu = GpuEngine::<f32>::with_context(ctx.clone()).unwrap();
        gpu.set_node_storage(storage).unwrap();
        gpu.sequence = Sequence::Unfused;
        let mut e = ens.clone();
        scoped(&ctx, "read back, then a fused step", || {
            gpu.load(&e, &Limits::default()).unwrap();
            gpu.positions(&mut e.batch).unwrap();
            gpu.set_stops(&vec![1; e.len()]).unwrap();
            gpu.run_kernel(Kernel::Step).unwrap();
            gpu.positions(&mut e.batch).unwrap();
        });
        after.push(e.batch);
    }
    assert_eq!(
        after[1].points(),
        after[0].points(),
        "read back, then a fused step"
    );
    assert_ne!(
        after[0].points(),
        batch.points(),
        "the step moved the nodes"
    );
}

/// Both sequences played dispatch by dispatch on the GPU and on the CPU player
/// (`HostBatch`, the kernels' ports over buffers named like the GPU's), f64, one step;
/// after every dispatch each buffer it writes is compared.
///
/// Tolerances: `diag` and `rhs` are a handful of flops on O(1) data, within 16 eps of
/// the entry scale (see the kernel-by-kernel test). The increment `d` solves systems
/// that differ by that much: relative change cond * (16 eps + 16 eps sqrt(2J) / ||b||)
/// (perturbation of A, of b entrywise), plus `two_solves_bound`; it is checked per
/// curve. `x` moves by d, so `x` differs by that times ||d|| plus one rounding (eps |x|,
/// twice). `sinv` and `z` are scratch whose error reaches the result through `d`.
/// States (step, status) are equal; the diagnostics are checked through the states
/// (1e-12 relative, as for the fused kernel).
#[test]
fn sequences_played_on_gpu_and_cpu_agree_buffer_by_buffer() {
    let Some(ctx) = context(true) else { return };
    let batch = random_batch(41, &mixed_nodes(43, 4));
    let params = params_h2(&batch, 1e-3, 5);
    let ens = ensemble(batch.clone(), params.clone());
    let eps = f64::EPSILON;
    let stop = vec![1; ens.len()];
    for seq in Sequence::ALL {
        let mut gpu = GpuEngine::<f64>::with_context(ctx.clone()).unwrap();
        let mut host = HostBatch::<f64>::new(&ens, &Limits::default()).unwrap();
        scoped(&ctx, "load", || {
            gpu.load(&ens, &Limits::default()).unwrap();
            gpu.set_stops(&stop).unwrap();
        });
        for dispatch in seq.dispatches() {
            scoped(&ctx, dispatch.kernel.name(), || {
                gpu.run_kernel(dispatch.kernel).unwrap()
            });
            host.run_kernel(dispatch.kernel, &stop);
            let g = gpu.scratch().unwrap();
            let mut states = ens.states.clone();
            gpu.read_states(&mut states).unwrap();
            let what = format!("{seq} {}", dispatch.kernel.name());
            for name in dispatch.writes() {
                for i in 0..batch.len() {
                    let r = host.range(i);
                    let n = r.len();
                    let at = |j: usize| r.start + j;
                    match name {
                        "diag" => (0..n).for_each(|j| {
                            let (a, b) = (g.diag[at(j)], host.diag[at(j)]);
                            let scale = b[0].abs() + b[2].abs();
                            for k in 0..4 {
                                let e = (a[k] - b[k]).abs() / scale.max(b[3]);
                                assert!(e <= 16.0 * eps, "{what} curve {i} diag[{j}][{k}]: {e:e}");
                            }
                        }),
                        "rhs" => (0..n).for_each(|j| {
                            for k in 0..2 {
                                let e = (g.rhs[at(j)][k] - host.rhs[at(j)][k]).abs();
                                assert!(e <= 16.0 * eps, "{what} curve {i} rhs[{j}]: {e:e}");
                            }
                        }),
                        "d" | "x" => {
                            let x0 = batch.curve(i);
                            let cond_bound = two_solves_bound(x0, params[i].tau, eps);
                            let (mut diag, mut rhs) = (vec![[0.0; 4]; n], vec![[0.0; 2]; n]);
                            assemble::assemble(x0, params[i].tau, &mut diag, &mut rhs);
                            let (lmax, lmin) = extreme_eigenvalues(&diag);
                            let perturbed = lmax / lmin
                                * 16.0
                                * eps
                                * (1.0 + (2.0 * n as f64).sqrt() / norm(&rhs));
                            let hd = &host.d[r.clone()];
                            let rel = norm(&sub(&g.d[r.clone()], hd)) / norm(hd);
                            let bound = cond_bound + perturbed;
                            assert!(rel <= bound, "{what} curve {i}: d {rel:e} > {bound:e}");
                            if name == "x" {
                                let dx = norm(&sub(&g.x[r.clone()], &host.x[r.clone()]));
                                let bound = bound * norm(hd) + 2.0 * eps * norm(x0);
                                assert!(dx <= bound, "{what} curve {i}: x {dx:e} > {bound:e}");
                            }
                        }
                        "state" | "diagnostics" => {
                            let (s, h) = (&states[i], &host.states[i]);
                            assert_eq!((s.step, s.status), (h.step, h.status), "{what} {i}");
                            assert_diagnostics_close(s, h, 1e-12, &format!("{what} curve {i}"));
                        }
                        "sinv" | "z" => {}
                        other => panic!("{what}: no comparison for buffer {other}"),
                    }
                }
            }
        }
        assert!(host.states.iter().all(|s| s.step == 1), "{seq}");
    }
}

/// Area, length, extreme edges and curvature of two states within `tol` relative.
fn assert_diagnostics_close(s: &CurveState, h: &CurveState, tol: f64, what: &str) {
    for (q, a, b) in [
        ("area", s.area, h.area),
        ("length", s.length, h.length),
        ("min_edge", s.min_edge, h.min_edge),
        ("max_edge", s.max_edge, h.max_edge),
        ("max_curvature", s.max_curvature, h.max_curvature),
    ] {
        let e = (a - b).abs() / b.abs().max(f64::MIN_POSITIVE);
        assert!(e <= tol, "{what}: {q} {a} vs {b}");
    }
}

/// Per-curve residual of the GPU solve against the GPU-assembled system.
#[test]
fn gpu_solve_residuals_are_at_roundoff() {
    for precision in [Precision::F64, Precision::F32] {
        let Some(ctx) = context(precision == Precision::F64) else {
            continue;
        };
        let nodes = mixed_nodes(5, 5);
        let batch = random_batch(3, &nodes);
        let ens = ensemble(batch.clone(), params_h2(&batch, 1e-3, 1));
        let (diag, rhs, d) = match precision {
            Precision::F64 => residual_data::<f64>(&ctx, &ens),
            Precision::F32 => residual_data::<f32>(&ctx, &ens),
        };
        let eps = precision.epsilon();
        let mut worst = 0.0f64;
        for i in 0..batch.len() {
            let r = batch.offsets()[i] as usize..batch.offsets()[i + 1] as usize;
            let n = r.len();
            let ad = matvec(&diag[r.clone()], &d[r.clone()]);
            let res: Vec<[f64; 2]> = ad
                .iter()
                .zip(&rhs[r.clone()])
                .map(|(a, b)| [a[0] - b[0], a[1] - b[1]])
                .collect();
            let rel = norm(&res) / norm(&rhs[r.clone()]);
            // Backward stability: ||A d - b|| <= c n eps ||A|| ||d|| (c = 8 for the flops
            // per node and the Schur step), so the residual relative to ||b|| is at most
            // c n eps ||A|| ||d|| / ||b|| <= c n eps cond(A).
            let (lmax, _) = extreme_eigenvalues(&diag[r.clone()]);
            let bound = 8.0 * n as f64 * eps * lmax * norm(&d[r.clone()]) / norm(&rhs[r.clone()]);
            worst = worst.max(rel);
            assert!(
                rel <= bound,
                "{precision} curve {i} (J={n}): ||Ad-b||/||b|| = {rel:e} > {bound:e}"
            );
        }
        eprintln!("{precision}: worst per-curve ||A d - b|| / ||b|| of the GPU solve: {worst:.2e}");
    }
}

/// `(diag, rhs, d)` of a batch, in f64.
type System = (Vec<[f64; 4]>, Vec<[f64; 2]>, Vec<[f64; 2]>);

fn residual_data<T: Real>(ctx: &Arc<GpuContext>, ens: &Ensemble) -> System {
    let mut gpu = GpuEngine::<T>::with_context(ctx.clone()).unwrap();
    let s = scoped(ctx, "assemble + solve", || {
        gpu.load(ens, &Limits::default()).unwrap();
        gpu.set_stops(&vec![1; ens.len()]).unwrap();
        gpu.run_kernel(Kernel::Assemble).unwrap();
        gpu.run_kernel(Kernel::Solve).unwrap();
        gpu.scratch().unwrap()
    });
    let f4 = |v: &[[T; 4]]| v.iter().map(|p| p.map(|c| c.f64())).collect();
    let f2 = |v: &[[T; 2]]| v.iter().map(|p| p.map(|c| c.f64())).collect();
    (f4(&s.diag), f2(&s.rhs), f2(&s.d))
}

// ---------------------------------------------------------------------------------------
// Whole runs against the reference engine

/// 1000 steps in f64. One step agrees to ~cond * J eps ~ 1e-12 (test above); the flow is
/// stable (normal perturbations decay, tangential ones are neutral), so differences grow
/// at most linearly: 1000 * 1e-12 = 1e-9.
#[test]
fn thousand_steps_f64_match_reference() {
    let Some(ctx) = context(true) else { return };
    let mut batch = Batch::new();
    batch.push(&Shape::paper_flower().sample(256)).unwrap();
    let random = random_batch(21, &mixed_nodes(2, 5));
    for c in random.iter() {
        batch.push(c).unwrap();
    }
    let ens = ensemble(batch.clone(), params_h2(&batch, 2e-4, 1000));
    let gpu = scoped(&ctx, "1000 steps", || {
        run(Backend::Gpu, Precision::F64, ens.clone())
    });
    let ens_copy = ens.clone();
    let cpu = run(Backend::Reference, Precision::F64, ens);
    let mut worst = 0.0f64;
    for i in 0..batch.len() {
        assert_eq!(gpu.states[i].status, cpu.states[i].status, "curve {i}");
        assert_eq!(gpu.states[i].step, cpu.states[i].step, "curve {i}");
        let e = max_rel_dev(gpu.batch.curve(i), cpu.batch.curve(i));
        worst = worst.max(e);
        assert!(
            e <= 1e-9,
            "curve {i} (J={}): {e:e} after 1000 steps",
            batch.nodes(i)
        );
    }
    assert_eq!(gpu.states[0].status, Status::Done);
    eprintln!(
        "1000 steps f64: worst GPU vs reference relative deviation {worst:.2e} (flower: {:.2e})",
        max_rel_dev(gpu.batch.curve(0), cpu.batch.curve(0))
    );
    // The unfused path (assemble, solve, update as three dispatches), same bound.
    let mut e = GpuEngine::<f64>::with_context(ctx.clone()).unwrap();
    e.sequence = Sequence::Unfused;
    let mut states = ens_copy.states.clone();
    let mut b = ens_copy.batch.clone();
    scoped(&ctx, "1000 unfused steps", || {
        e.load(&ens_copy, &Limits::default()).unwrap();
        e.advance(&vec![1000; b.len()], &mut states).unwrap();
        e.positions(&mut b).unwrap();
    });
    let mut worst = 0.0f64;
    for i in 0..b.len() {
        assert_eq!(states[i].status, cpu.states[i].status, "curve {i}");
        let e = max_rel_dev(b.curve(i), cpu.batch.curve(i));
        worst = worst.max(e);
        assert!(e <= 1e-9, "unfused curve {i}: {e:e}");
    }
    eprintln!("1000 steps f64, unfused kernels: worst relative deviation {worst:.2e}");
}

/// Plain f32 on the GPU (`--positions f32`) against f64 on the CPU, paper's flower at
/// h = 2^-8, tau = h^2, to T = 13/128 (6656 steps).
#[test]
fn f32_gpu_error_on_the_paper_flower_at_h_2_pow_minus_8() {
    let Some(ctx) = context(false) else { return };
    let n = 256;
    let h = 1.0 / n as f64;
    let mut batch = Batch::new();
    batch.push(&Shape::paper_flower().sample(n)).unwrap();
    let p = CurveParams::new(h * h, 13.0 / 128.0).unwrap();
    assert_eq!(p.steps, 6656);
    let one = ensemble(batch.clone(), vec![CurveParams { steps: 1, ..p }]);
    let full = ensemble(batch, vec![p]);
    let gm_input = full.clone();
    let (g1, gm) = scoped(&ctx, "f32 flower", || {
        (
            run_with(Backend::Gpu, Precision::F32, Positions::F32, one.clone()),
            run_with(Backend::Gpu, Precision::F32, Positions::F32, full.clone()),
        )
    });
    let c1 = run(Backend::Reference, Precision::F64, one);
    let cm = run(Backend::Reference, Precision::F64, full);
    let e1 = max_rel_dev(g1.batch.curve(0), c1.batch.curve(0));
    let em = max_rel_dev(gm.batch.curve(0), cm.batch.curve(0));
    // Discrete L2(I) norm (h sum |.|^2)^(1/2) of the deviation, the norm of the L2 column.
    let l2 = |a: &[[f64; 2]], b: &[[f64; 2]]| {
        (h * a
            .iter()
            .zip(b)
            .map(|(p, q)| (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2))
            .sum::<f64>())
        .sqrt()
    };
    let dev_l2 = l2(gm.batch.curve(0), cm.batch.curve(0));
    eprintln!(
        "f32 GPU vs f64 CPU, flower J=256: max node deviation {e1:.2e} after 1 step, {em:.2e} after 6656 steps; L2(I) {dev_l2:.2e}"
    );
    assert_eq!(gm.states[0].status, Status::Done);
    // One step: positions are rounded to f32 on upload (eps/2 ~ 6e-8 relative) and the
    // increment (~tau |kappa| ~ 3e-5) carries cond * eps relative error on top. Measured
    // on lavapipe: 1.0e-7. 4 eps = 4.8e-7 allows for the increment's own error.
    assert!(e1 <= 4.0 * f32::EPSILON as f64, "1 step: {e1:e}");
    // REGRESSION PIN, not a derived bound: no model of the 6656-step growth is derived
    // here (a worst-case eps_32 x cond x steps bound is orders of magnitude too loose to
    // catch anything). Measured how: this test's own `em`, printed above, on lavapipe
    // (Mesa 22.3.6, LLVM 15) with the fused f32 kernel at commit f619f1c.
    // 6656 steps: measured 3.95e-5 on lavapipe (PLATFORM.md's independent f32
    // implementation: 3.6e-5). The rounding of x + d each step (eps |x|) accumulates
    // along the curve, with the tangential conditioning ~1/h^2 making it grow faster than
    // the step count; another compiler's rounding sequence gives a different but similar
    // number. A factor 2 over the measurement allows that and still fails on a kernel
    // that loses a digit.
    const MEASURED: f64 = 3.95e-5;
    assert!(em <= 2.0 * MEASURED, "6656 steps: {em:e}");

    // The same with f64 positions and f32 arithmetic (GpuEngine<f32, [f64; 2]>).
    if !ctx.has_f64 {
        return;
    }
    let mut mixed = GpuEngine::<f32, [f64; 2]>::with_context(ctx.clone()).unwrap();
    let mm = scoped(&ctx, "f32 with f64 positions", || {
        run_engine(&mut mixed, gm_input)
    });
    let ex = max_rel_dev(mm.batch.curve(0), cm.batch.curve(0));
    let ex_l2 = l2(mm.batch.curve(0), cm.batch.curve(0));
    eprintln!(
        "f32 with f64 positions vs f64 CPU, flower J=256, 6656 steps: max node deviation {ex:.2e}; L2(I) {ex_l2:.2e}"
    );
    assert_eq!(mm.states[0].status, Status::Done);
    // REGRESSION PIN, not a derived bound (measured like MEASURED above: this test's `ex`,
    // lavapipe, commit f619f1c). Measured 1.58e-6 on lavapipe (25x below plain f32: the rounding of X + d to f32 is
    // gone; what is left is the f32 solve of each increment). Factor 2 as above.
    const MEASURED_MIXED: f64 = 1.58e-6;
    assert!(
        ex <= 2.0 * MEASURED_MIXED,
        "f64 positions, 6656 steps: {ex:e}"
    );
}

/// Loads `ens` into `engine`, runs every curve to its end and reads the polygons back.
fn run_engine(engine: &mut dyn Engine, mut ens: Ensemble) -> Ensemble {
    engine.load(&ens, &Limits::default()).unwrap();
    let stop: Vec<u64> = ens.params.iter().map(|p| p.steps).collect();
    engine.advance(&stop, &mut ens.states).unwrap();
    engine.positions(&mut ens.batch).unwrap();
    ens
}

// ---------------------------------------------------------------------------------------
// Failure isolation, large ragged batches, chunking

fn isolation_case(precision: Precision, ctx: &GpuContext) {
    let nodes = [12, 40, 7, 100, 33, 64];
    let clean = random_batch(31, &nodes);
    // Poison 1: a NaN node. Poison 2: an edge of 1e-7 of the mean edge (collapsed).
    let mut nan = Shape::paper_flower().sample(50);
    nan[17][1] = f64::NAN;
    let mut tiny = Shape::paper_ellipse().sample(30);
    tiny[5] = [tiny[4][0] + 1e-8, tiny[4][1]];
    // Not poison but a curve that ends early: a small circle that goes extinct after a
    // few dozen steps (R^2 = R0^2 - 2t falls below the threshold area 4 pi tau / pi).
    let small = Shape::Circle {
        radius: 0.02,
        centre: [3.0, 0.0],
    }
    .sample(16);
    let mut poisoned = Batch::new();
    for (k, c) in clean.iter().enumerate() {
        if k == 2 {
            poisoned.push_unchecked(&nan);
        }
        if k == 4 {
            poisoned.push_unchecked(&tiny);
        }
        poisoned.push(c).unwrap();
    }
    poisoned.push(&small).unwrap();
    let mut p_clean = params_h2(&clean, 1e-3, 200);
    p_clean[1].steps = 50; // a curve with an earlier end time
    let mut p_poisoned = p_clean.clone();
    p_poisoned.insert(
        2,
        CurveParams {
            tau: 1e-3,
            steps: 200,
            flow: bgn_ensemble::model::flow::Flow::Mcf,
        },
    );
    p_poisoned.insert(
        5,
        CurveParams {
            tau: 1e-3,
            steps: 200,
            flow: bgn_ensemble::model::flow::Flow::Mcf,
        },
    );
    p_poisoned.push(CurveParams {
        tau: 2e-6,
        steps: 200,
        flow: bgn_ensemble::model::flow::Flow::Mcf,
    });
    let a = scoped(ctx, "clean", || {
        run(Backend::Gpu, precision, ensemble(clean.clone(), p_clean))
    });
    let b = scoped(ctx, "poisoned", || {
        run(
            Backend::Gpu,
            precision,
            ensemble(poisoned.clone(), p_poisoned.clone()),
        )
    });
    // The reference engine storing positions as the GPU solver does (f64 or fixed point
    // in f32), so that both see the same polygons.
    let positions = default_positions(Backend::Gpu, precision).unwrap();
    let r = run_with(
        Backend::Reference,
        precision,
        positions,
        ensemble(poisoned, p_poisoned),
    );
    // The poisoned curves: same status and status step as the reference engine.
    for i in [2, 5] {
        assert_eq!(
            (b.states[i].status, b.states[i].status_step),
            (r.states[i].status, r.states[i].status_step),
            "{precision} poisoned curve {i}"
        );
        assert!(
            b.states[i].status.is_failure(),
            "{precision} curve {i}: {:?}",
            b.states[i].status
        );
    }
    let e = &b.states[8];
    assert_eq!(
        (e.status, e.status_step),
        (r.states[8].status, r.states[8].status_step)
    );
    assert_eq!(e.status, Status::Extinct);
    assert!(e.status_step > 10 && e.status_step < 200, "{e:?}");
    eprintln!(
        "{precision}: small circle -> extinct at step {}",
        e.status_step
    );
    eprintln!(
        "{precision}: NaN curve -> {} at step {}, tiny edge -> {} at step {}",
        b.states[2].status, b.states[2].status_step, b.states[5].status, b.states[5].status_step
    );
    // Everyone else: bit-identical to the batch without the poisoned curves.
    let map = [0, 1, 3, 4, 6, 7];
    for (k, &i) in map.iter().enumerate() {
        assert_eq!(
            a.batch.curve(k),
            b.batch.curve(i),
            "{precision} curve {k} positions"
        );
        assert_eq!(a.states[k], b.states[i], "{precision} curve {k} state");
    }
    assert_eq!(a.states[1].status, Status::Done);
    assert_eq!(a.states[1].step, 50);
}

#[test]
fn one_poisoned_curve_does_not_touch_the_others() {
    let Some(ctx) = context(false) else { return };
    isolation_case(Precision::F32, &ctx);
    if ctx.has_f64 {
        isolation_case(Precision::F64, &ctx);
    }
}

/// 10,000 curves, J from 3 to 24, each with its own tau and end time, f64 GPU against
/// the reference engine (bound as for the 1000-step test, scaled to <= 60 steps: 1e-10,
/// with the conditioning of small J being mild).
#[test]
fn ten_thousand_curve_ragged_batch() {
    let Some(ctx) = context(true) else { return };
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let nodes: Vec<usize> = (0..10_000)
        .map(|_| 3 + (rng.next_u64() % 22) as usize)
        .collect();
    let batch = random_batch(5, &nodes);
    let params: Vec<CurveParams> = (0..batch.len())
        .map(|_| CurveParams {
            tau: uniform(&mut rng, 1e-4, 2e-3),
            steps: 1 + rng.next_u64() % 60,
            flow: bgn_ensemble::model::flow::Flow::Mcf,
        })
        .collect();
    let ens = ensemble(batch, params.clone());
    let g = scoped(&ctx, "10k curves", || {
        run(Backend::Gpu, Precision::F64, ens.clone())
    });
    let c = run(Backend::Reference, Precision::F64, ens);
    let mut by_status = std::collections::BTreeMap::new();
    for i in 0..g.len() {
        assert_eq!(g.states[i].status, c.states[i].status, "curve {i}");
        assert_eq!(g.states[i].step, c.states[i].step, "curve {i}");
        *by_status.entry(g.states[i].status.label()).or_insert(0) += 1;
        let e = max_rel_dev(g.batch.curve(i), c.batch.curve(i));
        assert!(e <= 1e-10, "curve {i}: {e:e}");
    }
    eprintln!("10k curves: {by_status:?}");
}

/// Splitting a batch into chunks (forced small here) changes nothing, bit for bit, and
/// several advances with output times give the same result as one.
#[test]
fn chunked_and_resumed_runs_are_bit_identical() {
    let Some(ctx) = context(false) else { return };
    let batch = random_batch(8, &mixed_nodes(4, 6));
    let params = params_h2(&batch, 1e-3, 40);
    let ens = ensemble(batch.clone(), params);
    let limits = Limits::default();
    let go = |max_chunk: Option<usize>, stops: &[u64]| {
        let mut e = GpuEngine::<f32>::with_context(ctx.clone()).unwrap();
        if let Some(m) = max_chunk {
            e.max_chunk_nodes = m;
        }
        e.steps_per_submit = 7;
        let mut states = ens.states.clone();
        let mut b = batch.clone();
        scoped(&ctx, "chunked", || {
            e.load(&ens, &limits).unwrap();
            for &s in stops {
                e.advance(&vec![s; ens.len()], &mut states).unwrap();
            }
            e.positions(&mut b).unwrap();
        });
        (e.chunks(), states, b)
    };
    let (c1, s1, b1) = go(None, &[40]);
    let (c2, s2, b2) = go(Some(1100), &[3, 17, 40]);
    assert_eq!(c1, 1);
    assert!(c2 > 5, "{c2} chunks");
    assert_eq!(s1, s2);
    assert_eq!(b1, b2);
    assert!(
        s1.iter()
            .all(|s: &CurveState| s.status == Status::Done && s.step == 40)
    );
}

#[test]
fn validation_errors_are_caught_by_error_scopes() {
    let Some(ctx) = context(false) else { return };
    let scope = ErrorScope::push(&ctx.device);
    // A buffer with MAP_READ and STORAGE usage is invalid.
    let _ = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("invalid on purpose"),
        size: 16,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::STORAGE,
        mapped_at_creation: false,
    });
    let err = scope.pop("creating an invalid buffer").unwrap_err();
    assert!(
        err.to_string().contains("creating an invalid buffer"),
        "{err}"
    );
}

/// An error scope dropped without being popped (an early `?` return on the way to its
/// `pop`) must drop its two guards innermost first: wgpu 31 panics otherwise. After it,
/// a new scope still catches its own error.
#[test]
fn an_error_scope_dropped_unpopped_leaves_the_scopes_in_order() {
    let Some(ctx) = context(false) else { return };
    let invalid_buffer = || {
        // A buffer with MAP_READ and STORAGE usage is invalid.
        let _ = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("invalid on purpose"),
            size: 16,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::STORAGE,
            mapped_at_creation: false,
        });
    };
    let early_return = || -> Result<(), String> {
        let _scope = ErrorScope::push(&ctx.device);
        invalid_buffer();
        Err("gave up before popping".into())
    };
    assert!(early_return().is_err());
    let scope = ErrorScope::push(&ctx.device);
    invalid_buffer();
    let err = scope.pop("after a dropped scope").unwrap_err();
    assert!(err.to_string().contains("after a dropped scope"), "{err}");
}

#[test]
fn too_few_nodes_is_a_typed_error() {
    let Some(ctx) = context(false) else { return };
    let mut b = Batch::new();
    b.push(&Shape::paper_flower().sample(8)).unwrap();
    b.push_unchecked(&[[0.0, 0.0], [1.0, 0.0]]);
    let ens = Ensemble {
        states: b.iter().map(CurveState::initial).collect(),
        params: vec![
            CurveParams {
                tau: 1e-3,
                steps: 1,
                flow: bgn_ensemble::model::flow::Flow::Mcf,
            };
            2
        ],
        batch: b,
    };
    let mut e = GpuEngine::<f32>::with_context(ctx).unwrap();
    let err = e.load(&ens, &Limits::default()).unwrap_err();
    assert!(err.to_string().contains("curve 1"), "{err}");
}

/// Time per kernel on a large batch (a profile, not a test: `cargo test --test gpu --
/// --ignored --nocapture profile`). Sizes from BGN_PROFILE_B / BGN_PROFILE_J. Reports wall
/// time and the process's CPU time (lavapipe's threads included), which is the steadier
/// number on a shared machine.
#[test]
#[ignore]
fn profile_kernels() {
    let Some(ctx) = context(false) else { return };
    let env = |k: &str, d: usize| {
        std::env::var(k)
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(d)
    };
    let (b, j) = (env("BGN_PROFILE_B", 4096), env("BGN_PROFILE_J", 256));
    let batch = random_batch(1, &vec![j; b]);
    let ens = ensemble(batch.clone(), params_h2(&batch, 1e-6, 1_000_000));
    let wait = || {
        ctx.device
            .poll(wgpu::PollType::wait_indefinitely())
            .unwrap()
    };
    for precision in [Precision::F32, Precision::F64] {
        let mut gpu: Box<dyn ProfiledEngine> = match precision {
            Precision::F32 => Box::new(GpuEngine::<f32>::with_context(ctx.clone()).unwrap()),
            Precision::F64 => Box::new(GpuEngine::<f64>::with_context(ctx.clone()).unwrap()),
        };
        gpu.prepare(&ens);
        let reps = 20;
        let (mut total, mut total_cpu) = (0.0, 0.0);
        for k in Kernel::ALL {
            gpu.kernel(k); // warm-up (lavapipe compiles at first dispatch)
            wait();
            let t = std::time::Instant::now();
            let c0 = cpu_seconds();
            for _ in 0..reps {
                gpu.kernel(k);
            }
            wait();
            let s = t.elapsed().as_secs_f64() / reps as f64;
            let c = (cpu_seconds() - c0) / reps as f64;
            if k != Kernel::Step {
                total += s;
                total_cpu += c;
            }
            eprintln!(
                "{precision} B={b} J={j} {:>8}: {:6.2} ms wall, {:6.2} ms CPU; {:.1} M node/s wall",
                k.name(),
                s * 1e3,
                c * 1e3,
                (b * j) as f64 / s / 1e6
            );
        }
        eprintln!(
            "{precision} B={b} J={j} unfused: {:.1} M node-steps/s wall, {:.1} M per CPU-second",
            (b * j) as f64 / total / 1e6,
            (b * j) as f64 / total_cpu / 1e6
        );
    }
}

/// User + system CPU time of this process (all threads), from /proc/self/stat (ticks of
/// 10 ms).
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = stat.rsplit(')').next().unwrap_or("");
    let fields: Vec<&str> = after.split_whitespace().collect();
    let tick = |i: usize| {
        fields
            .get(i)
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(0.0)
    };
    (tick(11) + tick(12)) / 100.0
}

trait ProfiledEngine {
    fn prepare(&mut self, ens: &Ensemble);
    fn kernel(&mut self, k: Kernel);
}

impl<T: Real> ProfiledEngine for GpuEngine<T> {
    fn prepare(&mut self, ens: &Ensemble) {
        self.load(ens, &Limits::default()).unwrap();
        self.set_stops(&vec![1_000_000; ens.len()]).unwrap();
    }
    fn kernel(&mut self, k: Kernel) {
        self.run_kernel(k).unwrap();
    }
}

/// How much plain f32 moves the paper's L2 error column (a measurement, not a test:
/// `cargo test --test gpu -- --ignored --nocapture f32_effect`). The exact flow is not
/// available here, so the f64 solution at h/2 stands in for it: the L2(I) distance of the
/// piecewise-linear X_h to X_{h/2} is 3/4 of the L2 error of X_h (rate 2), and the f32
/// change of that distance estimates the f32 change of the L2 column to about 30%.
#[test]
#[ignore]
fn f32_effect_on_the_l2_column() {
    let Some(ctx) = context(true) else { return };
    let t_end = 13.0 / 128.0;
    let flower = |n: usize, precision: Precision, backend: Backend| {
        let h = 1.0 / n as f64;
        let mut b = Batch::new();
        b.push(&Shape::paper_flower().sample(n)).unwrap();
        let ens = Ensemble::uniform(b, h * h, t_end).unwrap();
        run(backend, precision, ens).batch.curve(0).to_vec()
    };
    // L2(I) distance of two piecewise-linear curves, coarse (n nodes) against fine (2n):
    // the coarse one is linear on each fine interval, so the integral of |e|^2 over an
    // interval of length k is exact: k/3 (|e_a|^2 + e_a . e_b + |e_b|^2).
    let dist = |coarse: &[[f64; 2]], fine: &[[f64; 2]]| {
        let n = coarse.len();
        let at = |i: usize| {
            let (a, b) = (coarse[(i / 2) % n], coarse[(i / 2 + 1) % n]);
            if i.is_multiple_of(2) {
                a
            } else {
                [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0]
            }
        };
        let k = 1.0 / (2 * n) as f64;
        let e = |i: usize| {
            let (p, q) = (at(i), fine[i % (2 * n)]);
            [p[0] - q[0], p[1] - q[1]]
        };
        let mut s = 0.0;
        for i in 0..2 * n {
            let (a, b) = (e(i), e(i + 1));
            s += k / 3.0
                * (a[0] * a[0]
                    + a[1] * a[1]
                    + a[0] * b[0]
                    + a[1] * b[1]
                    + b[0] * b[0]
                    + b[1] * b[1]);
        }
        s.sqrt()
    };
    for n in [64usize, 128, 256] {
        let fine = flower(2 * n, Precision::F64, Backend::Reference);
        let x64 = flower(n, Precision::F64, Backend::Reference);
        let x32 = flower(n, Precision::F32, Backend::Gpu);
        let (d64, d32) = (dist(&x64, &fine), dist(&x32, &fine));
        let h = 1.0 / n as f64;
        let mut b = Batch::new();
        b.push(&Shape::paper_flower().sample(n)).unwrap();
        let ens = Ensemble::uniform(b, h * h, t_end).unwrap();
        let mut mixed = GpuEngine::<f32, [f64; 2]>::with_context(ctx.clone()).unwrap();
        let xm = run_engine(&mut mixed, ens).batch.curve(0).to_vec();
        let dm = dist(&xm, &fine);
        eprintln!(
            "h = 1/{n}: L2 error estimate {:.4e} (f64), {:.4e} (f32 GPU), {:.4e} (f32 GPU, f64 positions): \
             relative change {:+.2e} (f32), {:+.2e} (f64 positions)",
            4.0 / 3.0 * d64,
            4.0 / 3.0 * d32,
            4.0 / 3.0 * dm,
            (d32 - d64) / d64,
            (dm - d64) / d64
        );
    }
}

// ---------------------------------------------------------------------------------------
// Error messages of the context, checked in a child process (the shared context of this
// process is already made; the backend is chosen by WGPU_BACKEND at creation).

fn child(test: &str, backend: &str) -> String {
    let exe = std::env::current_exe().unwrap();
    let out = std::process::Command::new(exe)
        .args([
            "--ignored",
            "--exact",
            test,
            "--nocapture",
            "--test-threads=1",
        ])
        .env("WGPU_BACKEND", backend)
        .env_remove("WGPU_ADAPTER_NAME")
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "child {test} failed:\n{text}");
    text
}

/// No adapter at all (Metal does not exist on Linux): the error says how to get one.
#[cfg(target_os = "linux")]
#[test]
fn no_adapter_error_says_how_to_get_one() {
    let text = child("child_no_adapter", "metal");
    assert!(text.contains("CHILD_OK"), "{text}");
}

#[test]
#[ignore]
fn child_no_adapter() {
    let err = GpuContext::from_env()
        .err()
        .expect("no Metal adapter on Linux");
    let msg = err.to_string();
    assert!(
        msg.contains("mesa-vulkan-drivers") && msg.contains("--backend cpu"),
        "{msg}"
    );
    println!("CHILD_OK {msg}");
}

/// f64 on an adapter without SHADER_F64 (lavapipe through GL has none): the error names
/// the adapter. Where GL finds no adapter, or one with f64, there is nothing to check
/// and the test says so.
#[test]
fn f64_without_shader_f64_names_the_adapter() {
    if context(false).is_none() {
        return;
    }
    let text = child("child_f64_missing", "gl");
    assert!(text.contains("CHILD_"), "{text}");
    for line in text.lines().filter(|l| l.contains("CHILD_")) {
        eprintln!("{line}");
    }
}

#[test]
#[ignore]
fn child_f64_missing() {
    match GpuContext::from_env() {
        Err(e) => println!("CHILD_NOTHING_TO_CHECK no GL adapter: {e}"),
        Ok(ctx) if ctx.has_f64 => {
            println!(
                "CHILD_NOTHING_TO_CHECK GL adapter {} has f64",
                ctx.adapter_name()
            )
        }
        Ok(ctx) => {
            let name = ctx.info.name.clone();
            let err = GpuEngine::<f64>::with_context(Arc::new(ctx))
                .err()
                .expect("f64 without SHADER_F64 must fail");
            let msg = err.to_string();
            assert!(msg.contains(&name) && msg.contains("f64"), "{msg}");
            println!("CHILD_OK {msg}");
        }
    }
}

/// A compute-only run prints nothing on stderr about the window system: Mesa's
/// device-select layer would print `error: XDG_RUNTIME_DIR is invalid or not set` twice per
/// Vulkan instance without a runtime directory (the context switches the layer off then).
/// The child runs without `XDG_RUNTIME_DIR` and without the layer's own settings.
#[test]
fn no_window_system_noise_on_stderr() {
    if context(false).is_none() {
        return;
    }
    let exe = std::env::current_exe().unwrap();
    let out = std::process::Command::new(exe)
        .args([
            "--ignored",
            "--exact",
            "child_small_run",
            "--nocapture",
            "--test-threads=1",
        ])
        .env_remove("XDG_RUNTIME_DIR")
        .env_remove("NODEVICE_SELECT")
        .env_remove("MESA_VK_DEVICE_SELECT")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "child failed:\n{stdout}{stderr}");
    assert!(stdout.contains("CHILD_OK"), "{stdout}{stderr}");
    assert!(
        !stderr.contains("XDG_RUNTIME_DIR") && !stderr.lines().any(|l| l.starts_with("error:")),
        "stderr of a compute-only run:\n{stderr}"
    );
}

#[test]
#[ignore]
fn child_small_run() {
    let mut batch = Batch::new();
    batch.push(&Shape::paper_flower().sample(32)).unwrap();
    let ens = Ensemble::uniform(batch, 1.0 / 1024.0, 0.01).unwrap();
    let ens = run(Backend::Gpu, Precision::F32, ens);
    assert_eq!(ens.states[0].status, Status::Done);
    println!("CHILD_OK");
}

/// `BGN_GPU_NODE_STORAGE` chooses the node storage of the step kernels; a value that is
/// neither `buffers` nor `textures` is an error that quotes it; f64 arithmetic has
/// buffers whatever is asked. Each value in a child process (the variable is read when an
/// engine is made, and the environment is the process's).
#[test]
fn node_storage_follows_the_environment() {
    let Some(ctx) = context(false) else { return };
    let exe = std::env::current_exe().unwrap();
    let mut values = vec!["bogus", "buffers"];
    if ctx.has_node_textures {
        values.push("textures");
    }
    for value in values {
        let out = std::process::Command::new(&exe)
            .args([
                "--ignored",
                "--exact",
                "child_node_storage",
                "--nocapture",
                "--test-threads=1",
            ])
            .env("BGN_GPU_NODE_STORAGE", value)
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            out.status.success(),
            "{value}: child failed:\n{stdout}{stderr}"
        );
        assert!(stdout.contains("CHILD_OK"), "{value}: {stdout}{stderr}");
    }
}

#[test]
#[ignore]
fn child_node_storage() {
    let value = std::env::var("BGN_GPU_NODE_STORAGE").unwrap();
    let f32_engine = GpuEngine::<f32>::new();
    match value.as_str() {
        "bogus" => {
            let e = f32_engine
                .err()
                .expect("a bogus node storage is an error")
                .to_string();
            assert!(
                e.contains("BGN_GPU_NODE_STORAGE=bogus: expected `buffers` or `textures`"),
                "{e}"
            );
        }
        "buffers" | "textures" => {
            let engine = f32_engine.unwrap();
            assert_eq!(engine.node_storage().name(), value);
            assert_eq!(
                engine.device().ends_with(", node textures"),
                value == "textures"
            );
            if GpuContext::shared().unwrap().has_f64 {
                let f64_engine = GpuEngine::<f64>::new().unwrap();
                assert_eq!(f64_engine.node_storage(), NodeStorage::Buffers);
            }
        }
        other => panic!("unexpected value {other}"),
    }
    println!("CHILD_OK");
}

// ---------------------------------------------------------------------------------------
// f32 arithmetic with f64 positions through the Solver API

/// f64 and fixed-point positions are the fix for plain f32's accuracy, and `Solver::new`
/// on the GPU in f32 picks one of them: on the paper's flower at J = 256 to T = 13/128
/// (6656 steps, the paper's finest level) each must sit much closer to the f64 reference
/// than plain f32 does. The fast CPU backend refuses the combination with a clear error
/// instead of silently running something else.
#[test]
fn accurate_positions_through_the_solver_beat_plain_f32() {
    let err = Solver::with_positions(Backend::Cpu, Precision::F32, Positions::F64)
        .err()
        .expect("the fast CPU backend has no f64-position variant");
    assert!(err.to_string().contains("gpu and reference"), "{err}");
    let Some(ctx) = context(true) else { return };
    assert_eq!(
        Solver::new(Backend::Gpu, Precision::F32)
            .unwrap()
            .positions(),
        accurate_f32_positions(ctx.has_f64)
    );
    let n = 256;
    let mut batch = Batch::new();
    batch.push(&Shape::paper_flower().sample(n)).unwrap();
    let h = 1.0 / n as f64;
    let ens0 = Ensemble::uniform(batch, h * h, 13.0 / 128.0).unwrap();
    let reference = run(Backend::Reference, Precision::F64, ens0.clone());
    let plain = run_with(Backend::Gpu, Precision::F32, Positions::F32, ens0.clone());
    let mixed = run_with(Backend::Gpu, Precision::F32, Positions::F64, ens0.clone());
    let fixed = run_with(Backend::Gpu, Precision::F32, Positions::Fixed, ens0);
    for e in [&plain, &mixed, &fixed] {
        assert_eq!(e.states[0].status, Status::Done);
        assert_eq!(e.states[0].step, reference.states[0].step);
    }
    let dev = |e: &Ensemble| max_rel_dev(e.batch.curve(0), reference.batch.curve(0));
    let (dp, dm, df) = (dev(&plain), dev(&mixed), dev(&fixed));
    println!(
        "flower J=256 after 6656 steps: plain f32 {dp:.3e}, f64 positions {dm:.3e}, fixed {df:.3e}"
    );
    // Plain f32 rounds X += d to eps_32 |X| every step, and the tangential conditioning
    // (~1/h^2) lets those errors grow faster than the step count (PLATFORM.md: 3.6e-5 at
    // J = 256). With f64 positions only the f32 error of the increment remains, ~|d|/|X|
    // ~ tau kappa smaller per step; fixed point rounds X += d to 2^-40 ~ 9e-13, far
    // below that. Measured here: plain 3.9e-5, f64 positions 1.6e-6 (25x; at J = 128 it
    // is only 2.9x, 2.0e-6 vs 6.8e-7, as the conditioning is milder).
    // REGRESSION PIN, not a derived bound: the factor 8 (under the measured 25x) and the
    // 1e-5 floor come from these lavapipe measurements (the `println!` above, commit
    // f619f1c), not from a model. Require a factor 8, and the plain f32 deviation to be
    // of the expected size.
    assert!(
        dp > 1e-5,
        "plain f32 deviation {dp:e} is not the expected ~4e-5"
    );
    for (what, d) in [("f64 positions", dm), ("fixed-point positions", df)] {
        assert!(
            d * 8.0 < dp,
            "{what} {d:e} not much better than plain f32 {dp:e}"
        );
    }
    // Fixed point and f64 positions both leave only the f32 increment's error: the two
    // runs' deviations are of the same size (they round differently, so not equal).
    // REGRESSION PIN, not a derived bound: measured 1.25e-6 (f64) and 9.1e-7 (fixed) on
    // lavapipe with the two-pass step (this test's `println!`, commit 507f1e7); the
    // factor 4 allows another compiler's rounding sequence.
    assert!(
        df <= 4.0 * dm && dm <= 4.0 * df,
        "fixed {df:e} vs f64 positions {dm:e}"
    );
}

/// The done-when of accurate f32 (issue: "GPU f32 default vs CPU f64"): random stars at
/// J = 192, tau = h^2, to t = 0.1 (3687 steps). The area of every curve on the GPU in f32
/// with f64 and with fixed-point positions differs from the f64 reference's by at most
/// 5% of that curve's area-law error `A - (A_0 - 2 pi t)` (the method's own error,
/// ~3e-5 here) for 95% of the curves. Why that holds: with exact (or f64) positions and
/// sums, what is left is the f32 solve of each increment (its normal part moves the area
/// by ~eps_32 |d| L per step, ~1e-10 over the run) and the f32 rounding of the reported
/// area (eps_32 A ~ 3e-7, 1% of the area-law error). Plain f32 misses it by ~70x
/// (measured 3.7x the area-law error at the 95th percentile): checked too, so the test
/// sees the difference it is about.
#[test]
fn accurate_f32_area_is_within_5_percent_of_the_area_law_error() {
    let Some(_ctx) = context(false) else { return };
    let n = 192;
    let mut batch = Batch::new();
    for seed in 0..16 {
        let star = Shape::Star {
            seed,
            modes: 6,
            amplitude: 0.2,
        };
        batch.push(&star.sample(n)).unwrap();
    }
    let ens0 = Ensemble::uniform(batch, 1.0 / (n * n) as f64, 0.1).unwrap();
    let reference = run(Backend::Cpu, Precision::F64, ens0.clone());
    let law = |e: &Ensemble, i: usize| {
        let t = e.states[i].step as f64 * e.params[i].tau;
        e.states[i].area - (e.states[i].area0 - 2.0 * std::f64::consts::PI * t)
    };
    let p95 = |e: &Ensemble| {
        let mut q: Vec<f64> = (0..e.len())
            .map(|i| (e.states[i].area - reference.states[i].area).abs() / law(&reference, i).abs())
            .collect();
        q.sort_by(f64::total_cmp);
        q[(0.95 * q.len() as f64).ceil() as usize - 1]
    };
    for i in 0..reference.len() {
        assert_eq!(reference.states[i].status, Status::Done, "curve {i}");
        assert!(
            law(&reference, i).abs() > 1e-6,
            "curve {i}: area-law error too small to test against"
        );
    }
    let mut ratios = Vec::new();
    for positions in [Positions::F64, Positions::Fixed, Positions::F32] {
        let e = run_with(Backend::Gpu, Precision::F32, positions, ens0.clone());
        ratios.push((positions, p95(&e)));
    }
    println!("95th percentile of |area - f64 area| / |area-law error|: {ratios:?}");
    for &(positions, r) in &ratios {
        match positions {
            Positions::F32 => assert!(r > 0.05, "plain f32 {r}: the test no longer sees rounding"),
            _ => assert!(r <= 0.05, "{positions} positions: {r} > 5%"),
        }
    }
}

/// On the only adapter of CI (lavapipe, a software renderer) the default backend is the
/// CPU, with a reason that names the adapter and says how to force the GPU.
#[test]
fn default_backend_on_a_software_adapter_is_the_cpu() {
    let Some(ctx) = context(false) else { return };
    let (b, why) = bgn_ensemble::backend::default_backend();
    println!("default backend: {b} ({why})");
    if bgn_ensemble::backend::gpu::context::is_software(&ctx.info) {
        assert_eq!(b, Backend::Cpu, "{why}");
        assert!(
            why.contains(&ctx.info.name) && why.contains("--backend gpu"),
            "{why}"
        );
    } else {
        assert_eq!(b, Backend::Gpu, "{why}");
    }
}

/// `cond_2` of the system one step of `flow` solves for the polygon `x` (dense, by its
/// singular values): the BGN matrix `M` of SPEC §2 for the forced flow, the bordered
/// `[[M, -w], [w^T, 0]]` whose solution is `(d, kbar)` for the area-preserving flow, the
/// 3x3-block matrix for curve diffusion.
fn flow_condition(flow: Flow, x: &[[f64; 2]], tau: f64) -> f64 {
    let n = x.len();
    let m = match flow.kind() {
        FlowKind::CurveDiffusion => {
            let mut nodes = vec![diffusion::assemble_edges([1.0, 0.0], [0.0, 1.0], tau); n];
            diffusion::assemble(x, tau, &mut nodes);
            let mut m = nalgebra::DMatrix::zeros(3 * n, 3 * n);
            for col in 0..3 * n {
                let mut v = vec![[0.0; 3]; n];
                v[col / 3][col % 3] = 1.0;
                for (j, r) in diffusion::matvec(&nodes, tau, &v).iter().enumerate() {
                    for i in 0..3 {
                        m[(3 * j + i, col)] = r[i];
                    }
                }
            }
            m
        }
        kind => {
            let (mut diag, mut rhs) = (vec![[0.0; 4]; n], vec![[0.0; 2]; n]);
            assemble::assemble(x, tau, &mut diag, &mut rhs);
            let border = kind == FlowKind::AreaPreserving;
            let size = 2 * n + usize::from(border);
            let mut m = nalgebra::DMatrix::zeros(size, size);
            for col in 0..2 * n {
                let mut v = vec![[0.0; 2]; n];
                v[col / 2][col % 2] = 1.0;
                for (j, r) in solve::matvec(&diag, &v).iter().enumerate() {
                    m[(2 * j, col)] = r[0];
                    m[(2 * j + 1, col)] = r[1];
                }
            }
            if border {
                let mut w = vec![[0.0; 2]; n];
                assemble::nodal_normals(x, &mut w);
                for (j, wj) in w.iter().enumerate() {
                    for i in 0..2 {
                        m[(2 * j + i, 2 * n)] = -wj[i];
                        m[(2 * n, 2 * j + i)] = wj[i];
                    }
                }
            }
            m
        }
    };
    let sv = m.singular_values();
    sv.max() / sv.min()
}

/// The kernels of the other flows (SPEC §7: `assemble_forced`, `step_forced`, `conserve`,
/// `diffusion`) against their CPU ports: one step of each flow's dispatches
/// (`Sequence::dispatches_for`) played on the GPU and on the CPU player (`HostBatch`), f64,
/// on random polygons of 3 to 64 nodes and one with a zero edge.
///
/// Tolerance: both sides are backward-stable eliminations of the same system (assembled by
/// the same formulas, within a few eps), so each increment is within `cond * c * eps` of
/// the exact one with a modest `c`: the relative difference of the increments `d = X' - X`
/// must stay below `1e3 cond eps` (the criterion of tests/flows.rs's dense-solve check),
/// with `cond` the dense condition number of the system the step solves
/// ([`flow_condition`]), plus the rounding of `X + d` on each side (`2 eps |X|`). The
/// diagnostics are sums over the new polygon (area, length, edges) or the curvature the
/// step recovers: relative `1e-12` plus that bound. States are equal, and the zero-edge
/// curve fails as `singular` on both without touching its nodes.
#[test]
fn flow_kernels_played_on_gpu_and_cpu_agree() {
    let Some(ctx) = context(true) else { return };
    let eps = f64::EPSILON;
    let cases = [
        (Flow::Forced { forcing: 1.5 }, Sequence::Unfused),
        (Flow::Forced { forcing: -0.7 }, Sequence::Fused),
        (Flow::AreaPreserving, Sequence::Fused),
        (Flow::CurveDiffusion, Sequence::Fused),
    ];
    for (flow, seq) in cases {
        let mut batch = random_batch(17, &[3, 4, 5, 16, 31, 64]);
        batch.push_unchecked(&[[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 1.0]]);
        let degenerate = batch.len() - 1;
        let params: Vec<CurveParams> = params_h2(&batch, 1e-3, 3)
            .into_iter()
            .map(|p| p.with_flow(flow))
            .collect();
        let ens = ensemble(batch.clone(), params.clone());
        let stop = vec![1; ens.len()];
        let mut gpu = GpuEngine::<f64>::with_context(ctx.clone()).unwrap();
        let mut host = HostBatch::<f64>::new(&ens, &Limits::default()).unwrap();
        scoped(&ctx, "load", || {
            gpu.load(&ens, &Limits::default()).unwrap();
            gpu.set_stops(&stop).unwrap();
        });
        let kernels: Vec<Kernel> = seq.kernels_for(flow.kind()).collect();
        for &k in &kernels {
            scoped(&ctx, k.name(), || gpu.run_kernel(k).unwrap());
            host.run_kernel(k, &stop);
        }
        let g = gpu.scratch().unwrap();
        let mut states = ens.states.clone();
        gpu.read_states(&mut states).unwrap();
        let what = format!("{flow} {kernels:?}");
        for i in 0..batch.len() {
            let (s, h) = (&states[i], &host.states[i]);
            assert_eq!((s.step, s.status), (h.step, h.status), "{what} curve {i}");
            let r = host.range(i);
            let x0 = batch.curve(i);
            if i == degenerate {
                assert_eq!(s.status, Status::Singular, "{what}: the zero edge");
                assert_eq!(&g.x[r], x0, "{what}: a failed curve keeps its nodes");
                continue;
            }
            assert_eq!(s.status, Status::Running, "{what} curve {i}");
            let cond = flow_condition(flow, x0, params[i].tau);
            let bound = 1e3 * cond * eps;
            let dg = sub(&g.x[r.clone()], x0);
            let dh = sub(&host.x[r.clone()], x0);
            let rel = norm(&sub(&dg, &dh)) / norm(&dh);
            let allowed = bound + 2.0 * eps * norm(x0) / norm(&dh);
            assert!(
                rel <= allowed,
                "{what} curve {i} (J = {}): d {rel:e} > {allowed:e} (cond {cond:e})",
                x0.len()
            );
            assert_diagnostics_close(s, h, 1e-12 + allowed, &format!("{what} curve {i}"));
            if trace() {
                println!(
                    "{what} curve {i}: J {} cond {cond:.2e} d rel {rel:.2e}",
                    x0.len()
                );
            }
        }
    }
}

/// A sweep of all four flows in one batch on the GPU (`FlowGroups`: one engine per flow
/// kind) against the reference engine, f64, 40 steps: the same statuses and steps, and
/// every polygon within `steps * 1e3 cond eps` of the reference (the one-step bound of
/// [`flow_kernels_played_on_gpu_and_cpu_agree`] per step; the flows are stable, so a
/// difference is not amplified beyond that), with cond at the start.
#[test]
fn mixed_flows_on_gpu_agree_with_the_reference() {
    let Some(_ctx) = context(true) else { return };
    let shapes = [
        Shape::Ellipse { a: 1.3, b: 0.8 },
        Shape::Flower {
            radius: 1.0,
            amplitude: 0.2,
            petals: 5,
        },
    ];
    let flows = [
        Flow::Mcf,
        Flow::Forced { forcing: 1.0 },
        Flow::AreaPreserving,
        Flow::CurveDiffusion,
    ];
    let mut batch = Batch::new();
    let mut params = Vec::new();
    let steps = 40;
    for (k, flow) in flows.iter().cycle().take(12).enumerate() {
        let nodes = [48, 64, 96][k % 3];
        batch.push(&shapes[k % 2].sample(nodes)).unwrap();
        let tau = 0.25 * (std::f64::consts::TAU / nodes as f64).powi(2);
        params.push(
            CurveParams::new(tau, steps as f64 * tau)
                .unwrap()
                .with_flow(*flow),
        );
    }
    let mut on_gpu = ensemble(batch.clone(), params.clone());
    let mut reference = on_gpu.clone();
    Solver::new(Backend::Gpu, Precision::F64)
        .unwrap()
        .run(&mut on_gpu, &RunConfig::default())
        .unwrap();
    Solver::new(Backend::Reference, Precision::F64)
        .unwrap()
        .run(&mut reference, &RunConfig::default())
        .unwrap();
    for i in 0..batch.len() {
        let (g, r) = (&on_gpu.states[i], &reference.states[i]);
        let flow = params[i].flow;
        assert_eq!((g.step, g.status), (r.step, r.status), "curve {i} ({flow})");
        assert_eq!(g.status, Status::Done, "curve {i} ({flow})");
        let x0 = batch.curve(i);
        let cond = flow_condition(flow, x0, params[i].tau);
        let moved = norm(&sub(reference.batch.curve(i), x0));
        let bound =
            steps as f64 * (1e3 * cond * f64::EPSILON * moved + 2.0 * f64::EPSILON * norm(x0));
        let diff = norm(&sub(on_gpu.batch.curve(i), reference.batch.curve(i)));
        assert!(diff <= bound, "curve {i} ({flow}): {diff:e} > {bound:e}");
    }
}
