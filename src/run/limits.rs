//! The bounds on what a sweep may ask for, checked before anything is built, so that no
//! input hangs, fills memory or overflows a counter. Every limit is listed here; each
//! message names the key or file, the value and the limit, and how to raise it where
//! raising makes sense.
//!
//! | quantity | limit | where it is checked |
//! | --- | --- | --- |
//! | curves per sweep | [`MAX_CURVES`] = 10^7 | `Sweep::parse` (the expansion is held in memory) |
//! | output times per run | [`MAX_OUTPUT_TIMES`] = 10^5 | `Sweep::parse` (`output_every`, `save_at`) |
//! | nodes per curve | 2^20 | `Sweep::parse` (`nodes`), polygon files |
//! | steps per curve | [`MAX_STEPS`] = 2^32 - 1 | [`check`] (the GPU counts steps in 32 bits) |
//! | nodes per run | [`MAX_NODES_PER_RUN`] = 2^32 | [`check`] |
//! | node-steps per run | [`DEFAULT_MAX_NODE_STEPS`] = 10^13, `--max-node-steps` | [`check`] |
//! | bytes of a sweep or polygon file | see `model::input_file` | when the file is read |
//!
//! A run is the curves of one shard (`--shard K/N`), so a sweep over a limit per run can
//! still run as shards.

use crate::model::state::CurveParams;
use crate::run::ensemble::Plan;

pub use crate::model::state::MAX_STEPS;
pub use crate::run::sweep::{MAX_CURVES, MAX_OUTPUT_TIMES};

/// The most nodes one run may hold: its `final_polygons` table has a row per node, and
/// 2^32 rows are about 170 GB of CSV.
pub const MAX_NODES_PER_RUN: u64 = 1 << 32;

/// The default bound on the node-steps (SPEC §6) of one run: about 9 hours of the fast
/// CPU backend on this project's 2-core machine (300 M node-steps/s in f64), or 17
/// minutes at 10 G node-steps/s. Raised with `bgn run --max-node-steps`.
pub const DEFAULT_MAX_NODE_STEPS: u64 = 10_000_000_000_000;

/// What one run may cost.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Budget {
    /// Planned node-steps of the run (`--max-node-steps`).
    pub max_node_steps: u64,
}

impl Default for Budget {
    fn default() -> Budget {
        Budget {
            max_node_steps: DEFAULT_MAX_NODE_STEPS,
        }
    }
}

/// Checks the curves `ids` of a plan (one shard) against the limits: every curve's step
/// count, then the nodes and node-steps of all of them. Curves that cannot run for their
/// own reasons (a bad polygon) are left to the run, which reports them per curve.
pub fn check(plan: &Plan, ids: &[usize], budget: Budget) -> Result<(), String> {
    let mut nodes = 0u64;
    let mut node_steps = 0u128;
    for &id in ids {
        let c = &plan.curves[id];
        if c.invalid.is_some() || c.nodes == 0 {
            continue;
        }
        let family = &plan.sweep.families[c.spec.family];
        let p = match c.params {
            Some(p) => p,
            None => {
                let tau = c.spec.step.tau(c.nodes);
                let e = CurveParams::new(tau, c.spec.t_end)
                    .err()
                    .map_or_else(|| "no time step".to_string(), |e| e.to_string());
                return Err(format!(
                    "curve {id} (family {} `{}`, J = {}): {e}",
                    c.spec.family + 1,
                    family.name.escape_debug(),
                    c.nodes
                ));
            }
        };
        nodes += c.nodes as u64;
        node_steps += c.nodes as u128 * u128::from(p.steps);
    }
    if nodes > MAX_NODES_PER_RUN {
        return Err(format!(
            "the run holds {nodes} nodes ({} curves), over the limit of {MAX_NODES_PER_RUN} \
             (2^32) nodes per run: fewer or coarser curves, or split the sweep with \
             --shard K/N",
            ids.len()
        ));
    }
    if node_steps > u128::from(budget.max_node_steps) {
        return Err(format!(
            "the run plans {:.4e} node-steps, over the limit of {:.4e} (about {} on 300 M \
             node-steps/s): if you mean it, raise the limit with --max-node-steps {}",
            node_steps as f64,
            budget.max_node_steps as f64,
            duration(node_steps as f64 / 3e8),
            node_steps.next_power_of_two().min(u128::from(u64::MAX))
        ));
    }
    Ok(())
}

/// Seconds in the largest unit that keeps them readable.
fn duration(s: f64) -> String {
    if s < 120.0 {
        format!("{s:.0} s")
    } else if s < 7200.0 {
        format!("{:.0} minutes", s / 60.0)
    } else if s < 2.0 * 86400.0 {
        format!("{:.0} hours", s / 3600.0)
    } else if s < 730.0 * 86400.0 {
        format!("{:.0} days", s / 86400.0)
    } else {
        format!("{:.1e} years", s / (365.25 * 86400.0))
    }
}
