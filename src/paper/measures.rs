//! Errors and defects of SPEC §5 (paper Section 6): how far BGN's polygons are from a
//! reference flow, and how well a smooth flow satisfies the BGN equations.
//!
//! - [`error_norms`]: `X_h^M - Y(T)` in L2 and H1 on the curve `Gamma(T)` (arclength
//!   measure, the published convention) and on the parameter interval (the norms of the
//!   paper's Section 2), with `X_h` piecewise linear in `rho` and Gauss quadrature per
//!   interval, `Y` evaluated spectrally.
//! - [`Residuals`]: the nodal BGN residuals `r_j` of `Y_h = I_h Y` with a given velocity
//!   (eq. `assembled-defect-definition`), and their dual norms in the published convention
//!   (`||phi||^2 = sum l_j |phi_j|^2`) and the literal one (`||phi||_{0,h}`).
//! - [`manifold_distance`]: `|Omega(X_h) Δ Omega(Gamma)|` against a fine polygon of the
//!   reference curve.
//!
//! Everything here is f64 and host-side; nothing runs BGN.

use std::f64::consts::TAU;

use rustfft::num_complex::Complex64 as C64;

use crate::paper::reference_flow::Spectral;

/// `(P_n(x), P_n'(x))` by the three-term recurrence (`n >= 1`, `|x| < 1`).
fn legendre(n: usize, x: f64) -> (f64, f64) {
    let (mut p0, mut p1) = (1.0, x);
    for k in 2..=n {
        let p2 = ((2 * k - 1) as f64 * x * p1 - (k - 1) as f64 * p0) / k as f64;
        p0 = p1;
        p1 = p2;
    }
    (p1, n as f64 * (x * p1 - p0) / (x * x - 1.0))
}

/// Gauss–Legendre nodes on `[0, 1]` and weights (summing to 1), by Newton's method on
/// the Legendre polynomial (converged to rounding).
pub fn gauss_legendre(n: usize) -> (Vec<f64>, Vec<f64>) {
    assert!(n >= 1, "Gauss-Legendre needs at least one point");
    let mut nodes = Vec::with_capacity(n);
    let mut weights = Vec::with_capacity(n);
    for i in 0..n {
        // Chebyshev-like initial guess of the i-th root of P_n on [-1, 1].
        let mut x = (std::f64::consts::PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        for _ in 0..100 {
            let (p1, dp) = legendre(n, x);
            let dx = p1 / dp;
            x -= dx;
            if dx.abs() < 1e-16 {
                break;
            }
        }
        // The weight from P_n' at the converged root.
        let (_, dp) = legendre(n, x);
        nodes.push(0.5 * (1.0 - x));
        weights.push(1.0 / ((1.0 - x * x) * dp * dp));
    }
    (nodes, weights)
}

/// The four error norms of `X_h - Y` at one time.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct ErrorNorms {
    /// `(int |X_h - Y|^2 |Y_rho| drho)^(1/2)`: L2 on `Gamma` (published convention).
    pub l2: f64,
    /// `(int |(X_h - Y)_rho|^2 / |Y_rho| drho)^(1/2)` `= ||d_s e||_{L2(Gamma)}`.
    pub h1: f64,
    /// `||X_h - Y||_{L2(I)}` (paper Section 2).
    pub l2_param: f64,
    /// `||X_h - Y||_{H1(I)} = (||e||_0^2 + ||e_rho||_0^2)^(1/2)` (paper Section 2).
    pub h1_param: f64,
}

/// Gauss points per interval in [`error_norms`]. The integrands are smooth on each
/// interval (`X_h` is linear there); 6 points integrate degree 11 exactly, and the unit
/// test checks that 8 points change nothing at 1e-12.
pub const GAUSS_POINTS: usize = 6;

