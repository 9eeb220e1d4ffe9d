// update: apply the increment, recover the curvature, measure the new polygon and decide
// the curve's status. CPU port: src/kernels/update.rs (`update`), with
// `model::record::{measure, classify}` and `CurveState::record`.
//
// One invocation per curve: kappa_j = offset - (d_j . w_j) / (tau l_j) on the old polygon
// (SPEC §2, §7; offset = CurveReal.offset: 0 for mean curvature flow, F for the forced
// flow, kbar for the area-preserving flow, written by `conserve`), X_j += d_j, then area, length and extreme edge lengths (SPEC §3), then the
// status checks; the formulas are in shared/record.wgsl.
// Bindings (declared by src/kernels/wgsl.rs from `Kernel::bindings`): the batch
// (curves, curve_real, state, diagnostics), then the arguments of
// `kernels::update::update` (x, d).

//!include shared/batch.wgsl
//!include shared/per_curve.wgsl
//!include shared/record.wgsl

// One curve c that takes a step (the entry point is shared/per_curve.wgsl).
fn run(c: u32, cu: Curve) {
    let n = cu.nodes;
    // Node j of the curve is at o + j * s (the batch layout, kernels::layout).
    let o = cu.offset;
    let s = cu.stride;
    let cr = curve_real[c];

    var acc = measure_start(diagnostics[c].length);
    for (var j = 0u; j < n; j++) {
        let prev = x[o + prev_node(j, n) * s];
        let next = x[o + next_node(j, n) * s];
        let here = x[o + j * s];
        let len_here = edge_length(prev, here);
        let len_next = edge_length(here, next);
        add_curvature_offset(&acc, prev, next, len_here, len_next, d[o + j * s], cr.tau, cr.offset);
    }
    for (var j = 0u; j < n; j++) {
        x[o + j * s] = pos_add(x[o + j * s], d[o + j * s]);
    }
    let x0 = x[o];
    for (var j = 0u; j < n; j++) {
        add_edge(&acc, x0, x[o + prev_node(j, n) * s], x[o + j * s]);
    }
    finish(c, cu, cr, acc);
}
