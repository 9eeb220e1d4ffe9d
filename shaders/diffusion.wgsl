// diffusion: one whole curve-diffusion step of one curve (SPEC §7, V = kappa_ss): assemble,
// solve and update in one invocation per curve. CPU port: src/kernels/diffusion.rs
// (`step`, with `assemble_edges`, `coupling`, `solve`, `pivot_inverse`, `solve_border`;
// read its module documentation for the derivation); the 3x3 algebra is
// shared/mat3.wgsl.
//
// The system: unknowns u_j = (kappa_j, d_j) per node, a periodic block-tridiagonal
// system with the symmetric 3x3 blocks
//   D_j = [[tau s_j, w_j^T], [w_j, -s_j I]],  E_j = diag(-tau a_j, a_j, a_j),
//   r_j = (0, -b_j),
// a_j = 1/|h_j|, s_j = a_j + a_{j+1}, w_j the nodal normal, b_j = t_{j+1} - t_j
// (`assemble_node` below, port `assemble_edges`).
// Elimination (one forward sweep, as the port's `solve`): node 0 is the border; nodes
// 1 .. n-1 are eliminated in order, S_1 = D_1, S_j = D_j - E_j S_{j-1}^{-1} E_j,
// g_j = r_j - E_j S_{j-1}^{-1} g_{j-1}, c_j = C_j - E_j S_{j-1}^{-1} c_{j-1} (C_1 = E_1,
// C_{n-1} = E_0), summing m = sum c_j^T S_j^{-1} c_j and q = sum c_j^T S_j^{-1} g_j.
// Row 0: (D_0 - m) u_0 = r_0 - q by its adjugate. Back substitution:
// u_j = S_j^{-1} (g_j - c_j u_0 - E_{j+1} u_{j+1}) (the last term below node n-1).
// Singularity tests (shared/mat3.wgsl): every pivot S_j must be finite with the inertia
// (+, -, -) of a quasi-definite pivot (`pivot_inverse3`), and the Schur complement of
// node 0 must pass |det| > 64 eps prod_i |row_i| (`solve_border`); else the curve fails
// (shared/fail.wgsl: status Singular, positions untouched, since x is only written after
// the border solve succeeded and the back substitution cannot fail).
// Then max_curvature = max_j |kappa_j| of the solved curvature (NaN-propagating), X_j +=
// d_j (in the back substitution, node 0 last), and the diagnostics of the new polygon
// in the order of shaders/update.wgsl's last loop (port `kernels::update::apply`), then
// the status rules (shared/record.wgsl).
// Bindings (declared by src/kernels/wgsl.rs from `Kernel::bindings`): the batch
// (curves, curve_real, state, diagnostics), then x and elim.
// Memory per node: elim holds six real4 at 6 i + k (24 reals, 22 used): S_j^{-1} row r
// in .xyz and g_j[r] in .w of k = r (r = 0, 1, 2), c_j row r in .xyz of k = 3 + r, a_j
// in .w of k = 3. Storage accesses per node: forward 1 position load and 6 real4 stores;
// back substitution 6 real4 loads, 1 position load and 1 store; diagnostics 1 position
// load.
// Positions are `pos2` as the variant stores them (shared/position.wgsl); differences
// come back as `real2`.

//!include shared/batch.wgsl
//!include shared/per_curve.wgsl
//!include shared/mat3.wgsl
//!include shared/fail.wgsl
//!include shared/record.wgsl

// The entries of one node: D_j, a_j (its coupling E_j to node j-1) and r_j (port
// `diffusion::Node`).
struct Node3 {
    diag: Mat3,
    a: real,
    rhs: vec3<real>,
}

// The node between the edges h0 = h_j and h1 = h_{j+1} (port `assemble_edges`).
fn assemble_node(h0: real2, h1: real2, tau: real) -> Node3 {
    let len0 = sqrt(h0.x * h0.x + h0.y * h0.y);
    let len1 = sqrt(h1.x * h1.x + h1.y * h1.y);
    let a0 = real(1.0) / len0;
    let a1 = real(1.0) / len1;
    let s = a0 + a1;
    let half = real(0.5);
    // w_j = R (h_j + h_{j+1}) / 2 with R(a, b) = (b, -a) (port `nodal_normal`).
    let w = real2(half * (h0.y + h1.y), -half * (h0.x + h1.x));
    let zero = real(0.0);
    // b_j = t_{j+1} - t_j, as in shared/assembly.wgsl.
    let b = real2(h1.x * a1 - h0.x * a0, h1.y * a1 - h0.y * a0);
    return Node3(
        Mat3(
            vec3<real>(tau * s, w.x, w.y),
            vec3<real>(w.x, -s, zero),
            vec3<real>(w.y, zero, -s),
        ),
        a0,
        vec3<real>(zero, -b.x, -b.y),
    );
}

// E(a) = diag(-tau a, a, a) as its diagonal (port `coupling`).
fn coupling(a: real, tau: real) -> vec3<real> {
    return vec3<real>(-(tau * a), a, a);
}

