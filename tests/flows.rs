//! The flows beyond mean curvature flow (SPEC §7) against mathematics, on every backend
//! (the GPU's f64 kernels included): forced curve shortening (a circle follows `R' = F - 1/R`), area-preserving
//! curve shortening and curve diffusion (linearised decay rates of a mode-3 perturbation
//! of the unit circle, area drift `O(tau)`, length decrease), and the 3x3-block solve of
//! curve diffusion against a dense LU solve.
//!
//! `FLOWS_TRACE=1` prints every measured number.

use bgn_ensemble::kernels::diffusion::{self, Node};
use bgn_ensemble::kernels::scheme::Workspace;
use bgn_ensemble::kernels::sequence::{FlowScratch, Sequence};
use bgn_ensemble::kernels::solve::{self, SolveFailure};
use bgn_ensemble::model::flow::Flow;
use bgn_ensemble::model::state::CurveState;
use bgn_ensemble::{Backend, Batch, CurveParams, Ensemble, Precision, RunConfig, Shape, Solver};
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{Rng, SeedableRng};
use std::f64::consts::{PI, TAU};

fn trace() -> bool {
    std::env::var_os("FLOWS_TRACE").is_some()
}

/// Every backend: the reference, the fast CPU one and the GPU (f64 kernels; lavapipe in
/// CI). Without an adapter with f64 the GPU is left out with a message, except under
/// `CI=true`, where that fails the test.
fn backends() -> Vec<Backend> {
    let ci = std::env::var("CI").is_ok_and(|v| v == "true" || v == "1");
    let mut v = vec![Backend::Reference, Backend::Cpu];
    match bgn_ensemble::backend::gpu::GpuContext::shared() {
        Ok(ctx) if ctx.has_f64 => v.push(Backend::Gpu),
        Ok(ctx) => {
            assert!(!ci, "CI: adapter {} has no SHADER_F64", ctx.adapter_name());
            eprintln!(
                "SKIPPED gpu: adapter {} has no SHADER_F64",
                ctx.adapter_name()
            );
        }
        Err(e) => {
            assert!(!ci, "CI: no GPU adapter: {e}");
            eprintln!("SKIPPED gpu: no GPU adapter: {e}");
        }
    }
    v
}

/// Runs one curve of `flow` to `t_end` on `backend` in f64: its final polygon, state and
/// the time it reached.
fn run(
    backend: Backend,
    polygon: &[[f64; 2]],
    tau: f64,
    t_end: f64,
    flow: Flow,
) -> (Vec<[f64; 2]>, CurveState, f64) {
    let mut batch = Batch::new();
    batch.push(polygon).unwrap();
    let p = CurveParams::new(tau, t_end).unwrap().with_flow(flow);
    let mut ens = Ensemble::new(batch, vec![p]).unwrap();
    Solver::new(backend, Precision::F64)
        .unwrap()
        .run(&mut ens, &RunConfig::default())
        .unwrap();
    let state = ens.states[0];
    (ens.batch.curve(0).to_vec(), state, state.t(&p))
}

/// `h^2` of a J-gon on the unit circle (`h = 2 pi / J`).
fn h2(nodes: usize) -> f64 {
    let h = TAU / nodes as f64;
    h * h
}

/// Mean radius and the amplitude of mode `k` of a star-shaped polygon about the origin:
/// `r(theta)` integrated by the trapezoidal rule over its nodes' angles,
/// `c_0 = (1/2pi) int r`, `|(a_k, b_k)|` with `a_k = (1/pi) int r cos k theta`.
fn modes(p: &[[f64; 2]], k: f64) -> (f64, f64) {
    let n = p.len();
    let polar: Vec<(f64, f64)> = p
        .iter()
        .map(|q| (q[1].atan2(q[0]), q[0].hypot(q[1])))
        .collect();
    let (mut c0, mut a, mut b) = (0.0, 0.0, 0.0);
    for j in 0..n {
        let (t0, r0) = polar[j];
        let (mut t1, r1) = polar[(j + 1) % n];
        if t1 < t0 {
            t1 += TAU;
        }
        let dt = 0.5 * (t1 - t0);
        c0 += dt * (r0 + r1);
        a += dt * (r0 * (k * t0).cos() + r1 * (k * t1).cos());
        b += dt * (r0 * (k * t0).sin() + r1 * (k * t1).sin());
    }
    (c0 / TAU, a.hypot(b) / PI)
}

