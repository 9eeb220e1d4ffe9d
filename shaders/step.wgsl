// step: one whole BGN step of one curve in two sweeps, the fusion of assemble, solve and
// update. CPU port: src/cpu/step.rs (read it for the structure). One invocation per curve.
//
// Forward sweep: assemble node j (the formulas of assemble.wgsl) and eliminate it (the
// forward sweep of solve.wgsl with the Schur sums of node 0). Node 0: d_0. Backward
// sweep: back substitution, then as in update.wgsl the curvature on the old polygon,
// X_j += d_j and the new edge j+1 in the diagnostics; node 0 and edge 1 last; then the
// status rules of update.wgsl. Only the forward scratch goes through memory:
// sinv = (S_j^{-1}, a_j), z = c_j, g_j in d.
// Bindings: the batch (0-3), then the arguments of `cpu::step::step` in order.
// Positions are `pos` (= real, or f64 in the "f32, f64 positions" variant); every
// difference of positions is formed in `pos` and then rounded to `real`.

@group(0) @binding(0) var<storage, read> curves: array<Curve>;
@group(0) @binding(1) var<storage, read> curve_real: array<CurveReal>;
@group(0) @binding(2) var<storage, read_write> state: array<State>;
@group(0) @binding(3) var<storage, read_write> diagnostics: array<Diagnostics>;
@group(0) @binding(4) var<storage, read_write> x: array<pos2>;
@group(0) @binding(5) var<storage, read_write> sinv: array<real4>;
@group(0) @binding(6) var<storage, read_write> z: array<real4>;
@group(0) @binding(7) var<storage, read_write> d: array<real2>;

// b - a of two positions, formed in `pos` and rounded to `real` (exact when pos = real).
fn diff(a: pos2, b: pos2) -> real2 {
    return real2(b - a);
}

fn edge_length(a: pos2, b: pos2) -> real {
    let e = diff(a, b);
    return sqrt(e.x * e.x + e.y * e.y);
}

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

// cpu::assemble::assemble_edges: the node between edges h0 = h_j and h1 = h_{j+1}
// (the formulas of shaders/assemble.wgsl).
struct Node {
    diag: real4,
    rhs: real2,
}

fn assemble_edges(h0: real2, h1: real2, tau: real) -> Node {
    let len0 = sqrt(h0.x * h0.x + h0.y * h0.y);
    let len1 = sqrt(h1.x * h1.x + h1.y * h1.y);
    let a0 = real(1.0) / len0;
    let a1 = real(1.0) / len1;
    let half = real(0.5);
    let w = real2(half * (h0.y + h1.y), -half * (h0.x + h1.x));
    let l = half * (len0 + len1);
    let m = real(1.0) / (tau * l);
    return Node(
        real4(m * w.x * w.x + a0 + a1, m * w.x * w.y, m * w.y * w.y + a0 + a1, a0),
        real2(h1.x * a1 - h0.x * a0, h1.y * a1 - h0.y * a0),
    );
}

fn fail(c: u32) {
    state[c].status = STATUS_SINGULAR;
    state[c].status_step = state[c].step + 1u;
}

// The running diagnostics of the backward sweep.
struct Measure {
    max_curvature: real,
    area: real,
    length: real,
    min_edge: real,
    max_edge: real,
}

