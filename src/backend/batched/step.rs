//! One BGN step (SPEC §2) of a chunk of `W` curves with the same node count, lane = curve.
//!
//! The same algorithm, and as far as possible the same operations in the same order, as
//! the clear reference `kernels::{assemble, solve, update}`: assembly fused into the forward
//! sweep of the bordered block-Thomas solve, back substitution, the 2x2 Schur complement
//! of node 0, then the increment applied, the curvature and the new polygon's
//! diagnostics in one last sweep. Only three things differ, each by rounding:
//! - edge lengths are `sqrt(dx^2 + dy^2)` instead of `hypot` (libm's `hypot` is a scalar
//!   call that does not vectorise; the squares cannot overflow or underflow for edges
//!   between 1e-150 and 1e150 in f64, 1e-18 and 1e18 in f32);
//! - the edge lengths `|h_j|` and `a_j = 1/|h_j|` of the new polygon, computed for its
//!   diagnostics, are kept for the next step's assembly instead of being recomputed, and
//!   `kappa_j` multiplies by the assembly's `1/(tau l_j)` instead of dividing by `tau l_j`;
//! - the area sum starts at edge 1 instead of edge 0.
//!
//! How it vectorises: every node's work is one loop `for l in 0..W` over the lanes whose
//! body is straight-line code (a lane's choices are selects, `if c { a } else { b }` on
//! values, never control flow), reading and writing `[T; W]` rows. LLVM's loop vectoriser
//! turns that loop into `W / width` SIMD iterations. Branches are on the node index only,
//! the same for every lane. Nothing mixes lanes, so lane `l`'s result depends on lane `l`'s
//! data only, bit for bit, whatever its neighbours hold (NaN included) and whatever the
//! instruction set: add, mul, div and sqrt are correctly rounded, and Rust never fuses
//! `a * b + c` into an FMA. A lane that is not `active` (frozen, finished or padding) is
//! computed like the others but its polygon is left exactly as it was.

#![allow(
    clippy::needless_range_loop,
    reason = "one lane loop per node, as in the text"
)]

use crate::model::real::Real;

/// One row: a quantity of one node for every lane.
pub type Row<T, const W: usize> = [T; W];

/// Per-node scratch of one chunk, reused across steps (and across chunks of one thread).
pub struct Scratch<T, const W: usize> {
    /// `|h_j|` and `a_j = 1/|h_j|` of the current polygon (edge `j` joins `X_{j-1}`, `X_j`).
    len: Vec<Row<T, W>>,
    a: Vec<Row<T, W>>,
    /// `1/(tau l_j)` of the step being taken.
    m: Vec<Row<T, W>>,
    /// `S_j^{-1}` (xx, xy, yy) of the forward sweep.
    sinv: Vec<[Row<T, W>; 3]>,
    /// `g_j`, then `y_j`.
    g: Vec<[Row<T, W>; 2]>,
    /// The coupling columns `C_j`, then `Z_j` (row-major 2x2).
    z: Vec<[Row<T, W>; 4]>,
    /// The area-preserving flow's second right-hand side: `g_j` of `w`, then `y_j` of it.
    gw: Vec<[Row<T, W>; 2]>,
}

impl<T: Real, const W: usize> Default for Scratch<T, W> {
    fn default() -> Self {
        Scratch {
            len: Vec::new(),
            a: Vec::new(),
            m: Vec::new(),
            sinv: Vec::new(),
            g: Vec::new(),
            z: Vec::new(),
            gw: Vec::new(),
        }
    }
}

impl<T: Real, const W: usize> Scratch<T, W> {
    /// Makes room for `n` nodes.
    pub fn reserve(&mut self, n: usize) {
        let z = [T::zero(); W];
        if self.len.len() < n {
            self.len.resize(n, z);
            self.a.resize(n, z);
            self.m.resize(n, z);
            self.sinv.resize(n, [z; 3]);
            self.g.resize(n, [z; 2]);
            self.z.resize(n, [z; 4]);
            self.gw.resize(n, [z; 2]);
        }
    }
}

