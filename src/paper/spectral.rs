//! The spectral toolkit shared by the reference flows `Y^[0]` and `Y^[2]` and the lemma
//! checks: grid calculus on a uniform periodic grid ([`Grid`]: spectral derivatives, nodal
//! differences, hat-function integrals), the classical RK4 integrator ([`Rk4`] over any
//! [`Ode`]), convergence [`rates`], the dual norms of nodal residuals, and the paper's end
//! time [`PAPER_T`].

#![allow(
    clippy::needless_range_loop,
    reason = "index loops follow the formulas"
)]

use std::f64::consts::PI;
use std::sync::Arc;

use rustfft::num_complex::Complex64;
use rustfft::num_complex::Complex64 as C64;
use rustfft::{Fft, FftPlanner};

/// The paper's end time `T = 13/128` (Section 6, both tables).
pub const PAPER_T: f64 = 13.0 / 128.0;

/// Observed orders `log2(e_{i-1} / e_i)` between successive levels (`h` halved); `None`
/// for the first level or where either value is not positive.
pub fn rates(values: &[f64]) -> Vec<Option<f64>> {
    (0..values.len())
        .map(|i| {
            if i == 0 || !(values[i] > 0.0 && values[i - 1] > 0.0) {
                None
            } else {
                Some((values[i - 1] / values[i]).log2())
            }
        })
        .collect()
}

/// A point or vector of the plane.
pub type V2 = [f64; 2];

/// `a . b`.
#[inline]
pub fn dot(a: V2, b: V2) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}
/// `a + b`.
#[inline]
pub fn add(a: V2, b: V2) -> V2 {
    [a[0] + b[0], a[1] + b[1]]
}
/// `a - b`.
#[inline]
pub fn sub(a: V2, b: V2) -> V2 {
    [a[0] - b[0], a[1] - b[1]]
}
/// `s a`.
#[inline]
pub fn scale(s: f64, a: V2) -> V2 {
    [s * a[0], s * a[1]]
}
/// `|a|`.
#[inline]
pub fn norm(a: V2) -> f64 {
    a[0].hypot(a[1])
}
/// `R`, the clockwise rotation by pi/2: `R(a, b) = (b, -a)` (SPEC §1).
#[inline]
pub fn rot(a: V2) -> V2 {
    [a[1], -a[0]]
}

/// Relative size below which a Fourier coefficient is taken as rounding noise
/// (about 50 eps; see [`Grid::apply_filtered`]).
pub const NOISE_FLOOR: f64 = 1e-14;

/// A uniform periodic grid of `n` points on `I = R/Z` with its FFTs.
#[derive(Clone)]
pub struct Grid {
    n: usize,
    fwd: Arc<dyn Fft<f64>>,
    inv: Arc<dyn Fft<f64>>,
    floor: f64,
}

impl std::fmt::Debug for Grid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Grid({})", self.n)
    }
}

impl Grid {
    /// A grid of `n` points; `n` must be even (the Nyquist mode is dropped by every
    /// spectral operation, which makes the derivative matrix exactly antisymmetric).
    pub fn new(n: usize) -> Self {
        assert!(n >= 4 && n.is_multiple_of(2), "grid size {n} must be even");
        let mut planner = FftPlanner::new();
        Grid {
            n,
            fwd: planner.plan_fft_forward(n),
            inv: planner.plan_fft_inverse(n),
            floor: NOISE_FLOOR,
        }
    }

    /// The same grid whose derivatives keep every coefficient (no noise floor): linear
    /// derivative operators, as a time integrator needs (a threshold would make the
    /// velocity jump by rounding-sized amounts as coefficients cross it).
    pub fn linear(mut self) -> Self {
        self.floor = 0.0;
        self
    }

    /// Number of grid points.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Always false: a grid has at least four points.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The grid points `rho_i = i/n`.
    pub fn points(&self) -> Vec<f64> {
        (0..self.n).map(|i| i as f64 / self.n as f64).collect()
    }

