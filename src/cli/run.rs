//! `bgn run [SWEEP.toml]`: runs an ensemble sweep (the built-in default without a file) and
//! writes its outputs; `--resume DIR` continues an interrupted run, `--shard K/N` runs one
//! slice of the sweep.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use bgn_ensemble::backend::solver::Flow;
use bgn_ensemble::model::real::Positions;
use bgn_ensemble::run::ensemble::{ChunkSize, Plan, Progress, Shard};
use bgn_ensemble::run::limits::{self, Budget, DEFAULT_MAX_NODE_STEPS};
use bgn_ensemble::run::output::{self, OutDir, RunInfo};
use bgn_ensemble::run::sweep::{DEFAULT_SWEEP, Format, Sweep};
use bgn_ensemble::{Backend, Precision, Solver};

#[derive(clap::Args)]
#[command(
    after_help = "Exit status: 0 when the run completed (whatever the curves' statuses), \
1 with --strict when a curve failed, 2 for invalid input or another error, 130 when \
interrupted (continue with --resume DIR). Sweep keys: docs/sweeps.md; outputs: docs/outputs.md."
)]
pub struct RunArgs {
    /// Sweep file (TOML). Without it, the built-in default sweep (see `bgn example-sweep`).
    sweep: Option<PathBuf>,
    /// Output directory [default: bgn-out].
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Backend [default: gpu on a hardware GPU adapter, else cpu (with a note saying why)].
    #[arg(long, value_enum)]
    backend: Option<Backend>,
    /// Precision [default: f32 on the GPU, f64 on the CPU].
    #[arg(long, value_enum)]
    precision: Option<Precision>,
    /// How node positions are stored with f32 arithmetic [default on the GPU: f64 where
    /// the adapter has f64, else fixed point; plain elsewhere]. `f32` is plain f32, for
    /// experiments (its rounding shows in the area after a few thousand steps).
    #[arg(long, value_enum)]
    positions: Option<Positions>,
    /// No progress and no final table (errors still go to stderr).
    #[arg(long)]
    quiet: bool,
    /// Exit with status 1 when any curve failed.
    #[arg(long)]
    strict: bool,
    /// Continue the interrupted run in DIR (its outputs are completed in place).
    #[arg(long, value_name = "DIR")]
    resume: Option<PathBuf>,
    /// Run only the K-th of N balanced slices of the sweep (combine with `bgn merge`).
    #[arg(long, value_name = "K/N")]
    shard: Option<Shard>,
    /// Table format [default: the sweep's `format`, else csv]: `parquet` writes the same
    /// tables with typed columns (for pandas, polars, pyarrow), for large runs.
    #[arg(long, value_enum)]
    format: Option<Format>,
    /// Refuse a run that plans more node-steps (SPEC §6) than this [default: 10^13, about
    /// 9 hours of the fast CPU backend on 2 cores]: a guard against a mistyped `tau`.
    #[arg(long, value_name = "N")]
    max_node_steps: Option<u64>,
}

/// Set by Ctrl-C: the run stops within a second (between two slices of steps).
static INTERRUPTED: AtomicBool = AtomicBool::new(false);

/// Set by SIGTERM (scancel, preemption, a time limit): the same clean stop, but the exit
/// status says which signal it was. An `Arc` because signal-hook's handler holds one.
static TERMINATED: std::sync::LazyLock<std::sync::Arc<AtomicBool>> =
    std::sync::LazyLock::new(|| std::sync::Arc::new(AtomicBool::new(false)));

/// Exit status of a run stopped by Ctrl-C (128 + SIGINT, as shells report it).
const EXIT_INTERRUPTED: u8 = 130;

/// Exit status of a run stopped by SIGTERM (128 + SIGTERM).
const EXIT_TERMINATED: u8 = 143;

/// Whether Ctrl-C or SIGTERM asked the run to stop (asked by the solver between slices of
/// steps and at every output time). The first time it sees SIGTERM it says so: the signal
/// handler itself may only set a flag.
fn stop_requested() -> bool {
    static SAID: AtomicBool = AtomicBool::new(false);
    let terminated = TERMINATED.load(Ordering::SeqCst);
    if terminated && !SAID.swap(true, Ordering::SeqCst) {
        tell!("\nSIGTERM: stopping within a second");
    }
    INTERRUPTED.load(Ordering::SeqCst) || terminated
}

