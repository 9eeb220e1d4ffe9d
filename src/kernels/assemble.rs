//! CPU port of `shaders/assemble.wgsl`: the per-node entries of the BGN system (SPEC §2).
//!
//! For node `j` of a curve with nodes `X_0 .. X_{J-1}` (periodic), with edge `j` joining
//! `X_{j-1}` to `X_j`:
//!
//! ```text
//! diag[j] = (D_xx, D_xy, D_yy, a_j),  D_j = w_j w_j^T / (tau l_j) + (a_j + a_{j+1}) I,
//! rhs[j]  = t_{j+1} - t_j,
//! ```
//!
//! with `a_j = 1/|h_j|`, `w_j = R(h_j + h_{j+1})/2`, `l_j = (|h_j| + |h_{j+1}|)/2` and the
//! unit tangents `t_j = h_j/|h_j|`. The off-diagonal block coupling nodes `j-1` and `j` is
//! `-a_j I`; it is stored with node `j`.

#![allow(clippy::needless_range_loop, reason = "comparable to the WGSL")]

use crate::kernels::position::Position;
use crate::model::real::Real;

/// The per-node entries of one node: what one GPU invocation of `assemble` writes.
#[inline]
pub fn assemble_node<T: Real, X: Position<T>>(x: &[X], j: usize, tau: T) -> ([T; 4], [T; 2]) {
    let n = x.len();
    let prev = x[(j + n - 1) % n];
    let here = x[j];
    let next = x[(j + 1) % n];
    // Edges h_j = X_j - X_{j-1} and h_{j+1} = X_{j+1} - X_j.
    assemble_edges(X::diff(prev, here), X::diff(here, next), tau)
}

/// The entries of the node between the edges `h0 = h_j` and `h1 = h_{j+1}`.
#[inline]
pub fn assemble_edges<T: Real>(h0: [T; 2], h1: [T; 2], tau: T) -> ([T; 4], [T; 2]) {
    let len0 = h0[0].hypot(h0[1]);
    let len1 = h1[0].hypot(h1[1]);
    let a0 = len0.recip();
    let a1 = len1.recip();
    let half = T::of(0.5);
    // w_j = R (h_j + h_{j+1}) / 2 with R(a, b) = (b, -a).
    let w = [half * (h0[1] + h1[1]), -half * (h0[0] + h1[0])];
    let l = half * (len0 + len1);
    let m = (tau * l).recip();
    let diag = [
        m * w[0] * w[0] + a0 + a1,
        m * w[0] * w[1],
        m * w[1] * w[1] + a0 + a1,
        a0,
    ];
    let rhs = [h1[0] * a1 - h0[0] * a0, h1[1] * a1 - h0[1] * a0];
    (diag, rhs)
}

/// Assembles every node of one curve.
pub fn assemble<T: Real, X: Position<T>>(x: &[X], tau: T, diag: &mut [[T; 4]], rhs: &mut [[T; 2]]) {
    for j in 0..x.len() {
        let (dj, rj) = assemble_node(x, j, tau);
        diag[j] = dj;
        rhs[j] = rj;
    }
}

/// The entries of the forced flow `V = -kappa + F` (SPEC §7): those of mean curvature
/// flow with the right-hand side `b_j + F w_j`. A separate function, so that mean
/// curvature flow never forms `F w_j` and keeps its bits.
#[inline]
pub fn assemble_edges_forced<T: Real>(
    h0: [T; 2],
    h1: [T; 2],
    tau: T,
    forcing: T,
) -> ([T; 4], [T; 2]) {
    let (diag, rhs) = assemble_edges(h0, h1, tau);
    let w = nodal_normal(h0, h1);
    (diag, [rhs[0] + forcing * w[0], rhs[1] + forcing * w[1]])
}

/// The entries of a node of a curve with forcing `F`: [`assemble_edges_forced`] where
/// `F != 0`, else [`assemble_edges`] (so `F = 0` is mean curvature flow bit for bit); port
/// of `node_entries` in `shaders/shared/flow_forced.wgsl`.
#[inline]
pub fn assemble_edges_with<T: Real>(
    h0: [T; 2],
    h1: [T; 2],
    tau: T,
    forcing: T,
) -> ([T; 4], [T; 2]) {
    if forcing != T::zero() {
        assemble_edges_forced(h0, h1, tau, forcing)
    } else {
        assemble_edges(h0, h1, tau)
    }
}

/// The weighted nodal normal `w_j = R (h_j + h_{j+1}) / 2`, `R(a, b) = (b, -a)`: outward
/// for a counter-clockwise curve, of length about `l_j` (formed as in [`assemble_edges`]).
#[inline]
pub fn nodal_normal<T: Real>(h0: [T; 2], h1: [T; 2]) -> [T; 2] {
    let half = T::of(0.5);
    [half * (h0[1] + h1[1]), -half * (h0[0] + h1[0])]
}

/// Assembles every node of one curve of the forced flow.
pub fn assemble_forced<T: Real, X: Position<T>>(
    x: &[X],
    tau: T,
    forcing: T,
    diag: &mut [[T; 4]],
    rhs: &mut [[T; 2]],
) {
    let n = x.len();
    for j in 0..n {
        let (prev, here, next) = (x[(j + n - 1) % n], x[j], x[(j + 1) % n]);
        let (dj, rj) = assemble_edges_with(X::diff(prev, here), X::diff(here, next), tau, forcing);
        diag[j] = dj;
        rhs[j] = rj;
    }
}

/// The weighted nodal normals `w_j` of one curve (the second right-hand side of the
/// area-preserving flow).
pub fn nodal_normals<T: Real, X: Position<T>>(x: &[X], w: &mut [[T; 2]]) {
    let n = x.len();
    for j in 0..n {
        let (prev, here, next) = (x[(j + n - 1) % n], x[j], x[(j + 1) % n]);
        w[j] = nodal_normal(X::diff(prev, here), X::diff(here, next));
    }
}
