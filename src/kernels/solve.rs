//! CPU port of `shaders/solve.wgsl`: the periodic block-tridiagonal solve of one curve.
//!
//! The system (SPEC §2) is `D_j d_j - a_j d_{j-1} - a_{j+1} d_{j+1} = b_j` for `j` mod `J`,
//! symmetric positive definite. It is solved by bordering node 0:
//!
//! 1. Nodes `1 .. J-1` form an open block-tridiagonal SPD system `T'` (a principal
//!    submatrix) with the block factorisation `T' = L D L^T`, `D = diag(S_j)`,
//!    `L_{j,j-1} = -a_j S_{j-1}^{-1}`:
//!    `S_1 = D_1`, `S_j = D_j - a_j^2 S_{j-1}^{-1}`. Every `S_j` is SPD, so no pivoting is
//!    needed; a pivot that is not positive definite means an edge of zero length or
//!    non-finite input.
//! 2. With `d' = (d_1 .. d_{J-1})`, rows `1 .. J-1` read `T' d' = b' + C d_0`, where the two
//!    columns `C` hold the coupling to node 0: `a_1 I` in row 1 and `a_0 I` in row `J-1`.
//!    The forward sweep `L u = r` is run for `b'` and for `C` at once:
//!    `g_j = b_j + a_j S_{j-1}^{-1} g_{j-1}`, `c_j = C_j + a_j S_{j-1}^{-1} c_{j-1}`.
//! 3. Row 0 gives the 2x2 Schur complement
//!    `(D_0 - C^T T'^{-1} C) d_0 = b_0 + C^T T'^{-1} b'`, and since
//!    `T'^{-1} = L^{-T} D^{-1} L^{-1}`, both products are sums over the forward sweep:
//!    `C^T T'^{-1} C = sum_j c_j^T S_j^{-1} c_j`, `C^T T'^{-1} b' = sum_j c_j^T S_j^{-1} g_j`.
//!    The complement is singular exactly when the whole system is (nodal normals that
//!    do not span the plane).
//! 4. Back substitution `L^T d' = D^{-1} (g + c d_0)`:
//!    `d_{J-1} = S_{J-1}^{-1} (g_{J-1} + c_{J-1} d_0)`,
//!    `d_j = S_j^{-1} (g_j + c_j d_0 + a_{j+1} d_{j+1})`.
//!
//! Scratch per node: `sinv = (S_j^{-1}, a_j)` (xx, xy, yy, a), `z = c_j` (row-major xx, xy, yx,
//! yy) and `g_j`, kept in `d` until the back substitution overwrites it.

#![allow(clippy::needless_range_loop, reason = "comparable to the WGSL")]

use crate::model::real::Real;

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

/// The pivot of node `j` of the forward sweep, `S_j = D_j - a_j^2 S_{j-1}^{-1}` (just `D_j`
/// at node 1), inverted: shared by [`Sweep::eliminate`] and [`Chain::eliminate`], so the
/// two passes of the fused step form the very same `S_j`. `None` where not SPD.
#[inline]
pub fn pivot_inverse<T: Real>(dj: [T; 4], j: usize, p_prev: [T; 3]) -> Option<[T; 3]> {
    let aj = dj[3];
    let mut s = [dj[0], dj[1], dj[2]];
    if j > 1 {
        s[0] -= aj * aj * p_prev[0];
        s[1] -= aj * aj * p_prev[1];
        s[2] -= aj * aj * p_prev[2];
    }
    inverse_spd(s)
}

/// `S v` for symmetric `S = (xx, xy, yy)`.
#[inline]
pub fn sym_mul<T: Real>(s: [T; 3], v: [T; 2]) -> [T; 2] {
    [s[0] * v[0] + s[1] * v[1], s[1] * v[0] + s[2] * v[1]]
}

/// `S Z` for symmetric `S` and a row-major 2x2 `Z = (xx, xy, yx, yy)`.
#[inline]
pub fn sym_mul_mat<T: Real>(s: [T; 3], z: [T; 4]) -> [T; 4] {
    [
        s[0] * z[0] + s[1] * z[2],
        s[0] * z[1] + s[1] * z[3],
        s[1] * z[0] + s[2] * z[2],
        s[1] * z[1] + s[2] * z[3],
    ]
}

