//! Ragged batches of closed polygons, stored flat.
//!
//! All curves of a batch share one coordinate array (`points`, node `j` of curve `i` at
//! `offsets[i] + j`) plus per-curve offsets, so the very same memory is uploaded to the
//! GPU. Curves may have different node counts. This module validates input polygons; it
//! never changes them silently.

use crate::model::error::{CurveProblem, Error, Result};
use crate::model::real::Real;

/// A batch of closed polygons with per-curve node counts.
///
/// ```
/// use bgn_ensemble::{Batch, Shape};
///
/// let mut batch = Batch::new();
/// batch.push(&Shape::Circle { radius: 1.0, centre: [0.0, 0.0] }.sample(3))?;
/// batch.push(&[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])?;
/// assert_eq!((batch.len(), batch.nodes(1)), (2, 4));
/// assert_eq!(batch.offsets(), &[0, 3, 7]);
/// // A clockwise polygon is refused with the curve's index and the reason.
/// let err = batch.push(&[[0.0, 0.0], [0.0, 1.0], [1.0, 1.0]]).unwrap_err();
/// assert!(err.to_string().starts_with("curve 2 is clockwise"));
/// # Ok::<(), bgn_ensemble::Error>(())
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct Batch<T> {
    points: Vec<[T; 2]>,
    offsets: Vec<u32>,
}

impl<T: Real> Default for Batch<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: Real> Batch<T> {
    pub fn new() -> Self {
        Batch {
            points: Vec::new(),
            offsets: vec![0],
        }
    }

    /// Appends a polygon after checking it (see [`validate_polygon`]); the error names the
    /// curve by the index it would have had.
    pub fn push(&mut self, polygon: &[[T; 2]]) -> Result<usize> {
        let as_f64: Vec<[f64; 2]> = polygon.iter().map(|p| [p[0].f64(), p[1].f64()]).collect();
        validate_polygon(&as_f64).map_err(|problem| Error::Curve {
            curve: self.len(),
            problem,
        })?;
        Ok(self.push_unchecked(polygon))
    }

    /// Appends a polygon without any check. For tests that poison a batch on purpose,
    /// and for state that was validated before (resumed runs).
    pub fn push_unchecked(&mut self, polygon: &[[T; 2]]) -> usize {
        self.points.extend_from_slice(polygon);
        let end = u32::try_from(self.points.len()).expect("more than 2^32 nodes in one batch");
        self.offsets.push(end);
        self.len() - 1
    }

    /// Number of curves.
    pub fn len(&self) -> usize {
        self.offsets.len() - 1
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Node count `J` of curve `i`.
    pub fn nodes(&self, i: usize) -> usize {
        (self.offsets[i + 1] - self.offsets[i]) as usize
    }

    /// Total number of nodes of all curves.
    pub fn total_nodes(&self) -> usize {
        self.points.len()
    }

    pub fn curve(&self, i: usize) -> &[[T; 2]] {
        &self.points[self.offsets[i] as usize..self.offsets[i + 1] as usize]
    }

    pub fn curve_mut(&mut self, i: usize) -> &mut [[T; 2]] {
        let (a, b) = (self.offsets[i] as usize, self.offsets[i + 1] as usize);
        &mut self.points[a..b]
    }

    /// All nodes of all curves, curve after curve.
    pub fn points(&self) -> &[[T; 2]] {
        &self.points
    }

    pub fn points_mut(&mut self) -> &mut [[T; 2]] {
        &mut self.points
    }

    /// `offsets[i]..offsets[i + 1]` are the nodes of curve `i`; `offsets.len() == len() + 1`.
    pub fn offsets(&self) -> &[u32] {
        &self.offsets
    }

    pub fn iter(&self) -> impl Iterator<Item = &[[T; 2]]> {
        (0..self.len()).map(move |i| self.curve(i))
    }

    /// The same batch in another precision (rounded to nearest when narrowing).
    pub fn convert<U: Real>(&self) -> Batch<U> {
        Batch {
            points: self
                .points
                .iter()
                .map(|p| [U::of(p[0].f64()), U::of(p[1].f64())])
                .collect(),
            offsets: self.offsets.clone(),
        }
    }
}

/// Signed area `1/2 sum_j X_{j-1} x X_j` (SPEC §3), positive for counterclockwise; summed
/// relative to node 0, so that a polygon far from the origin loses no digits.
pub fn signed_area(p: &[[f64; 2]]) -> f64 {
    let Some(&o) = p.first() else {
        return 0.0;
    };
    previous_and_next(p)
        .map(|(a, b)| (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))
        .sum::<f64>()
        / 2.0
}

/// `(X_{j-1}, X_j)` for j = 0..n, with `X_{-1} = X_{n-1}`: the ends of edge j (SPEC §1),
/// without an index modulo n per node.
fn previous_and_next(p: &[[f64; 2]]) -> impl Iterator<Item = ([f64; 2], [f64; 2])> + '_ {
    let n = p.len();
    p.last()
        .into_iter()
        .chain(&p[..n.saturating_sub(1)])
        .copied()
        .zip(p.iter().copied())
}

