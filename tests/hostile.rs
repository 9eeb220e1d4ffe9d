//! Hostile input: every value, file and flag ends in a result or a clear message, never a
//! hang, an overflow or a panic.
//!
//! - the cases of issue 13, each through the `bgn` binary: exit 2 with a message naming
//!   the key or file, the value and the limit, well within the 10 s the issue allows
//!   (each command is killed after 10 s, which fails the test);
//! - results that used to be silently wrong: steps below 1, repeated output rows;
//! - a stop between output times: slices of steps change no number, and a run stopped by
//!   Ctrl-C in the middle of its only output interval resumes to the same files;
//! - "never panics" as a property (proptest): generated sweep files, TOML values, CSV
//!   polygons and command lines end in a result or a typed error.

use std::cell::Cell;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use bgn_ensemble::backend::solver::{Flow, RunConfig};
use bgn_ensemble::model::curve::{Batch, validate_polygon};
use bgn_ensemble::model::shapes::parse_polygon_csv;
use bgn_ensemble::model::state::Ensemble;
use bgn_ensemble::run::ensemble::{self, ChunkSize, Plan, Shard};
use bgn_ensemble::run::limits::{self, Budget};
use bgn_ensemble::run::sweep::Sweep;
use bgn_ensemble::{Backend, Precision, Shape, Solver};
use proptest::prelude::*;

/// Runs `bgn args...` in `dir`, killed after 10 s (the bound for every case).
fn bgn(dir: &Path, args: &[&str]) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_bgn"))
        .args(args)
        .current_dir(dir)
        .env_remove("BGN_CHUNK_NODES")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let started = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        if started.elapsed() > Duration::from_secs(10) {
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            panic!(
                "`bgn {}` did not end within 10 s; stderr: {}",
                args.join(" "),
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Asserts exit status 2 and a stderr with every one of `words`, and no panic.
fn refused(o: &Output, words: &[&str]) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    for w in words {
        assert!(err.contains(w), "`{w}` missing from: {err}");
    }
}

const CIRCLE: &str = "[[curves]]\nshape = \"circle\"\nnodes = 16\n";

/// Writes `text` as `name` in `dir` and runs it on the CPU into `out-<name>`.
fn run_sweep(dir: &Path, name: &str, text: &str, extra: &[&str]) -> Output {
    std::fs::write(dir.join(name), text).unwrap();
    let out = format!("out-{name}");
    let mut args = vec!["run", name, "--backend", "cpu", "--out", &out];
    args.extend_from_slice(extra);
    bgn(dir, &args)
}

#[test]
fn every_quantity_is_bounded_before_use() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // output_every = 1e-300 used to fill memory making the grid of output times.
    let o = run_sweep(
        d,
        "every.toml",
        &format!("t_end = 0.01\noutput_every = 1e-300\n{CIRCLE}"),
        &[],
    );
    refused(&o, &["`output_every`", "1e-300", "100000"]);
    // 10^608 steps used to saturate to 2^64 - 1 and fail as "singular" with exit 0.
    let o = run_sweep(
        d,
        "steps.toml",
        &format!("t_end = 1e308\ntau = 1e-300\n{CIRCLE}"),
        &[],
    );
    refused(&o, &["curve 0", "steps per curve", "4294967295"]);
    // A range of 4e299 values used to wrap its count and panic.
    let o = run_sweep(
        d,
        "range.toml",
        "t_end = 0.01\n[[curves]]\nshape = \"circle\"\nradius = { from = 0.1, to = 0.5, step = 1e-300 }\n",
        &[],
    );
    refused(&o, &["curves[0].radius", "4.0000e299 values", "10000000"]);
    // 2^20 nodes x 10^4 curves: over the nodes of a run, refused before anything is built.
    let o = run_sweep(
        d,
        "nodes.toml",
        "t_end = 1e-9\ntau = 1e-9\n[[curves]]\nshape = \"star\"\nnodes = 1048576\n\
         seed = { from = 0, count = 10000 }\n",
        &[],
    );
    refused(&o, &["nodes per run", "4294967296", "--shard"]);
    // The node-step budget, and the flag that raises it.
    let text = format!("t_end = 0.1\ntau = 1e-5\n{CIRCLE}");
    let o = run_sweep(d, "budget.toml", &text, &["--max-node-steps", "1000"]);
    refused(&o, &["1.6000e5 node-steps", "--max-node-steps"]);
    let o = run_sweep(d, "budget.toml", &text, &["--max-node-steps", "1000000"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    // Star modes are held as coefficients: 4e9 of them used to fill memory; a u32 key
    // beyond 2^32 in a list used to panic when the sweep was expanded.
    let o = run_sweep(
        d,
        "modes.toml",
        "t_end = 0.01\n[[curves]]\nshape = \"star\"\nmodes = 4000000000\n",
        &[],
    );
    refused(&o, &["curves[0].modes", "at most 65536"]);
    let o = run_sweep(
        d,
        "petals.toml",
        "t_end = 0.01\n[[curves]]\nshape = \"flower\"\npetals = [3, 5000000000]\n",
        &[],
    );
    refused(&o, &["curves[0].petals[1]", "at most 1048576"]);
    // bench sizes whose product overflows used to wrap past the node limit and abort.
    let o = bgn(
        d,
        &[
            "bench",
            "--quick",
            "--curves",
            "4294967296",
            "--nodes",
            "64",
        ],
    );
    refused(&o, &["--curves 4294967296"]);
    let o = bgn(d, &["bench", "--quick", "--nodes", "4294967296"]);
    refused(&o, &["--nodes 4294967296", "2^20"]);
    // bgn paper --lambda 1e-20 used to overflow a capacity.
    let o = bgn(d, &["paper", "--case", "flower", "--lambda", "1e-20"]);
    refused(&o, &["steps per curve"]);
}

#[test]
fn files_and_directories_are_checked_before_use() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    #[cfg(unix)]
    {
        std::os::unix::fs::symlink("/dev/zero", d.join("zero.toml")).unwrap();
        let o = bgn(d, &["run", "zero.toml", "--out", "o"]);
        refused(&o, &["zero.toml", "not a regular file"]);
        // A file curve that is /dev/zero fails alone; the other curve runs.
        let o = run_sweep(
            d,
            "zfile.toml",
            &format!("t_end = 0.001\n[[curves]]\nshape = \"file\"\npath = \"/dev/zero\"\n{CIRCLE}"),
            &["--quiet"],
        );
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(0), "{err}");
        assert!(
            err.contains("1 of 2 curves failed")
                && err.contains("curve 0 (family 1 `file`)")
                && err.contains("/dev/zero: is a character device"),
            "{err}"
        );
    }
    // An --out that is a file: one clear line, the OS error not repeated.
    std::fs::write(d.join("afile"), "x").unwrap();
    std::fs::write(d.join("c.toml"), format!("t_end = 0.001\n{CIRCLE}")).unwrap();
    let o = bgn(d, &["run", "c.toml", "--out", "afile"]);
    refused(&o, &["afile: exists and is not a directory"]);
    // --resume of a directory that does not exist: said so, and nothing created.
    let o = bgn(d, &["run", "--resume", "nowhere"]);
    refused(&o, &["cannot resume nowhere: no such directory"]);
    assert!(!d.join("nowhere").exists());
    let o = bgn(d, &["run", "--resume", "."]);
    refused(&o, &["holds no bgn run"]);
}

