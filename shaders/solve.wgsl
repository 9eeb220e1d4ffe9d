// solve: the periodic block-tridiagonal solve of one curve. CPU port: src/cpu/solve.rs
// (read it for the derivation: bordering node 0, block LDL^T of nodes 1..J-1 with the
// forward sweep run for b' and the two coupling columns C at once, the 2x2 Schur
// complement of node 0 summed during that sweep, then one back substitution).
//
// One invocation per curve. The CPU port reads back sinv[j-1] and d[j+1] from the
// scratch arrays; here the same values are carried in registers, which is the same
// arithmetic with fewer loads.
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

    // Forward sweep over nodes 1 .. n-1: g in d, c in z, and the Schur sums
    // m = sum c^T S^{-1} c (xx, xy, yy) and q = sum c^T S^{-1} g.
    var m = vec3<real>(zero);
    var q = real2(zero);
    var p_prev = real4(zero);
    var pg = real2(zero);
    var pc = real4(zero);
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
            g = real2(g.x + aj * pg.x, g.y + aj * pg.y);
            cz += aj * pc;
        }
        // inverse_spd: the pivot must be SPD and finite.
        let det = s.x * s.z - s.y * s.y;
        if !(det > zero && s.x > zero && is_finite(det)) {
            fail(c);
            return;
        }
        let r = real(1.0) / det;
        p_prev = real4(s.z * r, -s.y * r, s.x * r, zero);
        sinv[o + j] = p_prev;
        d[o + j] = g;
        z[o + j] = cz;
        pg = sym_mul(p_prev, g);
        pc = sym_mul_mat(p_prev, cz);
        m.x += cz.x * pc.x + cz.z * pc.z;
        m.y += cz.x * pc.y + cz.z * pc.w;
        m.z += cz.y * pc.y + cz.w * pc.w;
        q.x += pc.x * g.x + pc.z * g.y;
        q.y += pc.y * g.x + pc.w * g.y;
    }

    // Row 0: the 2x2 Schur complement.
    let d0diag = diag[o];
    let s = d0diag.xyz - m;
    let b0 = rhs[o];
    let rr = real2(b0.x + q.x, b0.y + q.y);
    let det = s.x * s.z - s.y * s.y;
    let tr = s.x + s.z;
    let bound = singular_factor_eps() * tr * tr;
    if !(det > bound && is_finite(det)) {
        fail(c);
        return;
    }
    let d0 = real2((s.z * rr.x - s.y * rr.y) / det, (s.x * rr.y - s.y * rr.x) / det);
    d[o] = d0;

    // Back substitution: d_j = S_j^{-1} (g_j + c_j d_0 + a_{j+1} d_{j+1}).
    var d_next = real2(zero);
    for (var k = 1u; k < n; k++) {
        let j = n - k;
        let p = sinv[o + j];
        let g = d[o + j];
        let cz = z[o + j];
        var u = real2(g.x + cz.x * d0.x + cz.y * d0.y, g.y + cz.z * d0.x + cz.w * d0.y);
        if j < n - 1u {
            let an = diag[o + j + 1u].w;
            u = real2(u.x + an * d_next.x, u.y + an * d_next.y);
        }
        d_next = sym_mul(p, u);
        d[o + j] = d_next;
    }
}
