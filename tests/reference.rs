//! The CPU reference against mathematics. Every tolerance is derived in
//! a comment; every test can fail if the scheme or the solver is wrong.

use std::f64::consts::PI;

use bgn_ensemble::backend::reference::ReferenceEngine;
use bgn_ensemble::backend::solver::{RunConfig, Solver};
use bgn_ensemble::backend::{Backend, Engine};
use bgn_ensemble::kernels::scheme::{self, SolveFailure, Workspace};
use bgn_ensemble::kernels::sequence::Sequence;
use bgn_ensemble::kernels::{assemble, solve};
use bgn_ensemble::model::curve::{Batch, reverse_orientation};
use bgn_ensemble::model::diagnostics;
use bgn_ensemble::model::error::{CurveProblem, Error};
use bgn_ensemble::model::record::Limits;
use bgn_ensemble::model::state::{CurveParams, Ensemble};
use bgn_ensemble::{Precision, Real, Shape, Status};
use nalgebra::{DMatrix, DVector};
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{Rng, SeedableRng};

fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * ((rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
}

/// The dense 2J x 2J matrix of a periodic block-tridiagonal system in the `assemble` layout.
fn dense(diag: &[[f64; 4]]) -> DMatrix<f64> {
    let n = diag.len();
    let mut a = DMatrix::zeros(2 * n, 2 * n);
    for j in 0..n {
        a[(2 * j, 2 * j)] = diag[j][0];
        a[(2 * j, 2 * j + 1)] = diag[j][1];
        a[(2 * j + 1, 2 * j)] = diag[j][1];
        a[(2 * j + 1, 2 * j + 1)] = diag[j][2];
        // -a_j couples nodes j-1 and j (for J = 3 .. the entries simply add up).
        let p = (j + n - 1) % n;
        for c in 0..2 {
            a[(2 * j + c, 2 * p + c)] -= diag[j][3];
            a[(2 * p + c, 2 * j + c)] -= diag[j][3];
        }
    }
    a
}

fn solve_ref(diag: &[[f64; 4]], rhs: &[[f64; 2]]) -> Result<Vec<[f64; 2]>, SolveFailure> {
    let n = diag.len();
    let (mut sinv, mut z, mut d) = (vec![[0.0; 4]; n], vec![[0.0; 4]; n], vec![[0.0; 2]; n]);
    solve::solve(diag, rhs, &mut sinv, &mut z, &mut d)?;
    Ok(d)
}

/// Random SPD periodic block-tridiagonal systems: `A = L (x) I + blockdiag(M_j)` with a
/// weighted cycle Laplacian `L` (weights a_j > 0, PSD with kernel the constants) plus
/// random PSD blocks `M_j = m m^T + s I` (s > 0 makes A definite), i.e. the structure of the
/// BGN matrix with random data.
#[test]
fn solver_matches_dense_solve_on_random_spd_systems() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for &n in &[3usize, 4, 5, 7, 8, 16, 33, 64, 101] {
        for trial in 0..5 {
            let a: Vec<f64> = (0..n).map(|_| uniform(&mut rng, 0.1, 10.0)).collect();
            let diag: Vec<[f64; 4]> = (0..n)
                .map(|j| {
                    let m = [uniform(&mut rng, -3.0, 3.0), uniform(&mut rng, -3.0, 3.0)];
                    // trial 0: nearly singular mass (s tiny), the regime of small tau^-1.
                    let s = if trial == 0 {
                        1e-6
                    } else {
                        uniform(&mut rng, 0.0, 1.0)
                    };
                    let k = a[j] + a[(j + 1) % n];
                    [m[0] * m[0] + s + k, m[0] * m[1], m[1] * m[1] + s + k, a[j]]
                })
                .collect();
            let rhs: Vec<[f64; 2]> = (0..n)
                .map(|_| [uniform(&mut rng, -1.0, 1.0), uniform(&mut rng, -1.0, 1.0)])
                .collect();
            let d = solve_ref(&diag, &rhs).expect("SPD system must solve");
            let am = dense(&diag);
            let b = DVector::from_iterator(2 * n, rhs.iter().flat_map(|r| [r[0], r[1]]));
            let x = DVector::from_iterator(2 * n, d.iter().flat_map(|r| [r[0], r[1]]));
            let exact = am.clone().lu().solve(&b).expect("dense LU");
            let sv = am.singular_values();
            let cond = sv.max() / sv.min();
            // Backward stability of block elimination on SPD matrices: the residual is a
            // modest multiple of eps ||A|| ||x|| (growth bounded for SPD, ~ J flops per
            // entry); forward error <= cond * that. Factor 100 J covers both constants.
            let eps = f64::EPSILON;
            let res = (&am * &x - &b).norm() / (sv.max() * x.norm());
            assert!(
                res < 100.0 * n as f64 * eps,
                "J={n} trial={trial}: residual {res:e}"
            );
            let err = (&x - &exact).norm() / exact.norm();
            assert!(
                err < 100.0 * n as f64 * eps * cond,
                "J={n} trial={trial}: error {err:e}, cond {cond:e}"
            );
        }
    }
}

