//! The paper's experiment against mathematics: the reference flow against the
//! exact circle, the measures against closed forms, and BGN's observed orders against the
//! claims of the paper (Theorem `thm:main2`, eq. `zeroth-comparison-defects`, Theorem
//! `thm:main`). CI runs `h = 2^-4 .. 2^-6` (the full table is `bgn paper`).

use std::f64::consts::{PI, TAU};
use std::sync::OnceLock;

use bgn_ensemble::Shape;
use bgn_ensemble::model::diagnostics;
use bgn_ensemble::paper::measures::{self, Residuals};
use bgn_ensemble::paper::reference_flow::{ReferenceConfig, ReferenceFlow, Spectral, circle_exact};
use bgn_ensemble::paper::tables::{self, COLUMNS, Case, PaperConfig, PaperError, PaperResult};

const DEFECT: usize = 0;
const TAN_DEFECT: usize = 1;
const L2: usize = 2;
const H1: usize = 3;
const MD: usize = 8;

fn config(case: Case, lambda: f64, reference_lambda: Option<f64>) -> PaperConfig {
    PaperConfig {
        lambda,
        reference_lambda,
        levels: (4, 6),
        ..PaperConfig::paper(case)
    }
}

fn cached(cell: &'static OnceLock<PaperResult>, cfg: PaperConfig) -> &'static PaperResult {
    cell.get_or_init(|| tables::run(&cfg).unwrap_or_else(|e| panic!("{e}")))
}

fn flower() -> &'static PaperResult {
    static C: OnceLock<PaperResult> = OnceLock::new();
    cached(&C, config(Case::Flower, 1.0, None))
}

fn ellipse() -> &'static PaperResult {
    static C: OnceLock<PaperResult> = OnceLock::new();
    cached(&C, config(Case::Ellipse, 1.0, None))
}

fn circle() -> &'static PaperResult {
    static C: OnceLock<PaperResult> = OnceLock::new();
    cached(&C, config(Case::Circle, 1.0, None))
}

/// The observed order of column `c` between the two finest levels.
fn finest_rate(r: &PaperResult, c: usize) -> f64 {
    r.rates(c).last().copied().flatten().expect("two levels")
}

fn assert_rate(r: &PaperResult, c: usize, expected: f64, within: f64) {
    let rate = finest_rate(r, c);
    assert!(
        (rate - expected).abs() <= within,
        "{} {}: rate {rate:.3} at the finest pair, expected {expected} +- {within}; column {:?}",
        r.config.case.name(),
        COLUMNS[c].0,
        r.rows.iter().map(|row| row.values[c]).collect::<Vec<_>>()
    );
}

#[test]
fn circle_reference_equals_the_exact_solution() {
    // A uniformly parametrised circle has beta_0 = 0 and R(t) = sqrt(R0^2 - 2t).
    let (r0, c) = (1.3, [0.4, -0.2]);
    let shape = Shape::Circle {
        radius: r0,
        centre: c,
    };
    let mut f = ReferenceFlow::new(&shape, 1.0, ReferenceConfig::new(48, 2f64.powi(-14))).unwrap();
    for t in [0.05, 0.3] {
        f.advance_to(t).unwrap();
        let exact = circle_exact(r0, c, t, 16);
        // RK4 on R' = -1/R with dt = 2^-14: local error ~ dt^5 |R^(5)| / 120 ~ 1e-22,
        // so only rounding is left: ~eps per step on coefficients of size 1, a few 1e-16
        // after 5000 steps, summed over 33 coefficients.
        let d = f.curve().sup_distance(&exact);
        assert!(d < 1e-13, "t = {t}: |Y - Y_exact| <= {d:e}");
        // Y_t = -kappa n = -(1/R) e^{2 pi i rho}: the k = 1 coefficient is -1/R(t).
        let v = f.velocity().unwrap();
        let r = (r0 * r0 - 2.0 * t).sqrt();
        assert!((v.coeff(1).re + 1.0 / r).abs() < 1e-13, "{:?}", v.coeff(1));
        let rest: f64 = (-16..=16)
            .filter(|&k| k != 1)
            .map(|k| v.coeff(k).norm())
            .sum();
        assert!(rest < 1e-13, "other velocity coefficients {rest:e}");
    }
}

