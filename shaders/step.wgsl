// step: one whole BGN step of one curve, the fusion of assemble, solve and update. CPU
// port: src/kernels/step.rs (read it for the structure). One invocation per curve.
// Built twice (src/kernels/wgsl.rs): `step` with the node entries of mean curvature flow
// (shared/flow_mcf.wgsl) and `step_forced` with the forcing term of V = -kappa + F
// (shared/flow_forced.wgsl, F = CurveReal.offset; port `kernels::step::step_forced`).
//
// Pass 1 (forward): assemble node j (shared/assembly.wgsl) and eliminate it
// (shared/algebra.wgsl `eliminate`), keeping only the Schur sums of node 0: d_0.
// Pass 2 (forward again, d_0 known): the same elimination with the coupling to node 0
// on the right-hand side (`chain_eliminate`); it stores sinv = (S_j^{-1}, a_j) and
// g'_j = g_j + c_j d_0 (in d), 6 reals per node instead of the 10 (with c_j) that one
// pass would keep for the back substitution.
// Backward sweep: d_j = S_j^{-1} (g'_j + a_{j+1} d_{j+1}), then the curvature on the old
// polygon, X_j += d_j and the new edge j+1 in the diagnostics (shared/record.wgsl);
// node 0 and edge 1 last; then the status rules.
// Per node that is 2 + 2 position loads in the forward passes, 6 stores, 6 + 2 loads and
// 2 stores in the backward sweep: 20 storage accesses (the one-pass form made 26), for a
// second assembly and elimination, which a memory-bound device has the time for.
// Bindings (declared by src/kernels/wgsl.rs from `Kernel::bindings`): the batch
// (curves, curve_real, state, diagnostics), then the arguments of `kernels::step::step`
// in order (x, sinv, d), read and written through shared/nodes.wgsl (storage buffers, or
// storage textures on software adapters).
// Positions are `pos2` as the variant stores them (shared/position.wgsl: floats in `real`
// or f64, or fixed point): differences are formed exactly or in `pos` and then rounded to
// `real`; area and length are summed as the positions are stored.

//!include shared/batch.wgsl
//!include shared/per_curve.wgsl
//!include shared/assembly.wgsl
//!include shared/flow.wgsl
//!include shared/algebra.wgsl
//!include shared/fail.wgsl
//!include shared/record.wgsl
//!include shared/nodes.wgsl

// One curve c that takes a step (the entry point is shared/per_curve.wgsl).
fn run(c: u32, cu: Curve) {
    let n = cu.nodes;
    // Node j of the curve is at o + j * s (the batch layout, kernels::layout).
    let o = cu.offset;
    let s = cu.stride;
    let cr = curve_real[c];
    let tau = cr.tau;

    let x0_old = load_x(o);
    let x_last_old = load_x(o + (n - 1u) * s);
    let x1_old = load_x(o + s);
    let f = cr.offset;
    let node0 = node_entries(pos_diff(x_last_old, x0_old), pos_diff(x0_old, x1_old), tau, f);
    let a0 = node0.diag.w;

    // Pass 1: the Schur sums of node 0, nothing stored.
    var sw = sweep_start();
    var prev = x0_old;
    var here = x1_old;
    for (var j = 1u; j < n; j++) {
        let next = load_x(o + next_node(j, n) * s);
        let nd = node_entries(pos_diff(prev, here), pos_diff(here, next), tau, f);
        prev = here;
        here = next;
        if !eliminate(&sw, j, n, nd.diag, nd.rhs, a0).ok {
            fail(c);
            return;
        }
    }
    let sc = schur(sw, node0.diag, node0.rhs);
    if !sc.ok {
        fail(c);
        return;
    }
    let d0 = sc.d0;

    // Pass 2: the elimination again with d_0 on the right-hand side; sinv and g' stored.
    var ch = chain_start();
    prev = x0_old;
    here = x1_old;
    for (var j = 1u; j < n; j++) {
        let next = load_x(o + next_node(j, n) * s);
        let nd = node_entries(pos_diff(prev, here), pos_diff(here, next), tau, f);
        prev = here;
        here = next;
        let lk = chain_eliminate(&ch, j, n, nd.diag, nd.rhs, a0, d0);
        if !lk.ok {
            fail(c);
            return;
        }
        store_sinv(o + j * s, lk.sinv);
        store_d(o + j * s, lk.g);
    }

    // Backward sweep; carried from node j+1: old position, old length of edge j+1, new
    // position, increment and a_{j+1}.
    var old_next = x0_old;
    var len_next = edge_length(x_last_old, x0_old);
    let x0_new = pos_add(x0_old, d0);
    var new_next = x0_new;
    var d_next = real2(real(0.0));
    var a_next = real(0.0);
    var acc = measure_start(diagnostics[c].length);
    // Old X_j, read as X_{j-1} in the iteration before (the CPU port reads x[j]).
    var here_carry = x_last_old;
    for (var k = 1u; k < n; k++) {
        let j = n - k;
        let p = load_sinv(o + j * s);
        let dj = chain_back_substitute(p, load_d(o + j * s), j < n - 1u, a_next, d_next);
        let here_old = here_carry;
        let prev_old = load_x(o + (j - 1u) * s);
        here_carry = prev_old;
        let len_here = edge_length(prev_old, here_old);
        let new_here = pos_add(here_old, dj);
        add_curvature_offset(&acc, prev_old, old_next, len_here, len_next, dj, tau, f);
        add_edge(&acc, x0_new, new_here, new_next);
        store_x(o + j * s, new_here);
        old_next = here_old;
        len_next = len_here;
        new_next = new_here;
        d_next = dj;
        a_next = p.w;
    }
    let len0 = edge_length(x_last_old, x0_old);
    add_curvature_offset(&acc, x_last_old, old_next, len0, len_next, d0, tau, f);
    add_edge(&acc, x0_new, x0_new, new_next);
    store_x(o, x0_new);
    store_d(o, d0);
    finish(c, cu, cr, acc);
}
