//! `manifest.json`: what a run (or a merge of shards) did, as one serde type that is both
//! written and read back (`--resume`, `bgn merge`).
//!
//! The keys and their shape are those of the manifests written before this type existed,
//! so an old manifest still reads. Fields are declared in alphabetical order: the file
//! then lists its keys in the same order as it always did (other tools and the Slurm
//! script read it; the script greps `"complete": false`).

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::backend::Backend;
use crate::model::real::{Positions, Precision};
use crate::run::ensemble::Shard;
use crate::run::sweep::Format;
use crate::run::sweep::SweepRecord;
use crate::run::tables::{MANIFEST, OutputError, format_err, io_err};

/// The program name written into every manifest.
pub const PROGRAM: &str = "bgn-ensemble";

/// The contents of `manifest.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// The device the backend ran on (`mixed (see shards)` in a merge of several).
    pub adapter: String,
    pub backend: OrMixed<Backend>,
    /// Output times recorded (absent in a merged manifest).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checkpoints: Option<usize>,
    /// `false` while the run can be resumed.
    pub complete: bool,
    /// Curves per status (`failed: invalid input: ...` counted as one status).
    pub counts: BTreeMap<String, u64>,
    /// Curves in this output (a shard's share).
    pub curves: u64,
    /// The format of the tables (absent in manifests written before Parquet: CSV).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub format: Option<Format>,
    /// The time the run stopped at when interrupted (`null` when complete).
    pub interrupted_at: Option<f64>,
    /// The shards a merged output was made from (absent in a run's own manifest).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub merged_from: Option<Vec<ShardRecord>>,
    pub node_steps: u64,
    pub node_steps_per_s: f64,
    /// The tables and plots written (absent in older manifests: all of them).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub outputs: Option<Vec<String>>,
    pub precision: Precision,
    /// How node positions were stored (`f32`, `f64`, `fixed`; absent in manifests written
    /// before it was recorded, which stored them plainly).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub positions: Option<Positions>,
    /// Always [`PROGRAM`].
    pub program: String,
    /// Of an interrupted run: the first curve not finished (the shard's curves before it
    /// are complete in the tables; `resume/` holds the state of the chunk it stopped in).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub resume_from: Option<u64>,
    /// Every invocation of the run (several when resumed; absent in a merged manifest).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub runs: Option<Vec<RunRecord>>,
    pub shard: Shard,
    /// The sweep as run, defaults filled in.
    pub sweep: SweepRecord,
    /// Curves in the whole sweep.
    pub sweep_curves: u64,
    /// The directory polygon paths of the sweep are relative to.
    pub sweep_dir: String,
    /// The sweep file as given, or `built-in default`.
    pub sweep_file: String,
    /// The sweep file's text (a resume parses it again).
    pub sweep_toml: String,
    /// Rows and bytes of every table file written, by file name (what `bgn merge`
    /// checks a shard's files against; absent in older manifests).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub tables: BTreeMap<String, TableRecord>,
    /// The crate version that wrote it.
    pub version: String,
    /// Wall time in seconds (of the last invocation; the longest shard in a merge).
    pub wall_s: f64,
}

/// One table file of an output (`tables` of the manifest).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TableRecord {
    pub bytes: u64,
    pub rows: u64,
}

/// One invocation of a run (`runs` of the manifest).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    pub interrupted_at: Option<f64>,
    pub node_steps: u64,
    pub node_steps_per_s: f64,
    pub solver_wall_s: f64,
    pub wall_s: f64,
}

/// One shard of a merged output (`merged_from` of the manifest).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShardRecord {
    pub adapter: String,
    pub backend: OrMixed<Backend>,
    pub curves: u64,
    pub dir: String,
    pub node_steps: u64,
    pub node_steps_per_s: f64,
    pub shard: Shard,
    pub wall_s: f64,
}

/// A value every shard agrees on, or the text a merge writes where they differ.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum OrMixed<T> {
    One(T),
    Mixed(String),
}

impl<T: PartialEq + Clone> OrMixed<T> {
    /// What a merge writes where shards may differ.
    pub const MIXED: &'static str = "mixed (see shards)";

    /// The common value of `values`, or [`OrMixed::MIXED`].
    pub fn common<'a>(mut values: impl Iterator<Item = &'a OrMixed<T>>) -> OrMixed<T>
    where
        T: 'a,
    {
        let Some(first) = values.next() else {
            return OrMixed::Mixed(Self::MIXED.to_string());
        };
        if values.all(|v| v == first) {
            first.clone()
        } else {
            OrMixed::Mixed(Self::MIXED.to_string())
        }
    }

    /// The value, when there is one.
    pub fn one(&self) -> Option<&T> {
        match self {
            OrMixed::One(v) => Some(v),
            OrMixed::Mixed(_) => None,
        }
    }
}

impl Manifest {
    /// Reads `manifest.json` of an output directory.
    pub fn read(dir: &Path) -> Result<Manifest, OutputError> {
        let path = dir.join(MANIFEST);
        let text = std::fs::read_to_string(&path).map_err(io_err(&path))?;
        serde_json::from_str(&text).map_err(|e| format_err(&path, e.to_string()))
    }

