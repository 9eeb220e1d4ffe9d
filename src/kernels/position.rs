//! CPU port of `shaders/shared/position_float.wgsl` and `shaders/shared/position_fixed.wgsl`:
//! how the kernels store node positions and accumulate the area and length of a polygon.
//!
//! The arithmetic of a step runs in `T` (f32 or f64); the positions and the two sums that
//! are sensitive to rounding are kept in a [`Position`] representation:
//!
//! - **float** (`[P; 2]`, `P` = f32 or f64): `X += d` in `P`, edges `b - a` formed in `P`
//!   and rounded to `T`, area and length summed in `P`. `P = T` is the plain step;
//!   `T = f32, P = f64` removes the rounding of `X + d` to f32 that dominates plain f32's
//!   error after thousands of steps (PLATFORM.md, "f32 accuracy").
//! - **fixed** ([`Fixed`], for f32 arithmetic on adapters without f64): each coordinate a
//!   64-bit integer in units of `2^-40` ([`FIXED_FRACTION_BITS`]), two `u32` words on the
//!   GPU. `X += d` and every sum are exact integer additions (immune to the
//!   reassociation of floating-point sums that lavapipe's compiler does), `b - a` is
//!   exact before it is rounded to f32. Area and length are summed in fixed point too,
//!   with a power-of-two scale chosen per step from the previous length `L` so that the
//!   sums cannot wrap (see [`Fixed`]).
//!
//! The area is `1/2 sum_j (X_j - X_0) x (X_{j+1} - X_0)` (the shoelace formula relative to
//! the new node 0), which is exact algebra and keeps the cross products small for a curve
//! far from the origin.

use bytemuck::{Pod, Zeroable};

use crate::model::real::{Positions, Real};

/// A stored node position with the arithmetic precision `T` of the step.
pub trait Position<T: Real>:
    Copy + Default + PartialEq + std::fmt::Debug + Pod + Send + Sync
{
    /// Which representation this is.
    const KIND: Positions;
    /// The running area and length of one polygon.
    type Sums: Copy;

    /// The representation of `p`, rounded to it (`None` where it has no such value).
    fn from_f64(p: [f64; 2]) -> Option<Self>;
    /// The position as f64 (exact for f32 and f64, and for fixed point below 2^13).
    fn to_f64(self) -> [f64; 2];
    /// `b - a`, formed exactly or in the position precision, rounded to `T`.
    fn diff(a: Self, b: Self) -> [T; 2];
    /// `self + d`.
    fn moved(self, d: [T; 2]) -> Self;
    /// Empty sums for a polygon whose previous length was `prev_length`.
    fn sums_start(prev_length: T) -> Self::Sums;
    /// Adds the edge from `a` to `b` (of length `e`) with `o` the polygon's node 0.
    fn sums_add_edge(s: &mut Self::Sums, o: Self, a: Self, b: Self, e: T);
    /// The area `1/2 sum (a - o) x (b - o)`.
    fn sums_area(s: &Self::Sums) -> T;
    fn sums_length(s: &Self::Sums) -> T;

    /// The length of the edge from `a` to `b`.
    #[inline]
    fn edge_length(a: Self, b: Self) -> T {
        let e = Self::diff(a, b);
        e[0].hypot(e[1])
    }
}

/// Area and length summed in the position precision `P`.
#[derive(Clone, Copy, Debug)]
pub struct FloatSums<P> {
    pub area: P,
    pub length: P,
}

impl<T: Real, P: Real + Pod> Position<T> for [P; 2] {
    const KIND: Positions = match P::PRECISION {
        crate::model::real::Precision::F32 => Positions::F32,
        crate::model::real::Precision::F64 => Positions::F64,
    };
    type Sums = FloatSums<P>;

    #[inline]
    fn from_f64(p: [f64; 2]) -> Option<Self> {
        Some([P::of(p[0]), P::of(p[1])])
    }
    #[inline]
    fn to_f64(self) -> [f64; 2] {
        [self[0].f64(), self[1].f64()]
    }
    #[inline]
    fn diff(a: Self, b: Self) -> [T; 2] {
        [T::of((b[0] - a[0]).f64()), T::of((b[1] - a[1]).f64())]
    }
    #[inline]
    fn moved(self, d: [T; 2]) -> Self {
        [self[0] + P::of(d[0].f64()), self[1] + P::of(d[1].f64())]
    }
    #[inline]
    fn sums_start(_prev_length: T) -> FloatSums<P> {
        FloatSums {
            area: P::zero(),
            length: P::zero(),
        }
    }
    #[inline]
    fn sums_add_edge(s: &mut FloatSums<P>, o: Self, a: Self, b: Self, e: T) {
        let u = [a[0] - o[0], a[1] - o[1]];
        let w = [b[0] - o[0], b[1] - o[1]];
        s.area += u[0] * w[1] - u[1] * w[0];
        s.length += P::of(e.f64());
    }
    #[inline]
    fn sums_area(s: &FloatSums<P>) -> T {
        T::of((s.area * P::of(0.5)).f64())
    }
    #[inline]
    fn sums_length(s: &FloatSums<P>) -> T {
        T::of(s.length.f64())
    }
}

