//! `bgn paper --flow y2`: BGN against the second approximation flow `Y^[2]`,
//! next to `Y^[0]`. The experiment itself is [`bgn_ensemble::paper::reference_flow_y2`].

use std::path::Path;
use std::process::ExitCode;

use anyhow::{Context, bail};
use bgn_ensemble::Shape;
use bgn_ensemble::paper::reference_flow_y2::{Y2Config, run_paper};

/// The `--flow y2` options that `bgn paper` passes on.
pub struct Y2Args<'a> {
    pub case: &'a str,
    pub shape: Shape,
    pub levels: (u32, u32),
    pub lambda: f64,
    pub backend: &'a str,
    pub precision: &'a str,
    pub format: &'a str,
    pub out: Option<&'a Path>,
}

pub fn main(a: Y2Args<'_>) -> anyhow::Result<ExitCode> {
    if a.lambda != 1.0 {
        bail!(
            "--flow y2 needs --lambda 1: the coefficients alpha_2, beta_2 of Y^[2] \
             (eqs. comparison-alpha2, comparison-beta2) are derived for tau = h^2"
        );
    }
    if a.precision != "f64" {
        bail!("--flow y2 runs BGN in f64: its O(h^4) errors (1e-6 .. 1e-9) are below f32 rounding");
    }
    if a.backend == "gpu" {
        bail!("--flow y2 runs BGN on the CPU reference (use --backend cpu or reference)");
    }
    let mut cfg = Y2Config::paper(a.case, a.shape);
    cfg.levels = a.levels;
    let result =
        run_paper(&cfg).with_context(|| format!("bgn paper --flow y2 --case {}", a.case))?;
    super::paper::emit(
        a.format,
        a.out,
        &format!("{}_y2", a.case),
        super::paper::Output {
            table: result.table(),
            csv: result.csv(),
            json: result.json(),
        },
        |svg| Ok(result.plot_svg(svg)?),
    )
}
