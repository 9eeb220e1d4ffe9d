//! Output files of an ensemble run, their reading back (for `--resume` and `bgn merge`),
//! and the merge of shard outputs.
//!
//! Every file is written to a temporary name in its directory and renamed when complete,
//! so an interrupted or failed run never leaves a truncated file that looks whole; the
//! manifest is written last. CSVs have one header row and are curve-major (rows sorted by
//! `curve_id`, then time), so the outputs of shards merge into exactly the bytes of a
//! single run. Floats are written with Rust's shortest round-trip representation
//! (`{:?}`), so reading a number back gives the very same `f64`.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};

use crate::backend::Backend;
use crate::model::real::{Positions, Precision};
use crate::model::shapes::Shape;
use crate::model::state::CurveState;
use crate::model::status::Status;
use crate::run::ensemble::{
    CurveResult, Outcome, Plan, Saved, SeriesRow, Shard, Snapshot, status_label,
};
pub use crate::run::manifest::{Manifest, OrMixed, RunRecord, ShardRecord};
use crate::run::sweep::{ShapeSpec, StepRule};
pub use crate::run::tables::*;
use crate::run::tables::{STATE_COLUMNS, format_err, header, io_err, parse};

/// `summary.csv`: one row per curve.
pub fn summary_csv(plan: &Plan, outcome: &Outcome) -> String {
    let interrupted = outcome.interrupted_at.is_some();
    let two_pi = 2.0 * std::f64::consts::PI;
    let mut out = header(SUMMARY_COLUMNS);
    for r in &outcome.results {
        let c = &plan.curves[r.id];
        let spec = &c.spec;
        let mut v: BTreeMap<&str, String> = BTreeMap::new();
        v.insert("curve_id", r.id.to_string());
        v.insert("family", spec.family.to_string());
        v.insert("name", field(&spec.name));
        v.insert("shape", spec.shape.kind().to_string());
        match &spec.shape {
            ShapeSpec::Smooth { shape, .. } => match *shape {
                Shape::Circle { radius, centre } => {
                    v.insert("radius", num(radius));
                    v.insert("centre_x", num(centre[0]));
                    v.insert("centre_y", num(centre[1]));
                }
                Shape::Ellipse { a, b } => {
                    v.insert("a", num(a));
                    v.insert("b", num(b));
                }
                Shape::Flower {
                    radius,
                    amplitude,
                    petals,
                } => {
                    v.insert("radius", num(radius));
                    v.insert("petals", petals.to_string());
                    v.insert("amplitude", num(amplitude));
                }
                Shape::Star {
                    seed,
                    modes,
                    amplitude,
                } => {
                    v.insert("amplitude", num(amplitude));
                    v.insert("seed", seed.to_string());
                    v.insert("modes", modes.to_string());
                }
            },
            ShapeSpec::File { path, reverse } => {
                v.insert("path", field(path));
                v.insert("reverse", reverse.to_string());
            }
        }
        v.insert("nodes", c.nodes.to_string());
        if let StepRule::Lambda(l) = spec.step {
            v.insert("lambda", num(l));
        }
        v.insert("t_end", num(spec.t_end));
        if let Some(p) = c.params {
            v.insert("tau", num(p.tau));
            v.insert("steps", p.steps.to_string());
        }
        v.insert("status", field(&status_label(plan, r, interrupted)));
        if let (Some(s), Some(p)) = (&r.state, c.params) {
            let t = s.t(&p);
            v.insert("status_step", s.status_step.to_string());
            v.insert("t", num(t));
            v.insert("area0", num(s.area0));
            v.insert("area", num(s.area));
            v.insert("length", num(s.length));
            v.insert("mesh_ratio", num(s.mesh_ratio()));
            v.insert("max_mesh_ratio", num(s.max_mesh_ratio));
            v.insert("max_curvature", num(s.max_curvature));
            // SPEC §3: dA/dt = -2 pi exactly for the smooth flow.
            v.insert("area_law_error", num(s.area - (s.area0 - two_pi * t)));
            if s.status == Status::Extinct {
                // The flow removes area at rate 2 pi: what is left vanishes A / 2 pi later.
                v.insert("extinction_time_estimate", num(t + s.area / two_pi));
                v.insert("a0_over_2pi", num(s.area0 / two_pi));
            }
        }
        let row: Vec<&str> = SUMMARY_COLUMNS
            .iter()
            .map(|k| v.get(k).map_or("", String::as_str))
            .collect();
        out.push_str(&row.join(","));
        out.push('\n');
    }
    out
}

