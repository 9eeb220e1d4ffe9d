//! Per-curve run state shared by every engine: a curve's time step and end
//! ([`CurveParams`]), where it stands ([`CurveState`]), and a whole [`Ensemble`].
//!
//! The status rules that every engine obeys live here once: a step's record and its
//! classification ([`CurveState::record`]), whether a curve takes another step
//! ([`CurveState::takes_step`]) and "a running curve at its end is done"
//! ([`CurveState::finish_at_end`]).

use crate::model::curve::Batch;
use crate::model::error::{Error, InvalidTau, Result};
use crate::model::flow::Flow;
use crate::model::real::Real;
use crate::model::record::{Limits, StepDiagnostics, classify, measure};
use crate::model::status::Status;

/// Time step, length and flow of the run of one curve.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CurveParams {
    pub tau: f64,
    /// Number of steps to the end time: `ceil(t_end / tau)` (to within 1e-9 steps), at
    /// least 1 and at most [`MAX_STEPS`].
    pub steps: u64,
    /// The flow the curve follows (mean curvature flow unless a sweep says otherwise).
    #[serde(default, skip_serializing_if = "Flow::is_mcf")]
    pub flow: Flow,
}

/// The most steps one curve may take: the GPU backend counts steps in 32 bits, and every
/// backend takes the same limit so that a sweep runs on all of them or on none.
pub const MAX_STEPS: u64 = u32::MAX as u64;

impl CurveParams {
    /// The step count is computed in `f64` and checked before it becomes an integer, so
    /// it never saturates: `t_end / tau` above [`MAX_STEPS`] is an error, and a `tau`
    /// beyond `t_end` gives one step (of length `tau`).
    pub fn new(tau: f64, t_end: f64) -> std::result::Result<Self, InvalidTau> {
        if !(tau.is_finite() && tau > 0.0) {
            return Err(InvalidTau::NotPositive { tau });
        }
        if !(t_end.is_finite() && t_end > 0.0) {
            return Err(InvalidTau::End { t_end });
        }
        let steps = (t_end / tau - 1e-9).ceil().max(1.0);
        if steps.is_nan() || steps > MAX_STEPS as f64 {
            return Err(InvalidTau::TooManySteps { tau, t_end, steps });
        }
        Ok(CurveParams {
            tau,
            steps: steps as u64,
            flow: Flow::Mcf,
        })
    }

    /// The same step and end, for a curve of `flow`.
    pub fn with_flow(self, flow: Flow) -> Self {
        CurveParams { flow, ..self }
    }

    pub fn t_end(&self) -> f64 {
        self.steps as f64 * self.tau
    }
}

/// Where one curve stands.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CurveState {
    /// Completed steps.
    pub step: u64,
    #[serde(with = "status_serde")]
    pub status: Status,
    /// The step at which the status became final (0 while running).
    pub status_step: u64,
    pub area0: f64,
    pub area: f64,
    pub length: f64,
    pub min_edge: f64,
    pub max_edge: f64,
    /// `max_j |kappa_j|` of the last step's discrete curvature (0 before the first step).
    pub max_curvature: f64,
    /// Largest mesh ratio seen so far, initial polygon included.
    pub max_mesh_ratio: f64,
}

mod status_serde {
    use crate::model::status::Status;
    use serde::{Deserialize, Deserializer, Serializer};
    pub fn serialize<S: Serializer>(s: &Status, ser: S) -> Result<S::Ok, S::Error> {
        ser.serialize_str(s.label())
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(de: D) -> Result<Status, D::Error> {
        let s = String::deserialize(de)?;
        Status::from_label(&s).ok_or_else(|| serde::de::Error::custom(format!("bad status {s}")))
    }
}

impl CurveState {
    /// The state of a curve before its first step.
    pub fn initial(polygon: &[[f64; 2]]) -> Self {
        Self::initial_measured(&measure(polygon, 0.0))
    }

    /// The state of a curve before its first step from its polygon's measures
    /// (`d.max_curvature` is not kept: a state's curvature is that of its last step).
    pub fn initial_measured(d: &StepDiagnostics<f64>) -> Self {
        CurveState {
            step: 0,
            status: Status::Running,
            status_step: 0,
            area0: d.area,
            area: d.area,
            length: d.length,
            min_edge: d.min_edge,
            max_edge: d.max_edge,
            max_curvature: 0.0,
            max_mesh_ratio: d.max_edge / d.min_edge,
        }
    }

    pub fn mesh_ratio(&self) -> f64 {
        self.max_edge / self.min_edge
    }

    /// Simulated time of the curve.
    pub fn t(&self, p: &CurveParams) -> f64 {
        self.step as f64 * p.tau
    }

