// nodes_texture: the step's node arrays x, sinv, d as read-write storage textures, the
// form for software adapters (`NodeStorage::Textures`, src/kernels/wgsl.rs; only with
// f32 arithmetic). Node i is texel (i mod 4096, i / 4096) of a texture 4096 texels wide
// (NODE_TEXTURE_SHIFT), one texel per element with the element's bytes: sinv rgba32float,
// d rg32float, x rg32float (f32 positions) or rgba32uint (f64 and fixed-point positions,
// converted by the generated `pos2_of_texel` and `texel_of_pos2`). The values and so the
// results are bit-identical to shared/nodes_buffer.wgsl.
//
// Why: lavapipe compiles a storage-buffer load at a lane-varying address into a loop over
// its 8 lanes that inserts each scalar through the stack (a store-forwarding stall per
// lane and component); a read-write storage texture loads and stores an element for a
// quarter to a half of that (docs/gpu.md, "Storage textures on software adapters").

fn node_texel(i: u32) -> vec2<u32> {
    return vec2<u32>(i & NODE_TEXTURE_MASK, i >> NODE_TEXTURE_SHIFT);
}

fn load_x(i: u32) -> pos2 {
    return pos2_of_texel(textureLoad(x, node_texel(i)));
}

fn store_x(i: u32, p: pos2) {
    textureStore(x, node_texel(i), texel_of_pos2(p));
}

fn load_sinv(i: u32) -> real4 {
    return textureLoad(sinv, node_texel(i));
}

fn store_sinv(i: u32, v: real4) {
    textureStore(sinv, node_texel(i), v);
}

fn load_d(i: u32) -> real2 {
    return textureLoad(d, node_texel(i)).xy;
}

fn store_d(i: u32, v: real2) {
    textureStore(d, node_texel(i), real4(v, real(0.0), real(0.0)));
}