    /// The signed wavenumber of FFT index `i`, `None` for the Nyquist index.
    fn wavenumber(&self, i: usize) -> Option<f64> {
        let n = self.n;
        if 2 * i == n {
            None
        } else if 2 * i < n {
            Some(i as f64)
        } else {
            Some(i as f64 - n as f64)
        }
    }

    /// Applies the Fourier multiplier `m(k)` to the real samples `f` (Nyquist mode dropped).
    pub fn apply(&self, f: &[f64], m: impl Fn(f64) -> Complex64) -> Vec<f64> {
        self.apply_filtered(f, m, 0.0)
    }

    /// [`Grid::apply`] after dropping every coefficient below `floor` times the largest.
    ///
    /// A resolved analytic field has coefficients that decay exponentially down to a
    /// plateau of rounding noise (~1e-16 of the largest); a derivative of order `p`
    /// multiplies that noise by `(pi N)^p` (1e-4 for the third derivative at N = 2048), so
    /// the derivatives drop the plateau first (`floor` = [`NOISE_FLOOR`]).
    pub fn apply_filtered(&self, f: &[f64], m: impl Fn(f64) -> Complex64, floor: f64) -> Vec<f64> {
        assert_eq!(f.len(), self.n);
        let mut c: Vec<Complex64> = f.iter().map(|&x| Complex64::new(x, 0.0)).collect();
        self.fwd.process(&mut c);
        let inv_n = 1.0 / self.n as f64;
        let cut = floor * c.iter().map(|z| z.norm()).fold(0.0, f64::max);
        for (i, ci) in c.iter_mut().enumerate() {
            *ci = match self.wavenumber(i) {
                Some(k) if ci.norm() > cut || cut == 0.0 => *ci * m(k) * inv_n,
                _ => Complex64::new(0.0, 0.0),
            };
        }
        self.inv.process(&mut c);
        c.iter().map(|z| z.re).collect()
    }

    /// Applies a multiplier to both components of a vector field.
    pub fn apply_v(&self, u: &[V2], m: impl Fn(f64) -> Complex64 + Copy) -> Vec<V2> {
        self.apply_v_filtered(u, m, 0.0)
    }

    fn apply_v_filtered(
        &self,
        u: &[V2],
        m: impl Fn(f64) -> Complex64 + Copy,
        floor: f64,
    ) -> Vec<V2> {
        let x: Vec<f64> = u.iter().map(|p| p[0]).collect();
        let y: Vec<f64> = u.iter().map(|p| p[1]).collect();
        let (x, y) = (
            self.apply_filtered(&x, m, floor),
            self.apply_filtered(&y, m, floor),
        );
        x.into_iter().zip(y).map(|(a, b)| [a, b]).collect()
    }

    /// The spectral derivative `d^order f / d rho^order` (noise plateau dropped unless
    /// the grid is [`Grid::linear`]).
    pub fn d(&self, f: &[f64], order: u32) -> Vec<f64> {
        self.apply_filtered(
            f,
            |k| Complex64::new(0.0, 2.0 * PI * k).powu(order),
            self.floor,
        )
    }

    /// The spectral derivative of a vector field.
    pub fn dv(&self, u: &[V2], order: u32) -> Vec<V2> {
        self.apply_v_filtered(
            u,
            |k| Complex64::new(0.0, 2.0 * PI * k).powu(order),
            self.floor,
        )
    }

    /// Grid stride of the nodes of a `J`-node polygon (`J` must divide `n`).
    pub fn stride(&self, nodes: usize) -> usize {
        assert!(
            nodes >= 3 && self.n.is_multiple_of(nodes),
            "J = {nodes} must divide the grid size {}",
            self.n
        );
        self.n / nodes
    }