/// `sum_{k >= 2} (-1)^k D^{2k} c_k` for coefficients `c(k)`: the closed forms below cancel
/// to `O(D^4)`, so they are summed as series (exact coefficients, no cancellation).
fn series(d: f64, c: impl Fn(u32) -> f64) -> f64 {
    (2..40)
        .map(|k| (-1f64).powi(k as i32) * d.powi(2 * k as i32) * c(k))
        .sum()
}

fn factorial(n: u32) -> f64 {
    (1..=n).map(f64::from).product()
}

#[test]
fn error_norms_of_an_inscribed_polygon_match_closed_forms() {
    // X_h = I_h Y for a circle of radius R. With D = 2 pi / J and the chord
    // a(s) = (1 - s) + s e^{iD} - e^{isD} (in units of R), per interval:
    // int_0^1 |a|^2 ds = 5/3 + cos(D)/3 - 4 (1 - cos D) / D^2, and
    // int |e_rho|^2 drho = R^2 J^2 (D^2 - 2 (1 - cos D)) over the whole curve.
    let r = 0.8;
    for j in [8usize, 16, 40] {
        let y = Spectral::circle(r, [0.1, 0.2], 4);
        let x = Shape::Circle {
            radius: r,
            centre: [0.1, 0.2],
        }
        .sample(j);
        let d = TAU / j as f64;
        let a2 = series(d, |k| {
            1.0 / (3.0 * factorial(2 * k)) - 4.0 / factorial(2 * k + 2)
        });
        let l2p = r * a2.sqrt();
        let h1s2 = r * r * (j * j) as f64 * series(d, |k| 2.0 / factorial(2 * k));
        let g = TAU * r; // |Y_rho|, constant
        let n = measures::error_norms(&x, &y, measures::GAUSS_POINTS);
        // The computed norms are sums of squares of e <= R D^2 / 8 formed from O(1)
        // numbers (nodes from sin/cos, Y by FFT), ~eps / (R D^2 / 8) = 1e-14 relative at
        // J = 40; 3.6e-14 was measured at J = 8, 1.2e-14 at J = 40. Allow 1e-13.
        let tol = 1e-13;
        let close = |a: f64, b: f64, what: &str| {
            assert!((a - b).abs() <= tol * b, "J = {j} {what}: {a:e} vs {b:e}")
        };
        close(n.l2_param, l2p, "L2(I)");
        close(n.l2, l2p * g.sqrt(), "L2(Gamma)");
        close(n.h1, (h1s2 / g).sqrt(), "H1(Gamma)");
        close(n.h1_param, (l2p * l2p + h1s2).sqrt(), "H1(I)");
    }
}

#[test]
fn gauss_quadrature_is_converged_for_the_flower() {
    // BGN-like data: the flower's interpolant moved by a smooth O(h^2) field.
    let y = ReferenceFlow::new(&Shape::paper_flower(), 1.0, ReferenceConfig::new(96, 1e-5))
        .unwrap()
        .curve();
    let j = 64;
    let x: Vec<[f64; 2]> = y
        .nodes(j)
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let s = (TAU * 3.0 * i as f64 / j as f64).sin();
            [p[0] + 1e-3 * s, p[1] - 2e-3 * s]
        })
        .collect();
    let a = measures::error_norms(&x, &y, measures::GAUSS_POINTS);
    let b = measures::error_norms(&x, &y, 10);
    for (u, v) in [
        (a.l2, b.l2),
        (a.h1, b.h1),
        (a.l2_param, b.l2_param),
        (a.h1_param, b.h1_param),
    ] {
        // 6 points are exact to degree 11 on each interval; the integrand's Taylor tail
        // beyond that is ~ (2 pi 6 h)^12 / 12! ~ 1e-14 relative.
        assert!((u - v).abs() <= 1e-12 * v, "{u:e} vs {v:e}");
    }
}