/// One step of the increment form equals the paper's two-field scheme (X^{m+1}, kappa^{m+1})
/// solved directly as a 3J x 3J system (paper, Section 2, the two equations before
/// eq. `BGN formulation`, mass-lumped with chi = e_j and phi = e_j e_c):
///   w_j . (X_j^{m+1} - X_j^m) / tau + l_j kappa_j = 0,
///   kappa_j w_j - [K X^{m+1}]_j = 0.
#[test]
fn increment_form_equals_two_field_form() {
    for (shape, n) in [
        (Shape::paper_flower(), 32),
        (Shape::paper_ellipse(), 17),
        (
            Shape::Star {
                seed: 9,
                modes: 5,
                amplitude: 0.3,
            },
            5,
        ),
    ] {
        let x = shape.sample(n);
        let tau = 1.0 / (n * n) as f64;
        let mut x1 = x.clone();
        scheme::step(&mut x1, tau).unwrap();

        let mut a = DMatrix::<f64>::zeros(3 * n, 3 * n);
        let b = DVector::<f64>::zeros(3 * n);
        let mut b = b;
        let edge = |j: usize| {
            let p = x[(j + n - 1) % n];
            let q = x[j % n];
            let h = [q[0] - p[0], q[1] - p[1]];
            (h, h[0].hypot(h[1]))
        };
        for j in 0..n {
            let (h0, l0) = edge(j);
            let (h1, l1) = edge(j + 1);
            let w = [0.5 * (h0[1] + h1[1]), -0.5 * (h0[0] + h1[0])];
            let l = 0.5 * (l0 + l1);
            let k = 2 * n + j; // kappa_j
            // First equation (row k).
            for c in 0..2 {
                a[(k, 2 * j + c)] = w[c] / tau;
                b[k] += w[c] * x[j][c] / tau;
            }
            a[(k, k)] = l;
            // Second equation (rows 2j, 2j+1): kappa_j w_j - [K X]_j = 0 with
            // [K X]_j = (X_j - X_{j-1})/|h_j| - (X_{j+1} - X_j)/|h_{j+1}|.
            let (jm, jp) = ((j + n - 1) % n, (j + 1) % n);
            for c in 0..2 {
                let r = 2 * j + c;
                a[(r, k)] = w[c];
                a[(r, 2 * j + c)] -= 1.0 / l0 + 1.0 / l1;
                a[(r, 2 * jm + c)] += 1.0 / l0;
                a[(r, 2 * jp + c)] += 1.0 / l1;
            }
        }
        let sol = a.clone().lu().solve(&b).expect("two-field system");
        let sv = a.singular_values();
        let cond = sv.max() / sv.min();
        // Both solutions carry rounding ~ cond * eps * |X|; the increment form is the
        // accurate one, so their difference is bounded by 10 cond eps.
        let bound = 10.0 * cond * f64::EPSILON;
        for j in 0..n {
            for c in 0..2 {
                let e = (sol[2 * j + c] - x1[j][c]).abs();
                assert!(e < bound, "{shape:?} J={n}: node {j}: {e:e} > {bound:e}");
            }
        }
    }
}

