// pivot: what the forward sweep leaves in memory. A pivot that is not SPD (or a singular
// Schur complement) freezes the curve as `CurveState::fail_solve` does: status Singular
// at step + 1, positions untouched. Needs the kernel's `state`, `sinv`, `z` and `d`
// bindings (read_write).

//!include shared/algebra.wgsl
//!include shared/fail.wgsl

// Stores the forward scratch of `node` (sinv = (S^{-1}, a), g in d, c in z), or fails
// curve c; returns whether the pivot was good.
fn store_pivot(c: u32, node: u32, pv: Pivot) -> bool {
    if !pv.ok {
        fail(c);
        return false;
    }
    sinv[node] = pv.sinv;
    d[node] = pv.g;
    z[node] = pv.cz;
    return true;
}
