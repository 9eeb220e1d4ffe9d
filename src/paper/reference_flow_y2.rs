//! The second approximation flow `Y^[2]` of the paper (eq. `comparison-flows`), its defects
//! `d_h^[2]` and the superconvergence error `max_m ||X_h^m - I_h Y^[2](t_m)||_{1,h}`
//! (eq. `error bound h4`), next to the same quantities for `Y^[0]`.
//!
//! `Y^[2]_t = V_0[Y] + h^2 V_2[Y]` with `V_2 = alpha_2 n + beta_2 tau` (eqs.
//! `comparison-alpha2`, `comparison-beta2`) is ill-posed as a PDE: `alpha_2` contains
//! `-(1/2 + |Y_rho|^2/12) d_ss kappa`, a backward-parabolic fourth-order term that wins over
//! the parabolic `-kappa` above Fourier modes of order `1/h`. It is therefore represented
//! by its expansion in `h^2`,
//!
//! ```text
//! Y^[2] = Y^[0] + h^2 Z + O(h^4),   Z_t = DV_0[Y^[0]] Z + V_2[Y^[0]],   Z(0) = 0,
//! ```
//!
//! which is well posed (the linearisation of a parabolic flow plus a source) and serves
//! every `h` with one run. The difference `O(h^4)` is below the `O(h^4)` defect and below
//! the `O(h^4)` superconvergence error, and its effect on the tangential defect is
//! `O(h^2 * h^4)` (lem:force: the tangential stiffness load is Lipschitz with constant
//! `C h^2` in `|.|_{1,h}`), so the claimed orders carry over; the tests integrate the
//! truncated flow itself where it is stable (coarse grid, small `h`) to show the two agree
//! to `O(h^4)`.
//!
//! Discretisation: Fourier collocation in `rho` on `N` points (every derivative spectral),
//! the velocity de-aliased by the 2/3 rule (modes `|k| <= N/3` kept; plain collocation of
//! `Y^[0]` is unstable, SPEC §4), classical RK4 in time on a step that divides the finest
//! BGN step `tau = h_min^2` (the toolkit's [`Rk4`], on the stacked state `(Y, Z)`).
//! `DV_0[Y] Z` is a Richardson-extrapolated centred difference
//! of `V_0` in the direction `Z` (error `O(eps^4)` plus rounding `~1e-13/eps`, `eps =
//! 1e-3` relative). The state and the increment over every finest BGN step are stored, the
//! increment accumulated from the RK stages so that the difference quotient `v = (Y(t +
//! tau) - Y(t))/tau` of the literal defect carries rounding relative to `tau |V|`, not to
//! `|Y|`.
//!
//! BGN itself runs through the [`Solver`] (the CPU reference engine in f64), which stops
//! at every step time `t_m` for the measures.

#![allow(
    clippy::needless_range_loop,
    reason = "index loops follow the formulas"
)]

use rustfft::num_complex::Complex64;

use crate::backend::Backend;
use crate::backend::solver::{RunConfig, Solver};
use crate::model::curve::Batch;
use crate::model::real::Precision;
use crate::model::shapes::Shape;
use crate::model::state::{CurveParams, Ensemble};
use crate::model::status::Status;
use crate::paper::expansions::{FlowCoefficients, SmoothCurve, SolveError, velocity0};
use crate::paper::measures::Residuals;
use crate::paper::spectral::{self, Grid, Ode, PAPER_T, Rk4, V2, to_complex, to_points};

#[inline]
fn axpy(y: &mut [V2], a: f64, x: &[V2]) {
    for (p, q) in y.iter_mut().zip(x) {
        p[0] += a * q[0];
        p[1] += a * q[1];
    }
}

fn lin(terms: &[(f64, &[V2])]) -> Vec<V2> {
    let mut out = vec![[0.0; 2]; terms[0].1.len()];
    for (a, x) in terms {
        axpy(&mut out, *a, x);
    }
    out
}

