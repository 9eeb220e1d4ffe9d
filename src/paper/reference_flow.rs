//! Spectral reference flows (SPEC §4, paper Section 4): the approximation flow `Y^[0]`
//! of eq. `comparison-flows`, `Y_t = -kappa n + beta_0 tau`, with `beta_0` from
//! eq. `comparison-beta0-lambda` (Remark `rem:lambda`), computed far more accurately than
//! BGN so that BGN's errors and the defects of `Y^[0]` can be measured against it.
//!
//! - Space: Fourier collocation in `rho` on `N` points, the curve stored as the complex
//!   Fourier coefficients of `z = x + i y`, truncated to `|k| <= N/3` after every
//!   nonlinear product (the 2/3 rule; SPEC §4 pitfall: without it N = 256 blew up). All
//!   derivatives are spectral. `N = 384` for the paper's cases: the flower's coefficients
//!   decay like `e^{-0.25 |k|}` (`|c_81| ~ 6e-12` at `T`), so `|k| <= 128` reaches rounding;
//!   the `3N/2` companion agreed to 5e-15.
//! - `beta_0`: each right-hand side solves `(-d_ss + kappa^2) beta = f` by preconditioned
//!   conjugate gradients in Fourier space (see [`V0`]), always from zero.
//! - Time: classical RK4 ([`Rk4`]), generic over any [`Ode`] (a flat vector of complex
//!   coefficients), with a step that divides every requested time interval, so each BGN
//!   time `t_m` is a step time; no dense output is needed.
//! - [`CheckedReference`] runs the flow three times in lockstep (`N`, `3N/2`, and `N` with
//!   half the step) so that every quantity can be computed with all three and its
//!   reference error estimated; callers must refuse results whose estimate is not far
//!   below the quantity.
//!
//! The right-hand side `V_0[Y]` ([`V0::velocity`]) is a pure function of the Fourier
//! coefficients (up to the CG tolerance), so a later tangent-linear flow
//! `Z_t = DV_0[Y] Z + V_2[Y]` for `Y^[2] = Y^[0] + h^2 Z` can stack `(Y, Z)` in one state
//! vector and reuse [`Rk4`] and `V0`.
//!
//! This module never calls BGN and never caches anything on disk.

#![expect(
    clippy::needless_range_loop,
    reason = "the spectral loops index several arrays by the same FFT bin"
)]

use std::f64::consts::TAU;
use std::sync::Arc;

use rustfft::num_complex::Complex64 as C64;
use rustfft::{Fft, FftPlanner};

use crate::paper::spectral::{Ode, Rk4, to_points};

use crate::model::shapes::Shape;

/// Why a reference computation failed.
#[derive(Debug, thiserror::Error)]
pub enum ReferenceError {
    #[error("reference flow: {0}")]
    Setup(String),
    #[error(
        "reference flow at t = {t}: the beta_0 solve did not converge in {iterations} CG \
         iterations (relative residual {residual:.3e})"
    )]
    BetaSolve {
        t: f64,
        iterations: usize,
        residual: f64,
    },
    #[error("reference flow at t = {t}: the curve degenerated ({what})")]
    Degenerate { t: f64, what: String },
    #[error(
        "reference flow: the initial curve is not resolved by N = {modes} Fourier points \
         (coefficients beyond |k| = {kept} carry {lost:.3e} of it)"
    )]
    Unresolved {
        modes: usize,
        kept: usize,
        lost: f64,
    },
}

type Res<T> = std::result::Result<T, ReferenceError>;

/// Signed wave number of FFT bin `i` on `n` points.
fn wavenumber(i: usize, n: usize) -> i64 {
    if i <= n / 2 {
        i as i64
    } else {
        i as i64 - n as i64
    }
}

/// A band-limited closed curve `z(rho) = sum_{|k| <= K} c_k e^{2 pi i k rho}`, `z = x + i y`:
/// a snapshot of a reference flow, evaluated spectrally anywhere.
#[derive(Clone, Debug, PartialEq)]
pub struct Spectral {
    /// `c_k` for `k = -K ..= K` (index `k + K`).
    pub coeffs: Vec<C64>,
}

impl Spectral {
    /// The largest kept wave number `K`.
    pub fn kmax(&self) -> usize {
        self.coeffs.len() / 2
    }

