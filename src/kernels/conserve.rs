//! CPU port of the area-preserving correction (SPEC §7), played after `solve` for curves of
//! [`Flow::AreaPreserving`](crate::model::flow::Flow::AreaPreserving); CPU port of
//! `shaders/conserve.wgsl` (which recomputes `w` and `D_0` from the positions instead of
//! binding them, and leaves `kbar` in `CurveReal.offset` for `update`).
//!
//! The step solves `M d - kbar w = b` with `sum_j w_j . d_j = 0`. `solve` has left
//! `d_b = M^{-1} b` in `d` and the factorisation of `M` in `sinv` and `z`; this kernel
//! sends the second right-hand side `w` through that factorisation
//! (`solve::solve_factored`), `d_w = M^{-1} w`, then
//!
//! ```text
//! kbar = -(w . d_b) / (w . d_w),    d = d_b + kbar d_w.
//! ```
//!
//! `w . d_w = w^T M^{-1} w > 0` for the SPD `M` unless `w = 0`; a value that is not
//! positive and finite is a singular system.

use crate::kernels::assemble::nodal_normals;
use crate::kernels::position::Position;
use crate::kernels::solve::{SolveFailure, solve_factored};
use crate::model::real::Real;

/// Turns `d = d_b` into the area-preserving increment and returns `kbar`. `w` and `dw`
/// are scratch of one entry per node.
pub fn conserve<T: Real, X: Position<T>>(
    x: &[X],
    diag: &[[T; 4]],
    sinv: &[[T; 4]],
    z: &[[T; 4]],
    d: &mut [[T; 2]],
    w: &mut [[T; 2]],
    dw: &mut [[T; 2]],
) -> Result<T, SolveFailure> {
    nodal_normals(x, w);
    solve_factored(diag, sinv, z, w, dw)?;
    let (mut wb, mut ww) = (T::zero(), T::zero());
    for j in 0..x.len() {
        wb += w[j][0] * d[j][0] + w[j][1] * d[j][1];
        ww += w[j][0] * dw[j][0] + w[j][1] * dw[j][1];
    }
    if !(ww > T::zero() && ww.is_finite() && wb.is_finite()) {
        return Err(SolveFailure::Singular);
    }
    let kbar = -wb / ww;
    for j in 0..x.len() {
        d[j] = [d[j][0] + kbar * dw[j][0], d[j][1] + kbar * dw[j][1]];
    }
    Ok(kbar)
}
