//! CPU port of `shaders/diffusion.wgsl`: the curve-diffusion step (SPEC §7,
//! `V = kappa_ss`), the reference for curves of
//! [`Flow::CurveDiffusion`](crate::model::flow::Flow::CurveDiffusion). The kernel does the
//! same arithmetic in one invocation per curve, keeping `S_j^{-1}`, `g_j`, `c_j` and `a_j`
//! of every node in its scratch `elim` (24 reals per node), its 3x3 algebra in
//! `shaders/shared/mat3.wgsl`.
//!
//! ## The system
//!
//! Unknowns per node: `u_j = (kappa_j, d_j)`. With `a_j = 1/|h_j|`, `s_j = a_j + a_{j+1}`,
//! `w_j` and `b_j` as in `assemble`, the two equations of SPEC §7, the first multiplied by
//! `tau`, are
//!
//! ```text
//! tau (s_j kappa_j - a_j kappa_{j-1} - a_{j+1} kappa_{j+1}) + w_j . d_j = 0
//! kappa_j w_j - (s_j d_j - a_j d_{j-1} - a_{j+1} d_{j+1})   = -b_j
//! ```
//!
//! a periodic block-tridiagonal system with the symmetric 3x3 blocks
//!
//! ```text
//! D_j = [ tau s_j   w_j^T   ]       E_j = diag(-tau a_j, a_j, a_j)   (coupling j-1 and j)
//!       [ w_j      -s_j I   ]       r_j = (0, -b_j)
//! ```
//!
//! Ordered by kind of unknown it reads `[[tau K_s, N^T], [N, -K]]`: symmetric and
//! indefinite, with the scalar and vector stiffness matrices `K_s`, `K` only positive
//! semi-definite (constants are in their kernels).
//!
//! ## The elimination
//!
//! As in `solve`, node 0 is the border. Nodes `1 .. J-1` alone form an open system
//! whose two stiffness parts are grounded at node 0 and hence positive definite: the
//! open system is *quasi-definite* (`[[H, A^T], [A, -G]]`, `H`, `G` positive definite).
//! A quasi-definite matrix has a block `L D L^T` factorisation in any order of its
//! unknowns, without pivoting, and every pivot `S_j` of it is again quasi-definite: its
//! first diagonal entry is positive and the 2x2 complement of that entry is negative
//! definite (inertia `(+, -, -)`). That is the **pivot test**: a pivot without this
//! inertia (or not finite) is [`SolveFailure::Pivot`] at its node; in exact arithmetic it
//! can only come from an edge of zero length or a non-finite coordinate.
//!
//! ```text
//! S_1 = D_1,                   S_j = D_j - E_j S_{j-1}^{-1} E_j
//! g_j = r_j - E_j S_{j-1}^{-1} g_{j-1},    c_j = C_j - E_j S_{j-1}^{-1} c_{j-1}
//! ```
//!
//! with the coupling to node 0 `C_1 = E_1`, `C_{J-1} = E_0`. Row 0 gives the 3x3 Schur
//! complement `(D_0 - sum c_j^T S_j^{-1} c_j) u_0 = r_0 - sum c_j^T S_j^{-1} g_j`, which is
//! singular exactly when the whole system is. It is not quasi-definite, so it is solved
//! by its adjugate with the **singularity test** `|det| <= 64 eps prod_i |row_i|`:
//! Hadamard's inequality bounds `|det|` by the product of the row norms, with equality for
//! orthogonal rows, and the ratio is invariant under scaling a row, which matters because
//! the `kappa` row is `O(tau / h)` and the others `O(1 / h)`. Back substitution:
//! `u_j = S_j^{-1} (g_j - c_j u_0 - E_{j+1} u_{j+1})` (the last term below node `J-1`).
//!
//! `tests/reference.rs` checks the solve against a dense LU solve of the assembled 3J x 3J
//! matrix on random and nearly degenerate polygons.

#![allow(clippy::needless_range_loop, reason = "comparable to the other ports")]

use crate::kernels::position::Position;
use crate::kernels::solve::SolveFailure;
use crate::kernels::update::apply;
use crate::model::real::Real;
use crate::model::record::StepDiagnostics;

/// A 3x3 matrix, row-major.
pub type Mat3<T> = [[T; 3]; 3];

/// The arithmetic the elimination's helpers below need: every [`Real`], and the rows of
/// `W` lanes of the batched backend (`backend::batched::diffusion`), which runs the same
/// helpers, hence the same operations in the same order, on `W` curves at once.
pub trait Arith:
    Copy
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Div<Output = Self>
    + std::ops::Neg<Output = Self>
{
    /// `0`.
    fn arith_zero() -> Self;
    /// `v` rounded to this precision (for constants).
    fn arith_of(v: f64) -> Self;
}