    fn from_fft_layout(full: &[C64], kmax: usize) -> Self {
        let n = full.len();
        let coeffs = (-(kmax as i64)..=kmax as i64)
            .map(|k| full[k.rem_euclid(n as i64) as usize])
            .collect();
        Spectral { coeffs }
    }

    /// The uniformly parametrised circle `c + r e^{2 pi i rho}`.
    pub fn circle(radius: f64, centre: [f64; 2], kmax: usize) -> Self {
        let mut coeffs = vec![C64::default(); 2 * kmax + 1];
        coeffs[kmax] = C64::new(centre[0], centre[1]);
        coeffs[kmax + 1] = C64::new(radius, 0.0);
        Spectral { coeffs }
    }

    /// `Y(rho)` and `Y_rho(rho)`.
    pub fn eval(&self, rho: f64) -> ([f64; 2], [f64; 2]) {
        let kmax = self.kmax() as i64;
        let (s, c) = (TAU * rho).sin_cos();
        let e1 = C64::new(c, s);
        // e^{2 pi i k rho} by powers from k = -K; the rounding grows like k eps, harmless
        // for the decaying high coefficients.
        let mut e = e1.inv().powi(kmax as i32);
        let mut z = C64::default();
        let mut zr = C64::default();
        for (i, c) in self.coeffs.iter().enumerate() {
            let k = i as i64 - kmax;
            let term = c * e;
            z += term;
            zr += term * C64::new(0.0, TAU * k as f64);
            e *= e1;
        }
        ([z.re, z.im], [zr.re, zr.im])
    }

    /// Values of `sum_k m(k) c_k e^{2 pi i k rho_j}` at `rho_j = j / m_points`, by one FFT
    /// (the grid is refined to a multiple of `m_points` with at least `2K + 1` points so
    /// that no coefficient is folded onto another).
    pub fn uniform_with(&self, m_points: usize, mult: impl Fn(i64) -> C64) -> Vec<C64> {
        let kmax = self.kmax();
        let refine = (2 * kmax + 1).div_ceil(m_points).max(1);
        let p = m_points * refine;
        let mut buf = vec![C64::default(); p];
        for (i, c) in self.coeffs.iter().enumerate() {
            let k = i as i64 - kmax as i64;
            buf[k.rem_euclid(p as i64) as usize] += c * mult(k);
        }
        inverse_plan(p).process(&mut buf);
        buf.into_iter().step_by(refine).collect()
    }

    /// `Y` at `rho_j = j / m`.
    pub fn nodes(&self, m: usize) -> Vec<[f64; 2]> {
        to_points(&self.uniform_with(m, |_| C64::new(1.0, 0.0)))
    }

    /// `d^order Y / d rho^order` at `rho_j = j / m`.
    pub fn derivative_nodes(&self, m: usize, order: u32) -> Vec<[f64; 2]> {
        to_points(&self.uniform_with(m, |k| C64::new(0.0, TAU * k as f64).powu(order)))
    }

    /// The edge vectors `h_j = Y(rho_j) - Y(rho_{j-1})` of `I_h Y` on `m` nodes, summed
    /// spectrally (`c_k e^{2 pi i k rho_j} (1 - e^{-2 pi i k / m})`) so that each has full
    /// relative accuracy instead of the `eps |Y| / |h_j|` of a difference of rounded nodes.
    pub fn edges(&self, m: usize) -> Vec<[f64; 2]> {
        let h = 1.0 / m as f64;
        to_points(&self.uniform_with(m, |k| {
            let (s, c) = (TAU * k as f64 * h).sin_cos();
            C64::new(1.0 - c, s)
        }))
    }

    /// Second differences `Y(rho_{j+1}) - 2 Y(rho_j) + Y(rho_{j-1})` on `m` nodes, summed
    /// spectrally (`-4 sin^2(pi k / m) c_k e^{...}`), with full relative accuracy.
    pub fn second_differences(&self, m: usize) -> Vec<[f64; 2]> {
        let h = 1.0 / m as f64;
        to_points(&self.uniform_with(m, |k| {
            let s = (std::f64::consts::PI * k as f64 * h).sin();
            C64::new(-4.0 * s * s, 0.0)
        }))
    }

