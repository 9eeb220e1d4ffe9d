//! Test-only support code: the numerical checks of the paper's expansion lemmas
//! ([`lemmas`]) and the direct integration of the truncated `Y^[2]` flow ([`direct`]), built
//! on the library's spectral toolkit (`bgn_ensemble::paper::spectral`) and flow coefficients
//! (`bgn_ensemble::paper::expansions`). They measure; the tests decide.

#![allow(dead_code, reason = "each test target uses part of the support code")]

pub mod direct;
pub mod lemmas;
