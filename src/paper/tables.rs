//! The paper's experiment (Section 6, Tables 1 and 2; SPEC §5): BGN at `h = 2^-k` with
//! `tau = lambda h^2` to `T = 13/128`, measured against the spectral reference flow
//! `Y^[0]` of [`crate::paper::reference_flow`], with the measures of [`crate::paper::measures`].
//!
//! One [`Solver`] run advances every level at once (one curve per level, each with its
//! own `tau`); the observer sees the ensemble at every multiple of the finest step, which
//! is a step time of every level. At each of these times the reference (with its two
//! companion runs) is advanced in lockstep and each level that has a step there is
//! measured: the manifold distance (maximum over `t_m`), the literal defect (maximum over
//! `t_m <= T - tau`), and at the final time the L2/H1 errors and the published defects.
//! Every quantity is computed with all three reference runs; the largest difference is
//! its estimated reference error, and a result whose estimate is not below
//! [`REFERENCE_TOLERANCE`] times the quantity is refused.
//!
//! Nothing is cached: each call computes its reference from scratch.

use crate::paper::plot::{ConvergenceSeries, convergence_svg};
use std::f64::consts::PI;
use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

use crate::backend::Backend;
use crate::backend::solver::{RunConfig, Solver, default_positions};
use crate::model::curve::Batch;
use crate::model::real::{Positions, Precision};
use crate::model::shapes::Shape;
use crate::model::state::{CurveParams, Ensemble};
use crate::model::status::Status;
use crate::paper::measures::{self, ErrorNorms, Residuals};
use crate::paper::reference_flow::{
    CheckedReference, ReferenceConfig, ReferenceError, ReferenceEstimate, Spectral,
};
use crate::paper::spectral::{self, PAPER_T};

/// A result is refused when the estimated reference error of any quantity exceeds this
/// fraction of the quantity (the reference must be converged far below what it
/// measures).
pub const REFERENCE_TOLERANCE: f64 = 1e-9;

/// The test cases.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Case {
    /// `(1 + 0.1 cos 10 pi rho)(cos 2 pi rho, sin 2 pi rho)` (Table 2).
    Flower,
    /// `(2 cos 2 pi rho, sin 2 pi rho)` (Table 1).
    Ellipse,
    /// The unit circle, where `Y^[0]` is known exactly.
    Circle,
}

impl Case {
    pub fn shape(self) -> Shape {
        match self {
            Case::Flower => Shape::paper_flower(),
            Case::Ellipse => Shape::paper_ellipse(),
            Case::Circle => Shape::Circle {
                radius: 1.0,
                centre: [0.0, 0.0],
            },
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Case::Flower => "flower",
            Case::Ellipse => "ellipse",
            Case::Circle => "circle",
        }
    }
}

impl std::str::FromStr for Case {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "flower" => Ok(Case::Flower),
            "ellipse" => Ok(Case::Ellipse),
            "circle" => Ok(Case::Circle),
            other => Err(format!(
                "unknown case `{other}` (expected flower, ellipse or circle)"
            )),
        }
    }
}

/// What to run.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PaperConfig {
    pub case: Case,
    /// `tau = lambda h^2`.
    pub lambda: f64,
    /// The `lambda` of the reference flow's `beta_0` (eq. `comparison-beta0-lambda`);
    /// `None`: the same as BGN's. Another value shows that the tangential motion depends
    /// on `lambda`.
    pub reference_lambda: Option<f64>,
    /// `h = 2^-k` for `k` in `levels.0 ..= levels.1`.
    pub levels: (u32, u32),
    pub backend: Backend,
    pub precision: Precision,
    /// How BGN stores positions; `None`: the solver's default for the backend and
    /// precision (`backend::solver::default_positions`; f64 or fixed point for f32 on the
    /// GPU).
    pub positions: Option<Positions>,
    pub t_end: f64,
    /// Fourier collocation points `N` of the reference (its companion uses `3N/2`).
    pub reference_modes: usize,
    /// Largest RK4 step of the reference; `None`: `min(finest tau, 2^-15)`, halved (up to
    /// twice) while the reference fails the convergence check.
    pub reference_max_dt: Option<f64>,
    /// The reference curve for the manifold distance is a polygon with this many times the
    /// BGN node count.
    pub md_oversample: usize,
}