/// `timeseries.csv`: every curve's diagnostics at `t = 0` and at each output time it was
/// running before (its last row is where it stopped).
pub fn timeseries_csv(outcome: &Outcome) -> String {
    let mut out = header(TIMESERIES_COLUMNS);
    for r in &outcome.results {
        for row in &r.series {
            let _ = writeln!(
                out,
                "{},{},{},{},{},{}",
                r.id,
                num(row.t),
                num(row.area),
                num(row.length),
                num(row.mesh_ratio),
                num(row.max_curvature)
            );
        }
    }
    out
}

/// `final_polygons.csv`: the nodes of every curve that ran, where it stopped.
pub fn final_polygons_csv(outcome: &Outcome) -> String {
    let mut out = header(FINAL_POLYGONS_COLUMNS);
    for r in &outcome.results {
        for (j, p) in r.polygon.iter().enumerate() {
            let _ = writeln!(out, "{},{j},{},{}", r.id, num(p[0]), num(p[1]));
        }
    }
    out
}

/// `snapshots.csv`: the plotted curves' polygons at every output time.
pub fn snapshots_csv(outcome: &Outcome) -> String {
    let mut out = header(SNAPSHOTS_COLUMNS);
    for r in &outcome.results {
        for s in &r.snapshots {
            for (j, p) in s.points.iter().enumerate() {
                let _ = writeln!(out, "{},{},{j},{},{}", r.id, num(s.t), num(p[0]), num(p[1]));
            }
        }
    }
    out
}

fn state_csv(outcome: &Outcome) -> String {
    let mut out = header(STATE_COLUMNS);
    for r in &outcome.results {
        if let Some(s) = &r.state {
            let _ = writeln!(
                out,
                "{},{},{},{},{},{},{},{},{},{},{}",
                r.id,
                s.step,
                s.status.label(),
                s.status_step,
                num(s.area0),
                num(s.area),
                num(s.length),
                num(s.min_edge),
                num(s.max_edge),
                num(s.max_curvature),
                num(s.max_mesh_ratio)
            );
        }
    }
    out
}

/// Counts per status (`failed: invalid input: ...` counted as one status).
pub fn status_counts(plan: &Plan, outcome: &Outcome) -> BTreeMap<String, usize> {
    let interrupted = outcome.interrupted_at.is_some();
    let mut counts = BTreeMap::new();
    for r in &outcome.results {
        let mut label = status_label(plan, r, interrupted);
        if label.starts_with("failed: invalid input") {
            label = "failed: invalid input".into();
        }
        *counts.entry(label).or_insert(0) += 1;
    }
    counts
}

/// What the manifest says about how the run went (beside the sweep and the counts).
#[derive(Clone, Debug)]
pub struct RunInfo {
    pub backend: Backend,
    pub adapter: String,
    pub precision: Precision,
    pub positions: Positions,
    /// The sweep file as given, or "built-in default".
    pub sweep_file: String,
    /// Wall time of this invocation, in seconds.
    pub wall_s: f64,
    /// Earlier invocations of a resumed run (from the previous manifest).
    pub earlier_runs: Vec<RunRecord>,
}