    /// Records the diagnostics of a completed step and decides the status (shared by the
    /// CPU backends; the GPU's `update` kernel does the same).
    pub fn record<T: Real>(
        &mut self,
        d: &StepDiagnostics<T>,
        nodes: usize,
        params: &CurveParams,
        limits: &Limits,
    ) {
        self.step += 1;
        self.area = d.area.f64();
        self.length = d.length.f64();
        self.min_edge = d.min_edge.f64();
        self.max_edge = d.max_edge.f64();
        self.max_curvature = d.max_curvature.f64();
        let ratio = self.max_edge / self.min_edge;
        if ratio > self.max_mesh_ratio {
            self.max_mesh_ratio = ratio;
        }
        let area0 = T::of(self.area0);
        let can_vanish = params.flow.can_vanish();
        let status = classify(d, nodes, area0, T::of(params.tau), limits, can_vanish);
        if let Some(s) = status {
            self.freeze(s);
        } else if self.step >= params.steps {
            self.freeze(Status::Done);
        }
    }

    /// Marks a failed solve (a singular system) at the step being attempted.
    pub fn fail_solve(&mut self) {
        self.status = Status::Singular;
        self.status_step = self.step + 1;
    }

    /// Marks a curve found self-intersecting at an output time (curve diffusion, whose
    /// curves may pinch; `diagnostics::self_intersection`), as of its current step.
    pub fn fail_self_intersection(&mut self) {
        self.freeze(Status::SelfIntersection);
    }

    /// Whether the curve takes another step towards `stop` (completed steps): it is running
    /// and has reached neither `stop` nor its end.
    pub fn takes_step(&self, params: &CurveParams, stop: u64) -> bool {
        self.status == Status::Running && self.step < stop.min(params.steps)
    }

    /// A running curve at its end is done. [`record`](Self::record) already does this after
    /// a step; this covers curves that take no step at all (0 steps to their end).
    /// Returns whether it changed the status.
    pub fn finish_at_end(&mut self, end_step: u64) -> bool {
        let at_end = self.status == Status::Running && self.step >= end_step;
        if at_end {
            self.freeze(Status::Done);
        }
        at_end
    }

    fn freeze(&mut self, s: Status) {
        self.status = s;
        self.status_step = self.step;
    }
}

/// Curves with their time steps and states; positions are kept in f64 on the host.
#[derive(Clone, Debug, PartialEq)]
pub struct Ensemble {
    pub batch: Batch<f64>,
    pub params: Vec<CurveParams>,
    pub states: Vec<CurveState>,
}

impl Ensemble {
    /// An ensemble of validated curves, each with its own `tau` and end time.
    pub fn new(batch: Batch<f64>, params: Vec<CurveParams>) -> Result<Self> {
        assert_eq!(batch.len(), params.len(), "one CurveParams per curve");
        let states = batch.iter().map(CurveState::initial).collect();
        Self::with_states(batch, params, states)
    }

    /// An ensemble whose states the caller has already: measured initial states (the
    /// sweep loader measures each polygon in parallel) or saved ones (a resumed run).
    pub fn with_states(
        batch: Batch<f64>,
        params: Vec<CurveParams>,
        states: Vec<CurveState>,
    ) -> Result<Self> {
        assert_eq!(batch.len(), params.len(), "one CurveParams per curve");
        assert_eq!(batch.len(), states.len(), "one CurveState per curve");
        for (curve, p) in params.iter().enumerate() {
            if !(p.tau.is_finite() && p.tau > 0.0) {
                return Err(Error::Tau {
                    curve,
                    source: InvalidTau::NotPositive { tau: p.tau },
                });
            }
        }
        Ok(Ensemble {
            batch,
            params,
            states,
        })
    }

    /// Every curve with the same `tau` and end time.
    pub fn uniform(batch: Batch<f64>, tau: f64, t_end: f64) -> Result<Self> {
        let p = CurveParams::new(tau, t_end).map_err(|source| Error::Tau { curve: 0, source })?;
        let n = batch.len();
        Self::new(batch, vec![p; n])
    }

    pub fn len(&self) -> usize {
        self.batch.len()
    }

    pub fn is_empty(&self) -> bool {
        self.batch.is_empty()
    }

    /// The latest end time of all curves.
    pub fn t_end(&self) -> f64 {
        self.params
            .iter()
            .map(CurveParams::t_end)
            .fold(0.0, f64::max)
    }

    /// Steps curve `i` has to have completed at time `t`.
    pub fn steps_at(&self, i: usize, t: f64) -> u64 {
        let p = &self.params[i];
        ((t / p.tau + 1e-9).floor().max(0.0) as u64).min(p.steps)
    }

    pub fn running(&self) -> usize {
        self.states
            .iter()
            .filter(|s| s.status == Status::Running)
            .count()
    }
}
