//! CPU port of `shaders/update.wgsl`: apply the increment, recover the curvature, measure
//! the new polygon and decide the curve's status.
//!
//! Per curve: `kappa_j = -(d_j . w_j) / (tau l_j)` on the old polygon (SPEC §2), then
//! `X_j += d_j`, then area, length and the extreme edge lengths of the new polygon
//! (SPEC §3), summed as the positions are stored (`kernels::position`); the status checks are `model::record::classify`, applied by
//! `CurveState::record` (the WGSL kernel does both, in `shaders/shared/record.wgsl`).

#![allow(clippy::needless_range_loop, reason = "comparable to the WGSL")]

use crate::kernels::position::Position;
use crate::model::real::Real;
use crate::model::record::StepDiagnostics;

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
    // -(a / b) is -a / b exactly: negation commutes with correctly rounded division.
    fold_max(max, -normal_speed(wn, len_here, len_next, dj, tau));
}

/// `(d_j . w_j) / (tau l_j)` with `w_j = R wn / 2`, `l_j = (|h_j| + |h_{j+1}|) / 2`.
#[inline]
fn normal_speed<T: Real>(wn: [T; 2], len_here: T, len_next: T, dj: [T; 2], tau: T) -> T {
    let half = T::of(0.5);
    let w = [half * wn[1], -half * wn[0]];
    let l = half * (len_here + len_next);
    (dj[0] * w[0] + dj[1] * w[1]) / (tau * l)
}

/// `max <- |kappa|` where it is larger, or NaN where `kappa` is.
#[inline]
fn fold_max<T: Real>(max: &mut T, kappa: T) {
    if kappa.abs() > *max || kappa.is_nan() {
        *max = kappa.abs();
    }
}

/// Applies `d` to `x` and returns the diagnostics of the new polygon (`prev_length`: its
/// length after the previous step, for the fixed-point sums; `kernels::position`).
pub fn update<T: Real, X: Position<T>>(
    x: &mut [X],
    d: &[[T; 2]],
    tau: T,
    prev_length: T,
) -> StepDiagnostics<T> {
    let max_curvature = max_curvature(x, d, tau, None);
    apply(x, d, prev_length, max_curvature)
}

/// [`add_curvature`] with the curvature's offset (`F` of the forced flow, `kbar` of the
/// area-preserving one): `kappa_j = offset - (d_j . w_j) / (tau l_j)` where `offset != 0`,
/// else exactly [`add_curvature`] (`|kappa_j|` is the same either way).
#[inline]
pub fn add_curvature_offset<T: Real>(
    max: &mut T,
    wn: [T; 2],
    len_here: T,
    len_next: T,
    dj: [T; 2],
    tau: T,
    offset: T,
) {
    if offset == T::zero() {
        return add_curvature(max, wn, len_here, len_next, dj, tau);
    }
    fold_max(max, offset - normal_speed(wn, len_here, len_next, dj, tau));
}

/// `max_j |kappa_j|` with `kappa_j = offset - (d_j . w_j) / (tau l_j)` on the old polygon
/// `x` (`offset`: `F` of the forced flow, `kbar` of the area-preserving one; `None` for
/// mean curvature flow, where the sum is not formed at all so that its bits stay those of
/// [`add_curvature`]).
pub fn max_curvature<T: Real, X: Position<T>>(
    x: &[X],
    d: &[[T; 2]],
    tau: T,
    offset: Option<T>,
) -> T {
    let n = x.len();
    let mut max = T::zero();
    for j in 0..n {
        let prev = x[(j + n - 1) % n];
        let next = x[(j + 1) % n];
        let here = x[j];
        let len_here = X::edge_length(prev, here);
        let len_next = X::edge_length(here, next);
        let wn = X::diff(prev, next);
        match offset {
            None => add_curvature(&mut max, wn, len_here, len_next, d[j], tau),
            Some(f) => add_curvature_offset(&mut max, wn, len_here, len_next, d[j], tau, f),
        }
    }
    max
}

/// `X_j += d_j`, then area, length and the extreme edges of the new polygon, with the
/// step's `max_curvature` (the second half of [`update`]; the curve-diffusion step, whose
/// curvature is an unknown of its system, calls it directly).
pub fn apply<T: Real, X: Position<T>>(
    x: &mut [X],
    d: &[[T; 2]],
    prev_length: T,
    max_curvature: T,
) -> StepDiagnostics<T> {
    let n = x.len();
    for j in 0..n {
        x[j] = x[j].moved(d[j]);
    }
    // Area, length and the extreme edges of the new polygon (add_edge in
    // shaders/shared/record.wgsl): the edge from node j-1 to node j, node 0 first.
    let mut sums = X::sums_start(prev_length);
    let mut min_edge = T::infinity();
    let mut max_edge = T::zero();
    for j in 0..n {
        let (a, b) = (x[(j + n - 1) % n], x[j]);
        let e = X::edge_length(a, b);
        X::sums_add_edge(&mut sums, x[0], a, b, e);
        // Written so that a NaN edge makes min_edge NaN (the comparison fails).
        if e < min_edge || e.is_nan() {
            min_edge = e;
        }
        if e > max_edge || e.is_nan() {
            max_edge = e;
        }
    }
    StepDiagnostics {
        area: X::sums_area(&sums),
        length: X::sums_length(&sums),
        min_edge,
        max_edge,
        max_curvature,
    }
}