#[test]
fn defect_of_a_regular_polygon_matches_the_closed_form() {
    // Y = unit-speed... a circle of radius R at rest in time, v = -kappa n = -n / R. For
    // the regular J-gon, c = 2 R sin(D/2), every r_j is normal with
    // r_j = 2 sin(D/2) (sin^2(D/2) - tau / R^2) n_j (mass, t_j - t_{j+1} and tau K v),
    // and the tangential part vanishes by symmetry.
    let r = 1.7;
    for j in [16usize, 64, 256] {
        let y = Spectral::circle(r, [0.0, 0.5], 4);
        let d = TAU / j as f64;
        let tau = 0.7 / (j * j) as f64;
        let v: Vec<[f64; 2]> = (0..j)
            .map(|i| {
                let th = TAU * i as f64 / j as f64;
                [-th.cos() / r, -th.sin() / r]
            })
            .collect();
        let res = Residuals::new(&y, &v, tau);
        let rj = 2.0 * (0.5 * d).sin() * ((0.5 * d).sin().powi(2) - tau / (r * r));
        let c = 2.0 * r * (0.5 * d).sin();
        let published = (j as f64 * rj * rj / c).sqrt();
        let literal = (j as f64 * j as f64 * rj * rj).sqrt();
        let (p, pt) = res.published();
        let (l, lt) = res.literal();
        // r_j ~ h^3 is formed from O(h) terms: relative rounding ~ eps / h^2 ~ 1e-11.
        let tol = 1e-16 * (j * j) as f64;
        assert!(
            (p - published).abs() <= tol * published,
            "J={j}: {p:e} vs {published:e}"
        );
        assert!(
            (l - literal).abs() <= tol * literal,
            "J={j}: {l:e} vs {literal:e}"
        );
        assert!(
            pt < 1e-12 * p && lt < 1e-12 * l,
            "J={j}: tangential {pt:e}, {lt:e}"
        );
    }
}

#[test]
fn manifold_distance_of_an_inscribed_polygon_is_the_missing_area() {
    // The inscribed regular J-gon lies inside the circle: |Omega Δ Omega_h| = pi R^2 -
    // (J/2) R^2 sin(2 pi / J).
    let r = 1.2;
    for j in [16usize, 64, 256] {
        let y = Spectral::circle(r, [0.3, 0.0], 4);
        let x = Shape::Circle {
            radius: r,
            centre: [0.3, 0.0],
        }
        .sample(j);
        let exact = PI * r * r - 0.5 * j as f64 * r * r * (TAU / j as f64).sin();
        let d = measures::manifold_distance(&x, &y, 16);
        // The offset reference polygon on M = 16 J nodes (angle th = 2 pi / M, radius
        // R (1 + th^2 / 12)) encloses pi R^2 (1 - th^4 / 80 + ...), while exact ~
        // pi R^2 D^2 / 6 (D = 2 pi / J): relative error ~ 0.075 D^2 / 16^4; allow 2x.
        let dd = TAU / j as f64;
        let tol = 0.15 * dd * dd / 16f64.powi(4);
        assert!(
            (d - exact).abs() <= tol * exact,
            "J={j}: {d:e} vs {exact:e}"
        );
        // An inscribed reference polygon would be off by (1/16)^2 = 4e-3 relative.
        let plain = diagnostics::manifold_distance(&x, &y.nodes(16 * j));
        assert!((plain - exact).abs() > 1e-3 * exact);
    }
    // The exact area of a band-limited curve: the flower encloses pi (1 + 0.1^2 / 2).
    let y = ReferenceFlow::new(&Shape::paper_flower(), 1.0, ReferenceConfig::new(48, 1e-5))
        .unwrap()
        .curve();
    assert!((measures::spectral_area(&y) - PI * 1.005).abs() < 1e-14);
}

#[test]
fn circle_bgn_converges_with_rates_2_and_1() {
    let r = circle();
    assert_rate(r, L2, 2.0, 0.05);
    assert_rate(r, H1, 1.0, 0.05);
    assert_rate(r, MD, 2.0, 0.05);
}