impl PaperConfig {
    /// The paper's settings for a case: `lambda = 1`, `h = 2^-4 .. 2^-8`, the CPU backend
    /// in f64.
    pub fn paper(case: Case) -> Self {
        PaperConfig {
            case,
            lambda: 1.0,
            reference_lambda: None,
            levels: (4, 8),
            backend: Backend::Cpu,
            precision: Precision::F64,
            positions: None,
            t_end: PAPER_T,
            // The circle stays a circle (modes 0 and 1): a small grid is exact.
            reference_modes: if case == Case::Circle { 48 } else { 384 },
            reference_max_dt: None,
            md_oversample: 8,
        }
    }

    fn check(&self) -> Result<(), PaperError> {
        let bad = |what: &str| Err(PaperError::Config(what.to_string()));
        if !(self.lambda.is_finite() && self.lambda > 0.0) {
            return bad(&format!("lambda = {} must be finite and > 0", self.lambda));
        }
        if let Some(l) = self.reference_lambda
            && !(l.is_finite() && l > 0.0)
        {
            return bad(&format!("reference lambda = {l} must be finite and > 0"));
        }
        let (lo, hi) = self.levels;
        if !(2..=12).contains(&lo) || !(lo..=12).contains(&hi) {
            return bad(&format!(
                "levels {lo}..{hi}: need 2 <= first <= last <= 12 (h = 2^-first .. 2^-last)"
            ));
        }
        if !(self.t_end.is_finite() && self.t_end > 0.0) {
            return bad(&format!("T = {} must be finite and > 0", self.t_end));
        }
        if !self.reference_modes.is_multiple_of(2) || self.reference_modes < 3 * 6 {
            return bad(&format!(
                "reference N = {} must be even and at least 18",
                self.reference_modes
            ));
        }
        if self.md_oversample < 2 {
            return bad("the manifold-distance oversampling must be at least 2");
        }
        Ok(())
    }
}

/// Why the experiment failed.
#[derive(Debug, thiserror::Error)]
pub enum PaperError {
    #[error("bgn paper: {0}")]
    Config(String),
    #[error(transparent)]
    Reference(#[from] ReferenceError),
    #[error(transparent)]
    Solver(#[from] crate::model::error::Error),
    #[error(
        "BGN at h = 2^-{level} stopped at step {step} of {steps} with status {status} (t = {t})"
    )]
    Bgn {
        level: u32,
        step: u64,
        steps: u64,
        status: Status,
        t: f64,
    },
    #[error(
        "the reference is not converged far enough for {column} at h = 2^-{level}: estimated \
         reference error {estimate:.3e} vs value {value:.3e} (allowed: {tolerance:.0e} of the \
         value); raise the reference's N or lower its time step"
    )]
    ReferenceNotConverged {
        column: &'static str,
        level: u32,
        value: f64,
        estimate: f64,
        tolerance: f64,
    },
    #[error("cannot write {path}: {reason}")]
    Output { path: String, reason: String },
}

/// The measured columns: name in CSV/JSON, name of its rate column, heading in the table.
pub const COLUMNS: [(&str, &str, &str); 11] = [
    ("defect", "defect_rate", "defect"),
    (
        "tangential_defect",
        "tangential_defect_rate",
        "tangential defect",
    ),
    ("l2_error", "l2_rate", "L2 error"),
    ("h1_error", "h1_rate", "H1 error"),
    ("l2_param_error", "l2_param_rate", "L2(I) error"),
    ("h1_param_error", "h1_param_rate", "H1(I) error"),
    ("defect_literal", "defect_literal_rate", "literal defect"),
    (
        "tangential_defect_literal",
        "tangential_defect_literal_rate",
        "literal tang. defect",
    ),
    (
        "manifold_distance",
        "manifold_distance_rate",
        "manifold distance",
    ),
    ("area_law_error", "area_law_rate", "area-law error"),
    (
        "manifold_distance_final",
        "manifold_distance_final_rate",
        "manifold dist. at T",
    ),
];

