//! One curve-diffusion step (SPEC §7) of a chunk of `W` curves with the same node count,
//! lane = curve: the elimination of the scalar port `kernels::diffusion::step`, written
//! out per lane and rearranged to do less work, in two sweeps.
//!
//! As in [`super::step`], every node's work is one loop `for l in 0..W` over the lanes
//! whose body is straight-line code (a lane's choices are selects), which LLVM turns into
//! SIMD instructions over the lanes; nothing mixes lanes, so a lane's result depends on its
//! own data only, bit for bit, whatever its neighbours hold and whatever the instruction
//! set (add, mul, div and sqrt are correctly rounded; Rust never fuses into an FMA). A
//! lane whose solve failed, or that is not `active`, keeps its polygon exactly.
//!
//! The algebra is the port's (module documentation of `kernels::diffusion`); the results
//! differ from it by rounding only, because the same quantities are formed with fewer
//! operations:
//! - the forward sweep keeps `S_j^{-1}` (symmetric: six entries), `S_j^{-1} g_j` and
//!   `S_j^{-1} c_j` rather than `g_j` and `c_j`. Then `E_j S_{j-1}^{-1} g_{j-1}` and
//!   `E_j S_{j-1}^{-1} c_{j-1}` are a diagonal scaling of what node `j-1` kept (`E_j` is
//!   diagonal), `S_j = D_j - E_j S_{j-1}^{-1} E_j` needs six products, the border's
//!   `c_j^T S_j^{-1} c_j` is symmetric (six entries), and the back substitution is
//!   `u_j = S_j^{-1} g_j - (S_j^{-1} c_j) u_0 - S_j^{-1} (E_{j+1} u_{j+1})`;
//! - `S_j^{-1}` is the symmetric adjugate over the determinant (one division per node,
//!   where the port's pivot test divides three more times). The pivot test is the port's
//!   in another form: with `alpha = S_00 > 0`, the complement of `alpha` is negative
//!   definite exactly when the cofactor `S_00 S_11 - S_01^2 = alpha g_00` is negative and
//!   `det S = alpha det G` is positive, so a pivot fails where `alpha` is not positive and
//!   finite, that cofactor not negative, or `det S` not positive and finite (an infinite
//!   entry makes `det S` infinite or NaN);
//! - the back substitution and the last sweep (`kernels::update::apply`) are one sweep,
//!   from node `J-1` down to node 1: the new `X_j` and the new edge `j+1` (from the new
//!   `X_j` to the new `X_{j+1}`) right after `u_j`, so the diagnostics' sums run over the
//!   edges in the opposite order;
//! - edge lengths are `sqrt(dx^2 + dy^2)` ([`edge_lengths`]) where the port calls `hypot`,
//!   as in [`super::step`], and they and `a_j = 1/|h_j|` of the new polygon, computed for
//!   its diagnostics, are kept for the next step's assembly.
//!
//! The 3x3 Schur complement of node 0, one per lane and step, is solved by the port's
//! `solve_border` lane by lane, with its singularity test.
//!
//! Per node the scratch holds one [`Elim`], node-major: 18 rows of `W` values (`18 W J`
//! values a chunk: 288 KiB at `J = 256` in f64 with `W = 8`), written by the forward sweep
//! and read once by the backward one, in the opposite order.

#![allow(
    clippy::needless_range_loop,
    reason = "one lane loop per node, as in super::step"
)]

use super::step::{Row, StepOut};
use crate::kernels::diffusion::{Arith, Mat3, assemble_node, solve_border};
use crate::model::real::Real;

/// What the forward sweep leaves at node `j` for the backward sweep.
#[derive(Clone, Copy)]
pub struct Elim<T, const W: usize> {
    /// `S_j^{-1}`: entries 00, 01, 02, 11, 12, 22.
    p: [Row<T, W>; 6],
    /// `S_j^{-1} g_j`.
    ig: [Row<T, W>; 3],
    /// `S_j^{-1} c_j`, row-major.
    ic: [Row<T, W>; 9],
}

impl<T: Real, const W: usize> Elim<T, W> {
    fn zero() -> Self {
        let z = [T::zero(); W];
        Elim {
            p: [z; 6],
            ig: [z; 3],
            ic: [z; 9],
        }
    }
}

/// Per-node scratch of one chunk, reused across steps (and across chunks of one thread).
pub struct Scratch<T, const W: usize> {
    /// `a_j = 1/|h_j|` of the current polygon (edge `j` joins `X_{j-1}`, `X_j`).
    a: Vec<Row<T, W>>,
    /// The forward sweep's blocks, node by node (entry 0 unused).
    elim: Vec<Elim<T, W>>,
}