fn circle_radius_error(n: usize) -> (f64, f64) {
    let r0 = 1.0;
    let mut x = Shape::Circle {
        radius: r0,
        centre: [0.25, -0.5],
    }
    .sample(n);
    let h = 1.0 / n as f64;
    let tau = h * h;
    let t_end = 0.1;
    let steps = (t_end / tau).round() as usize;
    let mut ws = Workspace::new(n);
    for _ in 0..steps {
        ws.step(&mut x, tau).unwrap();
    }
    let t = steps as f64 * tau;
    let radii: Vec<f64> = x.iter().map(|p| (p[0] - 0.25).hypot(p[1] + 0.5)).collect();
    let mean = radii.iter().sum::<f64>() / n as f64;
    // Regularity: every node at the same distance from the centre, every edge equal.
    let spread = radii.iter().map(|r| (r - mean).abs()).fold(0.0, f64::max);
    let ratio = diagnostics::mesh_ratio(&x);
    let irregularity = spread.max(ratio - 1.0);
    ((mean - (r0 * r0 - 2.0 * t).sqrt()).abs(), irregularity)
}

/// A regular J-gon stays regular, and its radius follows sqrt(R0^2 - 2t) to O(h^2).
#[test]
fn circle_stays_regular_and_converges_at_rate_two() {
    let levels = [32, 64, 128, 256];
    let errs: Vec<(f64, f64)> = levels.iter().map(|&n| circle_radius_error(n)).collect();
    for (&n, &(e, irr)) in levels.iter().zip(&errs) {
        // Symmetry is exact in exact arithmetic; rounding accumulates over tau^-1 * 0.1
        // = 0.1 J^2 steps at ~eps each: J^2 eps bounds it with room to spare.
        assert!(
            irr < (n * n) as f64 * f64::EPSILON,
            "J={n}: irregularity {irr:e}"
        );
        println!("J={n}: radius error {e:.4e}");
    }
    for k in 1..levels.len() {
        let rate = (errs[k - 1].0 / errs[k].0).log2();
        println!("rate {} -> {}: {rate:.4}", levels[k - 1], levels[k]);
        assert!((1.9..=2.1).contains(&rate), "circle rate {rate}");
    }
}

fn area_law_error(shape: &Shape, n: usize, t_end: f64) -> f64 {
    let mut batch = Batch::new();
    batch.push(&shape.sample(n)).unwrap();
    let h = 1.0 / n as f64;
    let mut ens = Ensemble::uniform(batch, h * h, t_end).unwrap();
    Solver::new(Backend::Reference, Precision::F64)
        .unwrap()
        .run(&mut ens, &RunConfig::default())
        .unwrap();
    let s = &ens.states[0];
    assert_eq!(s.status, Status::Done);
    s.area - (s.area0 - 2.0 * PI * s.t(&ens.params[0]))
}

/// Area law dA/dt = -2 pi: the discrete area loss deviates by O(h^2).
#[test]
fn area_law_error_is_second_order() {
    let t_end = 13.0 / 128.0;
    for shape in [Shape::paper_ellipse(), Shape::paper_flower()] {
        let e: Vec<f64> = [32, 64, 128]
            .iter()
            .map(|&n| area_law_error(&shape, n, t_end))
            .collect();
        for k in 1..e.len() {
            let rate = (e[k - 1] / e[k]).abs().log2();
            println!("{}: area-law errors {e:?}, rate {rate:.3}", shape.kind());
            assert!((1.85..=2.15).contains(&rate), "{shape:?}: rate {rate}");
        }
    }
}