/// The running state of the forward sweep over nodes `1 .. J-1` (shared by [`solve`] and
/// the fused `step::step`, as `Sweep` in `shaders/shared/algebra.wgsl`): the two Schur
/// sums `m = sum c^T S^{-1} c` (symmetric: xx, xy, yy) and `q = sum c^T S^{-1} g`, and of
/// node `j-1` its `S^{-1}`, `S^{-1} g` and `S^{-1} c`.
#[derive(Clone, Copy, Debug)]
pub struct Sweep<T> {
    m: [T; 3],
    q: [T; 2],
    p_prev: [T; 3],
    pg: [T; 2],
    pc: [T; 4],
}

/// What the forward sweep stores of node `j`: `sinv = (S_j^{-1}, a_j)`, `g_j` (kept in
/// `d`) and `c_j` (in `z`).
pub type Pivot<T> = ([T; 4], [T; 2], [T; 4]);

impl<T: Real> Default for Sweep<T> {
    fn default() -> Self {
        let zero = T::zero();
        Sweep {
            m: [zero; 3],
            q: [zero; 2],
            p_prev: [zero; 3],
            pg: [zero; 2],
            pc: [zero; 4],
        }
    }
}

impl<T: Real> Sweep<T> {
    /// Eliminates node `j` (`1 <= j < n`) with its entries `dj` (`a_j` in `dj[3]`) and
    /// `bj`; `a0 = a_0` couples node `n-1` to node 0. `None` where the pivot is not SPD.
    #[inline]
    pub fn eliminate(
        &mut self,
        j: usize,
        n: usize,
        dj: [T; 4],
        bj: [T; 2],
        a0: T,
    ) -> Option<Pivot<T>> {
        let aj = dj[3];
        let mut g = bj;
        // Right-hand side columns of the coupling to node 0.
        let mut c = [T::zero(); 4];
        if j == 1 {
            c[0] += aj;
            c[3] += aj;
        }
        if j == n - 1 {
            c[0] += a0;
            c[3] += a0;
        }
        if j > 1 {
            g = [g[0] + aj * self.pg[0], g[1] + aj * self.pg[1]];
            for k in 0..4 {
                c[k] += aj * self.pc[k];
            }
        }
        let inv = pivot_inverse(dj, j, self.p_prev)?;
        self.absorb(inv, g, c);
        Some(([inv[0], inv[1], inv[2], aj], g, c))
    }

    /// Eliminates node `j` again for another right-hand side `bj`, with the pivot
    /// `sinv_j = (S_j^{-1}, a_j)` and coupling `c_j` that [`Self::eliminate`] stored
    /// (`c_j` does not depend on the right-hand side): the same operations as
    /// [`Self::eliminate`], so the same bits, without forming or inverting `S_j`.
    /// Returns `g_j`.
    #[inline]
    pub fn eliminate_factored(
        &mut self,
        j: usize,
        sinv_j: [T; 4],
        cj: [T; 4],
        bj: [T; 2],
    ) -> [T; 2] {
        let aj = sinv_j[3];
        let mut g = bj;
        if j > 1 {
            g = [g[0] + aj * self.pg[0], g[1] + aj * self.pg[1]];
        }
        self.absorb([sinv_j[0], sinv_j[1], sinv_j[2]], g, cj);
        g
    }

    /// Takes node `j`'s `S_j^{-1}`, `g_j` and `c_j` into the running sums.
    #[inline]
    fn absorb(&mut self, inv: [T; 3], g: [T; 2], c: [T; 4]) {
        self.p_prev = inv;
        let pc = sym_mul_mat(inv, c);
        self.pg = sym_mul(inv, g);
        self.pc = pc;
        // c^T (S^{-1} c) and c^T (S^{-1} g); c is row-major (xx, xy, yx, yy).
        self.m[0] += c[0] * pc[0] + c[2] * pc[2];
        self.m[1] += c[0] * pc[1] + c[2] * pc[3];
        self.m[2] += c[1] * pc[1] + c[3] * pc[3];
        self.q[0] += pc[0] * g[0] + pc[2] * g[1];
        self.q[1] += pc[1] * g[0] + pc[3] * g[1];
    }