impl<T: Real> Arith for T {
    #[inline(always)]
    fn arith_zero() -> T {
        T::zero()
    }
    #[inline(always)]
    fn arith_of(v: f64) -> T {
        T::of(v)
    }
}

/// `|det| <= SINGULAR_FACTOR * eps * prod |row_i|` flags a singular Schur complement of
/// node 0 (see the module documentation).
pub const SINGULAR_FACTOR: f64 = 64.0;

/// The entries of one node: the diagonal block `D_j`, `a_j` (its coupling `E_j` to node
/// `j-1`) and the right-hand side `r_j`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Node<T> {
    pub diag: Mat3<T>,
    pub a: T,
    pub rhs: [T; 3],
}

/// The entries of the node between the edges `h0 = h_j` and `h1 = h_{j+1}`.
#[inline]
pub fn assemble_edges<T: Real>(h0: [T; 2], h1: [T; 2], tau: T) -> Node<T> {
    let len0 = h0[0].hypot(h0[1]);
    let len1 = h1[0].hypot(h1[1]);
    let (a0, a1) = (len0.recip(), len1.recip());
    assemble_node(h0, h1, a0, a1, tau)
}

/// [`assemble_edges`] with `a0 = 1/|h0|` and `a1 = 1/|h1|` given (the batched backend
/// keeps them from the previous step).
#[inline(always)]
pub fn assemble_node<T: Arith>(h0: [T; 2], h1: [T; 2], a0: T, a1: T, tau: T) -> Node<T> {
    let s = a0 + a1;
    // w_j = R (h_j + h_{j+1}) / 2, formed as `assemble::nodal_normal`.
    let half = T::arith_of(0.5);
    let w = [half * (h0[1] + h1[1]), -half * (h0[0] + h1[0])];
    let zero = T::arith_zero();
    // b_j = t_{j+1} - t_j, as in `assemble`.
    let b = [h1[0] * a1 - h0[0] * a0, h1[1] * a1 - h0[1] * a0];
    Node {
        diag: [[tau * s, w[0], w[1]], [w[0], -s, zero], [w[1], zero, -s]],
        a: a0,
        rhs: [zero, -b[0], -b[1]],
    }
}

/// Every node of one curve.
pub fn assemble<T: Real, X: Position<T>>(x: &[X], tau: T, nodes: &mut [Node<T>]) {
    let n = x.len();
    for j in 0..n {
        let (prev, here, next) = (x[(j + n - 1) % n], x[j], x[(j + 1) % n]);
        nodes[j] = assemble_edges(X::diff(prev, here), X::diff(here, next), tau);
    }
}

/// `E(a) = diag(-tau a, a, a)` as its diagonal.
#[inline(always)]
pub fn coupling<T: Arith>(a: T, tau: T) -> [T; 3] {
    [-(tau * a), a, a]
}

#[inline(always)]
pub fn mul_vec<T: Arith>(m: &Mat3<T>, v: [T; 3]) -> [T; 3] {
    // Plain loops over initialised arrays (not `array::from_fn`), always inlined, in these
    // helpers: the batched backend runs them on rows of lanes, inside its SIMD variants.
    let mut r = [T::arith_zero(); 3];
    for i in 0..3 {
        r[i] = m[i][0] * v[0] + m[i][1] * v[1] + m[i][2] * v[2];
    }
    r
}

#[inline(always)]
pub fn mul<T: Arith>(a: &Mat3<T>, b: &Mat3<T>) -> Mat3<T> {
    let mut r = [[T::arith_zero(); 3]; 3];
    for i in 0..3 {
        for k in 0..3 {
            r[i][k] = a[i][0] * b[0][k] + a[i][1] * b[1][k] + a[i][2] * b[2][k];
        }
    }
    r
}

/// `a^T b`.
#[inline(always)]
pub fn mul_tn<T: Arith>(a: &Mat3<T>, b: &Mat3<T>) -> Mat3<T> {
    let mut r = [[T::arith_zero(); 3]; 3];
    for i in 0..3 {
        for k in 0..3 {
            r[i][k] = a[0][i] * b[0][k] + a[1][i] * b[1][k] + a[2][i] * b[2][k];
        }
    }
    r
}

/// `a^T v`.
#[inline(always)]
pub fn mul_tn_vec<T: Arith>(a: &Mat3<T>, v: [T; 3]) -> [T; 3] {
    let mut r = [T::arith_zero(); 3];
    for i in 0..3 {
        r[i] = a[0][i] * v[0] + a[1][i] * v[1] + a[2][i] * v[2];
    }
    r
}