/// Why a reference run failed.
#[derive(Debug, thiserror::Error)]
pub enum FlowError {
    #[error("reference flow at t = {t:.6}")]
    Solve { t: f64, source: SolveError },
    #[error("reference flow blew up at t = {t:.6} (max |Y| = {size:.3e})")]
    BlowUp { t: f64, size: f64 },
    #[error("BGN at J = {nodes} stopped at step {step} of {steps} with status {status}")]
    Bgn {
        nodes: usize,
        step: u64,
        steps: u64,
        status: Status,
    },
    #[error(transparent)]
    Solver(#[from] crate::model::error::Error),
    #[error("{0}")]
    Config(String),
}

/// The spectral setting of a reference run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpectralConfig {
    /// Collocation points `N` (even; must be a multiple of every `J` used).
    pub n: usize,
    /// RK4 steps per finest BGN step (at least; raised to what stability needs).
    pub substeps: usize,
}

impl Default for SpectralConfig {
    fn default() -> Self {
        SpectralConfig {
            n: 256,
            substeps: 1,
        }
    }
}

/// The flows' velocity fields on a grid, de-aliased.
#[derive(Clone, Debug)]
pub struct Velocities {
    grid: Grid,
    filtered: Grid,
    keep: f64,
}

impl Velocities {
    /// De-aliasing keeps `|k| <= N/3`.
    pub fn new(n: usize) -> Self {
        Velocities {
            grid: Grid::new(n).linear(),
            filtered: Grid::new(n),
            keep: (n / 3) as f64,
        }
    }

    /// The grid.
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// The 2/3-rule projection.
    pub fn dealias(&self, u: &[V2]) -> Vec<V2> {
        let keep = self.keep;
        self.grid.apply_v(u, |k| {
            Complex64::new(if k.abs() <= keep { 1.0 } else { 0.0 }, 0.0)
        })
    }

    fn curve(&self, y: &[V2]) -> SmoothCurve {
        SmoothCurve::from_samples(self.grid.clone(), y)
    }

    /// `V_0[Y]`.
    pub fn v0(&self, y: &[V2]) -> Result<Vec<V2>, SolveError> {
        Ok(self.dealias(&velocity0(&self.curve(y), 1.0)?.0))
    }

    /// `(V_0[Y], V_2[Y])`.
    ///
    /// `V_0` uses linear spectral derivatives (it drives the flow and is differentiated
    /// in [`Velocities::dv0`]); `V_2` contains derivatives of `Y` up to fifth order
    /// (`S_2[V_0, Y]`, `d_s alpha_2`), where plain spectral differentiation amplifies the
    /// rounding plateau by `(pi N)^5`, so it is computed with the noise floor of
    /// [`Grid::apply_filtered`]. It is only a source of `Z` (weighted by `h^2`).
    pub fn v0_v2(&self, y: &[V2]) -> Result<(Vec<V2>, Vec<V2>), SolveError> {
        let v0 = self.v0(y)?;
        let co = FlowCoefficients::new(&SmoothCurve::from_samples(self.filtered.clone(), y))?;
        Ok((v0, self.dealias(&co.v2)))
    }

    /// `DV_0[Y] Z` by `(4 D(e/2) - D(e))/3`, `D(e) = (V_0[Y + e Z] - V_0[Y - e Z])/(2e)`,
    /// with `e = 1e-3 / max|Z|`.
    pub fn dv0(&self, y: &[V2], z: &[V2]) -> Result<Vec<V2>, SolveError> {
        let zmax = z.iter().map(|p| p[0].hypot(p[1])).fold(0.0, f64::max);
        if zmax == 0.0 {
            return Ok(vec![[0.0; 2]; z.len()]);
        }
        let e = 1e-3 / zmax;
        let central = |e: f64| -> Result<Vec<V2>, SolveError> {
            let p = self.v0(&lin(&[(1.0, y), (e, z)]))?;
            let m = self.v0(&lin(&[(1.0, y), (-e, z)]))?;
            Ok(lin(&[(0.5 / e, &p), (-0.5 / e, &m)]))
        };
        let (d1, d2) = (central(e)?, central(0.5 * e)?);
        Ok(lin(&[(4.0 / 3.0, &d2), (-1.0 / 3.0, &d1)]))
    }
}

/// The stacked flow `(Y^[0], Z)`, `Y_t = V_0[Y]`, `Z_t = DV_0[Y] Z + V_2[Y]`, for [`Rk4`]:
/// points as complex numbers `x + i y`, `Y` in the first `N` entries and `Z` in the next.
struct ExpansionFlow<'a> {
    vel: &'a Velocities,
}