    /// The text of `manifest.json`: pretty-printed, one trailing newline.
    pub fn to_text(&self, dir: &Path) -> Result<String, OutputError> {
        serde_json::to_string_pretty(self)
            .map(|t| t + "\n")
            .map_err(|e| format_err(&dir.join(MANIFEST), e.to_string()))
    }

    /// The table format (CSV for manifests written before Parquet).
    pub fn format(&self) -> Format {
        self.format.unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A manifest as the code before this type wrote it (with `json!`, keys sorted).
    const OLD_RUN: &str = r#"{
  "adapter": "cpu batched (avx2+fma, 8 lanes, 2 threads)",
  "backend": "cpu",
  "checkpoints": 17,
  "complete": true,
  "counts": {
    "done": 2022,
    "extinct": 15
  },
  "curves": 2037,
  "interrupted_at": null,
  "node_steps": 639200960,
  "node_steps_per_s": 105393035.73280628,
  "precision": "f64",
  "program": "bgn-ensemble",
  "runs": [
    {
      "interrupted_at": null,
      "node_steps": 639200960,
      "node_steps_per_s": 105393035.73280628,
      "solver_wall_s": 6.064925975,
      "wall_s": 6.256207286
    }
  ],
  "shard": "1/1",
  "sweep": {
    "backend": "cpu",
    "curves": [
      {
        "centre_x": 0.0,
        "centre_y": 0.0,
        "curves": 21,
        "name": "circle",
        "nodes": [
          64,
          128,
          192
        ],
        "radius": [
          0.3,
          0.35
        ],
        "shape": "circle"
      },
      {
        "amplitude": [
          0.0,
          0.02,
          0.04
        ],
        "curves": 240,
        "name": "flower",
        "nodes": [
          64,
          128,
          192
        ],
        "petals": [
          3,
          4,
          5,
          6,
          7
        ],
        "radius": 1.0,
        "shape": "flower"
      }
    ],
    "extinction_area_fraction": 0.001,
    "lambda": 1.0,
    "min_edge_fraction": 0.001,
    "output_every": 0.00625,
    "precision": "f64",
    "t_end": 0.1,
    "total_curves": 2037
  },
  "sweep_curves": 2037,
  "sweep_dir": "/data/run",
  "sweep_file": "built-in default",
  "sweep_toml": "t_end = 0.1\n[[curves]]\nshape = \"circle\"\n",
  "version": "0.1.0",
  "wall_s": 6.256207286
}"#;

    /// A merged manifest of shards on two backends, as the code before this type wrote it
    /// (`serde_json::Value` keeps its keys sorted, as `json!` did).
    fn old_merge() -> String {
        let mut m: serde_json::Value = serde_json::from_str(OLD_RUN).unwrap();
        let o = m.as_object_mut().unwrap();
        o.remove("checkpoints");
        o.remove("runs");
        o.insert("backend".into(), "mixed (see shards)".into());
        let shard = |dir: &str, backend: &str, shard: &str| {
            serde_json::json!({
                "adapter": "a", "backend": backend, "curves": 1000, "dir": dir,
                "node_steps": 3, "node_steps_per_s": 1.5, "shard": shard, "wall_s": 2.0,
            })
        };
        o.insert(
            "merged_from".into(),
            serde_json::json!([shard("s1", "cpu", "1/2"), shard("s2", "gpu", "2/2")]),
        );
        serde_json::to_string_pretty(&m).unwrap()
    }

    #[test]
    fn manifests_written_before_read_and_write_back_unchanged() {
        let merge = old_merge();
        for text in [OLD_RUN, &merge] {
            let m: Manifest = serde_json::from_str(text).unwrap();
            assert_eq!(serde_json::to_string_pretty(&m).unwrap(), text);
        }
        let run: Manifest = serde_json::from_str(OLD_RUN).unwrap();
        assert!(run.complete);
        assert_eq!(run.backend, OrMixed::One(Backend::Cpu));
        assert_eq!(run.shard, Shard::WHOLE);
        assert_eq!(run.runs.as_ref().map(Vec::len), Some(1));
        assert_eq!(run.sweep.curves[1].params["petals"], {
            use crate::run::sweep::{Value, Values};
            Values::Many((3..=7).map(Value::Int).collect())
        });
        let merged: Manifest = serde_json::from_str(&merge).unwrap();
        assert_eq!(merged.backend.one(), None);
        assert_eq!(merged.checkpoints, None);
        let shards = merged.merged_from.unwrap();
        assert_eq!(shards[1].backend, OrMixed::One(Backend::Gpu));
        assert_eq!(shards[1].shard.to_string(), "2/2");
    }

    #[test]
    fn a_mixed_value_is_written_as_the_merge_writes_it() {
        let b = [OrMixed::One(Backend::Cpu), OrMixed::One(Backend::Gpu)];
        assert_eq!(
            OrMixed::common(b.iter()),
            OrMixed::Mixed(OrMixed::<Backend>::MIXED.into())
        );
        assert_eq!(OrMixed::common(b[..1].iter()), OrMixed::One(Backend::Cpu));
        assert_eq!(
            serde_json::to_string(&OrMixed::common(b.iter())).unwrap(),
            "\"mixed (see shards)\""
        );
    }
}
