// flow_mcf: the node entries of mean curvature flow, what the include of shared/flow.wgsl
// stands for in every kernel but the forced ones (src/kernels/wgsl.rs `flow_file`). The
// offset (`CurveReal.offset`) is not read: mean curvature flow never forms F w_j, so its
// bits are those of `assemble_edges` (shared/assembly.wgsl).

fn node_entries(h0: real2, h1: real2, tau: real, offset: real) -> Node {
    return assemble_edges(h0, h1, tau);
}