impl Ode for ExpansionFlow<'_> {
    type Error = FlowError;
    fn dim(&self) -> usize {
        2 * self.vel.grid().len()
    }
    fn rhs(&mut self, t: f64, y: &[Complex64], dy: &mut [Complex64]) -> Result<(), FlowError> {
        let n = self.vel.grid().len();
        let (yy, zz) = (to_points(&y[..n]), to_points(&y[n..]));
        let wrap = |source| FlowError::Solve { t, source };
        let (v0, v2) = self.vel.v0_v2(&yy).map_err(wrap)?;
        let dz = self.vel.dv0(&yy, &zz).map_err(wrap)?;
        for i in 0..n {
            dy[i] = to_complex(v0[i]);
            dy[n + i] = Complex64::new(dz[i][0] + v2[i][0], dz[i][1] + v2[i][1]);
        }
        Ok(())
    }
}

/// `Y^[0]` and `Z` at every finest BGN step `t_m = m tau_f`, `m = 0..=steps`, with the
/// increments over each step.
#[derive(Clone, Debug)]
pub struct Y2Reference {
    pub config: SpectralConfig,
    pub tau_f: f64,
    pub steps: usize,
    pub y0: Vec<Vec<V2>>,
    pub dy0: Vec<Vec<V2>>,
    pub z: Vec<Vec<V2>>,
    pub dz: Vec<Vec<V2>>,
}

impl Y2Reference {
    /// Integrates `Y^[0]` and `Z` from `shape` over `steps` finest steps of `tau_f`.
    pub fn run(
        shape: &Shape,
        config: SpectralConfig,
        tau_f: f64,
        steps: usize,
    ) -> Result<Self, FlowError> {
        let vel = Velocities::new(config.n);
        let y = vel.dealias(&shape.sample(config.n));
        let z = vec![[0.0; 2]; config.n];
        // Explicit RK4 is stable for dt |lambda| <= 2.78; the stiffest mode of the
        // de-aliased flow has lambda ~ -(2 pi N/3)^2 / min|Y_rho|^2 (V_0 ~ Y_ss). A safety
        // factor 0.3 covers the shrinking of the curve (|Y_rho| falls as it does).
        let lmin = vel
            .grid()
            .d(&y.iter().map(|p| p[0]).collect::<Vec<_>>(), 1)
            .iter()
            .zip(vel.grid().d(&y.iter().map(|p| p[1]).collect::<Vec<_>>(), 1))
            .map(|(a, b)| a.hypot(b))
            .fold(f64::INFINITY, f64::min);
        let stiff = (2.0 * std::f64::consts::PI * (config.n / 3) as f64 / lmin).powi(2);
        let substeps = config
            .substeps
            .max((tau_f * stiff / (0.3 * 2.78)).ceil() as usize);
        let config = SpectralConfig { substeps, ..config };
        let dt = tau_f / substeps as f64;
        let n = config.n;
        let mut out = Y2Reference {
            config,
            tau_f,
            steps,
            y0: vec![y.clone()],
            dy0: Vec::with_capacity(steps),
            z: vec![z.clone()],
            dz: Vec::with_capacity(steps),
        };
        let mut state: Vec<Complex64> = y.iter().chain(&z).map(|&p| to_complex(p)).collect();
        let mut flow = ExpansionFlow { vel: &vel };
        let mut rk = Rk4::default();
        for m in 0..steps {
            let mut increment = vec![Complex64::default(); 2 * n];
            for s in 0..config.substeps {
                let t = (m * config.substeps + s) as f64 * dt;
                rk.step(&mut flow, t, &mut state, dt)?;
                for (acc, inc) in increment.iter_mut().zip(&rk.last_increment) {
                    *acc += inc;
                }
            }
            let size = state[..n].iter().map(|c| c.norm()).fold(0.0, f64::max);
            if !size.is_finite() || size > 1e3 {
                return Err(FlowError::BlowUp {
                    t: (m + 1) as f64 * tau_f,
                    size,
                });
            }
            out.y0.push(to_points(&state[..n]));
            out.dy0.push(to_points(&increment[..n]));
            out.z.push(to_points(&state[n..]));
            out.dz.push(to_points(&increment[n..]));
        }
        Ok(out)
    }

