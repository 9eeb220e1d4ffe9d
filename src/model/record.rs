//! What one step reports for a curve and how its status follows from it: the rules every
//! engine shares (the WGSL kernels mirror them in `shaders/`).
//!
//! [`measure`] is the polygon measurement of SPEC §3 (area, length, extreme edges);
//! [`classify`] turns a step's [`StepDiagnostics`] into a final [`Status`] or `None`.

use crate::model::real::Real;
use crate::model::status::Status;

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
/// `can_vanish`: whether the curve's flow can make it vanish (`Flow::can_vanish`); for the
/// area-preserving flows `extinct` is not an outcome, and a collapsing curve ends as a
/// failure instead.
pub fn classify<T: Real>(
    diag: &StepDiagnostics<T>,
    nodes: usize,
    area0: T,
    tau: T,
    limits: &Limits,
    can_vanish: bool,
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
    if can_vanish && diag.area < extinct_below {
        return Some(Status::Extinct);
    }
    let mean_edge = diag.length / T::of(nodes as f64);
    if diag.min_edge < T::of(limits.min_edge_fraction) * mean_edge {
        return Some(Status::EdgeCollapse);
    }
    None
}
