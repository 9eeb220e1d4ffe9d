//! The paper's experiments: BGN against spectral reference flows from the backward error
//! analysis, and the tables of the paper (`bgn paper`).
//!
//! - [`spectral`]: the shared toolkit (grid calculus, RK4, rates, dual norms, `T`);
//! - [`reference_flow`]: the spectral reference flow `Y^[0]` and its band-limited curves;
//! - [`expansions`]: the expansions behind `Y^[2]` (SPEC §5);
//! - [`reference_flow_y2`]: the second approximation flow `Y^[2]`;
//! - [`measures`]: errors and defects against a reference flow;
//! - [`tables`]: the paper's tables and their convergence rates;
//! - [`plot`]: log-log convergence plots.

pub mod expansions;
pub mod measures;
pub mod plot;
pub mod reference_flow;
pub mod reference_flow_y2;
pub mod spectral;
pub mod tables;

use crate::backend::solver::Flow;

/// A [`crate::backend::Solver`] observer's answer after a measurement that may fail:
/// continue, or keep the first error in `failure` and stop the run.
pub(crate) fn continue_or_stop<E>(result: Result<(), E>, failure: &mut Option<E>) -> Flow {
    match result {
        Ok(()) => Flow::Continue,
        Err(e) => {
            *failure = Some(e);
            Flow::Stop
        }
    }
}
