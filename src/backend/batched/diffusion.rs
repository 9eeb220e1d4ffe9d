//! One curve-diffusion step (SPEC §7) of a chunk of `W` curves with the same node count,
//! lane = curve: the scalar port `kernels::diffusion::step` on every lane at once.
//!
//! Unlike the mean-curvature step ([`super::step`]), nothing is rearranged: every lane
//! performs the port's operations in the port's order. The forward sweep runs the port's
//! own helpers (`assemble_node`, `coupling`, `mul`, `mul_tn`, `adjugate`, ..., generic
//! over `kernels::diffusion::Arith`) on [`Lanes`], a row of `W` values whose every
//! operation is one IEEE operation per lane (SIMD instructions over the lanes); the pivot
//! test is `pivot_inverse`'s, per lane, and a failed pivot only marks its lane. The 3x3
//! Schur complement of node 0, one per lane and step, is solved by the port's
//! `solve_border` lane by lane; the back substitution and the last sweep are lane loops as
//! in [`super::step`]. Only the edge lengths differ from the port, by rounding, as in
//! [`super::step`]: `sqrt(dx^2 + dy^2)` ([`edge_lengths`]) where the port calls `hypot`;
//! they and `a_j = 1/|h_j|` of the new polygon, computed for its diagnostics, are kept for
//! the next step's assembly. A lane's result depends on its own data only, bit for bit,
//! whatever its neighbours hold; a lane whose solve failed, or that is not `active`, keeps
//! its polygon exactly.
//!
//! Per node the scratch holds what the back substitution needs: `S_j^{-1}`, `g_j` (then
//! `u_j`), `c_j` and `a_j`: 22 rows of `W` values (`22 W J` values a chunk: 352 KiB at
//! `J = 256` in f64 with `W = 8`). Recomputing the forward sweep instead of storing `c_j`
//! was not tried.

#![allow(
    clippy::needless_range_loop,
    reason = "one lane loop per node, as in the port"
)]

use super::step::{Row, StepOut};
use crate::kernels::diffusion::{
    Arith, Mat3, adjugate, assemble_node, coupling, mul, mul_tn, mul_tn_vec, mul_vec, scaled,
    solve_border,
};
use crate::model::real::Real;

/// Per-node scratch of one chunk, reused across steps (and across chunks of one thread).
pub struct Scratch<T, const W: usize> {
    /// `a_j = 1/|h_j|` of the current polygon (edge `j` joins `X_{j-1}`, `X_j`).
    a: Vec<Row<T, W>>,
    /// `S_j^{-1}`, row-major.
    sinv: Vec<[Row<T, W>; 9]>,
    /// `g_j` of the forward sweep, then `u_j = (kappa_j, d_j)`.
    g: Vec<[Row<T, W>; 3]>,
    /// The coupling `c_j` to node 0, row-major.
    c: Vec<[Row<T, W>; 9]>,
}

impl<T: Real, const W: usize> Default for Scratch<T, W> {
    fn default() -> Self {
        Scratch {
            a: Vec::new(),
            sinv: Vec::new(),
            g: Vec::new(),
            c: Vec::new(),
        }
    }
}

impl<T: Real, const W: usize> Scratch<T, W> {
    /// Makes room for `n` nodes.
    pub fn reserve(&mut self, n: usize) {
        let z = [T::zero(); W];
        if self.a.len() < n {
            self.a.resize(n, z);
            self.sinv.resize(n, [z; 9]);
            self.g.resize(n, [z; 3]);
            self.c.resize(n, [z; 9]);
        }
    }
}

#[inline(always)]
fn load9<T: Real, const W: usize>(r: &[Row<T, W>; 9], l: usize) -> Mat3<T> {
    let mut m = [[T::zero(); 3]; 3];
    for i in 0..3 {
        for k in 0..3 {
            m[i][k] = r[3 * i + k][l];
        }
    }
    m
}