    /// `Y^[0](t_m) + w h^2 Z(t_m)` on the grid (`w = 1`: `Y^[2]`, `w = 0`: `Y^[0]`), `m` in
    /// finest steps.
    pub fn position(&self, m: usize, h2w: f64) -> Vec<V2> {
        lin(&[(1.0, &self.y0[m]), (h2w, &self.z[m])])
    }

    /// The increment of `Y^[0] + h2w Z` over finest steps `m .. m + q`.
    pub fn increment(&self, m: usize, q: usize, h2w: f64) -> Vec<V2> {
        let mut out = vec![[0.0; 2]; self.config.n];
        for i in m..m + q {
            axpy(&mut out, 1.0, &self.dy0[i]);
            axpy(&mut out, h2w, &self.dz[i]);
        }
        out
    }
}

/// The literal defect (eq. `assembled-defect-definition`, SPEC §5) of a smooth curve `y`
/// (samples on `grid`) with difference-quotient velocity `v` at `J` nodes, step `tau`: the
/// nodal residuals of [`Residuals`] in the literal norm `||.||_{0,h}`, the edges and second
/// differences of `I_h Y` taken spectrally (full relative accuracy).
pub fn literal_defect(grid: &Grid, y: &[V2], v: &[V2], tau: f64, nodes: usize) -> (f64, f64) {
    Residuals::from_differences(
        &grid.backward_diff(y, nodes),
        &grid.second_diff(y, nodes),
        &grid.at_nodes(v, nodes),
        tau,
    )
    .literal()
}

/// One flow's errors at one level of the `Y^[2]` table.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct FlowErrors {
    /// Literal defect at `t = T - tau`.
    pub defect: f64,
    pub tangential_defect: f64,
    /// `max_m ||X_h^m - I_h Y(t_m)||_{1,h}` and its `0,h` part.
    pub superconvergence_error: f64,
    pub superconvergence_error_0h: f64,
    /// The literal defects maximised over `t_m <= T - tau`.
    pub defect_max: f64,
    pub tangential_defect_max: f64,
    /// The defects at `t = T - tau` with the exact velocity `Y_t` in place of the
    /// difference quotient: the `(tau/2) Y_tt` term is then not cancelled, and for `Y^[2]`
    /// the orders fall back to 2 and 4.
    pub defect_exact_velocity: f64,
    pub tangential_defect_exact_velocity: f64,
}

/// The `Y^[2]` and `Y^[0]` errors at one level.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Y2Level {
    pub h: f64,
    pub nodes: usize,
    pub y2: FlowErrors,
    pub y0: FlowErrors,
}

