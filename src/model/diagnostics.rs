//! Diagnostics of a polygon (SPEC §3): area, length, mesh ratio, discrete curvature, and
//! the manifold distance between two polygons.
//!
//! These are the host-side, f64 versions for analysis and output; the kernels compute the
//! per-step subset they need themselves (`cpu::update`).

use i_overlay::core::fill_rule::FillRule;
use i_overlay::core::overlay_rule::OverlayRule;
use i_overlay::float::single::SingleFloatOverlay;

pub use crate::model::curve::signed_area as area;

/// Length `L = sum_j |h_j|`.
pub fn length(p: &[[f64; 2]]) -> f64 {
    let n = p.len();
    (0..n).map(|j| edge(p, j).0.hypot(edge(p, j).1)).sum()
}

/// Edge `j` joins node `j-1` to node `j` (SPEC §1).
fn edge(p: &[[f64; 2]], j: usize) -> (f64, f64) {
    let n = p.len();
    let a = p[(j + n - 1) % n];
    let b = p[j];
    (b[0] - a[0], b[1] - a[1])
}

/// Mesh ratio `max_j |h_j| / min_j |h_j|`.
pub fn mesh_ratio(p: &[[f64; 2]]) -> f64 {
    let lens = (0..p.len()).map(|j| {
        let e = edge(p, j);
        e.0.hypot(e.1)
    });
    let (lo, hi) = lens.fold((f64::INFINITY, 0.0f64), |(lo, hi), e| {
        (lo.min(e), hi.max(e))
    });
    hi / lo
}

/// Discrete curvature of a polygon at its nodes, from the mass-lumped curvature identity
/// of the BGN scheme, `kappa_j w_j = t_j - t_{j+1}` (second equation of the scheme with
/// `w_j = R(h_j + h_{j+1})/2`), solved in the least-squares sense:
/// `kappa_j = w_j . (t_j - t_{j+1}) / |w_j|^2`. Positive on a counterclockwise circle,
/// where it converges to `1/R` at rate 2.
pub fn curvature(p: &[[f64; 2]]) -> Vec<f64> {
    let n = p.len();
    (0..n)
        .map(|j| {
            let h0 = edge(p, j);
            let h1 = edge(p, (j + 1) % n);
            let (l0, l1) = (h0.0.hypot(h0.1), h1.0.hypot(h1.1));
            let t = (h0.0 / l0 - h1.0 / l1, h0.1 / l0 - h1.1 / l1);
            let w = (0.5 * (h0.1 + h1.1), -0.5 * (h0.0 + h1.0));
            (w.0 * t.0 + w.1 * t.1) / (w.0 * w.0 + w.1 * w.1)
        })
        .collect()
}

/// [`measure`](crate::model::record::measure) of a polygon with `max_j |kappa_j|` of
/// [`curvature`] (NaN when a `kappa_j` is NaN: a zero-length edge), in one pass with one
/// `hypot` per edge and no vector: the same operations on the same operands, so the same
/// bits (a test checks it). The loader of a sweep measures every
/// initial polygon with it.
pub fn measure_with_curvature(p: &[[f64; 2]]) -> crate::model::record::StepDiagnostics<f64> {
    let (mut area, mut length) = (0.0f64, 0.0f64);
    let (mut min_edge, mut max_edge) = (f64::INFINITY, 0.0f64);
    let mut max = 0.0f64;
    // An edge `h` with its unit tangent `h / |h|` (each quotient once, for both of the
    // curvatures the edge takes part in).
    type Edge = ((f64, f64), (f64, f64));
    let mut kappa = |(h0, t0): Edge, (h1, t1): Edge| {
        let t = (t0.0 - t1.0, t0.1 - t1.1);
        let w = (0.5 * (h0.1 + h1.1), -0.5 * (h0.0 + h1.0));
        let k = (w.0 * t.0 + w.1 * t.1) / (w.0 * w.0 + w.1 * w.1);
        if k.abs() > max || k.is_nan() {
            max = k.abs();
        }
    };
    let mut first: Edge = ((0.0, 0.0), (0.0, 0.0));
    let mut prev = first;
    // Edge j joins X_{j-1} to X_j, X_{-1} = X_{n-1} (SPEC §1).
    let mut a = p.last().copied().unwrap_or([0.0; 2]);
    for (j, &b) in p.iter().enumerate() {
        area += a[0] * b[1] - a[1] * b[0];
        let h = (b[0] - a[0], b[1] - a[1]);
        let e = h.0.hypot(h.1);
        length += e;
        if e < min_edge || e.is_nan() {
            min_edge = e;
        }
        if e > max_edge || e.is_nan() {
            max_edge = e;
        }
        let edge = (h, (h.0 / e, h.1 / e));
        // kappa_{j-1} joins edges j-1 and j: node order, as in `curvature`.
        if j == 0 {
            first = edge;
        } else {
            kappa(prev, edge);
        }
        prev = edge;
        a = b;
    }
    if !p.is_empty() {
        kappa(prev, first);
    }
    crate::model::record::StepDiagnostics {
        area: area * 0.5,
        length,
        min_edge,
        max_edge,
        max_curvature: max,
    }
}

