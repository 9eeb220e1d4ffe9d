// position_float: node positions stored as floats (`pos` = f32 or f64, `pos2` = vec2<pos>),
// port `kernels::position` (the impl for `[P; 2]`). The fixed-point representation
// (shared/position_fixed.wgsl) defines the same functions; src/kernels/wgsl.rs includes
// the one of the variant for the include of `shared/position.wgsl` in shared/batch.wgsl.

// b - a of two positions, formed in `pos` and rounded to `real` (exact when pos = real).
fn pos_diff(a: pos2, b: pos2) -> real2 {
    return real2(b - a);
}

// a + d, in `pos`.
fn pos_add(a: pos2, d: real2) -> pos2 {
    return a + pos2(d);
}

// The running area and length of one polygon, summed in `pos`.
struct Sums {
    area: pos,
    length: pos,
}

// `prev_length` is for the fixed-point scales; floats need none.
fn sums_start(prev_length: real) -> Sums {
    return Sums(pos(0.0), pos(0.0));
}

// The sums with the edge from a to b (of length e) added; o is the polygon's node 0.
// (By value: naga 30's SPIR-V writer cannot pass a pointer to a struct member.)
fn sums_add_edge(s: Sums, o: pos2, a: pos2, b: pos2, e: real) -> Sums {
    let u = a - o;
    let w = b - o;
    return Sums(s.area + (u.x * w.y - u.y * w.x), s.length + pos(e));
}

fn sums_area(s: Sums) -> real {
    return real(s.area * pos(0.5));
}

fn sums_length(s: Sums) -> real {
    return real(s.length);
}
