// record: the diagnostics of the new polygon and the curve's status, ports
// `model::record::{measure, classify}` and `CurveState::record`. Needs the
// kernel's `state` and `diagnostics` bindings (read_write).

// The running diagnostics of one step; area and length are summed as the positions are
// stored (`Sums`, shared/position.wgsl).
struct Measure {
    max_curvature: real,
    sums: Sums,
    min_edge: real,
    max_edge: real,
}

// prev_length: the polygon's length after the previous step (the fixed-point sums take
// their scales from it).
fn measure_start(prev_length: real) -> Measure {
    let zero = real(0.0);
    return Measure(zero, sums_start(prev_length), real_infinity(), zero);
}

// kappa_j = -(d_j . w_j) / (tau l_j) on the old polygon (SPEC §2): prev and next are the
// old neighbours, len_here and len_next the old lengths of edges j and j+1.
fn add_curvature(
    acc: ptr<function, Measure>, prev: pos2, next: pos2, len_here: real, len_next: real,
    dj: real2, tau: real,
) {
    let half = real(0.5);
    let wn = pos_diff(prev, next);
    let w = real2(half * wn.y, -half * wn.x);
    let l = half * (len_here + len_next);
    let kappa = -(dj.x * w.x + dj.y * w.y) / (tau * l);
    // NaN-propagating maximum, so that a broken step is visible.
    if abs(kappa) > (*acc).max_curvature || is_nan(kappa) {
        (*acc).max_curvature = abs(kappa);
    }
}

// add_curvature with the curvature's offset (F of the forced flow, kbar of the
// area-preserving one): kappa_j = offset - (d_j . w_j) / (tau l_j) where offset != 0,
// else exactly add_curvature (port `kernels::update::add_curvature_offset`).
fn add_curvature_offset(
    acc: ptr<function, Measure>, prev: pos2, next: pos2, len_here: real, len_next: real,
    dj: real2, tau: real, offset: real,
) {
    if offset == real(0.0) {
        add_curvature(acc, prev, next, len_here, len_next, dj, tau);
        return;
    }
    let half = real(0.5);
    let wn = pos_diff(prev, next);
    let w = real2(half * wn.y, -half * wn.x);
    let l = half * (len_here + len_next);
    fold_curvature(acc, offset - (dj.x * w.x + dj.y * w.y) / (tau * l));
}

// max_curvature <- |kappa| where it is larger, or NaN where kappa is (port
// `kernels::update::fold_max`).
fn fold_curvature(acc: ptr<function, Measure>, kappa: real) {
    if abs(kappa) > (*acc).max_curvature || is_nan(kappa) {
        (*acc).max_curvature = abs(kappa);
    }
}

// The new edge from a to b: its area term (o is the new node 0), length and the extreme
// edges (SPEC §3).
fn add_edge(acc: ptr<function, Measure>, o: pos2, a: pos2, b: pos2) {
    let e = edge_length(a, b);
    (*acc).sums = sums_add_edge((*acc).sums, o, a, b, e);
    // Written so that a NaN edge makes min_edge NaN.
    if e < (*acc).min_edge || is_nan(e) {
        (*acc).min_edge = e;
    }
    if e > (*acc).max_edge || is_nan(e) {
        (*acc).max_edge = e;
    }
}

// CurveState::record and classify: the step is counted, the diagnostics stored, and the
// curve frozen where the new polygon is non-finite, extinct, collapsed or at its end.
fn finish(c: u32, cu: Curve, cr: CurveReal, acc: Measure) {
    var st = state[c];
    let n = cu.nodes;
    let area = sums_area(acc.sums);
    let length = sums_length(acc.sums);
    st.step += 1u;
    var dg = diagnostics[c];
    dg.area = area;
    dg.length = length;
    dg.min_edge = acc.min_edge;
    dg.max_edge = acc.max_edge;
    dg.max_curvature = acc.max_curvature;
    let ratio = acc.max_edge / acc.min_edge;
    if ratio > dg.max_mesh_ratio {
        dg.max_mesh_ratio = ratio;
    }
    diagnostics[c] = dg;
    let finite = is_finite(area) && is_finite(length) && is_finite(acc.min_edge)
        && is_finite(acc.max_edge) && is_finite(acc.max_curvature);
    var status = STATUS_RUNNING;
    if !finite {
        status = STATUS_NON_FINITE;
    } else if area < cr.extinct_below {
        status = STATUS_EXTINCT;
    } else if acc.min_edge < cr.min_edge_fraction * (length / real(n)) {
        status = STATUS_EDGE_COLLAPSE;
    } else if st.step >= cu.steps {
        status = STATUS_DONE;
    }
    if status != STATUS_RUNNING {
        st.status = status;
        st.status_step = st.step;
    }
    state[c] = st;
}
