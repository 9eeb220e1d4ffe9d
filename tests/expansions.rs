//! The expansion lemmas of the paper's Section 4, checked one by one.
//!
//! Each lemma claims `discrete quantity = expansion + O(h^p)` in a stated norm. For every
//! lemma the remainder is measured at `J = 2^4 .. 2^8` on two smooth, non-uniformly
//! parametrised curves (the paper's five-fold flower and a random smooth star) and the
//! observed rate `log2(e_{2h}/e_h)` at the finest pair is required to be `p` within 0.3
//! (the next term of the expansion is two orders higher, so at
//! `J = 256`, where `(2 pi k h)^2 <= 0.02` for the flower's highest mode `k = 6`, the
//! pre-asymptotic drift of the rate is a few hundredths) and to drop to `p - 2` within 0.3
//! when the lemma's highest correction term is left out (which shows the term is right: a
//! wrong term leaves an `O(h^{p-2})` remainder).
//!
//! Remainders of weak statements (`<= C h^p ||phi_h||_{0,h}`) are measured in the dual norm
//! `(sum_j |r_j|^2 / h)^{1/2}`, pointwise ones (`L^infty`) as the maximum over the nodes.
//! The smallest measured remainder (`1.6e-9` for the O(h^6) ones at J = 256, nodal values
//! ~1e-12) is far above rounding: nodal differences are formed in Fourier space without
//! cancellation (see `tests/support/lemmas.rs`), so the rounding of a nodal residual is ~1e-16
//! times its O(h^3) size.

use std::f64::consts::PI;

use bgn_ensemble::Shape;
use bgn_ensemble::paper::expansions::*;
use bgn_ensemble::paper::spectral::{V2, rates};

mod support;
use support::lemmas::*;

/// Fine grid: a multiple of every J, and it resolves the curves' analytic fields to
/// rounding (the remainders agree with N = 1024 to many digits).
const N: usize = 2048;
const LEVELS: [usize; 5] = [16, 32, 64, 128, 256];
const TOL: f64 = 0.3;

/// The random smooth star of the checks (six modes, amplitude 0.3).
fn star() -> Shape {
    Shape::Star {
        seed: 20261212,
        modes: 6,
        amplitude: 0.3,
    }
}

fn curves() -> Vec<(String, SmoothCurve)> {
    let star = star();
    let star2 = Shape::Star {
        seed: 99,
        modes: 5,
        amplitude: 0.25,
    };
    [
        ("flower".to_string(), Shape::paper_flower()),
        ("star(20261212)".to_string(), star),
        ("star(99)".to_string(), star2),
    ]
    .into_iter()
    .map(|(name, s)| (name, SmoothCurve::from_shape(&s, N)))
    .collect()
}

/// A smooth vector field with normal and tangential parts of every size on these curves.
fn test_field() -> Vec<V2> {
    (0..N)
        .map(|i| {
            let th = 2.0 * PI * i as f64 / N as f64;
            [
                th.sin() + 0.5 * (3.0 * th).cos(),
                (2.0 * th).cos() - 0.3 * th.sin() + 0.1 * (4.0 * th).sin(),
            ]
        })
        .collect()
}

fn sci(v: &[f64]) -> String {
    let parts: Vec<String> = v.iter().map(|x| format!("{x:.3e}")).collect();
    format!("[{}]", parts.join(", "))
}

/// The observed rate at the finest pair (NaN where a remainder is not positive, which
/// fails every check).
fn finest_rate(e: &[f64]) -> f64 {
    rates(e).last().copied().flatten().unwrap_or(f64::NAN)
}

/// [`check`] of `lemma` on every test curve, with the remainders `at(curve, J)`.
fn check_lemma(lemma: &str, claimed: f64, at: impl Fn(&SmoothCurve, usize) -> Remainders) {
    for (name, c) in curves() {
        let r: Vec<_> = LEVELS.iter().map(|&j| at(&c, j)).collect();
        check(lemma, &name, claimed, &r);
    }
}

/// [`check_lemma`] of a lemma about a smooth vector field `u`, with the [`test_field`].
fn check_field_lemma(
    lemma: &str,
    claimed: f64,
    at: impl Fn(&SmoothCurve, &[V2], usize) -> Remainders,
) {
    let u = test_field();
    check_lemma(lemma, claimed, |c, j| at(c, &u, j));
}

