//! Ensemble sweeps: sweep files and their errors, the runner end to end on the
//! CPU backend, interruption and resumption, shards and their merge, failing curves, and
//! the `bgn` command line. Every test can fail if the feature is wrong.

use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use bgn_ensemble::backend::solver::Flow;
use bgn_ensemble::run::columns::{Schema, TABLES, cell_text};
use bgn_ensemble::run::ensemble::{ChunkSize, Outcome, Plan, Shard};
use bgn_ensemble::run::output::{self, OutDir, RunInfo, TableReader};
use bgn_ensemble::run::sweep::Format;
use bgn_ensemble::run::sweep::{DEFAULT_SWEEP, ShapeSpec, StepRule, Sweep};
use bgn_ensemble::{Backend, Precision, Shape, Solver};

const CSVS: [&str; 4] = [
    "summary.csv",
    "timeseries.csv",
    "final_polygons.csv",
    "snapshots.csv",
];

/// The default sweep made small: the same families, keys and ranges with fewer values and
/// J = 32, 64 instead of 64, 128, 192 (78 curves, about 1.3 M node-steps).
fn reduced_default() -> String {
    let mut s = DEFAULT_SWEEP.to_string();
    for (from, to) in [
        ("count = 288", "count = 6"),
        ("count = 16", "count = 4"),
        ("count = 7", "count = 3"),
        ("nodes = [64, 128, 192]", "nodes = [32, 64]"),
    ] {
        assert!(s.contains(from), "the default sweep no longer has `{from}`");
        s = s.replace(from, to);
    }
    s
}

fn cpu() -> Solver {
    Solver::new(Backend::Cpu, Precision::F64).unwrap()
}

/// Runs a shard of a sweep into `dir`; `stop_after` stops it after that many checkpoints
/// (as Ctrl-C does), `resume` continues the interrupted run saved in `dir`.
fn run_into(
    solver: &mut Solver,
    plan: &Plan,
    dir: &Path,
    shard: Shard,
    stop_after: Option<usize>,
    resume: bool,
) -> Outcome {
    run_chunked(
        solver,
        plan,
        dir,
        shard,
        stop_after,
        resume,
        ChunkSize::default(),
    )
}

/// Runs `plan` into `dir` on the CPU backend, stopped after every `stop_after` chunks and
/// resumed, until it completes; returns how many times it stopped (fewer than `limit`).
fn run_interrupted(
    plan: &Plan,
    dir: &Path,
    stop_after: usize,
    chunk: ChunkSize,
    limit: usize,
) -> usize {
    let mut resume = false;
    let mut stops = 0;
    loop {
        let o = run_chunked(
            &mut cpu(),
            plan,
            dir,
            Shard::WHOLE,
            Some(stop_after),
            resume,
            chunk,
        );
        if o.interrupted_at.is_none() {
            return stops;
        }
        stops += 1;
        resume = true;
        assert!(stops < limit, "no progress");
    }
}

/// [`run_into`] with chunks of at most `chunk.nodes` nodes.
fn run_chunked(
    solver: &mut Solver,
    plan: &Plan,
    dir: &Path,
    shard: Shard,
    stop_after: Option<usize>,
    resume: bool,
    chunk: ChunkSize,
) -> Outcome {
    let mut out = OutDir::lock(dir, "test").unwrap();
    let resume = resume.then(|| {
        let m = output::read_manifest(dir).unwrap();
        let saved = output::read_saved(dir, &m).unwrap();
        (m, saved)
    });
    let mut seen = 0usize;
    let info = RunInfo {
        backend: solver.backend(),
        adapter: solver.device(),
        precision: solver.precision(),
        positions: solver.positions(),
        sweep_file: "test".into(),
        format: plan.sweep.settings.format.unwrap_or_default(),
        outputs: plan.sweep.settings.outputs,
        chunk,
    };
    let finished = output::run(
        &mut out,
        solver,
        plan,
        shard,
        resume,
        &info,
        std::time::Instant::now(),
        &mut |_| {
            seen += 1;
            if stop_after.is_some_and(|k| seen >= k) {
                Flow::Stop
            } else {
                Flow::Continue
            }
        },
    )
    .unwrap();
    finished.outcome
}

/// `manifest.json` of `dir` as JSON (the keys other tools read), after checking that it
/// reads back as the typed [`output::Manifest`] and writes back to the same JSON.
fn manifest(dir: &Path) -> serde_json::Value {
    let typed = output::read_manifest(dir).unwrap();
    let raw: serde_json::Value = serde_json::from_str(&read(dir, "manifest.json")).unwrap();
    assert_eq!(serde_json::to_value(&typed).unwrap(), raw);
    raw
}

fn plan_of(text: &str, base: &Path) -> Plan {
    Plan::new(Sweep::parse(text).unwrap(), base)
}

fn read(dir: &Path, name: &str) -> String {
    std::fs::read_to_string(dir.join(name)).unwrap()
}

/// Rows of a CSV as maps from column name to field.
fn table(dir: &Path, name: &str) -> Vec<BTreeMap<String, String>> {
    let (head, rows) = output::read_table(dir, name).unwrap();
    rows.into_iter()
        .map(|r| {
            assert_eq!(r.len(), head.len(), "{name}: {r:?}");
            head.iter().cloned().zip(r).collect()
        })
        .collect()
}

fn f(row: &BTreeMap<String, String>, k: &str) -> f64 {
    row[k]
        .parse()
        .unwrap_or_else(|_| panic!("{k} = `{}`", row[k]))
}

// ---------------------------------------------------------------------------------------
// Sweep files

#[test]
fn sweep_expansion_products_ranges_and_counts() {
    let text = r#"
t_end = 0.5
tau = 1e-3
[[curves]]
shape = "flower"
nodes = [16, 32]
petals = { from = 3, count = 3 }
amplitude = { from = 0.0, to = 0.3, count = 4 }
[[curves]]
name = "fat ellipses"
shape = "ellipse"
b = { from = 0.5, to = 2.0, step = 0.5 }
a = 3
lambda = [0.5, 1.0]
[[curves]]
shape = "star"
seed = { from = 10, to = 40, count = 4 }
"#;
    let s = Sweep::parse(text).unwrap();
    assert_eq!(
        s.families.iter().map(|f| f.len).collect::<Vec<_>>(),
        vec![24, 8, 4]
    );
    let c = s.expand();
    assert_eq!(c.len(), 36);
    // Flower: nodes (written first) varies slowest, amplitude (written last) fastest.
    let flower = |i: usize| match &c[i].shape {
        ShapeSpec::Smooth {
            shape: Shape::Flower {
                petals, amplitude, ..
            },
            nodes,
        } => (*nodes, *petals, *amplitude),
        other => panic!("{other:?}"),
    };
    assert_eq!(flower(0), (16, 3, 0.0));
    assert_eq!(flower(1), (16, 3, 0.1));
    assert_eq!(flower(3), (16, 3, 0.3)); // the range ends exactly at `to`
    assert_eq!(flower(4), (16, 4, 0.0));
    assert_eq!(flower(11), (16, 5, 0.3));
    assert_eq!(flower(12), (32, 3, 0.0));
    assert_eq!(flower(23), (32, 5, 0.3));
    assert!(
        c[..24]
            .iter()
            .all(|c| c.step == StepRule::Tau(1e-3) && c.t_end == 0.5)
    );
    // Ellipse: b (first) slowest, then a (single), then lambda; defaults: nodes = 128.
    let ell: Vec<(f64, f64, StepRule)> = c[24..32]
        .iter()
        .map(|c| match &c.shape {
            ShapeSpec::Smooth {
                shape: Shape::Ellipse { a, b },
                nodes: 128,
            } => (*a, *b, c.step),
            other => panic!("{other:?}"),
        })
        .collect();
    assert_eq!(ell[0], (3.0, 0.5, StepRule::Lambda(0.5)));
    assert_eq!(ell[1], (3.0, 0.5, StepRule::Lambda(1.0)));
    assert_eq!(ell[7], (3.0, 2.0, StepRule::Lambda(1.0)));
    assert_eq!(c[24].name, "fat ellipses");
    assert_eq!(c[24].family, 1);
    assert_eq!(StepRule::Lambda(0.5).tau(128), 0.5 / 128.0 / 128.0);
    // Star: an integer linspace, defaults modes = 4, amplitude = 0.15.
    let seeds: Vec<u64> = c[32..]
        .iter()
        .map(|c| match &c.shape {
            ShapeSpec::Smooth {
                shape:
                    Shape::Star {
                        seed,
                        modes: 4,
                        amplitude,
                    },
                ..
            } if *amplitude == 0.15 => *seed,
            other => panic!("{other:?}"),
        })
        .collect();
    assert_eq!(seeds, vec![10, 20, 30, 40]);
    assert_eq!(c[32].name, "star");
    // Defaults are filled in in the sweep as run.
    let j = s.to_json();
    assert_eq!(j["curves"][2]["modes"], 4);
    // A range is recorded as written (a million seeds stay one line), with the counts.
    assert_eq!(
        j["curves"][1]["b"],
        serde_json::json!({"from": 0.5, "step": 0.5, "to": 2.0})
    );
    assert_eq!(j["curves"][1]["curves"], 8);
    assert_eq!(j["output_every"], 0.5 / 16.0);
    assert_eq!(j["total_curves"], 36);
    // Output times: every t_end / 16 up to t_end.
    let times = s.output_times();
    assert_eq!(times.len(), 16);
    assert_eq!(*times.last().unwrap(), 0.5);
}