impl<T: Real, const W: usize> Default for Scratch<T, W> {
    fn default() -> Self {
        Scratch {
            a: Vec::new(),
            elim: Vec::new(),
        }
    }
}

impl<T: Real, const W: usize> Scratch<T, W> {
    /// Makes room for `n` nodes.
    pub fn reserve(&mut self, n: usize) {
        if self.a.len() < n {
            self.a.resize(n, [T::zero(); W]);
            self.elim.resize(n, Elim::zero());
        }
    }
}

/// `|x| < inf` written as `x * 0 == 0` (false for NaN and infinities).
#[inline(always)]
fn finite<T: Real>(x: T) -> bool {
    x * T::zero() == T::zero()
}

/// `sqrt(x^2 + y^2)` of every lane: the edge lengths, formed as the mean-curvature step
/// forms them ([`super::step`]: libm's `hypot` is a scalar call that does not vectorise;
/// the squares cannot overflow or underflow for edges between 1e-150 and 1e150 in f64,
/// 1e-18 and 1e18 in f32) and as `shaders/diffusion.wgsl` does.
#[inline(always)]
pub fn edge_lengths<T: Real, const W: usize>(x: &Row<T, W>, y: &Row<T, W>) -> Row<T, W> {
    let mut e = [T::zero(); W];
    for l in 0..W {
        e[l] = (x[l] * x[l] + y[l] * y[l]).sqrt();
    }
    e
}

/// `a_j = 1/|h_j|` of every edge of the polygon `(x, y)` ([`edge_lengths`]): before the
/// first step of a call.
pub fn prepare<T: Real, const W: usize>(x: &[Row<T, W>], y: &[Row<T, W>], s: &mut Scratch<T, W>) {
    let n = x.len();
    s.reserve(n);
    for j in 0..n {
        let p = if j == 0 { n - 1 } else { j - 1 };
        let (mut ex, mut ey) = ([T::zero(); W], [T::zero(); W]);
        for l in 0..W {
            ex[l] = x[j][l] - x[p][l];
            ey[l] = y[j][l] - y[p][l];
        }
        let e = edge_lengths(&ex, &ey);
        for l in 0..W {
            s.a[j][l] = e[l].recip();
        }
    }
}

/// The running sums of row 0: `sum c_j^T S_j^{-1} c_j` (symmetric: 00, 01, 02, 11, 12,
/// 22) and `sum c_j^T S_j^{-1} g_j`.
struct Border<T, const W: usize> {
    m: [Row<T, W>; 6],
    q: [Row<T, W>; 3],
}

/// The rows one node's assembly reads: positions of nodes `j-1`, `j`, `j+1`, and `a_j`,
/// `a_{j+1}`, `a_0`.
struct NodeRows<'a, T, const W: usize> {
    x: [&'a Row<T, W>; 3],
    y: [&'a Row<T, W>; 3],
    a: [&'a Row<T, W>; 3],
}

/// The forward sweep at node `j` (`kernels::diffusion::solve`), with `C_1 = E_1` at
/// `j = 1` (`FIRST`, nothing eliminated) and `E_0` added at `j = n-1` (`LAST`): reads
/// node `j-1`'s block and writes node `j`'s in place (a block is 18 rows; a copy through
/// the stack was a `memmove` call per node).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn forward_node<T: Real, const W: usize, const FIRST: bool, const LAST: bool>(
    x: &[Row<T, W>],
    y: &[Row<T, W>],
    s: &mut Scratch<T, W>,
    border: &mut Border<T, W>,
    tau: &Row<T, W>,
    bad: &mut [bool; W],
    j: usize,
    jn: usize,
) {
    let a = &s.a[..];
    let node = NodeRows {
        x: [&x[j - 1], &x[j], &x[jn]],
        y: [&y[j - 1], &y[j], &y[jn]],
        a: [&a[j], &a[jn], &a[0]],
    };
    let (before, here) = s.elim.split_at_mut(j);
    forward_lanes::<T, W, FIRST, LAST>(&node, tau, &before[j - 1], &mut here[0], border, bad);
}

/// A row of `W` lanes as one value: every operation is one IEEE operation per lane, a
/// loop over the lanes that LLVM's SLP vectoriser turns into SIMD instructions. (A single
/// lane loop around a whole node's work, as in [`super::step`], is left scalar by the loop
/// vectoriser's cost model in f64: too large a body.)
#[derive(Clone, Copy)]
struct Lanes<T, const W: usize>(Row<T, W>);

macro_rules! lanes_op {
    ($tr:ident, $f:ident, $op:tt) => {
        impl<T: Real, const W: usize> std::ops::$tr for Lanes<T, W> {
            type Output = Self;
            #[inline(always)]
            #[allow(clippy::assign_op_pattern, reason = "one macro for every operator")]
            fn $f(self, o: Self) -> Self {
                let mut r = self.0;
                for l in 0..W {
                    r[l] = r[l] $op o.0[l];
                }
                Lanes(r)
            }
        }
    };
}
lanes_op!(Add, add, +);
lanes_op!(Sub, sub, -);
lanes_op!(Mul, mul, *);
lanes_op!(Div, div, /);

impl<T: Real, const W: usize> std::ops::Neg for Lanes<T, W> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        let mut r = self.0;
        for l in 0..W {
            r[l] = -r[l];
        }
        Lanes(r)
    }
}