/// Asserts the finest-pair rates: `claimed` with the full expansion, `claimed - 2` without
/// its highest term. Prints the table (`cargo test -- --nocapture`).
fn check(lemma: &str, curve: &str, claimed: f64, r: &[Remainders]) {
    let full: Vec<f64> = r.iter().map(|x| x.full).collect();
    let trunc: Vec<f64> = r.iter().map(|x| x.truncated).collect();
    let (rf, rt) = (rates(&full), rates(&trunc));
    println!("{lemma} on {curve}:");
    let rate = |r: Option<f64>| r.map_or("-".to_string(), |r| format!("{r:.2}"));
    for (k, x) in r.iter().enumerate() {
        println!(
            "  J={:4}  full {:.3e} ({})  truncated {:.3e} ({})",
            x.nodes,
            x.full,
            rate(rf[k]),
            x.truncated,
            rate(rt[k])
        );
    }
    let (a, b) = (finest_rate(&full), finest_rate(&trunc));
    assert!(
        (a - claimed).abs() <= TOL,
        "{lemma} on {curve}: remainder rate {a:.3}, claimed {claimed}; remainders {}",
        sci(&full)
    );
    assert!(
        (b - (claimed - 2.0)).abs() <= TOL,
        "{lemma} on {curve}: without the correction the rate is {b:.3}, expected {}; \
         remainders {}",
        claimed - 2.0,
        sci(&trunc)
    );
}

#[test]
fn lemma_weakquadrature_interval_mass() {
    for (name, c) in curves() {
        // A curve-dependent smooth f: L kappa (any W^{4,inf} function will do).
        let f: Vec<f64> = (0..N).map(|i| c.f.l[i] * c.f.kappa[i]).collect();
        let r: Vec<_> = LEVELS
            .iter()
            .map(|&j| interval_mass(&c.grid, &f, j))
            .collect();
        check(
            "lem:weakquadrature (interval-mass-expansion)",
            &name,
            4.0,
            &r,
        );
    }
}

#[test]
fn lemma_frameexpansion_nodal_normal_and_tangent() {
    for (name, c) in curves() {
        let r: Vec<_> = LEVELS.iter().map(|&j| frame(&c, j)).collect();
        let nt: Vec<_> = r.iter().map(|x| x.0).collect();
        let t: Vec<_> = r.iter().map(|x| x.1).collect();
        check(
            "lem:frameexpansion (nodal-frame-expansion, N~_h)",
            &name,
            4.0,
            &nt,
        );
        check(
            "lem:frameexpansion (nodal-tangent-expansion, T_h)",
            &name,
            4.0,
            &t,
        );
    }
}

#[test]
fn lemma_mass_lumping() {
    check_field_lemma(
        "lem:weakquadrature, mass-lumping (mass-expansion)",
        4.0,
        mass_lumping,
    );
}

#[test]
fn lemma_weakflux_stiffness() {
    check_field_lemma("lem:weakflux (stiffness-expansion)", 4.0, stiffness);
    // The same with u = Y, the case the defect uses.
    check_lemma("lem:weakflux (stiffness-expansion, u = Y)", 4.0, |c, j| {
        stiffness(c, &c.f.y, j)
    });
}

#[test]
fn lemma_tangentexpansion_s4() {
    check_lemma(
        "lem:tangentexpansion (tangential-geometric-expansion, S_4)",
        6.0,
        tangential_geometric,
    );
}

#[test]
fn lemma_tangentflux_s2() {
    check_field_lemma(
        "lem:tangentflux (tangential-stiffness-expansion, S_2)",
        4.0,
        tangential_stiffness,
    );
}

