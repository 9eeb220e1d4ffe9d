//! `bgn merge DIR... [--out DIR]`: combines the outputs of the shards of one sweep
//! (`bgn run --shard K/N`) into one set, identical to that of a single-machine run.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

#[derive(clap::Args)]
pub struct MergeArgs {
    /// Output directories of the shards (all N of them, any order).
    #[arg(required = true, value_name = "DIR")]
    dirs: Vec<PathBuf>,
    /// Where the merged outputs go.
    #[arg(long, value_name = "DIR", default_value = "bgn-out")]
    out: PathBuf,
    /// No summary table.
    #[arg(long)]
    quiet: bool,
}

pub fn main(args: MergeArgs) -> anyhow::Result<ExitCode> {
    if args.dirs.iter().any(|d| d == &args.out) {
        anyhow::bail!(
            "--out {} is one of the shard directories; merge into a new directory",
            args.out.display()
        );
    }
    let what = format!(
        "bgn merge ({} shards) --out {}",
        args.dirs.len(),
        args.out.display()
    );
    let mut out = bgn_ensemble::run::output::OutDir::lock(&args.out, &what)?;
    bgn_ensemble::run::output::merge(&args.dirs, &mut out)
        .with_context(|| format!("merging {} shard directories", args.dirs.len()))?;
    if !args.quiet {
        let m = bgn_ensemble::run::output::read_manifest(&args.out)?;
        say!(
            "merged {} shards: {} curves into {}",
            args.dirs.len(),
            m.curves,
            args.out.display()
        );
        for (k, v) in &m.counts {
            say!("  {k:<28} {v:>8}");
        }
    }
    Ok(ExitCode::SUCCESS)
}
