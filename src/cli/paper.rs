//! `bgn paper`: the paper's experiment (Tables 1 and 2 and the extra columns of SPEC §5),
//! BGN against the spectral reference flow `Y^[0]`.

use std::path::Path;
use std::process::ExitCode;

use anyhow::Context;
use bgn_ensemble::model::real::Positions;
use bgn_ensemble::paper::tables::{self, Case, PaperConfig};
use bgn_ensemble::{Backend, Precision};

#[derive(clap::Args)]
pub struct PaperArgs {
    /// Test case.
    #[arg(long, value_parser = ["flower", "ellipse", "circle"])]
    case: String,
    /// BGN time step tau = lambda h^2 (the reference uses the 1/(4 lambda) of Remark rem:lambda).
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    lambda: f64,
    /// Levels k of h = 2^-k, as `first..last` (inclusive).
    #[arg(long, default_value = "4..8", value_parser = parse_levels)]
    levels: (u32, u32),
    /// BGN backend.
    #[arg(long, default_value = "cpu", value_parser = ["cpu", "gpu", "reference"])]
    backend: String,
    /// BGN precision.
    #[arg(long, default_value = "f64", value_parser = ["f64", "f32"])]
    precision: String,
    /// How node positions are stored: f32, f64 or fixed (default: as the arithmetic, but
    /// f64 or fixed point for f32 on the GPU, which keeps the finest L2 entry to three
    /// digits; `--positions f32` is plain f32).
    #[arg(long, value_enum)]
    positions: Option<Positions>,
    /// Output format on stdout.
    #[arg(long, default_value = "table", value_parser = ["table", "csv", "json"])]
    format: String,
    /// Approximation flow to compare with: `y0` (the paper's tables) or `y2` (`Y^[2] =
    /// Y^[0] + h^2 Z`: O(h^4) defect, O(h^6) tangential defect, O(h^4) superconvergence,
    /// beside `Y^[0]`; writes `<case>_y2.*` with --out).
    #[arg(long, default_value = "y0", value_parser = ["y0", "y2"])]
    flow: String,
    /// Also write `<case>.svg` (log-log plot), `<case>.csv` and `<case>.json` into DIR.
    #[arg(long, value_name = "DIR")]
    out: Option<std::path::PathBuf>,
}

fn parse_levels(s: &str) -> Result<(u32, u32), String> {
    let (a, b) = s
        .split_once("..")
        .ok_or_else(|| format!("`{s}`: expected `first..last`, e.g. 4..8"))?;
    let p = |x: &str| {
        x.trim()
            .parse::<u32>()
            .map_err(|e| format!("`{s}`: `{x}` is not a level ({e})"))
    };
    let (a, b) = (p(a)?, p(b.trim_start_matches('='))?);
    if a > b {
        return Err(format!("`{s}`: the first level must not exceed the last"));
    }
    Ok((a, b))
}

pub fn main(args: PaperArgs) -> anyhow::Result<ExitCode> {
    let case: Case = args.case.parse().map_err(anyhow::Error::msg)?;
    if args.flow == "y2" {
        if args.positions.is_some() {
            anyhow::bail!("--positions applies to --flow y0 only (--flow y2 runs BGN in f64)");
        }
        return super::paper_y2::main(super::paper_y2::Y2Args {
            case: case.name(),
            shape: case.shape(),
            levels: args.levels,
            lambda: args.lambda,
            backend: &args.backend,
            precision: &args.precision,
            format: &args.format,
            out: args.out.as_deref(),
        });
    }
    let mut cfg = PaperConfig::paper(case);
    cfg.lambda = args.lambda;
    cfg.levels = args.levels;
    cfg.backend = args
        .backend
        .parse::<Backend>()
        .map_err(anyhow::Error::msg)?;
    cfg.precision = args
        .precision
        .parse::<Precision>()
        .map_err(anyhow::Error::msg)?;
    cfg.positions = args.positions;
    let result = tables::run(&cfg).with_context(|| format!("bgn paper --case {}", case.name()))?;
    emit(
        &args.format,
        args.out.as_deref(),
        case.name(),
        Output {
            table: result.table(),
            csv: result.csv(),
            json: result.json(),
        },
        |svg| Ok(result.plot_svg(svg)?),
    )
}

/// What `bgn paper` prints and writes, for either flow.
pub(super) struct Output {
    pub table: String,
    pub csv: String,
    pub json: serde_json::Value,
}

/// Prints `out` in `format` on stdout and, with `dir`, writes `<base>.svg` (by `plot`),
/// `<base>.csv` and `<base>.json` into it.
pub(super) fn emit(
    format: &str,
    dir: Option<&Path>,
    base: &str,
    out: Output,
    plot: impl FnOnce(&Path) -> anyhow::Result<()>,
) -> anyhow::Result<ExitCode> {
    match format {
        "csv" => print!("{}", out.csv),
        "json" => say!("{}", serde_json::to_string_pretty(&out.json)?),
        _ => print!("{}", out.table),
    }
    if let Some(dir) = dir {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let base = dir.join(base);
        let svg = base.with_extension("svg");
        plot(&svg)?;
        let csv = base.with_extension("csv");
        std::fs::write(&csv, &out.csv).with_context(|| format!("writing {}", csv.display()))?;
        let json = base.with_extension("json");
        std::fs::write(&json, serde_json::to_string_pretty(&out.json)?)
            .with_context(|| format!("writing {}", json.display()))?;
        tell!("wrote {}, .csv and .json", svg.display());
    }
    Ok(ExitCode::SUCCESS)
}