/// BGN with `tau = h^2` from `I_h Y_0` against `I_h Y^[2]` and `I_h Y^[0]`, and the
/// literal defects of both, at `J` nodes, final time `steps * tau_f` of the reference.
pub fn level(reference: &Y2Reference, nodes: usize) -> Result<Y2Level, FlowError> {
    let n = reference.config.n;
    if !n.is_multiple_of(nodes) {
        return Err(FlowError::Config(format!(
            "J = {nodes} must divide the spectral grid N = {n}"
        )));
    }
    let h = 1.0 / nodes as f64;
    let tau = h * h;
    let q = (tau / reference.tau_f).round() as usize;
    if q == 0 || (q as f64 * reference.tau_f - tau).abs() > 1e-12 * tau {
        return Err(FlowError::Config(format!(
            "tau = h^2 = {tau} is not a multiple of the reference step {}",
            reference.tau_f
        )));
    }
    if !reference.steps.is_multiple_of(q) {
        return Err(FlowError::Config(format!(
            "T = {} is not a multiple of tau = {tau}",
            reference.steps as f64 * reference.tau_f
        )));
    }
    let steps = reference.steps / q;
    let grid = Grid::new(n);
    let nodes_of = |m: usize, w: f64| grid.at_nodes(&reference.position(m * q, w), nodes);
    let mut out = [FlowErrors::default(); 2];
    let vel = Velocities::new(n);
    let weights = [tau, 0.0]; // Y^[2], Y^[0]
    // The errors at step m (BGN's polygon x) and the literal defects of step m -> m + 1.
    let mut measure = |m: usize, x: &[V2]| -> Result<(), FlowError> {
        for (k, &w) in weights.iter().enumerate() {
            let e: Vec<V2> = nodes_of(m, w)
                .iter()
                .zip(x)
                .map(|(a, b)| [b[0] - a[0], b[1] - a[1]])
                .collect();
            let e0 = (h * e.iter().map(|p| p[0] * p[0] + p[1] * p[1]).sum::<f64>()).sqrt();
            let e1 = (0..nodes)
                .map(|j| {
                    let p = e[(j + nodes - 1) % nodes];
                    let d = [(e[j][0] - p[0]) / h, (e[j][1] - p[1]) / h];
                    d[0] * d[0] + d[1] * d[1]
                })
                .sum::<f64>()
                * h;
            let o = &mut out[k];
            o.superconvergence_error = o.superconvergence_error.max((e0 * e0 + e1).sqrt());
            o.superconvergence_error_0h = o.superconvergence_error_0h.max(e0);
            if m < steps {
                let y = reference.position(m * q, w);
                let inc = reference.increment(m * q, q, w);
                let v: Vec<V2> = inc.iter().map(|p| [p[0] / tau, p[1] / tau]).collect();
                let (d, dt) = literal_defect(&grid, &y, &v, tau, nodes);
                o.defect_max = o.defect_max.max(d);
                o.tangential_defect_max = o.tangential_defect_max.max(dt);
                if m + 1 == steps {
                    o.defect = d;
                    o.tangential_defect = dt;
                    let t = (m * q) as f64 * reference.tau_f;
                    let wrap = |source| FlowError::Solve { t, source };
                    let y0 = &reference.y0[m * q];
                    let (v0, v2) = vel.v0_v2(y0).map_err(wrap)?;
                    let dz = vel.dv0(y0, &reference.z[m * q]).map_err(wrap)?;
                    // Y_t = V_0[Y^[0]] + h^2 (DV_0[Y^[0]] Z + V_2[Y^[0]]) (w = h^2), V_0 (w = 0).
                    let exact = lin(&[(1.0, &v0), (w, &dz), (w, &v2)]);
                    let (de, dte) = literal_defect(&grid, &y, &exact, tau, nodes);
                    o.defect_exact_velocity = de;
                    o.tangential_defect_exact_velocity = dte;
                }
            }
        }
        Ok(())
    };

    // BGN from I_h Y_0 through the Solver, observed at every step time t_m = m tau.
    let x0 = nodes_of(0, 0.0);
    measure(0, &x0)?;
    let mut batch = Batch::new();
    batch.push(&x0)?;
    let params = CurveParams::new(tau, steps as f64 * tau)
        .map_err(|e| FlowError::Config(format!("J = {nodes}: {e}")))?;
    let mut ens = Ensemble::new(batch, vec![params])?;
    let mut solver = Solver::new(Backend::Reference, Precision::F64)?;
    let run = RunConfig {
        output_times: (1..=steps).map(|m| m as f64 * tau).collect(),
        positions_at_outputs: true,
        ..RunConfig::default()
    };
    let bgn_failure = |step: u64, status: Status| FlowError::Bgn {
        nodes,
        step,
        steps: steps as u64,
        status,
    };
    let mut failure = None;
    solver.run_observed(&mut ens, &run, &mut |cp| {
        let m = (cp.t / tau).round() as u64;
        let state = &cp.ensemble.states[0];
        let result = if state.step != m {
            Err(bgn_failure(state.step, state.status))
        } else {
            measure(m as usize, cp.ensemble.batch.curve(0))
        };
        crate::paper::continue_or_stop(result, &mut failure)
    })?;
    if let Some(e) = failure {
        return Err(e);
    }
    let state = &ens.states[0];
    if state.status != Status::Done || state.step != steps as u64 {
        return Err(bgn_failure(state.step, state.status));
    }
    Ok(Y2Level {
        h,
        nodes,
        y2: out[0],
        y0: out[1],
    })
}

/// The `Y^[2]` table of one case: levels `J = 1/h`, final time `T`, `tau = h^2`.
pub fn table(
    shape: &Shape,
    config: SpectralConfig,
    levels: &[usize],
    t_end: f64,
) -> Result<Vec<Y2Level>, FlowError> {
    let finest = *levels
        .iter()
        .max()
        .ok_or_else(|| FlowError::Config("no levels".into()))?;
    let tau_f = 1.0 / (finest * finest) as f64;
    let steps = (t_end / tau_f).round() as usize;
    if (steps as f64 * tau_f - t_end).abs() > 1e-12 {
        return Err(FlowError::Config(format!(
            "T = {t_end} is not a multiple of the finest tau = {tau_f}"
        )));
    }
    let reference = Y2Reference::run(shape, config, tau_f, steps)?;
    let mut sorted = levels.to_vec();
    sorted.sort_unstable();
    sorted.iter().map(|&j| level(&reference, j)).collect()
}