/// What a step reports per lane.
#[derive(Clone, Copy, Debug)]
pub struct StepOut<T, const W: usize> {
    /// The solve failed (a pivot that is not SPD, or a singular Schur complement): the
    /// polygon was not changed.
    pub failed: [bool; W],
    pub area: Row<T, W>,
    pub length: Row<T, W>,
    pub min_edge: Row<T, W>,
    pub max_edge: Row<T, W>,
    pub max_curvature: Row<T, W>,
}

/// `|x| < inf` written as `x * 0 == 0` (false for NaN and infinities), which vectorises
/// to one multiply and one compare.
#[inline(always)]
fn finite<T: Real>(x: T) -> bool {
    x * T::zero() == T::zero()
}

/// `sqrt(dx^2 + dy^2)`.
#[inline(always)]
fn norm<T: Real>(dx: T, dy: T) -> T {
    (dx * dx + dy * dy).sqrt()
}

/// `|h_j|` and `a_j` of every edge of the polygon `(x, y)`: before the first step of a call.
#[inline(always)]
pub fn prepare<T: Real, const W: usize>(x: &[Row<T, W>], y: &[Row<T, W>], s: &mut Scratch<T, W>) {
    let n = x.len();
    s.reserve(n);
    let (len, a) = (&mut s.len[..n], &mut s.a[..n]);
    for j in 0..n {
        let p = if j == 0 { n - 1 } else { j - 1 };
        for l in 0..W {
            let e = norm(x[j][l] - x[p][l], y[j][l] - y[p][l]);
            len[j][l] = e;
            a[j][l] = T::one() / e;
        }
    }
}

/// `kernels::assemble::assemble_node` for lane `l` of node `j` (previous `jp`, next `jn`):
/// `([D_xx, D_xy, D_yy], rhs, 1/(tau l_j), w_j)`; the forced flow's `rhs + F w_j`
/// (`kernels::assemble::assemble_edges_forced`) where `force.on[l]`.
#[inline(always)]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn assemble_lane<T: Real, const W: usize>(
    x: &[Row<T, W>],
    y: &[Row<T, W>],
    len: &[Row<T, W>],
    a: &[Row<T, W>],
    tau: T,
    jp: usize,
    j: usize,
    jn: usize,
    l: usize,
    force: &Forcing<T, W>,
) -> ([T; 3], [T; 2], T, [T; 2]) {
    let half = T::of(0.5);
    // Edges h_j = X_j - X_{j-1}, h_{j+1} = X_{j+1} - X_j.
    let h0 = [x[j][l] - x[jp][l], y[j][l] - y[jp][l]];
    let h1 = [x[jn][l] - x[j][l], y[jn][l] - y[j][l]];
    let (len0, len1) = (len[j][l], len[jn][l]);
    let (a0, a1) = (a[j][l], a[jn][l]);
    // w_j = R (h_j + h_{j+1}) / 2 with R(a, b) = (b, -a); l_j = (|h_j| + |h_{j+1}|) / 2.
    let w = [half * (h0[1] + h1[1]), -half * (h0[0] + h1[0])];
    let lj = half * (len0 + len1);
    let m = T::one() / (tau * lj);
    let diag = [
        m * w[0] * w[0] + a0 + a1,
        m * w[0] * w[1],
        m * w[1] * w[1] + a0 + a1,
    ];
    let rhs = [h1[0] * a1 - h0[0] * a0, h1[1] * a1 - h0[1] * a0];
    let f = force.f[l];
    let forced = [rhs[0] + f * w[0], rhs[1] + f * w[1]];
    let rhs = if force.on[l] { forced } else { rhs };
    (diag, rhs, m, w)
}

/// The per-lane constant `F` of the forced flow (`on`: the lane's curve follows it; the
/// others never form `F w_j`, so mean curvature flow keeps its bits).
#[derive(Clone, Copy, Debug)]
pub struct Forcing<T, const W: usize> {
    pub f: Row<T, W>,
    pub on: [bool; W],
}

impl<T: Real, const W: usize> Default for Forcing<T, W> {
    fn default() -> Self {
        Forcing {
            f: [T::zero(); W],
            on: [false; W],
        }
    }
}