/// `r = 1 + A cos 3 theta` with `A = 1e-3`, sampled at `nodes` nodes.
fn mode3(nodes: usize) -> Vec<[f64; 2]> {
    Shape::Flower {
        radius: 1.0,
        amplitude: 1e-3,
        petals: 3,
    }
    .sample(nodes)
}

/// The measured decay rate of mode 3 of `r = 1 + 1e-3 cos 3 theta` under `flow` to about
/// `t_end`, and the change of the mean radius.
fn mode3_rate(backend: Backend, flow: Flow, t_end: f64) -> (f64, f64) {
    let nodes = 256;
    let x0 = mode3(nodes);
    let (x, state, t) = run(backend, &x0, h2(nodes) / 4.0, t_end, flow);
    assert_eq!(
        state.status,
        bgn_ensemble::Status::Done,
        "{flow} on {backend}"
    );
    let (r0, a0) = modes(&x0, 3.0);
    let (r1, a1) = modes(&x, 3.0);
    ((a0 / a1).ln() / t, r1 - r0)
}

/// Area-preserving flow: linearised about the unit circle mode `k` decays like
/// `exp(-(k^2 - 1) t)`, 8 for k = 3, and the radius stays 1 (SPEC §7). The issue asks for 2%
/// at J = 256, tau = h^2/4. The scheme's own errors are far smaller: the time error of the
/// implicit step in the rate is `ln(1 + 8 tau) / tau - 8 ~ -32 tau = -0.5%`... of 1e-4
/// tau-units, the spatial one `O(k^2 h^2)`, the nonlinear one `O(A) = 0.1%`.
#[test]
fn area_preserving_mode_3_decays_at_rate_8_and_the_radius_stays() {
    for backend in backends() {
        let (rate, dr) = mode3_rate(backend, Flow::AreaPreserving, 0.1);
        if trace() {
            println!("area_preserving {backend}: rate {rate:.5} (8), mean radius change {dr:.3e}");
        }
        assert!((rate / 8.0 - 1.0).abs() < 0.02, "{backend}: rate {rate}");
        // The area is kept to O(tau) per unit time with a constant of order |d|^2/tau^2
        // ~ (A k^2)^2: far below 1e-6 here; the mean radius follows it.
        assert!(dr.abs() < 1e-6, "{backend}: mean radius moved by {dr}");
    }
}

/// Curve diffusion: mode `k` decays like `exp(-k^2 (k^2 - 1) t)`, 72 for k = 3 (SPEC §7),
/// within the 2% at J = 256, tau = h^2/4 (time error in the rate
/// `ln(1 + 72 tau)/tau - 72 ~ -36 * 72 tau ~ -0.5%`, spatial `O(k^2 h^2)`).
#[test]
fn curve_diffusion_mode_3_decays_at_rate_72() {
    for backend in backends() {
        let (rate, dr) = mode3_rate(backend, Flow::CurveDiffusion, 0.01);
        if trace() {
            println!("curve_diffusion {backend}: rate {rate:.4} (72), mean radius change {dr:.3e}");
        }
        assert!((rate / 72.0 - 1.0).abs() < 0.02, "{backend}: rate {rate}");
        assert!(dr.abs() < 1e-6, "{backend}: mean radius moved by {dr}");
    }
}

/// `R(t)` of `R' = F - 1/R`, `R(0) = 1`, by RK4 with 20 000 steps (error ~ 1e-17).
fn forced_radius(forcing: f64, t: f64) -> f64 {
    let f = |r: f64| forcing - 1.0 / r;
    let n = 20_000;
    let dt = t / n as f64;
    let mut r = 1.0;
    for _ in 0..n {
        let k1 = f(r);
        let k2 = f(r + 0.5 * dt * k1);
        let k3 = f(r + 0.5 * dt * k2);
        let k4 = f(r + dt * k3);
        r += dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
    }
    r
}