impl<T: Real, const W: usize> Arith for Lanes<T, W> {
    #[inline(always)]
    fn arith_zero() -> Self {
        Lanes([T::zero(); W])
    }
    #[inline(always)]
    fn arith_of(v: f64) -> Self {
        Lanes([T::of(v); W])
    }
}

type L<T, const W: usize> = Lanes<T, W>;

/// The lane operations of [`forward_node`], on whole rows ([`Lanes`]).
#[inline(always)]
fn forward_lanes<T: Real, const W: usize, const FIRST: bool, const LAST: bool>(
    node: &NodeRows<'_, T, W>,
    tau: &Row<T, W>,
    prev: &Elim<T, W>,
    cur: &mut Elim<T, W>,
    border: &mut Border<T, W>,
    bad: &mut [bool; W],
) {
    let zero = T::zero();
    let z = Lanes([zero; W]);
    let ([xp, xj, xn], [yp, yj, yn], [ajr, anr, a0r]) = (node.x, node.y, node.a);
    let (xp, xj, xn) = (Lanes(*xp), Lanes(*xj), Lanes(*xn));
    let (yp, yj, yn) = (Lanes(*yp), Lanes(*yj), Lanes(*yn));
    let (aj, an) = (Lanes(*ajr), Lanes(*anr));
    let t = Lanes(*tau);
    // assemble_edges from the kept a_j, with X::diff of plain positions.
    let nd = assemble_node([xj - xp, yj - yp], [xn - xj, yn - yj], aj, an, t);
    let d = nd.diag;
    let mut sm = [d[0][0], d[0][1], d[0][2], d[1][1], d[1][2], d[2][2]];
    let mut g = nd.rhs;
    // E_j = diag(e0, e1, e1).
    let (e0, e1) = (-(t * aj), aj);
    let mut c: Mat3<L<T, W>> = [[z; 3]; 3];
    if FIRST {
        c[0][0] = e0;
        c[1][1] = e1;
        c[2][2] = e1;
    } else {
        // S_j = D_j - E_j P E_j, g_j = r_j - E_j (P g), c_j = C_j - E_j (P c), with
        // P = S_{j-1}^{-1} and P g, P c what node j-1 kept.
        let (f00, f01, f11) = (e0 * e0, e0 * e1, e1 * e1);
        let f = [f00, f01, f01, f11, f11, f11];
        for k in 0..6 {
            sm[k] = sm[k] - Lanes(prev.p[k]) * f[k];
        }
        let e = [e0, e1, e1];
        let ne = [-e0, -e1, -e1];
        for i in 0..3 {
            g[i] = g[i] - e[i] * Lanes(prev.ig[i]);
            for k in 0..3 {
                c[i][k] = ne[i] * Lanes(prev.ic[3 * i + k]);
            }
        }
    }
    if LAST {
        let a0 = Lanes(*a0r);
        c[0][0] = c[0][0] + -(t * a0);
        c[1][1] = c[1][1] + a0;
        c[2][2] = c[2][2] + a0;
    }
    // The symmetric adjugate, the pivot test, the inverse.
    let [s00, s01, s02, s11, s12, s22] = sm;
    let adj = [
        s11 * s22 - s12 * s12,
        s02 * s12 - s01 * s22,
        s01 * s12 - s02 * s11,
        s00 * s22 - s02 * s02,
        s01 * s02 - s00 * s12,
        s00 * s11 - s01 * s01,
    ];
    let det = s00 * adj[0] + s01 * adj[1] + s02 * adj[2];
    for l in 0..W {
        let (a, m, dt) = (s00.0[l], adj[5].0[l], det.0[l]);
        let ok = (a > zero) & finite(a) & (m < zero) & (dt > zero) & finite(dt);
        bad[l] |= !ok;
    }
    let rd = Lanes([T::one(); W]) / det;
    let p = [
        adj[0] * rd,
        adj[1] * rd,
        adj[2] * rd,
        adj[3] * rd,
        adj[4] * rd,
        adj[5] * rd,
    ];
    let pm = [[p[0], p[1], p[2]], [p[1], p[3], p[4]], [p[2], p[4], p[5]]];
    let mut ic: Mat3<L<T, W>> = [[z; 3]; 3];
    for i in 0..3 {
        for k in 0..3 {
            ic[i][k] = if FIRST {
                pm[i][k] * c[k][k]
            } else {
                pm[i][0] * c[0][k] + pm[i][1] * c[1][k] + pm[i][2] * c[2][k]
            };
        }
    }
    let mut ig = [z; 3];
    for i in 0..3 {
        ig[i] = pm[i][0] * g[0] + pm[i][1] * g[1] + pm[i][2] * g[2];
    }
    // Border: c^T (P c) and c^T (P g).
    const UPPER: [(usize, usize); 6] = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)];
    for (k, &(r, q)) in UPPER.iter().enumerate() {
        let v = if FIRST {
            c[r][r] * ic[r][q]
        } else {
            c[0][r] * ic[0][q] + c[1][r] * ic[1][q] + c[2][r] * ic[2][q]
        };
        border.m[k] = (Lanes(border.m[k]) + v).0;
    }
    for i in 0..3 {
        let v = if FIRST {
            c[i][i] * ig[i]
        } else {
            c[0][i] * ig[0] + c[1][i] * ig[1] + c[2][i] * ig[2]
        };
        border.q[i] = (Lanes(border.q[i]) + v).0;
    }
    for k in 0..6 {
        cur.p[k] = p[k].0;
    }
    for i in 0..3 {
        cur.ig[i] = ig[i].0;
        for k in 0..3 {
            cur.ic[3 * i + k] = ic[i][k].0;
        }
    }
}

