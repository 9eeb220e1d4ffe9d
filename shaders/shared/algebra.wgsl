// algebra: the 2x2 (symmetric) block algebra of the periodic block-tridiagonal solve,
// port `kernels::solve` (read it for the derivation). Symmetric S = (xx, xy, yy) is
// stored in .xyz, a row-major Z = (xx, xy, yx, yy) in a real4.

// S v for symmetric S.
fn sym_mul(s: real4, v: real2) -> real2 {
    return real2(s.x * v.x + s.y * v.y, s.y * v.x + s.z * v.y);
}

// S Z for symmetric S and a row-major Z.
fn sym_mul_mat(s: real4, m: real4) -> real4 {
    return real4(
        s.x * m.x + s.y * m.z,
        s.x * m.y + s.y * m.w,
        s.y * m.x + s.z * m.z,
        s.y * m.y + s.z * m.w,
    );
}

// The pivot of node j, S_j = D_j - a_j^2 S_{j-1}^{-1} (D_j at node 1), inverted as
// (S_j^{-1}, a_j): shared by `eliminate` and `chain_eliminate`, so the two passes of the
// fused step form the very same S_j (port `kernels::solve::pivot_inverse`); ok is false
// where S_j is not SPD and finite.
struct Inverse {
    ok: bool,
    p: real4,
}

fn pivot_inverse(dj: real4, j: u32, p_prev: real4) -> Inverse {
    let zero = real(0.0);
    let aj = dj.w;
    var s = dj.xyz;
    if j > 1u {
        s -= aj * aj * p_prev.xyz;
    }
    let det = s.x * s.z - s.y * s.y;
    if !(det > zero && s.x > zero && is_finite(det)) {
        return Inverse(false, real4(zero));
    }
    let r = real(1.0) / det;
    return Inverse(true, real4(s.z * r, -s.y * r, s.x * r, aj));
}

// The running state of the forward sweep over nodes 1 .. n-1: the Schur sums
// m = sum c^T S^{-1} c (xx, xy, yy) and q = sum c^T S^{-1} g, and of node j-1 its
// (S^{-1}, a), S^{-1} g and S^{-1} c.
struct Sweep {
    m: vec3<real>,
    q: real2,
    p_prev: real4,
    pg: real2,
    pc: real4,
}

fn sweep_start() -> Sweep {
    let zero = real(0.0);
    return Sweep(vec3<real>(zero), real2(zero), real4(zero), real2(zero), real4(zero));
}

// What the forward sweep stores of node j: sinv = (S_j^{-1}, a_j), g_j (kept in d) and
// c_j (in z); ok is false where the pivot is not SPD and finite.
struct Pivot {
    ok: bool,
    sinv: real4,
    g: real2,
    cz: real4,
}

// Eliminates node j (1 <= j < n) with the entries `dj` (diag, a_j in .w) and `bj` (rhs);
// a0 = a_0 couples node n-1 to node 0.
fn eliminate(sw: ptr<function, Sweep>, j: u32, n: u32, dj: real4, bj: real2, a0: real) -> Pivot {
    let zero = real(0.0);
    let aj = dj.w;
    var g = bj;
    // Right-hand side columns of the coupling to node 0.
    var cz = real4(zero);
    if j == 1u {
        cz.x += aj;
        cz.w += aj;
    }
    if j == n - 1u {
        cz.x += a0;
        cz.w += a0;
    }
    if j > 1u {
        g = real2(g.x + aj * (*sw).pg.x, g.y + aj * (*sw).pg.y);
        cz += aj * (*sw).pc;
    }
    let inv = pivot_inverse(dj, j, (*sw).p_prev);
    if !inv.ok {
        return Pivot(false, real4(zero), g, cz);
    }
    absorb(sw, inv.p, g, cz);
    return Pivot(true, inv.p, g, cz);
}

// Takes node j's p = (S_j^{-1}, a_j), g_j and c_j into the running sums (port
// `kernels::solve::Sweep::absorb`).
fn absorb(sw: ptr<function, Sweep>, p: real4, g: real2, cz: real4) {
    (*sw).p_prev = p;
    let pg = sym_mul(p, g);
    let pc = sym_mul_mat(p, cz);
    (*sw).pg = pg;
    (*sw).pc = pc;
    (*sw).m.x += cz.x * pc.x + cz.z * pc.z;
    (*sw).m.y += cz.x * pc.y + cz.z * pc.w;
    (*sw).m.z += cz.y * pc.y + cz.w * pc.w;
    (*sw).q.x += pc.x * g.x + pc.z * g.y;
    (*sw).q.y += pc.y * g.x + pc.w * g.y;
}

