//! The coefficients of the approximation flows of the paper's Section 4
//! (`thm:comparison-flow-defects`) on a single smooth curve: the geometric [`Fields`] of a
//! [`SmoothCurve`], the tangential solve behind `beta_0` and `beta_2`, `V_0`, `alpha_2`,
//! `S_2`, `S_4` and `V_2` ([`FlowCoefficients`]), which drive `Y^[2]`
//! ([`crate::paper::reference_flow_y2`]). The numerical checks of the expansion lemmas built
//! on them live with the tests (`tests/support/lemmas.rs`).
//!
//! A smooth closed curve `Y` is held by its samples on a fine uniform grid of `N` points
//! ([`crate::paper::spectral::Grid`]; `N` a power of two, a multiple of every `J` used).
//! Every derivative is spectral (FFT, `rustfft`); for the shapes of
//! [`crate::model::shapes`], which are trigonometric polynomials, `Y_rho, Y_rhorho, ...`
//! are exact to rounding, and the nonlinear fields (`|Y_rho|`, `kappa`, ...) are analytic,
//! so their spectral derivatives converge exponentially in `N`.

#![allow(
    clippy::needless_range_loop,
    reason = "index loops follow the formulas"
)]

use std::f64::consts::PI;

use rustfft::num_complex::Complex64;

use crate::model::shapes::Shape;
use crate::paper::spectral::{Grid, V2, add, dot, norm, rot, scale, sub};

/// The geometric fields of a smooth curve on the grid (paper Section 2 and
/// `lem:Y-derivatives`): `Y_rho = |Y_rho| tau`, `Y_rhorho = (|Y_rho|)_rho tau - |Y_rho|^2
/// kappa n`, `n = R tau`.
#[derive(Clone, Debug)]
pub struct Fields {
    pub y: Vec<V2>,
    pub y1: Vec<V2>,
    pub y2: Vec<V2>,
    pub y3: Vec<V2>,
    /// `L = |Y_rho|` and its derivatives `L_rho, L_rhorho, L_rhorhorho`.
    pub l: Vec<f64>,
    pub l1: Vec<f64>,
    pub l2: Vec<f64>,
    pub l3: Vec<f64>,
    pub tau: Vec<V2>,
    pub n: Vec<V2>,
    /// `kappa` (positive on a counterclockwise circle) and `kappa_rho, kappa_rhorho`.
    pub kappa: Vec<f64>,
    pub k1: Vec<f64>,
    pub k2: Vec<f64>,
}

impl Fields {
    /// The fields of the curve with grid samples `y`.
    pub fn new(grid: &Grid, y: &[V2]) -> Self {
        let y1 = grid.dv(y, 1);
        let y2 = grid.dv(y, 2);
        let y3 = grid.dv(y, 3);
        let l: Vec<f64> = y1.iter().map(|&p| norm(p)).collect();
        let tau: Vec<V2> = y1
            .iter()
            .zip(&l)
            .map(|(&p, &li)| scale(1.0 / li, p))
            .collect();
        let n: Vec<V2> = tau.iter().map(|&t| rot(t)).collect();
        // L_rho = Y_rhorho . tau and kappa = -(Y_rhorho . n) / L^2 (eq. Y2), pointwise.
        let l1: Vec<f64> = (0..y.len()).map(|i| dot(y2[i], tau[i])).collect();
        let kappa: Vec<f64> = (0..y.len())
            .map(|i| -dot(y2[i], n[i]) / (l[i] * l[i]))
            .collect();
        let l2 = grid.d(&l1, 1);
        let l3 = grid.d(&l1, 2);
        let k1 = grid.d(&kappa, 1);
        let k2 = grid.d(&kappa, 2);
        Fields {
            y: y.to_vec(),
            y1,
            y2,
            y3,
            l,
            l1,
            l2,
            l3,
            tau,
            n,
            kappa,
            k1,
            k2,
        }
    }

    /// Number of grid points.
    pub fn len(&self) -> usize {
        self.y.len()
    }

    /// Never empty.
    pub fn is_empty(&self) -> bool {
        self.y.is_empty()
    }

    /// `d_s f = f_rho / L`.
    pub fn ds(&self, grid: &Grid, f: &[f64]) -> Vec<f64> {
        let d = grid.d(f, 1);
        d.iter().zip(&self.l).map(|(a, l)| a / l).collect()
    }