/// Running diagnostics of the new polygon (`kernels::update::apply`) and the curvature's
/// maximum, per lane, with the port's NaN-propagating updates written as selects (whose
/// results do not depend on the order of the edges).
#[derive(Clone, Copy)]
struct Acc<T, const W: usize> {
    max_k: Row<T, W>,
    area: Row<T, W>,
    length: Row<T, W>,
    min_edge: Row<T, W>,
    max_edge: Row<T, W>,
}

/// The `kappa`, edge and area terms of one node of the last sweep, for lane `l`: `kappa`
/// into the maximum, and the edge from `(px, py)` to `(qx, qy)` (new positions), whose
/// `1/|h|` is returned, into the sums, the area relative to the new `X_0` `(ox, oy)`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn accumulate<T: Real, const W: usize>(
    acc: &mut Acc<T, W>,
    l: usize,
    kappa: T,
    p: [T; 2],
    q: [T; 2],
    o: [T; 2],
) -> T {
    let k = kappa.abs();
    acc.max_k[l] = if (k > acc.max_k[l]) | kappa.is_nan() {
        k
    } else {
        acc.max_k[l]
    };
    let (ex, ey) = (q[0] - p[0], q[1] - p[1]);
    let el = (ex * ex + ey * ey).sqrt();
    // FloatSums::sums_add_edge with a = p, b = q.
    let uu = [p[0] - o[0], p[1] - o[1]];
    let ww = [q[0] - o[0], q[1] - o[1]];
    acc.area[l] += uu[0] * ww[1] - uu[1] * ww[0];
    acc.length[l] += el;
    acc.min_edge[l] = if (el < acc.min_edge[l]) | el.is_nan() {
        el
    } else {
        acc.min_edge[l]
    };
    acc.max_edge[l] = if (el > acc.max_edge[l]) | el.is_nan() {
        el
    } else {
        acc.max_edge[l]
    };
    el.recip()
}

/// What the backward sweep carries from node `j+1` to node `j`: `u_{j+1}` and the new
/// `X_{j+1}`.
#[derive(Clone, Copy)]
struct Carry<T, const W: usize> {
    u: [Row<T, W>; 3],
    x: [Row<T, W>; 2],
}

