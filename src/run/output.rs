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

use serde_json::json;

use crate::model::shapes::Shape;
use crate::model::state::CurveState;
use crate::model::status::Status;
use crate::run::ensemble::{
    CurveResult, Outcome, Plan, Saved, SeriesRow, Shard, Snapshot, status_label,
};
use crate::run::sweep::{ShapeSpec, StepRule};
pub use crate::run::tables::*;
use crate::run::tables::{STATE_COLUMNS, format_err, header, io_err, parse, read_csv};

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
    pub backend: String,
    pub adapter: String,
    pub precision: String,
    /// The sweep file as given, or "built-in default".
    pub sweep_file: String,
    /// Wall time of this invocation, in seconds.
    pub wall_s: f64,
    /// Earlier invocations of a resumed run (from the previous manifest).
    pub earlier_runs: Vec<serde_json::Value>,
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
    let counts = status_counts(plan, outcome);
    let r = &outcome.report;
    let this_run = json!({
        "wall_s": info.wall_s,
        "solver_wall_s": r.wall.as_secs_f64(),
        "node_steps": r.node_steps,
        "node_steps_per_s": r.node_steps_per_s(),
        "interrupted_at": outcome.interrupted_at,
    });
    let mut runs = info.earlier_runs.clone();
    runs.push(this_run);
    // The sweep as run: its own settings with the defaults, and the backend and precision
    // that actually ran (flags and defaults included).
    let mut sweep_as_run = plan.sweep.to_json();
    sweep_as_run["backend"] = json!(info.backend);
    sweep_as_run["precision"] = json!(info.precision);
    let manifest = json!({
        "program": "bgn-ensemble",
        "version": env!("CARGO_PKG_VERSION"),
        "complete": outcome.interrupted_at.is_none(),
        "interrupted_at": outcome.interrupted_at,
        "checkpoints": outcome.checkpoints,
        "shard": outcome.shard.to_string(),
        "backend": info.backend,
        "adapter": info.adapter,
        "precision": info.precision,
        "curves": outcome.results.len(),
        "sweep_curves": plan.len(),
        "counts": counts,
        "node_steps": outcome.node_steps_total,
        "wall_s": info.wall_s,
        "node_steps_per_s": r.node_steps_per_s(),
        "runs": runs,
        "sweep_file": info.sweep_file,
        "sweep_dir": plan.base_dir.display().to_string(),
        "sweep": sweep_as_run,
        "sweep_toml": plan.sweep.source,
    });
    let text = serde_json::to_string_pretty(&manifest).unwrap_or_default() + "\n";
    files.push(write_atomic(dir, MANIFEST, text.as_bytes())?);
    Ok(files)
}

/// Reads `manifest.json` of an output directory.
pub fn read_manifest(dir: &Path) -> Result<serde_json::Value, OutputError> {
    let path = dir.join(MANIFEST);
    let text = fs::read_to_string(&path).map_err(io_err(&path))?;
    serde_json::from_str(&text).map_err(|e| format_err(&path, e.to_string()))
}