const DEFECT: usize = 0;
const TAN_DEFECT: usize = 1;
const L2: usize = 2;
const H1: usize = 3;
const L2P: usize = 4;
const H1P: usize = 5;
const DEFECT_LIT: usize = 6;
const TAN_DEFECT_LIT: usize = 7;
const MD: usize = 8;
const AREA: usize = 9;
const MD_FINAL: usize = 10;

/// One level of the table.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Row {
    pub level: u32,
    pub h: f64,
    pub nodes: usize,
    pub tau: f64,
    pub steps: u64,
    /// `steps * tau` (`T` whenever `T / tau` is an integer).
    pub t_final: f64,
    /// The values of [`COLUMNS`], in order.
    pub values: [f64; 11],
    /// Their estimated reference errors (the largest change when the reference's `N` is
    /// raised by half or its step halved; for the manifold distance also the change when
    /// the reference polygon is refined twice).
    pub reference_error: [f64; 11],
    /// Time of the largest manifold distance.
    pub manifold_distance_t: f64,
}

/// What the reference did.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ReferenceReport {
    pub lambda: f64,
    pub modes: usize,
    pub max_dt: f64,
    pub steps: u64,
    pub max_cg_iterations: usize,
    pub estimate: ReferenceEstimate,
}

/// The whole experiment.
#[derive(Clone, Debug, serde::Serialize)]
pub struct PaperResult {
    pub config: PaperConfig,
    pub device: String,
    /// How BGN stored its positions (the solver's choice where the config left it open).
    pub positions: Positions,
    pub rows: Vec<Row>,
    pub reference: ReferenceReport,
    /// Wall time of the whole run (BGN, reference and measures).
    pub wall_s: f64,
    /// Wall time of advancing the reference (three runs in parallel).
    pub reference_s: f64,
    /// Wall time of the measures (manifold distances, defects, errors).
    pub measures_s: f64,
    /// Wall time of BGN itself (the solver's run less the observer's work).
    pub bgn_s: f64,
}

/// Per-level running state of the measurement.
struct Level {
    level: u32,
    nodes: usize,
    tau: f64,
    steps: u64,
    /// Finest steps per step of this level.
    ratio: u64,
    /// The three reference snapshots at the previous step (for the literal defect).
    prev: Option<[Spectral; 3]>,
    /// `Y(t) - Y(t_prev)` of the three runs, summed from RK4 increments.
    since_prev: Option<[Spectral; 3]>,
    literal: [[f64; 2]; 3],
    /// Largest manifold distance of the scan (reference polygon `md_oversample` times finer).
    md: f64,
    /// Steps whose scanned manifold distance is within [`MD_MARGIN`] of the running maximum:
    /// `(d, t, X_h^m, Y(t_m), bound on the change of d by the reference error)`,
    /// recomputed with finer reference polygons at the end.
    md_candidates: Vec<MdCandidate>,
    finals: Option<Finals>,
}

type MdCandidate = (f64, f64, Vec<[f64; 2]>, Spectral, f64);

struct Finals {
    norms: [ErrorNorms; 3],
    published: [(f64, f64); 3],
    area_law: f64,
    md_final: MdCandidate,
}

/// Runs the experiment. Without a fixed `reference_max_dt`, a reference that fails the
/// convergence check is recomputed with half the step, up to twice (the literal defects
/// difference the reference over one BGN step and are the first to need it).
pub fn run(cfg: &PaperConfig) -> Result<PaperResult, PaperError> {
    let start = Instant::now();
    let mut attempt = cfg.clone();
    let mut retries = if cfg.reference_max_dt.is_some() { 0 } else { 2 };
    loop {
        match run_once(&attempt) {
            Err(PaperError::ReferenceNotConverged { .. }) if retries > 0 => {
                retries -= 1;
                let dt = default_max_dt(&attempt);
                attempt.reference_max_dt = Some(attempt.reference_max_dt.unwrap_or(dt) / 2.0);
            }
            other => {
                return other.map(|mut r| {
                    r.config.reference_max_dt = cfg.reference_max_dt;
                    // Wall time of every attempt.
                    r.wall_s = start.elapsed().as_secs_f64();
                    r
                });
            }
        }
    }
}

/// The default reference step: every BGN step of every level is a multiple of it.
fn default_max_dt(cfg: &PaperConfig) -> f64 {
    (cfg.lambda * 4f64.powi(-(cfg.levels.1 as i32))).min(2f64.powi(-15))
}

