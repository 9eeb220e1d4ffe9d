// per_curve: the entry point of a one-invocation-per-curve kernel. It calls the kernel's
// `run(c, curve)` for each curve that takes a step (`stepping_curve`, shared/batch.wgsl);
// the kernel file defines `run`.

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let c = stepping_curve(gid, nwg);
    if c != NO_CURVE {
        run(c, curves[c]);
    }
}
