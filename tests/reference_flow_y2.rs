//! The second approximation flow `Y^[2]`: its defect `O(h^4)`, tangential defect
//! `O(h^6)` and the superconvergence `max_m ||X_h^m - I_h Y^[2](t_m)||_{1,h} = O(h^4)`
//! (`thm:comparison-flow-defects`, eq. `error bound h4`), against `Y^[0]` at `2 / 4 / 2`;
//! and `Y^[0] + h^2 Z` against a direct integration of the truncated flow.
//!
//! The paper's cases (flower and ellipse, `T = 13/128`, `tau = h^2`), `h = 2^-4 .. 2^-7`,
//! reference on `N = 256` collocation points (N = 384 reproduces the flower table to the
//! four printed digits, so the reference errors are far below the tabulated ones).
//! Thresholds: finest-pair rates above 3.7 / 5.4 / 3.7 for `Y^[2]`
//! (claimed 4 / 6 / 4; the pre-asymptotic drift at `h = 2^-7` is ~0.1-0.3 on the flower),
//! and `Y^[0]` within 0.3 of its orders 2 / 4 / 2 — a `Y^[2]` with a wrong coefficient
//! falls back to those.

use bgn_ensemble::Shape;
use bgn_ensemble::paper::reference_flow_y2::*;
use bgn_ensemble::paper::spectral::{PAPER_T, rates};

mod support;
use support::direct::direct_y2;

const LEVELS: [usize; 4] = [16, 32, 64, 128];

fn check_case(name: &str, shape: &Shape) {
    let levels = table(shape, SpectralConfig::default(), &LEVELS, PAPER_T).unwrap();
    let rows = rows(&levels);
    println!("{}", text_table(name, &rows));
    let last = rows[rows.len() - 1];
    let msg = |what: &str, v: f64| format!("{name}: {what} rate {v:.3}\n{}", csv(&rows));
    let rate = |column: &str| last.rate(column).unwrap_or(f64::NAN);
    for (what, column, above) in [
        ("Y2 defect", "defect", 3.7),
        ("Y2 tangential defect", "tangential_defect", 5.4),
        ("Y2 superconvergence", "superconvergence_error", 3.7),
    ] {
        assert!(rate(column) > above, "{}", msg(what, rate(column)));
    }
    for (what, column, p) in [
        ("Y0 defect", "y0_defect", 2.0),
        ("Y0 tangential defect", "y0_tangential_defect", 4.0),
        ("Y0 superconvergence", "y0_superconvergence_error", 2.0),
    ] {
        let v = rate(column);
        assert!((v - p).abs() <= 0.3, "{}", msg(what, v));
    }
    // The O(h^4) defect of Y^[2] is orders of magnitude below the O(h^2) one of Y^[0].
    assert!(
        last.value("defect") < 0.02 * last.value("y0_defect"),
        "{}",
        msg("ratio", 0.0)
    );
}

#[test]
fn y2_orders_on_the_flower() {
    check_case("flower", &Shape::paper_flower());
}

#[test]
fn y2_orders_on_the_ellipse() {
    check_case("ellipse", &Shape::paper_ellipse());
}

/// `Y^[0] + h^2 Z` equals the truncated flow `Y_t = V_0 + h^2 V_2` up to `O(h^4)`: on a
/// coarse grid (N = 48, modes |k| <= 16), where the backward-parabolic part of `alpha_2`
/// (`~ h^2 (1/2 + L^2/12) k^4` against `k^2`) is still dominated for `h <= 2^-5`, both are
/// integrated with the same RK4 steps to `t = 0.01`, and their largest difference falls by
/// 16 per halving of `h` (measured 4.04 / 4.01 / 4.00 on the ellipse, 4.08 / 4.02 / 4.00 on
/// the flower: the next term is `O(h^6)`, a relative `h^2` correction to the rate). At
/// `h = 2^-4` the direct flower run blows up: the ill-posedness the expansion avoids.
#[test]
fn expansion_agrees_with_direct_y2_to_h4() {
    for shape in [Shape::paper_ellipse(), Shape::paper_flower()] {
        let d: Vec<f64> = (6..10)
            .map(|e| direct_y2(&shape, 48, 2f64.powi(-e), 1e-4, 100).unwrap())
            .collect();
        let rates: Vec<f64> = rates(&d)
            .into_iter()
            .skip(1)
            .map(|r| r.unwrap_or(f64::NAN))
            .collect();
        println!("{}: differences {d:?} rates {rates:?}", shape.kind());
        for r in &rates {
            assert!((r - 4.0).abs() <= 0.3, "{}: rates {rates:?}", shape.kind());
        }
    }
    let blow = direct_y2(&Shape::paper_flower(), 48, 2f64.powi(-4), 1e-4, 100);
    assert!(
        matches!(blow, Err(FlowError::BlowUp { .. })),
        "the direct truncated flow at h = 1/16 should blow up: {blow:?}"
    );
}

#[test]
fn csv_columns_start_with_the_headline_quantities() {
    let first = "h,J,defect,defect_rate,tangential_defect,tangential_defect_rate,\
                 superconvergence_error,superconvergence_rate";
    let header = y2_csv_header();
    assert!(header.starts_with(first));
    assert_eq!(header.split(',').count(), 34);
}

/// My `Y^[0]` (the base of `Y^[2]`) against the independent spectral `Y^[0]` of
/// `reference_flow` (another collocation code: complex coefficients, its own CG and
/// de-aliasing), both on N = 256 with RK4 steps of 2^-14, flower to t = 328 * 2^-14 ~ 0.02:
/// the nodes agree to rounding (measured 8.3e-15; the bound 1e-12 leaves room for the
/// different rounding of two codes over 328 steps, while a wrong term in `V_0` or a
/// non-converged time step would show at 1e-6 and above).
#[test]
fn y0_agrees_with_the_paper_reference_flow() {
    use bgn_ensemble::paper::reference_flow::{ReferenceConfig, ReferenceFlow};
    let shape = Shape::paper_flower();
    let tau_f = 2f64.powi(-14);
    let steps = 328;
    let mine = Y2Reference::run(&shape, SpectralConfig::default(), tau_f, steps).unwrap();
    let mut theirs = ReferenceFlow::new(&shape, 1.0, ReferenceConfig::new(256, tau_f)).unwrap();
    theirs.advance_to(steps as f64 * tau_f).unwrap();
    let a = theirs.curve().nodes(64);
    let b: Vec<[f64; 2]> = (0..64).map(|j| mine.y0[steps][4 * j]).collect();
    let diff = a
        .iter()
        .zip(&b)
        .map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]))
        .fold(0.0, f64::max);
    println!("max node difference {diff:.3e}");
    assert!(diff < 1e-12, "Y^[0] implementations differ by {diff:.3e}");
}