/// The exit status of an interrupted run: 143 after SIGTERM, else 130.
fn exit_interrupted() -> u8 {
    if TERMINATED.load(Ordering::SeqCst) {
        EXIT_TERMINATED
    } else {
        EXIT_INTERRUPTED
    }
}

/// Ctrl-C and SIGTERM stop the run within a second, with every output written and
/// the run resumable; a second signal of the same kind exits at once (completed files are
/// kept).
fn install_stop_handlers() -> anyhow::Result<()> {
    ctrlc::set_handler(|| {
        if INTERRUPTED.swap(true, Ordering::SeqCst) {
            tell!("\nsecond interrupt: exiting now (completed output files are kept)");
            std::process::exit(exit_interrupted().into());
        }
        tell!("\ninterrupt: stopping within a second (Ctrl-C again to quit at once)");
    })
    .context("installing the Ctrl-C handler")?;
    #[cfg(unix)]
    {
        use signal_hook::consts::SIGTERM;
        // A signal handler may only touch atomics: the first SIGTERM sets the flag (the
        // run loop says why it stops); a second one, the flag set, exits with 143.
        let flag = std::sync::Arc::clone(&TERMINATED);
        signal_hook::flag::register_conditional_shutdown(
            SIGTERM,
            EXIT_TERMINATED.into(),
            std::sync::Arc::clone(&flag),
        )
        .context("installing the SIGTERM handler")?;
        signal_hook::flag::register(SIGTERM, flag).context("installing the SIGTERM handler")?;
    }
    Ok(())
}