/// One measured column of the `Y^[2]` table: its CSV/JSON name, the name of its rate
/// column, and which value of a level it is.
#[derive(Clone, Copy, Debug)]
pub struct Y2Column {
    pub name: &'static str,
    pub rate: &'static str,
    pub value: fn(&Y2Level) -> f64,
}

/// The columns of the `Y^[2]` table in CSV order: first `defect, tangential_defect,
/// superconvergence_error` of `Y^[2]`, then the rest of `Y^[2]` and the same quantities
/// of `Y^[0]`; each is followed by its rate `log2(e_{2h}/e_h)` in the CSV.
pub const Y2_COLUMNS: [Y2Column; 16] = [
    col("defect", "defect_rate", |l| l.y2.defect),
    col("tangential_defect", "tangential_defect_rate", |l| {
        l.y2.tangential_defect
    }),
    col("superconvergence_error", "superconvergence_rate", |l| {
        l.y2.superconvergence_error
    }),
    col(
        "superconvergence_error_0h",
        "superconvergence_0h_rate",
        |l| l.y2.superconvergence_error_0h,
    ),
    col("defect_max", "defect_max_rate", |l| l.y2.defect_max),
    col("tangential_defect_max", "tangential_defect_max_rate", |l| {
        l.y2.tangential_defect_max
    }),
    col("y0_defect", "y0_defect_rate", |l| l.y0.defect),
    col("y0_tangential_defect", "y0_tangential_defect_rate", |l| {
        l.y0.tangential_defect
    }),
    col(
        "y0_superconvergence_error",
        "y0_superconvergence_rate",
        |l| l.y0.superconvergence_error,
    ),
    col(
        "y0_superconvergence_error_0h",
        "y0_superconvergence_0h_rate",
        |l| l.y0.superconvergence_error_0h,
    ),
    col("y0_defect_max", "y0_defect_max_rate", |l| l.y0.defect_max),
    col(
        "y0_tangential_defect_max",
        "y0_tangential_defect_max_rate",
        |l| l.y0.tangential_defect_max,
    ),
    col("defect_exact_velocity", "defect_exact_velocity_rate", |l| {
        l.y2.defect_exact_velocity
    }),
    col(
        "tangential_defect_exact_velocity",
        "tangential_defect_exact_velocity_rate",
        |l| l.y2.tangential_defect_exact_velocity,
    ),
    col(
        "y0_defect_exact_velocity",
        "y0_defect_exact_velocity_rate",
        |l| l.y0.defect_exact_velocity,
    ),
    col(
        "y0_tangential_defect_exact_velocity",
        "y0_tangential_defect_exact_velocity_rate",
        |l| l.y0.tangential_defect_exact_velocity,
    ),
];

const fn col(name: &'static str, rate: &'static str, value: fn(&Y2Level) -> f64) -> Y2Column {
    Y2Column { name, rate, value }
}

/// Index of the column `name` in [`Y2_COLUMNS`].
///
/// # Panics
/// If there is no such column (a programming error).
pub fn y2_column(name: &str) -> usize {
    Y2_COLUMNS
        .iter()
        .position(|c| c.name == name)
        .unwrap_or_else(|| panic!("no Y^[2] column `{name}`"))
}

/// The terminal table's columns: name, separator before the value, gap before the rate.
const PRINTED: [(&str, &str, &str); 7] = [
    ("defect", "| ", "  "),
    ("tangential_defect", "  ", "   "),
    ("superconvergence_error", "  ", "   "),
    ("superconvergence_error_0h", "  ", "  "),
    ("y0_defect", " | ", "  "),
    ("y0_tangential_defect", "  ", "   "),
    ("y0_superconvergence_error", "  ", "   "),
];

/// One row of the `bgn paper --flow y2` table: the values of [`Y2_COLUMNS`] and their
/// rates (`None` on the first row).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Y2Row {
    pub h: f64,
    pub nodes: usize,
    pub values: [f64; Y2_COLUMNS.len()],
    pub rates: [Option<f64>; Y2_COLUMNS.len()],
}