#[test]
fn odd_values_give_the_right_result_or_the_right_message() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // A tau beyond t_end is one step (it used to be 0 steps and `done` at t = 0).
    let o = run_sweep(
        d,
        "one.toml",
        &format!("t_end = 0.01\ntau = 0.05\n{CIRCLE}"),
        &[],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let summary = std::fs::read_to_string(d.join("out-one.toml/summary.csv")).unwrap();
    let header: Vec<&str> = summary.lines().next().unwrap().split(',').collect();
    let row: Vec<&str> = summary.lines().nth(1).unwrap().split(',').collect();
    let col = |k: &str| row[header.iter().position(|h| *h == k).unwrap()];
    assert_eq!(
        (col("steps"), col("status"), col("t")),
        ("1", "done", "0.05")
    );
    // tau = 1e300: the first system is singular on a healthy circle, and says why.
    let o = run_sweep(
        d,
        "huge.toml",
        &format!("t_end = 0.01\ntau = 1e300\n{CIRCLE}"),
        &["--quiet"],
    );
    assert!(
        stderr(&o).contains("failed: singular system at the first step: tau too large"),
        "{}",
        stderr(&o)
    );
    // Output times closer than tau: one timeseries row per step, never a repeat.
    let o = run_sweep(
        d,
        "dense.toml",
        &format!("t_end = 0.01\ntau = 0.001\noutput_every = 0.0003\n{CIRCLE}"),
        &[],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let series = std::fs::read_to_string(d.join("out-dense.toml/timeseries.csv")).unwrap();
    let ts: Vec<&str> = series
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap())
        .collect();
    let mut unique = ts.clone();
    unique.dedup();
    assert_eq!(ts, unique, "repeated (curve_id, t) rows");
    assert_eq!(ts.len(), 11, "t = 0 and the 10 steps: {ts:?}");
    // A seed range above 2^53 is integers, exactly.
    let sweep = Sweep::parse(
        "t_end = 0.1\n[[curves]]\nshape = \"star\"\nseed = { from = 9007199254740993, count = 3 }\n",
    )
    .unwrap();
    let seeds: Vec<u64> = sweep
        .expand()
        .iter()
        .map(|c| match &c.shape {
            bgn_ensemble::run::sweep::ShapeSpec::Smooth {
                shape: Shape::Star { seed, .. },
                ..
            } => *seed,
            other => panic!("{other:?}"),
        })
        .collect();
    assert_eq!(
        seeds,
        [9007199254740993, 9007199254740994, 9007199254740995]
    );
    // A zero-area polygon is called that, not "clockwise".
    let flat = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]];
    let e = validate_polygon(&flat).unwrap_err().to_string();
    assert!(e.contains("zero area") && !e.contains("clockwise"), "{e}");
}

