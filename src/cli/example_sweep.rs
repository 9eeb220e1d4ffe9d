//! `bgn example-sweep`: prints the built-in default sweep, a commented starting point for
//! one's own sweep file.

use std::io::Write;
use std::process::ExitCode;

use anyhow::Context;

#[derive(clap::Args)]
pub struct ExampleSweepArgs {}

pub fn main(_args: ExampleSweepArgs) -> anyhow::Result<ExitCode> {
    std::io::stdout()
        .write_all(bgn_ensemble::run::sweep::DEFAULT_SWEEP.as_bytes())
        .context("writing the example sweep to stdout")?;
    Ok(ExitCode::SUCCESS)
}