/// The adjugate and determinant of `m`.
#[inline(always)]
pub fn adjugate<T: Arith>(m: &Mat3<T>) -> (Mat3<T>, T) {
    let c = |i: usize, k: usize| {
        let (r0, r1) = ((i + 1) % 3, (i + 2) % 3);
        let (c0, c1) = ((k + 1) % 3, (k + 2) % 3);
        m[r0][c0] * m[r1][c1] - m[r0][c1] * m[r1][c0]
    };
    // adj[k][i] = cofactor(i, k); the cyclic index order gives the signs.
    let mut adj = [[T::arith_zero(); 3]; 3];
    for k in 0..3 {
        for i in 0..3 {
            adj[k][i] = c(i, k);
        }
    }
    let det = m[0][0] * adj[0][0] + m[0][1] * adj[1][0] + m[0][2] * adj[2][0];
    (adj, det)
}

#[inline(always)]
pub fn scaled<T: Arith>(m: &Mat3<T>, r: T) -> Mat3<T> {
    let mut s = [[T::arith_zero(); 3]; 3];
    for i in 0..3 {
        for k in 0..3 {
            s[i][k] = m[i][k] * r;
        }
    }
    s
}

/// The inverse of a pivot of the open system, or `None` where it does not have the
/// inertia `(+, -, -)` of a quasi-definite pivot (or is not finite).
#[inline]
pub fn pivot_inverse<T: Real>(s: &Mat3<T>) -> Option<Mat3<T>> {
    let alpha = s[0][0];
    if !(alpha > T::zero() && alpha.is_finite()) {
        return None;
    }
    // The complement of alpha must be negative definite.
    let g00 = s[1][1] - s[0][1] * s[1][0] / alpha;
    let g01 = s[1][2] - s[0][1] * s[2][0] / alpha;
    let g11 = s[2][2] - s[0][2] * s[2][0] / alpha;
    let det_g = g00 * g11 - g01 * g01;
    if !(g00 < T::zero() && det_g > T::zero() && det_g.is_finite()) {
        return None;
    }
    let (adj, det) = adjugate(s);
    if !(det.is_finite() && det > T::zero()) {
        return None;
    }
    Some(scaled(&adj, det.recip()))
}

/// Solves `m u = r` for the Schur complement of node 0, or says it is singular.
pub fn solve_border<T: Real>(m: &Mat3<T>, r: [T; 3]) -> Result<[T; 3], SolveFailure> {
    let (adj, det) = adjugate(m);
    let row = |i: usize| (m[i][0] * m[i][0] + m[i][1] * m[i][1] + m[i][2] * m[i][2]).sqrt();
    let bound = T::of(SINGULAR_FACTOR) * T::epsilon() * row(0) * row(1) * row(2);
    if !(det.abs() > bound && det.is_finite()) {
        return Err(SolveFailure::Singular);
    }
    let u = mul_vec(&adj, r);
    Ok([u[0] / det, u[1] / det, u[2] / det])
}

/// Scratch of the elimination: per node `S_j^{-1}`, `g_j` and `c_j`.
#[derive(Clone, Debug, Default)]
pub struct Scratch<T> {
    pub nodes: Vec<Node<T>>,
    pub sinv: Vec<Mat3<T>>,
    pub c: Vec<Mat3<T>>,
    pub u: Vec<[T; 3]>,
    pub d: Vec<[T; 2]>,
}

impl<T: Real> Scratch<T> {
    pub fn resize(&mut self, n: usize) {
        let z3 = [T::zero(); 3];
        let node = Node {
            diag: [z3; 3],
            a: T::zero(),
            rhs: z3,
        };
        self.nodes.resize(n, node);
        self.sinv.resize(n, [z3; 3]);
        self.c.resize(n, [z3; 3]);
        self.u.resize(n, z3);
        self.d.resize(n, [T::zero(); 2]);
    }
}