thread_local! {
    /// Slices a test's interrupt lets through before it stops the run (`u64::MAX`: never).
    static SLICES_LEFT: Cell<u64> = const { Cell::new(u64::MAX) };
}

/// The interrupt of [`Solver::set_interrupt`] used by the tests: stops after the slices
/// of [`SLICES_LEFT`].
fn count_down() -> bool {
    SLICES_LEFT.with(|left| {
        let n = left.get();
        left.set(n.saturating_sub(1));
        n == 0
    })
}

/// A small ragged ensemble: flowers at J = 32 and 48 with their own tau.
fn flowers() -> Ensemble {
    let mut batch = Batch::new();
    let mut params = Vec::new();
    for (k, &j) in [32usize, 48, 32, 48].iter().enumerate() {
        let shape = Shape::Flower {
            radius: 1.0,
            amplitude: 0.1 + 0.05 * k as f64,
            petals: 3 + k as u32,
        };
        batch.push(&shape.sample(j)).unwrap();
        let tau = 1.0 / (j * j) as f64;
        params.push(bgn_ensemble::model::state::CurveParams::new(tau, 0.05).unwrap());
    }
    Ensemble::new(batch, params).unwrap()
}

/// The reference (f64), the fast CPU backend (f64, f32) and the GPU (f32, its default
/// positions); without an adapter the GPU is left out with a message, except under
/// `CI=true`, where that fails the test.
fn every_backend() -> Vec<(Backend, Precision)> {
    let mut backends = vec![
        (Backend::Reference, Precision::F64),
        (Backend::Cpu, Precision::F64),
        (Backend::Cpu, Precision::F32),
    ];
    let ci = std::env::var("CI").is_ok_and(|v| v == "true" || v == "1");
    match Solver::new(Backend::Gpu, Precision::F32) {
        Ok(_) => backends.push((Backend::Gpu, Precision::F32)),
        Err(e) => {
            assert!(!ci, "CI: no GPU adapter: {e}");
            eprintln!("SKIP the GPU case: no adapter ({e})");
        }
    }
    backends
}

/// Advancing in interruptible slices changes no bit, on every backend, and a run stopped
/// between output times and continued from its state ends in the same bits as one never
/// stopped (what `bgn run --resume` relies on).
#[test]
fn slices_of_steps_and_stops_between_outputs_change_no_number() {
    let backends = every_backend();
    let cfg = RunConfig {
        output_times: vec![0.01, 0.03],
        ..RunConfig::default()
    };
    for (backend, precision) in backends {
        let mut plain = flowers();
        Solver::new(backend, precision)
            .unwrap()
            .run(&mut plain, &cfg)
            .unwrap();
        // Never interrupted, but advanced in slices.
        SLICES_LEFT.with(|l| l.set(u64::MAX));
        let mut sliced = flowers();
        let mut solver = Solver::new(backend, precision).unwrap();
        solver.set_interrupt(count_down);
        solver.run(&mut sliced, &cfg).unwrap();
        assert_eq!(
            sliced, plain,
            "{backend} {precision}: slices changed the result"
        );
        // Stopped after 3 slices (1 + 4 + 16 steps at most: inside the first output
        // interval of 160+ steps), then run again from that state.
        SLICES_LEFT.with(|l| l.set(3));
        let mut cut = flowers();
        let mut solver = Solver::new(backend, precision).unwrap();
        solver.set_interrupt(count_down);
        let r = solver.run(&mut cut, &cfg).unwrap();
        assert!(r.stopped, "{backend} {precision}: not stopped");
        let at: Vec<u64> = cut.states.iter().map(|s| s.step).collect();
        assert!(
            at.iter().all(|&s| s > 0 && s < 160),
            "{backend} {precision}: stopped at steps {at:?}"
        );
        let mut solver = Solver::new(backend, precision).unwrap();
        solver.run(&mut cut, &cfg).unwrap();
        assert_eq!(
            cut, plain,
            "{backend} {precision}: stop and continue changed it"
        );
    }
}