/// Forced flow: a circle follows `R' = F - 1/R`. The regular polygon stays regular, so its
/// node radius is the discrete radius; its error is `O(h^2 + tau)`, hence `O(h^2)` with
/// `tau = h^2/4`: the measured rate must be 2 (between 1.9 and 2.1 for each halving of
/// `h` from J = 64 on), and at J = 256 the error within the 1e-4 at t = 0.05.
#[test]
fn forced_circle_follows_the_radius_law_at_second_order() {
    for forcing in [2.0, -1.0] {
        for backend in backends() {
            let mut errors = Vec::new();
            for nodes in [32, 64, 128, 256] {
                let x0 = Shape::Circle {
                    radius: 1.0,
                    centre: [0.0, 0.0],
                }
                .sample(nodes);
                let flow = Flow::Forced { forcing };
                let (x, state, t) = run(backend, &x0, h2(nodes) / 4.0, 0.05, flow);
                assert_eq!(state.status, bgn_ensemble::Status::Done);
                let r = x.iter().map(|p| p[0].hypot(p[1])).sum::<f64>() / nodes as f64;
                errors.push((nodes, (r - forced_radius(forcing, t)).abs()));
            }
            let rates: Vec<f64> = errors
                .windows(2)
                .map(|w| (w[0].1 / w[1].1).log2())
                .collect();
            if trace() {
                println!("forced F = {forcing} {backend}: errors {errors:?}, rates {rates:?}");
            }
            // The first pair (J = 32 to 64) is not yet asymptotic (2.21 for F = -1).
            for r in &rates[1..] {
                assert!(
                    (1.9..2.1).contains(r),
                    "F = {forcing} {backend}: rates {rates:?}"
                );
            }
            assert!(errors[3].1 < 1e-4, "F = {forcing} {backend}: {errors:?}");
        }
    }
}

/// `|A(T) - A(0)|` of a curve of `flow` for the time steps `taus` (J fixed), and the
/// measured orders between successive ones.
fn area_drift_orders(
    backend: Backend,
    flow: Flow,
    shape: &Shape,
    nodes: usize,
    t_end: f64,
    taus: &[f64],
) -> Vec<f64> {
    let x0 = shape.sample(nodes);
    let drifts: Vec<f64> = taus
        .iter()
        .map(|&tau| {
            let (_, s, _) = run(backend, &x0, tau, t_end, flow);
            (s.area - s.area0).abs()
        })
        .collect();
    let orders: Vec<f64> = drifts
        .windows(2)
        .zip(taus.windows(2))
        .map(|(d, t)| (d[0] / d[1]).ln() / (t[0] / t[1]).ln())
        .collect();
    if trace() {
        println!("{flow} {backend} area drift {drifts:?} for tau {taus:?}: orders {orders:?}");
    }
    orders
}

/// The area-preserving flows keep the area to first order in each step (the change of
/// area in a step is quadratic in the increment), so the drift over a fixed time is
/// `O(tau)`: the order measured between successive halvings of `tau` must be at least 0.9
/// (it would be 0 if the area were kept only to `O(1)` per step).
///
/// Measured on `r = 1 + 0.05 cos 3 theta`, J = 128, `tau` = 4e-4, 2e-4, 1e-4 (`FLOWS_TRACE=1`):
/// area-preserving to t = 0.1 drifts 8.8e-6, 3.4e-6, 8.8e-7 (orders 1.35, 1.97); curve
/// diffusion to t = 0.02 drifts 1.1e-4, 5.4e-5, 2.6e-5 (orders 1.03, 1.08). On coarser
/// meshes and curves whose nodes are far from the spacing the scheme prefers, a second part
/// shows: every BGN step also slides the nodes along the curve towards that spacing by an
/// amount that does not shrink with `tau`, which changes the area at second order in it. At
/// J = 32 that part dominates and the measured order falls to 0.2-0.5.
#[test]
fn area_drift_is_first_order_in_tau() {
    let shape = Shape::Flower {
        radius: 1.0,
        amplitude: 0.05,
        petals: 3,
    };
    let taus = [4e-4, 2e-4, 1e-4];
    for backend in backends() {
        for (flow, t_end) in [(Flow::AreaPreserving, 0.1), (Flow::CurveDiffusion, 0.02)] {
            for order in area_drift_orders(backend, flow, &shape, 128, t_end, &taus) {
                assert!(order >= 0.9, "{flow} {backend}: order {order}");
            }
        }
    }
}

