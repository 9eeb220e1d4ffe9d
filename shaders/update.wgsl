// update: apply the increment, recover the curvature, measure the new polygon and decide
// the curve's status. CPU port: src/cpu/update.rs (`update`, `measure`, `classify`) and
// `CurveState::record` in src/solver.rs.
//
// One invocation per curve: kappa_j = -(d_j . w_j) / (tau l_j) on the old polygon
// (SPEC §2), X_j += d_j, then area, length and extreme edge lengths (SPEC §3), then the
// status checks. Bindings: the batch (0-3), then the arguments of `cpu::update::update`.

@group(0) @binding(0) var<storage, read> curves: array<Curve>;
@group(0) @binding(1) var<storage, read> curve_real: array<CurveReal>;
@group(0) @binding(2) var<storage, read_write> state: array<State>;
@group(0) @binding(3) var<storage, read_write> diagnostics: array<Diagnostics>;
@group(0) @binding(4) var<storage, read_write> x: array<real2>;
@group(0) @binding(5) var<storage, read> d: array<real2>;

fn edge_length(a: real2, b: real2) -> real {
    let e = b - a;
    return sqrt(e.x * e.x + e.y * e.y);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let c = gid.x + gid.y * nwg.x * WORKGROUP_SIZE;
    if c >= arrayLength(&curves) {
        return;
    }
    let cu = curves[c];
    var st = state[c];
    if st.status != STATUS_RUNNING || st.step >= cu.stop {
        return;
    }
    let n = cu.nodes;
    let o = cu.offset;
    let cr = curve_real[c];
    let tau = cr.tau;
    let half = real(0.5);

    // Curvature on the old polygon: kappa_j = -(d_j . w_j) / (tau l_j).
    var max_curvature = real(0.0);
    for (var j = 0u; j < n; j++) {
        let prev = x[o + select(j - 1u, n - 1u, j == 0u)];
        let next = x[o + select(j + 1u, 0u, j + 1u == n)];
        let here = x[o + j];
        let w = real2(half * (next.y - prev.y), -half * (next.x - prev.x));
        let l = half * (edge_length(prev, here) + edge_length(here, next));
        let dj = d[o + j];
        let kappa = -(dj.x * w.x + dj.y * w.y) / (tau * l);
        // NaN-propagating maximum, so that a broken step is visible.
        if abs(kappa) > max_curvature || is_nan(kappa) {
            max_curvature = abs(kappa);
        }
    }
    for (var j = 0u; j < n; j++) {
        x[o + j] = x[o + j] + d[o + j];
    }

    // measure: area, length, extreme edges of the new polygon.
    var area = real(0.0);
    var length = real(0.0);
    var min_edge = real_infinity();
    var max_edge = real(0.0);
    for (var j = 0u; j < n; j++) {
        let a = x[o + select(j - 1u, n - 1u, j == 0u)];
        let b = x[o + j];
        area += a.x * b.y - a.y * b.x;
        let e = edge_length(a, b);
        length += e;
        // Written so that a NaN edge makes min_edge NaN.
        if e < min_edge || is_nan(e) {
            min_edge = e;
        }
        if e > max_edge || is_nan(e) {
            max_edge = e;
        }
    }
    area = area * half;

    // CurveState::record.
    st.step += 1u;
    var dg = diagnostics[c];
    dg.area = area;
    dg.length = length;
    dg.min_edge = min_edge;
    dg.max_edge = max_edge;
    dg.max_curvature = max_curvature;
    let ratio = max_edge / min_edge;
    if ratio > dg.max_mesh_ratio {
        dg.max_mesh_ratio = ratio;
    }
    diagnostics[c] = dg;

    // classify.
    let finite = is_finite(area) && is_finite(length) && is_finite(min_edge)
        && is_finite(max_edge) && is_finite(max_curvature);
    var status = STATUS_RUNNING;
    if !finite {
        status = STATUS_NON_FINITE;
    } else if area < cr.extinct_below {
        status = STATUS_EXTINCT;
    } else if min_edge < cr.min_edge_fraction * (length / real(n)) {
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
