//! CPU port of `shaders/update.wgsl`: apply the increment, recover the curvature, measure
//! the new polygon and decide the curve's status.
//!
//! Per curve: `kappa_j = -(d_j . w_j) / (tau l_j)` on the old polygon (SPEC §2), then
//! `X_j += d_j`, then area, length and the extreme edge lengths of the new polygon
//! (SPEC §3) by [`measure`]; the status checks are `model::record::classify`, applied by
//! `CurveState::record` (the WGSL kernel does both, in `shaders/shared/record.wgsl`).

#![allow(clippy::needless_range_loop, reason = "comparable to the WGSL")]

use crate::model::real::Real;
use crate::model::record::{StepDiagnostics, measure};

/// Applies `d` to `x` and returns the diagnostics of the new polygon.
pub fn update<T: Real>(x: &mut [[T; 2]], d: &[[T; 2]], tau: T) -> StepDiagnostics<T> {
    let n = x.len();
    let half = T::of(0.5);
    // Curvature on the old polygon: kappa_j = -(d_j . w_j) / (tau l_j).
    let mut max_curvature = T::zero();
    for j in 0..n {
        let prev = x[(j + n - 1) % n];
        let next = x[(j + 1) % n];
        let here = x[j];
        let w = [half * (next[1] - prev[1]), -half * (next[0] - prev[0])];
        let l = half
            * ((here[0] - prev[0]).hypot(here[1] - prev[1])
                + (next[0] - here[0]).hypot(next[1] - here[1]));
        let kappa = -(d[j][0] * w[0] + d[j][1] * w[1]) / (tau * l);
        // NaN-propagating maximum, so that a broken step is visible.
        if kappa.abs() > max_curvature || kappa.is_nan() {
            max_curvature = kappa.abs();
        }
    }
    for j in 0..n {
        x[j] = [x[j][0] + d[j][0], x[j][1] + d[j][1]];
    }
    measure(x, max_curvature)
}
