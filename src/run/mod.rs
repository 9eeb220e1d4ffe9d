//! Sweeps: the sweep file, the plan and the runner, their output files and plots, the
//! merge of shards, and the benchmark driver (`bgn run`, `bgn merge`, `bgn bench`).
//!
//! - [`sweep`]: the sweep file (TOML) and its expansion into curves;
//! - [`ensemble`]: the runner: builds the curves, drives a `Solver`, resumes;
//! - [`limits`]: the bounds on what a sweep may ask for, checked before anything is built;
//! - [`columns`]: the tables' schemas and blocks of rows stored column by column;
//! - [`csv`](mod@csv): CSV tables written and read in blocks;
//! - [`parquet`](mod@parquet): Parquet tables written and read in blocks (snappy, 1Mi-row
//!   row groups);
//! - [`tables`]: the output tables' names, columns and CSV reading and writing;
//! - [`outdir`]: an output directory's lock, temporary files and commit;
//! - [`output`]: a run's output directory (tables, manifest, state) and the merge;
//! - [`manifest`]: `manifest.json`, one serde type written and read back;
//! - [`plots`]: the SVG plots of a run;
//! - [`bench`](mod@bench): node-steps/s of every backend (SPEC §6).

pub mod bench;
pub mod columns;
pub mod csv;
pub mod ensemble;
pub mod limits;
pub mod manifest;
pub mod outdir;
pub mod output;
pub mod parquet;
pub mod plots;
pub mod sweep;
pub mod tables;