    /// Samples a grid field at the `J` nodes `rho_j = j/J`.
    pub fn at_nodes<T: Copy>(&self, f: &[T], nodes: usize) -> Vec<T> {
        let s = self.stride(nodes);
        (0..nodes).map(|j| f[j * s]).collect()
    }

    /// `int_I f psi_j drho` for the `J` hat functions (exact in Fourier space).
    pub fn hat(&self, f: &[f64], nodes: usize) -> Vec<f64> {
        let h = 1.0 / nodes as f64;
        let g = self.apply(f, |k| Complex64::new(h * sinc2(PI * k * h), 0.0));
        self.at_nodes(&g, nodes)
    }

    /// `int_I u psi_j drho` for a vector field.
    pub fn hat_v(&self, u: &[V2], nodes: usize) -> Vec<V2> {
        let h = 1.0 / nodes as f64;
        let g = self.apply_v(u, |k| Complex64::new(h * sinc2(PI * k * h), 0.0));
        self.at_nodes(&g, nodes)
    }

    /// Backward nodal differences `u(rho_j) - u(rho_j - h)`, `j = 0..J`.
    pub fn backward_diff(&self, u: &[V2], nodes: usize) -> Vec<V2> {
        let h = 1.0 / nodes as f64;
        // 1 - e^{-i theta} = 2 i sin(theta/2) e^{-i theta/2}, accurate for small theta.
        let g = self.apply_v(u, |k| {
            let th = 2.0 * PI * k * h;
            Complex64::new(0.0, 2.0 * (0.5 * th).sin()) * Complex64::from_polar(1.0, -0.5 * th)
        });
        self.at_nodes(&g, nodes)
    }

    /// Second nodal differences `u(rho_j + h) - 2 u(rho_j) + u(rho_j - h)`.
    pub fn second_diff(&self, u: &[V2], nodes: usize) -> Vec<V2> {
        let h = 1.0 / nodes as f64;
        let g = self.apply_v(u, |k| {
            let s = (PI * k * h).sin();
            Complex64::new(-4.0 * s * s, 0.0)
        });
        self.at_nodes(&g, nodes)
    }
}

fn sinc2(x: f64) -> f64 {
    if x.abs() < 1e-8 {
        1.0 - x * x / 3.0
    } else {
        let s = x.sin() / x;
        s * s
    }
}

/// Dual norm `(sum_j |r_j|^2 / h)^{1/2}` of a nodal residual against `||.||_{0,h}`.
pub fn dual_norm(r: &[f64]) -> f64 {
    let h = 1.0 / r.len() as f64;
    (r.iter().map(|x| x * x).sum::<f64>() / h).sqrt()
}

/// Dual norm of a vector nodal residual.
pub fn dual_norm_v(r: &[V2]) -> f64 {
    let h = 1.0 / r.len() as f64;
    (r.iter().map(|&x| dot(x, x)).sum::<f64>() / h).sqrt()
}

/// The point `p` as the complex number `x + i y` (the layout of [`Ode`] states).
pub fn to_complex(p: V2) -> C64 {
    C64::new(p[0], p[1])
}

/// Complex numbers `x + i y` as points `[x, y]`.
pub fn to_points(c: &[C64]) -> Vec<V2> {
    c.iter().map(|z| [z.re, z.im]).collect()
}

/// An autonomous ODE `y' = F(y)` on a flat vector of complex numbers. The layout is the
/// ODE's business (for `Y^[0]`: the `N` Fourier coefficients of `z = x + i y`).
pub trait Ode {
    /// Why a right-hand side could not be evaluated.
    type Error;
    /// Length of the state vector.
    fn dim(&self) -> usize;
    /// Writes `F(y)` into `dy`; `t` is only used in error messages.
    fn rhs(&mut self, t: f64, y: &[C64], dy: &mut [C64]) -> Result<(), Self::Error>;
}

