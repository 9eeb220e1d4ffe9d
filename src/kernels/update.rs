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

/// The curvature of one node, `kappa_j = -(d_j . w_j) / (tau l_j)` on the old polygon
/// (SPEC §2), with `w_j = R (X_{j+1} - X_{j-1}) / 2` from `wn = X_{j+1} - X_{j-1}` and
/// `l_j = (|h_j| + |h_{j+1}|) / 2`, folded into the NaN-propagating maximum `max` (so that
/// a broken step is visible). Shared with the fused `step` port, as `add_curvature` in
/// `shaders/shared/record.wgsl`.
#[inline]
pub fn add_curvature<T: Real>(
    max: &mut T,
    wn: [T; 2],
    len_here: T,
    len_next: T,
    dj: [T; 2],
    tau: T,
) {
    let half = T::of(0.5);
    let w = [half * wn[1], -half * wn[0]];
    let l = half * (len_here + len_next);
    let kappa = -(dj[0] * w[0] + dj[1] * w[1]) / (tau * l);
    if kappa.abs() > *max || kappa.is_nan() {
        *max = kappa.abs();
    }
}

/// Applies `d` to `x` and returns the diagnostics of the new polygon.
pub fn update<T: Real>(x: &mut [[T; 2]], d: &[[T; 2]], tau: T) -> StepDiagnostics<T> {
    let n = x.len();
    // Curvature on the old polygon.
    let mut max_curvature = T::zero();
    for j in 0..n {
        let prev = x[(j + n - 1) % n];
        let next = x[(j + 1) % n];
        let here = x[j];
        let len_here = (here[0] - prev[0]).hypot(here[1] - prev[1]);
        let len_next = (next[0] - here[0]).hypot(next[1] - here[1]);
        let wn = [next[0] - prev[0], next[1] - prev[1]];
        add_curvature(&mut max_curvature, wn, len_here, len_next, d[j], tau);
    }
    for j in 0..n {
        x[j] = [x[j][0] + d[j][0], x[j][1] + d[j][1]];
    }
    measure(x, max_curvature)
}