/// Unconditional stability: L^{m+1} <= L^m for every tau (the BGN energy estimate).
#[test]
fn length_never_increases_for_any_tau() {
    for seed in 0..6u64 {
        let shape = Shape::Star {
            seed,
            modes: 6,
            amplitude: 0.4,
        };
        let n = 64;
        let h = 1.0 / n as f64;
        for factor in [1.0, 100.0, 1e4] {
            let tau = factor * h * h;
            let mut x = shape.sample(n);
            let mut ws = Workspace::new(n);
            let mut len = diagnostics::length(&x);
            let mut steps = 0;
            for _ in 0..40 {
                if ws.step(&mut x, tau).is_err() {
                    break;
                }
                let new = diagnostics::length(&x);
                // Exact monotonicity up to the rounding of the length sum (J eps L).
                assert!(
                    new <= len * (1.0 + n as f64 * f64::EPSILON),
                    "seed {seed}, tau = {factor} h^2, step {steps}: {new} > {len}"
                );
                len = new;
                steps += 1;
            }
            assert!(
                steps >= 1,
                "seed {seed}, tau = {factor} h^2: no step succeeded"
            );
        }
    }
}

fn ellipse_mesh_ratio(lambda: f64) -> (f64, f64) {
    let n = 64;
    let h = 1.0 / n as f64;
    let mut batch = Batch::new();
    batch.push(&Shape::paper_ellipse().sample(n)).unwrap();
    let mut ens = Ensemble::uniform(batch, lambda * h * h, 0.1).unwrap();
    let r0 = ens.states[0].mesh_ratio();
    Solver::new(Backend::Reference, Precision::F64)
        .unwrap()
        .run(&mut ens, &RunConfig::default())
        .unwrap();
    (r0, ens.states[0].mesh_ratio())
}

/// Equidistribution (paper, Remark `rem:lambda`): the mesh ratio of the ellipse falls toward
/// 1, faster for smaller lambda. Reference values from an independent implementation:
/// about 1.33 at t = 0.1 for lambda = 1 and about 1.0004 for lambda = 0.01.
#[test]
fn ellipse_equidistributes_faster_for_smaller_lambda() {
    let (r0, r1) = ellipse_mesh_ratio(1.0);
    let (_, r01) = ellipse_mesh_ratio(0.1);
    let (_, r001) = ellipse_mesh_ratio(0.01);
    println!("mesh ratio: start {r0:.4}, t=0.1: lambda=1 {r1:.4}, 0.1 {r01:.5}, 0.01 {r001:.6}");
    // Chord lengths of (2 cos, sin) at J = 64: 2 sin(pi/64) * (2 .. 1) ratio just below 2.
    assert!((1.98..2.0).contains(&r0), "{r0}");
    // The independent value is quoted to 2 digits: agree to that.
    assert!((r1 - 1.33).abs() < 0.01, "lambda = 1: {r1}");
    assert!((r001 - 1.0004).abs() < 0.0002, "lambda = 0.01: {r001}");
    assert!(r001 < r01 && r01 < r1, "not faster for smaller lambda");
}

