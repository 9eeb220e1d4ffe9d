// assemble: the per-node entries of the BGN system (SPEC §2). CPU port:
// src/kernels/assemble.rs. One invocation per node; the formulas are in
// shared/assembly.wgsl (diag[j] = (D_j, a_j), rhs[j] = t_{j+1} - t_j).
// Built twice (src/kernels/wgsl.rs): `assemble` (mean curvature flow, shared/flow_mcf.wgsl)
// and `assemble_forced` (rhs[j] + F w_j, shared/flow_forced.wgsl; port
// `kernels::assemble::assemble_forced`).
//
// `real`, `real2`, `real4`, `pos2`, the structs and the status codes come from the
// preamble that src/kernels/wgsl.rs appends (f32 or f64 from this one source).
// Bindings (declared by src/kernels/wgsl.rs from `Kernel::bindings`): the batch
// (curves, curve_real, state, node_curve), then the arguments of
// `kernels::assemble::assemble` in order (x, diag, rhs).

//!include shared/batch.wgsl
//!include shared/assembly.wgsl
//!include shared/flow.wgsl

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let node = invocation(gid, nwg);
    if node >= arrayLength(&node_curve) {
        return;
    }
    let c = node_curve[node];
    let cu = curves[c];
    if !takes_step(cu, state[c]) {
        return;
    }
    let n = cu.nodes;
    // Node j of the curve is at offset + j * stride (the batch layout, kernels::layout).
    let j = (node - cu.offset) / cu.stride;
    let here = x[node];
    // Edges h_j = X_j - X_{j-1} and h_{j+1} = X_{j+1} - X_j.
    let h0 = pos_diff(x[cu.offset + prev_node(j, n) * cu.stride], here);
    let h1 = pos_diff(here, x[cu.offset + next_node(j, n) * cu.stride]);
    let cr = curve_real[c];
    let nd = node_entries(h0, h1, cr.tau, cr.offset);
    diag[node] = nd.diag;
    rhs[node] = nd.rhs;
}