/// Reverses the orientation of a polygon in place, keeping node 0 first
/// (`X_j -> X_{-j}`), so a clockwise input becomes counterclockwise.
pub fn reverse_orientation<T: Copy>(p: &mut [[T; 2]]) {
    if p.len() > 1 {
        p[1..].reverse();
    }
}

/// Checks what BGN needs of an initial polygon: at least 3 nodes, finite coordinates,
/// edges of positive length, counterclockwise orientation, and no self-intersection.
pub fn validate_polygon(p: &[[f64; 2]]) -> Result<(), CurveProblem> {
    check_nodes(p)?;
    if let Some((edge_a, edge_b)) = first_self_intersection(p) {
        return Err(CurveProblem::SelfIntersecting { edge_a, edge_b });
    }
    check_orientation(p)
}

/// [`validate_polygon`] for a polygon known to be star-shaped about some centre: its nodes
/// at strictly increasing polar angles about it, once around, consecutive ones less than
/// pi apart (every smooth [`Shape`](crate::model::shapes::Shape) sampled at `2 pi j / J`, `J >= 3`: a
/// circle, a linear image of one, or `r(theta) > 0`). Each edge then lies in its own
/// angular sector, so non-adjacent edges cannot meet (rounding moves a node by an ulp, far
/// less than a sector for `J <= 2^20`), and the sweep for self-intersections, the costliest
/// check, is left out; what rounding can break (a non-finite or repeated node, the
/// orientation) is still checked, in `O(J)`.
pub fn validate_star_shaped(p: &[[f64; 2]]) -> Result<(), CurveProblem> {
    check_nodes(p)?;
    check_orientation(p)
}

/// At least 3 nodes, all finite, and no edge of zero length.
fn check_nodes(p: &[[f64; 2]]) -> Result<(), CurveProblem> {
    let n = p.len();
    if n < 3 {
        return Err(CurveProblem::TooFewNodes { nodes: n });
    }
    if let Some(node) = p
        .iter()
        .position(|q| !(q[0].is_finite() && q[1].is_finite()))
    {
        return Err(CurveProblem::NonFinite {
            node,
            x: p[node][0],
            y: p[node][1],
        });
    }
    // Edge j joins X_{j-1} to X_j (SPEC §1).
    if let Some(edge) = previous_and_next(p).position(|(a, b)| a == b) {
        return Err(CurveProblem::ZeroLengthEdge {
            edge,
            from: (edge + n - 1) % n,
            to: edge,
        });
    }
    Ok(())
}

/// A positive signed area: counterclockwise.
fn check_orientation(p: &[[f64; 2]]) -> Result<(), CurveProblem> {
    let signed_area = signed_area(p);
    // The shoelace sum of J terms, each up to extent^2, is exact to about J eps extent^2:
    // an area below that is zero as far as the coordinates can tell.
    let (lo, hi) = p.iter().fold(
        ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]),
        |(lo, hi), q| {
            (
                [lo[0].min(q[0]), lo[1].min(q[1])],
                [hi[0].max(q[0]), hi[1].max(q[1])],
            )
        },
    );
    let extent = (hi[0] - lo[0]).max(hi[1] - lo[1]);
    if signed_area.abs() <= 4.0 * p.len() as f64 * f64::EPSILON * extent * extent {
        return Err(CurveProblem::Degenerate {
            signed_area,
            extent,
        });
    }
    if signed_area < 0.0 {
        return Err(CurveProblem::Clockwise { signed_area });
    }
    Ok(())
}