    /// `sum |c_k - d_k|`, an upper bound of `max_rho |Y - Y'|`.
    pub fn sup_distance(&self, other: &Spectral) -> f64 {
        let (a, b) = (self.kmax() as i64, other.kmax() as i64);
        let k = a.max(b);
        (-k..=k)
            .map(|k| (self.coeff(k) - other.coeff(k)).norm())
            .sum()
    }

    /// `sum 2 pi |k| |c_k - d_k|`, an upper bound of `max_rho |Y_rho - Y'_rho|`.
    pub fn sup_distance_derivative(&self, other: &Spectral) -> f64 {
        let (a, b) = (self.kmax() as i64, other.kmax() as i64);
        let k = a.max(b);
        (-k..=k)
            .map(|k| TAU * k.abs() as f64 * (self.coeff(k) - other.coeff(k)).norm())
            .sum()
    }

    /// `c_k`, zero outside the band.
    pub fn coeff(&self, k: i64) -> C64 {
        let kmax = self.kmax() as i64;
        if k.abs() > kmax {
            C64::default()
        } else {
            self.coeffs[(k + kmax) as usize]
        }
    }

    /// `self + other`, coefficient-wise (same or different band).
    pub fn plus(&self, other: &Spectral) -> Spectral {
        let k = self.kmax().max(other.kmax()) as i64;
        Spectral {
            coeffs: (-k..=k).map(|k| self.coeff(k) + other.coeff(k)).collect(),
        }
    }

    /// `self * a`, coefficient-wise.
    pub fn scaled(&self, a: f64) -> Spectral {
        Spectral {
            coeffs: self.coeffs.iter().map(|c| c * a).collect(),
        }
    }

    /// Coefficient-wise `(self - earlier) / dt`: the difference quotient of two snapshots.
    pub fn difference_quotient(&self, earlier: &Spectral, dt: f64) -> Spectral {
        let k = self.kmax().max(earlier.kmax()) as i64;
        Spectral {
            coeffs: (-k..=k)
                .map(|k| (self.coeff(k) - earlier.coeff(k)) / dt)
                .collect(),
        }
    }

    /// Length `int |Y_rho| drho` (trapezoidal rule on a fine grid: spectrally accurate).
    pub fn length(&self) -> f64 {
        let m = 4 * (2 * self.kmax() + 1);
        let d = self.derivative_nodes(m, 1);
        d.iter().map(|p| p[0].hypot(p[1])).sum::<f64>() / m as f64
    }
}

thread_local! {
    /// One planner per thread: rustfft caches its plans, and evaluations of snapshots
    /// happen thousands of times per run at a handful of sizes.
    static PLANNER: std::cell::RefCell<FftPlanner<f64>> =
        std::cell::RefCell::new(FftPlanner::new());
}

fn inverse_plan(n: usize) -> Arc<dyn Fft<f64>> {
    PLANNER.with(|p| p.borrow_mut().plan_fft_inverse(n))
}

/// Numerical settings of a reference flow.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct ReferenceConfig {
    /// Collocation points `N` (Fourier modes `|k| <= N/3` are kept).
    pub modes: usize,
    /// Largest RK4 step; each requested time interval is split into equal steps no larger.
    pub max_dt: f64,
    /// Relative residual at which the CG solve for `beta_0` stops.
    pub cg_tolerance: f64,
}

impl ReferenceConfig {
    pub fn new(modes: usize, max_dt: f64) -> Self {
        ReferenceConfig {
            modes,
            max_dt,
            cg_tolerance: 1e-14,
        }
    }
}