#[test]
fn lemma_general_defect_expansion() {
    let shapes = [
        ("flower", Shape::paper_flower()),
        ("star(20261212)", star()),
    ];
    for (name, s) in shapes {
        let flow = PolynomialFlow::from_shape(&s, N);
        for t in [0.0, 0.05] {
            let r: Vec<_> = LEVELS
                .iter()
                .map(|&j| general_defect(&flow, N, t, j))
                .collect();
            let label = format!("{name}, t = {t}");
            let normal: Vec<_> = r.iter().map(|x| x.normal).collect();
            let tang: Vec<_> = r.iter().map(|x| x.tangential).collect();
            check(
                "lem:general-defect-expansion (defect-expansion)",
                &label,
                4.0,
                &normal,
            );
            check(
                "lem:general-defect-expansion (general-tangential-defect-expansion)",
                &label,
                6.0,
                &tang,
            );
        }
    }
}

/// eq. `perturbation of length` as printed, `|h_j + h_{j+1}|/(2h) = |Y_rho| + (h^2/6) Y_rho .
/// Y_rhorhorho + O(h^4)`, has an extra factor `|Y_rho|`: the Taylor expansion of the chord
/// `Y(rho + h) - Y(rho - h) = 2h (Y_rho + (h^2/6) Y_rhorhorho) + O(h^5)` gives
/// `|Y_rho| + (h^2/6) tau . Y_rhorhorho = |Y_rho| + (h^2/6)(L_rhorho - L^3 kappa^2)`.
/// The corrected form has an O(h^4) remainder, the printed one only O(h^2) (the same as
/// no correction at all) on every curve with `|Y_rho| != 1`. The printed `S_4` is the
/// one of the corrected form (`lem:tangentexpansion` holds at rate 6 above). The other
/// intermediate expansions of that proof are right.
#[test]
fn perturbation_of_length_is_misprinted_and_the_rest_of_the_proof_holds() {
    for (name, c) in curves() {
        let st: Vec<_> = LEVELS
            .iter()
            .map(|&j| tangential_proof_steps(&c, j))
            .collect();
        let finest = |f: &dyn Fn(&LengthExpansions) -> f64| {
            let e: Vec<f64> = st.iter().map(f).collect();
            (finest_rate(&e), e)
        };
        let (corrected, e) = finest(&|x| x.length_corrected);
        println!("{name}: corrected length {} rate {corrected:.2}", sci(&e));
        assert!(
            (corrected - 4.0).abs() <= TOL,
            "{name}: corrected rate {corrected}"
        );
        let (printed, e) = finest(&|x| x.length_printed);
        println!("{name}: printed length {} rate {printed:.2}", sci(&e));
        assert!(
            (printed - 2.0).abs() <= TOL,
            "{name}: printed rate {printed}"
        );
        let (leading, _) = finest(&|x| x.length_leading);
        assert!(
            (leading - 2.0).abs() <= TOL,
            "{name}: leading rate {leading}"
        );
        let (growth, e) = finest(&|x| x.edge_growth);
        println!("{name}: perturbation of h {} rate {growth:.2}", sci(&e));
        assert!((growth - 4.0).abs() <= TOL, "{name}: edge growth {growth}");
        let (turn, e) = finest(&|x| x.tangent_turn);
        println!("{name}: perturbation of tangent {} rate {turn:.2}", sci(&e));
        assert!((turn - 4.0).abs() <= TOL, "{name}: tangent turn {turn}");
        // eq. factored-tangential-load is an identity: the direct form
        // (tau_j - tau_{j+1}) . T_j loses ~eps / h^2 relative to its O(h^3) size through
        // cancellation (1.4e-11 at J = 256; measured <= 3e-12), the factored form does not.
        for x in &st {
            assert!(
                x.factored_identity < 1e-10,
                "{name} J={}: factored identity off by {:.3e}",
                x.nodes,
                x.factored_identity
            );
        }
    }
}

/// On the ellipse `(a cos 2 pi rho, b sin 2 pi rho)` the chord `Y(rho + h) - Y(rho - h) =
/// 2 sin(2 pi h) (-a sin, b cos)` is parallel to `Y_rho`, so `T_h[Y_h] = tau` at the nodes
/// exactly; consistently the `h^2` coefficient `(1/2) L_rho kappa + (1/6) L kappa_rho` of
/// eq. `nodal-tangent-expansion` vanishes identically there (`L^3 kappa = (2 pi)^3 a b` is constant).
#[test]
fn ellipse_nodal_tangent_is_exact() {
    let c = SmoothCurve::from_shape(&Shape::paper_ellipse(), N);
    for &j in &LEVELS {
        let (_, t) = frame(&c, j);
        // Rounding of the unit vectors and of the spectral derivatives L_rho, kappa_rho:
        // ~1e-14 (the plain spectral kappa_rho would carry ~1e-9 of amplified noise).
        assert!(t.truncated < 1e-13 && t.full < 1e-12, "J={j}: {t:?}");
    }
}