pub fn main(args: RunArgs) -> anyhow::Result<ExitCode> {
    let started = Instant::now();
    let resumed = args.resume.is_some();

    // This invocation as the lock of its output directory records it (for a second one).
    let what = std::iter::once("bgn".to_string())
        .chain(std::env::args().skip(1))
        .collect::<Vec<_>>()
        .join(" ");

    // The sweep, where its outputs go (locked, so no other process writes there), and (for
    // a resume) what the interrupted run saved.
    let (sweep, sweep_file, base_dir, mut dir, saved, stored) = match &args.resume {
        Some(dir) => {
            // Checked before the lock, which would create the directory.
            if !dir.is_dir() {
                bail!(
                    "cannot resume {}: no such directory (give the --out directory of the \
                     interrupted run)",
                    dir.display()
                );
            }
            if !dir.join("manifest.json").is_file() {
                bail!(
                    "cannot resume {}: it holds no bgn run (no manifest.json)",
                    dir.display()
                );
            }
            let locked = OutDir::lock(dir, &what)?;
            let m = output::read_manifest(dir)
                .with_context(|| format!("reading the run to resume in {}", dir.display()))?;
            if m.complete {
                bail!(
                    "{} holds a complete run: there is nothing to resume",
                    dir.display()
                );
            }
            if let Some(o) = &args.out
                && o != dir
            {
                bail!(
                    "--resume writes into the run's own directory; drop --out {}",
                    o.display()
                );
            }
            let sweep = Sweep::parse(&m.sweep_toml)
                .map_err(|e| anyhow::anyhow!("the sweep saved in {}: {e}", dir.display()))?;
            if let Some(path) = &args.sweep {
                let given = read_sweep(path)?;
                if given.record() != sweep.record() {
                    bail!(
                        "{} is not the sweep of the interrupted run in {} (leave it out to \
                         resume that run)",
                        path.display(),
                        dir.display()
                    );
                }
            }
            let saved = output::read_saved(dir, &m)
                .with_context(|| format!("reading the saved state in {}", dir.display()))?;
            let base = PathBuf::from(&m.sweep_dir);
            let file = m.sweep_file.clone();
            (sweep, file, base, locked, Some(saved), Some(m))
        }
        None => {
            let (sweep, file, base) = match &args.sweep {
                Some(path) => {
                    let sweep = read_sweep(path)?;
                    let base = path
                        .parent()
                        .map(|p| {
                            if p.as_os_str().is_empty() {
                                Path::new(".")
                            } else {
                                p
                            }
                        })
                        .unwrap_or(Path::new("."))
                        .canonicalize()
                        .with_context(|| format!("the directory of {}", path.display()))?;
                    (sweep, path.display().to_string(), base)
                }
                None => (
                    Sweep::parse(DEFAULT_SWEEP)
                        .map_err(|e| anyhow::anyhow!("default sweep: {e}"))?,
                    "built-in default".to_string(),
                    std::env::current_dir().context("the working directory")?,
                ),
            };
            let out = args.out.clone().unwrap_or_else(|| PathBuf::from("bgn-out"));
            let locked = OutDir::lock(&out, &what)?;
            if let Ok(m) = output::read_manifest(&out)
                && !m.complete
            {
                bail!(
                    "{0} holds an interrupted run: continue it with `bgn run --resume {0}`, or \
                     remove it or choose another --out",
                    out.display()
                );
            }
            (sweep, file, base, locked, None, None)
        }
    };

    // Backend, precision and shard: flags, then the sweep file, then the defaults; a resumed
    // run keeps the interrupted run's (its results must not change).
    let shard = match &stored {
        Some(m) => {
            if args.shard.is_some_and(|a| a != m.shard) {
                bail!(
                    "the interrupted run is shard {0}; drop --shard or give --shard {0}",
                    m.shard
                );
            }
            m.shard
        }
        None => args.shard.unwrap_or(Shard::WHOLE),
    };
    let mut solver = match &stored {
        Some(m) => {
            let Some(&b) = m.backend.one() else {
                bail!("the interrupted run names no single backend");
            };
            let p = m.precision;
            // Manifests from before positions were recorded stored them plainly.
            let x = m.positions.unwrap_or(Positions::plain(p));
            if args.backend.is_some_and(|a| a != b)
                || args.precision.is_some_and(|a| a != p)
                || args.positions.is_some_and(|a| a != x)
            {
                bail!(
                    "the interrupted run used --backend {b} --precision {p} --positions {x}; \
                     resume it with those"
                );
            }
            Solver::with_positions(b, p, x).with_context(|| {
                format!("the {b} backend in {p} with {x} positions of the interrupted run")
            })?
        }
        None => choose_solver(
            args.backend.or(sweep.settings.backend),
            args.precision.or(sweep.settings.precision),
            args.positions.or(sweep.settings.positions),
        )?,
    };

    // Format and outputs: a resumed run keeps its own (its tables are appended to).
    let format = match &stored {
        Some(m) => {
            if args.format.is_some_and(|f| f != m.format()) {
                bail!(
                    "the interrupted run writes --format {0}; drop --format or give --format {0}",
                    m.format()
                );
            }
            m.format()
        }
        None => args.format.or(sweep.settings.format).unwrap_or_default(),
    };
    let outputs = sweep.settings.outputs;
    let chunk = ChunkSize::from_env().map_err(|e| anyhow::anyhow!(e))?;

    // The one way to check the panic hook from outside (tests/hostile.rs): a panic with
    // the output directory locked.
    if std::env::var_os("BGN_DEBUG_PANIC").is_some() {
        panic!("BGN_DEBUG_PANIC is set");
    }

    let loading = Instant::now();
    let plan = Plan::new(sweep, &base_dir);
    let ids = plan.shard_ids(shard);
    // A resumed run was checked when it started (and may have been given a larger
    // --max-node-steps then).
    if stored.is_none() {
        let budget = Budget {
            max_node_steps: args.max_node_steps.unwrap_or(DEFAULT_MAX_NODE_STEPS),
        };
        limits::check(&plan, &ids, budget).map_err(|e| anyhow::anyhow!("{sweep_file}: {e}"))?;
    }
    if !args.quiet {
        tell!(
            "bgn run: {} curve{}{} of {}, {} node-steps planned; backend {} ({}), {} -> {} \
             ({format}; planned in {:.1} s)",
            ids.len(),
            if ids.len() == 1 { "" } else { "s" },
            if shard.count > 1 {
                format!(" (shard {shard})")
            } else {
                String::new()
            },
            sweep_file,
            si(plan.work(&ids) as f64),
            solver.backend(),
            solver.device(),
            precision_name(&solver),
            dir.path().display(),
            loading.elapsed().as_secs_f64()
        );
    }

    install_stop_handlers()?;
    solver.set_interrupt(stop_requested);

    let info = RunInfo {
        backend: solver.backend(),
        adapter: solver.device(),
        precision: solver.precision(),
        positions: solver.positions(),
        sweep_file,
        format,
        outputs,
        chunk,
    };
    let out = dir.path().to_path_buf();
    let resume = stored.zip(saved);
    let mut progress = Reporter::new(args.quiet);
    let finished = output::run(
        &mut dir,
        &mut solver,
        &plan,
        shard,
        resume,
        &info,
        started,
        &mut |p| {
            progress.update(p);
            if stop_requested() {
                Flow::Stop
            } else {
                Flow::Continue
            }
        },
    )
    .with_context(|| format!("running the sweep into {}", out.display()))?;
    progress.finish();

    // Failed curves are named on stderr, also with --quiet: the first few, then a count.
    let failed_total: u64 = finished
        .counts
        .iter()
        .filter(|(k, _)| k.starts_with("failed"))
        .map(|(_, v)| v)
        .sum();
    if failed_total > 0 {
        tell!(
            "warning: {failed_total} of {} curves failed:",
            finished.counts.values().sum::<u64>()
        );
        for (id, status) in &finished.failures {
            let c = &plan.curves[*id as usize];
            tell!(
                "  curve {id} (family {} `{}`): {}",
                c.spec.family + 1,
                printable(&c.spec.name),
                printable(status)
            );
        }
        let named = finished.failures.len() as u64;
        if failed_total > named {
            tell!(
                "  ... and {} more (the status column of summary.{})",
                failed_total - named,
                format.extension()
            );
        }
    }

    let counts = &finished.counts;
    let outcome = &finished.outcome;
    if !args.quiet {
        say!("{:<28} {:>8}", "status", "curves");
        for (k, v) in counts {
            say!("{k:<28} {v:>8}");
        }
        let r = &outcome.report;
        say!(
            "{} node-steps in {:.2} s: {:.1} M node-steps/s ({}, {}, {}){}; {:.2} s in all",
            r.node_steps,
            r.wall.as_secs_f64(),
            r.node_steps_per_s() / 1e6,
            r.backend,
            r.device,
            precision_name(&solver),
            if resumed { ", this resumed part" } else { "" },
            started.elapsed().as_secs_f64()
        );
        say!("outputs in {}", out.display());
    }
    if let Some(t) = outcome.interrupted_at {
        tell!(
            "interrupted after t = {}: outputs written with the curves' current state; continue \
             with `bgn run --resume {}`",
            time(t),
            out.display()
        );
        return Ok(ExitCode::from(exit_interrupted()));
    }
    if args.strict && failed_total > 0 {
        tell!("--strict: {failed_total} curve(s) failed (see the status column of summary.csv)");
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

/// `s` with its control characters escaped (`\u{1b}`, `\n`), so that a name or path from
/// a sweep cannot move the cursor or recolour the terminal.
fn printable(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_control() {
                c.escape_default().to_string()
            } else {
                c.to_string()
            }
        })
        .collect()
}