impl Y2Row {
    /// The value of column `name`.
    pub fn value(&self, name: &str) -> f64 {
        self.values[y2_column(name)]
    }

    /// The rate of column `name` (`None` on the first row).
    pub fn rate(&self, name: &str) -> Option<f64> {
        self.rates[y2_column(name)]
    }

    /// One CSV line (no newline); rates of the first row are empty.
    pub fn csv(&self) -> String {
        let mut out = format!("{},{}", self.h, self.nodes);
        for (v, r) in self.values.iter().zip(&self.rates) {
            out.push_str(&format!(",{v:.6e}"));
            match r {
                Some(r) => out.push_str(&format!(",{r:.6e}")),
                None => out.push(','),
            }
        }
        out
    }

    /// The row as a JSON object (`h`, `J`, every column and its rate, `null` on the first
    /// row).
    pub fn json(&self) -> serde_json::Value {
        let mut o = serde_json::Map::new();
        o.insert("h".into(), self.h.into());
        o.insert("J".into(), self.nodes.into());
        for (c, column) in Y2_COLUMNS.iter().enumerate() {
            o.insert(column.name.into(), self.values[c].into());
            o.insert(
                column.rate.into(),
                self.rates[c].map_or(serde_json::Value::Null, Into::into),
            );
        }
        o.into()
    }
}

/// The CSV header: `h,J`, then every column of [`Y2_COLUMNS`] followed by its rate.
pub fn y2_csv_header() -> String {
    let mut out = String::from("h,J");
    for c in &Y2_COLUMNS {
        out.push_str(&format!(",{},{}", c.name, c.rate));
    }
    out
}

/// The table rows with their rates.
pub fn rows(levels: &[Y2Level]) -> Vec<Y2Row> {
    let rates: Vec<Vec<Option<f64>>> = Y2_COLUMNS
        .iter()
        .map(|c| spectral::rates(&levels.iter().map(c.value).collect::<Vec<_>>()))
        .collect();
    levels
        .iter()
        .enumerate()
        .map(|(i, l)| Y2Row {
            h: l.h,
            nodes: l.nodes,
            values: Y2_COLUMNS.map(|c| (c.value)(l)),
            rates: std::array::from_fn(|c| rates[c][i]),
        })
        .collect()
}

/// The whole CSV text (header and rows).
pub fn csv(rows: &[Y2Row]) -> String {
    let mut out = y2_csv_header();
    out.push('\n');
    for r in rows {
        out.push_str(&r.csv());
        out.push('\n');
    }
    out
}

/// A terminal table: `Y^[2]` (literal defects at `t = T - tau`, superconvergence error)
/// beside `Y^[0]`, each with its rate.
pub fn text_table(title: &str, rows: &[Y2Row]) -> String {
    let rate = |x: Option<f64>| x.map_or_else(|| "    ".to_string(), |x| format!("{x:4.2}"));
    let mut out = format!("{title}\n");
    out.push_str(
        "                 |             Y^[2]  (literal defects, t = T - tau)              |              Y^[0]\n",
    );
    out.push_str(
        "    h       J    | defect      rate  tangential  rate  ||X-IY||_1h rate  ||.||_0h    rate | defect      rate  tangential  rate  ||X-IY||_1h rate\n",
    );
    for r in rows {
        out.push_str(&format!(
            "  2^-{:<2} {:5}    ",
            -(r.h.log2().round() as i64),
            r.nodes
        ));
        for (name, before, gap) in PRINTED {
            let c = y2_column(name);
            out.push_str(&format!(
                "{before}{:.3e}{gap}{}",
                r.values[c],
                rate(r.rates[c])
            ));
        }
        out.push('\n');
    }
    out
}

/// The `Y^[2]` experiment of one case: what `bgn paper --flow y2` runs.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Y2Config {
    /// Case name (`flower`, `ellipse`, ...).
    pub case: String,
    #[serde(skip)]
    pub shape: Shape,
    /// Levels `k` of `h = 2^-k`, inclusive.
    pub levels: (u32, u32),
    /// Final time (the paper's `13/128`).
    pub t_end: f64,
    /// Collocation points and RK4 substeps of the reference.
    pub n: usize,
    pub substeps: usize,
}