#[inline(always)]
fn store9<T: Copy, const W: usize>(r: &mut [Row<T, W>; 9], l: usize, m: &Mat3<T>) {
    for i in 0..3 {
        for k in 0..3 {
            r[3 * i + k][l] = m[i][k];
        }
    }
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

/// The port's `assemble_edges` for lane `l` of node `j` (previous `jp`, next `jn`) from
/// the kept `a_j`: `(D_j, r_j)` (its `a` is `a_j` itself).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn assemble_lane<T: Real, const W: usize>(
    x: &[Row<T, W>],
    y: &[Row<T, W>],
    a: &[Row<T, W>],
    tau: T,
    jp: usize,
    j: usize,
    jn: usize,
    l: usize,
) -> (Mat3<T>, [T; 3]) {
    // X::diff(prev, here), X::diff(here, next) of plain positions.
    let h0 = [x[j][l] - x[jp][l], y[j][l] - y[jp][l]];
    let h1 = [x[jn][l] - x[j][l], y[jn][l] - y[j][l]];
    let node = assemble_node(h0, h1, a[j][l], a[jn][l], tau);
    (node.diag, node.rhs)
}

/// The running sums of row 0: `sum c_j^T S_j^{-1} c_j` and `sum c_j^T S_j^{-1} g_j`.
struct Border<T, const W: usize> {
    m: [Row<T, W>; 9],
    q: [Row<T, W>; 3],
}

/// What the forward sweep carries from node `j-1` to node `j`, and leaves at each node for
/// the back substitution: `S_j^{-1}`, `g_j`, `c_j` (row-major).
#[derive(Clone, Copy)]
struct Block<T, const W: usize> {
    sinv: [Row<T, W>; 9],
    g: [Row<T, W>; 3],
    c: [Row<T, W>; 9],
}

/// The forward sweep at node `j` (`kernels::diffusion::solve`), with `C_1 = E_1` at
/// `j = 1` (`FIRST`) and `E_0` added at `j = n-1` (`LAST`). The lane loop reads node
/// `j-1`'s block `prev` and writes node `j`'s to `cur`, the two halves of one array on
/// the stack, then stores it: with no store to the heap inside the loop, LLVM vectorises
/// it without run-time overlap checks (which it gives up on for this many blocks).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn forward_node<T: Real, const W: usize, const FIRST: bool, const LAST: bool>(
    x: &[Row<T, W>],
    y: &[Row<T, W>],
    s: &mut Scratch<T, W>,
    prev: &Block<T, W>,
    cur: &mut Block<T, W>,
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
    forward_lanes::<T, W, FIRST, LAST>(&node, tau, prev, cur, border, bad);
    s.sinv[j] = cur.sinv;
    s.g[j] = cur.g;
    s.c[j] = cur.c;
}