/// Writes every output of a run into `dir` (the manifest last); returns the files written.
pub fn write_run(
    dir: &Path,
    plan: &Plan,
    outcome: &Outcome,
    info: &RunInfo,
) -> Result<Vec<PathBuf>, OutputError> {
    fs::create_dir_all(dir).map_err(io_err(dir))?;
    let mut files = vec![
        write_atomic(dir, SUMMARY, summary_csv(plan, outcome).as_bytes())?,
        write_atomic(dir, TIMESERIES, timeseries_csv(outcome).as_bytes())?,
        write_atomic(dir, FINAL_POLYGONS, final_polygons_csv(outcome).as_bytes())?,
        write_atomic(dir, SNAPSHOTS, snapshots_csv(outcome).as_bytes())?,
    ];
    let state = dir.join(STATE);
    if outcome.interrupted_at.is_some() {
        files.push(write_atomic(dir, STATE, state_csv(outcome).as_bytes())?);
    } else if state.exists() {
        fs::remove_file(&state).map_err(io_err(&state))?;
    }
    files.extend(crate::run::plots::write_plots(dir)?);
    let r = &outcome.report;
    let mut runs = info.earlier_runs.clone();
    runs.push(RunRecord {
        interrupted_at: outcome.interrupted_at,
        node_steps: r.node_steps,
        node_steps_per_s: r.node_steps_per_s(),
        solver_wall_s: r.wall.as_secs_f64(),
        wall_s: info.wall_s,
    });
    // The sweep as run: its own settings with the defaults, and the backend and precision
    // that actually ran (flags and defaults included).
    let mut sweep = plan.sweep.record();
    sweep.backend = Some(info.backend);
    sweep.precision = Some(info.precision);
    sweep.positions = Some(info.positions);
    let counts = status_counts(plan, outcome)
        .into_iter()
        .map(|(k, v)| (k, v as u64))
        .collect();
    let manifest = Manifest {
        adapter: info.adapter.clone(),
        backend: OrMixed::One(info.backend),
        checkpoints: Some(outcome.checkpoints),
        complete: outcome.interrupted_at.is_none(),
        counts,
        curves: outcome.results.len() as u64,
        interrupted_at: outcome.interrupted_at,
        merged_from: None,
        node_steps: outcome.node_steps_total,
        node_steps_per_s: r.node_steps_per_s(),
        precision: info.precision,
        positions: Some(info.positions),
        program: crate::run::manifest::PROGRAM.to_string(),
        runs: Some(runs),
        shard: outcome.shard,
        sweep,
        sweep_curves: plan.len() as u64,
        sweep_dir: plan.base_dir.display().to_string(),
        sweep_file: info.sweep_file.clone(),
        sweep_toml: plan.sweep.source.clone(),
        version: env!("CARGO_PKG_VERSION").to_string(),
        wall_s: info.wall_s,
    };
    files.push(manifest.write(dir)?);
    Ok(files)
}

/// Reads `manifest.json` of an output directory.
pub fn read_manifest(dir: &Path) -> Result<Manifest, OutputError> {
    Manifest::read(dir)
}

/// The curve of `id` among those read back from `state.csv`.
fn saved_curve<'a>(
    curves: &'a mut BTreeMap<usize, CurveResult>,
    id: usize,
    path: &Path,
) -> Result<&'a mut CurveResult, OutputError> {
    curves
        .get_mut(&id)
        .ok_or_else(|| format_err(path, format!("curve {id} is not in {STATE}")))
}

