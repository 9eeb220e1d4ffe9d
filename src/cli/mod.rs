//! The `bgn` command line: one file per subcommand.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// `println!` that never panics: a closed or broken stdout (`bgn ... | head -1`) loses the
/// text, not the run.
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($arg)*);
    }};
}

/// `eprintln!` that never panics (a closed or broken stderr loses the text, not the run).
macro_rules! tell {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}

mod bench;
mod example_sweep;
mod merge;
mod paper;
mod paper_y2;
mod run;

/// The BGN parametric finite element method for curve-shortening flow, for ensembles of
/// closed curves on the GPU and the CPU.
#[derive(Parser)]
#[command(name = "bgn", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run an ensemble sweep (a built-in default without a file).
    Run(run::RunArgs),
    /// Print the built-in default sweep (a commented sweep file to start from).
    ExampleSweep(example_sweep::ExampleSweepArgs),
    /// Merge the outputs of `bgn run --shard K/N` into one set.
    Merge(merge::MergeArgs),
    /// Measure node-steps/s of every backend and precision (SPEC §6).
    Bench(bench::BenchArgs),
    /// The paper's experiment: BGN against the spectral reference flow `Y^[0]` (Tables 1, 2).
    Paper(paper::PaperArgs),
}

/// Exit status after a panic (a bug, whatever the input): `EX_SOFTWARE` of sysexits.h.
const EXIT_PANIC: u8 = 70;

pub fn main() -> ExitCode {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn")).init();
    install_panic_hook();
    let cli = Cli::parse();
    // A panic unwinds to here, so the output directory's guard (`OutDir`) removes its
    // temporary files and lock on the way: the directory keeps its last committed state,
    // with a manifest that says so.
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| match cli.command {
        Command::Run(args) => run::main(args),
        Command::ExampleSweep(args) => example_sweep::main(args),
        Command::Merge(args) => merge::main(args),
        Command::Bench(args) => bench::main(args),
        Command::Paper(args) => paper::main(args),
    }));
    match result {
        Ok(Ok(code)) => code,
        Ok(Err(e)) => {
            tell!("error: {e:#}");
            ExitCode::from(2)
        }
        Err(_) => ExitCode::from(EXIT_PANIC),
    }
}

/// Any panic becomes one line on stderr (where and what), then the exit status
/// [`EXIT_PANIC`]; `RUST_BACKTRACE=1` adds Rust's own report with the backtrace.
fn install_panic_hook() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let what = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown panic".to_string());
        let at = info
            .location()
            .map(|l| format!(" at {}:{}", l.file(), l.line()))
            .unwrap_or_default();
        let thread = std::thread::current();
        tell!(
            "bgn: internal error (a bug, please report it): {what}{at} (thread {}); \
             exiting with status {EXIT_PANIC}, output directories keep their last \
             complete state",
            thread.name().unwrap_or("unnamed")
        );
        if std::env::var_os("RUST_BACKTRACE").is_some_and(|v| v != "0") {
            default(info);
        }
    }));
}
