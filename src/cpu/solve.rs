//! CPU port of `shaders/solve.wgsl`: the periodic block-tridiagonal solve of one curve.
//!
//! The system (SPEC §2) is `D_j d_j - a_j d_{j-1} - a_{j+1} d_{j+1} = b_j` for `j` mod `J`,
//! symmetric positive definite. It is solved by bordering node 0:
//!
//! 1. Nodes `1 .. J-1` form an open block-tridiagonal SPD system `T'` (a principal
//!    submatrix). One block-Thomas sweep solves `T' y = b'` and `T' Z = C`, where the two
//!    columns `C` hold the coupling to node 0: `a_1 I` in row 1 and `a_0 I` in row `J-1`.
//!    Then `d_j = y_j + Z_j d_0`.
//! 2. Row 0 gives the 2x2 Schur complement
//!    `(D_0 - a_1 Z_1 - a_0 Z_{J-1}) d_0 = b_0 + a_1 y_1 + a_0 y_{J-1}`,
//!    which is singular exactly when the whole system is (nodal normals that do not span
//!    the plane).
//!
//! Block Thomas on `T'` (coupling `-a_j` between nodes `j-1` and `j`):
//! `S_1 = D_1`, `S_j = D_j - a_j^2 S_{j-1}^{-1}`, `g_j = r_j + a_j S_{j-1}^{-1} g_{j-1}`, then
//! `x_{J-1} = S_{J-1}^{-1} g_{J-1}`, `x_j = S_j^{-1} (g_j + a_{j+1} x_{j+1})`. Every `S_j`
//! is SPD, so no pivoting is needed; a pivot that is not positive definite means an edge
//! of zero length or non-finite input.

#![allow(clippy::needless_range_loop, reason = "comparable to the WGSL")]

use crate::real::Real;

/// Why a solve failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SolveFailure {
    /// A pivot of the open system is not positive definite or not finite.
    #[error(
        "the BGN system is not positive definite at node {node} (an edge of zero length or a \
         non-finite coordinate)"
    )]
    Pivot { node: usize },
    /// The 2x2 Schur complement of node 0 is singular to working precision.
    #[error("the BGN system is singular: the nodal normals do not span the plane")]
    Singular,
}

/// `det <= SINGULAR_FACTOR * eps * tr^2` flags a singular Schur complement. For a 2x2
/// SPD matrix `det / tr^2 ~ 1 / cond`, so this rejects a condition number above about
/// `1 / (64 eps)` (1.3e5 in f32, 7e13 in f64), past which `d_0` has no correct digit left.
pub const SINGULAR_FACTOR: f64 = 64.0;

/// Inverse of the symmetric 2x2 matrix `(xx, xy, yy)`, or `None` if it is not SPD.
#[inline]
pub fn inverse_spd<T: Real>(s: [T; 3]) -> Option<[T; 3]> {
    let det = s[0] * s[2] - s[1] * s[1];
    if !(det > T::zero() && s[0] > T::zero() && det.is_finite()) {
        return None;
    }
    let r = det.recip();
    Some([s[2] * r, -s[1] * r, s[0] * r])
}

/// `S v` for symmetric `S = (xx, xy, yy)`.
#[inline]
fn sym_mul<T: Real>(s: [T; 3], v: [T; 2]) -> [T; 2] {
    [s[0] * v[0] + s[1] * v[1], s[1] * v[0] + s[2] * v[1]]
}

/// `S Z` for symmetric `S` and a row-major 2x2 `Z = (xx, xy, yx, yy)`.
#[inline]
fn sym_mul_mat<T: Real>(s: [T; 3], z: [T; 4]) -> [T; 4] {
    [
        s[0] * z[0] + s[1] * z[2],
        s[0] * z[1] + s[1] * z[3],
        s[1] * z[0] + s[2] * z[2],
        s[1] * z[1] + s[2] * z[3],
    ]
}