/// The cancellations of `thm:comparison-flow-defects` hold pointwise: with `beta_0`,
/// `alpha_2`, `beta_2` of eqs. `comparison-beta0`, `comparison-alpha2`, `comparison-beta2`
/// (and `S_4`, `S_2` of the lemmas), the `h^2` coefficient of eq. `defect-expansion` and
/// the `h^4` coefficient of eq. `general-tangential-defect-expansion` vanish at `h = 0` on
/// any curve, and eq. `alpha2-normal-acceleration` holds. `(V_0)_t` is the only ingredient
/// not in closed form; it is a Richardson-extrapolated centred difference in time (error
/// `O(eps^4) + 1e-12/eps`, eps = 1e-3, i.e. ~1e-9 relative). A relative residual below
/// 1e-6 therefore confirms each formula, while a wrong coefficient leaves an O(1)
/// relative residual (the negative control below changes one term by 1/12 of
/// `kappa_rhorho` and fails by a factor > 1e3).
#[test]
fn comparison_flow_coefficients_cancel_pointwise() {
    for (name, s) in [
        ("flower", Shape::paper_flower()),
        ("star(20261212)", star()),
        ("ellipse", Shape::paper_ellipse()),
    ] {
        let c = SmoothCurve::from_shape(&s, 512);
        let x = cancellations(&c).unwrap();
        println!("{name}: {x:?}");
        for (what, (res, scale)) in [
            ("h^2 tangential (beta_0)", x.h2_tangential),
            ("h^2 normal (alpha_2)", x.h2_normal),
            ("h^4 tangential (beta_2)", x.h4_tangential),
            ("alpha2-normal-acceleration", x.normal_acceleration),
        ] {
            assert!(
                res <= 1e-6 * scale,
                "{name}: {what} residual {res:.3e} vs scale {scale:.3e}"
            );
        }

        // Negative control: alpha_2 without its -kappa_rhorho/12 term.
        let co = FlowCoefficients::new(&c).unwrap();
        let v0t = v0_time_derivative(&c, &co.v0, 1e-3).unwrap();
        let wrong: Vec<f64> = (0..c.f.len())
            .map(|i| co.alpha2[i] + c.f.k2[i] / 12.0)
            .collect();
        let e2 = defect_h2_coefficient(&c, &co.v0, &wrong, &v0t);
        let res = (0..c.f.len())
            .map(|i| (e2[i][0] * c.f.n[i][0] + e2[i][1] * c.f.n[i][1]).abs())
            .fold(0.0, f64::max);
        assert!(
            res > 1e-3 * x.h2_normal.1,
            "{name}: the check cannot see a wrong alpha_2 term ({res:.3e})"
        );
    }
}

/// `solve_tangential` solves `(-d_ss + kappa^2) beta = f`: a manufactured solution.
#[test]
fn tangential_solve_manufactured() {
    let c = SmoothCurve::from_shape(&Shape::paper_flower(), 512);
    let beta: Vec<f64> = (0..512)
        .map(|i| {
            let th = 2.0 * PI * i as f64 / 512.0;
            (3.0 * th).cos() + 0.2 * (7.0 * th).sin() + 0.5
        })
        .collect();
    let bss = c.f.dss(&c.grid, &beta);
    let f: Vec<f64> = (0..512)
        .map(|i| -bss[i] + c.f.kappa[i] * c.f.kappa[i] * beta[i])
        .collect();
    let got = solve_tangential(&c, &f).unwrap();
    // Residual 1e-13 relative, condition number of the preconditioned operator O(10):
    // error ~1e-12 relative to |beta| ~ 1.7.
    let err = got
        .iter()
        .zip(&beta)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(err < 1e-10, "max error {err:.3e}");
}