/// Curve diffusion decreases the length for every `tau` (`L^{m+1} + tau |d_s kappa|^2 <= L^m`,
/// SPEC §7): checked after every one of 40 steps (an output time at each), on every backend, for `tau` from `h^2` to `10^4 h^2` on a flower far from
/// the circle. Rounding of the length sum is below `J eps L`; 4 of that is allowed.
#[test]
fn curve_diffusion_length_never_increases() {
    let nodes = 64;
    let flower = Shape::Flower {
        radius: 1.0,
        amplitude: 0.4,
        petals: 5,
    };
    for backend in backends() {
        for factor in [1.0, 10.0, 100.0, 1e3, 1e4] {
            let tau = factor * h2(nodes);
            let mut batch = Batch::new();
            batch.push(&flower.sample(nodes)).unwrap();
            let steps = 40;
            let p = CurveParams::new(tau, steps as f64 * tau)
                .unwrap()
                .with_flow(Flow::CurveDiffusion);
            let mut ens = Ensemble::new(batch, vec![p]).unwrap();
            let cfg = RunConfig {
                output_times: (1..steps).map(|k| k as f64 * tau).collect(),
                ..RunConfig::default()
            };
            let mut lengths = vec![ens.states[0].length];
            Solver::new(backend, Precision::F64)
                .unwrap()
                .run_observed(&mut ens, &cfg, &mut |cp| {
                    lengths.push(cp.ensemble.states[0].length);
                    bgn_ensemble::backend::solver::Flow::Continue
                })
                .unwrap();
            assert_eq!(ens.states[0].step, steps, "{backend} tau = {factor} h^2");
            for w in lengths.windows(2) {
                let slack = 4.0 * nodes as f64 * f64::EPSILON * w[0];
                assert!(
                    w[1] <= w[0] + slack,
                    "{backend} tau = {factor} h^2: {} > {} ({lengths:?})",
                    w[1],
                    w[0]
                );
            }
            assert!(lengths[lengths.len() - 1] < lengths[0], "{backend}");
        }
    }
}

/// An ellipse under curve diffusion relaxes to a circle of (nearly) its area: the slowest
/// mode (k = 2) decays at rate 12, so by t = 1 the radius varies by about
/// `0.2 e^{-12} ~ 1e-6` around its mean (1e-4 allowed), and the area drift is `O(tau)`.
#[test]
fn curve_diffusion_relaxes_an_ellipse_to_the_circle_of_its_area() {
    let nodes = 64;
    let x0 = Shape::Ellipse { a: 1.25, b: 0.8 }.sample(nodes);
    for backend in backends() {
        let (x, state, _) = run(backend, &x0, 1e-3, 1.0, Flow::CurveDiffusion);
        assert_eq!(state.status, bgn_ensemble::Status::Done);
        let c = x.iter().fold([0.0, 0.0], |c, p| [c[0] + p[0], c[1] + p[1]]);
        let c = [c[0] / nodes as f64, c[1] / nodes as f64];
        let radii: Vec<f64> = x.iter().map(|p| (p[0] - c[0]).hypot(p[1] - c[1])).collect();
        let (lo, hi) = radii
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(l, h), r| (l.min(*r), h.max(*r)));
        let drift = (state.area - state.area0) / state.area0;
        if trace() {
            println!("ellipse {backend}: radius in [{lo}, {hi}], relative area drift {drift:.3e}");
        }
        assert!(hi - lo < 1e-4, "{backend}: radius in [{lo}, {hi}]");
        // A regular J-gon of area A has node radius sqrt(A / (J/2 sin(2 pi/J))).
        let r_area = (state.area / (0.5 * nodes as f64 * (TAU / nodes as f64).sin())).sqrt();
        assert!(
            (0.5 * (lo + hi) - r_area).abs() < 1e-4,
            "{backend}: {lo} {hi} vs {r_area}"
        );
        // The drift over unit time is O(tau): below 10 tau here.
        assert!(drift.abs() < 1e-2, "{backend}: area drift {drift}");
    }
}