fn run_once(cfg: &PaperConfig) -> Result<PaperResult, PaperError> {
    cfg.check()?;
    let start = Instant::now();
    let shape = cfg.case.shape();
    let (lo, hi) = cfg.levels;
    let tau_finest = cfg.lambda * 4f64.powi(-(hi as i32));
    let mut batch = Batch::new();
    let mut params = Vec::new();
    let mut levels = Vec::new();
    for k in lo..=hi {
        let nodes = 1usize << k;
        let tau = cfg.lambda * 4f64.powi(-(k as i32));
        batch.push(&shape.sample(nodes))?;
        let p = CurveParams::new(tau, cfg.t_end)
            .map_err(|e| PaperError::Config(format!("level {k}: {e}")))?;
        params.push(p);
        levels.push(Level {
            level: k,
            nodes,
            tau,
            steps: p.steps,
            ratio: 1u64 << (2 * (hi - k)),
            prev: None,
            since_prev: None,
            literal: [[0.0; 2]; 3],
            md: 0.0,
            md_candidates: Vec::new(),
            finals: None,
        });
    }
    let max_index = levels.iter().map(|l| l.steps * l.ratio).max().unwrap_or(0);
    let max_dt = cfg.reference_max_dt.unwrap_or_else(|| default_max_dt(cfg));
    let ref_lambda = cfg.reference_lambda.unwrap_or(cfg.lambda);
    let mut reference = CheckedReference::new(
        &shape,
        ref_lambda,
        ReferenceConfig::new(cfg.reference_modes, max_dt),
    )?;
    // RK4 is stable on the negative real axis up to 2.78; the companion on 3N/2 points is
    // (3/2)^2 stiffer. Keep a margin of 2 for the growth of the stiffness in time.
    let stiff = reference.fine_space.stiffness();
    if stiff * max_dt > 1.4 {
        return Err(PaperError::Config(format!(
            "reference step {max_dt:e} is too large for N = {}: stiffness {stiff:.3e} needs \
             a step below {:.3e}",
            cfg.reference_modes * 3 / 2,
            1.4 / stiff
        )));
    }

    let mut ens = Ensemble::new(batch, params)?;
    let mut solver = Solver::with_positions(
        cfg.backend,
        cfg.precision,
        match cfg.positions {
            Some(p) => p,
            None => default_positions(cfg.backend, cfg.precision)?,
        },
    )?;
    let run_cfg = RunConfig {
        output_times: (1..=max_index).map(|i| i as f64 * tau_finest).collect(),
        positions_at_outputs: true,
        ..RunConfig::default()
    };

    // The initial step m = 0 of every level.
    let snaps0 = snapshots(&mut reference);
    for (i, lv) in levels.iter_mut().enumerate() {
        measure_step(lv, 0, 0.0, ens.batch.curve(i), &snaps0, cfg);
    }
    let mut failure: Option<PaperError> = None;
    let (mut reference_s, mut measures_s) = (0.0, 0.0);
    let report = solver.run_observed(&mut ens, &run_cfg, &mut |cp| {
        let index = (cp.t / tau_finest).round() as u64;
        let mut step = || -> Result<(), PaperError> {
            let t0 = Instant::now();
            reference.advance_to(cp.t)?;
            let t1 = Instant::now();
            reference_s += (t1 - t0).as_secs_f64();
            let snaps = snapshots(&mut reference);
            let incs = [
                reference.main.take_increment(),
                reference.fine_space.take_increment(),
                reference.fine_time.take_increment(),
            ];
            for lv in levels.iter_mut() {
                lv.since_prev = Some(match lv.since_prev.take() {
                    None => incs.clone(),
                    Some(a) => [0, 1, 2].map(|r| a[r].plus(&incs[r])),
                });
            }
            for (i, lv) in levels.iter_mut().enumerate() {
                if !index.is_multiple_of(lv.ratio) {
                    continue;
                }
                let m = index / lv.ratio;
                if m > lv.steps {
                    continue;
                }
                let state = &cp.ensemble.states[i];
                if state.step != m {
                    return Err(PaperError::Bgn {
                        level: lv.level,
                        step: state.step,
                        steps: lv.steps,
                        status: state.status,
                        t: cp.t,
                    });
                }
                measure_step(lv, m, cp.t, cp.ensemble.batch.curve(i), &snaps, cfg);
                if m == lv.steps {
                    let v = [
                        reference.main.velocity()?,
                        reference.fine_space.velocity()?,
                        reference.fine_time.velocity()?,
                    ];
                    let x = cp.ensemble.batch.curve(i);
                    let norms = [0, 1, 2]
                        .map(|r| measures::error_norms(x, &snaps[r], measures::GAUSS_POINTS));
                    let published = [0, 1, 2].map(|r| {
                        Residuals::new(&snaps[r], &v[r].nodes(lv.nodes), lv.tau).published()
                    });
                    let area_law = state.area - (state.area0 - 2.0 * PI * cp.t);
                    let md_final = (
                        measures::manifold_distance(x, &snaps[0], cfg.md_oversample),
                        cp.t,
                        x.to_vec(),
                        snaps[0].clone(),
                        snaps[0].length()
                            * snaps[0]
                                .sup_distance(&snaps[1])
                                .max(snaps[0].sup_distance(&snaps[2])),
                    );
                    lv.finals = Some(Finals {
                        norms,
                        published,
                        area_law,
                        md_final,
                    });
                }
            }
            measures_s += t1.elapsed().as_secs_f64();
            Ok(())
        };
        crate::paper::continue_or_stop(step(), &mut failure)
    })?;
    if let Some(e) = failure {
        return Err(e);
    }
    for (i, lv) in levels.iter().enumerate() {
        let s = &ens.states[i];
        if s.status != Status::Done || s.step != lv.steps || lv.finals.is_none() {
            return Err(PaperError::Bgn {
                level: lv.level,
                step: s.step,
                steps: lv.steps,
                status: s.status,
                t: s.t(&ens.params[i]),
            });
        }
    }

    let bgn_s = (report.wall.as_secs_f64() - reference_s - measures_s).max(0.0);
    let t_final = Instant::now();
    let mut rows = Vec::new();
    for lv in &levels {
        let f = lv.finals.as_ref().expect("checked above");
        let mut values = [0.0; 11];
        let mut err = [0.0; 11];
        let spread = |vals: [f64; 3]| (vals[1] - vals[0]).abs().max((vals[2] - vals[0]).abs());
        let cols: [(usize, [f64; 3]); 8] = [
            (DEFECT, f.published.map(|p| p.0)),
            (TAN_DEFECT, f.published.map(|p| p.1)),
            (L2, f.norms.map(|n| n.l2)),
            (H1, f.norms.map(|n| n.h1)),
            (L2P, f.norms.map(|n| n.l2_param)),
            (H1P, f.norms.map(|n| n.h1_param)),
            (DEFECT_LIT, lv.literal.map(|p| p[0])),
            (TAN_DEFECT_LIT, lv.literal.map(|p| p[1])),
        ];
        for (c, vals) in cols {
            values[c] = vals[0];
            err[c] = spread(vals);
        }
        let (md, md_t, refine) = refine_manifold_distance(&lv.md_candidates, cfg.md_oversample);
        values[MD] = md;
        err[MD] = refine;
        values[AREA] = f.area_law.abs();
        err[AREA] = 0.0;
        let (md_final, _, md_final_err) =
            refine_manifold_distance(std::slice::from_ref(&f.md_final), cfg.md_oversample);
        values[MD_FINAL] = md_final;
        err[MD_FINAL] = md_final_err;
        let row = Row {
            level: lv.level,
            h: 1.0 / lv.nodes as f64,
            nodes: lv.nodes,
            tau: lv.tau,
            steps: lv.steps,
            t_final: lv.steps as f64 * lv.tau,
            values,
            reference_error: err,
            manifold_distance_t: md_t,
        };
        rows.push(row);
    }
    measures_s += t_final.elapsed().as_secs_f64();
    let est = reference.estimate();
    let result = PaperResult {
        config: cfg.clone(),
        device: report.device.clone(),
        positions: solver.positions(),
        rows,
        reference: ReferenceReport {
            lambda: ref_lambda,
            modes: cfg.reference_modes,
            max_dt,
            steps: reference.main.steps(),
            max_cg_iterations: reference
                .runs_mut()
                .iter()
                .map(|r| r.max_cg_iterations())
                .max()
                .unwrap_or(0),
            estimate: est,
        },
        wall_s: start.elapsed().as_secs_f64(),
        reference_s,
        measures_s,
        bgn_s,
    };
    check_reference(&result)?;
    Ok(result)
}