/// The right-hand side `V_0[Y] = -kappa n + beta_0 tau` of `Y^[0]` (eq. `comparison-flows`),
/// on the Fourier coefficients of `z = x + i y` in FFT layout (`N` entries, zero beyond
/// `|k| <= N/3`).
///
/// Formulas (paper Lemma `lem:Y-derivatives`, `n = R tau = -i tau` as a complex number,
/// `g = |Y_rho|`):
/// `kappa = Im(conj(z_rho) z_rhorho) / g^3`, `g_rho = Re(conj(z_rho) z_rhorho) / g`,
/// `kappa_s = kappa_rho / g`, and `beta_0` solves eq. `comparison-beta0-lambda`
/// `(-d_ss + kappa^2) beta = (1/(4 lambda)) g_rho kappa^2 - 3 kappa d_s kappa`.
/// Multiplied by `g` this is `-(beta_rho / g)_rho + g kappa^2 beta = g f`, symmetric
/// positive definite in `L2(drho)` (the constant mode sees `int g kappa^2 > 0`); it is
/// solved by CG on the band `|k| <= N/3` with the constant-coefficient preconditioner
/// `mean(1/g) (2 pi k)^2 + mean(g kappa^2)` (about 12 iterations to 1e-14 for the
/// paper's curves).
/// Then `V_0 = (i kappa + beta) z_rho / g`.
pub struct V0 {
    n: usize,
    kmax: usize,
    lambda: f64,
    tol: f64,
    fwd: Arc<dyn Fft<f64>>,
    inv: Arc<dyn Fft<f64>>,
    k: Vec<f64>,
    band: Vec<bool>,
    zr: Vec<C64>,
    zrr: Vec<C64>,
    zrrr: Vec<C64>,
    a: Vec<f64>,
    c: Vec<f64>,
    buf: Vec<C64>,
    beta: Vec<C64>,
    r: Vec<C64>,
    p: Vec<C64>,
    q: Vec<C64>,
    zpre: Vec<C64>,
    /// CG iterations of the last solve.
    pub last_iterations: usize,
    /// Most CG iterations of any solve so far.
    pub max_iterations: usize,
}

impl V0 {
    pub fn new(n: usize, lambda: f64, tol: f64) -> Self {
        let mut planner = FftPlanner::new();
        let kmax = n / 3;
        let k: Vec<f64> = (0..n).map(|i| TAU * wavenumber(i, n) as f64).collect();
        let band = (0..n)
            .map(|i| wavenumber(i, n).unsigned_abs() as usize <= kmax)
            .collect();
        let z = || vec![C64::default(); n];
        V0 {
            n,
            kmax,
            lambda,
            tol,
            fwd: planner.plan_fft_forward(n),
            inv: planner.plan_fft_inverse(n),
            k,
            band,
            zr: z(),
            zrr: z(),
            zrrr: z(),
            a: vec![0.0; n],
            c: vec![0.0; n],
            buf: z(),
            beta: z(),
            r: z(),
            p: z(),
            q: z(),
            zpre: z(),
            last_iterations: 0,
            max_iterations: 0,
        }
    }

    /// Collocation points `N`.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Largest kept wave number `N/3`.
    pub fn kmax(&self) -> usize {
        self.kmax
    }

    /// Physical values of the coefficients `mult(k) zhat_k` (unnormalised inverse FFT of
    /// coefficients normalised by `1/N`).
    fn synth(&self, zhat: &[C64], mult: impl Fn(f64) -> C64, out: &mut [C64]) {
        for i in 0..self.n {
            out[i] = if self.band[i] {
                zhat[i] * mult(self.k[i])
            } else {
                C64::default()
            };
        }
        self.inv.process(out);
    }

    /// Fourier coefficients (FFT layout, `1/N` normalised, band-limited) of real or
    /// complex grid values in `buf`.
    fn analyse(&self, buf: &mut [C64]) {
        self.fwd.process(buf);
        let s = 1.0 / self.n as f64;
        for i in 0..self.n {
            buf[i] = if self.band[i] {
                buf[i] * s
            } else {
                C64::default()
            };
        }
    }

    /// `A u = -(a u_rho)_rho + c u` on real band-limited `u` given by its coefficients,
    /// with two FFTs: one inverse FFT of `u + i u_rho` (both real), one forward FFT of
    /// `a u_rho + i c u`, whose two real parts are separated by Hermitian symmetry.
    fn apply(&mut self, u: &[C64], out: &mut [C64]) {
        let n = self.n;
        for i in 0..n {
            let ik = C64::new(0.0, self.k[i]);
            self.buf[i] = u[i] + C64::new(0.0, 1.0) * (ik * u[i]);
        }
        self.inv.process(&mut self.buf);
        for i in 0..n {
            let (val, der) = (self.buf[i].re, self.buf[i].im);
            self.buf[i] = C64::new(self.a[i] * der, self.c[i] * val);
        }
        self.fwd.process(&mut self.buf);
        let s = 1.0 / n as f64;
        for i in 0..n {
            if !self.band[i] {
                out[i] = C64::default();
                continue;
            }
            let w = self.buf[i] * s;
            let wm = self.buf[(n - i) % n].conj() * s;
            let qa = (w + wm) * 0.5; // coefficients of a u_rho
            let pc = (w - wm) * C64::new(0.0, -0.5); // coefficients of c u
            out[i] = -C64::new(0.0, self.k[i]) * qa + pc;
        }
    }

