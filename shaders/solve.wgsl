// solve: the periodic block-tridiagonal solve of one curve. CPU port: src/cpu/solve.rs
// (read it for the derivation: bordering node 0, block Thomas on nodes 1..J-1 for y and
// the two coupling columns Z, then the 2x2 Schur complement of node 0).
//
// One invocation per curve. The CPU port reads back sinv[j-1], d[j-1], z[j-1] (forward)
// and d[j+1], z[j+1] (backward) from the scratch arrays; here the same values are carried
// in registers, which is the same arithmetic with fewer loads.
// Bindings: the batch (0-1), then the arguments of `cpu::solve::solve` in order.
// A failed solve freezes the curve as in `CurveState::fail_solve`: status Singular at
// step + 1, positions untouched (update skips the curve).

@group(0) @binding(0) var<storage, read> curves: array<Curve>;
@group(0) @binding(1) var<storage, read_write> state: array<State>;
@group(0) @binding(2) var<storage, read> diag: array<real4>;
@group(0) @binding(3) var<storage, read> rhs: array<real2>;
@group(0) @binding(4) var<storage, read_write> sinv: array<real4>;
@group(0) @binding(5) var<storage, read_write> z: array<real4>;
@group(0) @binding(6) var<storage, read_write> d: array<real2>;

// S v for symmetric S = (xx, xy, yy).
fn sym_mul(s: real4, v: real2) -> real2 {
    return real2(s.x * v.x + s.y * v.y, s.y * v.x + s.z * v.y);
}

// S Z for symmetric S and a row-major 2x2 Z = (xx, xy, yx, yy).
fn sym_mul_mat(s: real4, m: real4) -> real4 {
    return real4(
        s.x * m.x + s.y * m.z,
        s.x * m.y + s.y * m.w,
        s.y * m.x + s.z * m.z,
        s.y * m.y + s.z * m.w,
    );
}

fn fail(c: u32) {
    state[c].status = STATUS_SINGULAR;
    state[c].status_step = state[c].step + 1u;
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let c = gid.x + gid.y * nwg.x * WORKGROUP_SIZE;
    if c >= arrayLength(&curves) {
        return;
    }
    let cu = curves[c];
    let st = state[c];
    if st.status != STATUS_RUNNING || st.step >= cu.stop {
        return;
    }
    let n = cu.nodes;
    let o = cu.offset;
    let zero = real(0.0);
    let a0 = diag[o].w;
    let a1 = diag[o + 1u].w;

    // Forward sweep over nodes 1 .. n-1; y is accumulated in d, Z in z.
    var p_prev = real4(zero);
    var g_prev = real2(zero);
    var z_prev = real4(zero);
    for (var j = 1u; j < n; j++) {
        let dj = diag[o + j];
        var s = dj.xyz;
        var g = rhs[o + j];
        // Right-hand side columns of the coupling to node 0.
        var cz = real4(zero);
        if j == 1u {
            cz.x += a1;
            cz.w += a1;
        }
        if j == n - 1u {
            cz.x += a0;
            cz.w += a0;
        }
        if j > 1u {
            let aj = dj.w;
            s -= aj * aj * p_prev.xyz;
            let pg = sym_mul(p_prev, g_prev);
            g = real2(g.x + aj * pg.x, g.y + aj * pg.y);
            cz += aj * sym_mul_mat(p_prev, z_prev);
        }
        // inverse_spd: the pivot must be SPD and finite.
        let det = s.x * s.z - s.y * s.y;
        if !(det > zero && s.x > zero && is_finite(det)) {
            fail(c);
            return;
        }
        let r = real(1.0) / det;
        p_prev = real4(s.z * r, -s.y * r, s.x * r, zero);
        g_prev = g;
        z_prev = cz;
        sinv[o + j] = p_prev;
        d[o + j] = g;
        z[o + j] = cz;
    }

    // Back substitution: x_{n-1} = S^{-1} g_{n-1}, x_j = S_j^{-1} (g_j + a_{j+1} x_{j+1}).
    var d_next = real2(zero);
    var z_next = real4(zero);
    for (var k = 1u; k < n; k++) {
        let j = n - k;
        let p = sinv[o + j];
        var g = d[o + j];
        var cz = z[o + j];
        if j < n - 1u {
            let an = diag[o + j + 1u].w;
            g = real2(g.x + an * d_next.x, g.y + an * d_next.y);
            cz += an * z_next;
        }
        d_next = sym_mul(p, g);
        z_next = sym_mul_mat(p, cz);
        d[o + j] = d_next;
        z[o + j] = z_next;
    }

    // Row 0: the 2x2 Schur complement.
    let d0diag = diag[o];
    let z1 = z[o + 1u];
    let zl = z[o + n - 1u];
    let y1 = d[o + 1u];
    let yl = d[o + n - 1u];
    let s = real4(
        d0diag.x - a1 * z1.x - a0 * zl.x,
        d0diag.y - a1 * z1.y - a0 * zl.y,
        d0diag.y - a1 * z1.z - a0 * zl.z,
        d0diag.z - a1 * z1.w - a0 * zl.w,
    );
    let b0 = rhs[o];
    let rr = real2(b0.x + a1 * y1.x + a0 * yl.x, b0.y + a1 * y1.y + a0 * yl.y);
    let det = s.x * s.w - s.y * s.z;
    let tr = s.x + s.w;
    let bound = singular_factor_eps() * tr * tr;
    if !(det > bound && is_finite(det)) {
        fail(c);
        return;
    }
    let d0 = real2((s.w * rr.x - s.y * rr.y) / det, (s.x * rr.y - s.z * rr.x) / det);
    d[o] = d0;
    for (var j = 1u; j < n; j++) {
        let zj = z[o + j];
        let dj = d[o + j];
        d[o + j] = real2(dj.x + zj.x * d0.x + zj.y * d0.y, dj.y + zj.z * d0.x + zj.w * d0.y);
    }
}