/// Scratch rows, sliced to the chunk's `n` nodes.
struct Rows<'a, T, const W: usize> {
    len: &'a mut [Row<T, W>],
    a: &'a mut [Row<T, W>],
    m: &'a mut [Row<T, W>],
    sinv: &'a mut [[Row<T, W>; 3]],
    g: &'a mut [[Row<T, W>; 2]],
    z: &'a mut [[Row<T, W>; 4]],
    gw: &'a mut [[Row<T, W>; 2]],
}

/// Forward sweep at node `j` (kernels::solve): `S_j = D_j - a_j^2 S_{j-1}^{-1}`,
/// `g_j = r_j + a_j S_{j-1}^{-1} g_{j-1}`, `C_j = a_j S_{j-1}^{-1} C_{j-1}`, plus `a_1 I`
/// at `j = 1` (`FIRST`, no elimination) and `a_0 I` at `j = n-1` (`LAST`).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn forward_node<T: Real, const W: usize, const FIRST: bool, const LAST: bool, const AP: bool>(
    x: &[Row<T, W>],
    y: &[Row<T, W>],
    r: &mut Rows<'_, T, W>,
    tau: &Row<T, W>,
    force: &Forcing<T, W>,
    bad: &mut [bool; W],
    j: usize,
    jn: usize,
) {
    let zero = T::zero();
    let (sp, gp, zp) = if FIRST {
        ([[zero; W]; 3], [[zero; W]; 2], [[zero; W]; 4])
    } else {
        (r.sinv[j - 1], r.g[j - 1], r.z[j - 1])
    };
    let gwp = if FIRST || !AP {
        [[zero; W]; 2]
    } else {
        r.gw[j - 1]
    };
    let (mut so, mut go, mut zo, mut mo) =
        ([[zero; W]; 3], [[zero; W]; 2], [[zero; W]; 4], [zero; W]);
    let mut gwo = [[zero; W]; 2];
    for l in 0..W {
        let (d, rhs, m, w) = assemble_lane(x, y, r.len, r.a, tau[l], j - 1, j, jn, l, force);
        let (mut s, mut g, mut c) = (d, rhs, [zero; 4]);
        let mut gw = w;
        if FIRST {
            c[0] = r.a[1][l];
            c[3] = r.a[1][l];
        } else {
            let aj = r.a[j][l];
            let p = [sp[0][l], sp[1][l], sp[2][l]];
            let aa = aj * aj;
            s = [s[0] - aa * p[0], s[1] - aa * p[1], s[2] - aa * p[2]];
            let (g0, g1) = (gp[0][l], gp[1][l]);
            g = [
                g[0] + aj * (p[0] * g0 + p[1] * g1),
                g[1] + aj * (p[1] * g0 + p[2] * g1),
            ];
            if AP {
                let (v0, v1) = (gwp[0][l], gwp[1][l]);
                gw = [
                    gw[0] + aj * (p[0] * v0 + p[1] * v1),
                    gw[1] + aj * (p[1] * v0 + p[2] * v1),
                ];
            }
            let zq = [zp[0][l], zp[1][l], zp[2][l], zp[3][l]];
            c = [
                aj * (p[0] * zq[0] + p[1] * zq[2]),
                aj * (p[0] * zq[1] + p[1] * zq[3]),
                aj * (p[1] * zq[0] + p[2] * zq[2]),
                aj * (p[1] * zq[1] + p[2] * zq[3]),
            ];
        }
        if LAST {
            c[0] += r.a[0][l];
            c[3] += r.a[0][l];
        }
        // kernels::solve::inverse_spd; a failed pivot only marks its lane.
        let det = s[0] * s[2] - s[1] * s[1];
        let ok = det > zero && s[0] > zero && finite(det);
        bad[l] |= !ok;
        let rd = T::one() / det;
        so[0][l] = s[2] * rd;
        so[1][l] = -s[1] * rd;
        so[2][l] = s[0] * rd;
        go[0][l] = g[0];
        go[1][l] = g[1];
        gwo[0][l] = gw[0];
        gwo[1][l] = gw[1];
        for k in 0..4 {
            zo[k][l] = c[k];
        }
        mo[l] = m;
    }
    r.sinv[j] = so;
    r.g[j] = go;
    r.z[j] = zo;
    r.m[j] = mo;
    if AP {
        r.gw[j] = gwo;
    }
}