    /// `d_ss f = (1/L) (f_rho / L)_rho`.
    pub fn dss(&self, grid: &Grid, f: &[f64]) -> Vec<f64> {
        let g = self.ds(grid, f);
        self.ds(grid, &g)
    }

    /// `d_s u` of a vector field.
    pub fn ds_v(&self, grid: &Grid, u: &[V2]) -> Vec<V2> {
        let d = grid.dv(u, 1);
        d.iter()
            .zip(&self.l)
            .map(|(&a, &l)| scale(1.0 / l, a))
            .collect()
    }
}

/// A smooth closed curve given by its samples on a grid, with its fields.
#[derive(Clone, Debug)]
pub struct SmoothCurve {
    pub grid: Grid,
    pub f: Fields,
}

impl SmoothCurve {
    /// The curve with grid samples `y` (counterclockwise, regular, resolved on the grid).
    pub fn from_samples(grid: Grid, y: &[V2]) -> Self {
        let f = Fields::new(&grid, y);
        SmoothCurve { grid, f }
    }

    /// A shape of [`crate::model::shapes`] sampled at `n` grid points.
    pub fn from_shape(shape: &Shape, n: usize) -> Self {
        let grid = Grid::new(n);
        let y = shape.sample(n);
        Self::from_samples(grid, &y)
    }
}

/// The coefficient `a = (1/2) L_rho kappa + (1/6) L kappa_rho` of eq. `nodal-frame-expansion`.
pub fn frame_coefficient(f: &Fields, i: usize) -> f64 {
    0.5 * f.l1[i] * f.kappa[i] + f.l[i] * f.k1[i] / 6.0
}

/// `S_4[Y]`, eq. `tangential-geometric-coefficient-four`.
pub fn s4(f: &Fields) -> Vec<f64> {
    (0..f.len())
        .map(|i| {
            let (l, l1, l2) = (f.l[i], f.l1[i], f.l2[i]);
            let (k, k1) = (f.kappa[i], f.k1[i]);
            l.powi(3) * k.powi(3) / 96.0 * (l1 * k + 2.0 * l * k1)
                + l2 * k / 48.0 * (l1 * k + 4.0 * l * k1)
                + l1 * k1 / 24.0 * (l * k1 - l1 * k)
        })
        .collect()
}

/// `S_2[u, Y]`, eq. `tangential-stiffness-coefficient`.
pub fn s2(c: &SmoothCurve, u: &[V2]) -> Vec<f64> {
    let (g, f) = (&c.grid, &c.f);
    let m = f.len();
    let su = f.ds_v(g, u); // d_s u
    let ssu = f.ds_v(g, &su); // d_ss u
    let inner: Vec<V2> = (0..m)
        .map(|i| {
            add(
                scale(f.l1[i] / 12.0, ssu[i]),
                scale(f.l[i] * f.l[i] * f.kappa[i] * f.kappa[i] / 24.0, su[i]),
            )
        })
        .collect();
    let inner1 = g.dv(&inner, 1);
    let su1 = g.dv(&su, 1);
    let su2 = g.dv(&su, 2);
    (0..m)
        .map(|i| {
            let (l, k) = (f.l[i], f.kappa[i]);
            // Frenet (eq. alpha2-frame-derivatives): tau_rho = -L kappa n,
            // tau_rhorho = -(L kappa)_rho n - L^2 kappa^2 tau.
            let tau1 = scale(-l * k, f.n[i]);
            let lk1 = f.l1[i] * k + l * f.k1[i];
            let tau2 = sub(scale(-lk1, f.n[i]), scale(l * l * k * k, f.tau[i]));
            -dot(inner1[i], f.tau[i])
                + frame_coefficient(f, i) * dot(su1[i], f.n[i])
                + dot(su2[i], tau1) / 6.0
                + dot(su1[i], tau2) / 12.0
        })
        .collect()
}

/// Why a tangential solve failed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SolveError {
    #[error(
        "the tangential equation (-d_ss + kappa^2) beta = f did not converge in {iterations} \
         CG iterations (relative residual {residual:.3e})"
    )]
    NoConvergence { iterations: usize, residual: f64 },
    #[error("the curve is not regular or not finite (|Y_rho| = {0})")]
    Singular(f64),
}