/// Error norms of the polygon `x` (node `j` at `rho_j = j / J`) against `y`.
pub fn error_norms(x: &[[f64; 2]], y: &Spectral, gauss: usize) -> ErrorNorms {
    let j_nodes = x.len();
    let h = 1.0 / j_nodes as f64;
    let (s, w) = gauss_legendre(gauss);
    let (mut l2, mut h1, mut l2p, mut h1p) = (0.0, 0.0, 0.0, 0.0);
    for (&sq, &wq) in s.iter().zip(&w) {
        // Y and Y_rho at rho_j + s_q h for all j: a shifted uniform grid, one FFT each.
        let shift = |k: i64| {
            let (sn, cs) = (TAU * k as f64 * sq * h).sin_cos();
            C64::new(cs, sn)
        };
        let yv = y.uniform_with(j_nodes, shift);
        let yd = y.uniform_with(j_nodes, |k| shift(k) * C64::new(0.0, TAU * k as f64));
        for j in 0..j_nodes {
            let a = x[j];
            let b = x[(j + 1) % j_nodes];
            let xh = [a[0] + sq * (b[0] - a[0]), a[1] + sq * (b[1] - a[1])];
            let xr = [(b[0] - a[0]) / h, (b[1] - a[1]) / h];
            let e = [xh[0] - yv[j].re, xh[1] - yv[j].im];
            let er = [xr[0] - yd[j].re, xr[1] - yd[j].im];
            let g = yd[j].norm();
            let e2 = e[0] * e[0] + e[1] * e[1];
            let er2 = er[0] * er[0] + er[1] * er[1];
            l2 += wq * h * e2 * g;
            h1 += wq * h * er2 / g;
            l2p += wq * h * e2;
            h1p += wq * h * er2;
        }
    }
    ErrorNorms {
        l2: l2.sqrt(),
        h1: h1.sqrt(),
        l2_param: l2p.sqrt(),
        h1_param: (l2p + h1p).sqrt(),
    }
}

/// Nodal BGN residuals of `Y_h = I_h Y` with the nodal velocity `v` and step `tau`
/// (SPEC §5): `r_j = l_j w~_j (w~_j . v_j) + [K (Y_h + tau v_h)]_j`, `w~_j = w_j / l_j`,
/// `[K X]_j = (X_j - X_{j-1})/|h_j| - (X_{j+1} - X_j)/|h_{j+1}|` on the edges of `Y_h`.
#[derive(Clone, Debug, PartialEq)]
pub struct Residuals {
    /// `r_j`.
    pub r: Vec<[f64; 2]>,
    /// `r_j . T_j`, with the unit nodal tangent `T_j = (h_j + h_{j+1}) / |h_j + h_{j+1}|`.
    pub r_tangential: Vec<f64>,
    /// `l_j = (|h_j| + |h_{j+1}|) / 2`.
    pub l: Vec<f64>,
}

fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

fn norm(a: [f64; 2]) -> f64 {
    a[0].hypot(a[1])
}

impl Residuals {
    /// Residuals of `I_h y` on `nodes` nodes with the nodal velocity `v` (`v[j]` at
    /// `rho_j`).
    ///
    /// `K Y_h` is a difference of unit tangents that cancels to `O(h^3)` in its tangential
    /// part (eq. `factored-tangential-load`), so it is formed without cancellation: the
    /// edges `h_j` and second differences `s_j = h_{j+1} - h_j` are summed spectrally (full
    /// relative accuracy, [`Spectral::edges`]), then with
    /// `dl = |h_{j+1}| - |h_j| = s_j . (h_j + h_{j+1}) / (|h_j| + |h_{j+1}|)`,
    /// `t_j - t_{j+1} = (h_j dl - s_j |h_j|) / (|h_j| |h_{j+1}|)`, and the exact identity
    /// `(t_j - t_{j+1}) . (h_j + h_{j+1}) = -dl |t_j - t_{j+1}|^2 / 2` gives its tangential
    /// part. The naive formula loses ~eps / h per node to rounding, a sizeable fraction of
    /// the `O(h^4)` tangential defect at h = 2^-8.
    pub fn new(y: &Spectral, v: &[[f64; 2]], tau: f64) -> Self {
        let n = v.len();
        // hv[j] = Y_j - Y_{j-1}; sv[j] = Y_{j+1} - 2 Y_j + Y_{j-1} = h_{j+1} - h_j.
        Self::from_differences(&y.edges(n), &y.second_differences(n), v, tau)
    }