#[test]
fn bad_inputs_give_their_errors() {
    let mut b = Batch::<f64>::new();
    let problem = |r: Result<usize, Error>| match r {
        Err(Error::Curve { curve, problem }) => (curve, problem),
        other => panic!("expected a curve error, got {other:?}"),
    };
    let (c, p) = problem(b.push(&[[0.0, 0.0], [1.0, 0.0]]));
    assert_eq!((c, p), (0, CurveProblem::TooFewNodes { nodes: 2 }));
    let good = Shape::paper_flower().sample(16);
    b.push(&good).unwrap();
    let mut nan = good.clone();
    nan[5][1] = f64::NAN;
    let (c, p) = problem(b.push(&nan));
    assert_eq!(c, 1, "the error names the curve index it would have had");
    assert!(matches!(p, CurveProblem::NonFinite { node: 5, .. }));
    let mut dup = good.clone();
    dup[3] = dup[2];
    assert!(matches!(
        problem(b.push(&dup)).1,
        CurveProblem::ZeroLengthEdge { edge: 3, .. }
    ));
    let mut cw = good.clone();
    reverse_orientation(&mut cw);
    let (_, p) = problem(b.push(&cw));
    assert!(matches!(p, CurveProblem::Clockwise { .. }));
    assert!(p.to_string().contains("reverse"), "says how to fix it: {p}");
    let bow = [[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]];
    assert!(matches!(
        problem(b.push(&bow)).1,
        CurveProblem::SelfIntersecting { .. }
    ));
    let msg = Error::Curve {
        curve: 7,
        problem: CurveProblem::TooFewNodes { nodes: 2 },
    }
    .to_string();
    assert!(
        msg.contains("curve 7") && msg.contains("at least 3"),
        "{msg}"
    );

    for tau in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(CurveParams::new(tau, 1.0).is_err(), "tau = {tau}");
        let mut one = Batch::new();
        one.push(&good).unwrap();
        let p = vec![CurveParams {
            tau,
            steps: 10,
            flow: bgn_ensemble::model::flow::Flow::Mcf,
        }];
        match Ensemble::new(one, p) {
            Err(Error::Tau { curve: 0, .. }) => {}
            other => panic!("tau = {tau}: {other:?}"),
        }
    }

    // A degenerate polygon on a line (built without validation): all nodal normals are
    // parallel, the BGN system is singular.
    let line = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [1.5, 0.0]];
    let mut x = line;
    assert_eq!(scheme::step(&mut x, 0.01), Err(SolveFailure::Singular));
    assert_eq!(x, line, "a failed step leaves the polygon alone");
    let mut batch = Batch::new();
    batch.push(&good).unwrap();
    batch.push_unchecked(&line);
    let mut ens = Ensemble::uniform(batch, 1e-3, 0.01).unwrap();
    Solver::new(Backend::Reference, Precision::F64)
        .unwrap()
        .run(&mut ens, &RunConfig::default())
        .unwrap();
    assert_eq!(ens.states[0].status, Status::Done);
    assert_eq!(ens.states[1].status, Status::Singular);
    assert_eq!(ens.states[1].status_step, 1);
}

/// The assembled rows reproduce the formula of SPEC §2 on a non-uniform polygon.
#[test]
fn assembly_matches_spec_formula() {
    let x = Shape::paper_flower().sample(9);
    let tau = 0.01;
    let n = x.len();
    let mut diag = vec![[0.0; 4]; n];
    let mut rhs = vec![[0.0; 2]; n];
    assemble::assemble(&x, tau, &mut diag, &mut rhs);
    for j in 0..n {
        let p = x[(j + n - 1) % n];
        let q = x[(j + 1) % n];
        let h0 = [x[j][0] - p[0], x[j][1] - p[1]];
        let h1 = [q[0] - x[j][0], q[1] - x[j][1]];
        let (l0, l1) = (h0[0].hypot(h0[1]), h1[0].hypot(h1[1]));
        let w = [(q[1] - p[1]) / 2.0, -(q[0] - p[0]) / 2.0];
        let l = (l0 + l1) / 2.0;
        let expect = [
            w[0] * w[0] / (tau * l) + 1.0 / l0 + 1.0 / l1,
            w[0] * w[1] / (tau * l),
            w[1] * w[1] / (tau * l) + 1.0 / l0 + 1.0 / l1,
            1.0 / l0,
        ];
        for k in 0..4 {
            assert!((diag[j][k] - expect[k]).abs() < 1e-12 * expect[k].abs().max(1.0));
        }
        let r = [h1[0] / l1 - h0[0] / l0, h1[1] / l1 - h0[1] / l0];
        for c in 0..2 {
            assert!((rhs[j][c] - r[c]).abs() < 1e-15);
        }
    }
}

