// flow_forced: the node entries of the forced flow V = -kappa + F (SPEC §7), what
// the include of shared/flow.wgsl stands for in `assemble_forced` and `step_forced`
// (src/kernels/wgsl.rs `flow_file`); port `kernels::assemble::assemble_edges_with`.
// The right-hand side is b_j + F w_j where F != 0 (`offset` = `CurveReal.offset` = F),
// else that of mean curvature flow bit for bit.

fn node_entries(h0: real2, h1: real2, tau: real, offset: real) -> Node {
    let nd = assemble_edges(h0, h1, tau);
    if offset == real(0.0) {
        return nd;
    }
    // w_j = R (h_j + h_{j+1}) / 2, formed as in assemble_edges (port `nodal_normal`).
    let half = real(0.5);
    let w = real2(half * (h0.y + h1.y), -half * (h0.x + h1.x));
    return Node(nd.diag, real2(nd.rhs.x + offset * w.x, nd.rhs.y + offset * w.y));
}
