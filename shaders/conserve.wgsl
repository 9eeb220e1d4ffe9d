// conserve: the area-preserving correction (SPEC §7), played after `solve` for curves of
// the area-preserving flow V = -kappa + kbar. CPU port: src/kernels/conserve.rs (read it
// for the derivation). One invocation per curve.
//
// `solve` has left d_b = M^{-1} b in d and the factorisation of M in sinv (S_j^{-1}, a_j)
// and z (c_j). The second right-hand side, the weighted nodal normals w_j (recomputed
// here from x), goes through that factorisation (shared/algebra.wgsl
// `eliminate_factored`, `schur`, `back_substitute`): d_w = M^{-1} w in dw. Then
//   kbar = -(w . d_b) / (w . d_w),   d = d_b + kbar d_w,
// and kbar is written to CurveReal.offset, where `update` reads it as the curvature's
// offset. w . d_w = w^T M^{-1} w > 0 for the SPD M unless w = 0: a value that is not
// positive and finite fails the curve as a singular system (shared/fail.wgsl).
// Row 0 needs D_0, which `solve` does not store: it is assembled again from x, by the
// same function `assemble` used (shared/assembly.wgsl), so no `diag` binding is needed
// (the kernel binds eight storage buffers, the most a stage is guaranteed).
// Bindings (declared by src/kernels/wgsl.rs from `Kernel::bindings`): the batch
// (curves, curve_real, state), then the arguments of `kernels::conserve::conserve` (x,
// sinv, z, d, dw).

//!include shared/batch.wgsl
//!include shared/per_curve.wgsl
//!include shared/assembly.wgsl
//!include shared/algebra.wgsl
//!include shared/fail.wgsl

// w_j = R (h_j + h_{j+1}) / 2 of the node `here` between `prev` and `next` (port
// `kernels::assemble::nodal_normal`).
fn nodal_normal(prev: pos2, here: pos2, next: pos2) -> real2 {
    let h0 = pos_diff(prev, here);
    let h1 = pos_diff(here, next);
    let half = real(0.5);
    return real2(half * (h0.y + h1.y), -half * (h0.x + h1.x));
}

// One curve c that takes a step (the entry point is shared/per_curve.wgsl).
fn run(c: u32, cu: Curve) {
    let n = cu.nodes;
    // Node j of the curve is at o + j * s (the batch layout, kernels::layout).
    let o = cu.offset;
    let s = cu.stride;
    let cr = curve_real[c];

    // Forward sweep over nodes 1 .. n-1 through the stored factorisation: g_j in dw. The
    // positions of nodes j-1, j, j+1 are carried, one load per node.
    let x0 = x[o];
    let x_last = x[o + (n - 1u) * s];
    let x1 = x[o + s];
    var sw = sweep_start();
    var prev = x0;
    var here = x1;
    for (var j = 1u; j < n; j++) {
        let node = o + j * s;
        let next = x[o + next_node(j, n) * s];
        dw[node] = eliminate_factored(&sw, j, sinv[node], z[node], nodal_normal(prev, here, next));
        prev = here;
        here = next;
    }
    // Row 0: the 2x2 Schur complement, D_0 assembled again.
    let node0 = assemble_edges(pos_diff(x_last, x0), pos_diff(x0, x1), cr.tau);
    let sc = schur(sw, node0.diag, nodal_normal(x_last, x0, x1));
    if !sc.ok {
        fail(c);
        return;
    }
    let d0 = sc.d0;
    dw[o] = d0;
    // Back substitution, d_{j+1} and a_{j+1} carried from the node before.
    var d_next = real2(real(0.0));
    var a_next = real(0.0);
    for (var k = 1u; k < n; k++) {
        let j = n - k;
        let p = sinv[o + j * s];
        d_next = back_substitute(p, dw[o + j * s], z[o + j * s], d0, j < n - 1u, a_next, d_next);
        a_next = p.w;
        dw[o + j * s] = d_next;
    }

    // kbar from the two solutions, summed in node order as the port does.
    var wb = real(0.0);
    var ww = real(0.0);
    prev = x_last;
    here = x0;
    for (var j = 0u; j < n; j++) {
        let next = x[o + next_node(j, n) * s];
        let w = nodal_normal(prev, here, next);
        prev = here;
        here = next;
        let db = d[o + j * s];
        let dwj = dw[o + j * s];
        wb += w.x * db.x + w.y * db.y;
        ww += w.x * dwj.x + w.y * dwj.y;
    }
    if !(ww > real(0.0) && is_finite(ww) && is_finite(wb)) {
        fail(c);
        return;
    }
    let kbar = -wb / ww;
    for (var j = 0u; j < n; j++) {
        let db = d[o + j * s];
        let dwj = dw[o + j * s];
        d[o + j * s] = real2(db.x + kbar * dwj.x, db.y + kbar * dwj.y);
    }
    curve_real[c].offset = kbar;
}