/// The orders the paper claims for BGN against `Y^[0]` (flower and ellipse alike).
fn assert_paper_rates(r: &PaperResult) {
    for (c, expected, within) in [
        (L2, 2.0, 0.1),
        (H1, 1.0, 0.1),
        (DEFECT, 2.0, 0.1),
        (TAN_DEFECT, 4.0, 0.3),
        (MD, 2.0, 0.1),
    ] {
        assert_rate(r, c, expected, within);
    }
}

#[test]
fn flower_rates_match_the_paper() {
    assert_paper_rates(flower());
}

#[test]
fn ellipse_rates_match_the_paper() {
    assert_paper_rates(ellipse());
}

#[test]
fn reference_error_is_far_below_every_measured_quantity() {
    for r in [flower(), ellipse()] {
        for row in &r.rows {
            // Every column but the area-law error, which does not use the reference.
            for (c, (name, _, _)) in COLUMNS.iter().enumerate().filter(|(c, _)| *c != 9) {
                let (v, e) = (row.values[c], row.reference_error[c]);
                assert!(
                    e <= 1e-9 * v,
                    "{} h = 2^-{} {name}: reference error {e:e} vs {v:e}",
                    r.config.case.name(),
                    row.level
                );
            }
        }
        // The positions themselves: both companion runs agree to a few 1e-14.
        let est = r.reference.estimate;
        assert!(est.position() < 1e-12, "{est:?}");
    }
}

#[test]
fn a_coarse_reference_is_refused() {
    // N = 24 keeps |k| <= 8: the initial flower (modes -4, 1, 6) fits, its evolution does
    // not, and the companion on 36 points disagrees far above 1e-9 of the errors.
    let cfg = PaperConfig {
        reference_modes: 24,
        levels: (4, 5),
        ..PaperConfig::paper(Case::Flower)
    };
    match tables::run(&cfg) {
        Err(PaperError::ReferenceNotConverged {
            estimate, value, ..
        }) => {
            assert!(estimate > 1e-9 * value)
        }
        Err(e) => panic!("unexpected error {e}"),
        Ok(_) => panic!("a 24-point reference was accepted"),
    }
}

#[test]
fn tangential_motion_depends_on_lambda() {
    for lambda in [0.25, 4.0] {
        let own = tables::run(&config(Case::Flower, lambda, None)).unwrap();
        assert_rate(&own, L2, 2.0, 0.1);
        // Against the lambda = 1 reference the parametrisations drift apart by O(1)
        // tangentially: the error stalls.
        let other = tables::run(&config(Case::Flower, lambda, Some(1.0))).unwrap();
        let rate = finest_rate(&other, L2);
        let (e_own, e_other) = (
            own.rows.last().unwrap().values[L2],
            other.rows.last().unwrap().values[L2],
        );
        assert!(
            rate < 1.0 && e_other > 2.0 * e_own,
            "lambda = {lambda}: against the lambda = 1 reference rate {rate:.2}, \
             error {e_other:e} vs {e_own:e}"
        );
    }
}

#[test]
fn outputs_have_the_published_columns() {
    let r = circle();
    let csv = r.csv();
    let header = csv.lines().next().unwrap();
    assert!(
        header.starts_with(
            "h,J,defect,defect_rate,tangential_defect,tangential_defect_rate,l2_error,l2_rate,\
             h1_error,h1_rate,"
        ),
        "{header}"
    );
    assert_eq!(csv.lines().count(), 1 + r.rows.len());
    let json = r.json();
    assert_eq!(json["rows"].as_array().unwrap().len(), r.rows.len());
    assert!(json["rows"][1]["l2_rate"].as_f64().unwrap() > 1.9);
    let table = r.table();
    assert!(table.contains("tangential defect") && table.contains("2^-6"));
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("circle.svg");
    r.plot_svg(&svg).unwrap();
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.contains("<svg") && text.contains("slope 4"));
}