// One curve c that takes a step (the entry point is shared/per_curve.wgsl).
fn run(c: u32, cu: Curve) {
    let n = cu.nodes;
    // Node j of the curve is at o + j * s (the batch layout, kernels::layout).
    let o = cu.offset;
    let s = cu.stride;
    let cr = curve_real[c];
    let tau = cr.tau;
    let zero = real(0.0);

    let x0_old = x[o];
    let x_last_old = x[o + (n - 1u) * s];
    let x1_old = x[o + s];
    let node0 = assemble_node(pos_diff(x_last_old, x0_old), pos_diff(x0_old, x1_old), tau);
    let e0 = coupling(node0.a, tau);

    // Forward sweep over nodes 1 .. n-1: the Schur sums m, q of node 0; S_j^{-1}, g_j,
    // c_j and a_j stored in elim, and those of node j-1 carried.
    var m = mat3_zero();
    var q = vec3<real>(zero);
    var p_prev = mat3_zero();
    var g_prev = vec3<real>(zero);
    var c_prev = mat3_zero();
    var prev = x0_old;
    var here = x1_old;
    for (var j = 1u; j < n; j++) {
        let next = x[o + next_node(j, n) * s];
        let nd = assemble_node(pos_diff(prev, here), pos_diff(here, next), tau);
        prev = here;
        here = next;
        let ej = coupling(nd.a, tau);
        var sj = nd.diag;
        var g = nd.rhs;
        var cj = mat3_zero();
        if j == 1u {
            cj = mat3_diagonal(ej);
        }
        if j == n - 1u {
            cj.r0.x += e0.x;
            cj.r1.y += e0.y;
            cj.r2.z += e0.z;
        }
        if j > 1u {
            // E_j S_{j-1}^{-1} (E_j diagonal: row i scaled by e_i).
            let ep = Mat3(ej.x * p_prev.r0, ej.y * p_prev.r1, ej.z * p_prev.r2);
            let pg = mat3_mul_vec(ep, g_prev);
            let pc = mat3_mul(ep, c_prev);
            g -= pg;
            sj = Mat3(sj.r0 - ep.r0 * ej, sj.r1 - ep.r1 * ej, sj.r2 - ep.r2 * ej);
            cj = mat3_sub(cj, pc);
        }
        let pv = pivot_inverse3(sj);
        if !pv.ok {
            fail(c);
            return;
        }
        let inv = pv.inv;
        let ic = mat3_mul(inv, cj);
        let ig = mat3_mul_vec(inv, g);
        let mc = mat3_mul_tn(cj, ic);
        let qg = mat3_mul_tn_vec(cj, ig);
        q += qg;
        m = mat3_add(m, mc);
        let e = 6u * (o + j * s);
        elim[e] = real4(inv.r0, g.x);
        elim[e + 1u] = real4(inv.r1, g.y);
        elim[e + 2u] = real4(inv.r2, g.z);
        elim[e + 3u] = real4(cj.r0, nd.a);
        elim[e + 4u] = real4(cj.r1, zero);
        elim[e + 5u] = real4(cj.r2, zero);
        p_prev = inv;
        g_prev = g;
        c_prev = cj;
    }

    // Row 0: the 3x3 Schur complement.
    let bd = solve_border(mat3_sub(node0.diag, m), node0.rhs - q);
    if !bd.ok {
        fail(c);
        return;
    }
    let u0 = bd.u;

    // Back substitution, j = n-1 .. 1, carrying u_{j+1} and a_{j+1}; the solve has
    // succeeded, so X_j += d_j = (u_j[1], u_j[2]) at once. max_curvature folds
    // |kappa_j| = |u_j[0]| (the NaN-propagating maximum does not depend on the order).
    var max_curvature = zero;
    var u_next = vec3<real>(zero);
    var a_next = zero;
    for (var k = 1u; k < n; k++) {
        let j = n - k;
        let i = o + j * s;
        let e = 6u * i;
        let l0 = elim[e];
        let l1 = elim[e + 1u];
        let l2 = elim[e + 2u];
        let l3 = elim[e + 3u];
        let l4 = elim[e + 4u];
        let l5 = elim[e + 5u];
        let cj = Mat3(l3.xyz, l4.xyz, l5.xyz);
        var v = vec3<real>(l0.w, l1.w, l2.w) - mat3_mul_vec(cj, u0);
        if j < n - 1u {
            let en = coupling(a_next, tau);
            v -= en * u_next;
        }
        let uj = mat3_mul_vec(Mat3(l0.xyz, l1.xyz, l2.xyz), v);
        let kappa = uj.x;
        if abs(kappa) > max_curvature || is_nan(kappa) {
            max_curvature = abs(kappa);
        }
        x[i] = pos_add(x[i], real2(uj.y, uj.z));
        u_next = uj;
        a_next = l3.w;
    }
    if abs(u0.x) > max_curvature || is_nan(u0.x) {
        max_curvature = abs(u0.x);
    }
    let x0_new = pos_add(x0_old, real2(u0.y, u0.z));
    x[o] = x0_new;

    // The new polygon: the edge from node j-1 to node j, node 0 first (update.wgsl).
    var acc = measure_start(diagnostics[c].length);
    var prev_new = x[o + (n - 1u) * s];
    for (var j = 0u; j < n; j++) {
        let here_new = x[o + j * s];
        add_edge(&acc, x0_new, prev_new, here_new);
        prev_new = here_new;
    }
    acc.max_curvature = max_curvature;
    finish(c, cu, cr, acc);
}