/// A batch loaded once and advanced from outside in parts ([`Solver::load`],
/// [`Solver::advance_loaded`]: the Python `Solver`'s loop) ends in the bits of one run, on
/// every backend. The host copy of the positions is wiped after loading: the engine must
/// step the batch it holds, not the host's (an implementation that loaded again would end
/// in garbage), and reading positions back between parts must not disturb it.
#[test]
fn a_resident_batch_advanced_in_parts_equals_one_run() {
    let backends = every_backend();
    for (backend, precision) in backends {
        let mut plain = flowers();
        Solver::new(backend, precision)
            .unwrap()
            .run(&mut plain, &RunConfig::default())
            .unwrap();
        let mut parts = flowers();
        let mut solver = Solver::new(backend, precision).unwrap();
        solver
            .load(&parts, &bgn_ensemble::model::record::Limits::default())
            .unwrap();
        let wiped: Vec<[f64; 2]> = vec![[0.0, 0.0]; parts.batch.total_nodes()];
        parts.batch.points_mut().copy_from_slice(&wiped);
        let end: Vec<u64> = parts.params.iter().map(|p| p.steps).collect();
        for part in [1, 37, 60] {
            let stop: Vec<u64> = end.iter().map(|&e| e.min(part)).collect();
            assert!(!solver.advance_loaded(&mut parts, &stop).unwrap());
            assert!(parts.states.iter().zip(&stop).all(|(s, &st)| s.step == st));
            solver.fetch_positions(&mut parts).unwrap();
        }
        assert!(!solver.advance_loaded(&mut parts, &end).unwrap());
        solver.fetch_positions(&mut parts).unwrap();
        assert_eq!(
            parts, plain,
            "{backend} {precision}: parts of a resident batch differ from one run"
        );
    }
}

/// Ctrl-C in the middle of the only output interval of a run stops it there (it used to
/// wait for the end), and `--resume` then gives the files of an uninterrupted run.
#[cfg(unix)]
#[test]
fn ctrl_c_stops_between_output_times_and_resumes_to_the_same_files() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // One output time (the end): 16 flowers at J = 512, tau = h^2 / 20 to t = 0.005,
    // about 2.1e8 node-steps: seconds of work (3 s here on 2 cores), so a stop that
    // waited for the output time would exit 0, not 130.
    let text = "t_end = 0.005\nlambda = 0.05\nsave_at = [0.005]\n[[curves]]\nshape = \"flower\"\n\
                amplitude = { from = 0.05, to = 0.2, count = 16 }\nnodes = 512\n";
    std::fs::write(d.join("s.toml"), text).unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_bgn"))
        .args([
            "run",
            "s.toml",
            "--backend",
            "cpu",
            "--out",
            "cut",
            "--quiet",
        ])
        .current_dir(d)
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    // The lock file appears once the run has started; let it compute a little.
    while !d.join("cut/.bgn.lock").exists() {
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(500));
    let signalled = Instant::now();
    let kill = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let out = child.wait_with_output().unwrap();
    let latency = signalled.elapsed();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{err}");
    eprintln!("Ctrl-C to exit: {:.2} s", latency.as_secs_f64());
    let summary = std::fs::read_to_string(d.join("cut/summary.csv")).unwrap();
    assert_eq!(summary.matches(",interrupted,").count(), 16, "{summary}");
    let o = Command::new(env!("CARGO_BIN_EXE_bgn"))
        .args(["run", "--resume", "cut", "--quiet"])
        .current_dir(d)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    // The uninterrupted run (seconds: not under the 10 s bound of `bgn`).
    let o = Command::new(env!("CARGO_BIN_EXE_bgn"))
        .args([
            "run",
            "s.toml",
            "--backend",
            "cpu",
            "--out",
            "whole",
            "--quiet",
        ])
        .current_dir(d)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    for name in [
        "summary.csv",
        "timeseries.csv",
        "final_polygons.csv",
        "snapshots.csv",
    ] {
        let a = std::fs::read(d.join("cut").join(name)).unwrap();
        let b = std::fs::read(d.join("whole").join(name)).unwrap();
        assert!(a == b, "{name} differs after Ctrl-C and --resume");
    }
}