/// Fraction bits of a [`Fixed`] coordinate: the grid is `2^-40` (about 9.1e-13).
pub const FIXED_FRACTION_BITS: i32 = 40;

/// The largest coordinate a [`Fixed`] position may start at: `2^22`, half the range of
/// the 64-bit words, so that a curve may move as far again before anything wraps.
pub const FIXED_MAX_COORDINATE: f64 = 4_194_304.0;

/// A position in 64-bit fixed point, `x = X / 2^40` (WGSL: `vec4<u32>(x lo, x hi, y lo,
/// y hi)`, the same bytes on a little-endian host).
///
/// The per-step sums are scaled from the previous length `L` (in `[2^e, 2^(e+1))`): area
/// terms by `2^(54 - 2e)`, lengths by `2^(51 - e)`. Every edge satisfies
/// `|(a - o) x (b - a)| <= (L'/2) |b - a|` on a polygon of length `L'`, so the area sum is
/// at most `L'^2 / 2 * 2^(54 - 2e) < 2^55 (L'/L)^2` and the length sum `< 2^52 L'/L`: both
/// fit in 63 bits while `L' <= 8 L`. A step that grows the length more than 8-fold reports
/// a non-finite area (the curve is then frozen as non-finite) instead of a wrapped one.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct Fixed(pub [i64; 2]);

/// Area and length in fixed point, with their scales (powers of two) and the previous
/// length they were chosen from.
#[derive(Clone, Copy, Debug)]
pub struct FixedSums {
    pub area: i64,
    pub length: i64,
    pub area_scale: f32,
    pub length_scale: f32,
    pub prev_length: f32,
}

/// `2^k` for `k` clamped to `[-100, 100]` (built from the exponent bits, as in WGSL).
#[inline]
fn pow2(k: i32) -> f32 {
    f32::from_bits(((k.clamp(-100, 100) + 127) as u32) << 23)
}

/// An f32 (already scaled) rounded to the nearest integer, ties to even (WGSL `round`).
#[inline]
pub fn i64_of(v: f32) -> i64 {
    // WGSL splits m = round(|v|) into words: hi = floor(m / 2^32), lo = m - hi 2^32 (both
    // exact in f32), i.e. exactly the integer m.
    let m = v.abs().round_ties_even() as i64;
    if v < 0.0 { m.wrapping_neg() } else { m }
}

/// An i64 rounded to f32 as the WGSL does it: the magnitude's high word times 2^32 plus
/// its low word (two roundings, at most one unit in the last place apart from exact).
#[inline]
pub fn i64_to_f32(v: i64) -> f32 {
    let m = v.unsigned_abs();
    let f = ((m >> 32) as u32 as f32) * 4_294_967_296.0 + (m as u32 as f32);
    if v < 0 { -f } else { f }
}

impl Fixed {
    const ONE: f32 = (1u64 << FIXED_FRACTION_BITS) as f32;
    const ULP: f32 = 1.0 / (1u64 << FIXED_FRACTION_BITS) as f32;
}

impl Position<f32> for Fixed {
    const KIND: Positions = Positions::Fixed;
    type Sums = FixedSums;

