//! Initial curves: smooth parametrisations `X_0(rho)`, `rho in [0, 1)`, and their nodal
//! interpolants `X_h^0 = I_h X_0` (node `j` at `rho_j = j / J`, as the paper samples them).
//!
//! Smooth shapes also give their exact derivative `X_0'(rho)`, which the spectral
//! reference flows need for their initial data. A polygon read from a file has no smooth
//! parametrisation and is used as it is.

use std::f64::consts::TAU;

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{Rng, SeedableRng};

/// A smooth closed initial curve, counterclockwise.
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// `c + r (cos 2 pi rho, sin 2 pi rho)`.
    Circle { radius: f64, centre: [f64; 2] },
    /// `(a cos 2 pi rho, b sin 2 pi rho)` (the paper's ellipse is a = 2, b = 1).
    Ellipse { a: f64, b: f64 },
    /// `r (1 + A cos(2 pi k rho)) (cos 2 pi rho, sin 2 pi rho)` (paper: r = 1, A = 0.1, k = 5).
    Flower {
        radius: f64,
        amplitude: f64,
        petals: u32,
    },
    /// Random smooth star-shaped curve: radius `1 + sum_k (a_k cos k theta + b_k sin k theta)`,
    /// `k = 1..=modes`, coefficients drawn from `seed` and scaled so that
    /// `sum_k |(a_k, b_k)| = amplitude < 1`: the radius stays in `[1 - A, 1 + A]`.
    Star {
        seed: u64,
        modes: u32,
        amplitude: f64,
    },
}

impl Shape {
    /// The paper's five-fold flower `(1 + 0.1 cos 10 pi rho)(cos 2 pi rho, sin 2 pi rho)`.
    pub fn paper_flower() -> Shape {
        Shape::Flower {
            radius: 1.0,
            amplitude: 0.1,
            petals: 5,
        }
    }

    /// The paper's ellipse `(2 cos 2 pi rho, sin 2 pi rho)`.
    pub fn paper_ellipse() -> Shape {
        Shape::Ellipse { a: 2.0, b: 1.0 }
    }

    /// The shape's family name as used in sweep files and outputs.
    pub fn kind(&self) -> &'static str {
        match self {
            Shape::Circle { .. } => "circle",
            Shape::Ellipse { .. } => "ellipse",
            Shape::Flower { .. } => "flower",
            Shape::Star { .. } => "star",
        }
    }

    /// Checks the parameters; the message names the parameter.
    pub fn check(&self) -> std::result::Result<(), String> {
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("{name} = {v} must be finite and > 0"))
            }
        };
        match *self {
            Shape::Circle { radius, centre } => {
                positive("radius", radius)?;
                if !(centre[0].is_finite() && centre[1].is_finite()) {
                    return Err(format!("centre = {centre:?} must be finite"));
                }
                Ok(())
            }
            Shape::Ellipse { a, b } => {
                positive("a", a)?;
                positive("b", b)
            }
            Shape::Flower {
                radius,
                amplitude,
                petals,
            } => {
                positive("radius", radius)?;
                if !(amplitude.is_finite() && amplitude.abs() < 1.0) {
                    return Err(format!(
                        "amplitude = {amplitude} must satisfy |amplitude| < 1 (else the radius \
                         vanishes)"
                    ));
                }
                if petals == 0 {
                    return Err("petals = 0 must be at least 1".into());
                }
                Ok(())
            }
            Shape::Star {
                modes, amplitude, ..
            } => {
                if !(amplitude.is_finite() && (0.0..1.0).contains(&amplitude)) {
                    return Err(format!(
                        "amplitude = {amplitude} must lie in [0, 1) so the curve stays \
                         star-shaped"
                    ));
                }
                if modes == 0 {
                    return Err("modes = 0 must be at least 1".into());
                }
                Ok(())
            }
        }
    }

    /// Point `X_0(rho)` and derivative `X_0'(rho)`.
    pub fn eval(&self, rho: f64) -> ([f64; 2], [f64; 2]) {
        self.eval_with(rho, &self.star_coefficients())
    }

    /// [`Shape::eval`] with a star's Fourier coefficients computed once by the caller
    /// (`coeffs` is ignored by the other shapes).
    fn eval_with(&self, rho: f64, coeffs: &[(f64, f64)]) -> ([f64; 2], [f64; 2]) {
        let th = TAU * rho;
        let (s, c) = th.sin_cos();
        match *self {
            Shape::Circle { radius, centre } => (
                [centre[0] + radius * c, centre[1] + radius * s],
                [-TAU * radius * s, TAU * radius * c],
            ),
            Shape::Ellipse { a, b } => ([a * c, b * s], [-TAU * a * s, TAU * b * c]),
            Shape::Flower {
                radius,
                amplitude,
                petals,
            } => {
                let k = petals as f64;
                let r = radius * (1.0 + amplitude * (k * th).cos());
                let dr = -radius * amplitude * k * TAU * (k * th).sin();
                polar(r, dr, c, s)
            }
            Shape::Star { .. } => {
                let mut r = 1.0;
                let mut dr = 0.0;
                for (m, (a, b)) in coeffs.iter().enumerate() {
                    let k = (m + 1) as f64;
                    let (sk, ck) = (k * th).sin_cos();
                    r += a * ck + b * sk;
                    dr += k * TAU * (-a * sk + b * ck);
                }
                polar(r, dr, c, s)
            }
        }
    }

    /// The nodal interpolant: node `j` at `rho_j = j / nodes`.
    pub fn sample(&self, nodes: usize) -> Vec<[f64; 2]> {
        // A star's coefficients once per polygon, not once per node (a seeded generator).
        let coeffs = self.star_coefficients();
        if let Shape::Star { .. } = self
            && let Some(p) = star_from_table(nodes, &coeffs)
        {
            return p;
        }
        (0..nodes)
            .map(|j| self.eval_with(j as f64 / nodes as f64, &coeffs).0)
            .collect()
    }

    /// Fourier coefficients `(a_k, b_k)`, `k = 1..=modes`, of a star's radius.
    ///
    /// Raw coefficients are uniform in `[-1, 1]` with a `1/k^2` decay (a smooth shape), then
    /// scaled so that their magnitudes add up to `amplitude`.
    pub fn star_coefficients(&self) -> Vec<(f64, f64)> {
        let Shape::Star {
            seed,
            modes,
            amplitude,
        } = *self
        else {
            return Vec::new();
        };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut uniform = || (rng.next_u64() >> 11) as f64 * (2.0 / (1u64 << 53) as f64) - 1.0;
        let raw: Vec<(f64, f64)> = (1..=modes)
            .map(|k| {
                let w = 1.0 / (k as f64 * k as f64);
                (w * uniform(), w * uniform())
            })
            .collect();
        let total: f64 = raw.iter().map(|(a, b)| a.hypot(*b)).sum();
        if total == 0.0 {
            return raw;
        }
        raw.iter()
            .map(|(a, b)| (a * amplitude / total, b * amplitude / total))
            .collect()
    }
}