    /// The same residuals from the edges `hv[j] = Y_j - Y_{j-1}` and second differences
    /// `sv[j] = h_{j+1} - h_j` of `I_h Y` (each with full relative accuracy, however the
    /// caller represents `Y`) and the nodal velocity `v`.
    pub fn from_differences(hv: &[[f64; 2]], sv: &[[f64; 2]], v: &[[f64; 2]], tau: f64) -> Self {
        let n = v.len();
        assert!(
            hv.len() == n && sv.len() == n,
            "one edge and second difference per node"
        );
        let mut r = Vec::with_capacity(n);
        let mut r_tangential = Vec::with_capacity(n);
        let mut l = Vec::with_capacity(n);
        for j in 0..n {
            let jp = (j + 1) % n;
            let jm = (j + n - 1) % n;
            let (h0, h1) = (hv[j], hv[jp]);
            let s = sv[j];
            let (n0, n1) = (norm(h0), norm(h1));
            let lj = 0.5 * (n0 + n1);
            let sum = [h0[0] + h1[0], h0[1] + h1[1]];
            let dlen = dot(s, sum) / (n0 + n1); // |h_{j+1}| - |h_j|
            // t_j - t_{j+1} = (h_j |h_{j+1}| - h_{j+1} |h_j|) / (|h_j||h_{j+1}|)
            //              = (h_j dlen - s_j |h_j|) / (|h_j||h_{j+1}|).
            let ky = [
                (h0[0] * dlen - s[0] * n0) / (n0 * n1),
                (h0[1] * dlen - s[1] * n0) / (n0 * n1),
            ];
            let sum_len = norm(sum);
            let tj = [sum[0] / sum_len, sum[1] / sum_len];
            let ky_t = -dlen * dot(ky, ky) / (2.0 * sum_len);
            // K v with the edge lengths of Y_h.
            let kv = [
                (v[j][0] - v[jm][0]) / n0 - (v[jp][0] - v[j][0]) / n1,
                (v[j][1] - v[jm][1]) / n0 - (v[jp][1] - v[j][1]) / n1,
            ];
            // w~_j = R (h_j + h_{j+1}) / (2 l_j), R(a, b) = (b, -a).
            let wt = [0.5 * sum[1] / lj, -0.5 * sum[0] / lj];
            let m = lj * dot(wt, v[j]);
            r.push([
                m * wt[0] + ky[0] + tau * kv[0],
                m * wt[1] + ky[1] + tau * kv[1],
            ]);
            // The mass part is parallel to w~_j, orthogonal to T_j: only stiffness enters.
            r_tangential.push(ky_t + tau * dot(kv, tj));
            l.push(lj);
        }
        Residuals { r, r_tangential, l }
    }

    /// Published convention: `(sqrt(sum |r_j|^2 / l_j), sqrt(sum (r_j . T_j)^2 / l_j))`.
    pub fn published(&self) -> (f64, f64) {
        let full = self
            .r
            .iter()
            .zip(&self.l)
            .map(|(r, l)| dot(*r, *r) / l)
            .sum::<f64>();
        let tan = self
            .r_tangential
            .iter()
            .zip(&self.l)
            .map(|(r, l)| r * r / l)
            .sum::<f64>();
        (full.sqrt(), tan.sqrt())
    }

    /// The paper's literal norm `||.||_{0,h}`: `(sqrt(sum |r_j|^2 / h), sqrt(sum (r_j.T_j)^2 / h))`.
    pub fn literal(&self) -> (f64, f64) {
        let n = self.r.len() as f64;
        let full = self.r.iter().map(|r| dot(*r, *r)).sum::<f64>() * n;
        let tan = self.r_tangential.iter().map(|r| r * r).sum::<f64>() * n;
        (full.sqrt(), tan.sqrt())
    }
}