/// A stdout or stderr whose reader has gone (`bgn run ... | head -1`) loses text, not
/// the run: `println!` used to panic on the broken pipe.
#[test]
fn a_broken_stdout_or_stderr_is_no_panic() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("c.toml"), format!("t_end = 0.001\n{CIRCLE}")).unwrap();
    for (k, broken) in ["stdout", "stderr"].into_iter().enumerate() {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_bgn"));
        cmd.args([
            "run",
            "c.toml",
            "--backend",
            "cpu",
            "--out",
            &format!("o{k}"),
        ])
        .current_dir(d)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
        let mut child = cmd.spawn().unwrap();
        // Close the read end of one pipe before the child writes to it.
        let mut text = String::new();
        if broken == "stdout" {
            drop(child.stdout.take());
            std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut text).unwrap();
        } else {
            drop(child.stderr.take());
            std::io::Read::read_to_string(&mut child.stdout.take().unwrap(), &mut text).unwrap();
        }
        let status = child.wait().unwrap();
        assert_eq!(status.code(), Some(0), "broken {broken}: {text}");
        assert!(!text.contains("panicked"), "{text}");
    }
}

/// A panic (there is none to provoke: `BGN_DEBUG_PANIC` makes one in `bgn run` after it
/// has locked its directory) is one line and exit status 70, and leaves the output
/// directory truthful: no manifest claiming a run, no temporary file, no lock held.
#[test]
fn a_panic_is_one_line_exit_70_and_a_truthful_directory() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("c.toml"), format!("t_end = 0.001\n{CIRCLE}")).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_bgn"))
        .args(["run", "c.toml", "--backend", "cpu", "--out", "o"])
        .current_dir(d)
        .env("BGN_DEBUG_PANIC", "1")
        .env_remove("RUST_BACKTRACE")
        .output()
        .unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(70), "{err}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.starts_with("note:")).collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(lines[0].contains("internal error") && lines[0].contains("BGN_DEBUG_PANIC"));
    let left: Vec<String> = std::fs::read_dir(d.join("o"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n != ".bgn.lock")
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
    // The lock was released: the same run now completes there.
    let o = bgn(
        d,
        &["run", "c.toml", "--backend", "cpu", "--out", "o", "--quiet"],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
}

// ---------------------------------------------------------------------------------------
// "Never panics" as a property.

/// Runs a parsed sweep the way `bgn run` does, for a few steps at most: the limits, the
/// plan, and 3 slices of steps of the fast CPU backend. Returns the error text if any.
fn plan_and_step(sweep: Sweep, base: &Path) -> Result<(), String> {
    let plan = Plan::new(sweep, base);
    let ids = plan.shard_ids(Shard::WHOLE);
    limits::check(&plan, &ids, Budget::default())?;
    // Keep each case small: the property is about input handling, not throughput.
    let nodes: usize = ids.iter().map(|&i| plan.curves[i].nodes).sum();
    if nodes > 1 << 16 {
        return Ok(());
    }
    let mut solver = Solver::new(Backend::Cpu, Precision::F64).map_err(|e| e.to_string())?;
    solver.set_interrupt(count_down);
    SLICES_LEFT.with(|l| l.set(3));
    let mut checkpoints = 0;
    ensemble::run(
        &mut solver,
        &plan,
        Shard::WHOLE,
        ChunkSize::default(),
        None,
        &mut |_| {
            checkpoints += 1;
            if checkpoints > 2 {
                Flow::Stop
            } else {
                Flow::Continue
            }
        },
        &mut |chunk| {
            // What the writer reads: every valid curve has finite or flagged numbers.
            assert_eq!(chunk.valid.len(), chunk.ensemble.len());
            Ok(())
        },
    )
    .map(|_| ())
    .map_err(|e| e.to_string())
}

/// A TOML value of any type, including the awkward ones.
fn toml_value() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<i64>().prop_map(|i| i.to_string()),
        prop::sample::select(vec![
            "0",
            "-0.0",
            "1e-300",
            "1e300",
            "1.7976931348623157e308",
            "5e-324",
            "nan",
            "inf",
            "-inf",
            "0.5",
            "3",
            "1048576",
            "1048577",
            "9007199254740993",
            "true",
            "\"\"",
            "\"circle\"",
            "\"file\"",
            "[]",
            "[1, 2]",
            "[0.1, \"x\"]",
            "{}",
            "{ from = 0, to = 1 }",
            "{ from = 0.1, to = 0.5, step = 1e-300 }",
            "{ from = 1, count = 0 }",
            "{ from = 1, count = 9223372036854775807 }",
            "{ from = 9223372036854775806, count = 5 }",
            "{ from = 1, to = 3, count = 2 }",
            "{ from = 0, to = 1, count = 3, step = 1 }",
            "1979-05-27T07:32:00Z",
            "\"\\u0000\\u001b<&>\"",
            "[[1]]",
            "[3, 5000000000]",
            "4000000000",
            "[1, 4000000000]",
            "{ from = 1, to = 4000000001, step = 4000000000 }",
        ])
        .prop_map(str::to_string),
        any::<f64>().prop_map(|x| format!("{x:e}")),
        "[ -~]{0,12}".prop_map(|s| format!("{s:?}")),
    ]
}

