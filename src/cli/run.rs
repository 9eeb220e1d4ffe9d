//! `bgn run`: for now, the paper's flower on the CPU reference, with its diagnostics.

use std::process::ExitCode;

use anyhow::Context;
use bgn_ensemble::{Backend, Batch, Ensemble, Precision, RunConfig, Shape, Solver};

#[derive(clap::Args)]
pub struct RunArgs {
    /// Nodes of the flower.
    #[arg(long, default_value_t = 128)]
    nodes: usize,
}

pub fn main(args: RunArgs) -> anyhow::Result<ExitCode> {
    let shape = Shape::paper_flower();
    let mut batch = Batch::new();
    batch
        .push(&shape.sample(args.nodes))
        .context("initial flower")?;
    let h = 1.0 / args.nodes as f64;
    let t_end = 13.0 / 128.0;
    let mut ens = Ensemble::uniform(batch, h * h, t_end)?;
    let mut solver = Solver::new(Backend::Reference, Precision::F64)?;
    let cfg = RunConfig {
        output_times: RunConfig::every(Some(t_end / 8.0), t_end),
        ..RunConfig::default()
    };
    println!(
        "{:>10} {:>14} {:>14} {:>10} {:>12}",
        "t", "area", "length", "mesh", "max kappa"
    );
    let report = solver.run_observed(&mut ens, &cfg, &mut |cp| {
        let s = &cp.ensemble.states[0];
        let p = &cp.ensemble.params[0];
        println!(
            "{:>10.6} {:>14.10} {:>14.10} {:>10.6} {:>12.6}",
            s.t(p),
            s.area,
            s.length,
            s.mesh_ratio(),
            s.max_curvature
        );
        bgn_ensemble::solver::Flow::Continue
    })?;
    let s = &ens.states[0];
    println!(
        "status {}, {} steps, area-law error A(t) - (A0 - 2 pi t) = {:.3e}, {:.1} M node-steps/s",
        s.status,
        s.step,
        s.area - (s.area0 - 2.0 * std::f64::consts::PI * s.t(&ens.params[0])),
        report.node_steps_per_s() / 1e6
    );
    Ok(ExitCode::SUCCESS)
}