    fn dot(&self, x: &[C64], y: &[C64]) -> f64 {
        x.iter()
            .zip(y)
            .map(|(a, b)| a.re * b.re + a.im * b.im)
            .sum()
    }

    /// `V_0[Y]` for the coefficients `zhat` (FFT layout); returns into `out`.
    pub fn velocity(&mut self, t: f64, zhat: &[C64], out: &mut [C64]) -> Res<()> {
        let n = self.n;
        let (mut zr, mut zrr, mut zrrr) = (
            std::mem::take(&mut self.zr),
            std::mem::take(&mut self.zrr),
            std::mem::take(&mut self.zrrr),
        );
        self.synth(zhat, |k| C64::new(0.0, k), &mut zr);
        self.synth(zhat, |k| C64::new(-k * k, 0.0), &mut zrr);
        self.synth(zhat, |k| C64::new(0.0, -k * k * k), &mut zrrr);
        // Geometry on the grid and the right-hand side g f of the beta equation (in r).
        let quarter_lambda = 0.25 / self.lambda;
        let mut kappa = vec![0.0; n];
        for i in 0..n {
            let g = zr[i].norm();
            if !(g.is_finite() && g > 0.0) {
                self.zr = zr;
                self.zrr = zrr;
                self.zrrr = zrrr;
                return Err(ReferenceError::Degenerate {
                    t,
                    what: format!("|Y_rho| = {g} at rho = {}", i as f64 / n as f64),
                });
            }
            let cr = zr[i].conj() * zrr[i];
            let g_rho = cr.re / g;
            let cross = cr.im;
            let kap = cross / (g * g * g);
            let cross_rho = (zr[i].conj() * zrrr[i]).im;
            let kap_rho = cross_rho / (g * g * g) - 3.0 * cross * g_rho / (g * g * g * g);
            let f = quarter_lambda * g_rho * kap * kap - 3.0 * kap * kap_rho / g;
            kappa[i] = kap;
            self.a[i] = 1.0 / g;
            self.c[i] = g * kap * kap;
            self.r[i] = C64::new(g * f, 0.0);
        }
        let mut r = std::mem::take(&mut self.r);
        self.analyse(&mut r);
        self.r = r;
        self.solve_beta(t)?;
        // beta on the grid, then V_0 = (i kappa + beta) z_rho / g.
        let mut beta_phys = std::mem::take(&mut self.buf);
        self.synth(&self.beta.clone(), |_| C64::new(1.0, 0.0), &mut beta_phys);
        for i in 0..n {
            let g = zr[i].norm();
            out[i] = C64::new(beta_phys[i].re, kappa[i]) * zr[i] / g;
        }
        self.buf = beta_phys;
        self.analyse(out);
        self.zr = zr;
        self.zrr = zrr;
        self.zrrr = zrrr;
        Ok(())
    }