/// The rows one node's assembly reads: positions of nodes `j-1`, `j`, `j+1`, and `a_j`,
/// `a_{j+1}`, `a_0`.
struct NodeRows<'a, T, const W: usize> {
    x: [&'a Row<T, W>; 3],
    y: [&'a Row<T, W>; 3],
    a: [&'a Row<T, W>; 3],
}

/// A row of `W` lanes as one value: every operation is one IEEE operation per lane (a
/// loop over the lanes that LLVM turns into SIMD instructions), so the port's helpers
/// (`kernels::diffusion::Arith`) run on `W` curves at once with each lane's operations and
/// their order exactly the port's.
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

/// A block of rows as a matrix of lanes.
#[inline(always)]
fn mat<T: Real, const W: usize>(r: &[Row<T, W>; 9]) -> Mat3<Lanes<T, W>> {
    [
        [Lanes(r[0]), Lanes(r[1]), Lanes(r[2])],
        [Lanes(r[3]), Lanes(r[4]), Lanes(r[5])],
        [Lanes(r[6]), Lanes(r[7]), Lanes(r[8])],
    ]
}

#[inline(always)]
fn unmat<T: Real, const W: usize>(m: &Mat3<Lanes<T, W>>) -> [Row<T, W>; 9] {
    [
        m[0][0].0, m[0][1].0, m[0][2].0, m[1][0].0, m[1][1].0, m[1][2].0, m[2][0].0, m[2][1].0,
        m[2][2].0,
    ]
}

/// `kernels::diffusion::pivot_inverse` on lanes: the inverse as it forms it, and the
/// lanes whose pivot fails its test marked in `bad`.
#[inline(always)]
fn pivot_inverse_lanes<T: Real, const W: usize>(
    s: &Mat3<Lanes<T, W>>,
    bad: &mut [bool; W],
) -> Mat3<Lanes<T, W>> {
    let alpha = s[0][0];
    let g00 = s[1][1] - s[0][1] * s[1][0] / alpha;
    let g01 = s[1][2] - s[0][1] * s[2][0] / alpha;
    let g11 = s[2][2] - s[0][2] * s[2][0] / alpha;
    let det_g = g00 * g11 - g01 * g01;
    let (adj, det) = adjugate(s);
    let zero = T::zero();
    let finite = |x: T| x * zero == zero;
    for l in 0..W {
        let (a, g, d, dt) = (alpha.0[l], g00.0[l], det_g.0[l], det.0[l]);
        let ok_alpha = (a > zero) & finite(a);
        let ok_g = (g < zero) & (d > zero) & finite(d);
        let ok_det = finite(dt) & (dt > zero);
        bad[l] |= !(ok_alpha & ok_g & ok_det);
    }
    // recip(det) is 1 / det.
    scaled(&adj, Lanes([T::one(); W]) / det)
}

/// The lane loop of [`forward_node`], as operations on whole rows ([`Lanes`]).
#[inline(always)]
fn forward_lanes<T: Real, const W: usize, const FIRST: bool, const LAST: bool>(
    node: &NodeRows<'_, T, W>,
    tau: &Row<T, W>,
    prev: &Block<T, W>,
    cur: &mut Block<T, W>,
    border: &mut Border<T, W>,
    bad: &mut [bool; W],
) {
    let zero = Lanes([T::zero(); W]);
    let z3 = [zero; 3];
    let ([xp, xj, xn], [yp, yj, yn], [aj, an, a0]) = (node.x, node.y, node.a);
    let (xp, xj, xn) = (Lanes(*xp), Lanes(*xj), Lanes(*xn));
    let (yp, yj, yn) = (Lanes(*yp), Lanes(*yj), Lanes(*yn));
    let (aj, an, a0) = (Lanes(*aj), Lanes(*an), Lanes(*a0));
    let tl = Lanes(*tau);
    // assemble_edges from the kept a_j, with X::diff of plain positions.
    let h0 = [xj - xp, yj - yp];
    let h1 = [xn - xj, yn - yj];
    let nd = assemble_node(h0, h1, aj, an, tl);
    let ej = coupling(aj, tl);
    let mut sj = nd.diag;
    let mut g = nd.rhs;
    let mut cj: Mat3<Lanes<T, W>> = [z3; 3];
    if FIRST {
        cj = [
            [ej[0], zero, zero],
            [zero, ej[1], zero],
            [zero, zero, ej[2]],
        ];
    }
    if LAST {
        let e0 = coupling(a0, tl);
        for k in 0..3 {
            cj[k][k] = cj[k][k] + e0[k];
        }
    }
    if !FIRST {
        // E_j S_{j-1}^{-1} (E_j diagonal: row i scaled by e_i).
        let p = mat(&prev.sinv);
        let mut ep = [z3; 3];
        for i in 0..3 {
            for k in 0..3 {
                ep[i][k] = ej[i] * p[i][k];
            }
        }
        let gp = [Lanes(prev.g[0]), Lanes(prev.g[1]), Lanes(prev.g[2])];
        let pg = mul_vec(&ep, gp);
        let pc = mul(&ep, &mat(&prev.c));
        for i in 0..3 {
            g[i] = g[i] - pg[i];
            for k in 0..3 {
                sj[i][k] = sj[i][k] - ep[i][k] * ej[k];
                cj[i][k] = cj[i][k] - pc[i][k];
            }
        }
    }
    let inv = pivot_inverse_lanes(&sj, bad);
    let ic = mul(&inv, &cj);
    let ig = mul_vec(&inv, g);
    let mc = mul_tn(&cj, &ic);
    let qg = mul_tn_vec(&cj, ig);
    let Border { m, q } = border;
    for i in 0..3 {
        q[i] = (Lanes(q[i]) + qg[i]).0;
        for k in 0..3 {
            m[3 * i + k] = (Lanes(m[3 * i + k]) + mc[i][k]).0;
        }
    }
    cur.sinv = unmat(&inv);
    cur.c = unmat(&cj);
    cur.g = [g[0].0, g[1].0, g[2].0];
}

/// Back substitution at node `j`: `u_j = S_j^{-1} (g_j - c_j u_0 - E_{j+1} u_{j+1})`,
/// without the last term at `j = n-1` (`LAST`).
#[inline(always)]
fn back_node<T: Real, const W: usize, const LAST: bool>(
    s: &mut Scratch<T, W>,
    tau: &Row<T, W>,
    u0: &[Row<T, W>; 3],
    j: usize,
) {
    let (g_here, g_next) = s.g.split_at_mut(j + 1);
    let un = if LAST { u0 } else { &g_next[0] };
    let an = &s.a[if LAST { j } else { j + 1 }];
    back_lanes::<T, W, LAST>(&s.sinv[j], &s.c[j], un, an, tau, u0, &mut g_here[j]);
}

/// The lane loop of [`back_node`] (its blocks as arguments, as in [`forward_lanes`]).
#[inline(always)]
fn back_lanes<T: Real, const W: usize, const LAST: bool>(
    sinv: &[Row<T, W>; 9],
    c: &[Row<T, W>; 9],
    un: &[Row<T, W>; 3],
    an: &Row<T, W>,
    tau: &Row<T, W>,
    u0: &[Row<T, W>; 3],
    gj: &mut [Row<T, W>; 3],
) {
    let mut out = [[T::zero(); W]; 3];
    for l in 0..W {
        let u0l = [u0[0][l], u0[1][l], u0[2][l]];
        let cu = mul_vec(&load9(c, l), u0l);
        let mut v = [gj[0][l] - cu[0], gj[1][l] - cu[1], gj[2][l] - cu[2]];
        if !LAST {
            let en = coupling(an[l], tau[l]);
            for i in 0..3 {
                v[i] -= en[i] * un[i][l];
            }
        }
        let u = mul_vec(&load9(sinv, l), v);
        for i in 0..3 {
            out[i][l] = u[i];
        }
    }
    *gj = out;
}

/// Running diagnostics of the new polygon (`kernels::update::apply`) and the curvature's
/// maximum, per lane, with the port's NaN-propagating updates written as selects.
struct Acc<T, const W: usize> {
    max_k: Row<T, W>,
    area: Row<T, W>,
    length: Row<T, W>,
    min_edge: Row<T, W>,
    max_edge: Row<T, W>,
}

/// One node of the last sweep: `|kappa_j|` into the maximum, `X_j <- X_j + d_j` where
/// the lane applies, and the edge from the new `X_{j-1}` to the new `X_j` into the sums,
/// with `o` the new `X_0` (written at node 0, `FIRST`, whose edge starts at `last`, the
/// new `X_{n-1}`, written at node `n-1`, `LAST`).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn final_node<T: Real, const W: usize, const FIRST: bool, const LAST: bool>(
    x: &mut [Row<T, W>],
    y: &mut [Row<T, W>],
    s: &mut Scratch<T, W>,
    apply: &[bool; W],
    o: &[Row<T, W>; 2],
    last: &[Row<T, W>; 2],
    acc: &mut Acc<T, W>,
    j: usize,
) {
    let u = &s.g[j];
    let (x_before, x_here) = x.split_at_mut(j);
    let (y_before, y_here) = y.split_at_mut(j);
    let (px, py) = if FIRST {
        (&last[0], &last[1])
    } else {
        (&x_before[j - 1], &y_before[j - 1])
    };
    let (xj, yj) = (&mut x_here[0], &mut y_here[0]);
    let (mut ex, mut ey) = ([T::zero(); W], [T::zero(); W]);
    for l in 0..W {
        let kappa = u[0][l];
        let k = kappa.abs();
        acc.max_k[l] = if (k > acc.max_k[l]) | kappa.is_nan() {
            k
        } else {
            acc.max_k[l]
        };
        let (nx, ny) = if FIRST {
            (o[0][l], o[1][l])
        } else if LAST {
            (last[0][l], last[1][l])
        } else {
            let (hx, hy) = (xj[l], yj[l]);
            let (mx, my) = (hx + u[1][l], hy + u[2][l]);
            (
                if apply[l] { mx } else { hx },
                if apply[l] { my } else { hy },
            )
        };
        xj[l] = nx;
        yj[l] = ny;
        ex[l] = nx - px[l];
        ey[l] = ny - py[l];
    }
    let e = edge_lengths(&ex, &ey);
    let aj = &mut s.a[j];
    for l in 0..W {
        let el = e[l];
        aj[l] = el.recip();
        // FloatSums::sums_add_edge with a = the new X_{j-1}, b = the new X_j.
        let uu = [px[l] - o[0][l], py[l] - o[1][l]];
        let ww = [xj[l] - o[0][l], yj[l] - o[1][l]];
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
    }
}

/// One curve-diffusion step of the chunk `(x, y)` (node-major, lane = curve) with per-lane
/// `tau`: per lane exactly `kernels::diffusion::step` on plain positions. Lanes with
/// `active` false, and lanes whose solve fails (`failed`), keep their polygon. [`prepare`]
/// must have filled `a_j` of the current polygon; they are updated to the new one.
#[inline(always)]
pub fn step<T: Real, const W: usize>(
    x: &mut [Row<T, W>],
    y: &mut [Row<T, W>],
    s: &mut Scratch<T, W>,
    tau: &Row<T, W>,
    active: &[bool; W],
) -> StepOut<T, W> {
    let n = x.len();
    assert!(n >= 3 && y.len() == n && s.a.len() >= n);
    let y = &mut y[..n];
    let zero = T::zero();

    // Row 0, kept for the Schur complement.
    let mut diag0 = [[zero; W]; 9];
    let mut rhs0 = [[zero; W]; 3];
    for l in 0..W {
        let (d, r) = assemble_lane(x, y, &s.a, tau[l], n - 1, 0, 1, l);
        store9(&mut diag0, l, &d);
        for i in 0..3 {
            rhs0[i][l] = r[i];
        }
    }

    let mut bad = [false; W];
    let mut border = Border {
        m: [[zero; W]; 9],
        q: [[zero; W]; 3],
    };
    let block = Block {
        sinv: [[zero; W]; 9],
        g: [[zero; W]; 3],
        c: [[zero; W]; 9],
    };
    // Node j's block is b0 for even j, b1 for odd j; two nodes per round, so that each
    // call sees a fixed pair.
    let mut blocks = [block; 2];
    let [b0, b1] = &mut blocks;
    let (bd, bads) = (&mut border, &mut bad);
    forward_node::<T, W, true, false>(x, y, s, b0, b1, bd, tau, bads, 1, 2);
    let mut j = 2;
    while j + 1 < n - 1 {
        forward_node::<T, W, false, false>(x, y, s, b1, b0, bd, tau, bads, j, j + 1);
        forward_node::<T, W, false, false>(x, y, s, b0, b1, bd, tau, bads, j + 1, j + 2);
        j += 2;
    }
    if j < n - 1 {
        forward_node::<T, W, false, false>(x, y, s, b1, b0, bd, tau, bads, j, j + 1);
        j += 1;
    }
    if j % 2 == 0 {
        forward_node::<T, W, false, true>(x, y, s, b1, b0, bd, tau, bads, n - 1, 0);
    } else {
        forward_node::<T, W, false, true>(x, y, s, b0, b1, bd, tau, bads, n - 1, 0);
    }

    // Row 0: the 3x3 Schur complement, lane by lane.
    let mut u0 = [[zero; W]; 3];
    for l in 0..W {
        let (d0, m) = (load9(&diag0, l), load9(&border.m, l));
        let s0: Mat3<T> = std::array::from_fn(|i| std::array::from_fn(|k| d0[i][k] - m[i][k]));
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
    s.g[0] = u0;

    back_node::<T, W, true>(s, tau, &u0, n - 1);
    for j in (1..n - 1).rev() {
        back_node::<T, W, false>(s, tau, &u0, j);
    }

    let mut apply = [false; W];
    for l in 0..W {
        apply[l] = active[l] && !bad[l];
    }
    // Last sweep (kernels::update::apply): the new X_{n-1} first, for edge 0.
    let (mut xl, mut yl) = (x[n - 1], y[n - 1]);
    let ul = s.g[n - 1];
    for l in 0..W {
        let (nx, ny) = (xl[l] + ul[1][l], yl[l] + ul[2][l]);
        xl[l] = if apply[l] { nx } else { xl[l] };
        yl[l] = if apply[l] { ny } else { yl[l] };
    }
    let last = [xl, yl];
    let mut o = [x[0], y[0]];
    let u0r = s.g[0];
    for l in 0..W {
        let (nx, ny) = (o[0][l] + u0r[1][l], o[1][l] + u0r[2][l]);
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
    let (ap, acc) = (&apply, &mut acc);
    final_node::<T, W, true, false>(x, y, s, ap, &o, &last, acc, 0);
    for j in 1..n - 1 {
        final_node::<T, W, false, false>(x, y, s, ap, &o, &last, acc, j);
    }
    final_node::<T, W, false, true>(x, y, s, ap, &o, &last, acc, n - 1);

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
