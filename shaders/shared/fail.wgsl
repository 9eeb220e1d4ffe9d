// fail: a pivot that is not SPD (or a singular Schur complement) freezes the curve as
// `CurveState::fail_solve` does: status Singular at step + 1, positions untouched. Needs
// the kernel's `state` binding (read_write).

fn fail(c: u32) {
    state[c].status = STATUS_SINGULAR;
    state[c].status_step = state[c].step + 1u;
}