/// The classical fourth-order Runge–Kutta method with reusable stage storage.
///
/// The update `y <- y + increment` is compensated (Kahan summation): the increments are
/// ~1e-5 of `y` over ~10^4 steps, and the reference is meant to be accurate to a few eps.
#[derive(Clone, Debug, Default)]
pub struct Rk4 {
    k: [Vec<C64>; 4],
    tmp: Vec<C64>,
    /// Kahan compensation of `y` (the part of the increments lost to rounding).
    carry: Vec<C64>,
    /// The increment `dt/6 (k1 + 2 k2 + 2 k3 + k4)` of the last step, accurate to eps
    /// relative to itself (unlike a difference of two states, which loses eps |y|).
    pub last_increment: Vec<C64>,
}

impl Rk4 {
    /// One step `y <- y + dt/6 (k1 + 2 k2 + 2 k3 + k4)`.
    pub fn step<O: Ode>(
        &mut self,
        ode: &mut O,
        t: f64,
        y: &mut [C64],
        dt: f64,
    ) -> Result<(), O::Error> {
        let n = ode.dim();
        for k in &mut self.k {
            k.resize(n, C64::default());
        }
        self.tmp.resize(n, C64::default());
        self.carry.resize(n, C64::default());
        self.last_increment.resize(n, C64::default());
        let [k1, k2, k3, k4] = &mut self.k;
        ode.rhs(t, y, k1)?;
        for i in 0..n {
            self.tmp[i] = y[i] + k1[i] * (0.5 * dt);
        }
        ode.rhs(t + 0.5 * dt, &self.tmp, k2)?;
        for i in 0..n {
            self.tmp[i] = y[i] + k2[i] * (0.5 * dt);
        }
        ode.rhs(t + 0.5 * dt, &self.tmp, k3)?;
        for i in 0..n {
            self.tmp[i] = y[i] + k3[i] * dt;
        }
        ode.rhs(t + dt, &self.tmp, k4)?;
        for i in 0..n {
            let step = (k1[i] + (k2[i] + k3[i]) * 2.0 + k4[i]) * (dt / 6.0);
            self.last_increment[i] = step;
            let inc = step - self.carry[i];
            let sum = y[i] + inc;
            self.carry[i] = (sum - y[i]) - inc;
            y[i] = sum;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `y' = i y` on two components: RK4's error at `t = 1` falls by 2^4 when `dt` halves.
    struct Rotation;
    impl Ode for Rotation {
        type Error = ();
        fn dim(&self) -> usize {
            2
        }
        fn rhs(&mut self, _t: f64, y: &[C64], dy: &mut [C64]) -> Result<(), ()> {
            for (d, v) in dy.iter_mut().zip(y) {
                *d = C64::new(0.0, 1.0) * v;
            }
            Ok(())
        }
    }

    #[test]
    fn rk4_is_fourth_order() {
        let err = |steps: usize| {
            let mut y = vec![C64::new(1.0, 0.0), C64::new(0.0, 2.0)];
            let mut rk = Rk4::default();
            let dt = 1.0 / steps as f64;
            for s in 0..steps {
                rk.step(&mut Rotation, s as f64 * dt, &mut y, dt).unwrap();
            }
            let e = C64::new(1f64.cos(), 1f64.sin());
            (y[0] - e)
                .norm()
                .max((y[1] - C64::new(0.0, 2.0) * e).norm())
        };
        let (a, b) = (err(20), err(40));
        let order = (a / b).log2();
        // The leading error term dt^4 / 120 dominates rounding by far at these steps.
        assert!((order - 4.0).abs() < 0.1, "order {order}: {a:e} {b:e}");
    }

    #[test]
    fn rates_of_powers() {
        let r = rates(&[1.0, 0.25, 0.0625, 0.0]);
        assert_eq!(r[0], None);
        assert!((r[1].unwrap() - 2.0).abs() < 1e-15);
        assert!((r[2].unwrap() - 2.0).abs() < 1e-15);
        assert_eq!(r[3], None);
    }
}