/// Keys of sweeps, real ones and not.
fn key() -> impl Strategy<Value = &'static str> {
    prop::sample::select(vec![
        "t_end",
        "lambda",
        "tau",
        "output_every",
        "save_at",
        "backend",
        "precision",
        "positions",
        "format",
        "outputs",
        "min_edge_fraction",
        "extinction_area_fraction",
        "radius",
        "centre_x",
        "a",
        "b",
        "petals",
        "amplitude",
        "seed",
        "modes",
        "nodes",
        "path",
        "reverse",
        "name",
        "shape",
        "flow",
        "forcing",
        "unknown",
    ])
}

/// Values that the keys of `scope` accept, extreme ones above all: these reach the plan
/// and the steps, where values of any kind mostly stop at the parser.
fn accepted(scope: &str) -> Vec<&'static str> {
    let common = [
        "lambda = 1e-300",
        "lambda = 1e300",
        "lambda = [0.5, 2]",
        "tau = 1e300",
        "tau = 5e-324",
        "tau = 1e-7",
        "t_end = 1e-300",
        "t_end = [1e-3, 2e-3]",
        "t_end = 1e300",
        "name = \"\\u0000<&>]]>\"",
        "flow = \"area_preserving\"",
        "flow = [\"mcf\", \"curve_diffusion\"]",
        "flow = \"forced\"\nforcing = [-1e300, 0.5]",
        "flow = \"forced\"\nforcing = 5e-324",
    ];
    let nodes = [
        "nodes = 3",
        "nodes = [3, 4, 5]",
        "nodes = 1048576",
        "nodes = 64",
    ];
    let mut v: Vec<&'static str> = match scope {
        "top" => vec![
            "lambda = 1e-300",
            "lambda = 1e300",
            "tau = 1e300",
            "tau = 5e-324",
            "tau = 1e-5",
            "output_every = 1e-5",
            "output_every = 1e300",
            "save_at = [0.0005, 1e-300]",
            "save_at = 1e300",
            "min_edge_fraction = 0.999",
            "extinction_area_fraction = 1e-300",
            "format = \"parquet\"",
            "outputs = [\"summary\"]",
            "positions = \"fixed\"",
        ],
        "circle" => vec![
            "radius = 0.5",
            "radius = [0.3, 1e-300, 1e300]",
            "radius = 1.7976931348623157e308",
            "centre_x = 1e300",
            "centre_y = -1e-300",
            "centre_x = { from = -1e300, count = 2, step = 1e300 }",
        ],
        "ellipse" => vec!["a = 1e-300", "b = 1e300", "a = [1, 1e-8]", "b = 1e-300"],
        "flower" => vec![
            "radius = 1e-300",
            "amplitude = 0.999999",
            "amplitude = [0, 0.5]",
            "petals = 1048576",
            "petals = [1, 2]",
        ],
        "star" => vec![
            "seed = { from = 0, count = 3 }",
            "seed = 9223372036854775807",
            "modes = 65536",
            "modes = [1, 64]",
            "amplitude = 0.999999",
        ],
        _ => vec![
            "path = \"/dev/zero\"",
            "path = \"p.csv\"",
            "path = \"\"",
            "path = \"/\"",
            "path = [\"p.csv\", \"missing.csv\"]",
            "reverse = true",
            "reverse = [true, false]",
        ],
    };
    if scope != "top" {
        v.extend(common);
        if scope != "file" {
            v.extend(nodes);
        }
    }
    v
}