/// Refuses a result whose reference is not converged far below what it measures.
pub fn check_reference(r: &PaperResult) -> Result<(), PaperError> {
    for row in &r.rows {
        for (c, (name, _, _)) in COLUMNS.iter().enumerate() {
            let (v, e) = (row.values[c], row.reference_error[c]);
            if v.abs() <= rounding_floor(row, c) {
                continue;
            }
            // NaN in either fails too.
            let converged = e <= REFERENCE_TOLERANCE * v.abs();
            if !converged && c != AREA {
                return Err(PaperError::ReferenceNotConverged {
                    column: name,
                    level: row.level,
                    value: v,
                    estimate: e,
                    tolerance: REFERENCE_TOLERANCE,
                });
            }
        }
    }
    Ok(())
}

/// Relative margin below the running maximum within which a step stays a candidate for
/// the maximum manifold distance: 10x the measured change of the scan's value when its
/// reference polygon is refined (~1e-6 relative at 8x oversampling for J >= 64, 1e-5 at
/// J = 16, measured on the flower and the ellipse).
const MD_MARGIN: f64 = 1e-4;

/// The maximum manifold distance over the candidates, each recomputed with reference
/// polygons refined by doubling until two successive values agree to 1e-12 relative (or
/// 1024x oversampling); returns `(max, its time, error estimate)`, the estimate being the
/// last change of the refinement plus the reference-error bound, worst over candidates. The
/// offset reference polygon of [`measures::reference_polygon`] leaves only the pieces of
/// lenses where the boundaries cross, which shrink ~8x per doubling.
fn refine_manifold_distance(candidates: &[MdCandidate], oversample: usize) -> (f64, f64, f64) {
    let mut best = (0.0, 0.0, 0.0);
    for (scan, t, x, y, bound) in candidates {
        let mut d = *scan;
        let mut change = f64::INFINITY;
        let mut factor = oversample;
        while factor < 1024 {
            factor *= 2;
            let finer = measures::manifold_distance(x, y, factor);
            change = (finer - d).abs();
            d = finer;
            if change <= 1e-12 * d {
                break;
            }
        }
        let err = change + bound;
        if d > best.0 {
            best = (d, *t, err.max(best.2));
        } else {
            best.2 = best.2.max(err);
        }
    }
    best
}