    /// `d_0` from the 2x2 Schur complement of node 0 with entries `diag0`, `rhs0`.
    #[inline]
    pub fn schur(&self, diag0: [T; 4], rhs0: [T; 2]) -> Result<[T; 2], SolveFailure> {
        let m = self.m;
        let s = [diag0[0] - m[0], diag0[1] - m[1], diag0[2] - m[2]];
        let r = [rhs0[0] + self.q[0], rhs0[1] + self.q[1]];
        let det = s[0] * s[2] - s[1] * s[1];
        let tr = s[0] + s[2];
        let bound = T::of(SINGULAR_FACTOR) * T::epsilon() * tr * tr;
        if !(det > bound && det.is_finite()) {
            return Err(SolveFailure::Singular);
        }
        Ok([
            (s[2] * r[0] - s[1] * r[1]) / det,
            (s[0] * r[1] - s[1] * r[0]) / det,
        ])
    }
}

/// The forward sweep again with `d_0` known (the second pass of the fused
/// `step::step`, as `Chain` in `shaders/shared/algebra.wgsl`): the coupling to node 0 is
/// then a known right-hand side (`a_1 d_0` at node 1, `a_0 d_0` at node `J-1`), so only
/// `S_j^{-1}` and `g'_j = g_j + c_j d_0` are kept. Of node `j-1`: `S^{-1}` and `S^{-1} g'`.
#[derive(Clone, Copy, Debug)]
pub struct Chain<T> {
    p_prev: [T; 3],
    pg: [T; 2],
}

impl<T: Real> Default for Chain<T> {
    fn default() -> Self {
        Chain {
            p_prev: [T::zero(); 3],
            pg: [T::zero(); 2],
        }
    }
}

impl<T: Real> Chain<T> {
    /// Eliminates node `j` (`1 <= j < n`) with its entries `dj` (`a_j` in `dj[3]`) and
    /// `bj`, `a0 = a_0` and the known `d0`: `(S_j^{-1}, a_j)` and `g'_j`, `None` where the
    /// pivot is not SPD (`S_j` from [`pivot_inverse`], as in [`Sweep::eliminate`]).
    #[inline]
    pub fn eliminate(
        &mut self,
        j: usize,
        n: usize,
        dj: [T; 4],
        bj: [T; 2],
        a0: T,
        d0: [T; 2],
    ) -> Option<([T; 4], [T; 2])> {
        let aj = dj[3];
        let mut g = bj;
        if j == 1 {
            g = [g[0] + aj * d0[0], g[1] + aj * d0[1]];
        }
        if j == n - 1 {
            g = [g[0] + a0 * d0[0], g[1] + a0 * d0[1]];
        }
        if j > 1 {
            g = [g[0] + aj * self.pg[0], g[1] + aj * self.pg[1]];
        }
        let inv = pivot_inverse(dj, j, self.p_prev)?;
        self.p_prev = inv;
        self.pg = sym_mul(inv, g);
        Some(([inv[0], inv[1], inv[2], aj], g))
    }
}

/// Back substitution of node `j` after [`Chain`]: `d_j = S_j^{-1} (g'_j + a_{j+1}
/// d_{j+1})`, the last term only where `coupled` (below node `J-1`). `p = sinv[j]`.
#[inline]
pub fn chain_back_substitute<T: Real>(
    p: [T; 4],
    g: [T; 2],
    coupled: bool,
    a_next: T,
    d_next: [T; 2],
) -> [T; 2] {
    let mut u = g;
    if coupled {
        u = [u[0] + a_next * d_next[0], u[1] + a_next * d_next[1]];
    }
    sym_mul([p[0], p[1], p[2]], u)
}

/// Back substitution of node `j`: `d_j = S_j^{-1} (g_j + c_j d_0 + a_{j+1} d_{j+1})`, the
/// last term only where `coupled` (below node `J-1`). `p = sinv[j]`.
#[inline]
pub fn back_substitute<T: Real>(
    p: [T; 4],
    g: [T; 2],
    c: [T; 4],
    d0: [T; 2],
    coupled: bool,
    a_next: T,
    d_next: [T; 2],
) -> [T; 2] {
    let mut u = [
        g[0] + c[0] * d0[0] + c[1] * d0[1],
        g[1] + c[2] * d0[0] + c[3] * d0[1],
    ];
    if coupled {
        u = [u[0] + a_next * d_next[0], u[1] + a_next * d_next[1]];
    }
    sym_mul([p[0], p[1], p[2]], u)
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
    // Forward sweep over nodes 1 .. n-1: g in d, c in z, the Schur sums in `sweep`.
    let mut sweep = Sweep::default();
    for j in 1..n {
        let Some((p, g, c)) = sweep.eliminate(j, n, diag[j], rhs[j], diag[0][3]) else {
            return Err(SolveFailure::Pivot { node: j });
        };
        sinv[j] = p;
        d[j] = g;
        z[j] = c;
    }

    // Row 0: the 2x2 Schur complement.
    finish(&sweep, diag, rhs, sinv, z, d)
}