/// Entries of a scope: mostly accepted values, some of any kind; a key at most once.
fn entries(scope: &'static str, most: usize) -> impl Strategy<Value = String> {
    let entry = prop_oneof![
        6 => prop::sample::select(accepted(scope)).prop_map(str::to_string),
        1 => (key(), toml_value()).prop_map(|(k, v)| format!("{k} = {v}")),
    ];
    prop::collection::vec(entry, 0..most).prop_map(|lines| {
        let mut seen = std::collections::BTreeSet::new();
        let mut text = String::new();
        for l in lines {
            let k = l.split(" = ").next().unwrap_or("").to_string();
            if seen.insert(k) {
                text.push_str(&l);
                text.push('\n');
            }
        }
        text
    })
}

/// A sweep file: some top-level keys, then families of a shape with some keys.
fn sweep_text() -> impl Strategy<Value = String> {
    let family = prop_oneof![
        entries("circle", 4).prop_map(|k| format!("[[curves]]\nshape = \"circle\"\n{k}")),
        entries("ellipse", 4).prop_map(|k| format!("[[curves]]\nshape = \"ellipse\"\n{k}")),
        entries("flower", 4).prop_map(|k| format!("[[curves]]\nshape = \"flower\"\n{k}")),
        entries("star", 4).prop_map(|k| format!("[[curves]]\nshape = \"star\"\n{k}")),
        entries("file", 3).prop_map(|k| format!("[[curves]]\nshape = \"file\"\n{k}")),
        entries("top", 2).prop_map(|k| format!("[[curves]]\nshape = \"x\"\n{k}")),
    ];
    (
        prop::option::weighted(
            0.9,
            prop::sample::select(vec!["1e-3", "0.01", "1e-300", "0", "1e300"]),
        ),
        entries("top", 3),
        prop::collection::vec(family, 0..3),
    )
        .prop_map(|(t_end, top, families)| {
            let mut s = String::new();
            if let Some(t) = t_end {
                s.push_str(&format!("t_end = {t}\n"));
            }
            // A second `t_end` among the entries is a TOML error, as it should be.
            s.push_str(&top);
            s.push_str(&families.concat());
            s
        })
}

/// Lines of a polygon file: numbers of every size, text, separators, BOMs and CRLF.
fn polygon_text() -> impl Strategy<Value = String> {
    let number = prop_oneof![
        (-2.0f64..2.0).prop_map(|x| x.to_string()),
        any::<f64>().prop_map(|x| format!("{x:e}")),
        prop::sample::select(vec!["nan", "inf", "1e999", "", " ", "x", "\"1\"", "0x10"])
            .prop_map(str::to_string),
    ];
    let line = prop_oneof![
        4 => (number.clone(), prop::sample::select(vec![",", ";", "\t", ", "]), number)
            .prop_map(|(x, sep, y)| format!("{x}{sep}{y}")),
        1 => prop::sample::select(vec!["x,y", "X , Y", "# comment", "", "1,2,3", "\u{feff}x,y"])
            .prop_map(str::to_string),
        1 => "[ -~]{0,20}",
    ];
    (
        prop::collection::vec(line, 0..12),
        prop::sample::select(vec!["\n", "\r\n"]),
    )
        .prop_map(|(lines, end)| lines.join(end))
}