// Node j of the forward sweep for another right-hand side bj through the factorisation
// `eliminate` stored (p = sinv[j] = (S_j^{-1}, a_j), cz = z[j] = c_j, which do not depend
// on the right-hand side): the same operations, without forming or inverting S_j. Returns
// g_j. Port `kernels::solve::Sweep::eliminate_factored` (the area-preserving flow's second
// right-hand side, shaders/conserve.wgsl).
fn eliminate_factored(sw: ptr<function, Sweep>, j: u32, p: real4, cz: real4, bj: real2) -> real2 {
    let aj = p.w;
    var g = bj;
    if j > 1u {
        g = real2(g.x + aj * (*sw).pg.x, g.y + aj * (*sw).pg.y);
    }
    absorb(sw, p, g, cz);
    return g;
}

// d_0 from the 2x2 Schur complement of node 0 (entries d0diag, b0); ok is false where it
// is singular to working precision (SINGULAR_FACTOR).
struct Schur {
    ok: bool,
    d0: real2,
}

fn schur(sw: Sweep, d0diag: real4, b0: real2) -> Schur {
    let s = d0diag.xyz - sw.m;
    let rr = real2(b0.x + sw.q.x, b0.y + sw.q.y);
    let det = s.x * s.z - s.y * s.y;
    let tr = s.x + s.z;
    let bound = singular_factor_eps() * tr * tr;
    if !(det > bound && is_finite(det)) {
        return Schur(false, real2(real(0.0)));
    }
    return Schur(true, real2((s.z * rr.x - s.y * rr.y) / det, (s.x * rr.y - s.y * rr.x) / det));
}

// Back substitution of node j: d_j = S_j^{-1} (g_j + c_j d_0 + a_{j+1} d_{j+1}), the last
// term only below node n-1 (`coupled`).
fn back_substitute(p: real4, g: real2, cz: real4, d0: real2, coupled: bool, a_next: real, d_next: real2) -> real2 {
    var u = real2(g.x + cz.x * d0.x + cz.y * d0.y, g.y + cz.z * d0.x + cz.w * d0.y);
    if coupled {
        u = real2(u.x + a_next * d_next.x, u.y + a_next * d_next.y);
    }
    return sym_mul(p, u);
}

// The forward sweep again with d_0 known (the second pass of the fused `step`): the
// coupling to node 0 is then a known right-hand side (a_1 d_0 at node 1, a_0 d_0 at node
// n-1), so only S_j^{-1} and the right-hand side g'_j = g_j + c_j d_0 are kept. Port
// `kernels::solve::Chain`.
struct Chain {
    p_prev: real4,
    pg: real2,
}

fn chain_start() -> Chain {
    let zero = real(0.0);
    return Chain(real4(zero), real2(zero));
}

// What the second pass keeps of node j: sinv = (S_j^{-1}, a_j) and g'_j; ok is false
// where the pivot is not SPD and finite.
struct Link {
    ok: bool,
    sinv: real4,
    g: real2,
}

fn chain_eliminate(ch: ptr<function, Chain>, j: u32, n: u32, dj: real4, bj: real2, a0: real, d0: real2) -> Link {
    let zero = real(0.0);
    let aj = dj.w;
    var g = bj;
    if j == 1u {
        g = real2(g.x + aj * d0.x, g.y + aj * d0.y);
    }
    if j == n - 1u {
        g = real2(g.x + a0 * d0.x, g.y + a0 * d0.y);
    }
    if j > 1u {
        g = real2(g.x + aj * (*ch).pg.x, g.y + aj * (*ch).pg.y);
    }
    let inv = pivot_inverse(dj, j, (*ch).p_prev);
    if !inv.ok {
        return Link(false, real4(zero), g);
    }
    let p = inv.p;
    (*ch).p_prev = p;
    (*ch).pg = sym_mul(p, g);
    return Link(true, p, g);
}

// Back substitution of node j after the second pass: d_j = S_j^{-1} (g'_j + a_{j+1}
// d_{j+1}), the last term only below node n-1 (`coupled`).
fn chain_back_substitute(p: real4, g: real2, coupled: bool, a_next: real, d_next: real2) -> real2 {
    var u = g;
    if coupled {
        u = real2(u.x + a_next * d_next.x, u.y + a_next * d_next.y);
    }
    return sym_mul(p, u);
}