    /// Preconditioned CG for `A beta = r` (coefficients in `self.r`) into `self.beta`.
    fn solve_beta(&mut self, t: f64) -> Res<()> {
        let n = self.n;
        let a_mean = self.a.iter().sum::<f64>() / n as f64;
        let c_mean = self.c.iter().sum::<f64>() / n as f64;
        let precond: Vec<f64> = (0..n)
            .map(|i| {
                if self.band[i] {
                    1.0 / (a_mean * self.k[i] * self.k[i] + c_mean)
                } else {
                    0.0
                }
            })
            .collect();
        // Stop on the residual in the preconditioned norm `sqrt(r . M^-1 r)` relative to
        // that of the right-hand side: it measures the error of beta in the energy norm
        // and, unlike the plain 2-norm, is not dominated by the rounding of the highest
        // modes (where A ~ (2 pi K)^2 / |Y_rho| amplifies eps by ~1e5).
        let rhs_m: f64 = (0..n)
            .map(|i| self.r[i].norm_sqr() * precond[i])
            .sum::<f64>()
            .sqrt();
        let mut q = std::mem::take(&mut self.q);
        // Cold start from beta = 0, never from the previous solve: a warm start made the
        // CG error lag behind the solution systematically, and that lag was measured to
        // add ~2e-15 per RK4 step to the flower's coefficients (5e-11 at T with 2^-18
        // steps); from zero, the flow converged like dt^4 and V_0 is a function of Y alone.
        for b in self.beta.iter_mut() {
            *b = C64::default();
        }
        let mut res = std::mem::take(&mut self.r);
        let mut zp = std::mem::take(&mut self.zpre);
        let mut p = std::mem::take(&mut self.p);
        for i in 0..n {
            zp[i] = res[i] * precond[i];
            p[i] = zp[i];
        }
        let mut rz = self.dot(&res, &zp);
        let mut it = 0;
        let limit = 300;
        let relative = |rz: f64| rz.max(0.0).sqrt() / rhs_m.max(f64::MIN_POSITIVE);
        let mut rel = relative(rz);
        let mut failure = None;
        while rel > self.tol && rhs_m > 0.0 {
            if it == limit {
                failure = Some(rel);
                break;
            }
            self.apply(&p, &mut q);
            let pq = self.dot(&p, &q);
            if pq <= 0.0 {
                // Rounding has destroyed the conjugacy: accept only a solve that is
                // already accurate.
                if rel > 1e3 * self.tol {
                    failure = Some(rel);
                }
                break;
            }
            let alpha = rz / pq;
            for i in 0..n {
                self.beta[i] += p[i] * alpha;
                res[i] -= q[i] * alpha;
                zp[i] = res[i] * precond[i];
            }
            let rz_new = self.dot(&res, &zp);
            let b = rz_new / rz;
            rz = rz_new;
            for i in 0..n {
                p[i] = zp[i] + p[i] * b;
            }
            rel = relative(rz);
            it += 1;
        }
        self.r = res;
        self.q = q;
        self.zpre = zp;
        self.p = p;
        if let Some(residual) = failure {
            return Err(ReferenceError::BetaSolve {
                t,
                iterations: it,
                residual,
            });
        }
        self.last_iterations = it;
        self.max_iterations = self.max_iterations.max(it);
        Ok(())
    }
}

impl Ode for V0 {
    type Error = ReferenceError;
    fn dim(&self) -> usize {
        self.n
    }
    fn rhs(&mut self, t: f64, y: &[C64], dy: &mut [C64]) -> Res<()> {
        self.velocity(t, y, dy)
    }
}

/// The flow `Y^[0]` for one initial curve and one `lambda`, advanced on request.
pub struct ReferenceFlow {
    cfg: ReferenceConfig,
    rhs: V0,
    rk: Rk4,
    zhat: Vec<C64>,
    t: f64,
    steps: u64,
    /// Sum of the RK4 increments since the last [`ReferenceFlow::take_increment`].
    increment: Vec<C64>,
}

impl ReferenceFlow {
    /// `Y^[0]` starting from the smooth shape `X_0` with `tau = lambda h^2`.
    pub fn new(shape: &Shape, lambda: f64, cfg: ReferenceConfig) -> Res<Self> {
        shape
            .check()
            .map_err(|e| ReferenceError::Setup(format!("initial shape: {e}")))?;
        if !(lambda.is_finite() && lambda > 0.0) {
            return Err(ReferenceError::Setup(format!(
                "lambda = {lambda} must be finite and > 0"
            )));
        }
        if cfg.modes < 12 {
            return Err(ReferenceError::Setup(format!(
                "N = {} collocation points are too few",
                cfg.modes
            )));
        }
        if !(cfg.max_dt.is_finite() && cfg.max_dt > 0.0) {
            return Err(ReferenceError::Setup(format!(
                "max_dt = {} must be finite and > 0",
                cfg.max_dt
            )));
        }
        let n = cfg.modes;
        let rhs = V0::new(n, lambda, cfg.cg_tolerance);
        let mut zhat: Vec<C64> = (0..n)
            .map(|j| {
                let p = shape.eval(j as f64 / n as f64).0;
                C64::new(p[0], p[1])
            })
            .collect();
        rhs.fwd.process(&mut zhat);
        let total: f64 = zhat.iter().map(|c| c.norm()).sum::<f64>() / n as f64;
        let mut lost = 0.0f64;
        for (i, c) in zhat.iter_mut().enumerate() {
            *c /= n as f64;
            if !rhs.band[i] {
                lost = lost.max(c.norm());
                *c = C64::default();
            }
        }
        // The initial data must be band-limited far below what is measured (the paper's
        // shapes are trigonometric polynomials: `lost` is the FFT's rounding, ~eps).
        if lost > 1e-14 * total.max(1.0) {
            return Err(ReferenceError::Unresolved {
                modes: n,
                kept: rhs.kmax,
                lost,
            });
        }
        Ok(ReferenceFlow {
            cfg,
            rhs,
            rk: Rk4::default(),
            increment: vec![C64::default(); n],
            zhat,
            t: 0.0,
            steps: 0,
        })
    }