/// Below this value a column is zero to rounding and its reference error is not
/// checked: a tangential defect that vanishes by symmetry (the circle) has no relative
/// accuracy. For the published one the floor is 1e-13 of the full defect (the terms it is
/// formed from); for the literal one the rounding `eps / tau` of the difference quotient
/// enters through `tau K v` as ~`eps / h` per node, `eps J^2` in the norm.
fn rounding_floor(row: &Row, c: usize) -> f64 {
    match c {
        TAN_DEFECT => 1e-13 * row.values[DEFECT],
        TAN_DEFECT_LIT => f64::EPSILON * (row.nodes as f64).powi(2),
        _ => 0.0,
    }
}

fn snapshots(r: &mut CheckedReference) -> [Spectral; 3] {
    [r.main.curve(), r.fine_space.curve(), r.fine_time.curve()]
}

/// Measures level `lv` at its step `m` (time `t`): manifold distance and the literal
/// defect of the previous step.
fn measure_step(
    lv: &mut Level,
    m: u64,
    t: f64,
    x: &[[f64; 2]],
    snaps: &[Spectral; 3],
    cfg: &PaperConfig,
) {
    let md = measures::manifold_distance(x, &snaps[0], cfg.md_oversample);
    if md >= lv.md * (1.0 - MD_MARGIN) {
        // |d(X, Gamma_A) - d(X, Gamma_B)| <= |Omega_A Δ Omega_B| <= L max|Y_A - Y_B|.
        let bound = snaps[0].length()
            * snaps[0]
                .sup_distance(&snaps[1])
                .max(snaps[0].sup_distance(&snaps[2]));
        lv.md = lv.md.max(md);
        let keep = lv.md * (1.0 - MD_MARGIN);
        lv.md_candidates.retain(|c| c.0 >= keep);
        lv.md_candidates
            .push((md, t, x.to_vec(), snaps[0].clone(), bound));
    }
    if let (Some(prev), Some(inc)) = (&lv.prev, &lv.since_prev)
        && m >= 1
    {
        for r in 0..3 {
            // (Y(t_m) - Y(t_{m-1})) / tau from the summed RK4 increments.
            let v = inc[r].scaled(1.0 / lv.tau);
            let lit = Residuals::new(&prev[r], &v.nodes(lv.nodes), lv.tau).literal();
            lv.literal[r][0] = lv.literal[r][0].max(lit.0);
            lv.literal[r][1] = lv.literal[r][1].max(lit.1);
        }
    }
    lv.prev = Some(snaps.clone());
    lv.since_prev = None;
}

