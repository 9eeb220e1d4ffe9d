// batch: which invocation is which, and whether a curve takes a step. Included by every
// kernel (see src/kernels/wgsl.rs for the include directive).

//!include shared/position.wgsl

// The flat invocation index of a 2-D dispatch (the engine splits more than 65535
// workgroups over y).
fn invocation(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * WORKGROUP_SIZE;
}

// CurveState::takes_step: running and short of this advance's stop step.
fn takes_step(cu: Curve, st: State) -> bool {
    return st.status == STATUS_RUNNING && st.step < cu.stop;
}

const NO_CURVE: u32 = 0xffffffffu;

// The curve of a one-invocation-per-curve kernel, or NO_CURVE where the invocation is
// past the batch or its curve takes no step (needs the `curves` and `state` bindings).
fn stepping_curve(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    let c = invocation(gid, nwg);
    if c >= arrayLength(&curves) || !takes_step(curves[c], state[c]) {
        return NO_CURVE;
    }
    return c;
}

// The periodic neighbours of node j of a curve of n nodes.
fn prev_node(j: u32, n: u32) -> u32 {
    return select(j - 1u, n - 1u, j == 0u);
}

fn next_node(j: u32, n: u32) -> u32 {
    return select(j + 1u, 0u, j + 1u == n);
}

// |b - a| of two positions (pos_diff: shared/position.wgsl).
fn edge_length(a: pos2, b: pos2) -> real {
    let e = pos_diff(a, b);
    return sqrt(e.x * e.x + e.y * e.y);
}
