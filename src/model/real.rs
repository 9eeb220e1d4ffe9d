//! The two floating-point precisions every kernel is written for, and how positions are
//! stored ([`Positions`]).
//!
//! The CPU ports are generic over [`Real`] so that the f32 and f64 paths are one
//! source, exactly as the WGSL kernels are one source with a `real` alias.

use std::fmt::{Debug, Display};

/// Floating-point precision of a run.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    F32,
    F64,
}

impl Precision {
    /// The name used on the command line, in files and in WGSL (`f32` / `f64`).
    pub fn name(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::F64 => "f64",
        }
    }

    /// Unit roundoff `eps` of the precision.
    pub fn epsilon(self) -> f64 {
        match self {
            Precision::F32 => f32::EPSILON as f64,
            Precision::F64 => f64::EPSILON,
        }
    }
}

impl Display for Precision {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Precision {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "f32" => Ok(Precision::F32),
            "f64" => Ok(Precision::F64),
            other => Err(format!("unknown precision `{other}` (expected f32 or f64)")),
        }
    }
}

/// How node positions are stored (with f32 arithmetic; f64 arithmetic stores f64):
/// plainly in the arithmetic precision (`f32`), in `f64`, or in 64-bit fixed point
/// (`fixed`, for GPUs without f64). See `kernels::position`.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum Positions {
    /// As the arithmetic: plain f32 (for experiments; its rounding shows after a few
    /// thousand steps).
    F32,
    /// f64 positions, area and length (needs f64 on the device).
    F64,
    /// 64-bit fixed point (2^-40 grid) in two 32-bit words: exact sums on any GPU.
    Fixed,
}

impl Positions {
    pub const ALL: [Positions; 3] = [Positions::F32, Positions::F64, Positions::Fixed];

    /// The name used on the command line and in files (`f32`, `f64`, `fixed`).
    pub fn name(self) -> &'static str {
        match self {
            Positions::F32 => "f32",
            Positions::F64 => "f64",
            Positions::Fixed => "fixed",
        }
    }

    /// Plain storage in `precision` (positions = arithmetic).
    pub fn plain(precision: Precision) -> Positions {
        match precision {
            Precision::F32 => Positions::F32,
            Precision::F64 => Positions::F64,
        }
    }

    /// Whether this is plain storage in `precision`.
    pub fn is_plain(self, precision: Precision) -> bool {
        self == Positions::plain(precision)
    }
}

impl Display for Positions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Positions {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Positions::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| format!("unknown positions `{s}` (expected f32, f64 or fixed)"))
    }
}

/// A scalar the kernels compute in: `f32` or `f64`.
pub trait Real:
    num_traits::Float
    + num_traits::FloatConst
    + bytemuck::Pod
    + Default
    + Debug
    + Display
    + Send
    + Sync
    + std::iter::Sum
    + std::ops::AddAssign
    + std::ops::SubAssign
    + std::ops::MulAssign
    + 'static
{
    const PRECISION: Precision;
    fn of(v: f64) -> Self;
    fn f64(self) -> f64;
}

impl Real for f32 {
    const PRECISION: Precision = Precision::F32;
    #[inline]
    fn of(v: f64) -> Self {
        v as f32
    }
    #[inline]
    fn f64(self) -> f64 {
        self as f64
    }
}

impl Real for f64 {
    const PRECISION: Precision = Precision::F64;
    #[inline]
    fn of(v: f64) -> Self {
        v
    }
    #[inline]
    fn f64(self) -> f64 {
        self
    }
}