/// Row 0 (the 2x2 Schur complement gives `d_0`), then the back substitution
/// `d_j = S_j^{-1} (g_j + c_j d_0 + a_{j+1} d_{j+1})` over `g_j` in `d`: the end of
/// [`solve`] and of [`solve_factored`].
fn finish<T: Real>(
    sweep: &Sweep<T>,
    diag: &[[T; 4]],
    rhs: &[[T; 2]],
    sinv: &[[T; 4]],
    z: &[[T; 4]],
    d: &mut [[T; 2]],
) -> Result<(), SolveFailure> {
    let n = diag.len();
    let d0 = sweep.schur(diag[0], rhs[0])?;
    d[0] = d0;
    for j in (1..n).rev() {
        let (an, dn) = (diag[(j + 1) % n][3], d[(j + 1) % n]);
        d[j] = back_substitute(sinv[j], d[j], z[j], d0, j < n - 1, an, dn);
    }
    Ok(())
}

/// Solves the system of the last [`solve`] again for another right-hand side `rhs`,
/// through the factorisation it left in `sinv` and `z` (the area-preserving flow's second
/// right-hand side, SPEC §7): a forward sweep and a back substitution, no pivot formed.
/// Bit for bit what [`solve`] gives for `rhs`.
pub fn solve_factored<T: Real>(
    diag: &[[T; 4]],
    sinv: &[[T; 4]],
    z: &[[T; 4]],
    rhs: &[[T; 2]],
    d: &mut [[T; 2]],
) -> Result<(), SolveFailure> {
    let n = diag.len();
    let mut sweep = Sweep::default();
    for j in 1..n {
        d[j] = sweep.eliminate_factored(j, sinv[j], z[j], rhs[j]);
    }
    finish(&sweep, diag, rhs, sinv, z, d)
}

/// `A v` for the periodic block-tridiagonal BGN matrix of `diag` (what `assemble`
/// writes): `D_j v_j - a_j v_{j-1} - a_{j+1} v_{j+1}`.
pub fn matvec(diag: &[[f64; 4]], v: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let n = diag.len();
    (0..n)
        .map(|j| {
            let (p, q) = (v[(j + n - 1) % n], v[(j + 1) % n]);
            let (aj, an) = (diag[j][3], diag[(j + 1) % n][3]);
            let dj = diag[j];
            [
                dj[0] * v[j][0] + dj[1] * v[j][1] - aj * p[0] - an * q[0],
                dj[1] * v[j][0] + dj[2] * v[j][1] - aj * p[1] - an * q[1],
            ]
        })
        .collect()
}

/// An estimate of cond(A) of the (SPD) system `diag` for error bounds: power iteration
/// for the largest eigenvalue, inverse iteration (with [`solve`]) for the smallest; an
/// error where the system cannot be solved.
pub fn condition(diag: &[[f64; 4]]) -> Result<f64, SolveFailure> {
    let n = diag.len();
    let norm = |v: &[[f64; 2]]| {
        v.iter()
            .map(|p| p[0] * p[0] + p[1] * p[1])
            .sum::<f64>()
            .sqrt()
    };
    let start: Vec<[f64; 2]> = (0..n)
        .map(|j| [1.0 + (j as f64 * 0.37) % 1.0, 0.5])
        .collect();
    let (mut v, mut lmax) = (start.clone(), 0.0);
    for _ in 0..300 {
        let w = matvec(diag, &v);
        let s = norm(&w);
        lmax = s / norm(&v);
        v = w.iter().map(|p| [p[0] / s, p[1] / s]).collect();
    }
    let (mut v, mut inv) = (start, 0.0);
    let (mut sinv, mut z, mut d) = (vec![[0.0; 4]; n], vec![[0.0; 4]; n], vec![[0.0; 2]; n]);
    for _ in 0..60 {
        solve(diag, &v, &mut sinv, &mut z, &mut d)?;
        let s = norm(&d);
        inv = s / norm(&v);
        v = d.iter().map(|p| [p[0] / s, p[1] / s]).collect();
    }
    Ok(lmax * inv)
}
