//! CPU port of `shaders/update.wgsl`: apply the increment, recover the curvature, measure
//! the new polygon and decide the curve's status.
//!
//! Per curve: `kappa_j = -(d_j . w_j) / (tau l_j)` on the old polygon (SPEC §2), then
//! `X_j += d_j`, then area, length and the extreme edge lengths of the new polygon
//! (SPEC §3) and the status checks of [`classify`].

#![allow(clippy::needless_range_loop, reason = "comparable to the WGSL")]

use crate::real::Real;
use crate::status::Status;

/// Diagnostics of one polygon after a step: what the GPU writes per curve.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepDiagnostics<T> {
    pub area: T,
    pub length: T,
    pub min_edge: T,
    pub max_edge: T,
    /// `max_j |kappa_j|` of the discrete curvature of this step.
    pub max_curvature: T,
}

/// Thresholds of the status checks.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Limits {
    /// An edge shorter than this fraction of the mean edge `L/J` has collapsed.
    pub min_edge_fraction: f64,
    /// A curve whose area falls below `max(fraction * A_0, 4 pi tau)` (the area the flow
    /// removes in two steps) is extinct.
    pub extinction_area_fraction: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            min_edge_fraction: 1e-3,
            extinction_area_fraction: 1e-3,
        }
    }
}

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

/// Area, length and extreme edge lengths of a polygon (SPEC §3).
pub fn measure<T: Real>(x: &[[T; 2]], max_curvature: T) -> StepDiagnostics<T> {
    let n = x.len();
    let mut area = T::zero();
    let mut length = T::zero();
    let mut min_edge = T::infinity();
    let mut max_edge = T::zero();
    for j in 0..n {
        let a = x[(j + n - 1) % n];
        let b = x[j];
        area += a[0] * b[1] - a[1] * b[0];
        let e = (b[0] - a[0]).hypot(b[1] - a[1]);
        length += e;
        // Written so that a NaN edge makes min_edge NaN (the comparison fails).
        if e < min_edge || e.is_nan() {
            min_edge = e;
        }
        if e > max_edge || e.is_nan() {
            max_edge = e;
        }
    }
    StepDiagnostics {
        area: area * T::of(0.5),
        length,
        min_edge,
        max_edge,
        max_curvature,
    }
}

/// The status of a curve after a step: `None` while it keeps running.
pub fn classify<T: Real>(
    diag: &StepDiagnostics<T>,
    nodes: usize,
    area0: T,
    tau: T,
    limits: &Limits,
) -> Option<Status> {
    let finite = diag.area.is_finite()
        && diag.length.is_finite()
        && diag.min_edge.is_finite()
        && diag.max_edge.is_finite()
        && diag.max_curvature.is_finite();
    if !finite {
        return Some(Status::NonFinite);
    }
    let extinct_below =
        (T::of(limits.extinction_area_fraction) * area0).max(T::of(4.0) * T::PI() * tau);
    if diag.area < extinct_below {
        return Some(Status::Extinct);
    }
    let mean_edge = diag.length / T::of(nodes as f64);
    if diag.min_edge < T::of(limits.min_edge_fraction) * mean_edge {
        return Some(Status::EdgeCollapse);
    }
    None
}