/// Reads what an interrupted run saved in `dir`.
pub fn read_saved(dir: &Path) -> Result<Saved, OutputError> {
    let manifest = read_manifest(dir)?;
    let mpath = dir.join(MANIFEST);
    if manifest.complete {
        return Err(format_err(
            &mpath,
            "this run is complete: there is nothing to resume",
        ));
    }
    let checkpoints = manifest
        .checkpoints
        .ok_or_else(|| format_err(&mpath, "no `checkpoints`"))?;
    let mut curves: BTreeMap<usize, CurveResult> = BTreeMap::new();
    let table = Table::read_exact(dir, STATE, STATE_COLUMNS)?;
    for r in table.iter() {
        let id: usize = r.get("curve_id")?;
        let label = r.str("status")?;
        let state = CurveState {
            step: r.get("step")?,
            status: Status::from_label(label)
                .ok_or_else(|| format_err(&table.path, format!("bad status `{label}`")))?,
            status_step: r.get("status_step")?,
            area0: r.get("area0")?,
            area: r.get("area")?,
            length: r.get("length")?,
            min_edge: r.get("min_edge")?,
            max_edge: r.get("max_edge")?,
            max_curvature: r.get("max_curvature")?,
            max_mesh_ratio: r.get("max_mesh_ratio")?,
        };
        curves.insert(
            id,
            CurveResult {
                id,
                state: Some(state),
                polygon: Vec::new(),
                series: Vec::new(),
                snapshots: Vec::new(),
            },
        );
    }
    let table = Table::read_exact(dir, FINAL_POLYGONS, FINAL_POLYGONS_COLUMNS)?;
    for r in table.iter() {
        let p = [r.get("x")?, r.get("y")?];
        saved_curve(&mut curves, r.get("curve_id")?, &table.path)?
            .polygon
            .push(p);
    }
    let table = Table::read_exact(dir, TIMESERIES, TIMESERIES_COLUMNS)?;
    for r in table.iter() {
        let row = SeriesRow {
            t: r.get("t")?,
            area: r.get("area")?,
            length: r.get("length")?,
            mesh_ratio: r.get("mesh_ratio")?,
            max_curvature: r.get("max_curvature")?,
        };
        saved_curve(&mut curves, r.get("curve_id")?, &table.path)?
            .series
            .push(row);
    }
    let table = Table::read_exact(dir, SNAPSHOTS, SNAPSHOTS_COLUMNS)?;
    for r in table.iter() {
        let t: f64 = r.get("t")?;
        let p = [r.get("x")?, r.get("y")?];
        let first_node = r.str("node")? == "0";
        let c = saved_curve(&mut curves, r.get("curve_id")?, &table.path)?;
        match c.snapshots.last_mut() {
            Some(s) if s.t == t && !first_node => s.points.push(p),
            _ => c.snapshots.push(Snapshot { t, points: vec![p] }),
        }
    }
    Ok(Saved {
        checkpoints,
        curves,
    })
}

/// Checks that the manifests of `dirs` are complete shards of one run, all of them once.
fn check_shards(dirs: &[PathBuf], manifests: &[Manifest]) -> Result<(), OutputError> {
    let first = &manifests[0];
    let mut seen = BTreeMap::new();
    for (d, m) in dirs.iter().zip(manifests) {
        if !m.complete {
            return Err(OutputError::Merge(format!(
                "{} is not a complete run (resume it first with --resume)",
                d.display()
            )));
        }
        let differs = if m.sweep_toml != first.sweep_toml {
            Some("sweep_toml")
        } else if m.precision != first.precision {
            Some("precision")
        } else if m.positions != first.positions {
            Some("positions")
        } else {
            None
        };
        if let Some(key) = differs {
            return Err(OutputError::Merge(format!(
                "{} and {} come from different runs (`{key}` differs)",
                dirs[0].display(),
                d.display()
            )));
        }
        let shard = m.shard;
        if let Some(other) = seen.insert(shard.index, (shard.count, d.clone())) {
            return Err(OutputError::Merge(format!(
                "{} and {} are both shard {}",
                other.1.display(),
                d.display(),
                shard
            )));
        }
    }
    let count = seen.values().next().map_or(0, |v| v.0);
    if seen.values().any(|v| v.0 != count) || seen.len() != count {
        let have: Vec<String> = seen.iter().map(|(k, v)| format!("{k}/{}", v.0)).collect();
        return Err(OutputError::Merge(format!(
            "the shards do not make up a whole sweep: have {}, need 1/{count} .. {count}/{count}",
            have.join(", ")
        )));
    }
    Ok(())
}