/// Solves `(-d_ss + kappa^2) beta = f` (eqs. `comparison-beta0`, `comparison-beta2`) by
/// Fourier collocation.
///
/// Multiplied by `L = |Y_rho|` the operator is `A beta = -(beta_rho / L)_rho + L kappa^2
/// beta = D^T diag(1/L) D beta + diag(L kappa^2) beta`: with the spectral derivative `D`
/// (real and antisymmetric once the Nyquist mode is dropped) it is symmetric, and positive
/// definite because `kappa` does not vanish identically on a closed curve. So it is solved
/// by conjugate gradients, preconditioned by the constant-coefficient operator
/// `mean(1/L) (2 pi k)^2 + mean(L kappa^2)`, to a relative preconditioned residual of
/// `1e-13`.
pub fn solve_tangential(c: &SmoothCurve, f: &[f64]) -> Result<Vec<f64>, SolveError> {
    let (g, fl) = (&c.grid, &c.f);
    let m = fl.len();
    if let Some(&bad) = fl.l.iter().find(|l| !(l.is_finite() && **l > 0.0)) {
        return Err(SolveError::Singular(bad));
    }
    let d1 = |x: &[f64]| g.apply(x, |k| Complex64::new(0.0, 2.0 * PI * k));
    let op = |x: &[f64]| -> Vec<f64> {
        let dx = d1(x);
        let q: Vec<f64> = dx.iter().zip(&fl.l).map(|(a, l)| a / l).collect();
        let dq = d1(&q);
        (0..m)
            .map(|i| -dq[i] + fl.l[i] * fl.kappa[i] * fl.kappa[i] * x[i])
            .collect()
    };
    let inv_l = fl.l.iter().map(|l| 1.0 / l).sum::<f64>() / m as f64;
    let shift = (0..m)
        .map(|i| fl.l[i] * fl.kappa[i] * fl.kappa[i])
        .sum::<f64>()
        / m as f64;
    let precond = |x: &[f64]| {
        g.apply(x, |k| {
            let w = 2.0 * PI * k;
            Complex64::new(1.0 / (inv_l * w * w + shift), 0.0)
        })
    };
    let b: Vec<f64> = (0..m).map(|i| fl.l[i] * f[i]).collect();
    let mut x = vec![0.0; m];
    let mut r = b.clone();
    let mut z = precond(&r);
    let mut p = z.clone();
    let mut rz: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
    // Convergence in the preconditioned norm `(r . M^{-1} r)^{1/2}`: the plain residual of
    // a collocation operator has a rounding floor of eps * cond(A) (~1e-10 at N = 256 for
    // right sides with high-mode content), the preconditioned one of eps * cond(M^{-1} A).
    let bnorm = rz.sqrt();
    if bnorm == 0.0 {
        return Ok(x);
    }
    let max_iter = 10 * m.max(50);
    // Stop at 1e-13, or when rounding stalls the residual (no halving of the best residual
    // for 30 iterations) below 1e-10: the floor of the collocation operator is a few 1e-14
    // times its condition number.
    let (mut best, mut best_x, mut since) = (f64::INFINITY, x.clone(), 0usize);
    let mut res = 1.0;
    for _ in 0..max_iter {
        let ap = op(&p);
        let alpha = rz / p.iter().zip(&ap).map(|(a, b)| a * b).sum::<f64>();
        for i in 0..m {
            x[i] += alpha * p[i];
            r[i] -= alpha * ap[i];
        }
        z = precond(&r);
        let rz_new: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
        res = rz_new.max(0.0).sqrt() / bnorm;
        if res < 1e-13 {
            return Ok(x);
        }
        if res < 0.5 * best {
            best = res;
            best_x.clone_from(&x);
            since = 0;
        } else {
            since += 1;
            if since >= 30 {
                if best < 1e-10 {
                    return Ok(best_x);
                }
                break;
            }
        }
        let beta = rz_new / rz;
        rz = rz_new;
        for i in 0..m {
            p[i] = z[i] + beta * p[i];
        }
    }
    Err(SolveError::NoConvergence {
        iterations: max_iter,
        residual: res,
    })
}

/// `beta_0[Y]`, eq. `comparison-beta0-lambda` for `tau = lambda h^2` (the paper's
/// `comparison-beta0` is `lambda = 1`): `(-d_ss + kappa^2) beta_0 = (1/(4 lambda)) L_rho
/// kappa^2 - 3 kappa d_s kappa`.
pub fn beta0(c: &SmoothCurve, lambda: f64) -> Result<Vec<f64>, SolveError> {
    let f = &c.f;
    let rhs: Vec<f64> = (0..f.len())
        .map(|i| {
            let k = f.kappa[i];
            0.25 / lambda * f.l1[i] * k * k - 3.0 * k * f.k1[i] / f.l[i]
        })
        .collect();
    solve_tangential(c, &rhs)
}