/// The sines and cosines a star's nodes need, `sin_cos(k theta_j)` for `k = 0..=modes`
/// (`k = 0` stands for `theta_j` itself) at `theta_j = 2 pi j / nodes`: the same for every
/// star with that many nodes, so a sweep of a million stars computes them once per thread
/// instead of `nodes (modes + 1)` times per curve (they were most of its loading time).
/// Each value is computed by the very expression [`Shape::eval_with`] uses, so a polygon
/// sampled from the table has the same bits as one sampled directly (a test checks it).
struct StarTrig {
    nodes: usize,
    modes: usize,
    /// `(sin, cos)` of `k theta_j` at `j * (modes + 1) + k`.
    sc: Vec<(f64, f64)>,
}

impl StarTrig {
    fn new(nodes: usize, modes: usize) -> Self {
        let mut sc = Vec::with_capacity(nodes * (modes + 1));
        for j in 0..nodes {
            let th = TAU * (j as f64 / nodes as f64);
            sc.push(th.sin_cos());
            for m in 0..modes {
                let k = (m + 1) as f64;
                sc.push((k * th).sin_cos());
            }
        }
        StarTrig { nodes, modes, sc }
    }
}

/// Tables kept per thread (the sweep's loader samples on rayon's threads): a few node
/// counts, each at most [`STAR_TRIG_MAX`] entries (a larger star is sampled directly).
const STAR_TRIG_TABLES: usize = 4;
const STAR_TRIG_MAX: usize = 1 << 16;