/// Solves one curve's system. `diag` and `rhs` are what `assemble` wrote; `sinv` and `z`
/// are scratch (one entry per node); the increment is written to `d`.
pub fn solve<T: Real>(
    diag: &[[T; 4]],
    rhs: &[[T; 2]],
    sinv: &mut [[T; 4]],
    z: &mut [[T; 4]],
    d: &mut [[T; 2]],
) -> Result<(), SolveFailure> {
    let n = diag.len();
    let zero = T::zero();
    let a = |j: usize| diag[j % n][3];

    // Forward sweep over nodes 1 .. n-1; y is accumulated in d, Z in z.
    for j in 1..n {
        let mut s = [diag[j][0], diag[j][1], diag[j][2]];
        let mut g = rhs[j];
        // Right-hand side columns of the coupling to node 0.
        let mut c = [zero; 4];
        if j == 1 {
            c[0] += a(1);
            c[3] += a(1);
        }
        if j == n - 1 {
            c[0] += a(0);
            c[3] += a(0);
        }
        if j > 1 {
            let aj = a(j);
            let p = [sinv[j - 1][0], sinv[j - 1][1], sinv[j - 1][2]];
            s[0] -= aj * aj * p[0];
            s[1] -= aj * aj * p[1];
            s[2] -= aj * aj * p[2];
            let pg = sym_mul(p, d[j - 1]);
            g = [g[0] + aj * pg[0], g[1] + aj * pg[1]];
            let pz = sym_mul_mat(p, z[j - 1]);
            for k in 0..4 {
                c[k] += aj * pz[k];
            }
        }
        let Some(inv) = inverse_spd(s) else {
            return Err(SolveFailure::Pivot { node: j });
        };
        sinv[j] = [inv[0], inv[1], inv[2], zero];
        d[j] = g;
        z[j] = c;
    }

    // Back substitution: x_{n-1} = S^{-1} g_{n-1}, x_j = S_j^{-1} (g_j + a_{j+1} x_{j+1}).
    for j in (1..n).rev() {
        let p = [sinv[j][0], sinv[j][1], sinv[j][2]];
        let (mut g, mut c) = (d[j], z[j]);
        if j < n - 1 {
            let an = a(j + 1);
            g = [g[0] + an * d[j + 1][0], g[1] + an * d[j + 1][1]];
            for k in 0..4 {
                c[k] += an * z[j + 1][k];
            }
        }
        d[j] = sym_mul(p, g);
        z[j] = sym_mul_mat(p, c);
    }

    // Row 0: the 2x2 Schur complement.
    let (a0, a1) = (a(0), a(1));
    let (z1, zl) = (z[1], z[n - 1]);
    let s = [
        diag[0][0] - a1 * z1[0] - a0 * zl[0],
        diag[0][1] - a1 * z1[1] - a0 * zl[1],
        diag[0][1] - a1 * z1[2] - a0 * zl[2],
        diag[0][2] - a1 * z1[3] - a0 * zl[3],
    ];
    let r = [
        rhs[0][0] + a1 * d[1][0] + a0 * d[n - 1][0],
        rhs[0][1] + a1 * d[1][1] + a0 * d[n - 1][1],
    ];
    let det = s[0] * s[3] - s[1] * s[2];
    let tr = s[0] + s[3];
    let bound = T::of(SINGULAR_FACTOR) * T::epsilon() * tr * tr;
    if !(det > bound && det.is_finite()) {
        return Err(SolveFailure::Singular);
    }
    let d0 = [
        (s[3] * r[0] - s[1] * r[1]) / det,
        (s[0] * r[1] - s[2] * r[0]) / det,
    ];
    d[0] = d0;
    for j in 1..n {
        let zj = z[j];
        d[j] = [
            d[j][0] + zj[0] * d0[0] + zj[1] * d0[1],
            d[j][1] + zj[2] * d0[0] + zj[3] * d0[1],
        ];
    }
    Ok(())
}
