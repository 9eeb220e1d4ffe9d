//! The fast batched CPU backend (`Backend::Cpu`, `src/batched/`) against the clear
//! reference (`Backend::Reference`): same statuses and stop steps, positions equal within
//! a derived rounding bound; poisoned curves that cannot touch their neighbours; kernel
//! variants that agree bit for bit; and the `bgn bench` machinery at tiny sizes.

use bgn_ensemble::backend::batched::{BatchedEngine, Isa};
use bgn_ensemble::backend::solver::{RunConfig, Solver};
use bgn_ensemble::backend::{Backend, Engine};
use bgn_ensemble::model::flow::Flow;
use bgn_ensemble::model::record::Limits;
use bgn_ensemble::model::state::{CurveParams, Ensemble};
use bgn_ensemble::run::bench::{self, BenchConfig};
use bgn_ensemble::{Batch, Precision, Real, Shape, Status};
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{Rng, SeedableRng};

fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * ((rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
}

/// A random smooth curve: circle, ellipse, flower or star, scaled and shifted; every one is
/// a simple counterclockwise polygon at any `J >= 3` (a positive radius over increasing
/// angle), so `Batch::push` accepts it.
fn random_shape(rng: &mut ChaCha8Rng) -> (Shape, f64, [f64; 2]) {
    let shape = match rng.next_u64() % 4 {
        0 => Shape::Circle {
            radius: 1.0,
            centre: [0.0, 0.0],
        },
        1 => Shape::Ellipse {
            a: uniform(rng, 1.0, 2.5),
            b: 1.0,
        },
        2 => Shape::Flower {
            radius: 1.0,
            amplitude: uniform(rng, 0.02, 0.15),
            petals: 2 + (rng.next_u64() % 5) as u32,
        },
        _ => Shape::Star {
            seed: rng.next_u64(),
            modes: 1 + (rng.next_u64() % 4) as u32,
            amplitude: uniform(rng, 0.05, 0.3),
        },
    };
    let scale = uniform(rng, 0.5, 2.0);
    let shift = [uniform(rng, -3.0, 3.0), uniform(rng, -3.0, 3.0)];
    (shape, scale, shift)
}

/// A seeded ragged ensemble: node counts from 3 to ~300 (several values repeated, so that
/// some `J` groups fill several chunks and most end in a partial one), per-curve
/// `tau = lambda h^2` with `lambda` in [0.25, 2] and per-curve end times.
fn random_ensemble(seed: u64, curves: usize) -> Ensemble {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let js = [3usize, 4, 7, 16, 33, 64, 64, 64, 100, 127, 200, 301];
    let mut batch = Batch::new();
    let mut params = Vec::new();
    for _ in 0..curves {
        let j = js[(rng.next_u64() % js.len() as u64) as usize];
        let (shape, scale, shift) = random_shape(&mut rng);
        let pts: Vec<[f64; 2]> = shape
            .sample(j)
            .iter()
            .map(|p| [shift[0] + scale * p[0], shift[1] + scale * p[1]])
            .collect();
        batch.push(&pts).unwrap();
        let h = 1.0 / j as f64;
        let tau = uniform(&mut rng, 0.25, 2.0) * h * h;
        // Between 5 and 60 steps (the triangles and squares go extinct long before).
        let steps = 5.0 + 55.0 * uniform(&mut rng, 0.0, 1.0);
        params.push(CurveParams::new(tau, steps * tau).unwrap());
    }
    Ensemble::new(batch, params).unwrap()
}

fn run(backend: Backend, precision: Precision, ens: &mut Ensemble) {
    let t_end = ens.t_end();
    let cfg = RunConfig {
        // Several `advance` calls with different per-curve stop steps.
        output_times: vec![0.2 * t_end, 0.5 * t_end, 0.55 * t_end],
        ..RunConfig::default()
    };
    let mut solver = Solver::new(backend, precision).unwrap();
    solver.run(ens, &cfg).unwrap();
}

/// Positions and states of the fast backend against the reference.
///
/// Bound: the two backends perform the same algorithm and differ only in rounding (edge
/// lengths by `sqrt(dx^2 + dy^2)` instead of `hypot`, a product instead of a quotient in
/// the curvature, the order of the area sum). One step maps `X` to `fl(X + d)`: a
/// relative difference of a few `eps` in the assembled entries changes `d` by
/// `cond(A) * eps * |d|`, and `cond(A) ~ 0.13 J^2` (mass ~ `h/tau`, stiffness ~ `4/h`,
/// smallest tangential eigenvalue ~ `4 pi^2 h`) while `|d| ~ tau |kappa| ~ lambda h^2
/// |kappa|`, so `d` differs by `O(eps)` absolutely, below the rounding of `X + d` itself,
/// one half ulp of `|X|` per step. The step map is Lipschitz with constant `1 + O(tau)`,
/// so after `m` steps the positions differ by at most about `m * eps * |X|`; the bound
/// takes 8 times that: at most `8 * 60 * eps * 8`, 1e-12 in f64 and 5e-4 in f32 here
/// (`m <= 60`, `|X| <= 8`). A wrong term in the scheme changes `d` by `O(tau |kappa|)` per
/// step, 3e-6 (J = 301) .. 0.2 (J = 3) here: the f64 comparison catches it at every J with
/// six orders of magnitude to spare; the f32 one at small and medium J. Observed: the
/// worst difference is about a tenth of the bound in both precisions.
fn compare(precision: Precision, fast: &Ensemble, reference: &Ensemble) {
    let eps = precision.epsilon();
    let mut worst = 0.0f64;
    for i in 0..fast.len() {
        let (f, r) = (&fast.states[i], &reference.states[i]);
        assert_eq!(
            (f.status, f.status_step, f.step),
            (r.status, r.status_step, r.step),
            "curve {i} (J = {}): status/steps differ",
            fast.batch.nodes(i)
        );
        let scale = reference
            .batch
            .curve(i)
            .iter()
            .fold(1.0f64, |m, p| m.max(p[0].abs()).max(p[1].abs()));
        let bound = 8.0 * (r.step.max(1) as f64) * eps * scale;
        for (j, (p, q)) in fast
            .batch
            .curve(i)
            .iter()
            .zip(reference.batch.curve(i))
            .enumerate()
        {
            for c in 0..2 {
                if p[c].is_nan() && q[c].is_nan() {
                    continue; // a NaN input that both left alone
                }
                let e = (p[c] - q[c]).abs();
                worst = worst.max(e / bound);
                assert!(
                    e <= bound,
                    "curve {i} node {j} coord {c}: fast {} reference {} (|diff| {e:.3e} > \
                     bound {bound:.3e}, {} steps, status {})",
                    p[c],
                    q[c],
                    r.step,
                    r.status
                );
            }
        }
        if r.status != Status::NonFinite && r.status != Status::Singular {
            // Diagnostics of the last polygon: area and length are sums of J terms of size
            // |X| h, each with its own rounding, plus the position bound above.
            let d_bound = bound * (4.0 + fast.batch.nodes(i) as f64) * scale;
            assert!((f.area - r.area).abs() <= d_bound, "curve {i} area");
            assert!((f.length - r.length).abs() <= d_bound, "curve {i} length");
        }
    }
    eprintln!("{precision}: worst |diff| / bound = {worst:.3e}");
}

#[test]
fn fast_backend_matches_reference_on_random_ragged_batches() {
    for (seed, precision) in [(1, Precision::F64), (2, Precision::F32)] {
        let ens = random_ensemble(seed, 150);
        let (mut fast, mut reference) = (ens.clone(), ens);
        run(Backend::Cpu, precision, &mut fast);
        run(Backend::Reference, precision, &mut reference);
        // The batch must exercise what it claims: several statuses, unfinished curves at
        // the intermediate stops were resumed, extinct small curves.
        let done = fast
            .states
            .iter()
            .filter(|s| s.status == Status::Done)
            .count();
        let extinct = fast
            .states
            .iter()
            .filter(|s| s.status == Status::Extinct)
            .count();
        assert!(done > 100 && extinct > 0, "done {done}, extinct {extinct}");
        compare(precision, &fast, &reference);
    }
}

/// `v` rounded to the working precision and back (what a frozen curve holds).
fn precision_round(precision: Precision, v: f64) -> f64 {
    match precision {
        Precision::F32 => v as f32 as f64,
        Precision::F64 => v,
    }
}

/// Runs `ens` on the batched engine with kernel variant `isa` through the `Engine` trait.
fn run_engine<T: Real, const W: usize>(isa: Isa, ens: &mut Ensemble) {
    let mut e = BatchedEngine::<T, W>::with_isa(isa).unwrap();
    e.load(ens, &Limits::default()).unwrap();
    let t_end = ens.t_end();
    for t in [0.3 * t_end, t_end] {
        let stop: Vec<u64> = (0..ens.len()).map(|i| ens.steps_at(i, t)).collect();
        e.advance(&stop, &mut ens.states).unwrap();
    }
    e.positions(&mut ens.batch).unwrap();
}

/// Bit patterns of positions and states, for exact comparisons.
fn bits(ens: &Ensemble, curves: &[usize]) -> Vec<u64> {
    let mut v = Vec::new();
    for &i in curves {
        for p in ens.batch.curve(i) {
            v.extend([p[0].to_bits(), p[1].to_bits()]);
        }
        let s = &ens.states[i];
        v.extend([s.step, s.status.code() as u64, s.status_step]);
        for q in [
            s.area,
            s.length,
            s.min_edge,
            s.max_edge,
            s.max_curvature,
            s.max_mesh_ratio,
        ] {
            v.push(q.to_bits());
        }
    }
    v
}

/// Every kernel variant this CPU runs (AVX-512, AVX2+FMA, baseline) gives the same bits:
/// the variants perform the same IEEE operations in the same order (no FMA contraction),
/// only on wider registers.
#[test]
fn kernel_variants_agree_bit_for_bit() {
    let isas: Vec<Isa> = [Isa::Avx512, Isa::Avx2, Isa::Baseline]
        .into_iter()
        .filter(|i| i.available())
        .collect();
    eprintln!("variants on this CPU: {isas:?}");
    let ens = random_ensemble(3, 60);
    let all: Vec<usize> = (0..ens.len()).collect();
    let mut base64 = ens.clone();
    run_engine::<f64, 8>(Isa::Baseline, &mut base64);
    let mut base32 = ens.clone();
    run_engine::<f32, 16>(Isa::Baseline, &mut base32);
    for &isa in &isas {
        let mut e = ens.clone();
        run_engine::<f64, 8>(isa, &mut e);
        assert!(
            bits(&e, &all) == bits(&base64, &all),
            "f64 {isa:?} differs from baseline"
        );
        let mut e = ens.clone();
        run_engine::<f32, 16>(isa, &mut e);
        assert!(
            bits(&e, &all) == bits(&base32, &all),
            "f32 {isa:?} differs from baseline"
        );
    }
    // The engine Solver uses picks the widest variant.
    assert_eq!(BatchedEngine::<f64, 8>::new().isa(), Isa::detect());
}

/// Healthy curves of `n` nodes: flowers and stars of varied size and position.
fn healthy(k: usize, n: usize) -> Vec<[f64; 2]> {
    let shape = if k.is_multiple_of(2) {
        Shape::Flower {
            radius: 1.0 + 0.05 * k as f64,
            amplitude: 0.1,
            petals: 3 + (k % 3) as u32,
        }
    } else {
        Shape::Star {
            seed: k as u64,
            modes: 3,
            amplitude: 0.2,
        }
    };
    shape
        .sample(n)
        .iter()
        .map(|p| [p[0] + k as f64, p[1] - 0.5 * k as f64])
        .collect()
}

/// Builds a batch of `n`-node curves from `kinds`: `'h'` healthy (numbered in order), `'n'`
/// a NaN coordinate, `'c'` a near-repeated node (an edge of 1e-4 of the mean, below the
/// collapse limit 1e-3: collapses in its first step), `'e'` a tiny circle that goes
/// extinct after a few steps, `'s'` a polygon on a line (singular system). Returns the ensemble and the indices of the healthy curves.
fn poisoned(kinds: &str, n: usize) -> (Ensemble, Vec<usize>) {
    let mut batch = Batch::new();
    let mut good = Vec::new();
    let mut k = 0;
    for (i, c) in kinds.chars().enumerate() {
        let p = match c {
            'h' => {
                good.push(i);
                k += 1;
                healthy(k - 1, n)
            }
            'n' => {
                let mut p = healthy(100, n);
                p[n / 3][0] = f64::NAN;
                p
            }
            'c' => {
                let mut p = Shape::paper_flower().sample(n);
                p[5] = [
                    p[4][0] + 1e-4 * (p[5][0] - p[4][0]),
                    p[4][1] + 1e-4 * (p[5][1] - p[4][1]),
                ];
                p
            }
            'e' => Shape::Circle {
                radius: 0.15,
                centre: [3.0, 3.0],
            }
            .sample(n),
            's' => (0..n).map(|j| [j as f64 / n as f64, 0.0]).collect(),
            _ => unreachable!(),
        };
        batch.push_unchecked(&p);
    }
    let h = 1.0 / n as f64;
    (Ensemble::uniform(batch, h * h, 40.0 * h * h).unwrap(), good)
}

/// A NaN curve, a collapsing curve, a vanishing curve and a singular one in chunks with
/// healthy curves: each gets its own status at the reference's step, and the healthy
/// curves are bit for bit what they are without the poisoned ones, both in the same lane
/// positions (poison replaced by healthy filler) and with the poison removed altogether
/// (every other lane shifted): nothing crosses lanes, so a lane's bits do not depend on
/// its position or its neighbours. Against the reference they agree within rounding.
#[test]
fn poisoned_curves_do_not_touch_their_neighbours() {
    let n = 40;
    // 20 curves of one J: full chunks (8 lanes in f64, 16 in f32) and a partial one of 4.
    let kinds = "hhhnhhchhhehhhhhshhn";
    for precision in [Precision::F64, Precision::F32] {
        let (ens, good) = poisoned(kinds, n);
        let mut fast = ens.clone();
        run(Backend::Cpu, precision, &mut fast);
        let mut reference = ens.clone();
        run(Backend::Reference, precision, &mut reference);
        compare(precision, &fast, &reference);
        let status = |c: char| match c {
            'h' => Status::Done,
            'n' => Status::Singular,
            'c' => Status::EdgeCollapse,
            'e' => Status::Extinct,
            's' => Status::Singular,
            _ => unreachable!(),
        };
        for (i, c) in kinds.chars().enumerate() {
            assert_eq!(
                fast.states[i].status,
                status(c),
                "{precision} curve {i} ({c})"
            );
        }
        assert!(
            fast.states[10].status_step > 1,
            "the tiny circle runs a few steps first"
        );
        // A curve frozen by a failed solve at its first step keeps its input exactly, bit
        // for bit, through all the steps its chunk still takes.
        for (i, c) in kinds.chars().enumerate() {
            if c == 'n' || c == 's' {
                let same = kept_input(&ens, &fast, i, precision);
                assert!(same, "{precision}: frozen curve {i} ({c}) moved");
            }
        }

        // Same lanes, poison replaced by healthy fillers.
        let mut b = Batch::new();
        for i in 0..ens.len() {
            if good.contains(&i) {
                b.push_unchecked(ens.batch.curve(i));
            } else {
                b.push_unchecked(&healthy(200 + i, n));
            }
        }
        let mut clean = Ensemble::uniform(b, ens.params[0].tau, ens.t_end()).unwrap();
        run(Backend::Cpu, precision, &mut clean);
        assert!(
            bits(&clean, &good) == bits(&fast, &good),
            "{precision}: healthy curves changed by their poisoned neighbours"
        );

        // Poison removed: the healthy curves move to other lanes.
        let mut b = Batch::new();
        for &i in &good {
            b.push_unchecked(ens.batch.curve(i));
        }
        let mut alone = Ensemble::uniform(b, ens.params[0].tau, ens.t_end()).unwrap();
        run(Backend::Cpu, precision, &mut alone);
        let alone_bits = bits(&alone, &(0..good.len()).collect::<Vec<_>>());
        assert!(
            alone_bits == bits(&fast, &good),
            "{precision}: healthy curves depend on their lane"
        );
    }
}

/// Whether curve `i` of `after` is its input in `before`, rounded to `precision`, bit for bit.
fn kept_input(before: &Ensemble, after: &Ensemble, i: usize, precision: Precision) -> bool {
    before
        .batch
        .curve(i)
        .iter()
        .zip(after.batch.curve(i))
        .all(|(p, q)| {
            let a = p.map(|v| precision_round(precision, v));
            a[0].to_bits() == q[0].to_bits() && a[1].to_bits() == q[1].to_bits()
        })
}

/// Curve-diffusion curves take W-lane chunks of their own (`backend::batched::diffusion`),
/// which run the scalar port `kernels::diffusion::step`'s operations on every lane, with
/// edge lengths `sqrt(dx^2 + dy^2)` where the port calls `hypot`. Against the reference:
/// the same steps and statuses, and positions within `64 J steps eps` of the curve's size
/// (one rounding of each edge length per step, amplified by the modest conditioning of
/// these small steps; measured far below with `BATCHED_TRACE=1`). Lanes do not mix: the
/// healthy curves are bit for bit what a run without the failing ones gives. The node
/// counts leave partial chunks (5 curves of J = 12 fill no chunk of 8 or 16 lanes; 19 of
/// J = 24 fill one f64 chunk and a part), the lanes run different numbers of steps over
/// several `advance` calls, and two curves fail their first solve amid healthy ones: two
/// coincident nodes (an edge of length zero, whose pivot is not finite) and a NaN
/// coordinate. Those end `singular` at step 1 with their input kept.
#[test]
fn curve_diffusion_chunks_match_the_reference() {
    let groups = [(12usize, 5usize), (24, 19), (7, 3), (40, 9)];
    let mut batch = Batch::new();
    let mut params = Vec::new();
    let mut failing = Vec::new();
    let mut k = 0;
    for (n, count) in groups {
        let h = std::f64::consts::TAU / n as f64;
        for c in 0..count {
            let mut p = healthy(k, n);
            if n == 24 && c == 6 {
                p[3] = p[2];
                failing.push(batch.len());
            }
            if n == 40 && c == 4 {
                p[10][1] = f64::NAN;
                failing.push(batch.len());
            }
            batch.push_unchecked(&p);
            let tau = 0.02 * (1.0 + (k % 4) as f64) * h.powi(4);
            let steps = 8 + (k % 13) as u64;
            params.push(
                CurveParams::new(tau, steps as f64 * tau)
                    .unwrap()
                    .with_flow(Flow::CurveDiffusion),
            );
            k += 1;
        }
    }
    let ens = Ensemble::new(batch, params).unwrap();
    let all: Vec<usize> = (0..ens.len()).collect();
    for precision in [Precision::F64, Precision::F32] {
        let mut fast = ens.clone();
        run(Backend::Cpu, precision, &mut fast);
        let mut reference = ens.clone();
        run(Backend::Reference, precision, &mut reference);
        let good: Vec<usize> = all
            .iter()
            .copied()
            .filter(|i| !failing.contains(i))
            .collect();
        let mut alone = Batch::new();
        for &i in &good {
            alone.push_unchecked(ens.batch.curve(i));
        }
        let alone_params = good.iter().map(|&i| ens.params[i]).collect();
        let mut alone = Ensemble::new(alone, alone_params).unwrap();
        run(Backend::Cpu, precision, &mut alone);
        let alone_bits = bits(&alone, &(0..good.len()).collect::<Vec<_>>());
        assert!(alone_bits == bits(&fast, &good), "{precision}: lanes mixed");
        let eps = precision.epsilon();
        for &i in &all {
            let (f, r) = (&fast.states[i], &reference.states[i]);
            assert_eq!(
                (f.step, f.status),
                (r.step, r.status),
                "{precision} curve {i}"
            );
            let n = ens.batch.nodes(i) as f64;
            let size = ens
                .batch
                .curve(i)
                .iter()
                .map(|p| p[0].abs().max(p[1].abs()))
                .fold(0.0, f64::max);
            let tol = 64.0 * n * f.step as f64 * eps * size;
            let diff = fast
                .batch
                .curve(i)
                .iter()
                .zip(reference.batch.curve(i))
                .map(|(p, q)| (p[0] - q[0]).abs().max((p[1] - q[1]).abs()))
                .fold(0.0, f64::max);
            if std::env::var_os("BATCHED_TRACE").is_some() {
                println!("{precision} curve {i}: {diff:.2e} (allowed {tol:.2e})");
            }
            assert!(
                diff <= tol || (failing.contains(&i) && f.step == 0),
                "{precision} curve {i} (J = {n}): {diff:e} > {tol:e}"
            );
            let s = &fast.states[i];
            if failing.contains(&i) {
                assert_eq!((s.status, s.status_step), (Status::Singular, 1), "{i}");
                let kept = kept_input(&ens, &fast, i, precision);
                assert!(kept, "{precision}: failed curve {i} moved");
            } else {
                assert_eq!(s.status, Status::Done, "{precision} curve {i}: {s:?}");
                assert_eq!(s.step, ens.params[i].steps, "{precision} curve {i}");
            }
        }
    }
}

/// The `bgn bench` machinery at tiny sizes (not timed): every backend and precision gives a
/// record or a reason, the ratio is against the reference of the same run, the JSON has
/// the documented fields, and the command line writes it.
#[test]
fn bench_machinery_smoke() {
    let cfg = BenchConfig {
        curves: vec![1, 20],
        nodes: vec![8],
        repeat_s: 0.002,
        repeats: 2,
        ..BenchConfig::quick()
    };
    let mut rows = 0;
    let report = bench::run(&cfg, &mut |row| {
        eprintln!("{}", bench::table_row(&row));
        rows += 1;
    });
    assert_eq!(rows, 4 * 3 * 2 * 2, "one row per flow and point");
    for flow in bench::BENCH_FLOWS {
        for backend in [Backend::Reference, Backend::Cpu] {
            for precision in [Precision::F32, Precision::F64] {
                for curves in [1, 20] {
                    let r = report
                        .records
                        .iter()
                        .find(|r| {
                            r.flow == flow.name()
                                && r.backend == backend
                                && r.precision == precision
                                && r.curves == curves
                        })
                        .unwrap_or_else(|| {
                            panic!("{flow} {backend} {precision} B = {curves} missing")
                        });
                    assert!(r.node_steps_per_s.is_finite() && r.node_steps_per_s > 0.0);
                    assert_eq!(r.repeat_s.len(), 2);
                    assert_eq!(r.forcing, flow.forcing());
                    let ratio = r.ratio_vs_reference.unwrap();
                    if backend == Backend::Reference {
                        assert_eq!(ratio, 1.0);
                    }
                    let vs_mcf = r.ratio_vs_mcf.unwrap();
                    if flow.is_mcf() {
                        assert_eq!(vs_mcf, 1.0);
                    }
                }
            }
        }
    }
    // The GPU rows are measured or say why not.
    let gpu_rows = report
        .records
        .iter()
        .filter(|r| r.backend == Backend::Gpu)
        .count()
        + report
            .skipped
            .iter()
            .filter(|s| s.backend == Backend::Gpu && !s.reason.is_empty())
            .count();
    assert_eq!(gpu_rows, 4 * 4);
    let json: serde_json::Value = serde_json::to_value(&report).unwrap();
    let rec = &json["records"][0];
    for key in [
        "flow",
        "ratio_vs_mcf",
        "backend",
        "precision",
        "curves",
        "nodes",
        "node_steps_per_s",
    ] {
        assert!(!rec[key].is_null(), "record lacks {key}");
    }
    for key in ["machine", "adapter", "threads"] {
        assert!(!json[key].is_null(), "report lacks {key}");
    }

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bench.json");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_bgn"))
        .args([
            "bench",
            "--quick",
            "--backend",
            "reference,cpu,gpu",
            "--curves",
            "3",
        ])
        .args(["--nodes", "5", "--flow", "mcf,curve_diffusion", "--json"])
        .arg(&path)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("machine:") && stdout.contains("adapter:"),
        "{stdout}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let recs = json["records"].as_array().unwrap();
    assert!(
        recs.iter()
            .any(|r| r["backend"] == "cpu" && r["precision"] == "f64")
    );
    assert!(recs.iter().all(|r| r["curves"] == 3 && r["nodes"] == 5));
    for flow in ["mcf", "curve_diffusion"] {
        assert!(
            recs.iter()
                .any(|r| r["flow"] == flow && r["backend"] == "cpu"),
            "{flow}"
        );
    }
    let bad = std::process::Command::new(env!("CARGO_BIN_EXE_bgn"))
        .args(["bench", "--quick", "--flow", "willmore"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert_eq!(bad.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("unknown flow `willmore`"), "{stderr}");
}

/// A curve with fewer than 3 nodes (only possible through `push_unchecked`) is a typed
/// error naming the curve, not a panic.
#[test]
fn too_few_nodes_is_a_typed_error() {
    let mut b = Batch::new();
    b.push(&healthy(0, 12)).unwrap();
    b.push_unchecked(&[[0.0, 0.0], [1.0, 0.0]]);
    let mut ens = Ensemble::uniform(b, 1e-3, 1e-2).unwrap();
    let err = Solver::new(Backend::Cpu, Precision::F64)
        .unwrap()
        .run(&mut ens, &RunConfig::default())
        .unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("curve 1") && msg.contains("at least 3"),
        "{msg}"
    );
}