thread_local! {
    static STAR_TRIG: std::cell::RefCell<Vec<StarTrig>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// A star's nodal interpolant from the thread's [`StarTrig`] table, or `None` when the
/// table would be too large.
fn star_from_table(nodes: usize, coeffs: &[(f64, f64)]) -> Option<Vec<[f64; 2]>> {
    let modes = coeffs.len();
    if nodes.saturating_mul(modes + 1) > STAR_TRIG_MAX {
        return None;
    }
    STAR_TRIG.with(|tables| {
        let mut tables = tables.borrow_mut();
        let at = match tables
            .iter()
            .position(|t| t.nodes == nodes && t.modes >= modes)
        {
            Some(at) => at,
            None => {
                tables.retain(|t| t.nodes != nodes);
                if tables.len() == STAR_TRIG_TABLES {
                    tables.remove(0);
                }
                tables.push(StarTrig::new(nodes, modes));
                tables.len() - 1
            }
        };
        let t = &tables[at];
        let row = t.modes + 1;
        Some(
            t.sc.chunks_exact(row)
                .map(|sc| {
                    let (s, c) = sc[0];
                    // As in `eval_with`: the same terms added in the same order.
                    let mut r = 1.0;
                    for ((a, b), &(sk, ck)) in coeffs.iter().zip(&sc[1..]) {
                        r += a * ck + b * sk;
                    }
                    [r * c, r * s]
                })
                .collect(),
        )
    })
}

fn polar(r: f64, dr: f64, c: f64, s: f64) -> ([f64; 2], [f64; 2]) {
    ([r * c, r * s], [dr * c - TAU * r * s, dr * s + TAU * r * c])
}

/// Polygon files now live in [`crate::model::polygon_file`] (their rules are its module
/// doc); re-exported here for the callers that read a file curve as one of the shapes.
pub use crate::model::polygon_file::{parse_polygon_csv, read_polygon_csv};

#[cfg(test)]
mod tests {
    use super::*;

    /// A star sampled through the per-thread table has the bits of one sampled node by
    /// node with `eval`, whatever order the node counts and mode counts come in (tables
    /// are reused, replaced by one with more modes, evicted), and beyond the table's size.
    #[test]
    fn star_samples_from_the_table_equal_direct_evaluation() {
        let cases = [
            (64, 4),
            (128, 6),
            (64, 2),
            (64, 8),
            (7, 1),
            (192, 4),
            (3, 5),
            (64, 4),
        ];
        let big = STAR_TRIG_MAX / 4 + 1;
        for (seed, &(nodes, modes)) in cases.iter().chain(&[(big, 3)]).enumerate() {
            let star = Shape::Star {
                seed: seed as u64,
                modes: modes as u32,
                amplitude: 0.4,
            };
            let direct: Vec<[f64; 2]> = (0..nodes)
                .map(|j| star.eval(j as f64 / nodes as f64).0)
                .collect();
            let sampled = star.sample(nodes);
            assert!(
                sampled
                    .iter()
                    .zip(&direct)
                    .all(|(a, b)| a[0].to_bits() == b[0].to_bits()
                        && a[1].to_bits() == b[1].to_bits()),
                "J = {nodes}, modes = {modes}: the table changed a bit"
            );
        }
    }

    /// The analytic derivative of every shape agrees with a centred difference.
    #[test]
    fn derivatives_match_finite_differences() {
        let shapes = [
            Shape::Circle {
                radius: 1.5,
                centre: [0.3, -1.0],
            },
            Shape::paper_ellipse(),
            Shape::paper_flower(),
            Shape::Star {
                seed: 7,
                modes: 4,
                amplitude: 0.3,
            },
        ];
        let h = 1e-5;
        for s in &shapes {
            for k in 0..13 {
                let rho = k as f64 / 13.0;
                let (_, d) = s.eval(rho);
                let (p, _) = s.eval(rho + h);
                let (m, _) = s.eval(rho - h);
                for c in 0..2 {
                    let fd = (p[c] - m[c]) / (2.0 * h);
                    // Centred difference error ~ h^2 |X'''| / 6 <= 1e-10 * (2 pi)^3 * 50.
                    assert!(
                        (fd - d[c]).abs() < 2e-6,
                        "{s:?} rho={rho}: {fd} vs {}",
                        d[c]
                    );
                }
            }
        }
    }

    #[test]
    fn star_radius_stays_within_amplitude() {
        let s = Shape::Star {
            seed: 3,
            modes: 6,
            amplitude: 0.4,
        };
        let total: f64 = s.star_coefficients().iter().map(|(a, b)| a.hypot(*b)).sum();
        assert!((total - 0.4).abs() < 1e-12);
        for p in s.sample(500) {
            let r = p[0].hypot(p[1]);
            assert!((0.6 - 1e-12..=1.4 + 1e-12).contains(&r));
        }
        // The same seed gives the same curve, another seed another one.
        assert_eq!(s.sample(8), s.sample(8));
        let t = Shape::Star {
            seed: 4,
            modes: 6,
            amplitude: 0.4,
        };
        assert_ne!(s.sample(8), t.sample(8));
    }

    /// The re-exported parser keeps the old behaviour that was right (the rest is tested
    /// in `polygon_file`).
    #[test]
    fn csv_with_header_and_errors() {
        let p = parse_polygon_csv("x,y\n0,0\n1,0\n\n# c\n0,1\n").unwrap();
        assert_eq!(p, vec![[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]);
        let e = parse_polygon_csv("0,0\n1,zero\n").unwrap_err().to_string();
        assert!(e.contains("line 2"), "{e}");
        let e = parse_polygon_csv("0,0,3\n").unwrap_err().to_string();
        assert!(e.contains("3 fields"), "{e}");
        // What the old parser skipped silently as a header is now an error.
        let e = parse_polygon_csv("px,py\n0,0\n").unwrap_err().to_string();
        assert!(e.starts_with("line 1: `px,py`"), "{e}");
    }
}