/// The fields `alpha n + beta tau` of a normal and a tangential part.
pub fn compose(f: &Fields, alpha: &[f64], beta: &[f64]) -> Vec<V2> {
    (0..f.len())
        .map(|i| add(scale(alpha[i], f.n[i]), scale(beta[i], f.tau[i])))
        .collect()
}

/// `V_0[Y] = -kappa n + beta_0 tau` (eq. `comparison-flows`) and `beta_0`.
pub fn velocity0(c: &SmoothCurve, lambda: f64) -> Result<(Vec<V2>, Vec<f64>), SolveError> {
    let b0 = beta0(c, lambda)?;
    let a0: Vec<f64> = c.f.kappa.iter().map(|k| -k).collect();
    Ok((compose(&c.f, &a0, &b0), b0))
}

/// `alpha_2[Y]`, eq. `comparison-alpha2`.
pub fn alpha2(c: &SmoothCurve, b0: &[f64]) -> Vec<f64> {
    let (g, f) = (&c.grid, &c.f);
    let kss = f.dss(g, &f.kappa);
    let sb0 = f.ds(g, b0);
    (0..f.len())
        .map(|i| {
            let (l, l1, k, k1) = (f.l[i], f.l1[i], f.kappa[i], f.k1[i]);
            -0.5 * kss[i] + 1.5 * k.powi(3) - 2.0 * k * sb0[i] + 0.5 * k * b0[i] * b0[i]
                - f.k2[i] / 12.0
                - l1 / (4.0 * l) * k1
                - 0.25 * l * l * k.powi(3)
                - (0.5 * l1 * k + l * k1 / 6.0) * b0[i]
        })
        .collect()
}

/// The right side of eq. `comparison-beta2`.
pub fn beta2_rhs(c: &SmoothCurve, v0: &[V2], b0: &[f64], a2: &[f64]) -> Vec<f64> {
    let (g, f) = (&c.grid, &c.f);
    let m = f.len();
    let sa2 = f.ds(g, a2);
    let sb0 = f.ds(g, b0);
    let kss = f.dss(g, &f.kappa);
    let (s4v, s2v) = (s4(f), s2(c, v0));
    let w: Vec<f64> = (0..m)
        .map(|i| f.l[i].powi(4) * (sb0[i] - f.kappa[i] * f.kappa[i]))
        .collect();
    let w1 = g.d(&w, 1);
    let q: Vec<f64> = (0..m)
        .map(|i| {
            let a = f.k1[i] / f.l[i] + f.kappa[i] * b0[i];
            a * a
        })
        .collect();
    let sq = f.ds(g, &q);
    (0..m)
        .map(|i| {
            let (l, l1, k) = (f.l[i], f.l1[i], f.kappa[i]);
            let sk = f.k1[i] / l;
            2.0 * k * sa2[i] + a2[i] * sk
                - (s4v[i] + s2v[i]) / l
                - k * k / (8.0 * l.powi(3)) * w1[i]
                - l1 * k / 4.0 * (kss[i] + k.powi(3) + b0[i] * sk)
                - 0.25 * sq[i]
        })
        .collect()
}

/// All coefficients of `Y^[0]` and `Y^[2]` on one curve (`thm:comparison-flow-defects`,
/// `lambda = 1`).
#[derive(Clone, Debug)]
pub struct FlowCoefficients {
    pub beta0: Vec<f64>,
    pub v0: Vec<V2>,
    pub alpha2: Vec<f64>,
    pub beta2: Vec<f64>,
    pub v2: Vec<V2>,
}

impl FlowCoefficients {
    /// Computes `beta_0, V_0, alpha_2, beta_2, V_2` of the curve.
    pub fn new(c: &SmoothCurve) -> Result<Self, SolveError> {
        let (v0, b0) = velocity0(c, 1.0)?;
        let a2 = alpha2(c, &b0);
        let rhs = beta2_rhs(c, &v0, &b0, &a2);
        let b2 = solve_tangential(c, &rhs)?;
        let v2 = compose(&c.f, &a2, &b2);
        Ok(FlowCoefficients {
            beta0: b0,
            v0,
            alpha2: a2,
            beta2: b2,
            v2,
        })
    }
}
