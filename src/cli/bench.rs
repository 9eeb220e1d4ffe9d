//! `bgn bench`: node-steps per second of the full BGN step (SPEC §6) for every backend
//! and precision over a grid of batch sizes `B` and node counts `J` (see `bench.rs`).

use std::process::ExitCode;

use anyhow::Context;
use bgn_ensemble::model::flow::Flow;
use bgn_ensemble::model::real::Positions;
use bgn_ensemble::run::bench::{self, BenchConfig};
use bgn_ensemble::run::limits::MAX_CURVES;
use bgn_ensemble::{Backend, Precision};

#[derive(clap::Args)]
pub struct BenchArgs {
    /// Short repeats and a tight time box per point (under 2 minutes in all).
    #[arg(long)]
    quick: bool,
    /// Also write the results as JSON (`records`, `skipped`, `machine`, `adapter`,
    /// `threads`).
    #[arg(long, value_name = "FILE")]
    json: Option<std::path::PathBuf>,
    /// Only these backends (comma-separated: reference, cpu, gpu).
    #[arg(long, value_enum, value_delimiter = ',')]
    backend: Vec<Backend>,
    /// Only these precisions (comma-separated: f32, f64).
    #[arg(long, value_enum, value_delimiter = ',')]
    precision: Vec<Precision>,
    /// Batch sizes B instead of the default grid (comma-separated).
    #[arg(long, value_delimiter = ',')]
    curves: Vec<usize>,
    /// Node counts J instead of the default grid (comma-separated).
    #[arg(long, value_delimiter = ',')]
    nodes: Vec<usize>,
    /// Also time every GPU kernel with timestamp queries: device ns per node-step and the
    /// fraction of the wall time, per kernel (JSON: `profile` in each GPU record). Each
    /// dispatch then runs in a pass of its own, so compare rates with an unprofiled run.
    #[arg(long)]
    profile: bool,
    /// How positions are stored with f32 arithmetic: f32 (plain), f64 or fixed [default:
    /// each backend's own: f64 where the GPU has f64, else fixed, on the GPU; plain on
    /// the CPU]. A backend without it skips those points with the reason.
    #[arg(long, value_enum)]
    positions: Option<Positions>,
    /// Only these flows (comma-separated: mcf, forced, area_preserving, curve_diffusion)
    /// [default: all four]; JSON: `flow` and `ratio_vs_mcf` in each record.
    #[arg(long, value_delimiter = ',', value_name = "FLOW")]
    flow: Vec<String>,
    /// `F` of the forced flow's points.
    #[arg(long, value_name = "F", default_value_t = 1.0)]
    forcing: f64,
    /// Skip points with more nodes than this in all (default: 2^24 with --quick, 2^26
    /// otherwise).
    #[arg(long, value_name = "NODES")]
    max_nodes: Option<usize>,
}

/// The most nodes per curve, as in a sweep.
const MAX_BENCH_NODES: usize = 1 << 20;

pub fn main(args: BenchArgs) -> anyhow::Result<ExitCode> {
    let mut cfg = if args.quick {
        BenchConfig::quick()
    } else {
        BenchConfig::full()
    };
    if !args.backend.is_empty() {
        cfg.backends = args.backend;
    }
    if !args.flow.is_empty() {
        cfg.flows = args
            .flow
            .iter()
            .map(|name| {
                let forcing = (name == "forced").then_some(args.forcing);
                Flow::from_name(name, forcing).map_err(|e| anyhow::anyhow!("--flow: {e}"))
            })
            .collect::<anyhow::Result<_>>()?;
    }
    if !args.precision.is_empty() {
        cfg.precisions = args.precision;
    }
    if !args.curves.is_empty() {
        cfg.curves = args.curves;
    }
    if !args.nodes.is_empty() {
        cfg.nodes = args.nodes;
    }
    cfg.profile = args.profile;
    cfg.positions = args.positions;
    if let Some(n) = args.max_nodes {
        cfg.max_total_nodes = n;
    }
    if let Some(&j) = cfg.nodes.iter().find(|&&j| j < 3) {
        anyhow::bail!("--nodes {j}: a closed polygon needs at least 3 nodes");
    }
    if let Some(&j) = cfg.nodes.iter().find(|&&j| j > MAX_BENCH_NODES) {
        anyhow::bail!("--nodes {j}: at most {MAX_BENCH_NODES} (2^20) nodes per curve");
    }
    if let Some(&b) = cfg.curves.iter().find(|&&b| b == 0 || b > MAX_CURVES) {
        anyhow::bail!("--curves {b}: give 1 to {MAX_CURVES} curves");
    }
    say!("machine: {}", bench::machine());
    say!(
        "threads: {} (fast CPU backend; the reference runs on 1)",
        rayon::current_num_threads()
    );
    say!(
        "mode: {} (repeats of ~{} s, median of {}; tau = h^2, t <= {} from the initial curves)",
        if args.quick { "quick" } else { "full" },
        cfg.repeat_s,
        cfg.repeats,
        bench::T_BUDGET
    );
    say!("{}", bench::table_header());
    let started = std::time::Instant::now();
    let mut report = bench::run(&cfg, &mut |row| say!("{}", bench::table_row(&row)));
    report.quick = args.quick;
    say!("adapter: {}", report.adapter);
    say!(
        "{} points measured, {} skipped, {:.1} s",
        report.records.len(),
        report.skipped.len(),
        started.elapsed().as_secs_f64()
    );
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&report)?;
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
        say!("wrote {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}
