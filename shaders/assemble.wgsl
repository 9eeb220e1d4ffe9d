// assemble: the per-node entries of the BGN system (SPEC §2). CPU port: src/cpu/assemble.rs.
//
// One invocation per node. For node j of curve c (edge j joins X_{j-1} to X_j):
//   diag[j] = (D_xx, D_xy, D_yy, a_j),  D_j = w_j w_j^T / (tau l_j) + (a_j + a_{j+1}) I,
//   rhs[j]  = t_{j+1} - t_j,
// with a_j = 1/|h_j|, w_j = R(h_j + h_{j+1})/2, l_j = (|h_j| + |h_{j+1}|)/2.
//
// `real`, `real2`, `real4`, the structs and the status codes come from the preamble that
// src/gpu/shaders.rs appends to this file (f32 or f64 from this one source).
// Bindings: the batch (0-3), then the arguments of `cpu::assemble::assemble` in order.

@group(0) @binding(0) var<storage, read> curves: array<Curve>;
@group(0) @binding(1) var<storage, read> curve_real: array<CurveReal>;
@group(0) @binding(2) var<storage, read> state: array<State>;
@group(0) @binding(3) var<storage, read> node_curve: array<u32>;
@group(0) @binding(4) var<storage, read> x: array<real2>;
@group(0) @binding(5) var<storage, read_write> diag: array<real4>;
@group(0) @binding(6) var<storage, read_write> rhs: array<real2>;

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let node = gid.x + gid.y * nwg.x * WORKGROUP_SIZE;
    if node >= arrayLength(&node_curve) {
        return;
    }
    let c = node_curve[node];
    let cu = curves[c];
    let st = state[c];
    if st.status != STATUS_RUNNING || st.step >= cu.stop {
        return;
    }
    let n = cu.nodes;
    let j = node - cu.offset;
    let tau = curve_real[c].tau;

    let prev = x[cu.offset + select(j - 1u, n - 1u, j == 0u)];
    let here = x[node];
    let next = x[cu.offset + select(j + 1u, 0u, j + 1u == n)];
    // Edges h_j = X_j - X_{j-1} and h_{j+1} = X_{j+1} - X_j.
    let h0 = here - prev;
    let h1 = next - here;
    let len0 = sqrt(h0.x * h0.x + h0.y * h0.y);
    let len1 = sqrt(h1.x * h1.x + h1.y * h1.y);
    let a0 = real(1.0) / len0;
    let a1 = real(1.0) / len1;
    let half = real(0.5);
    // w_j = R (h_j + h_{j+1}) / 2 with R(a, b) = (b, -a).
    let w = real2(half * (h0.y + h1.y), -half * (h0.x + h1.x));
    let l = half * (len0 + len1);
    let m = real(1.0) / (tau * l);
    diag[node] = real4(
        m * w.x * w.x + a0 + a1,
        m * w.x * w.y,
        m * w.y * w.y + a0 + a1,
        a0,
    );
    rhs[node] = real2(h1.x * a1 - h0.x * a0, h1.y * a1 - h0.y * a0);
}