/// A fine polygon of the curve `y` on `m` nodes whose enclosed area matches the curve's to
/// high order: each node is moved along the outward normal by `kappa (|Y_rho| / m)^2 / 12`,
/// which cancels the `(2/3) c s` lens between a chord of length `c` and its arc (sagitta
/// `s = kappa c^2 / 8`). An inscribed polygon would make an `O(m^-2)` error in the
/// symmetric difference of the same sign as BGN's own `O(h^2)`; this one leaves `O(m^-4)`
/// plus pieces of lenses where the two boundaries cross.
pub fn reference_polygon(y: &Spectral, m: usize) -> Vec<[f64; 2]> {
    let p = y.nodes(m);
    let d1 = y.derivative_nodes(m, 1);
    let d2 = y.derivative_nodes(m, 2);
    let dr = 1.0 / m as f64;
    (0..m)
        .map(|i| {
            let g = norm(d1[i]);
            let kappa = (d1[i][0] * d2[i][1] - d1[i][1] * d2[i][0]) / (g * g * g);
            // Outward normal n = R tau = (tau_y, -tau_x).
            let nrm = [d1[i][1] / g, -d1[i][0] / g];
            let eps = kappa * (g * dr).powi(2) / 12.0;
            [p[i][0] + eps * nrm[0], p[i][1] + eps * nrm[1]]
        })
        .collect()
}

/// `|Omega(x) Δ Omega(Gamma)|` for the polygon `x` and the curve `y`, with `Gamma`
/// replaced by [`reference_polygon`] on `oversample * x.len()` nodes.
pub fn manifold_distance(x: &[[f64; 2]], y: &Spectral, oversample: usize) -> f64 {
    let q = reference_polygon(y, oversample * x.len());
    crate::model::diagnostics::manifold_distance(x, &q)
}

/// Enclosed area of a band-limited curve, exactly: `A = (1/2) int Im(conj(z) z_rho) drho
/// = pi sum_k k |c_k|^2`.
pub fn spectral_area(y: &Spectral) -> f64 {
    let kmax = y.kmax() as i64;
    std::f64::consts::PI
        * (-kmax..=kmax)
            .map(|k| k as f64 * y.coeff(k).norm_sqr())
            .sum::<f64>()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gauss_legendre_integrates_polynomials() {
        for n in 1..=8 {
            let (x, w) = gauss_legendre(n);
            for p in 0..(2 * n) {
                let q: f64 = x.iter().zip(&w).map(|(x, w)| w * x.powi(p as i32)).sum();
                // Exact for degree <= 2n - 1; the nodes are Newton-converged to ~eps.
                assert!(
                    (q - 1.0 / (p as f64 + 1.0)).abs() < 1e-14,
                    "n={n} p={p} {q}"
                );
            }
        }
    }

    #[test]
    fn gauss_legendre_six_points_match_the_tables() {
        // Abramowitz & Stegun 25.4.30, n = 6, mapped from [-1, 1] to [0, 1].
        let x = [
            0.932_469_514_203_152_f64,
            0.661_209_386_466_264_5,
            0.238_619_186_083_196_9,
        ];
        let w = [
            0.171_324_492_379_170_3_f64,
            0.360_761_573_048_138_6,
            0.467_913_934_572_691,
        ];
        let (nodes, weights) = gauss_legendre(6);
        for i in 0..3 {
            assert!((nodes[i] - 0.5 * (1.0 - x[i])).abs() < 2e-16, "{i}");
            assert!((nodes[5 - i] - 0.5 * (1.0 + x[i])).abs() < 2e-16, "{i}");
            assert!(
                (weights[i] - 0.5 * w[i]).abs() < 2e-16,
                "{i}: {}",
                weights[i]
            );
            assert!((weights[5 - i] - 0.5 * w[i]).abs() < 2e-16, "{i}");
        }
    }
}