/// Every error names the key with its line and column (1-based, in characters).
#[test]
fn sweep_errors_name_key_line_and_column() {
    let flower = "[[curves]]\nshape = \"flower\"\n";
    // (sweep text, key, line, the text the error points at in that line, message)
    let t = |rest: &str| format!("t_end = 0.1\n{flower}{rest}");
    let cases: Vec<(String, &str, usize, &str, &str)> = vec![
        (
            format!("t_end = 0.1\ncolour = 3\n{flower}"),
            "colour",
            2,
            "colour",
            "unknown key `colour`",
        ),
        (
            "t_end = 0.1\n[[curves]]\nshape = \"ellipse\"\npetals = 5\n".into(),
            "curves[0].petals",
            4,
            "petals",
            "unknown key `petals` for shape `ellipse`",
        ),
        (
            format!("t_end = 0.1\npositions = \"f16\"\n{flower}"),
            "positions",
            2,
            "\"f16\"",
            "unknown positions `f16` (expected f32, f64 or fixed)",
        ),
        (
            t("nodes = \"many\"\n"),
            "curves[0].nodes",
            4,
            "\"many\"",
            "expected an integer, found a string",
        ),
        (
            t("nodes = [64, 96.5]\n"),
            "curves[0].nodes[1]",
            4,
            "96.5",
            "expected an integer, found a float",
        ),
        (
            t("amplitude = []\n"),
            "curves[0].amplitude",
            4,
            "[]",
            "empty list",
        ),
        (
            t("amplitude = { from = 0.0, to = 0.2, count = 0 }\n"),
            "curves[0].amplitude.count",
            4,
            "0 }",
            "empty range: count = 0",
        ),
        (
            t("petals = { from = 5, to = 3 }\n"),
            "curves[0].petals.to",
            4,
            "3 }",
            "empty range: to = 3 is below from = 5",
        ),
        (
            t("nodes = 2\n"),
            "curves[0].nodes",
            4,
            "2",
            "must be at least 3",
        ),
        (
            t("amplitude = 1.0\n"),
            "curves[0].amplitude",
            4,
            "1.0",
            "|amplitude| < 1",
        ),
        (
            t("amplitude = { from = 0.5, to = 1.5, count = 3 }\n"),
            "curves[0].amplitude",
            4,
            "{",
            "range value must satisfy |amplitude| < 1",
        ),
        (
            "t_end = 0.1\n[[curves]]\nshape = \"star\"\namplitude = -0.1\n".into(),
            "curves[0].amplitude",
            4,
            "-0.1",
            "must lie in [0, 1)",
        ),
        (
            format!("t_end = 0.1\ntau = 0\n{flower}"),
            "tau",
            2,
            "0",
            "must be finite and > 0, found 0",
        ),
        (
            format!("t_end = -1.0\n{flower}"),
            "t_end",
            1,
            "-1.0",
            "must be finite and > 0",
        ),
        (
            t("lambda = 1.0\ntau = [1e-4, 2e-4]\n"),
            "curves[0].tau",
            5,
            "tau",
            "give either `lambda` or `tau`, not both",
        ),
        (
            format!("t_end = [0.1, 0.2]\n{flower}"),
            "t_end",
            1,
            "[",
            "only keys inside a [[curves]] family are swept",
        ),
        (flower.to_string(), "t_end", 1, "[[", "missing"),
        (
            "t_end = 0.1\n[[curves]]\nnodes = 64\n".into(),
            "curves[0].shape",
            2,
            "[[curves]]",
            "missing: every family needs `shape",
        ),
        (
            "t_end = 0.1\n[[curves]]\nshape = \"blob\"\n".into(),
            "curves[0].shape",
            3,
            "\"blob\"",
            "unknown shape `blob`",
        ),
        (
            "t_end = 0.1\n[[curves]]\nshape = \"file\"\n".into(),
            "curves[0].path",
            2,
            "[[curves]]",
            "missing: shape `file` needs `path`",
        ),
        (
            t("petals = { from = 3, to = 4, count = 3 }\n"),
            "curves[0].petals",
            4,
            "{",
            "range value 3.5 is not an integer",
        ),
        (
            t("petals = { start = 3, count = 3 }\n"),
            "curves[0].petals.start",
            4,
            "start",
            "unknown range key `start`",
        ),
        (
            "t_end = 0.1\nbackend = \"tpu\"\n".into(),
            "backend",
            2,
            "\"tpu\"",
            "unknown backend `tpu`",
        ),
        (
            "t_end = 0.1\n".into(),
            "curves",
            2,
            "",
            "give at least one [[curves]]",
        ),
        (
            t("amplitude = 0.1 0.2\n"),
            "",
            4,
            "0.1 0.2",
            "TOML syntax error",
        ),
    ];
    for (text, key, line, anchor, message) in cases {
        // The column of `anchor` in the line: where the error must point.
        let in_line = text.split('\n').nth(line - 1).unwrap();
        let at = in_line
            .find(anchor)
            .unwrap_or_else(|| panic!("{anchor} in {in_line}"));
        let column = in_line[..at].chars().count() + 1;
        let e = Sweep::parse(&text).expect_err(&text);
        assert_eq!(
            (e.key.as_str(), e.line, e.column),
            (key, line, column),
            "\n{text}\n-> {e}"
        );
        assert!(e.message.contains(message), "\n{text}\n-> {e}");
        let shown = e.to_string();
        assert!(
            shown.contains(&format!("line {line}, column {column}")),
            "{shown}"
        );
        if !key.is_empty() {
            assert!(shown.contains(&format!("`{key}`")), "{shown}");
        }
    }
}

/// The built-in default has the size the README promises: at least 2,000 curves and
/// 0.5 - 0.8 G node-steps (sized for under a minute at ~25 M node-steps/s on 2 cores).
#[test]
fn default_sweep_size() {
    let plan = Plan::new(Sweep::default_sweep(), Path::new("."));
    assert_eq!(plan.len(), 2037);
    assert!(plan.curves.iter().all(|c| c.is_valid()));
    let ids: Vec<usize> = (0..plan.len()).collect();
    let work = plan.work(&ids) as f64;
    assert!((0.5e9..0.8e9).contains(&work), "{work}");
    let families: Vec<&str> = plan
        .sweep
        .families
        .iter()
        .map(|f| f.shape.as_str())
        .collect();
    assert_eq!(families, ["circle", "flower", "ellipse", "star"]);
}

// ---------------------------------------------------------------------------------------
// End to end

/// Bound on the area-law error `E(t) = A(t) - (A_0 - 2 pi t)` of a BGN run: the leading
/// terms in space and time, each attained by the discrete circle.
///
/// The regular J-gon of circumradius `r` (exterior angles `theta = 2 pi / J`) stays
/// regular, and solving the BGN system for its radial increment gives
/// `r' = r / (1 + x)`, `x = tau / (r cos(theta/2))^2`, so one step changes its area
/// `A = J r^2 sin(theta) / 2` by `A ((1 + x)^-2 - 1) = -2 x A + A x^2 (3 + 2x)/(1 + x)^2`,
/// with `2 x A = 2 tau J tan(theta/2)`. Against the exact `-2 pi tau`:
/// - space: `J 2 tan(theta/2) - 2 pi`, i.e. at every node the lumped curvature
///   `l_j kappa_j = 2 tan(theta_j/2)` against the turning angle `theta_j`. In general
///   `g(th) = 2 tan(th/2) - th` has `g(th)/th` increasing, `|theta_j| <= theta_max ~
///   kappa_max h_max` and `sum_j |theta_j| <= kappa_max L`: a rate error of at most
///   `kappa_max L g(theta_max) / theta_max` (= `kappa L theta^2 / 12 + ...`, O(h^2));
/// - time: `A x^2 (3 + 2x)/(1 + x)^2 <= 3 A x^2 ~ 3 pi tau^2 kappa^2` per step (for every
///   `tau`; `pi tau^2 kappa^2` is the area of the polygon of increments, the rest the
///   implicit curvature `kappa^{m+1}`), `3 pi tau kappa^2` per unit time. In general we
///   use `3 tau (kappa_max^2 L)^2 / (4 pi)`: the circle's value (`kappa^2 L = 2 pi / r`),
///   and elsewhere the same terms (`|A(d)| <= P(d)^2 / (4 pi)` by the isoperimetric
///   inequality, `P(d) ~ tau int kappa^2 ds <= tau kappa_max^2 L`). O(h^2) for
///   `tau = lambda h^2`.
///
/// `kappa_max`, `L` and `h_max <= L q / (J - 1 + q)` (mesh ratio `q`, since
/// `L >= h_max + (J - 1) h_max / q`) are read from the time series; the bound is `t` times
/// the largest rate seen at the output times. Of the two terms only the larger one applies
/// to a circle (they have opposite signs there), which leaves the margin that the
/// curvature's variation between output times needs.
fn area_law_bound(rows: &[&BTreeMap<String, String>], nodes: usize, tau: f64, t: f64) -> f64 {
    let j = nodes as f64;
    let mut rate: f64 = 0.0;
    // (At t = 0 the curvature is the polygon's own, `diagnostics::curvature`.)
    for r in rows {
        let (l, q, k) = (f(r, "length"), f(r, "mesh_ratio"), f(r, "max_curvature"));
        let h_max = l * q / (j - 1.0 + q);
        let th = (k * h_max).min(3.0);
        let space = k * l * (2.0 * (th / 2.0).tan() - th) / th;
        let time = 3.0 * tau * (k * k * l).powi(2) / (4.0 * PI);
        rate = rate.max(space + time);
    }
    t * rate
}