impl PaperResult {
    /// Rates of column `c` down the rows (`None` where a value is zero to rounding, see
    /// `rounding_floor`: the rate of rounding noise means nothing).
    pub fn rates(&self, c: usize) -> Vec<Option<f64>> {
        let v: Vec<f64> = self.rows.iter().map(|r| r.values[c]).collect();
        let mut rates = spectral::rates(&v);
        for (i, row) in self.rows.iter().enumerate() {
            let noise = |r: &Row| r.values[c].abs() <= rounding_floor(r, c);
            if noise(row) || (i > 0 && noise(&self.rows[i - 1])) {
                rates[i] = None;
            }
        }
        rates
    }

    /// The paper's table layout, then the extra columns and the reference's report.
    pub fn table(&self) -> String {
        let mut s = String::new();
        let c = &self.config;
        let _ = writeln!(
            s,
            "{} at T = {} with tau = {} h^2 (BGN: {} {}{}, {}; reference lambda = {})",
            c.case.name(),
            c.t_end,
            c.lambda,
            c.backend,
            c.precision,
            match self.positions {
                p if !p.is_plain(c.precision) => format!(" with {p} positions"),
                _ => String::new(),
            },
            self.device,
            self.reference.lambda
        );
        let fmt_rate = |r: Option<f64>| r.map_or_else(|| "-".to_string(), |r| format!("{r:.2}"));
        let block = |s: &mut String, cols: &[usize]| {
            let _ = write!(s, "{:>6} {:>5}", "h", "J");
            for &k in cols {
                let _ = write!(s, " {:>20} {:>5}", COLUMNS[k].2, "rate");
            }
            s.push('\n');
            for (i, row) in self.rows.iter().enumerate() {
                let _ = write!(s, "{:>6} {:>5}", format!("2^-{}", row.level), row.nodes);
                for &k in cols {
                    let _ = write!(
                        s,
                        " {:>20} {:>5}",
                        format!("{:.4e}", row.values[k]),
                        fmt_rate(self.rates(k)[i])
                    );
                }
                s.push('\n');
            }
        };
        block(&mut s, &[DEFECT, TAN_DEFECT, L2, H1]);
        s.push('\n');
        block(&mut s, &[L2P, H1P, DEFECT_LIT, TAN_DEFECT_LIT]);
        s.push('\n');
        block(&mut s, &[MD, MD_FINAL, AREA]);
        let r = &self.reference;
        let worst = self
            .rows
            .iter()
            .flat_map(|row| {
                (0..COLUMNS.len())
                    .filter(|&c| c != AREA)
                    .filter(|&c| row.values[c].abs() > rounding_floor(row, c))
                    .map(move |c| row.reference_error[c] / row.values[c].abs())
            })
            .fold(0.0, f64::max);
        let _ = writeln!(
            s,
            "\nreference Y^[0]: N = {} (check 3N/2), RK4 step {:.3e} (check half), {} steps, \
             <= {} CG iterations; max |Y_N - Y_3N/2| = {:.1e}, max |Y_dt - Y_dt/2| = {:.1e}; \
             largest reference error / value over the table = {:.1e}\nwall {:.1} s (reference \
             {:.1} s, measures {:.1} s, BGN {:.1} s)",
            r.modes,
            r.max_dt,
            r.steps,
            r.max_cg_iterations,
            r.estimate.space,
            r.estimate.time,
            worst,
            self.wall_s,
            self.reference_s,
            self.measures_s,
            self.bgn_s
        );
        let off: Vec<String> = self
            .rows
            .iter()
            .filter(|row| (row.t_final - c.t_end).abs() > 1e-12)
            .map(|row| format!("h = 2^-{}: t_M = {}", row.level, row.t_final))
            .collect();
        if !off.is_empty() {
            let _ = writeln!(
                s,
                "note: T / tau is not an integer on some levels; measured at t_M = ceil(T / tau) tau: {}",
                off.join(", ")
            );
        }
        s
    }