/// f32 and f64 reference steps agree to f32 rounding (one source for both precisions).
#[test]
fn f32_step_agrees_with_f64() {
    let x = Shape::paper_flower().sample(64);
    let tau = 1.0 / 4096.0;
    let mut a = x.clone();
    scheme::step(&mut a, tau).unwrap();
    let mut b: Vec<[f32; 2]> = x.iter().map(|p| [p[0] as f32, p[1] as f32]).collect();
    scheme::step(&mut b, tau as f32).unwrap();
    // The increment is ~ tau * kappa ~ 1e-3; its f32 error is cond(tangential) ~ h^-2 times
    // eps_32 relative, i.e. ~ 4e3 * 6e-8 * 1e-3, plus the rounding of |X| ~ 1 (6e-8).
    for (p, q) in a.iter().zip(&b) {
        for c in 0..2 {
            assert!((p[c] - q[c] as f64).abs() < 1e-6, "{p:?} vs {q:?}");
        }
    }
}

/// The fused `step` port played by the reference engine ([`Sequence::Fused`]) against the
/// unfused sequence, step by step over 300 steps of a mixed batch in f64 and f32.
///
/// The fused port solves each step's system in two forward passes (`g' = g + c d_0`
/// formed on the way) where `solve` keeps `c`: the same system, other rounding. Both are
/// backward stable, so per step the increments differ by at most `2 cond(A) 4 J eps |d|`
/// (relative error of each within `cond * c J eps`, c = 4), plus the rounding of x + d
/// (eps |x| per node, twice). The step map of the flow does not amplify a perturbation
/// of the polygon (curve-shortening is contracting), so over the steps the bounds add up:
/// the positions are checked against that running sum, with cond estimated on the initial
/// polygon. Statuses and step counts are equal; the diagnostics follow the positions.
#[test]
fn fused_sequence_on_the_cpu_agrees_with_the_unfused_one() {
    fn check<T: Real>(ens: &Ensemble) {
        let engine = |seq: Sequence| {
            let mut e = ReferenceEngine::<T>::with_sequence(false, seq);
            e.load(ens, &Limits::default()).unwrap();
            e
        };
        let (mut ea, mut eb) = (engine(Sequence::Unfused), engine(Sequence::Fused));
        let (mut a, mut b) = (ens.clone(), ens.clone());
        let eps = T::epsilon().f64();
        let cond: Vec<f64> = (0..ens.len())
            .map(|i| {
                let x = ens.batch.curve(i);
                let n = x.len();
                let (mut diag, mut rhs) = (vec![[0.0; 4]; n], vec![[0.0; 2]; n]);
                assemble::assemble(x, ens.params[i].tau, &mut diag, &mut rhs);
                solve::condition(&diag).unwrap()
            })
            .collect();
        let norm = |v: &[[f64; 2]]| {
            v.iter()
                .map(|p| p[0] * p[0] + p[1] * p[1])
                .sum::<f64>()
                .sqrt()
        };
        let sub = |p: &[[f64; 2]], q: &[[f64; 2]]| -> Vec<[f64; 2]> {
            p.iter()
                .zip(q)
                .map(|(u, v)| [u[0] - v[0], u[1] - v[1]])
                .collect()
        };
        let mut bound = vec![0.0f64; ens.len()];
        let mut worst = 0.0f64;
        let steps = ens.params.iter().map(|p| p.steps).max().unwrap();
        for k in 1..=steps {
            let before = a.batch.clone();
            let stop = vec![k; ens.len()];
            ea.advance(&stop, &mut a.states).unwrap();
            eb.advance(&stop, &mut b.states).unwrap();
            ea.positions(&mut a.batch).unwrap();
            eb.positions(&mut b.batch).unwrap();
            for i in 0..ens.len() {
                let (xa, xb) = (a.batch.curve(i), b.batch.curve(i));
                let n = xa.len() as f64;
                let inc = norm(&sub(xa, before.curve(i)));
                bound[i] += 2.0 * cond[i] * 4.0 * n * eps * inc + 4.0 * eps * norm(xa);
                let e = norm(&sub(xa, xb));
                worst = worst.max(e / bound[i]);
                assert!(
                    e <= bound[i],
                    "{} curve {i} step {k}: {e:e} > {:e}",
                    T::PRECISION,
                    bound[i]
                );
            }
        }
        for (i, (s, t)) in a.states.iter().zip(&b.states).enumerate() {
            assert_eq!(
                (s.status, s.step, s.status_step),
                (t.status, t.step, t.status_step)
            );
            // The area moves by at most length x the largest node displacement (<= the
            // 2-norm bound) between the polygons, plus the two summations' rounding (J
            // eps times the sum of |terms|, each term <= |X|^2).
            let n = a.batch.nodes(i) as f64;
            let r2 = a
                .batch
                .curve(i)
                .iter()
                .map(|p| p[0] * p[0] + p[1] * p[1])
                .fold(0.0, f64::max);
            let tol = s.length * bound[i] + 2.0 * n * eps * n * r2;
            assert!(
                (s.area - t.area).abs() <= tol,
                "curve {i}: area {} vs {}",
                s.area,
                t.area
            );
        }
        eprintln!(
            "{}: fused vs unfused, worst deviation / bound {worst:.2e}",
            T::PRECISION
        );
    }
    let mut batch = Batch::new();
    for (k, n) in [3usize, 5, 16, 64, 257].into_iter().enumerate() {
        let shape = Shape::Star {
            seed: k as u64,
            modes: 3,
            amplitude: 0.25,
        };
        batch.push(&shape.sample(n)).unwrap();
    }
    batch.push(&Shape::paper_flower().sample(128)).unwrap();
    let ens = Ensemble::uniform(batch, 1e-4, 0.03).unwrap();
    check::<f64>(&ens);
    check::<f32>(&ens);
}

