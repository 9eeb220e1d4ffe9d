// position_fixed: node positions in 64-bit fixed point (units of 2^-40), each coordinate
// two u32 words: pos2 = vec4<u32>(x lo, x hi, y lo, y hi). Port `kernels::position::Fixed`
// (read it for the scales and the bounds that keep the sums from wrapping). Only with
// f32 arithmetic, so `real` is f32 here. Every add is an exact integer add, so nothing depends on
// how the compiler orders floating-point sums; b - a is exact before it is rounded.

const FIXED_ONE: real = 1099511627776.0; // 2^40
const FIXED_ULP: real = 9.094947017729282e-13; // 2^-40
const TWO_32: real = 4294967296.0;
const TWO_M32: real = 2.3283064365386963e-10;

// Two's complement 64-bit integers as vec2<u32>(lo, hi).
fn i64_add(a: vec2<u32>, b: vec2<u32>) -> vec2<u32> {
    let lo = a.x + b.x;
    return vec2<u32>(lo, a.y + b.y + select(0u, 1u, lo < a.x));
}

fn i64_neg(a: vec2<u32>) -> vec2<u32> {
    let lo = ~a.x + 1u;
    return vec2<u32>(lo, ~a.y + select(0u, 1u, lo == 0u));
}

// v rounded to the nearest integer (ties to even): m = round(|v|) split into
// hi = floor(m / 2^32) and lo = m - hi 2^32, both exact in real.
fn i64_of(v: real) -> vec2<u32> {
    let m = round(abs(v));
    let hi = floor(m * TWO_M32);
    let lo = m - hi * TWO_32;
    let r = vec2<u32>(u32(lo), u32(hi));
    return select(r, i64_neg(r), v < 0.0);
}

// The nearest f32 but for a double rounding: |a| = hi 2^32 + lo.
fn i64_to_real(a: vec2<u32>) -> real {
    let neg = (a.y >> 31u) != 0u;
    let m = select(a, i64_neg(a), neg);
    let v = real(m.y) * TWO_32 + real(m.x);
    return select(v, -v, neg);
}

fn pos_diff(a: pos2, b: pos2) -> real2 {
    let dx = i64_add(b.xy, i64_neg(a.xy));
    let dy = i64_add(b.zw, i64_neg(a.zw));
    return real2(i64_to_real(dx) * FIXED_ULP, i64_to_real(dy) * FIXED_ULP);
}

fn pos_add(a: pos2, d: real2) -> pos2 {
    return pos2(i64_add(a.xy, i64_of(d.x * FIXED_ONE)), i64_add(a.zw, i64_of(d.y * FIXED_ONE)));
}

// The running area and length in fixed point, scaled by powers of two chosen from the
// previous length L in [2^e, 2^(e+1)): area terms by 2^(54 - 2e), lengths by 2^(51 - e).
struct Sums {
    area: vec2<u32>,
    length: vec2<u32>,
    area_scale: real,
    length_scale: real,
    prev_length: real,
}

// 2^k for k clamped to [-100, 100].
fn pow2(k: i32) -> real {
    return bitcast<real>(u32(clamp(k, -100, 100) + 127) << 23u);
}

fn sums_start(prev_length: real) -> Sums {
    let e = i32((bitcast<u32>(prev_length) >> 23u) & 0xffu) - 127;
    return Sums(vec2<u32>(0u), vec2<u32>(0u), pow2(54 - 2 * e), pow2(51 - e), prev_length);
}

fn sums_add_edge(s: Sums, o: pos2, a: pos2, b: pos2, e: real) -> Sums {
    let u = pos_diff(o, a);
    let w = pos_diff(o, b);
    var r = s;
    r.area = i64_add(s.area, i64_of((u.x * w.y - u.y * w.x) * s.area_scale));
    r.length = i64_add(s.length, i64_of(e * s.length_scale));
    return r;
}

fn sums_length(s: Sums) -> real {
    return i64_to_real(s.length) * (1.0 / s.length_scale);
}

// Past 8 times the previous length the sums may have wrapped: the area is reported
// non-finite (the curve freezes as non-finite) instead.
fn sums_area(s: Sums) -> real {
    if sums_length(s) > 8.0 * s.prev_length {
        return bitcast<real>(0x7fc00000u);
    }
    return i64_to_real(s.area) * (0.5 / s.area_scale);
}