impl Y2Config {
    /// The paper's setting for a case: `T = 13/128`, `h = 2^-4 .. 2^-8`, `N = 256`.
    pub fn paper(case: &str, shape: Shape) -> Self {
        Y2Config {
            case: case.to_string(),
            shape,
            levels: (4, 8),
            t_end: PAPER_T,
            n: 256,
            substeps: 1,
        }
    }

    /// The collocation grid actually used: `N`, raised to the finest `J` if needed (every
    /// `J` must divide it; all `J` are powers of two).
    pub fn grid_points(&self) -> usize {
        let finest = 1usize << self.levels.1;
        self.n.max(finest).div_ceil(finest) * finest
    }
}

/// The result of [`run_paper`].
#[derive(Clone, Debug)]
pub struct Y2Result {
    pub config: Y2Config,
    pub rows: Vec<Y2Row>,
    pub wall_s: f64,
}

/// Runs the `Y^[2]` experiment: one reference run (`Y^[0]` and `Z`), then BGN and the
/// defects at every level.
pub fn run_paper(config: &Y2Config) -> Result<Y2Result, FlowError> {
    let (a, b) = config.levels;
    if a > b || b > 12 || a < 2 {
        return Err(FlowError::Config(format!(
            "levels {a}..{b}: need 2 <= first <= last <= 12"
        )));
    }
    let start = std::time::Instant::now();
    let levels: Vec<usize> = (a..=b).map(|k| 1usize << k).collect();
    let spectral = SpectralConfig {
        n: config.grid_points(),
        substeps: config.substeps,
    };
    let lv = table(&config.shape, spectral, &levels, config.t_end)?;
    Ok(Y2Result {
        config: config.clone(),
        rows: rows(&lv),
        wall_s: start.elapsed().as_secs_f64(),
    })
}

impl Y2Result {
    /// The terminal table.
    pub fn table(&self) -> String {
        let c = &self.config;
        let mut s = text_table(
            &format!(
                "BGN vs Y^[2] = Y^[0] + h^2 Z and vs Y^[0]: {} (T = {}, tau = h^2, N = {}, \
                 {:.1} s)",
                c.case,
                c.t_end,
                c.grid_points(),
                self.wall_s
            ),
            &self.rows,
        );
        s.push_str(
            "defects: literal (difference quotient v = (Y(t+tau)-Y(t))/tau at t = T - tau, \
             dual norm of ||.||_{0,h}); superconvergence: max_m ||X_h^m - I_h Y(t_m)||_{1,h}; \
             the CSV adds the 0,h part, the maxima over t_m and the defects with the exact velocity Y_t\n",
        );
        s
    }

    /// The CSV text.
    pub fn csv(&self) -> String {
        csv(&self.rows)
    }

    /// JSON: the configuration, wall time and rows (rates of the first row `null`).
    pub fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "flow": "y2",
            "config": self.config,
            "wall_s": self.wall_s,
            "rows": self.rows.iter().map(Y2Row::json).collect::<Vec<_>>(),
        })
    }

    /// An SVG log-log plot of the `Y^[2]` and `Y^[0]` defects and superconvergence errors
    /// against `h`, with reference slopes 2, 4, 6.
    pub fn plot_svg(&self, path: &std::path::Path) -> Result<(), FlowError> {
        use crate::paper::plot::{ConvergenceSeries, convergence_svg};
        let picks = [
            ("Y2 defect", "defect"),
            ("Y2 tangential defect", "tangential_defect"),
            ("Y2 ||X - I_h Y||_1h", "superconvergence_error"),
            ("Y0 defect", "y0_defect"),
            ("Y0 tangential defect", "y0_tangential_defect"),
            ("Y0 ||X - I_h Y||_1h", "y0_superconvergence_error"),
        ];
        let series: Vec<ConvergenceSeries> = picks
            .iter()
            .map(|(label, name)| ConvergenceSeries {
                label: label.to_string(),
                points: self.rows.iter().map(|r| (r.h, r.value(name))).collect(),
            })
            .collect();
        let title = format!("BGN vs Y^[2] and Y^[0]: {} (tau = h^2)", self.config.case);
        convergence_svg(path, &title, &series, &[2, 4, 6]).map_err(FlowError::Config)
    }
}
