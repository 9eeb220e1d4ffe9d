//! The `bgn` command line: one file per subcommand.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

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

pub fn main() -> ExitCode {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn")).init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run(args) => run::main(args),
        Command::ExampleSweep(args) => example_sweep::main(args),
        Command::Merge(args) => merge::main(args),
        Command::Bench(args) => bench::main(args),
        Command::Paper(args) => paper::main(args),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