/// The backward sweep at node `j` (`n-1 > j >= 1`; `LAST` at `j = n-1`, whose next node
/// is node 0, with no `E_{j+1}` term): `u_j`, then the last sweep's work at node `j`:
/// `X_j <- X_j + d_j` where the lane applies, `|kappa_j|` and the new edge `j+1` (from the
/// new `X_j` to `carry.x`) into the diagnostics, and `a_{j+1}` of the new polygon (after
/// `E_{j+1}` used the old one).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn backward_node<T: Real, const W: usize, const LAST: bool>(
    x: &mut [Row<T, W>],
    y: &mut [Row<T, W>],
    s: &mut Scratch<T, W>,
    tau: &Row<T, W>,
    u0: &[Row<T, W>; 3],
    o: &[Row<T, W>; 2],
    apply: &[bool; W],
    carry: &mut Carry<T, W>,
    acc: &mut Acc<T, W>,
    j: usize,
) {
    let jn = if LAST { 0 } else { j + 1 };
    let b = &s.elim[j];
    let an = s.a[jn];
    let (mut xj, mut yj) = (x[j], y[j]);
    let mut a_new = [T::zero(); W];
    backward_lanes::<T, W, LAST>(
        b, &an, tau, u0, o, apply, carry, acc, &mut xj, &mut yj, &mut a_new,
    );
    x[j] = xj;
    y[j] = yj;
    s.a[jn] = a_new;
}

/// The lane operations of [`backward_node`]: `u_j` on whole rows ([`Lanes`]), the last
/// sweep's selects and sums in a lane loop.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn backward_lanes<T: Real, const W: usize, const LAST: bool>(
    b: &Elim<T, W>,
    an: &Row<T, W>,
    tau: &Row<T, W>,
    u0: &[Row<T, W>; 3],
    o: &[Row<T, W>; 2],
    apply: &[bool; W],
    carry: &mut Carry<T, W>,
    acc: &mut Acc<T, W>,
    xj: &mut Row<T, W>,
    yj: &mut Row<T, W>,
    a_new: &mut Row<T, W>,
) {
    let w = [Lanes(u0[0]), Lanes(u0[1]), Lanes(u0[2])];
    let mut u = [Lanes([T::zero(); W]); 3];
    for i in 0..3 {
        let ic = [
            Lanes(b.ic[3 * i]),
            Lanes(b.ic[3 * i + 1]),
            Lanes(b.ic[3 * i + 2]),
        ];
        u[i] = Lanes(b.ig[i]) - (ic[0] * w[0] + ic[1] * w[1] + ic[2] * w[2]);
    }
    if !LAST {
        // - S_j^{-1} E_{j+1} u_{j+1}, with the old a_{j+1}.
        let a = Lanes(*an);
        let un = [Lanes(carry.u[0]), Lanes(carry.u[1]), Lanes(carry.u[2])];
        let t = [-(Lanes(*tau) * a) * un[0], a * un[1], a * un[2]];
        let p = [
            Lanes(b.p[0]),
            Lanes(b.p[1]),
            Lanes(b.p[2]),
            Lanes(b.p[3]),
            Lanes(b.p[4]),
            Lanes(b.p[5]),
        ];
        let pt = [
            p[0] * t[0] + p[1] * t[1] + p[2] * t[2],
            p[1] * t[0] + p[3] * t[1] + p[4] * t[2],
            p[2] * t[0] + p[4] * t[1] + p[5] * t[2],
        ];
        for i in 0..3 {
            u[i] = u[i] - pt[i];
        }
    }
    for l in 0..W {
        let (hx, hy) = (xj[l], yj[l]);
        let (mx, my) = (hx + u[1].0[l], hy + u[2].0[l]);
        let nx = if apply[l] { mx } else { hx };
        let ny = if apply[l] { my } else { hy };
        let q = [carry.x[0][l], carry.x[1][l]];
        let oo = [o[0][l], o[1][l]];
        a_new[l] = accumulate(acc, l, u[0].0[l], [nx, ny], q, oo);
        xj[l] = nx;
        yj[l] = ny;
        carry.x[0][l] = nx;
        carry.x[1][l] = ny;
    }
    carry.u = [u[0].0, u[1].0, u[2].0];
}

