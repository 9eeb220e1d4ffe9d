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
use crate::model::real::Precision;
use crate::run::ensemble::Shard;
use crate::run::sweep::SweepRecord;
use crate::run::tables::{MANIFEST, OutputError, format_err, io_err, write_atomic};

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
    /// The time the run stopped at when interrupted (`null` when complete).
    pub interrupted_at: Option<f64>,
    /// The shards a merged output was made from (absent in a run's own manifest).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub merged_from: Option<Vec<ShardRecord>>,
    pub node_steps: u64,
    pub node_steps_per_s: f64,
    pub precision: Precision,
    /// Always [`PROGRAM`].
    pub program: String,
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
    /// The crate version that wrote it.
    pub version: String,
    /// Wall time in seconds (of the last invocation; the longest shard in a merge).
    pub wall_s: f64,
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

    /// Writes it (pretty-printed, one trailing newline) into `dir`, atomically.
    pub fn write(&self, dir: &Path) -> Result<std::path::PathBuf, OutputError> {
        let path = dir.join(MANIFEST);
        let text = serde_json::to_string_pretty(self)
            .map_err(|e| format_err(&path, e.to_string()))?
            + "\n";
        write_atomic(dir, MANIFEST, text.as_bytes())
    }
}
