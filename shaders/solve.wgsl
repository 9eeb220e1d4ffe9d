// solve: the periodic block-tridiagonal solve of one curve. CPU port:
// src/kernels/solve.rs (read it for the derivation: bordering node 0, block LDL^T of
// nodes 1..J-1 with the forward sweep run for b' and the two coupling columns C at once,
// the 2x2 Schur complement of node 0 summed during that sweep, then one back
// substitution). The per-node algebra is in shared/algebra.wgsl.
//
// One invocation per curve. The CPU port reads back sinv[j-1] and d[j+1] from the
// scratch arrays; here the same values are carried in registers, which is the same
// arithmetic with fewer loads.
// Bindings (declared by src/kernels/wgsl.rs from `Kernel::bindings`): the batch
// (curves, state), then the arguments of `kernels::solve::solve` in order (diag, rhs,
// sinv, z, d).
// A failed solve freezes the curve (shared/pivot.wgsl); update then skips it.

//!include shared/batch.wgsl
//!include shared/per_curve.wgsl
//!include shared/algebra.wgsl
//!include shared/pivot.wgsl

// One curve c that takes a step (the entry point is shared/per_curve.wgsl).
fn run(c: u32, cu: Curve) {
    let n = cu.nodes;
    // Node j of the curve is at o + j * s (the batch layout, kernels::layout).
    let o = cu.offset;
    let s = cu.stride;
    let a0 = diag[o].w;

    // Forward sweep over nodes 1 .. n-1: g in d, c in z, the Schur sums in `sw`.
    var sw = sweep_start();
    for (var j = 1u; j < n; j++) {
        if !store_pivot(c, o + j * s, eliminate(&sw, j, n, diag[o + j * s], rhs[o + j * s], a0)) {
            return;
        }
    }

    // Row 0: the 2x2 Schur complement.
    let sc = schur(sw, diag[o], rhs[o]);
    if !sc.ok {
        fail(c);
        return;
    }
    let d0 = sc.d0;
    d[o] = d0;

    // Back substitution, d_{j+1} and a_{j+1} carried from the node before.
    var d_next = real2(real(0.0));
    var a_next = real(0.0);
    for (var k = 1u; k < n; k++) {
        let j = n - k;
        let p = sinv[o + j * s];
        d_next = back_substitute(p, d[o + j * s], z[o + j * s], d0, j < n - 1u, a_next, d_next);
        a_next = p.w;
        d[o + j * s] = d_next;
    }
}