/// A simulated time for the progress line: 4 decimals, or 4 significant digits when that
/// would hide it (below 1e-3 or above 1e4).
fn time(t: f64) -> String {
    if t == 0.0 || (1e-3..1e4).contains(&t.abs()) {
        format!("{t:.4}")
    } else {
        format!("{t:.3e}")
    }
}

/// A count with an SI prefix: `640.0 M`, `1.280 G`.
fn si(x: f64) -> String {
    match x {
        x if x >= 1e9 => format!("{:.3} G", x / 1e9),
        x if x >= 1e6 => format!("{:.1} M", x / 1e6),
        x if x >= 1e3 => format!("{:.1} k", x / 1e3),
        x => format!("{x}"),
    }
}

fn read_sweep(path: &Path) -> anyhow::Result<Sweep> {
    // A regular file, at most 16 MiB, UTF-8 or UTF-16 with a BOM; the error names the path.
    let text = bgn_ensemble::model::input_file::read_text(
        path,
        bgn_ensemble::model::input_file::SWEEP_FILE,
    )?;
    Sweep::parse(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// `f32`, or `f32 with f64 positions` where positions are not stored plainly.
fn precision_name(solver: &Solver) -> String {
    if solver.positions().is_plain(solver.precision()) {
        solver.precision().to_string()
    } else {
        format!(
            "{} with {} positions",
            solver.precision(),
            solver.positions()
        )
    }
}

/// The backend asked for, or the default: the GPU on a hardware adapter, else the CPU
/// with a one-line notice. f32 on the GPU and f64 on the CPU unless a precision is asked
/// for; positions as asked, else the backend's accurate default
/// (`backend::solver::default_positions`).
fn choose_solver(
    backend: Option<Backend>,
    precision: Option<Precision>,
    positions: Option<Positions>,
) -> anyhow::Result<Solver> {
    let default_precision = |b: Backend| match b {
        Backend::Gpu => Precision::F32,
        _ => Precision::F64,
    };
    let start = |b: Backend, p: Precision| -> anyhow::Result<Solver> {
        let s = match positions {
            Some(x) => Solver::with_positions(b, p, x),
            None => Solver::new(b, p),
        };
        s.with_context(|| match positions {
            Some(x) => format!("starting the {b} backend in {p} with {x} positions"),
            None => format!("starting the {b} backend in {p}"),
        })
    };
    match backend {
        Some(b) => start(b, precision.unwrap_or(default_precision(b))),
        None => {
            // The fastest correct default: a hardware GPU, else the fast CPU backend (a
            // software rasteriser such as lavapipe is slower than it).
            let (b, why) = bgn_ensemble::backend::default_backend();
            if b == Backend::Cpu {
                tell!("note: {why}");
            }
            match start(b, precision.unwrap_or(default_precision(b))) {
                Ok(s) => Ok(s),
                Err(e) if b == Backend::Gpu => {
                    let p = precision.unwrap_or(Precision::F64);
                    tell!("note: no GPU backend ({e:#}); running on the CPU backend in {p}");
                    start(Backend::Cpu, p)
                }
                Err(e) => Err(e),
            }
        }
    }
}

/// Progress on stderr: a bar on a terminal, plain lines every few seconds otherwise.
struct Reporter {
    bar: Option<indicatif::ProgressBar>,
    plain: bool,
    start: Instant,
    last_line: Option<Instant>,
}

impl Reporter {
    fn new(quiet: bool) -> Reporter {
        let terminal = std::io::stderr().is_terminal();
        let bar = (!quiet && terminal).then(|| {
            let bar = indicatif::ProgressBar::new(1);
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "{elapsed_precise} [{bar:32.cyan/blue}] {percent:>3}% {msg}  ETA {eta}",
                )
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                .progress_chars("=> "),
            );
            bar
        });
        Reporter {
            bar,
            plain: !quiet && !terminal,
            start: Instant::now(),
            last_line: None,
        }
    }

    fn update(&mut self, p: &Progress) {
        let chunk = if p.chunks > 1 {
            format!(", chunk {}/{}", p.chunk, p.chunks)
        } else {
            String::new()
        };
        let msg = format!(
            "curves {}/{} finished, t = {}/{}{chunk}",
            p.finished,
            p.curves,
            time(p.t),
            time(p.t_end)
        );
        if let Some(bar) = &self.bar {
            bar.set_length(p.work_total.max(1));
            bar.set_position(p.work_done.min(p.work_total));
            bar.set_message(msg);
        } else if self.plain {
            let now = Instant::now();
            if self
                .last_line
                .is_none_or(|l| now - l >= Duration::from_secs(2) || p.t >= p.t_end)
            {
                let frac = if p.work_total == 0 {
                    1.0
                } else {
                    p.work_done as f64 / p.work_total as f64
                };
                let el = self.start.elapsed().as_secs_f64();
                let eta = if frac > 0.0 {
                    format!("{:.0} s", el * (1.0 - frac) / frac)
                } else {
                    "unknown".to_string()
                };
                tell!(
                    "progress: {msg}, {:.0}% of node-steps, {el:.1} s elapsed, ETA {eta}",
                    100.0 * frac.min(1.0)
                );
                self.last_line = Some(now);
            }
        }
    }

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}
