// assembly: the per-node entries of the BGN system (SPEC §2), port
// `kernels::assemble::assemble_edges`. For the node between the edges h0 = h_j and
// h1 = h_{j+1}:
//   diag = (D_xx, D_xy, D_yy, a_j),  D_j = w_j w_j^T / (tau l_j) + (a_j + a_{j+1}) I,
//   rhs  = t_{j+1} - t_j,
// with a_j = 1/|h_j|, w_j = R(h_j + h_{j+1})/2, l_j = (|h_j| + |h_{j+1}|)/2.

struct Node {
    diag: real4,
    rhs: real2,
}

fn assemble_edges(h0: real2, h1: real2, tau: real) -> Node {
    let len0 = sqrt(h0.x * h0.x + h0.y * h0.y);
    let len1 = sqrt(h1.x * h1.x + h1.y * h1.y);
    let a0 = real(1.0) / len0;
    let a1 = real(1.0) / len1;
    let half = real(0.5);
    // w_j = R (h_j + h_{j+1}) / 2 with R(a, b) = (b, -a).
    let w = real2(half * (h0.y + h1.y), -half * (h0.x + h1.x));
    let l = half * (len0 + len1);
    let m = real(1.0) / (tau * l);
    return Node(
        real4(m * w.x * w.x + a0 + a1, m * w.x * w.y, m * w.y * w.y + a0 + a1, a0),
        real2(h1.x * a1 - h0.x * a0, h1.y * a1 - h0.y * a0),
    );
}
