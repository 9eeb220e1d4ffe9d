// nodes_buffer: the step's node arrays x, sinv, d as storage buffers (arrays indexed by
// node), the form every adapter runs. shared/nodes_texture.wgsl defines the same
// functions on storage textures; src/kernels/wgsl.rs includes one of the two for the
// include of `shared/nodes.wgsl` (`NodeStorage`).

fn load_x(i: u32) -> pos2 {
    return x[i];
}

fn store_x(i: u32, p: pos2) {
    x[i] = p;
}

fn load_sinv(i: u32) -> real4 {
    return sinv[i];
}

fn store_sinv(i: u32, v: real4) {
    sinv[i] = v;
}

fn load_d(i: u32) -> real2 {
    return d[i];
}

fn store_d(i: u32, v: real2) {
    d[i] = v;
}