/// A command line of `bgn` from its flags and hostile values; each of them must end fast
/// (a valid one is kept small: a tiny sweep, a quick bench of 2 points).
fn command_line() -> impl Strategy<Value = Vec<String>> {
    let value = prop::sample::select(vec![
        "0",
        "-1",
        "1",
        "1/0",
        "0/0",
        "2/1",
        "1/18446744073709551616",
        "18446744073709551616",
        "nan",
        "1e-300",
        "1e300",
        "",
        "x",
        "csv",
        "parquet",
        "cpu",
        "gpu",
        "reference",
        "f32",
        "f64",
        "fixed",
        "flower",
        "ellipse",
        "--",
        "-",
        "/dev/null",
        "/",
        "3,0",
        ",",
    ]);
    let flag = prop::sample::select(vec![
        "--out",
        "--backend",
        "--precision",
        "--positions",
        "--shard",
        "--format",
        "--resume",
        "--max-node-steps",
        "--case",
        "--lambda",
        "--curves",
        "--nodes",
        "--max-nodes",
        "--quiet",
        "--strict",
        "--json",
        "--bogus",
    ]);
    let sub = prop::sample::select(vec!["run", "merge", "paper", "bench", "example-sweep", "x"]);
    (
        sub,
        prop::collection::vec((flag, prop::option::of(value)), 0..4),
    )
        .prop_map(|(sub, flags)| {
            let mut args = vec![sub.to_string()];
            match sub {
                // A tiny sweep, so that a valid command line ends in well under a second.
                "run" => args.extend(["c.toml".into(), "--out".into(), "o".into()]),
                // Two points of the reference backend, unless a flag below overrides them.
                // A valid `bgn paper` runs the paper's case for tens of seconds: its lambda
                // is always a hostile one (a second --lambda below is refused by clap).
                "paper" => args.extend(["--lambda".into(), "0".into()]),
                "bench" => args.extend(
                    [
                        "--quick",
                        "--backend",
                        "reference",
                        "--curves",
                        "1",
                        "--nodes",
                        "3",
                    ]
                    .map(String::from),
                ),
                _ => {}
            }
            for (f, v) in flags {
                // A valid bench grid larger than the tiny one above would take long.
                if sub == "bench" && (f == "--curves" || f == "--nodes") {
                    continue;
                }
                args.push(f.to_string());
                if let Some(v) = v {
                    args.push(v.to_string());
                }
            }
            args
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1024, ..ProptestConfig::default() })]

    /// Any sweep file parses into a sweep or a `SweepError` with a line and column inside
    /// the file; a parsed one plans, passes or fails the limits, and takes a few steps.
    #[test]
    fn any_sweep_parses_plans_and_steps_without_panic(text in sweep_text()) {
        // A case that exhausts memory kills the process before proptest can name it:
        // `HOSTILE_TRACE=1 ... --nocapture` prints each case first.
        if std::env::var_os("HOSTILE_TRACE").is_some() {
            eprintln!("case:\n{text}");
        }
        match Sweep::parse(&text) {
            Err(e) => {
                prop_assert!(e.line >= 1 && e.line <= text.lines().count() + 1, "{e}");
                prop_assert!(!e.message.is_empty());
            }
            Ok(sweep) => {
                prop_assert!(!sweep.is_empty() && sweep.output_times().len() <= 100_001);
                let dir = tempfile::tempdir().unwrap();
                std::fs::write(dir.path().join("p.csv"), "x,y\n0,0\n1,0\n0,1\n").unwrap();
                let r = plan_and_step(sweep, dir.path());
                if std::env::var_os("HOSTILE_TRACE").is_some() {
                    eprintln!("planned and stepped: {r:?}");
                }
            }
        }
    }

    /// Any bytes as a polygon file: points (all finite, at most 2^20) or an error naming
    /// a line; a polygon that passes its checks takes a few steps.
    #[test]
    fn any_polygon_file_parses_without_panic(text in polygon_text()) {
        match parse_polygon_csv(&text) {
            Err(e) => prop_assert!(!e.to_string().is_empty()),
            Ok(points) => {
                prop_assert!(!points.is_empty());
                prop_assert!(points.iter().all(|p| p[0].is_finite() && p[1].is_finite()));
                if validate_polygon(&points).is_ok() && points.len() <= 64 {
                    let mut batch = Batch::new();
                    batch.push(&points).unwrap();
                    let mut ens = Ensemble::uniform(batch, 1e-3, 3e-3).unwrap();
                    Solver::new(Backend::Reference, Precision::F64)
                        .unwrap()
                        .run(&mut ens, &RunConfig::default())
                        .unwrap();
                }
            }
        }
    }
}

proptest! {
    // Each case starts a process: fewer cases, still every flag with every value often.
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// Any command line ends within 10 s in a result (0, 1) or a clear error (2), never a
    /// panic (101, or 70 from the hook) or a signal.
    #[test]
    fn any_command_line_ends_without_panic(args in command_line()) {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("c.toml"), format!("t_end = 0.001\n{CIRCLE}")).unwrap();
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = bgn(dir.path(), &refs);
        let err = stderr(&o);
        prop_assert!(
            matches!(o.status.code(), Some(0..=2)),
            "`bgn {}`: status {:?}: {err}", args.join(" "), o.status
        );
        prop_assert!(!err.contains("panicked") && !err.contains("internal error"), "{err}");
    }
}