/// Merges the outputs of the shards of one sweep into `out`: the CSVs come out identical
/// to those of a single run (rows by `curve_id`), the plots are drawn from them, and the
/// manifest adds up the counts and lists the shards.
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<Vec<PathBuf>, OutputError> {
    if dirs.is_empty() {
        return Err(OutputError::Merge(
            "give the output directories of the shards".into(),
        ));
    }
    let manifests: Vec<Manifest> = dirs
        .iter()
        .map(|d| read_manifest(d))
        .collect::<Result<_, _>>()?;
    check_shards(dirs, &manifests)?;
    fs::create_dir_all(out).map_err(io_err(out))?;
    let mut files = Vec::new();
    for name in [SUMMARY, TIMESERIES, FINAL_POLYGONS, SNAPSHOTS] {
        let mut head: Option<String> = None;
        let mut rows: BTreeMap<usize, Vec<String>> = BTreeMap::new();
        let mut owner: BTreeMap<usize, usize> = BTreeMap::new();
        for (k, d) in dirs.iter().enumerate() {
            let path = d.join(name);
            let text = fs::read_to_string(&path).map_err(io_err(&path))?;
            let mut lines = text.lines();
            let h = lines.next().unwrap_or("").to_string();
            match &head {
                Some(h0) if *h0 != h => {
                    return Err(format_err(&path, "header differs from the other shards"));
                }
                _ => head = Some(h),
            }
            // Every table this program writes starts with `curve_id` (checked here, so the
            // lines can be copied through without being split).
            if head.as_deref().and_then(|h| h.split(',').next()) != Some("curve_id") {
                return Err(format_err(&path, "the first column is not `curve_id`"));
            }
            for line in lines {
                let id: usize = parse(&path, line.split(',').next().unwrap_or(""), "curve_id")?;
                if *owner.entry(id).or_insert(k) != k {
                    return Err(format_err(&path, format!("curve {id} is in two shards")));
                }
                rows.entry(id).or_default().push(line.to_string());
            }
        }
        let mut text = head.unwrap_or_default();
        text.push('\n');
        for lines in rows.values() {
            for l in lines {
                text.push_str(l);
                text.push('\n');
            }
        }
        files.push(write_atomic(out, name, text.as_bytes())?);
    }
    let stale = out.join(STATE);
    if stale.exists() {
        fs::remove_file(&stale).map_err(io_err(&stale))?;
    }
    files.extend(crate::run::plots::write_plots(out)?);
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    for m in &manifests {
        for (k, v) in &m.counts {
            *counts.entry(k.clone()).or_insert(0) += v;
        }
    }
    let node_steps: u64 = manifests.iter().map(|m| m.node_steps).sum();
    let wall = manifests.iter().map(|m| m.wall_s).fold(0.0, f64::max);
    let adapter = if manifests.iter().all(|m| m.adapter == manifests[0].adapter) {
        manifests[0].adapter.clone()
    } else {
        OrMixed::<String>::MIXED.to_string()
    };
    let shards = dirs
        .iter()
        .zip(&manifests)
        .map(|(d, m)| ShardRecord {
            adapter: m.adapter.clone(),
            backend: m.backend.clone(),
            curves: m.curves,
            dir: d.display().to_string(),
            node_steps: m.node_steps,
            node_steps_per_s: m.node_steps_per_s,
            shard: m.shard,
            wall_s: m.wall_s,
        })
        .collect();
    let first = &manifests[0];
    let manifest = Manifest {
        adapter,
        backend: OrMixed::common(manifests.iter().map(|m| &m.backend)),
        checkpoints: None,
        complete: true,
        counts,
        curves: manifests.iter().map(|m| m.curves).sum(),
        interrupted_at: None,
        merged_from: Some(shards),
        node_steps,
        node_steps_per_s: node_steps as f64 / wall.max(1e-12),
        precision: first.precision,
        positions: first.positions,
        program: crate::run::manifest::PROGRAM.to_string(),
        runs: None,
        shard: Shard::WHOLE,
        sweep: first.sweep.clone(),
        sweep_curves: first.sweep_curves,
        sweep_dir: first.sweep_dir.clone(),
        sweep_file: first.sweep_file.clone(),
        sweep_toml: first.sweep_toml.clone(),
        version: env!("CARGO_PKG_VERSION").to_string(),
        wall_s: wall,
    };
    files.push(manifest.write(out)?);
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floats_round_trip_and_fields_quote() {
        for x in [
            0.1,
            1.0 / 3.0,
            1e-300,
            -2.5e17,
            f64::MIN_POSITIVE,
            6.02214076e23,
        ] {
            assert_eq!(num(x).parse::<f64>().unwrap().to_bits(), x.to_bits());
        }
        assert_eq!(num(f64::NAN), "NaN");
        let s = "failed: invalid input: a, \"b\"";
        assert_eq!(
            split_csv_line(&format!("1,{},x", field(s))),
            vec!["1", s, "x"]
        );
    }
}