/// Random star-shaped polygons with uneven nodes (`J` from 5 to 60), and nearly degenerate
/// ones: one edge 1e-7 of the others, three nearly collinear nodes, a thin sliver.
fn test_polygons() -> Vec<(String, Vec<[f64; 2]>)> {
    let mut rng = ChaCha8Rng::seed_from_u64(14);
    let mut uniform =
        |lo: f64, hi: f64| lo + (hi - lo) * (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    let mut out = Vec::new();
    for case in 0..40 {
        let n = 5 + (case * 7) % 56;
        let mut th: Vec<f64> = (0..n)
            .map(|j| (j as f64 + uniform(-0.4, 0.4)) * TAU / n as f64)
            .collect();
        th.sort_by(f64::total_cmp);
        let amp = uniform(0.0, 0.5);
        let k = 1.0 + (case % 6) as f64;
        let x = th
            .iter()
            .map(|t| {
                let r = 1.0 + amp * (k * t).cos() * uniform(0.8, 1.0);
                [r * t.cos(), r * t.sin()]
            })
            .collect();
        out.push((format!("random {case} (J = {n})"), x));
    }
    let mut short = Shape::Ellipse { a: 1.5, b: 1.0 }.sample(24);
    short[5] = [
        short[4][0] + 1e-7 * (short[6][0] - short[4][0]),
        short[4][1] + 1e-7 * (short[6][1] - short[4][1]),
    ];
    out.push(("an edge 1e-7 of its neighbours".into(), short));
    let mut flat = Shape::Circle {
        radius: 1.0,
        centre: [0.0, 0.0],
    }
    .sample(16);
    flat[1] = [
        0.5 * (flat[0][0] + flat[2][0]),
        0.5 * (flat[0][1] + flat[2][1]) + 1e-9,
    ];
    out.push(("three nearly collinear nodes".into(), flat));
    out.push((
        "a thin sliver".into(),
        Shape::Ellipse { a: 1.0, b: 1e-3 }.sample(32),
    ));
    out
}

/// The dense `3J x 3J` matrix of the curve-diffusion system, column by column.
fn dense(nodes: &[Node<f64>], tau: f64) -> nalgebra::DMatrix<f64> {
    let n = 3 * nodes.len();
    let mut m = nalgebra::DMatrix::zeros(n, n);
    for col in 0..n {
        let mut v = vec![[0.0; 3]; nodes.len()];
        v[col / 3][col % 3] = 1.0;
        for (j, r) in diffusion::matvec(nodes, tau, &v).iter().enumerate() {
            for i in 0..3 {
                m[(3 * j + i, col)] = r[i];
            }
        }
    }
    m
}

/// The 3x3-block elimination of curve diffusion against a dense LU solve (partial pivoting)
/// of the same matrix. Both are backward stable, so they agree to `cond * eps` times a
/// modest factor: the relative difference must stay below `1e3 cond eps`, or the
/// elimination must refuse the system where the dense solve has no correct digit
/// (`cond > 1e-3 / eps`). The matrix is symmetric, which is checked too.
#[test]
fn curve_diffusion_solve_agrees_with_a_dense_solve() {
    let mut checked = 0;
    for (name, x) in test_polygons() {
        for tau in [1e-6, 1e-3, 1.0] {
            let n = x.len();
            let mut nodes = vec![
                Node {
                    diag: [[0.0; 3]; 3],
                    a: 0.0,
                    rhs: [0.0; 3]
                };
                n
            ];
            diffusion::assemble(&x, tau, &mut nodes);
            let a = dense(&nodes, tau);
            assert!(
                (&a - a.transpose()).amax() <= 1e-15 * a.amax(),
                "{name}: not symmetric"
            );
            let rhs = nalgebra::DVector::from_iterator(3 * n, nodes.iter().flat_map(|nd| nd.rhs));
            let sv = a.clone().singular_values();
            let cond = sv.max() / sv.min();
            let mut sinv = vec![[[0.0; 3]; 3]; n];
            let mut c = vec![[[0.0; 3]; 3]; n];
            let mut u = vec![[0.0; 3]; n];
            let got = diffusion::solve(&nodes, tau, &mut sinv, &mut c, &mut u);
            let want = a.lu().solve(&rhs);
            match (got, want) {
                (Ok(()), Some(want)) => {
                    let got = nalgebra::DVector::from_iterator(3 * n, u.iter().flatten().copied());
                    let rel = (&got - &want).norm() / want.norm();
                    if trace() {
                        println!(
                            "{name}, tau {tau}: cond {cond:.2e}, relative difference {rel:.2e}"
                        );
                    }
                    assert!(
                        rel <= 1e3 * cond * f64::EPSILON,
                        "{name}, tau {tau}: {rel:e} (cond {cond:e})"
                    );
                    checked += 1;
                }
                (Err(e), _) => {
                    assert!(
                        cond > 1e-3 / f64::EPSILON,
                        "{name}, tau {tau}: refused ({e}) with cond {cond:e}"
                    );
                }
                (Ok(()), None) => panic!("{name}, tau {tau}: solved what LU calls singular"),
            }
        }
    }
    assert!(checked >= 120, "only {checked} systems compared");
}

/// The elimination refuses what is not solvable: a zero edge (two equal nodes) is a pivot
/// failure; a non-finite coordinate too.
#[test]
fn curve_diffusion_solve_refuses_degenerate_systems() {
    let mut x = Shape::Circle {
        radius: 1.0,
        centre: [0.0, 0.0],
    }
    .sample(12);
    x[4] = x[3];
    let mut ws = Workspace::<f64>::new(12);
    let r = ws.buffers(&mut x).play_flow(
        Sequence::Unfused,
        Flow::CurveDiffusion,
        1e-3,
        6.0,
        &mut FlowScratch::default(),
    );
    assert!(
        matches!(
            r,
            Err(SolveFailure::Pivot { .. }) | Err(SolveFailure::Singular)
        ),
        "{r:?}"
    );
    let mut x = Shape::Circle {
        radius: 1.0,
        centre: [0.0, 0.0],
    }
    .sample(12);
    x[7][0] = f64::NAN;
    let r = ws.buffers(&mut x).play_flow(
        Sequence::Unfused,
        Flow::CurveDiffusion,
        1e-3,
        6.0,
        &mut FlowScratch::default(),
    );
    assert!(r.is_err(), "{r:?}");
}

/// The area-preserving flow's second right-hand side goes through the factorisation that
/// `solve` left behind: bit for bit what a fresh `solve` gives for it.
#[test]
fn second_right_hand_side_through_the_stored_factorisation_equals_a_fresh_solve() {
    for (name, x) in test_polygons().into_iter().take(40) {
        let n = x.len();
        let (mut diag, mut rhs) = (vec![[0.0; 4]; n], vec![[0.0; 2]; n]);
        bgn_ensemble::kernels::assemble::assemble(&x, 1e-3, &mut diag, &mut rhs);
        let (mut sinv, mut z, mut d) = (vec![[0.0; 4]; n], vec![[0.0; 4]; n], vec![[0.0; 2]; n]);
        solve::solve(&diag, &rhs, &mut sinv, &mut z, &mut d).unwrap();
        let mut w = vec![[0.0; 2]; n];
        bgn_ensemble::kernels::assemble::nodal_normals(&x, &mut w);
        let mut again = vec![[0.0; 2]; n];
        solve::solve_factored(&diag, &sinv, &z, &w, &mut again).unwrap();
        let (mut s2, mut z2, mut fresh) = (vec![[0.0; 4]; n], vec![[0.0; 4]; n], vec![[0.0; 2]; n]);
        solve::solve(&diag, &w, &mut s2, &mut z2, &mut fresh).unwrap();
        assert_eq!(again, fresh, "{name}");
    }
}

/// The fast CPU backend steps the new flows as the reference does, in one ensemble with
/// mean curvature flow curves (forced lanes share their chunks), and its mean curvature
/// flow curves are exactly those of a run without the others.
#[test]
fn mixed_flows_agree_between_the_cpu_backends() {
    let shapes = [
        Shape::paper_flower(),
        Shape::Ellipse { a: 1.5, b: 1.0 },
        Shape::Circle {
            radius: 1.0,
            centre: [0.3, -0.2],
        },
    ];
    let flows = [
        Flow::Mcf,
        Flow::Forced { forcing: 1.5 },
        Flow::AreaPreserving,
        Flow::CurveDiffusion,
    ];
    let mut batch = Batch::new();
    let mut params = Vec::new();
    for (i, shape) in shapes.iter().enumerate() {
        for (k, flow) in flows.iter().enumerate() {
            batch.push(&shape.sample(48 + 8 * ((i + k) % 3))).unwrap();
            params.push(
                CurveParams::new(1e-4 * (1 + k) as f64, 0.01)
                    .unwrap()
                    .with_flow(*flow),
            );
        }
    }
    let cfg = RunConfig {
        output_times: vec![0.0025, 0.005],
        ..RunConfig::default()
    };
    let mut runs = Vec::new();
    for backend in [Backend::Reference, Backend::Cpu] {
        let mut ens = Ensemble::new(batch.clone(), params.clone()).unwrap();
        Solver::new(backend, Precision::F64)
            .unwrap()
            .run(&mut ens, &cfg)
            .unwrap();
        runs.push(ens);
    }
    // Forced, area-preserving and curve-diffusion curves take SIMD steps whose edge lengths
    // are `sqrt(dx^2 + dy^2)` instead of `hypot` (backend::batched::step, ::diffusion): the
    // same to rounding, amplified by the solves' conditioning over 25-100 steps: measured
    // below 2e-15 (`FLOWS_TRACE=1`), 1e-12 allowed.
    for (i, p) in params.iter().enumerate() {
        let (a, b) = (runs[0].batch.curve(i), runs[1].batch.curve(i));
        match p.flow {
            Flow::Forced { .. } | Flow::AreaPreserving | Flow::CurveDiffusion => {
                let diff = a
                    .iter()
                    .zip(b)
                    .map(|(p, q)| (p[0] - q[0]).abs().max((p[1] - q[1]).abs()))
                    .fold(0.0, f64::max);
                if trace() {
                    println!(
                        "curve {i} ({}): reference and cpu differ by {diff:.2e}",
                        params[i].flow
                    );
                }
                assert!(diff < 1e-12, "curve {i} ({}): {diff:e}", p.flow);
                assert_eq!(runs[0].states[i].step, runs[1].states[i].step);
            }
            Flow::Mcf => {}
        }
    }
    for s in &runs[1].states {
        assert_eq!(s.status, bgn_ensemble::Status::Done, "{s:?}");
    }
    // The mean curvature flow curves alone, on the fast backend.
    let mcf: Vec<usize> = (0..params.len())
        .filter(|&i| params[i].flow.is_mcf())
        .collect();
    let mut alone = Batch::new();
    for &i in &mcf {
        alone.push(batch.curve(i)).unwrap();
    }
    let alone_params = mcf.iter().map(|&i| params[i]).collect();
    let mut ens = Ensemble::new(alone, alone_params).unwrap();
    Solver::new(Backend::Cpu, Precision::F64)
        .unwrap()
        .run(&mut ens, &cfg)
        .unwrap();
    for (k, &i) in mcf.iter().enumerate() {
        assert_eq!(ens.states[k], runs[1].states[i]);
        assert_eq!(ens.batch.curve(k), runs[1].batch.curve(i));
    }
}

/// Area-preserving and curve-diffusion curves are never `extinct`: a small circle that mean
/// curvature flow removes in a few steps keeps its area under both.
#[test]
fn area_preserving_flows_do_not_vanish() {
    let x0 = Shape::Circle {
        radius: 0.05,
        centre: [0.0, 0.0],
    }
    .sample(32);
    let (_, mcf, _) = run(Backend::Cpu, &x0, 1e-4, 0.01, Flow::Mcf);
    assert_eq!(mcf.status, bgn_ensemble::Status::Extinct);
    for flow in [Flow::AreaPreserving, Flow::CurveDiffusion] {
        for backend in backends() {
            let (_, s, _) = run(backend, &x0, 1e-4, 0.01, flow);
            assert_eq!(
                s.status,
                bgn_ensemble::Status::Done,
                "{flow} {backend}: {s:?}"
            );
            assert!(
                (s.area / s.area0 - 1.0).abs() < 1e-6,
                "{flow} {backend}: {s:?}"
            );
        }
    }
}

/// A "C": the annular sector `0.8 <= r <= 1.2`, `gap <= theta <= 2 pi - gap`, its ends
/// `2 sin(gap) ~ 2 gap` apart, as a counter-clockwise polygon of about `nodes` nodes.
fn letter_c(gap: f64, nodes: usize) -> Vec<[f64; 2]> {
    let (r0, r1) = (0.8, 1.2);
    let arc = TAU - 2.0 * gap;
    // Node spacing about equal on all four sides.
    let perimeter = arc * (r0 + r1) + 2.0 * (r1 - r0);
    let h = perimeter / nodes as f64;
    let mut p = Vec::new();
    let n_out = (arc * r1 / h).round() as usize;
    for k in 0..n_out {
        let t = gap + arc * k as f64 / n_out as f64;
        p.push([r1 * t.cos(), r1 * t.sin()]);
    }
    let n_end = ((r1 - r0) / h).round().max(1.0) as usize;
    for k in 0..n_end {
        let r = r1 - (r1 - r0) * k as f64 / n_end as f64;
        let t = TAU - gap;
        p.push([r * t.cos(), r * t.sin()]);
    }
    let n_in = (arc * r0 / h).round() as usize;
    for k in 0..n_in {
        let t = TAU - gap - arc * k as f64 / n_in as f64;
        p.push([r0 * t.cos(), r0 * t.sin()]);
    }
    for k in 0..n_end {
        let r = r0 + (r1 - r0) * k as f64 / n_end as f64;
        p.push([r * gap.cos(), r * gap.sin()]);
    }
    p
}

/// A curve-diffusion curve that loses embeddedness ends as `failed: self-intersection` at
/// the first output time it is found crossing itself; the other curves of the ensemble
/// run on. The "C" with its ends 0.04 apart closes its gap: the flow rounds the ends'
/// corners by pushing bumps out beyond them (as in Mullins' grooving), which meet. The
/// time does not depend on the mesh (t = 3e-5 at J = 400 and at J = 1200, measured with
/// outputs every 1e-5; ends 0.02 apart meet at t = 1e-5), so it is the flow's, not the
/// mesh's. The same C with its ends 0.2 apart stays embedded.
#[test]
fn curve_diffusion_self_intersection_is_a_typed_failure() {
    for backend in backends() {
        let mut batch = Batch::new();
        batch.push(&letter_c(0.02, 400)).unwrap();
        batch.push(&letter_c(0.1, 400)).unwrap();
        batch
            .push(&Shape::Ellipse { a: 1.2, b: 0.9 }.sample(64))
            .unwrap();
        let p = CurveParams::new(1e-7, 1e-4)
            .unwrap()
            .with_flow(Flow::CurveDiffusion);
        let mut ens = Ensemble::new(batch, vec![p; 3]).unwrap();
        let cfg = RunConfig {
            output_times: (1..=10).map(|k| k as f64 * 1e-5).collect(),
            ..RunConfig::default()
        };
        Solver::new(backend, Precision::F64)
            .unwrap()
            .run(&mut ens, &cfg)
            .unwrap();
        let [closed, open, ellipse] = [ens.states[0], ens.states[1], ens.states[2]];
        assert_eq!(
            closed.status,
            bgn_ensemble::Status::SelfIntersection,
            "{backend}: {closed:?}"
        );
        assert_eq!(closed.status.label(), "failed: self-intersection");
        assert!(closed.status.is_failure());
        // Found at an output time (a multiple of 100 steps), within the first 1e-4.
        assert!(
            closed.status_step % 100 == 0 && closed.status_step < 1000,
            "{closed:?}"
        );
        assert_eq!(closed.step, closed.status_step);
        assert!(bgn_ensemble::curve::first_self_intersection(ens.batch.curve(0)).is_some());
        for s in [open, ellipse] {
            assert_eq!(s.status, bgn_ensemble::Status::Done, "{backend}: {s:?}");
        }
        assert!(bgn_ensemble::curve::first_self_intersection(ens.batch.curve(1)).is_none());
        // Crossing by its end time, with no output time before: caught at the end, not
        // reported `done`.
        let mut batch = Batch::new();
        batch.push(&letter_c(0.02, 400)).unwrap();
        let p = CurveParams::new(1e-7, 3e-5)
            .unwrap()
            .with_flow(Flow::CurveDiffusion);
        let mut ens = Ensemble::new(batch, vec![p]).unwrap();
        Solver::new(backend, Precision::F64)
            .unwrap()
            .run(&mut ens, &RunConfig::default())
            .unwrap();
        let s = ens.states[0];
        assert_eq!(
            s.status,
            bgn_ensemble::Status::SelfIntersection,
            "{backend}: {s:?}"
        );
        assert_eq!(s.step, p.steps);
    }
}