/// Fixed-point positions hold coordinates up to 2^22 (`kernels::position`): a curve beyond
/// that is an error naming the curve, the node and the limit, and says what to do; the
/// representation round-trips a curve inside it to its 2^-40 grid.
#[test]
fn fixed_positions_refuse_a_curve_beyond_their_range() {
    use bgn_ensemble::model::real::Positions;
    let mut batch = Batch::new();
    batch
        .push(
            &Shape::Circle {
                radius: 1.0,
                centre: [0.0, 0.0],
            }
            .sample(16),
        )
        .unwrap();
    batch
        .push(
            &Shape::Circle {
                radius: 1.0,
                centre: [5.0e6, 0.0],
            }
            .sample(16),
        )
        .unwrap();
    let ens = Ensemble::uniform(batch, 1e-3, 0.01).unwrap();
    let mut solver =
        Solver::with_positions(Backend::Reference, Precision::F32, Positions::Fixed).unwrap();
    let mut e = ens.clone();
    let err = solver.run(&mut e, &RunConfig::default()).unwrap_err();
    let msg = err.to_string();
    assert!(
        matches!(
            err,
            Error::Curve {
                curve: 1,
                problem: CurveProblem::OutOfRange { .. }
            }
        ),
        "{msg}"
    );
    assert!(
        msg.contains("curve 1") && msg.contains("--positions f64"),
        "{msg}"
    );
    // The curve near the origin alone runs, and stays on the grid.
    let mut near = Batch::new();
    near.push(ens.batch.curve(0)).unwrap();
    let mut e = Ensemble::uniform(near, 1e-3, 0.01).unwrap();
    solver.run(&mut e, &RunConfig::default()).unwrap();
    assert_eq!(e.states[0].status, Status::Done);
    for p in e.batch.curve(0) {
        for v in p {
            assert_eq!(
                v * 2f64.powi(40),
                (v * 2f64.powi(40)).round(),
                "{v} off the grid"
            );
        }
    }
}
