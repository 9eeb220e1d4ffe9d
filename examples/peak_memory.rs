//! Peak memory of one run against the batch's own state (target: under 3x).
//!
//! `cargo run --release --example peak_memory -- cpu f64 65536 256 20` builds `B` curves
//! of `J` nodes, runs `steps` steps through `Solver::run`, and prints the bytes of the
//! batch's own state: the ensemble's f64 positions (16 B per node), offsets and per-curve
//! parameters and states. Run it under `/usr/bin/time -v` and compare "Maximum resident
//! set size" with that figure.

use bgn_ensemble::backend::solver::RunConfig;
use bgn_ensemble::model::state::{CurveParams, CurveState};
use bgn_ensemble::run::bench;
use bgn_ensemble::{Backend, Precision, Solver};
use clap::ValueEnum;

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().collect();
    let usage = "usage: peak_memory BACKEND PRECISION CURVES NODES STEPS";
    anyhow::ensure!(a.len() == 6, "{usage}");
    let backend = Backend::from_str(&a[1], false).map_err(anyhow::Error::msg)?;
    let precision = Precision::from_str(&a[2], false).map_err(anyhow::Error::msg)?;
    let curves: usize = a[3].parse()?;
    let nodes: usize = a[4].parse()?;
    let steps: u64 = a[5].parse()?;
    let tau = 1.0 / (nodes * nodes) as f64;
    let mut ens = bench::ensemble(
        curves,
        nodes,
        tau,
        steps,
        bgn_ensemble::model::flow::Flow::Mcf,
    )?;
    let state = ens.batch.total_nodes() * 16
        + (curves + 1) * 4
        + curves * (std::mem::size_of::<CurveParams>() + std::mem::size_of::<CurveState>());
    let mut solver = Solver::new(backend, precision)?;
    let report = solver.run(&mut ens, &RunConfig::default())?;
    println!(
        "{backend} {precision} B={curves} J={nodes}: {} steps, batch state {:.1} MiB, {:.1} M node-steps/s ({})",
        steps,
        state as f64 / (1 << 20) as f64,
        report.node_steps_per_s() / 1e6,
        report.device
    );
    Ok(())
}