    /// CSV with the columns `h, J, defect, defect_rate, ..., h1_rate`, then the extras.
    pub fn csv(&self) -> String {
        let mut s = String::from("h,J");
        for (name, rate, _) in COLUMNS {
            let _ = write!(s, ",{name},{rate}");
        }
        s.push_str(",tau,steps,t_final,manifold_distance_t\n");
        let rates: Vec<Vec<Option<f64>>> = (0..COLUMNS.len()).map(|c| self.rates(c)).collect();
        for (i, row) in self.rows.iter().enumerate() {
            let _ = write!(s, "{:e},{}", row.h, row.nodes);
            for (c, rate) in rates.iter().enumerate() {
                let _ = write!(
                    s,
                    ",{:e},{}",
                    row.values[c],
                    rate[i].map_or_else(String::new, |r| format!("{r}"))
                );
            }
            let _ = writeln!(
                s,
                ",{:e},{},{:e},{:e}",
                row.tau, row.steps, row.t_final, row.manifold_distance_t
            );
        }
        s
    }

    /// JSON: the configuration, the reference's report and one object per row with every
    /// column, its rate and its estimated reference error.
    pub fn json(&self) -> serde_json::Value {
        let rows: Vec<serde_json::Value> = self
            .rows
            .iter()
            .enumerate()
            .map(|(i, row)| {
                let mut o = serde_json::Map::new();
                o.insert("h".into(), row.h.into());
                o.insert("J".into(), row.nodes.into());
                for (c, (name, rate, _)) in COLUMNS.iter().enumerate() {
                    o.insert((*name).into(), row.values[c].into());
                    o.insert(
                        (*rate).into(),
                        self.rates(c)[i].map_or(serde_json::Value::Null, Into::into),
                    );
                }
                o.insert("tau".into(), row.tau.into());
                o.insert("steps".into(), row.steps.into());
                o.insert("t_final".into(), row.t_final.into());
                o.insert("manifold_distance_t".into(), row.manifold_distance_t.into());
                let errs: serde_json::Map<String, serde_json::Value> = COLUMNS
                    .iter()
                    .enumerate()
                    .map(|(c, (name, _, _))| ((*name).to_string(), row.reference_error[c].into()))
                    .collect();
                o.insert("reference_error".into(), errs.into());
                o.into()
            })
            .collect();
        serde_json::json!({
            "config": self.config,
            "device": self.device,
            "positions": self.positions,
            "reference": self.reference,
            "wall_s": self.wall_s,
            "reference_s": self.reference_s,
            "measures_s": self.measures_s,
            "bgn_s": self.bgn_s,
            "rows": rows,
        })
    }

    /// An SVG log–log plot of every column against `h`, with reference slopes 1, 2, 4.
    pub fn plot_svg(&self, path: &Path) -> Result<(), PaperError> {
        let series: Vec<ConvergenceSeries> = COLUMNS
            .iter()
            .enumerate()
            .map(|(c, (_, _, label))| ConvergenceSeries {
                label: label.to_string(),
                points: self.rows.iter().map(|r| (r.h, r.values[c])).collect(),
            })
            .collect();
        let title = format!(
            "BGN vs Y^[0]: {} (tau = {} h^2, {} {})",
            self.config.case.name(),
            self.config.lambda,
            self.config.backend,
            self.config.precision
        );
        convergence_svg(path, &title, &series, &[1, 2, 4]).map_err(|reason| PaperError::Output {
            path: path.display().to_string(),
            reason,
        })
    }
}