/// Solves the system of `nodes` (what [`assemble`] wrote) for `tau`; the solution
/// `u_j = (kappa_j, d_j)` is written to `u`. `sinv` and `c` are scratch.
pub fn solve<T: Real>(
    nodes: &[Node<T>],
    tau: T,
    sinv: &mut [Mat3<T>],
    c: &mut [Mat3<T>],
    u: &mut [[T; 3]],
) -> Result<(), SolveFailure> {
    let n = nodes.len();
    let zero = T::zero();
    let z3 = [zero; 3];
    let diagonal =
        |e: [T; 3]| -> Mat3<T> { [[e[0], zero, zero], [zero, e[1], zero], [zero, zero, e[2]]] };
    let e0 = coupling(nodes[0].a, tau);
    let mut m: Mat3<T> = [z3; 3];
    let mut q = z3;
    // Forward sweep over nodes 1 .. n-1: g in u, c_j in c, S_j^{-1} in sinv.
    for j in 1..n {
        let ej = coupling(nodes[j].a, tau);
        let mut s = nodes[j].diag;
        let mut g = nodes[j].rhs;
        let mut cj: Mat3<T> = [z3; 3];
        if j == 1 {
            cj = diagonal(ej);
        }
        if j == n - 1 {
            for k in 0..3 {
                cj[k][k] += e0[k];
            }
        }
        if j > 1 {
            // E_j S_{j-1}^{-1} (E_j diagonal: row i scaled by e_i).
            let p = &sinv[j - 1];
            let ep: Mat3<T> = std::array::from_fn(|i| std::array::from_fn(|k| ej[i] * p[i][k]));
            let pg = mul_vec(&ep, u[j - 1]);
            let pc = mul(&ep, &c[j - 1]);
            for i in 0..3 {
                g[i] -= pg[i];
                for k in 0..3 {
                    s[i][k] -= ep[i][k] * ej[k];
                    cj[i][k] -= pc[i][k];
                }
            }
        }
        let Some(inv) = pivot_inverse(&s) else {
            return Err(SolveFailure::Pivot { node: j });
        };
        let ic = mul(&inv, &cj);
        let ig = mul_vec(&inv, g);
        let mc = mul_tn(&cj, &ic);
        let qg = mul_tn_vec(&cj, ig);
        for i in 0..3 {
            q[i] += qg[i];
            for k in 0..3 {
                m[i][k] += mc[i][k];
            }
        }
        sinv[j] = inv;
        u[j] = g;
        c[j] = cj;
    }
    // Row 0: the 3x3 Schur complement.
    let s0: Mat3<T> =
        std::array::from_fn(|i| std::array::from_fn(|k| nodes[0].diag[i][k] - m[i][k]));
    let r0: [T; 3] = std::array::from_fn(|i| nodes[0].rhs[i] - q[i]);
    let u0 = solve_border(&s0, r0)?;
    u[0] = u0;
    // Back substitution: u_j = S_j^{-1} (g_j - c_j u_0 - E_{j+1} u_{j+1}).
    for j in (1..n).rev() {
        let cu = mul_vec(&c[j], u0);
        let mut v: [T; 3] = std::array::from_fn(|i| u[j][i] - cu[i]);
        if j < n - 1 {
            let en = coupling(nodes[j + 1].a, tau);
            for i in 0..3 {
                v[i] -= en[i] * u[j + 1][i];
            }
        }
        u[j] = mul_vec(&sinv[j], v);
    }
    Ok(())
}

/// `A v` for the periodic block-tridiagonal system of `nodes` (for tests).
pub fn matvec(nodes: &[Node<f64>], tau: f64, v: &[[f64; 3]]) -> Vec<[f64; 3]> {
    let n = nodes.len();
    (0..n)
        .map(|j| {
            let (p, q) = (v[(j + n - 1) % n], v[(j + 1) % n]);
            let (ej, en) = (
                coupling(nodes[j].a, tau),
                coupling(nodes[(j + 1) % n].a, tau),
            );
            let dv = mul_vec(&nodes[j].diag, v[j]);
            std::array::from_fn(|i| dv[i] + ej[i] * p[i] + en[i] * q[i])
        })
        .collect()
}

/// One curve-diffusion step of one curve: `x <- x + d`; returns the diagnostics of the new
/// polygon, `max_curvature` being `max_j |kappa_j|` of the solved curvature (of the new
/// polygon, as the scheme defines it). On failure `x` is unchanged.
pub fn step<T: Real, X: Position<T>>(
    x: &mut [X],
    tau: T,
    prev_length: T,
    scratch: &mut Scratch<T>,
) -> Result<StepDiagnostics<T>, SolveFailure> {
    let n = x.len();
    scratch.resize(n);
    let Scratch {
        nodes,
        sinv,
        c,
        u,
        d,
    } = scratch;
    assemble(x, tau, &mut nodes[..n]);
    solve(&nodes[..n], tau, &mut sinv[..n], &mut c[..n], &mut u[..n])?;
    let mut max_curvature = T::zero();
    for j in 0..n {
        let kappa = u[j][0];
        if kappa.abs() > max_curvature || kappa.is_nan() {
            max_curvature = kappa.abs();
        }
        d[j] = [u[j][1], u[j][2]];
    }
    Ok(apply(x, &d[..n], prev_length, max_curvature))
}