    pub fn config(&self) -> ReferenceConfig {
        self.cfg
    }

    /// Current time.
    pub fn t(&self) -> f64 {
        self.t
    }

    /// RK4 steps taken so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Largest number of CG iterations of any `beta_0` solve so far.
    pub fn max_cg_iterations(&self) -> usize {
        self.rhs.max_iterations
    }

    /// Advances to time `t >= self.t()` in equal RK4 steps no larger than `max_dt`.
    pub fn advance_to(&mut self, t: f64) -> Res<()> {
        let span = t - self.t;
        if span < 0.0 {
            return Err(ReferenceError::Setup(format!(
                "cannot go back from t = {} to t = {t}",
                self.t
            )));
        }
        if span == 0.0 {
            return Ok(());
        }
        let steps = (span / self.cfg.max_dt - 1e-9).ceil().max(1.0) as u64;
        let dt = span / steps as f64;
        for s in 0..steps {
            let ts = self.t + s as f64 * dt;
            self.rk.step(&mut self.rhs, ts, &mut self.zhat, dt)?;
            for (acc, inc) in self.increment.iter_mut().zip(&self.rk.last_increment) {
                *acc += inc;
            }
        }
        self.steps += steps;
        self.t = t;
        if self
            .zhat
            .iter()
            .any(|c| !c.re.is_finite() || !c.im.is_finite())
        {
            return Err(ReferenceError::Degenerate {
                t,
                what: "non-finite Fourier coefficients (unstable time step?)".into(),
            });
        }
        Ok(())
    }

    /// `Y` at the current time.
    pub fn curve(&self) -> Spectral {
        Spectral::from_fft_layout(&self.zhat, self.rhs.kmax)
    }

    /// `Y(t) - Y(t_0)` since the previous call (or the start), as the sum of the RK4
    /// increments: the difference quotient `(Y(t + tau) - Y(t)) / tau` of the literal
    /// defect then keeps full relative accuracy instead of losing `eps |Y| / tau`.
    pub fn take_increment(&mut self) -> Spectral {
        let s = Spectral::from_fft_layout(&self.increment, self.rhs.kmax);
        for c in self.increment.iter_mut() {
            *c = C64::default();
        }
        s
    }

    /// `Y_t = V_0[Y]` at the current time.
    pub fn velocity(&mut self) -> Res<Spectral> {
        let mut out = vec![C64::default(); self.cfg.modes];
        let zhat = self.zhat.clone();
        self.rhs.velocity(self.t, &zhat, &mut out)?;
        Ok(Spectral::from_fft_layout(&out, self.rhs.kmax))
    }

    /// `max_rho |Y_rho|^{-2} (2 pi K)^2`: the largest eigenvalue magnitude of the
    /// linearised flow `Y_t ~ Y_rhorho / |Y_rho|^2`, for choosing a stable step
    /// (RK4 is stable on the negative real axis up to 2.78).
    pub fn stiffness(&self) -> f64 {
        let d = self.curve().derivative_nodes(self.cfg.modes, 1);
        let gmin = d
            .iter()
            .map(|p| p[0].hypot(p[1]))
            .fold(f64::INFINITY, f64::min);
        (TAU * self.rhs.kmax as f64 / gmin).powi(2)
    }
}

