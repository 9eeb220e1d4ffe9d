//! Which geometric flow a curve follows (SPEC §7). Every flow keeps the mass-lumped
//! curvature identity of SPEC §2 and changes only the velocity law:
//!
//! | flow | velocity `V = X_t . n` | what the step solves |
//! | --- | --- | --- |
//! | [`Flow::Mcf`] | `-kappa` | the 2x2-block system of SPEC §2 (the paper's scheme) |
//! | [`Flow::Forced`] | `-kappa + F` | the same system, right-hand side `b_j + F w_j` |
//! | [`Flow::AreaPreserving`] | `-kappa + kbar` | the same matrix, two right-hand sides, one scalar `kbar` per curve |
//! | [`Flow::CurveDiffusion`] | `kappa_ss` | a periodic block-tridiagonal system with 3x3 blocks |

use std::fmt;

/// The flow of one curve. `Mcf` is the default and the paper's scheme, bit for bit.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "flow", rename_all = "snake_case")]
pub enum Flow {
    /// Mean curvature flow (curve shortening), `V = -kappa`.
    #[default]
    Mcf,
    /// Forced curve shortening, `V = -kappa + F` with a constant `F` (`forcing`).
    Forced { forcing: f64 },
    /// Area-preserving curve shortening, `V = -kappa + kbar`, `kbar` the mean curvature.
    AreaPreserving,
    /// Curve diffusion (surface diffusion of a curve), `V = kappa_ss`.
    CurveDiffusion,
}

/// What each flow is called in sweep files and output tables, in the order of [`Flow`].
pub const FLOW_NAMES: [&str; 4] = ["mcf", "forced", "area_preserving", "curve_diffusion"];

impl Flow {
    /// The name in sweep files and output tables (`mcf`, `forced`, `area_preserving`,
    /// `curve_diffusion`).
    pub fn name(self) -> &'static str {
        match self {
            Flow::Mcf => FLOW_NAMES[0],
            Flow::Forced { .. } => FLOW_NAMES[1],
            Flow::AreaPreserving => FLOW_NAMES[2],
            Flow::CurveDiffusion => FLOW_NAMES[3],
        }
    }

    /// The flow called `name`, with `forcing` for the forced flow (required there,
    /// refused elsewhere); an error says what is wrong in words.
    pub fn from_name(name: &str, forcing: Option<f64>) -> Result<Flow, String> {
        let flow = match name {
            "mcf" => Flow::Mcf,
            "forced" => match forcing {
                Some(f) if f.is_finite() => return Ok(Flow::Forced { forcing: f }),
                Some(f) => return Err(format!("forcing = {f} is not a finite number")),
                None => {
                    return Err("flow = \"forced\" needs the key `forcing` (the constant F \
                                of V = -kappa + F)"
                        .into());
                }
            },
            "area_preserving" => Flow::AreaPreserving,
            "curve_diffusion" => Flow::CurveDiffusion,
            other => {
                return Err(format!(
                    "unknown flow `{other}` (expected one of {})",
                    FLOW_NAMES.join(", ")
                ));
            }
        };
        match forcing {
            Some(_) => Err(format!(
                "`forcing` applies only to flow = \"forced\", not to flow = \"{name}\""
            )),
            None => Ok(flow),
        }
    }

    /// Whether this is mean curvature flow (the default).
    pub fn is_mcf(&self) -> bool {
        matches!(self, Flow::Mcf)
    }

    /// The constant `F` of the forced flow.
    pub fn forcing(self) -> Option<f64> {
        match self {
            Flow::Forced { forcing } => Some(forcing),
            _ => None,
        }
    }

    /// Whether a curve of this flow can vanish in finite time (`extinct` is a possible
    /// outcome): mean curvature flow and forced flow; the area-preserving flows keep
    /// their area.
    pub fn can_vanish(self) -> bool {
        matches!(self, Flow::Mcf | Flow::Forced { .. })
    }

    /// Whether the flow keeps the enclosed area (so that the area drift `A(t) - A(0)` is
    /// its invariant's error).
    pub fn keeps_area(self) -> bool {
        matches!(self, Flow::AreaPreserving | Flow::CurveDiffusion)
    }
}

/// A flow without its parameters: what decides which kernels make a step
/// (`kernels::sequence::Sequence::dispatches_for`), so curves of one kind share a dispatch
/// sequence whatever their forcing.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum FlowKind {
    #[default]
    Mcf,
    Forced,
    AreaPreserving,
    CurveDiffusion,
}

impl FlowKind {
    pub const ALL: [FlowKind; 4] = [
        FlowKind::Mcf,
        FlowKind::Forced,
        FlowKind::AreaPreserving,
        FlowKind::CurveDiffusion,
    ];

    /// The name of its flows ([`FLOW_NAMES`]).
    pub fn name(self) -> &'static str {
        FLOW_NAMES[self as usize]
    }
}

impl Flow {
    /// The flow's kind.
    pub fn kind(self) -> FlowKind {
        match self {
            Flow::Mcf => FlowKind::Mcf,
            Flow::Forced { .. } => FlowKind::Forced,
            Flow::AreaPreserving => FlowKind::AreaPreserving,
            Flow::CurveDiffusion => FlowKind::CurveDiffusion,
        }
    }
}

impl fmt::Display for Flow {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Flow::Forced { forcing } => write!(f, "forced (F = {forcing})"),
            other => f.write_str(other.name()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_forcing_is_checked() {
        for name in FLOW_NAMES {
            let forcing = (name == "forced").then_some(2.5);
            let flow = Flow::from_name(name, forcing).unwrap();
            assert_eq!(flow.name(), name);
            assert_eq!(flow.forcing(), forcing);
        }
        assert!(
            Flow::from_name("forced", None)
                .unwrap_err()
                .contains("forcing")
        );
        assert!(Flow::from_name("forced", Some(f64::NAN)).is_err());
        assert!(
            Flow::from_name("mcf", Some(1.0))
                .unwrap_err()
                .contains("only")
        );
        assert!(
            Flow::from_name("willmore", None)
                .unwrap_err()
                .contains("curve_diffusion")
        );
        assert_eq!(Flow::default(), Flow::Mcf);
    }
}