#[test]
fn reduced_default_sweep_end_to_end_on_the_cpu() {
    let dir = tempfile::tempdir().unwrap();
    let plan = plan_of(&reduced_default(), dir.path());
    assert_eq!(plan.len(), 78);
    let out = run_into(&mut cpu(), &plan, dir.path(), Shard::WHOLE, None, false);
    assert!(out.interrupted_at.is_none());
    let d = dir.path();

    // Files and their columns.
    let header = |name: &str| read(d, name).lines().next().unwrap().to_string();
    assert_eq!(
        header("summary.csv"),
        bgn_ensemble::run::columns::SUMMARY.names().join(",")
    );
    // The documented core columns, in their order.
    assert!(header("summary.csv").starts_with(
        "curve_id,family,shape,radius,centre_x,centre_y,a,b,petals,amplitude,seed,modes,path,\
         reverse,nodes,tau,steps,status,t,area,length,mesh_ratio,max_mesh_ratio,\
         area_law_error,extinction_time_estimate,a0_over_2pi,"
    ));
    assert_eq!(
        header("timeseries.csv"),
        "curve_id,t,area,length,mesh_ratio,max_curvature"
    );
    assert_eq!(header("final_polygons.csv"), "curve_id,node,x,y");
    for p in ["snapshots", "area", "area_law_error", "mesh_ratio"] {
        let svg = read(d, &format!("plots/{p}.svg"));
        assert!(svg.starts_with("<svg") && svg.contains("</svg>"), "{p}");
    }
    let leftovers: Vec<_> = std::fs::read_dir(d)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
    assert!(!d.join("state.csv").exists());

    let manifest = self::manifest(d);
    assert_eq!(manifest["complete"], true);
    assert_eq!(manifest["backend"], "cpu");
    assert_eq!(manifest["precision"], "f64");
    assert_eq!(manifest["curves"], 78);
    assert_eq!(manifest["version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(manifest["sweep"]["curves"][3]["seed"]["count"], 6);
    assert_eq!(manifest["sweep"]["format"], "csv");
    assert_eq!(manifest["format"], "csv");
    let tables = &manifest["tables"];
    for name in CSVS {
        let bytes = std::fs::metadata(d.join(name)).unwrap().len();
        assert_eq!(tables[name]["bytes"], bytes, "{name}");
        let rows = read(d, name).lines().count() as u64 - 1;
        assert_eq!(tables[name]["rows"], rows, "{name}");
    }
    assert!(manifest["node_steps_per_s"].as_f64().unwrap() > 0.0);
    assert!(manifest["wall_s"].is_number());

    let summary = table(d, "summary.csv");
    let series = table(d, "timeseries.csv");
    let polygons = table(d, "final_polygons.csv");
    assert_eq!(summary.len(), 78);
    let counts = &manifest["counts"];
    let total: u64 = counts
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert_eq!(total, 78);

    let mut extinct = 0;
    for (id, row) in summary.iter().enumerate() {
        assert_eq!(row["curve_id"], id.to_string());
        let status = row["status"].as_str();
        // The default sweep is all smooth, well-resolved curves: none may fail.
        assert!(
            status == "done" || status == "extinct",
            "curve {id}: {status}"
        );
        let nodes: usize = row["nodes"].parse().unwrap();
        let tau = f(row, "tau");
        let t = f(row, "t");
        // tau = lambda / J^2 with lambda = 1 and steps = ceil(t_end / tau).
        assert_eq!(tau, 1.0 / (nodes * nodes) as f64);
        let steps: u64 = row["steps"].parse().unwrap();
        assert_eq!(steps, (0.1 / tau - 1e-9).ceil() as u64);
        let mine: Vec<&BTreeMap<String, String>> = series
            .iter()
            .filter(|r| r["curve_id"] == row["curve_id"])
            .collect();
        assert_eq!(f(mine[0], "t"), 0.0);
        assert_eq!(f(mine[0], "area"), f(row, "area0"));
        assert_eq!(f(mine.last().unwrap(), "t"), t);
        assert!(mine.windows(2).all(|w| f(w[0], "t") < f(w[1], "t")));
        // BGN is unconditionally stable: the length never increases (SPEC §3), up to the
        // rounding of a sum of J edge lengths, J eps L.
        for w in mine.windows(2) {
            let (l0, l1) = (f(w[0], "length"), f(w[1], "length"));
            assert!(
                l1 <= l0 * (1.0 + nodes as f64 * f64::EPSILON),
                "curve {id}: {l0} -> {l1}"
            );
        }
        assert_eq!(
            polygons
                .iter()
                .filter(|r| r["curve_id"] == row["curve_id"])
                .count(),
            nodes
        );
        // The area law within its O(h^2) bound (derived at `area_law_bound`) for every
        // curve, done or extinct.
        let err = f(row, "area_law_error");
        assert_eq!(err, f(row, "area") - (f(row, "area0") - 2.0 * PI * t));
        let bound = area_law_bound(&mine, nodes, tau, t);
        assert!(
            err.abs() <= bound,
            "curve {id} ({} J={nodes}): |A - (A0 - 2 pi t)| = {err:e} > bound {bound:e}",
            row["shape"]
        );
        if status == "extinct" {
            extinct += 1;
            assert!(t < 0.1);
            let (est, a0) = (f(row, "extinction_time_estimate"), f(row, "a0_over_2pi"));
            assert_eq!(a0, f(row, "area0") / (2.0 * PI));
            assert_eq!(est, t + f(row, "area") / (2.0 * PI));
            // Extinct: the area fell below max(1e-3 A0, 4 pi tau) (cpu::update::classify).
            assert!(f(row, "area") < (1e-3 * f(row, "area0")).max(4.0 * PI * tau));
        } else {
            assert_eq!(row["extinction_time_estimate"], "");
            assert_eq!(row["a0_over_2pi"], "");
            assert_eq!(row["steps"], row["status_step"]);
        }
    }
    // The smallest circles (R^2 / 2 = 0.045 < 0.1) and the thinnest ellipses vanish.
    assert!(extinct >= 4, "{extinct}");
    assert_eq!(counts["extinct"], extinct);

    // Every curve that ran has its J nodes in final_polygons, in order.
    for row in &summary {
        if row["t"].is_empty() {
            continue;
        }
        let id = &row["curve_id"];
        let nodes: Vec<&BTreeMap<String, String>> =
            polygons.iter().filter(|p| &p["curve_id"] == id).collect();
        assert_eq!(nodes.len().to_string(), row["nodes"], "curve {id}");
        assert!(
            nodes
                .iter()
                .enumerate()
                .all(|(j, p)| p["node"] == j.to_string())
        );
    }
    let _ = out;
}

/// A circle's summary against the exact flow: `R(t) = sqrt(R_0^2 - 2t)`.
#[test]
fn circle_summary_follows_the_exact_flow() {
    let dir = tempfile::tempdir().unwrap();
    let text = "t_end = 0.25\n[[curves]]\nshape = \"circle\"\nradius = 1.0\nnodes = 128\n";
    let plan = plan_of(text, dir.path());
    run_into(&mut cpu(), &plan, dir.path(), Shard::WHOLE, None, false);
    let row = &table(dir.path(), "summary.csv")[0];
    let t = f(row, "t");
    let r = (1.0 - 2.0 * t).sqrt();
    // The length of the regular J-gon of circumradius R(t), 2 J R sin(pi/J), is
    // 2 pi R (1 - (pi/J)^2/6): a relative O(h^2) = 1e-4 difference; the polygon's own
    // O(h^2 + tau) error is of the same size, so 1e-3 relative bounds both.
    assert!(
        (f(row, "length") - 2.0 * PI * r).abs() < 1e-3 * 2.0 * PI * r,
        "{row:?}"
    );
    assert_eq!(row["status"], "done");
    assert!(f(row, "max_mesh_ratio") < 1.0 + 1e-9);
}

// ---------------------------------------------------------------------------------------
// No lost work, beyond one machine

#[test]
fn interrupt_and_resume_equal_an_uninterrupted_run() {
    let whole = tempfile::tempdir().unwrap();
    let parts = tempfile::tempdir().unwrap();
    let text = reduced_default();
    let plan = plan_of(&text, whole.path());
    run_into(&mut cpu(), &plan, whole.path(), Shard::WHOLE, None, false);

    // Stop after 3 output times, resume and stop again after 9, resume to the end.
    let out = run_into(
        &mut cpu(),
        &plan,
        parts.path(),
        Shard::WHOLE,
        Some(3),
        false,
    );
    let t_stop = out.interrupted_at.expect("stopped early");
    let m = manifest(parts.path());
    assert_eq!(m["complete"], false);
    assert_eq!(m["interrupted_at"], t_stop);
    assert!(parts.path().join("resume/state.csv").exists());
    let s = table(parts.path(), "summary.csv");
    let interrupted = s.iter().filter(|r| r["status"] == "interrupted").count();
    assert!(interrupted > 60, "{interrupted}");
    // Interrupted curves report their current time, before t_end.
    assert!(
        s.iter()
            .filter(|r| r["status"] == "interrupted")
            .all(|r| f(r, "t") <= t_stop && f(r, "t") < 0.1)
    );
    let again = run_into(&mut cpu(), &plan, parts.path(), Shard::WHOLE, Some(9), true);
    assert!(again.interrupted_at.unwrap() > t_stop);
    let done = run_into(&mut cpu(), &plan, parts.path(), Shard::WHOLE, None, true);
    assert!(done.interrupted_at.is_none());
    assert!(!parts.path().join("resume").exists());
    for name in CSVS {
        assert!(
            read(whole.path(), name) == read(parts.path(), name),
            "{name} differs after interrupt and resume"
        );
    }
    // A complete run cannot be resumed.
    let m = output::read_manifest(parts.path()).unwrap();
    assert!(output::read_saved(parts.path(), &m).is_err());

    // In f32 too: the f32 positions and states pass through f64 files exactly.
    let f32 = || Solver::new(Backend::Cpu, Precision::F32).unwrap();
    let (w32, p32) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    run_into(&mut f32(), &plan, w32.path(), Shard::WHOLE, None, false);
    run_into(&mut f32(), &plan, p32.path(), Shard::WHOLE, Some(6), false);
    run_into(&mut f32(), &plan, p32.path(), Shard::WHOLE, None, true);
    for name in CSVS {
        assert!(
            read(w32.path(), name) == read(p32.path(), name),
            "f32: {name}"
        );
    }
    assert!(read(w32.path(), "summary.csv") != read(whole.path(), "summary.csv"));
}

#[test]
fn shards_merged_equal_the_whole_run() {
    let whole = tempfile::tempdir().unwrap();
    let text = reduced_default();
    let plan = plan_of(&text, whole.path());
    run_into(&mut cpu(), &plan, whole.path(), Shard::WHOLE, None, false);

    let n = 3;
    let dirs: Vec<tempfile::TempDir> = (0..n).map(|_| tempfile::tempdir().unwrap()).collect();
    let mut all: Vec<usize> = Vec::new();
    let mut loads = Vec::new();
    for (k, d) in dirs.iter().enumerate() {
        let shard = Shard {
            index: k + 1,
            count: n,
        };
        let ids = plan.shard_ids(shard);
        loads.push(plan.work(&ids));
        all.extend(&ids);
        run_into(&mut cpu(), &plan, d.path(), shard, None, false);
    }
    // Every curve in exactly one shard; the slices are balanced to within the costliest
    // curve (the longest-processing-time rule guarantees that).
    all.sort_unstable();
    assert_eq!(all, (0..plan.len()).collect::<Vec<_>>());
    let biggest = (0..plan.len())
        .map(|i| plan.curves[i].cost())
        .max()
        .unwrap();
    let (lo, hi) = (loads.iter().min().unwrap(), loads.iter().max().unwrap());
    assert!(hi - lo <= biggest, "{loads:?}, biggest curve {biggest}");

    // A shard interrupted and resumed equals the uninterrupted shard.
    let cut = tempfile::tempdir().unwrap();
    let two = Shard { index: 2, count: n };
    run_into(&mut cpu(), &plan, cut.path(), two, Some(4), false);
    assert_eq!(manifest(cut.path())["shard"], "2/3");
    run_into(&mut cpu(), &plan, cut.path(), two, None, true);
    for name in CSVS {
        assert!(
            read(cut.path(), name) == read(dirs[1].path(), name),
            "shard 2/3: {name}"
        );
    }

    let merged = tempfile::tempdir().unwrap();
    // Shards may come in any order.
    let paths: Vec<PathBuf> = dirs.iter().rev().map(|d| d.path().to_path_buf()).collect();
    output::merge(&paths, &mut OutDir::lock(merged.path(), "test").unwrap()).unwrap();
    for name in CSVS {
        assert!(
            read(whole.path(), name) == read(merged.path(), name),
            "{name} of the merged shards differs from the whole run"
        );
    }
    for p in ["snapshots", "area", "area_law_error", "mesh_ratio"] {
        let name = format!("plots/{p}.svg");
        assert_eq!(
            read(whole.path(), &name),
            read(merged.path(), &name),
            "{name}"
        );
    }
    let m = manifest(merged.path());
    let w = manifest(whole.path());
    assert_eq!(m["counts"], w["counts"]);
    assert_eq!(m["node_steps"], w["node_steps"]);
    assert_eq!(m["merged_from"].as_array().unwrap().len(), n);
    // A missing shard is an error that says what is missing.
    let e = output::merge(
        &paths[..2],
        &mut OutDir::lock(&merged.path().join("x"), "test").unwrap(),
    )
    .unwrap_err();
    assert!(
        e.to_string().contains("do not make up a whole sweep"),
        "{e}"
    );
}

/// Chunks of a few curves (bounded memory) give the very bytes of one chunk, and so do
/// stops every few output times, landing inside chunks and between them, each resumed.
#[test]
fn chunked_and_resumed_runs_equal_the_whole_run() {
    let whole = tempfile::tempdir().unwrap();
    let text = reduced_default();
    let plan = plan_of(&text, whole.path());
    run_into(&mut cpu(), &plan, whole.path(), Shard::WHOLE, None, false);
    let chunk = ChunkSize {
        nodes: 300,
        ..ChunkSize::default()
    };
    let chunked = tempfile::tempdir().unwrap();
    let out = run_chunked(
        &mut cpu(),
        &plan,
        chunked.path(),
        Shard::WHOLE,
        None,
        false,
        chunk,
    );
    assert!(out.chunks > 10, "{} chunks", out.chunks);
    let parts = tempfile::tempdir().unwrap();
    let stops = run_interrupted(&plan, parts.path(), 7, chunk, 100);
    assert!(stops > 10, "{stops} stops");
    for dir in [chunked.path(), parts.path()] {
        for name in CSVS
            .iter()
            .chain(&["plots/area.svg", "plots/snapshots.svg"])
        {
            assert!(read(whole.path(), name) == read(dir, name), "{name}");
        }
    }
    assert_eq!(
        manifest(parts.path())["node_steps"],
        manifest(whole.path())["node_steps"]
    );
}

/// The rows of a table file of either format as CSV text lines (header first).
fn lines_of(dir: &Path, table: &'static Schema, format: Format) -> Vec<String> {
    let path = dir.join(format!("{}.{}", table.name, format.extension()));
    let mut r = TableReader::open(&path, table, format).unwrap();
    let mut out = vec![table.names().join(",")];
    while let Some(b) = r.next_block(1000).unwrap() {
        for row in 0..b.len() {
            let cells: Vec<String> = (0..table.columns.len())
                .map(|c| cell_text(b.cell(c, row)))
                .collect();
            out.push(cells.join(","));
        }
    }
    out
}

/// Parquet holds the very values of CSV, typed (every cell of every table equal once
/// written as CSV text); its shards merge and its interrupted runs resume to the same.
#[test]
fn parquet_tables_hold_the_csv_values_and_merge_and_resume() {
    let text = reduced_default();
    let base = tempfile::tempdir().unwrap();
    let csv_plan = plan_of(&text, base.path());
    let pq_plan = plan_of(&format!("format = \"parquet\"\n{text}"), base.path());
    let csv_dir = tempfile::tempdir().unwrap();
    run_into(
        &mut cpu(),
        &csv_plan,
        csv_dir.path(),
        Shard::WHOLE,
        None,
        false,
    );
    let pq = tempfile::tempdir().unwrap();
    run_into(&mut cpu(), &pq_plan, pq.path(), Shard::WHOLE, None, false);
    assert!(!pq.path().join("summary.csv").exists());
    for t in TABLES {
        let want: Vec<String> = read(csv_dir.path(), &format!("{}.csv", t.name))
            .lines()
            .map(String::from)
            .collect();
        assert!(
            lines_of(pq.path(), t, Format::Parquet) == want,
            "{}",
            t.name
        );
    }
    assert_eq!(manifest(pq.path())["format"], "parquet");
    // Shards merged, and a run stopped twice and resumed, give the same tables.
    let shards: Vec<tempfile::TempDir> = (0..2).map(|_| tempfile::tempdir().unwrap()).collect();
    for (k, d) in shards.iter().enumerate() {
        let shard = Shard {
            index: k + 1,
            count: 2,
        };
        run_into(&mut cpu(), &pq_plan, d.path(), shard, None, false);
    }
    let paths: Vec<PathBuf> = shards.iter().map(|d| d.path().to_path_buf()).collect();
    let merged = tempfile::tempdir().unwrap();
    output::merge(&paths, &mut OutDir::lock(merged.path(), "test").unwrap()).unwrap();
    let parts = tempfile::tempdir().unwrap();
    let chunk = ChunkSize {
        nodes: 500,
        ..ChunkSize::default()
    };
    run_chunked(
        &mut cpu(),
        &pq_plan,
        parts.path(),
        Shard::WHOLE,
        Some(5),
        false,
        chunk,
    );
    run_chunked(
        &mut cpu(),
        &pq_plan,
        parts.path(),
        Shard::WHOLE,
        Some(30),
        true,
        chunk,
    );
    run_chunked(
        &mut cpu(),
        &pq_plan,
        parts.path(),
        Shard::WHOLE,
        None,
        true,
        chunk,
    );
    for t in TABLES {
        let want = lines_of(pq.path(), t, Format::Parquet);
        assert!(
            lines_of(merged.path(), t, Format::Parquet) == want,
            "merged {}",
            t.name
        );
        assert!(
            lines_of(parts.path(), t, Format::Parquet) == want,
            "resumed {}",
            t.name
        );
    }
    assert_eq!(
        read(merged.path(), "plots/area.svg"),
        read(pq.path(), "plots/area.svg")
    );
}

/// A smooth shape whose sampled polygon fails its checks (a circle of radius 1e-320: its
/// nodes round to repeated points) is rejected when its chunk is built, by name and
/// reason, and the other curves run.
#[test]
fn a_degenerate_smooth_curve_is_rejected_and_the_others_run() {
    let dir = tempfile::tempdir().unwrap();
    let text = "t_end = 0.01\n[[curves]]\nshape = \"circle\"\nradius = [1.0, 1e-320]\nnodes = 32\n";
    let plan = plan_of(text, dir.path());
    run_into(&mut cpu(), &plan, dir.path(), Shard::WHOLE, None, false);
    let s = table(dir.path(), "summary.csv");
    assert_eq!(s[0]["status"], "done");
    assert!(
        s[1]["status"].starts_with("failed: invalid input: polygon"),
        "{}",
        s[1]["status"]
    );
    assert_eq!(s[1]["t"], "");
    let m = manifest(dir.path());
    assert_eq!(m["counts"]["failed: invalid input"], 1);
    assert!(!read(dir.path(), "final_polygons.csv").contains("\n1,"));
}

/// `outputs` writes only the tables named; `save_at` alone gives only its times (and the
/// end time) as output times.
#[test]
fn outputs_and_save_at_choose_what_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let text = "t_end = 0.05\nsave_at = [0.01, 0.02]\noutputs = [\"summary\", \"timeseries\"]\n\
                [[curves]]\nshape = \"circle\"\nradius = [1.0, 2.0]\nnodes = 32\n";
    let plan = plan_of(text, dir.path());
    run_into(&mut cpu(), &plan, dir.path(), Shard::WHOLE, None, false);
    let d = dir.path();
    assert!(d.join("summary.csv").exists() && d.join("timeseries.csv").exists());
    for gone in ["final_polygons.csv", "snapshots.csv", "plots"] {
        assert!(!d.join(gone).exists(), "{gone}");
    }
    let rows = table(d, "timeseries.csv");
    // t = 0, the two save_at times, the end time and the last step (just past it): 5 rows
    // per curve, each within a step tau = 1/32^2 of its time.
    for id in ["0", "1"] {
        let t: Vec<f64> = rows
            .iter()
            .filter(|r| r["curve_id"] == id)
            .map(|r| f(r, "t"))
            .collect();
        assert_eq!(t.len(), 5, "{t:?}");
        let tau = 1.0 / 1024.0;
        for (got, want) in t.iter().zip([0.0, 0.01, 0.02, 0.05, 0.05]) {
            assert!((got - want).abs() < tau, "{t:?}");
        }
    }
    assert_eq!(
        manifest(d)["outputs"],
        serde_json::json!(["summary", "timeseries"])
    );
}

/// `bgn merge` checks every shard's tables against its manifest and its summary: a table
/// cut short, or a curve's rows missing, is refused with the file and what is wrong.
#[test]
fn merge_refuses_damaged_shards() {
    let text = reduced_default();
    let base = tempfile::tempdir().unwrap();
    let plan = plan_of(&text, base.path());
    let dirs: Vec<tempfile::TempDir> = (0..2).map(|_| tempfile::tempdir().unwrap()).collect();
    for (k, d) in dirs.iter().enumerate() {
        run_into(
            &mut cpu(),
            &plan,
            d.path(),
            Shard {
                index: k + 1,
                count: 2,
            },
            None,
            false,
        );
    }
    let paths: Vec<PathBuf> = dirs.iter().map(|d| d.path().to_path_buf()).collect();
    let merge = || {
        let out = tempfile::tempdir().unwrap();
        output::merge(&paths, &mut OutDir::lock(out.path(), "test").unwrap())
            .map(|_| ())
            .map_err(|e| e.to_string())
    };
    assert_eq!(merge(), Ok(()));
    let ts = dirs[1].path().join("timeseries.csv");
    let good = std::fs::read_to_string(&ts).unwrap();
    // Cut inside the last value.
    std::fs::write(&ts, &good[..good.len() - 4]).unwrap();
    let e = merge().unwrap_err();
    assert!(
        e.contains("timeseries.csv") && e.contains("its manifest says"),
        "{e}"
    );
    // A manifest without sizes (an older bgn) still gets every row checked: the cut value
    // does not parse, and a curve's missing polygon rows are found against its summary.
    let m = dirs[1].path().join("manifest.json");
    let mut json: serde_json::Value =
        serde_json::from_str(&read(dirs[1].path(), "manifest.json")).unwrap();
    json.as_object_mut().unwrap().remove("tables");
    std::fs::write(&m, serde_json::to_string_pretty(&json).unwrap()).unwrap();
    let e = merge().unwrap_err();
    assert!(
        e.contains("timeseries.csv") && e.contains("cut short"),
        "{e}"
    );
    std::fs::write(&ts, &good).unwrap();
    let fp = dirs[1].path().join("final_polygons.csv");
    let poly = read(dirs[1].path(), "final_polygons.csv");
    let second_curve = poly
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .to_string();
    let kept: Vec<&str> = poly
        .lines()
        .enumerate()
        .filter(|(n, l)| {
            *n == 0 || !(l.starts_with(&format!("{second_curve},")) && l.contains(",5,"))
        })
        .map(|(_, l)| l)
        .collect();
    std::fs::write(&fp, kept.join("\n") + "\n").unwrap();
    let e = merge().unwrap_err();
    assert!(
        e.contains("final_polygons.csv") && e.contains(&format!("curve {second_curve}:")),
        "{e}"
    );
}

// ---------------------------------------------------------------------------------------
// Failing curves

fn write_polygon(dir: &Path, name: &str, pts: &[[f64; 2]]) {
    let text: String = pts.iter().map(|p| format!("{},{}\n", p[0], p[1])).collect();
    std::fs::write(dir.join(name), format!("x,y\n{text}")).unwrap();
}

const FAILING_SWEEP: &str = r#"
t_end = 0.05
lambda = 1.0
[[curves]]
shape = "circle"
nodes = 32
[[curves]]
shape = "file"
path = ["spike.csv", "clockwise.csv", "bowtie.csv", "missing.csv"]
[[curves]]
shape = "file"
path = "clockwise.csv"
reverse = true
[[curves]]
shape = "ellipse"
nodes = 32
"#;

fn failing_inputs(dir: &Path) {
    // A square with two nodes 1e-9 apart: the stiffness 1/|h| of that edge ties them
    // together and the edge collapses (below 1e-3 of the mean edge) in the first step.
    write_polygon(
        dir,
        "spike.csv",
        &[[0.0, 0.0], [1e-9, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]],
    );
    let square_cw: Vec<[f64; 2]> = (0..16)
        .map(|j| {
            let th = -2.0 * PI * j as f64 / 16.0;
            [th.cos(), th.sin()]
        })
        .collect();
    write_polygon(dir, "clockwise.csv", &square_cw);
    write_polygon(
        dir,
        "bowtie.csv",
        &[[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]],
    );
}

#[test]
fn failing_curves_do_not_stop_the_sweep_and_say_why() {
    let dir = tempfile::tempdir().unwrap();
    failing_inputs(dir.path());
    let plan = plan_of(FAILING_SWEEP, dir.path());
    let out_dir = dir.path().join("out");
    run_into(&mut cpu(), &plan, &out_dir, Shard::WHOLE, None, false);
    let s = table(&out_dir, "summary.csv");
    let status: Vec<&str> = s.iter().map(|r| r["status"].as_str()).collect();
    assert_eq!(status[0], "done");
    assert_eq!(status[1], "failed: edge collapsed");
    assert_eq!(s[1]["status_step"], "1");
    assert!(
        status[2].starts_with("failed: invalid input: polygon is clockwise"),
        "{}",
        status[2]
    );
    assert!(status[2].contains("reverse = true"), "{}", status[2]);
    assert!(
        status[3].starts_with("failed: invalid input: polygon is self-intersecting"),
        "{}",
        status[3]
    );
    assert!(
        status[4].starts_with("failed: invalid input: cannot read polygon file")
            && status[4].contains("missing.csv"),
        "{}",
        status[4]
    );
    // The reversed file runs, and so does the curve after all the failures.
    assert_eq!(status[5], "done");
    assert_eq!(s[5]["reverse"], "true");
    assert_eq!(status[6], "done");
    // Invalid curves have no results; the collapsed one reports where it stopped.
    for r in &s[2..5] {
        assert_eq!(r["area"], "");
        assert_eq!(r["t"], "");
    }
    assert_eq!(f(&s[1], "t"), f(&s[1], "tau"));
    let m = manifest(&out_dir);
    assert_eq!(m["counts"]["failed: invalid input"], 3);
    assert_eq!(m["counts"]["failed: edge collapsed"], 1);
    assert_eq!(m["counts"]["done"], 3);
    assert_eq!(m["complete"], true);
}

// ---------------------------------------------------------------------------------------
// The command line

fn bgn() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bgn"))
}

