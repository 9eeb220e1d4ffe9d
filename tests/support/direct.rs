//! The truncated flow `Y_t = V_0[Y] + h^2 V_2[Y]` integrated directly, against the
//! expansion `Y^[0] + h^2 Z` of `bgn_ensemble::paper::reference_flow_y2`.

use bgn_ensemble::Shape;
use bgn_ensemble::paper::reference_flow_y2::{FlowError, SpectralConfig, Velocities, Y2Reference};
use bgn_ensemble::paper::spectral::{Ode, Rk4, to_complex, to_points};
use rustfft::num_complex::Complex64;

/// The truncated flow `Y_t = V_0[Y] + h^2 V_2[Y]` for [`Rk4`] (points as `x + i y`).
struct TruncatedFlow<'a> {
    vel: &'a Velocities,
    h2: f64,
}

impl Ode for TruncatedFlow<'_> {
    type Error = FlowError;
    fn dim(&self) -> usize {
        self.vel.grid().len()
    }
    fn rhs(&mut self, t: f64, y: &[Complex64], dy: &mut [Complex64]) -> Result<(), FlowError> {
        let (v0, v2) = self
            .vel
            .v0_v2(&to_points(y))
            .map_err(|source| FlowError::Solve { t, source })?;
        for (d, (a, b)) in dy.iter_mut().zip(v0.iter().zip(&v2)) {
            *d = Complex64::new(a[0] + self.h2 * b[0], a[1] + self.h2 * b[1]);
        }
        Ok(())
    }
}

/// The truncated flow `Y_t = V_0[Y] + h^2 V_2[Y]` integrated directly (RK4, step `dt`,
/// `steps` steps) on a coarse grid of `n` points, where it is stable, and `Y^[0] + h^2 Z`
/// on the same grid and steps: returns the largest nodal difference of the two at the
/// final time on the grid.
pub fn direct_y2(shape: &Shape, n: usize, h: f64, dt: f64, steps: usize) -> Result<f64, FlowError> {
    let vel = Velocities::new(n);
    let mut y: Vec<Complex64> = vel
        .dealias(&shape.sample(n))
        .into_iter()
        .map(to_complex)
        .collect();
    let mut flow = TruncatedFlow {
        vel: &vel,
        h2: h * h,
    };
    let mut rk = Rk4::default();
    for s in 0..steps {
        rk.step(&mut flow, s as f64 * dt, &mut y, dt)?;
        let size = y.iter().map(|c| c.norm()).fold(0.0, f64::max);
        if !size.is_finite() || size > 1e3 {
            return Err(FlowError::BlowUp {
                t: (s + 1) as f64 * dt,
                size,
            });
        }
    }
    let r = Y2Reference::run(shape, SpectralConfig { n, substeps: 1 }, dt, steps)?;
    let expansion = r.position(steps, h * h);
    Ok(to_points(&y)
        .iter()
        .zip(&expansion)
        .map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1]))
        .fold(0.0, f64::max))
}