/// Reads what an interrupted run saved in `dir`.
pub fn read_saved(dir: &Path) -> Result<Saved, OutputError> {
    let manifest = read_manifest(dir)?;
    let mpath = dir.join(MANIFEST);
    if manifest["complete"].as_bool() != Some(false) {
        return Err(format_err(
            &mpath,
            "this run is complete: there is nothing to resume",
        ));
    }
    let checkpoints = manifest["checkpoints"]
        .as_u64()
        .ok_or_else(|| format_err(&mpath, "no `checkpoints`"))? as usize;
    let spath = dir.join(STATE);
    let mut curves: BTreeMap<usize, CurveResult> = BTreeMap::new();
    for r in read_csv(dir, STATE, STATE_COLUMNS)? {
        let id: usize = parse(&spath, &r[0], "curve_id")?;
        let f = |k: usize| parse::<f64>(&spath, &r[k], STATE_COLUMNS[k]);
        let state = CurveState {
            step: parse(&spath, &r[1], "step")?,
            status: Status::from_label(&r[2])
                .ok_or_else(|| format_err(&spath, format!("bad status `{}`", r[2])))?,
            status_step: parse(&spath, &r[3], "status_step")?,
            area0: f(4)?,
            area: f(5)?,
            length: f(6)?,
            min_edge: f(7)?,
            max_edge: f(8)?,
            max_curvature: f(9)?,
            max_mesh_ratio: f(10)?,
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
    let fpath = dir.join(FINAL_POLYGONS);
    for r in read_csv(dir, FINAL_POLYGONS, FINAL_POLYGONS_COLUMNS)? {
        let id: usize = parse(&fpath, &r[0], "curve_id")?;
        let p = [parse(&fpath, &r[2], "x")?, parse(&fpath, &r[3], "y")?];
        let c = curves
            .get_mut(&id)
            .ok_or_else(|| format_err(&fpath, format!("curve {id} is not in {STATE}")))?;
        c.polygon.push(p);
    }
    let tpath = dir.join(TIMESERIES);
    for r in read_csv(dir, TIMESERIES, TIMESERIES_COLUMNS)? {
        let id: usize = parse(&tpath, &r[0], "curve_id")?;
        let row = SeriesRow {
            t: parse(&tpath, &r[1], "t")?,
            area: parse(&tpath, &r[2], "area")?,
            length: parse(&tpath, &r[3], "length")?,
            mesh_ratio: parse(&tpath, &r[4], "mesh_ratio")?,
            max_curvature: parse(&tpath, &r[5], "max_curvature")?,
        };
        let c = curves
            .get_mut(&id)
            .ok_or_else(|| format_err(&tpath, format!("curve {id} is not in {STATE}")))?;
        c.series.push(row);
    }
    let npath = dir.join(SNAPSHOTS);
    for r in read_csv(dir, SNAPSHOTS, SNAPSHOTS_COLUMNS)? {
        let id: usize = parse(&npath, &r[0], "curve_id")?;
        let t: f64 = parse(&npath, &r[1], "t")?;
        let p = [parse(&npath, &r[3], "x")?, parse(&npath, &r[4], "y")?];
        let c = curves
            .get_mut(&id)
            .ok_or_else(|| format_err(&npath, format!("curve {id} is not in {STATE}")))?;
        match c.snapshots.last_mut() {
            Some(s) if s.t == t && r[2] != "0" => s.points.push(p),
            _ => c.snapshots.push(Snapshot { t, points: vec![p] }),
        }
    }
    Ok(Saved {
        checkpoints,
        curves,
    })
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
    let manifests: Vec<serde_json::Value> = dirs
        .iter()
        .map(|d| read_manifest(d))
        .collect::<Result<_, _>>()?;
    let first = &manifests[0];
    let mut seen = BTreeMap::new();
    for (d, m) in dirs.iter().zip(&manifests) {
        if m["complete"].as_bool() != Some(true) {
            return Err(OutputError::Merge(format!(
                "{} is not a complete run (resume it first with --resume)",
                d.display()
            )));
        }
        for key in ["sweep_toml", "precision"] {
            if m[key] != first[key] {
                return Err(OutputError::Merge(format!(
                    "{} and {} come from different runs (`{key}` differs)",
                    dirs[0].display(),
                    d.display()
                )));
            }
        }
        let shard: Shard = m["shard"]
            .as_str()
            .unwrap_or("")
            .parse()
            .map_err(|e| OutputError::Merge(format!("{}: {e}", d.display())))?;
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
    let mut node_steps = 0u64;
    let mut curves = 0u64;
    let mut wall = 0.0f64;
    for m in &manifests {
        if let Some(c) = m["counts"].as_object() {
            for (k, v) in c {
                *counts.entry(k.clone()).or_insert(0) += v.as_u64().unwrap_or(0);
            }
        }
        node_steps += m["node_steps"].as_u64().unwrap_or(0);
        curves += m["curves"].as_u64().unwrap_or(0);
        wall = wall.max(m["wall_s"].as_f64().unwrap_or(0.0));
    }
    let same = |k: &str| {
        if manifests.iter().all(|m| m[k] == first[k]) {
            first[k].clone()
        } else {
            json!("mixed (see shards)")
        }
    };
    let shards: Vec<serde_json::Value> = dirs
        .iter()
        .zip(&manifests)
        .map(|(d, m)| {
            json!({
                "dir": d.display().to_string(),
                "shard": m["shard"],
                "backend": m["backend"],
                "adapter": m["adapter"],
                "curves": m["curves"],
                "node_steps": m["node_steps"],
                "wall_s": m["wall_s"],
                "node_steps_per_s": m["node_steps_per_s"],
            })
        })
        .collect();
    let manifest = json!({
        "program": "bgn-ensemble",
        "version": env!("CARGO_PKG_VERSION"),
        "complete": true,
        "interrupted_at": null,
        "shard": "1/1",
        "merged_from": shards,
        "backend": same("backend"),
        "adapter": same("adapter"),
        "precision": first["precision"],
        "curves": curves,
        "sweep_curves": first["sweep_curves"],
        "counts": counts,
        "node_steps": node_steps,
        "wall_s": wall,
        "node_steps_per_s": node_steps as f64 / wall.max(1e-12),
        "sweep_file": first["sweep_file"],
        "sweep_dir": first["sweep_dir"],
        "sweep": first["sweep"],
        "sweep_toml": first["sweep_toml"],
    });
    let text = serde_json::to_string_pretty(&manifest).unwrap_or_default() + "\n";
    files.push(write_atomic(out, MANIFEST, text.as_bytes())?);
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