/// Back substitution at node `j`: `y_j = S_j^{-1} (g_j + a_{j+1} y_{j+1})`, the same for
/// `Z_j`; at `j = n-1` (`LAST`) without the coupling term.
#[inline(always)]
fn back_node<T: Real, const W: usize, const LAST: bool, const AP: bool>(
    r: &mut Rows<'_, T, W>,
    j: usize,
) {
    let zero = T::zero();
    let p = r.sinv[j];
    let (mut gj, mut zj) = (r.g[j], r.z[j]);
    let (gn, zn, an) = if LAST {
        ([[zero; W]; 2], [[zero; W]; 4], [zero; W])
    } else {
        (r.g[j + 1], r.z[j + 1], r.a[j + 1])
    };
    if AP {
        let mut vj = r.gw[j];
        let vn = if LAST { [[zero; W]; 2] } else { r.gw[j + 1] };
        for l in 0..W {
            let mut v = [vj[0][l], vj[1][l]];
            if !LAST {
                let a = an[l];
                v = [v[0] + a * vn[0][l], v[1] + a * vn[1][l]];
            }
            let q = [p[0][l], p[1][l], p[2][l]];
            vj[0][l] = q[0] * v[0] + q[1] * v[1];
            vj[1][l] = q[1] * v[0] + q[2] * v[1];
        }
        r.gw[j] = vj;
    }
    for l in 0..W {
        let (mut g, mut c) = (
            [gj[0][l], gj[1][l]],
            [zj[0][l], zj[1][l], zj[2][l], zj[3][l]],
        );
        if !LAST {
            let a = an[l];
            g = [g[0] + a * gn[0][l], g[1] + a * gn[1][l]];
            for k in 0..4 {
                c[k] += a * zn[k][l];
            }
        }
        let q = [p[0][l], p[1][l], p[2][l]];
        gj[0][l] = q[0] * g[0] + q[1] * g[1];
        gj[1][l] = q[1] * g[0] + q[2] * g[1];
        zj[0][l] = q[0] * c[0] + q[1] * c[2];
        zj[1][l] = q[0] * c[1] + q[1] * c[3];
        zj[2][l] = q[1] * c[0] + q[2] * c[2];
        zj[3][l] = q[1] * c[1] + q[2] * c[3];
    }
    r.g[j] = gj;
    r.z[j] = zj;
}

/// Running diagnostics of the new polygon, per lane. The extremes are taken with
/// `min`/`max` and a NaN seen is remembered apart, which gives the reference's
/// NaN-propagating extremes without a conditional update (that LLVM would turn into a
/// masked store, which stalls the next iteration's load).
struct Acc<T, const W: usize> {
    max_k: Row<T, W>,
    nan_k: [bool; W],
    area: Row<T, W>,
    length: Row<T, W>,
    min_edge: Row<T, W>,
    max_edge: Row<T, W>,
    nan_e: [bool; W],
}