    fn from_f64(p: [f64; 2]) -> Option<Self> {
        let one = (1u64 << FIXED_FRACTION_BITS) as f64;
        let c =
            |v: f64| (v.abs() <= FIXED_MAX_COORDINATE).then(|| (v * one).round_ties_even() as i64);
        Some(Fixed([c(p[0])?, c(p[1])?]))
    }
    fn to_f64(self) -> [f64; 2] {
        let ulp = 1.0 / (1u64 << FIXED_FRACTION_BITS) as f64;
        [self.0[0] as f64 * ulp, self.0[1] as f64 * ulp]
    }
    #[inline]
    fn diff(a: Self, b: Self) -> [f32; 2] {
        [
            i64_to_f32(b.0[0].wrapping_sub(a.0[0])) * Self::ULP,
            i64_to_f32(b.0[1].wrapping_sub(a.0[1])) * Self::ULP,
        ]
    }
    #[inline]
    fn moved(self, d: [f32; 2]) -> Self {
        Fixed([
            self.0[0].wrapping_add(i64_of(d[0] * Self::ONE)),
            self.0[1].wrapping_add(i64_of(d[1] * Self::ONE)),
        ])
    }
    #[inline]
    fn sums_start(prev_length: f32) -> FixedSums {
        // e = floor(log2 L) from the exponent bits.
        let e = ((prev_length.to_bits() >> 23) & 0xff) as i32 - 127;
        FixedSums {
            area: 0,
            length: 0,
            area_scale: pow2(54 - 2 * e),
            length_scale: pow2(51 - e),
            prev_length,
        }
    }
    #[inline]
    fn sums_add_edge(s: &mut FixedSums, o: Self, a: Self, b: Self, e: f32) {
        let u = Self::diff(o, a);
        let w = Self::diff(o, b);
        s.area = s
            .area
            .wrapping_add(i64_of((u[0] * w[1] - u[1] * w[0]) * s.area_scale));
        s.length = s.length.wrapping_add(i64_of(e * s.length_scale));
    }
    #[inline]
    fn sums_area(s: &FixedSums) -> f32 {
        if Self::sums_length(s) > 8.0 * s.prev_length {
            return f32::NAN;
        }
        i64_to_f32(s.area) * (0.5 / s.area_scale)
    }
    #[inline]
    fn sums_length(s: &FixedSums) -> f32 {
        i64_to_f32(s.length) * (1.0 / s.length_scale)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixed_round_trips_and_differences_are_exact() {
        let p = [0.1f64, -2.75];
        let f = Fixed::from_f64(p).unwrap();
        let back = f.to_f64();
        // Rounded to the 2^-40 grid, and exact from there on.
        for k in 0..2 {
            assert!((back[k] - p[k]).abs() <= 0.5f64.powi(41));
        }
        assert_eq!(Fixed::from_f64(back), Some(f));
        // A difference far below f32's resolution at |x| = 2.75 is still seen.
        let q = Fixed([f.0[0] + 3, f.0[1] - 5]);
        let d: [f32; 2] = Fixed::diff(f, q);
        assert_eq!(d, [3.0 * Fixed::ULP, -5.0 * Fixed::ULP]);
        assert!(Fixed::from_f64([5e6, 0.0]).is_none());
    }

    #[test]
    fn i64_conversions_round_to_nearest() {
        for v in [0.0f32, 0.4, 0.5, 1.5, 2.5, -2.5, 1e10, -3.3e17, 4.6e18] {
            assert_eq!(i64_of(v) as f64, (v as f64).round_ties_even(), "{v}");
        }
        for v in [0i64, 1, -1, 1 << 40, -(1 << 52) + 7, i64::MAX, i64::MIN + 1] {
            let f = i64_to_f32(v) as f64;
            // Two roundings: within one f32 ulp of the exact value.
            assert!(
                (f - v as f64).abs() <= (v as f64).abs() * f32::EPSILON as f64,
                "{v}"
            );
        }
    }

    /// The fixed-point sums give the area and length of a polygon to f32 rounding of the
    /// terms (each term relative 2^-23, the sum exact): against f64 on a circle of radius
    /// 1.3 far from the origin, where a float shoelace sum in f32 would cancel.
    #[test]
    fn fixed_sums_measure_a_polygon() {
        let n = 192;
        let c = [1000.25, -700.5];
        let pts: Vec<[f64; 2]> = (0..n)
            .map(|j| {
                let t = std::f64::consts::TAU * j as f64 / n as f64;
                [c[0] + 1.3 * t.cos(), c[1] + 1.3 * t.sin()]
            })
            .collect();
        let fx: Vec<Fixed> = pts.iter().map(|p| Fixed::from_f64(*p).unwrap()).collect();
        let exact = &pts;
        let mut want_area = 0.0;
        let mut want_len = 0.0;
        for j in 0..n {
            let (a, b) = (exact[j], exact[(j + 1) % n]);
            want_area += (a[0] - c[0]) * (b[1] - c[1]) - (a[1] - c[1]) * (b[0] - c[0]);
            want_len += (b[0] - a[0]).hypot(b[1] - a[1]);
        }
        want_area *= 0.5;
        let mut s = Fixed::sums_start(want_len as f32);
        for j in 0..n {
            let (a, b) = (fx[j], fx[(j + 1) % n]);
            Fixed::sums_add_edge(&mut s, fx[0], a, b, Fixed::edge_length(a, b));
        }
        let area = Fixed::sums_area(&s) as f64;
        let len = Fixed::sums_length(&s) as f64;
        // Each of the n terms carries ~3 f32 roundings (two differences, one product);
        // the sum of their magnitudes is 2 * area: bound 3 * 2^-24 * 2 * area, plus the
        // final rounding to f32.
        let eps = f32::EPSILON as f64;
        assert!(
            (area - want_area).abs() <= 4.0 * eps * want_area,
            "{area} vs {want_area}"
        );
        assert!(
            (len - want_len).abs() <= 2.0 * eps * want_len,
            "{len} vs {want_len}"
        );
    }

    #[test]
    fn fixed_sums_refuse_a_wrapped_step() {
        let mut s = Fixed::sums_start(1.0);
        let (o, a, b) = (
            Fixed::from_f64([0.0, 0.0]).unwrap(),
            Fixed::from_f64([10.0, 0.0]).unwrap(),
            Fixed::from_f64([10.0, 10.0]).unwrap(),
        );
        Fixed::sums_add_edge(&mut s, o, a, b, 10.0);
        assert!(Fixed::sums_area(&s).is_nan());
    }
}