// kappa of one node (old neighbours prev, next) and the new edge from it to the next
// node.
fn measure_node(
    acc: ptr<function, Measure>, prev: pos2, next: pos2, len_here: real,
    len_next: real, dj: real2, new_here: pos2, new_next: pos2, tau: real,
) {
    let half = real(0.5);
    let wn = diff(prev, next);
    let w = real2(half * wn.y, -half * wn.x);
    let l = half * (len_here + len_next);
    let kappa = -(dj.x * w.x + dj.y * w.y) / (tau * l);
    // NaN-propagating maximum, so that a broken step is visible.
    if abs(kappa) > (*acc).max_curvature || is_nan(kappa) {
        (*acc).max_curvature = abs(kappa);
    }
    (*acc).area += real(new_here.x * new_next.y - new_here.y * new_next.x);
    let e = edge_length(new_here, new_next);
    (*acc).length += e;
    if e < (*acc).min_edge || is_nan(e) {
        (*acc).min_edge = e;
    }
    if e > (*acc).max_edge || is_nan(e) {
        (*acc).max_edge = e;
    }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let c = gid.x + gid.y * nwg.x * WORKGROUP_SIZE;
    if c >= arrayLength(&curves) {
        return;
    }
    let cu = curves[c];
    var st = state[c];
    if st.status != STATUS_RUNNING || st.step >= cu.stop {
        return;
    }
    let n = cu.nodes;
    let o = cu.offset;
    let cr = curve_real[c];
    let tau = cr.tau;
    let zero = real(0.0);
    let half = real(0.5);

    let x0_old = x[o];
    let x_last_old = x[o + n - 1u];
    let node0 = assemble_edges(diff(x_last_old, x0_old), diff(x0_old, x[o + 1u]), tau);
    let a0 = node0.diag.w;

    // Forward sweep: assemble and eliminate node j; g in d, c in z, Schur sums m, q.
    var m = vec3<real>(zero);
    var q = real2(zero);
    var p_prev = real4(zero);
    var pg = real2(zero);
    var pc = real4(zero);
    var prev = x0_old;
    var here = x[o + 1u];
    for (var j = 1u; j < n; j++) {
        let next = x[o + select(j + 1u, 0u, j + 1u == n)];
        let nd = assemble_edges(diff(prev, here), diff(here, next), tau);
        prev = here;
        here = next;
        let aj = nd.diag.w;
        var s = nd.diag.xyz;
        var g = nd.rhs;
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
        p_prev = real4(s.z * r, -s.y * r, s.x * r, aj);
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

    // Node 0: the 2x2 Schur complement.
    let s = node0.diag.xyz - m;
    let rr = real2(node0.rhs.x + q.x, node0.rhs.y + q.y);
    let det = s.x * s.z - s.y * s.y;
    let tr = s.x + s.z;
    let bound = singular_factor_eps() * tr * tr;
    if !(det > bound && is_finite(det)) {
        fail(c);
        return;
    }
    let d0 = real2((s.z * rr.x - s.y * rr.y) / det, (s.x * rr.y - s.y * rr.x) / det);

    // Backward sweep; carried from node j+1: old position, old length of edge j+1, new
    // position, increment and a_{j+1}.
    var old_next = x0_old;
    var len_next = edge_length(x_last_old, x0_old);
    let x0_new = x0_old + pos2(d0);
    var new_next = x0_new;
    var d_next = real2(zero);
    var a_next = zero;
    var acc = Measure(zero, zero, zero, real_infinity(), zero);
    // Old X_j, read as X_{j-1} in the iteration before (the CPU port reads x[j]).
    var here_carry = x_last_old;
    for (var k = 1u; k < n; k++) {
        let j = n - k;
        let p = sinv[o + j];
        let g = d[o + j];
        let cz = z[o + j];
        var u = real2(g.x + cz.x * d0.x + cz.y * d0.y, g.y + cz.z * d0.x + cz.w * d0.y);
        if j < n - 1u {
            u = real2(u.x + a_next * d_next.x, u.y + a_next * d_next.y);
        }
        let dj = sym_mul(p, u);
        let here_old = here_carry;
        let prev_old = x[o + j - 1u];
        here_carry = prev_old;
        let len_here = edge_length(prev_old, here_old);
        let new_here = here_old + pos2(dj);
        measure_node(&acc, prev_old, old_next, len_here, len_next, dj, new_here, new_next, tau);
        x[o + j] = new_here;
        old_next = here_old;
        len_next = len_here;
        new_next = new_here;
        d_next = dj;
        a_next = p.w;
    }
    let len0 = edge_length(x_last_old, x0_old);
    measure_node(&acc, x_last_old, old_next, len0, len_next, d0, x0_new, new_next, tau);
    x[o] = x0_new;
    d[o] = d0;
    let area = acc.area * half;

    // CurveState::record and classify, as in update.wgsl.
    st.step += 1u;
    var dg = diagnostics[c];
    dg.area = area;
    dg.length = acc.length;
    dg.min_edge = acc.min_edge;
    dg.max_edge = acc.max_edge;
    dg.max_curvature = acc.max_curvature;
    let ratio = acc.max_edge / acc.min_edge;
    if ratio > dg.max_mesh_ratio {
        dg.max_mesh_ratio = ratio;
    }
    diagnostics[c] = dg;
    let finite = is_finite(area) && is_finite(acc.length) && is_finite(acc.min_edge)
        && is_finite(acc.max_edge) && is_finite(acc.max_curvature);
    var status = STATUS_RUNNING;
    if !finite {
        status = STATUS_NON_FINITE;
    } else if area < cr.extinct_below {
        status = STATUS_EXTINCT;
    } else if acc.min_edge < cr.min_edge_fraction * (acc.length / real(n)) {
        status = STATUS_EDGE_COLLAPSE;
    } else if st.step >= cu.steps {
        status = STATUS_DONE;
    }
    if status != STATUS_RUNNING {
        st.status = status;
        st.status_step = st.step;
    }
    state[c] = st;
}