/// One curve-diffusion step of the chunk `(x, y)` (node-major, lane = curve) with per-lane
/// `tau`: per lane `kernels::diffusion::step` on plain positions, up to rounding. Lanes
/// with `active` false, and lanes whose solve fails (`failed`), keep their polygon.
/// [`prepare`] must have filled `a_j` of the current polygon; they are updated to the new
/// one.
#[inline(always)]
pub fn step<T: Real, const W: usize>(
    x: &mut [Row<T, W>],
    y: &mut [Row<T, W>],
    s: &mut Scratch<T, W>,
    tau: &Row<T, W>,
    active: &[bool; W],
) -> StepOut<T, W> {
    let n = x.len();
    assert!(n >= 3 && y.len() == n && s.a.len() >= n && s.elim.len() >= n);
    let y = &mut y[..n];
    let zero = T::zero();

    // Row 0, kept for the Schur complement.
    let mut diag0 = [[zero; W]; 9];
    let mut rhs0 = [[zero; W]; 3];
    for l in 0..W {
        let h0 = [x[0][l] - x[n - 1][l], y[0][l] - y[n - 1][l]];
        let h1 = [x[1][l] - x[0][l], y[1][l] - y[0][l]];
        let nd = assemble_node(h0, h1, s.a[0][l], s.a[1][l], tau[l]);
        for i in 0..3 {
            rhs0[i][l] = nd.rhs[i];
            for k in 0..3 {
                diag0[3 * i + k][l] = nd.diag[i][k];
            }
        }
    }

    let mut bad = [false; W];
    let mut border = Border {
        m: [[zero; W]; 6],
        q: [[zero; W]; 3],
    };
    let (bd, bads) = (&mut border, &mut bad);
    forward_node::<T, W, true, false>(x, y, s, bd, tau, bads, 1, 2);
    for j in 2..n - 1 {
        forward_node::<T, W, false, false>(x, y, s, bd, tau, bads, j, j + 1);
    }
    forward_node::<T, W, false, true>(x, y, s, bd, tau, bads, n - 1, 0);

    // Row 0: the 3x3 Schur complement, lane by lane.
    let mut u0 = [[zero; W]; 3];
    for l in 0..W {
        let m = &border.m;
        let ml = [
            [m[0][l], m[1][l], m[2][l]],
            [m[1][l], m[3][l], m[4][l]],
            [m[2][l], m[4][l], m[5][l]],
        ];
        let s0: Mat3<T> =
            std::array::from_fn(|i| std::array::from_fn(|k| diag0[3 * i + k][l] - ml[i][k]));
        let r0: [T; 3] = std::array::from_fn(|i| rhs0[i][l] - border.q[i][l]);
        match solve_border(&s0, r0) {
            Ok(u) => {
                for i in 0..3 {
                    u0[i][l] = u[i];
                }
            }
            Err(_) => bad[l] = true,
        }
    }

    let mut apply = [false; W];
    for l in 0..W {
        apply[l] = active[l] && !bad[l];
    }
    // The new X_0.
    let mut o = [x[0], y[0]];
    for l in 0..W {
        let (nx, ny) = (o[0][l] + u0[1][l], o[1][l] + u0[2][l]);
        o[0][l] = if apply[l] { nx } else { o[0][l] };
        o[1][l] = if apply[l] { ny } else { o[1][l] };
    }
    let mut acc = Acc {
        max_k: [zero; W],
        area: [zero; W],
        length: [zero; W],
        min_edge: [T::infinity(); W],
        max_edge: [zero; W],
    };
    // Backward sweep from node n-1 (whose next node is the new X_0) down to node 1.
    let mut carry = Carry {
        u: [[zero; W]; 3],
        x: o,
    };
    let (ap, cr, ac) = (&apply, &mut carry, &mut acc);
    backward_node::<T, W, true>(x, y, s, tau, &u0, &o, ap, cr, ac, n - 1);
    for j in (1..n - 1).rev() {
        backward_node::<T, W, false>(x, y, s, tau, &u0, &o, ap, cr, ac, j);
    }
    // Node 0: kappa_0 and edge 1, from the new X_0 to the new X_1.
    let mut a1 = [zero; W];
    for l in 0..W {
        let oo = [o[0][l], o[1][l]];
        let q = [carry.x[0][l], carry.x[1][l]];
        a1[l] = accumulate(&mut acc, l, u0[0][l], oo, q, oo);
    }
    s.a[1] = a1;
    x[0] = o[0];
    y[0] = o[1];

    let half = T::of(0.5);
    let mut area = [zero; W];
    for l in 0..W {
        area[l] = acc.area[l] * half;
    }
    StepOut {
        failed: bad,
        area,
        length: acc.length,
        min_edge: acc.min_edge,
        max_edge: acc.max_edge,
        max_curvature: acc.max_k,
    }
}