/// Last sweep at node `j` (kernels::update): `d_j = y_j + Z_j d_0` (`d_0` itself at `j = 0`),
/// `kappa_j = -(d_j . w_j)/(tau l_j)` on the old polygon (`prev_old`, the old `X_j`, and
/// `next_old`), `X_j += d_j` where the lane applies, and, unless `FIRST`, edge `j` of the
/// new polygon from `prev_new`. `prev_old` and `prev_new` are advanced to node `j`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn final_node<T: Real, const W: usize, const FIRST: bool, const AP: bool>(
    x: &mut [Row<T, W>],
    y: &mut [Row<T, W>],
    r: &mut Rows<'_, T, W>,
    d0: &[Row<T, W>; 2],
    second: &Second<T, W>,
    apply: &[bool; W],
    next_old: &[Row<T, W>; 2],
    prev_old: &mut [Row<T, W>; 2],
    prev_new: &mut [Row<T, W>; 2],
    acc: &mut Acc<T, W>,
    j: usize,
) {
    let half = T::of(0.5);
    let (g, z, m) = (r.g[j], r.z[j], r.m[j]);
    let gw = if AP { r.gw[j] } else { g };
    let (mut xj, mut yj) = (x[j], y[j]);
    let (mut lj, mut aj) = (r.len[j], r.a[j]);
    for l in 0..W {
        let mut d = increment::<T, W, FIRST>(&g, &z, d0, l);
        if AP {
            let dw = increment::<T, W, FIRST>(&gw, &z, &second.d0w, l);
            let k = second.kbar[l];
            d = [d[0] + k * dw[0], d[1] + k * dw[1]];
        }
        let (hx, hy) = (xj[l], yj[l]);
        let w = [
            half * (next_old[1][l] - prev_old[1][l]),
            -half * (next_old[0][l] - prev_old[0][l]),
        ];
        let v = (d[0] * w[0] + d[1] * w[1]) * m[l];
        // kappa_j = -(d_j . w_j)/(tau l_j), plus F or kbar for the other flows
        // (kernels::update::max_curvature).
        let kappa = if second.offset.on[l] {
            second.offset.f[l] - v
        } else {
            -v
        };
        acc.max_k[l] = acc.max_k[l].max(kappa.abs());
        acc.nan_k[l] |= kappa.is_nan();
        let nx = if apply[l] { hx + d[0] } else { hx };
        let ny = if apply[l] { hy + d[1] } else { hy };
        if !FIRST {
            let (px, py) = (prev_new[0][l], prev_new[1][l]);
            let e = norm(nx - px, ny - py);
            lj[l] = e;
            aj[l] = T::one() / e;
            acc.area[l] += px * ny - py * nx;
            acc.length[l] += e;
            acc.min_edge[l] = acc.min_edge[l].min(e);
            acc.max_edge[l] = acc.max_edge[l].max(e);
            acc.nan_e[l] |= e.is_nan();
        }
        prev_old[0][l] = hx;
        prev_old[1][l] = hy;
        prev_new[0][l] = nx;
        prev_new[1][l] = ny;
        xj[l] = nx;
        yj[l] = ny;
    }
    x[j] = xj;
    y[j] = yj;
    if !FIRST {
        r.len[j] = lj;
        r.a[j] = aj;
    }
}

/// `d_j = y_j + Z_j d_0` of lane `l` from the back substitution's `y` (in `g`) and `Z`;
/// `d_0` itself at node 0 (`FIRST`).
#[inline(always)]
fn increment<T: Real, const W: usize, const FIRST: bool>(
    g: &[Row<T, W>; 2],
    z: &[Row<T, W>; 4],
    d0: &[Row<T, W>; 2],
    l: usize,
) -> [T; 2] {
    if FIRST {
        [d0[0][l], d0[1][l]]
    } else {
        [
            g[0][l] + z[0][l] * d0[0][l] + z[1][l] * d0[1][l],
            g[1][l] + z[2][l] * d0[0][l] + z[3][l] * d0[1][l],
        ]
    }
}

/// What the last sweep needs of the other flows: the area-preserving flow's `d_0` of its
/// second right-hand side and `kbar` per lane, and the curvature's offset (`F` or `kbar`)
/// where it applies.
struct Second<T, const W: usize> {
    d0w: [Row<T, W>; 2],
    kbar: Row<T, W>,
    offset: Forcing<T, W>,
}