/// The first pair of non-adjacent edges that touch or cross, if any.
///
/// Edges are sorted by their smallest x and each is only compared with the edges whose
/// x-range overlaps its own (a sweep over x), so smooth curves cost about `O(J log J)`.
pub fn first_self_intersection(p: &[[f64; 2]]) -> Option<(usize, usize)> {
    let n = p.len();
    let seg = |e: usize| (p[(e + n - 1) % n], p[e]);
    let mut order: Vec<usize> = (0..n).collect();
    let xmin = |e: usize| {
        let (a, b) = seg(e);
        a[0].min(b[0])
    };
    order.sort_by(|&a, &b| xmin(a).total_cmp(&xmin(b)));
    let mut best: Option<(usize, usize)> = None;
    for (k, &e) in order.iter().enumerate() {
        let (a, b) = seg(e);
        let xmax = a[0].max(b[0]);
        for &f in &order[k + 1..] {
            if xmin(f) > xmax {
                break;
            }
            let adjacent = (e + 1) % n == f || (f + 1) % n == e;
            if adjacent {
                continue;
            }
            let (c, d) = seg(f);
            if segments_intersect(a, b, c, d) {
                let pair = (e.min(f), e.max(f));
                if best.is_none_or(|q| pair < q) {
                    best = Some(pair);
                }
            }
        }
    }
    best
}

fn orient(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
}

fn on_segment(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> bool {
    c[0] >= a[0].min(b[0])
        && c[0] <= a[0].max(b[0])
        && c[1] >= a[1].min(b[1])
        && c[1] <= a[1].max(b[1])
}

/// Closed segments `ab` and `cd` share a point (exact orientation signs).
fn segments_intersect(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> bool {
    let d1 = orient(c, d, a);
    let d2 = orient(c, d, b);
    let d3 = orient(a, b, c);
    let d4 = orient(a, b, d);
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    (d1 == 0.0 && on_segment(c, d, a))
        || (d2 == 0.0 && on_segment(c, d, b))
        || (d3 == 0.0 && on_segment(a, b, c))
        || (d4 == 0.0 && on_segment(a, b, d))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> Vec<[f64; 2]> {
        vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]
    }

    /// The star-shaped check finds what rounding can break and accepts every sampled smooth
    /// shape that the full check accepts.
    #[test]
    fn star_shaped_check_agrees_with_the_full_one() {
        use crate::model::shapes::Shape;
        for shape in [
            Shape::Flower {
                radius: 1.0,
                amplitude: 0.9,
                petals: 7,
            },
            Shape::Ellipse { a: 50.0, b: 0.01 },
            Shape::Star {
                seed: 3,
                modes: 8,
                amplitude: 0.95,
            },
        ] {
            for n in [3, 4, 7, 64, 1000] {
                let p = shape.sample(n);
                assert_eq!(validate_star_shaped(&p), Ok(()), "{shape:?} J={n}");
                assert_eq!(validate_polygon(&p), Ok(()), "{shape:?} J={n}");
            }
        }
        let mut cw = square();
        cw.reverse();
        assert!(matches!(
            validate_star_shaped(&cw),
            Err(CurveProblem::Clockwise { .. })
        ));
        let repeated = vec![[0.0, 0.0], [0.0, 0.0], [1.0, 1.0]];
        assert!(matches!(
            validate_star_shaped(&repeated),
            Err(CurveProblem::ZeroLengthEdge { .. })
        ));
    }

    #[test]
    fn ragged_batch_offsets() {
        let mut b = Batch::<f64>::new();
        b.push(&square()).unwrap();
        let tri = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]];
        b.push(&tri).unwrap();
        assert_eq!(b.len(), 2);
        assert_eq!(b.offsets(), &[0, 4, 7]);
        assert_eq!(b.nodes(1), 3);
        assert_eq!(b.curve(1), &tri);
        let f: Batch<f32> = b.convert();
        assert_eq!(f.curve(0)[2], [1.0f32, 1.0]);
    }

    #[test]
    fn bowtie_is_self_intersecting() {
        let bow = [[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]];
        assert!(matches!(
            validate_polygon(&bow),
            Err(CurveProblem::SelfIntersecting { .. })
        ));
    }

    #[test]
    fn reversal_fixes_clockwise() {
        let mut p = square();
        reverse_orientation(&mut p);
        assert!(matches!(
            validate_polygon(&p),
            Err(CurveProblem::Clockwise { .. })
        ));
        reverse_orientation(&mut p);
        assert_eq!(p, square());
        assert!((signed_area(&p) - 1.0).abs() < 1e-15);
    }
}