/// The exact `Y^[0]` of a circle `c + R0 e^{2 pi i rho}`: `beta_0 = 0` (uniform
/// parametrisation, `kappa` constant) and `R(t) = sqrt(R0^2 - 2 t)` (SPEC §3).
pub fn circle_exact(radius: f64, centre: [f64; 2], t: f64, kmax: usize) -> Spectral {
    Spectral::circle((radius * radius - 2.0 * t).sqrt(), centre, kmax)
}

/// Estimated reference error from the two companion runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct ReferenceEstimate {
    /// `max_t max_rho |Y_N - Y_{3N/2}|` over the times visited.
    pub space: f64,
    /// `max_t max_rho |Y_dt - Y_{dt/2}|`.
    pub time: f64,
    /// The same for `Y_rho`.
    pub space_derivative: f64,
    pub time_derivative: f64,
}

impl ReferenceEstimate {
    /// Upper bound of the position error `max |Y - Y_exact|` (either companion run).
    pub fn position(&self) -> f64 {
        self.space.max(self.time)
    }
    pub fn derivative(&self) -> f64 {
        self.space_derivative.max(self.time_derivative)
    }
}

/// A reference flow with its two companion runs (`3N/2` points; half the step), advanced
/// in lockstep so that each quantity can be computed three times.
pub struct CheckedReference {
    pub main: ReferenceFlow,
    pub fine_space: ReferenceFlow,
    pub fine_time: ReferenceFlow,
    estimate: ReferenceEstimate,
}

impl CheckedReference {
    pub fn new(shape: &Shape, lambda: f64, cfg: ReferenceConfig) -> Res<Self> {
        let main = ReferenceFlow::new(shape, lambda, cfg)?;
        let fine_space = ReferenceFlow::new(
            shape,
            lambda,
            ReferenceConfig {
                modes: cfg.modes * 3 / 2,
                // Same steps: the difference is the spatial error alone (the finer grid is
                // stiffer by (3/2)^2; callers keep max_dt well inside RK4's stability).
                ..cfg
            },
        )?;
        let fine_time = ReferenceFlow::new(
            shape,
            lambda,
            ReferenceConfig {
                max_dt: cfg.max_dt / 2.0,
                ..cfg
            },
        )?;
        Ok(CheckedReference {
            main,
            fine_space,
            fine_time,
            estimate: ReferenceEstimate::default(),
        })
    }

    /// Advances all three runs (in parallel) and updates the estimate.
    pub fn advance_to(&mut self, t: f64) -> Res<()> {
        let (a, (b, c)) = rayon::join(
            || self.main.advance_to(t),
            || {
                rayon::join(
                    || self.fine_space.advance_to(t),
                    || self.fine_time.advance_to(t),
                )
            },
        );
        a?;
        b?;
        c?;
        let (m, s, d) = (
            self.main.curve(),
            self.fine_space.curve(),
            self.fine_time.curve(),
        );
        let e = &mut self.estimate;
        e.space = e.space.max(m.sup_distance(&s));
        e.time = e.time.max(m.sup_distance(&d));
        e.space_derivative = e.space_derivative.max(m.sup_distance_derivative(&s));
        e.time_derivative = e.time_derivative.max(m.sup_distance_derivative(&d));
        Ok(())
    }

    pub fn estimate(&self) -> ReferenceEstimate {
        self.estimate
    }

    /// The three runs: main first.
    pub fn runs_mut(&mut self) -> [&mut ReferenceFlow; 3] {
        [&mut self.main, &mut self.fine_space, &mut self.fine_time]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spectral_evaluation_agrees_with_the_fft_grid() {
        let c = Spectral {
            coeffs: (-3..=3)
                .map(|k: i64| C64::new(0.1 * k as f64, 1.0 / (1.0 + (k * k) as f64)))
                .collect(),
        };
        let grid = c.nodes(10);
        let der = c.derivative_nodes(10, 1);
        let edges = c.edges(10);
        for j in 0..10 {
            let (p, d) = c.eval(j as f64 / 10.0);
            let (q, _) = c.eval((j as f64 - 1.0) / 10.0);
            for i in 0..2 {
                assert!((p[i] - grid[j][i]).abs() < 1e-14);
                assert!((d[i] - der[j][i]).abs() < 1e-13);
                assert!((p[i] - q[i] - edges[j][i]).abs() < 1e-14);
            }
        }
    }
}