/// Manifold distance `|Omega_1 Δ Omega_2|` (paper, after Assumption 2.1): the area of the
/// symmetric difference of the regions enclosed by two simple closed polygons.
///
/// Computed with `i_overlay` on its 64-bit integer grid (the extent of both polygons is
/// mapped onto about 2^60 grid steps, so the rounding of the area is ~1e-15 relative to
/// the bounding box, far below the O(h^2) distances it measures).
pub fn manifold_distance(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    let shapes = a
        .to_vec()
        .overlay_as::<i64>(&b.to_vec(), OverlayRule::Xor, FillRule::EvenOdd);
    shapes
        .iter()
        .map(|shape| {
            // The first contour of a shape is its outer boundary, the others are holes.
            let mut contours = shape.iter().map(|c| area(c).abs());
            let outer = contours.next().unwrap_or(0.0);
            outer - contours.sum::<f64>()
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::shapes::Shape;
    use std::f64::consts::{PI, TAU};

    fn circle(r: f64, c: [f64; 2], n: usize) -> Vec<[f64; 2]> {
        Shape::Circle {
            radius: r,
            centre: c,
        }
        .sample(n)
    }

    #[test]
    fn regular_polygon_measures() {
        let n = 64;
        let p = circle(2.0, [1.0, -3.0], n);
        let th = PI / n as f64;
        // Exact area and perimeter of a regular n-gon inscribed in radius 2.
        let a_exact = 0.5 * n as f64 * 4.0 * (2.0 * th).sin();
        let l_exact = 2.0 * n as f64 * 2.0 * th.sin();
        assert!((area(&p) - a_exact).abs() < 1e-13 * a_exact);
        assert!((length(&p) - l_exact).abs() < 1e-13 * l_exact);
        assert!((mesh_ratio(&p) - 1.0).abs() < 1e-12);
        // kappa of a regular n-gon: w.(t_j - t_{j+1}) / |w|^2 = 2 sin(th) / (R sin(2 th) ... )
        // -> 1/R + O(h^2); at n = 64 the relative deviation is below (pi/64)^2.
        for k in curvature(&p) {
            assert!((k - 0.5).abs() < 0.5 * (PI / 64.0).powi(2), "{k}");
        }
    }

    /// The one-pass measure equals `measure` with the maximum over [`curvature`], bit for
    /// bit, NaN (a repeated node) included.
    #[test]
    fn measure_with_curvature_equals_measure_and_the_maximum_of_curvature() {
        let mut polygons: Vec<Vec<[f64; 2]>> = vec![circle(2.0, [1.0, -3.0], 64)];
        for n in [3usize, 5, 17, 64] {
            polygons.push(
                (0..n)
                    .map(|j| {
                        let t = TAU * j as f64 / n as f64;
                        let r = 1.0 + 0.3 * (3.0 * t).cos() + 0.05 * (7.0 * t + 0.4).sin();
                        [r * t.cos(), r * t.sin()]
                    })
                    .collect(),
            );
        }
        let mut repeated = circle(1.0, [0.0, 0.0], 8);
        repeated[3] = repeated[2];
        polygons.push(repeated);
        for p in &polygons {
            // A NaN stays: no later |kappa| compares above it.
            let by_vector = curvature(p).into_iter().fold(0.0f64, |m, k| {
                if k.abs() > m || k.is_nan() {
                    k.abs()
                } else {
                    m
                }
            });
            let two = crate::model::record::measure(p, by_vector);
            let one = measure_with_curvature(p);
            let bits = |d: &crate::model::record::StepDiagnostics<f64>| {
                [d.area, d.length, d.min_edge, d.max_edge, d.max_curvature].map(f64::to_bits)
            };
            assert_eq!(bits(&one), bits(&two), "J = {}", p.len());
        }
        assert!(
            measure_with_curvature(polygons.last().unwrap())
                .max_curvature
                .is_nan()
        );
    }

    #[test]
    fn manifold_distance_of_known_shapes() {
        // Two unit squares offset by (0.5, 0.25): each keeps 1 - 0.5 * 0.75 outside the other.
        let s = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        let t: Vec<[f64; 2]> = s.iter().map(|p| [p[0] + 0.5, p[1] + 0.25]).collect();
        let d = manifold_distance(&s, &t);
        assert!((d - 2.0 * (1.0 - 0.375)).abs() < 1e-12, "{d}");
        // Concentric polygons: the difference is an annulus (a shape with a hole).
        let outer = circle(1.0, [0.0, 0.0], 400);
        let inner = circle(0.9, [0.0, 0.0], 400);
        let d = manifold_distance(&outer, &inner);
        let exact = area(&outer) - area(&inner);
        assert!((d - exact).abs() < 1e-12, "{d} vs {exact}");
        assert_eq!(manifold_distance(&outer, &outer), 0.0);
    }
}