/// Runs `bgn args...` in `dir` to completion.
fn bgn_in(dir: impl AsRef<Path>, args: &[&str]) -> std::process::Output {
    bgn().args(args).current_dir(dir).output().unwrap()
}

#[test]
fn cli_exit_status_errors_and_strict() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // example-sweep prints the default, which parses and has >= 2000 curves.
    let ex = bgn().arg("example-sweep").output().unwrap();
    assert!(ex.status.success());
    let text = String::from_utf8(ex.stdout).unwrap();
    assert_eq!(text, DEFAULT_SWEEP);
    assert!(Sweep::parse(&text).unwrap().len() >= 2000);

    // An invalid sweep: exit status 2, the message names the file, key, line and column.
    std::fs::write(
        d.join("bad.toml"),
        "t_end = 0.1\n[[curves]]\nshape = \"flower\"\nnodes = 2\n",
    )
    .unwrap();
    let o = bgn_in(d, &["run", "bad.toml", "--backend", "cpu", "--quiet"]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("bad.toml: line 4, column 9: key `curves[0].nodes`: must be at least 3"),
        "{err}"
    );
    assert!(!d.join("bgn-out").exists());

    // Failed curves: exit 0 (the run completed), 1 with --strict.
    failing_inputs(d);
    std::fs::write(d.join("failing.toml"), FAILING_SWEEP).unwrap();
    let o = bgn_in(
        d,
        &["run", "failing.toml", "--backend", "cpu", "--out", "plain"],
    );
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let table_out = String::from_utf8_lossy(&o.stdout);
    assert!(table_out.contains("failed: edge collapsed"), "{table_out}");
    assert!(table_out.contains("node-steps/s"), "{table_out}");
    let o = bgn_in(
        d,
        &[
            "run",
            "failing.toml",
            "--backend",
            "cpu",
            "--strict",
            "--quiet",
            "--out",
            "s",
        ],
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(o.stdout.is_empty(), "--quiet prints no table");
    // The paths are relative to the sweep file, not to the working directory.
    let o = bgn_in(
        d.join("plain"),
        &[
            "run",
            "failing.toml",
            "--backend",
            "cpu",
            "--quiet",
            "--out",
            "elsewhere",
        ],
    );
    assert_eq!(o.status.code(), Some(2), "failing.toml is not in plain/");
    let o = bgn_in(
        d.join("plain"),
        &[
            "run",
            "../failing.toml",
            "--backend",
            "cpu",
            "--quiet",
            "--out",
            "x",
        ],
    );
    assert_eq!(o.status.code(), Some(0));
    assert_eq!(
        read(&d.join("plain/x"), "summary.csv"),
        read(&d.join("plain"), "summary.csv")
    );
    // Shards through the command line, merged by `bgn merge`, equal the single run.
    for k in 1..=2 {
        let o = bgn()
            .args(["run", "failing.toml", "--backend", "cpu", "--quiet"])
            .args(["--shard", &format!("{k}/2"), "--out", &format!("shard{k}")])
            .current_dir(d)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(0));
    }
    let o = bgn_in(d, &["merge", "shard2", "shard1", "--out", "merged"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for name in CSVS {
        assert!(
            read(&d.join("merged"), name) == read(&d.join("plain"), name),
            "{name}"
        );
    }
    let o = bgn_in(d, &["merge", "shard1", "--out", "m1"]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "one shard of two is not a whole sweep"
    );
    // The enum flags list their values in the help and reject others (clap's message).
    let help = bgn_in(d, &["run", "--help"]);
    let help = String::from_utf8_lossy(&help.stdout);
    for v in ["reference", "cpu", "gpu", "f32", "f64"] {
        assert!(help.contains(v), "{help}");
    }
    assert!(help.contains("ossible values"), "{help}");
    let o = bgn_in(d, &["run", "--backend", "tpu"]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("tpu") && err.contains("gpu"), "{err}");
    // A bad shard is an input error.
    let o = bgn_in(d, &["run", "--shard", "4/3"]);
    assert_eq!(o.status.code(), Some(2));
}

/// Ctrl-C (SIGINT) stops the run with exit status 130, and
/// `--resume` finishes it with the same files as an uninterrupted run.
#[cfg(unix)]
#[test]
fn cli_sigint_then_resume_equals_an_uninterrupted_run() {
    use std::io::{BufRead, BufReader};
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // About 40 M node-steps over 64 output times: each output time is ~0.05 s of work or
    // more, so the signal always arrives well before the end.
    let text = "t_end = 0.1\noutput_every = 0.0015625\n[[curves]]\nshape = \"flower\"\n\
                petals = [3, 5]\namplitude = { from = 0.05, to = 0.2, count = 6 }\nnodes = 128\n";
    std::fs::write(d.join("s.toml"), text).unwrap();
    let whole = d.join("whole");
    let plan = plan_of(text, d);
    run_into(&mut cpu(), &plan, &whole, Shard::WHOLE, None, false);

    // Ctrl-C (SIGINT, exit 130) in one chunk; SIGTERM (scancel, preemption: exit 143) with
    // chunks of 4 curves, so the stop may come in a later chunk.
    for (signal, code, chunk_nodes) in [("-INT", 130, None), ("-TERM", 143, Some("512"))] {
        let out = format!("cut{code}");
        let mut cmd = bgn();
        cmd.args(["run", "s.toml", "--backend", "cpu", "--out", &out])
            .current_dir(d)
            .stderr(Stdio::piped())
            .stdout(Stdio::null());
        if let Some(n) = chunk_nodes {
            cmd.env("BGN_CHUNK_NODES", n);
        }
        let mut child = cmd.spawn().unwrap();
        let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
        // Wait for the first progress line (stderr is a pipe: plain lines).
        for line in lines.by_ref() {
            if line.unwrap().starts_with("progress:") {
                break;
            }
        }
        // While it runs, a second run into the same directory is refused by name.
        let o = bgn_in(
            d,
            &[
                "run",
                "s.toml",
                "--backend",
                "cpu",
                "--out",
                &out,
                "--quiet",
            ],
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(
            err.contains("is in use by `bgn run s.toml --backend cpu --out")
                && err.contains(&format!("pid {}", child.id())),
            "{err}"
        );
        let kill = Command::new("kill")
            .args([signal, &child.id().to_string()])
            .status()
            .unwrap();
        assert!(kill.success());
        let rest: Vec<String> = lines.map_while(Result::ok).collect();
        let status = child.wait().unwrap();
        assert_eq!(status.code(), Some(code), "{signal}: {rest:?}");
        assert!(rest.iter().any(|l| l.contains("--resume")), "{rest:?}");
        let cut = d.join(&out);
        let m = manifest(&cut);
        assert_eq!(m["complete"], false);
        assert!(read(&cut, "summary.csv").contains(",interrupted,"));
        // Running into the interrupted directory without --resume is refused.
        let o = bgn_in(
            d,
            &[
                "run",
                "s.toml",
                "--backend",
                "cpu",
                "--out",
                &out,
                "--quiet",
            ],
        );
        assert_eq!(o.status.code(), Some(2));
        assert!(String::from_utf8_lossy(&o.stderr).contains("--resume"));
        let o = bgn_in(d, &["run", "--resume", &out, "--quiet"]);
        assert_eq!(
            o.status.code(),
            Some(0),
            "{}",
            String::from_utf8_lossy(&o.stderr)
        );
        for name in CSVS {
            assert!(
                read(&whole, name) == read(&cut, name),
                "{name} differs after {signal} and --resume"
            );
        }
        let m = manifest(&cut);
        assert_eq!(m["runs"].as_array().unwrap().len(), 2);
        assert!(!cut.join("resume").exists());
    }
}

/// The output directory never lies: a run killed (`kill -9`) while it would replace an
/// older complete run leaves that run whole, manifest and tables; its temporary files go
/// with the next run; an unwritable `--out` is refused before any computation.
#[test]
fn a_killed_run_leaves_the_old_complete_run_whole() {
    use std::io::{BufRead, BufReader};
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let small = "t_end = 0.01\n[[curves]]\nshape = \"circle\"\nradius = [1.0, 2.0]\nnodes = 32\n";
    let long = "t_end = 0.1\noutput_every = 0.0015625\n[[curves]]\nshape = \"flower\"\n\
                amplitude = { from = 0.05, to = 0.2, count = 6 }\nnodes = 128\n";
    std::fs::write(d.join("small.toml"), small).unwrap();
    std::fs::write(d.join("long.toml"), long).unwrap();
    let o = bgn_in(
        d,
        &[
            "run",
            "small.toml",
            "--backend",
            "cpu",
            "--out",
            "o",
            "--quiet",
        ],
    );
    assert_eq!(o.status.code(), Some(0));
    let before: Vec<String> = CSVS.iter().map(|n| read(&d.join("o"), n)).collect();
    let manifest_before = read(&d.join("o"), "manifest.json");

    let mut child = bgn()
        .args(["run", "long.toml", "--backend", "cpu", "--out", "o"])
        .current_dir(d)
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    for line in lines.by_ref() {
        if line.unwrap().starts_with("progress:") {
            break;
        }
    }
    child.kill().unwrap();
    child.wait().unwrap();
    // The old run is still exactly there, and says so.
    assert_eq!(read(&d.join("o"), "manifest.json"), manifest_before);
    for (n, b) in CSVS.iter().zip(&before) {
        assert!(
            read(&d.join("o"), n) == *b,
            "{n} changed under a complete manifest"
        );
    }
    let temporaries = |p: &Path| {
        std::fs::read_dir(p)
            .unwrap()
            .filter(|e| {
                e.as_ref()
                    .unwrap()
                    .file_name()
                    .to_string_lossy()
                    .contains(".tmp-")
            })
            .count()
    };
    assert!(
        temporaries(&d.join("o")) > 0,
        "the killed run wrote under temporary names"
    );
    let o = bgn_in(
        d,
        &[
            "run",
            "small.toml",
            "--backend",
            "cpu",
            "--out",
            "o",
            "--quiet",
        ],
    );
    assert_eq!(o.status.code(), Some(0));
    assert_eq!(temporaries(&d.join("o")), 0);

    // An --out that cannot be a directory is refused at once, naming it.
    std::fs::write(d.join("file"), "x").unwrap();
    let o = bgn_in(
        d,
        &["run", "long.toml", "--backend", "cpu", "--out", "file/sub"],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("file/sub"), "{err}");
    // Refused before the plan (whose line says how much work it is) or any step.
    assert!(
        !err.contains("planned") && !err.contains("progress"),
        "{err}"
    );
}

// ---------------------------------------------------------------------------------------
// GPU against CPU

/// The GPU backend gives the same `summary.csv` as the CPU backend (statuses and step
/// counts equal, numbers within the f32 bound). Runs wherever a GPU adapter exists
/// (lavapipe in CI); under `CI=true` a missing GPU backend is a failure, not a skip.
#[test]
fn gpu_and_cpu_backends_give_the_same_summary() {
    let gpu = match Solver::new(Backend::Gpu, Precision::F32) {
        Ok(s) => s,
        Err(e) => {
            if std::env::var("CI").is_ok_and(|v| v == "true") {
                panic!("CI=true but the GPU backend cannot start: {e}");
            }
            eprintln!("skipping the GPU comparison: {e}");
            return;
        }
    };
    let text = "t_end = 0.05\n[[curves]]\nshape = \"flower\"\npetals = [3, 5]\n\
                amplitude = [0.1, 0.25]\nnodes = [32, 64]\n[[curves]]\nshape = \"star\"\n\
                seed = { from = 0, count = 4 }\nnodes = 48\n[[curves]]\nshape = \"circle\"\n\
                radius = 0.25\nnodes = 64\n";
    let (g, c) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let plan = plan_of(text, g.path());
    let mut gpu = gpu;
    run_into(&mut gpu, &plan, g.path(), Shard::WHOLE, None, false);
    run_into(&mut cpu(), &plan, c.path(), Shard::WHOLE, None, false);
    let (sg, sc) = (
        table(g.path(), "summary.csv"),
        table(c.path(), "summary.csv"),
    );
    assert_eq!(sg.len(), sc.len());
    for (a, b) in sg.iter().zip(&sc) {
        let id = &a["curve_id"];
        for k in ["status", "nodes", "tau", "steps"] {
            assert_eq!(a[k], b[k], "curve {id}: {k}");
        }
        if a["status"] != "done" {
            continue;
        }
        // f32 vs f64: the measured node deviation of the f32 BGN step is 8e-7 after 416
        // steps at J = 64 (PLATFORM.md, growing faster than the step count); allow
        // delta = 1e-5 (a 12x margin) per node. The area moves by at most L delta, the
        // length by at most 2 J delta.
        let delta = 1e-5;
        let l = f(b, "length");
        let j: f64 = b["nodes"].parse().unwrap();
        assert_eq!(a["t"], b["t"], "curve {id}");
        assert!(
            (f(a, "area") - f(b, "area")).abs() <= l * delta,
            "curve {id}: area"
        );
        assert!(
            (f(a, "length") - l).abs() <= 2.0 * j * delta,
            "curve {id}: length"
        );
        assert!(
            (f(a, "area_law_error") - f(b, "area_law_error")).abs() <= l * delta,
            "curve {id}: area law"
        );
    }
}

// ---------------------------------------------------------------------------------------
// Flows (SPEC §7) in a sweep

/// Curves of all four flows in one sweep (24 curves, a few hundred thousand node-steps).
const MIXED_FLOWS: &str = r#"
t_end = 0.01
lambda = 0.5
output_every = 0.001

[[curves]]
name = "three flows"
shape = "flower"
petals = [3, 5]
amplitude = 0.1
nodes = [32, 64]
flow = ["mcf", "area_preserving", "curve_diffusion"]

[[curves]]
name = "forced"
shape = "circle"
radius = 1.0
nodes = [32, 64]
flow = "forced"
forcing = [0.5, 1.0, 2.0]

[[curves]]
shape = "ellipse"
nodes = 32
"#;

/// The header of `summary.csv` of every sweep that sets no `flow` (as it always was).
const OLD_SUMMARY_HEADER: &str = "curve_id,family,shape,radius,centre_x,centre_y,a,b,petals,\
amplitude,seed,modes,path,reverse,nodes,tau,steps,status,t,area,length,mesh_ratio,\
max_mesh_ratio,area_law_error,extinction_time_estimate,a0_over_2pi,name,lambda,t_end,\
status_step,area0,max_curvature";

#[test]
fn a_sweep_without_flow_keeps_the_summary_schema() {
    use bgn_ensemble::run::columns::{SUMMARY, SUMMARY_FLOWS};
    assert_eq!(SUMMARY.names().join(","), OLD_SUMMARY_HEADER);
    // The flow columns come after every other one.
    assert_eq!(
        SUMMARY_FLOWS.names().join(","),
        format!("{OLD_SUMMARY_HEADER},flow,forcing,area_drift")
    );
    let dir = tempfile::tempdir().unwrap();
    let plan = plan_of(
        "t_end = 0.01\n[[curves]]\nshape = \"flower\"\nnodes = 32\n",
        dir.path(),
    );
    assert!(std::ptr::eq(plan.summary, &SUMMARY));
    run_into(&mut cpu(), &plan, dir.path(), Shard::WHOLE, None, false);
    let text = read(dir.path(), "summary.csv");
    assert_eq!(text.lines().next().unwrap(), OLD_SUMMARY_HEADER);
    let m = read(dir.path(), "manifest.json");
    assert!(!m.contains("\"flow\"") && !m.contains("\"forcing\""), "{m}");
}

#[test]
fn curves_of_every_flow_run_in_one_sweep() {
    use bgn_ensemble::run::columns::SUMMARY_FLOWS;
    let dir = tempfile::tempdir().unwrap();
    let plan = plan_of(MIXED_FLOWS, dir.path());
    assert!(std::ptr::eq(plan.summary, &SUMMARY_FLOWS));
    run_into(&mut cpu(), &plan, dir.path(), Shard::WHOLE, None, false);
    let text = read(dir.path(), "summary.csv");
    assert_eq!(
        text.lines().next().unwrap(),
        SUMMARY_FLOWS.names().join(",")
    );
    let rows = table(dir.path(), "summary.csv");
    assert_eq!(rows.len(), 12 + 6 + 1);
    let count = |flow: &str| rows.iter().filter(|r| r["flow"] == flow).count();
    assert_eq!(
        [
            count("mcf"),
            count("forced"),
            count("area_preserving"),
            count("curve_diffusion")
        ],
        [4 + 1, 6, 4, 4]
    );
    for r in &rows {
        let id = &r["curve_id"];
        assert_eq!(r["status"], "done", "curve {id}: {r:?}");
        let flow = r["flow"].as_str();
        // `forcing` only for the forced flow.
        assert_eq!(r["forcing"].is_empty(), flow != "forced", "curve {id}");
        // The law of mean curvature flow only for its curves; the area drift only for the
        // flows that keep the area, and small there.
        assert_eq!(r["area_law_error"].is_empty(), flow != "mcf", "curve {id}");
        let keeps = matches!(flow, "area_preserving" | "curve_diffusion");
        assert_eq!(r["area_drift"].is_empty(), !keeps, "curve {id}");
        if keeps {
            let drift = f(r, "area_drift");
            assert_eq!(drift, f(r, "area") - f(r, "area0"), "curve {id}");
            assert!(
                drift.abs() < 5e-3 * f(r, "area0"),
                "curve {id}: drift {drift}"
            );
        }
        if flow == "mcf" {
            // The area shrinks at about 2 pi.
            let rate = (f(r, "area0") - f(r, "area")) / f(r, "t");
            assert!(
                (rate - 2.0 * PI).abs() < 0.05 * 2.0 * PI,
                "curve {id}: {rate}"
            );
        }
        if flow == "forced" {
            // A circle obeys R' = F - 1/R: R from the area against the ODE (Heun steps).
            let force = f(r, "forcing");
            let (t, mut radius) = (f(r, "t"), 1.0f64);
            let n = 1000;
            let h = t / n as f64;
            let rhs = |r: f64| force - 1.0 / r;
            for _ in 0..n {
                let k1 = rhs(radius);
                let k2 = rhs(radius + h * k1);
                radius += 0.5 * h * (k1 + k2);
            }
            let from_area = (f(r, "area") / f(r, "area0")).sqrt();
            assert!(
                (from_area - radius).abs() < 2e-3,
                "curve {id}: F = {force}, R = {from_area}, the ODE {radius}"
            );
        }
    }
    // The forcing is swept in order.
    let forcings: Vec<f64> = rows
        .iter()
        .filter(|r| r["flow"] == "forced")
        .map(|r| f(r, "forcing"))
        .collect();
    assert_eq!(forcings, [0.5, 1.0, 2.0, 0.5, 1.0, 2.0]);
    // The area-law plot draws the mcf curves only and says so.
    let svg = read(dir.path(), "plots/area_law_error.svg");
    assert!(svg.contains("curves of other flows left out"), "{svg}");
    // The manifest keeps the keys as written.
    let m = manifest(dir.path());
    assert_eq!(m["sweep"]["curves"][1]["flow"], "forced");
    assert_eq!(
        m["sweep"]["curves"][1]["forcing"],
        serde_json::json!([0.5, 1.0, 2.0])
    );
}

#[test]
fn a_mixed_flow_sweep_resumes_and_merges_to_the_same_bytes() {
    let whole = tempfile::tempdir().unwrap();
    let plan = plan_of(MIXED_FLOWS, whole.path());
    run_into(&mut cpu(), &plan, whole.path(), Shard::WHOLE, None, false);
    // Interrupted twice (in small chunks, so that some stops fall between chunks) and
    // resumed.
    let chunk = ChunkSize {
        nodes: 200,
        ..ChunkSize::default()
    };
    let parts = tempfile::tempdir().unwrap();
    let stops = run_interrupted(&plan, parts.path(), 4, chunk, 200);
    assert!(stops > 2, "{stops} stops");
    for name in CSVS
        .iter()
        .chain(&["plots/area.svg", "plots/area_law_error.svg"])
    {
        assert!(
            read(whole.path(), name) == read(parts.path(), name),
            "{name} differs after interrupt and resume"
        );
    }
    // Shards merged.
    let dirs: Vec<tempfile::TempDir> = (0..2).map(|_| tempfile::tempdir().unwrap()).collect();
    for (k, d) in dirs.iter().enumerate() {
        let shard = Shard {
            index: k + 1,
            count: 2,
        };
        run_into(&mut cpu(), &plan, d.path(), shard, None, false);
    }
    let merged = tempfile::tempdir().unwrap();
    let paths: Vec<PathBuf> = dirs.iter().map(|d| d.path().to_path_buf()).collect();
    output::merge(&paths, &mut OutDir::lock(merged.path(), "test").unwrap()).unwrap();
    for name in CSVS
        .iter()
        .chain(&["plots/area.svg", "plots/area_law_error.svg"])
    {
        assert!(
            read(whole.path(), name) == read(merged.path(), name),
            "{name} of the merged shards differs from the whole run"
        );
    }
}

#[test]
fn a_mixed_flow_sweep_in_parquet_holds_the_csv_values() {
    use bgn_ensemble::run::columns::SUMMARY_FLOWS;
    let csv = tempfile::tempdir().unwrap();
    let pq = tempfile::tempdir().unwrap();
    run_into(
        &mut cpu(),
        &plan_of(MIXED_FLOWS, csv.path()),
        csv.path(),
        Shard::WHOLE,
        None,
        false,
    );
    let text = format!("format = \"parquet\"\n{MIXED_FLOWS}");
    let plan = plan_of(&text, pq.path());
    run_into(&mut cpu(), &plan, pq.path(), Shard::WHOLE, Some(5), false);
    run_into(&mut cpu(), &plan, pq.path(), Shard::WHOLE, None, true);
    assert_eq!(
        lines_of(csv.path(), &SUMMARY_FLOWS, Format::Csv),
        lines_of(pq.path(), &SUMMARY_FLOWS, Format::Parquet)
    );
}

/// The example sweep of every flow parses, sets its flow, and `flows-all.toml` runs.
#[test]
fn the_example_sweeps_of_the_flows_run() {
    let examples = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples");
    for (file, flows) in [
        ("flow-forced.toml", &["forced"][..]),
        ("flow-area-preserving.toml", &["area_preserving"][..]),
        ("flow-curve-diffusion.toml", &["curve_diffusion"][..]),
        (
            "flows-all.toml",
            &["mcf", "area_preserving", "curve_diffusion", "forced"][..],
        ),
    ] {
        let sweep = Sweep::parse(&read(&examples, file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert!(sweep.sets_flow(), "{file}");
        let names: std::collections::BTreeSet<&str> =
            sweep.expand().iter().map(|c| c.flow.name()).collect();
        assert_eq!(names, flows.iter().copied().collect(), "{file}");
    }
    let dir = tempfile::tempdir().unwrap();
    let plan = plan_of(&read(&examples, "flows-all.toml"), dir.path());
    run_into(&mut cpu(), &plan, dir.path(), Shard::WHOLE, None, false);
    let rows = table(dir.path(), "summary.csv");
    assert!(rows.iter().all(|r| r["status"] == "done"), "{rows:?}");
}
