//! Typed errors of the library: what failed, on which curve, with which input.
//!
//! The binary adds context with `anyhow`; the library never panics on user input.

use thiserror::Error;

use crate::model::input_file::InputFileError;
use crate::model::polygon_file::PolygonProblem;

/// What is wrong with one input polygon.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum CurveProblem {
    #[error("has {nodes} nodes; a closed polygon needs at least 3")]
    TooFewNodes { nodes: usize },
    #[error("node {node} has a non-finite coordinate ({x}, {y})")]
    NonFinite { node: usize, x: f64, y: f64 },
    #[error(
        "edge {edge} (from node {from} to node {to}) has zero length: remove the repeated node"
    )]
    ZeroLengthEdge { edge: usize, from: usize, to: usize },
    #[error(
        "is clockwise (signed area {signed_area:.6e}); BGN needs counterclockwise curves: reverse \
         the node order (`bgn_ensemble::model::curve::reverse_orientation`, or `reverse = true` for a \
         file curve in a sweep)"
    )]
    Clockwise { signed_area: f64 },
    #[error(
        "has zero area (signed area {signed_area:.6e} for a bounding box of {extent:.6e}): its \
         nodes lie on a line"
    )]
    Degenerate { signed_area: f64, extent: f64 },
    #[error("is self-intersecting: edge {edge_a} crosses edge {edge_b}")]
    SelfIntersecting { edge_a: usize, edge_b: usize },
    #[error(
        "node {node} has a coordinate of magnitude {value:e}, beyond the {limit:e} that {what} \
         can hold: move the curve nearer the origin or choose --positions f64"
    )]
    OutOfRange {
        node: usize,
        value: f64,
        limit: f64,
        what: &'static str,
    },
}

/// A bad time step or end time.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum InvalidTau {
    #[error("time step tau = {tau} is invalid: it must be finite and > 0")]
    NotPositive { tau: f64 },
    #[error("end time t_end = {t_end} is invalid: it must be finite and > 0")]
    End { t_end: f64 },
    #[error(
        "t_end / tau = {t_end:e} / {tau:e} = {steps:.4e} steps, over the limit of {} steps \
         per curve (the GPU counts steps in 32 bits): choose a larger tau (or lambda) or a \
         smaller t_end",
        crate::model::state::MAX_STEPS
    )]
    TooManySteps { tau: f64, t_end: f64, steps: f64 },
}

/// Errors of the library.
#[derive(Debug, Error)]
pub enum Error {
    #[error("curve {curve} {problem}")]
    Curve { curve: usize, problem: CurveProblem },
    #[error("curve {curve}: {source}")]
    Tau { curve: usize, source: InvalidTau },
    #[error("curve {curve}: {what} = {value} is invalid: {why}")]
    Parameter {
        curve: usize,
        what: &'static str,
        value: f64,
        why: &'static str,
    },
    #[error("{path}: {problem}")]
    PolygonFile {
        path: String,
        problem: PolygonProblem,
    },
    #[error(transparent)]
    InputFile(#[from] InputFileError),
    #[error("{0}")]
    Gpu(String),
    #[error("{0}")]
    Unsupported(String),
    #[error(transparent)]
    Io(#[from] std::io::Error),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