/// One BGN step of the chunk `(x, y)` (node-major, lane = curve) with per-lane `tau`.
/// Lanes with `active` false keep their polygon. [`prepare`] must have filled the edge
/// lengths of the current polygon; they are updated to the new one.
#[inline(always)]
///
/// `force` is the forced flow's `F` per lane (SPEC §7). With `AP` every lane follows the
/// area-preserving flow: the second right-hand side `w` goes through the same forward
/// sweep and back substitution (`kernels::conserve`), a pass over the nodes forms
/// `kbar = -(w . d_b) / (w . d_w)`, and the last sweep applies `d_b + kbar d_w`.
pub fn step<T: Real, const W: usize, const AP: bool>(
    x: &mut [Row<T, W>],
    y: &mut [Row<T, W>],
    s: &mut Scratch<T, W>,
    tau: &Row<T, W>,
    force: &Forcing<T, W>,
    active: &[bool; W],
) -> StepOut<T, W> {
    let n = x.len();
    assert!(n >= 3 && y.len() == n && s.len.len() >= n);
    let y = &mut y[..n];
    let mut r = Rows {
        len: &mut s.len[..n],
        a: &mut s.a[..n],
        m: &mut s.m[..n],
        sinv: &mut s.sinv[..n],
        g: &mut s.g[..n],
        z: &mut s.z[..n],
        gw: &mut s.gw[..n],
    };
    let zero = T::zero();

    // Row 0, kept for the Schur complement.
    let mut diag0 = [[zero; W]; 3];
    let mut rhs0 = [[zero; W]; 2];
    let mut m0 = [zero; W];
    let mut w0 = [[zero; W]; 2];
    for l in 0..W {
        let (d, b, m, w) = assemble_lane(x, y, r.len, r.a, tau[l], n - 1, 0, 1, l, force);
        for k in 0..3 {
            diag0[k][l] = d[k];
        }
        rhs0[0][l] = b[0];
        rhs0[1][l] = b[1];
        w0[0][l] = w[0];
        w0[1][l] = w[1];
        m0[l] = m;
    }
    r.m[0] = m0;

    let mut bad = [false; W];
    forward_node::<T, W, true, false, AP>(x, y, &mut r, tau, force, &mut bad, 1, 2);
    for j in 2..n - 1 {
        forward_node::<T, W, false, false, AP>(x, y, &mut r, tau, force, &mut bad, j, j + 1);
    }
    forward_node::<T, W, false, true, AP>(x, y, &mut r, tau, force, &mut bad, n - 1, 0);

    back_node::<T, W, true, AP>(&mut r, n - 1);
    for j in (1..n - 1).rev() {
        back_node::<T, W, false, AP>(&mut r, j);
    }

    // Row 0: (D_0 - a_1 Z_1 - a_0 Z_{n-1}) d_0 = b_0 + a_1 y_1 + a_0 y_{n-1}.
    let bound_factor = T::of(crate::kernels::solve::SINGULAR_FACTOR) * T::epsilon();
    let (z1, zl, g1, gl, a0r, a1r) = (r.z[1], r.z[n - 1], r.g[1], r.g[n - 1], r.a[0], r.a[1]);
    let mut d0 = [[zero; W]; 2];
    let mut apply = [false; W];
    let (gw1, gwl) = (r.gw[1], r.gw[n - 1]);
    let mut second = Second {
        d0w: [[zero; W]; 2],
        kbar: [zero; W],
        offset: *force,
    };
    for l in 0..W {
        let (a0, a1) = (a0r[l], a1r[l]);
        let sc = [
            diag0[0][l] - a1 * z1[0][l] - a0 * zl[0][l],
            diag0[1][l] - a1 * z1[1][l] - a0 * zl[1][l],
            diag0[1][l] - a1 * z1[2][l] - a0 * zl[2][l],
            diag0[2][l] - a1 * z1[3][l] - a0 * zl[3][l],
        ];
        let rr = [
            rhs0[0][l] + a1 * g1[0][l] + a0 * gl[0][l],
            rhs0[1][l] + a1 * g1[1][l] + a0 * gl[1][l],
        ];
        let det = sc[0] * sc[3] - sc[1] * sc[2];
        let tr = sc[0] + sc[3];
        let bound = bound_factor * tr * tr;
        bad[l] |= !(det > bound && finite(det));
        d0[0][l] = (sc[3] * rr[0] - sc[1] * rr[1]) / det;
        d0[1][l] = (sc[0] * rr[1] - sc[2] * rr[0]) / det;
        if AP {
            let rw = [
                w0[0][l] + a1 * gw1[0][l] + a0 * gwl[0][l],
                w0[1][l] + a1 * gw1[1][l] + a0 * gwl[1][l],
            ];
            second.d0w[0][l] = (sc[3] * rw[0] - sc[1] * rw[1]) / det;
            second.d0w[1][l] = (sc[0] * rw[1] - sc[2] * rw[0]) / det;
        }
    }
    if AP {
        // kbar = -(w . d_b) / (w . d_w) over the nodes, w_j on the old polygon.
        let half = T::of(0.5);
        let (mut wb, mut ww) = ([zero; W], [zero; W]);
        for j in 0..n {
            let (jp, jn) = (
                if j == 0 { n - 1 } else { j - 1 },
                if j + 1 == n { 0 } else { j + 1 },
            );
            let (g, z, gw) = (r.g[j], r.z[j], r.gw[j]);
            for l in 0..W {
                let (db, dw) = if j == 0 {
                    (
                        increment::<T, W, true>(&g, &z, &d0, l),
                        increment::<T, W, true>(&gw, &z, &second.d0w, l),
                    )
                } else {
                    (
                        increment::<T, W, false>(&g, &z, &d0, l),
                        increment::<T, W, false>(&gw, &z, &second.d0w, l),
                    )
                };
                let w = [half * (y[jn][l] - y[jp][l]), -half * (x[jn][l] - x[jp][l])];
                wb[l] += w[0] * db[0] + w[1] * db[1];
                ww[l] += w[0] * dw[0] + w[1] * dw[1];
            }
        }
        for l in 0..W {
            bad[l] |= !(ww[l] > zero && finite(ww[l]) && finite(wb[l]));
            second.kbar[l] = -wb[l] / ww[l];
            second.offset.f[l] = second.kbar[l];
            second.offset.on[l] = true;
        }
    }
    for l in 0..W {
        apply[l] = active[l] && !bad[l];
    }

    // Last sweep; edge 0 (new X_{n-1} to new X_0) comes at the end.
    let x0_old = [x[0], y[0]];
    let mut prev_old = [x[n - 1], y[n - 1]];
    let mut prev_new = x0_old;
    let mut acc = Acc {
        max_k: [zero; W],
        nan_k: [false; W],
        area: [zero; W],
        length: [zero; W],
        min_edge: [T::infinity(); W],
        max_edge: [zero; W],
        nan_e: [false; W],
    };
    // One node of the last sweep: node `j` with the old position `next` of node j+1
    // (node 0 first, as FIRST; node n-1 reads the old X_0).
    macro_rules! node {
        ($first:literal, $j:expr, $next:expr) => {{
            let next = $next;
            final_node::<T, W, $first, AP>(
                x,
                y,
                &mut r,
                &d0,
                &second,
                &apply,
                &next,
                &mut prev_old,
                &mut prev_new,
                &mut acc,
                $j,
            );
        }};
    }
    node!(true, 0, [x[1], y[1]]);
    for j in 1..n - 1 {
        node!(false, j, [x[j + 1], y[j + 1]]);
    }
    node!(false, n - 1, x0_old);
    let (mut len0, mut a0) = (r.len[0], r.a[0]);
    let half = T::of(0.5);
    let mut area = [zero; W];
    for l in 0..W {
        let (px, py, nx, ny) = (prev_new[0][l], prev_new[1][l], x[0][l], y[0][l]);
        let e = norm(nx - px, ny - py);
        len0[l] = e;
        a0[l] = T::one() / e;
        area[l] = (acc.area[l] + (px * ny - py * nx)) * half;
        acc.length[l] += e;
        // NaN-propagating extremes, as in kernels::update.
        let nan_e = acc.nan_e[l] || e.is_nan();
        let nan = T::nan();
        acc.min_edge[l] = if nan_e { nan } else { acc.min_edge[l].min(e) };
        acc.max_edge[l] = if nan_e { nan } else { acc.max_edge[l].max(e) };
        acc.max_k[l] = if acc.nan_k[l] { nan } else { acc.max_k[l] };
    }
    r.len[0] = len0;
    r.a[0] = a0;

    StepOut {
        failed: bad,
        area,
        length: acc.length,
        min_edge: acc.min_edge,
        max_edge: acc.max_edge,
        max_curvature: acc.max_k,
    }
}
