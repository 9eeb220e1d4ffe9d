//! Sweep files: the TOML that describes an ensemble run, and its expansion into curves.
//!
//! A sweep has top-level run settings (`t_end`, `lambda` or `tau`, `output_every`, ...) and
//! a list of curve families (`[[curves]]`). Inside a family every list-valued or
//! range-valued key is swept, and the family is the Cartesian product of its keys, the
//! first written key varying slowest (nested loops in the order the keys are written).
//! `curve_id` is the position of a curve in that expansion, families in file order.
//!
//! Reading is in two steps. First the spanned tree of `toml`'s parser (`toml::de::DeTable`,
//! whose `Spanned` values carry byte spans) is checked key by key against the key tables
//! below (`KeySpec`: kind, sweepable, default, check), so that every problem is a
//! [`SweepError`] that names the key, its line and its column (1-based, in characters),
//! and a swept key (list or `{ from, to, count | step }` range) becomes its list of values.
//! Then serde turns the checked values into typed keys: the settings into `TopKeys`,
//! each expanded curve into `ShapeKeys` and `StepKeys`; no value is ever read with a
//! getter that falls back to NaN, 0 or "". This module never reads polygon files or
//! touches the solver: it only says which curves a sweep asks for.

use std::fmt;
use std::ops::Range;

use serde::{Deserialize, Serialize};
use toml::Spanned;
use toml::de::{DeTable, DeValue};

use crate::model::flow::{FLOW_NAMES, Flow};
use crate::model::shapes::Shape;

/// The built-in default sweep (`bgn run` without a file, printed by `bgn example-sweep`).
pub const DEFAULT_SWEEP: &str = include_str!("default_sweep.toml");

/// At most this many curves in one sweep (the expansion is held in memory).
pub const MAX_CURVES: usize = 10_000_000;

/// At most this many output times in one run: every curve gets a `timeseries` row at each
/// (a million curves at this limit would be 10^11 rows), and a run of this many is one
/// whose `output_every` was mistyped far more often than one that needs them.
pub const MAX_OUTPUT_TIMES: usize = 100_000;

/// A problem with a sweep file, at a key, line and column.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub struct SweepError {
    /// Dotted path of the key, e.g. `curves[1].amplitude` (empty for a TOML syntax error
    /// outside any key).
    pub key: String,
    /// 1-based line.
    pub line: usize,
    /// 1-based column, in characters.
    pub column: usize,
    pub message: String,
}

impl fmt::Display for SweepError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.key.is_empty() {
            write!(
                f,
                "line {}, column {}: {}",
                self.line, self.column, self.message
            )
        } else {
            write!(
                f,
                "line {}, column {}: key `{}`: {}",
                self.line, self.column, self.key, self.message
            )
        }
    }
}

/// One value of a sweep key (written into the manifest as the bare number, string or
/// boolean).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Value {
    Int(i64),
    Float(f64),
    Str(String),
    Bool(bool),
}

impl Value {
    /// The number, for a number (an integer counts).
    fn number(&self) -> Option<f64> {
        match *self {
            Value::Float(v) => Some(v),
            Value::Int(v) => Some(v as f64),
            _ => None,
        }
    }

    /// The integer, for an integer.
    fn integer(&self) -> Option<i64> {
        match *self {
            Value::Int(v) => Some(v),
            _ => None,
        }
    }

    /// The text, for a string.
    fn text(&self) -> Option<&str> {
        match self {
            Value::Str(s) => Some(s),
            _ => None,
        }
    }
}

/// A checked value handed to serde: the typed keys of a curve ([`ShapeKeys`],
/// [`StepKeys`]) and the settings ([`TopKeys`]) are deserialized from the checked values,
/// so that a key's type is stated once, in its struct.
#[derive(Clone, Copy)]
struct ValueDe<'a>(&'a Value);

type DeError = serde::de::value::Error;

impl<'de> serde::Deserializer<'de> for ValueDe<'_> {
    type Error = DeError;

    fn deserialize_any<V: serde::de::Visitor<'de>>(self, v: V) -> Result<V::Value, DeError> {
        match self.0 {
            Value::Int(i) => v.visit_i64(*i),
            Value::Float(f) => v.visit_f64(*f),
            Value::Str(s) => v.visit_str(s),
            Value::Bool(b) => v.visit_bool(*b),
        }
    }

    fn deserialize_option<V: serde::de::Visitor<'de>>(self, v: V) -> Result<V::Value, DeError> {
        v.visit_some(self)
    }

    fn deserialize_enum<V: serde::de::Visitor<'de>>(
        self,
        name: &'static str,
        variants: &'static [&'static str],
        v: V,
    ) -> Result<V::Value, DeError> {
        use serde::de::IntoDeserializer;
        match self.0 {
            Value::Str(s) => {
                let s: serde::de::value::StrDeserializer<'_, DeError> =
                    s.as_str().into_deserializer();
                s.deserialize_enum(name, variants, v)
            }
            _ => self.deserialize_any(v),
        }
    }

    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string bytes byte_buf
        unit unit_struct newtype_struct seq tuple tuple_struct map struct identifier
        ignored_any
    }
}

impl<'de, 'a> serde::de::IntoDeserializer<'de, DeError> for ValueDe<'a> {
    type Deserializer = ValueDe<'a>;
    fn into_deserializer(self) -> ValueDe<'a> {
        self
    }
}

/// Deserializes `T` from checked `(key, value)` pairs.
fn from_pairs<'a, T: serde::de::DeserializeOwned>(
    pairs: impl Iterator<Item = (&'a str, &'a Value)>,
) -> Result<T, DeError> {
    let map = serde::de::value::MapDeserializer::new(pairs.map(|(k, v)| (k, ValueDe(v))));
    T::deserialize(map)
}

/// The top-level settings as written (all checked before serde sees them).
#[derive(Deserialize)]
struct TopKeys {
    t_end: f64,
    lambda: Option<f64>,
    tau: Option<f64>,
    output_every: Option<f64>,
    backend: Option<crate::backend::Backend>,
    precision: Option<crate::model::real::Precision>,
    positions: Option<crate::model::real::Positions>,
    min_edge_fraction: Option<f64>,
    extinction_area_fraction: Option<f64>,
    format: Option<Format>,
}

/// The step keys of one curve of a family (the top-level settings where absent).
#[derive(Deserialize)]
struct StepKeys {
    lambda: Option<f64>,
    tau: Option<f64>,
    t_end: Option<f64>,
}

/// The shape keys of one curve, defaults filled in (the defaults live in [`shape_keys`],
/// which also lists them in the manifest).
#[derive(Deserialize)]
#[serde(tag = "shape", rename_all = "lowercase", deny_unknown_fields)]
enum ShapeKeys {
    Circle {
        radius: f64,
        centre_x: f64,
        centre_y: f64,
        nodes: usize,
    },
    Ellipse {
        a: f64,
        b: f64,
        nodes: usize,
    },
    Flower {
        radius: f64,
        petals: u32,
        amplitude: f64,
        nodes: usize,
    },
    Star {
        seed: u64,
        modes: u32,
        amplitude: f64,
        nodes: usize,
    },
    File {
        path: String,
        reverse: bool,
    },
}

impl From<ShapeKeys> for ShapeSpec {
    fn from(k: ShapeKeys) -> ShapeSpec {
        let smooth = |shape, nodes| ShapeSpec::Smooth { shape, nodes };
        match k {
            ShapeKeys::Circle {
                radius,
                centre_x,
                centre_y,
                nodes,
            } => smooth(
                Shape::Circle {
                    radius,
                    centre: [centre_x, centre_y],
                },
                nodes,
            ),
            ShapeKeys::Ellipse { a, b, nodes } => smooth(Shape::Ellipse { a, b }, nodes),
            ShapeKeys::Flower {
                radius,
                petals,
                amplitude,
                nodes,
            } => smooth(
                Shape::Flower {
                    radius,
                    amplitude,
                    petals,
                },
                nodes,
            ),
            ShapeKeys::Star {
                seed,
                modes,
                amplitude,
                nodes,
            } => smooth(
                Shape::Star {
                    seed,
                    modes,
                    amplitude,
                },
                nodes,
            ),
            ShapeKeys::File { path, reverse } => ShapeSpec::File { path, reverse },
        }
    }
}

/// How each curve's time step is chosen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StepRule {
    /// `tau = lambda / J^2` (SPEC §2, `tau = lambda h^2`).
    Lambda(f64),
    /// A fixed `tau`.
    Tau(f64),
}

impl StepRule {
    /// The time step of a curve with `nodes` nodes.
    pub fn tau(self, nodes: usize) -> f64 {
        match self {
            StepRule::Lambda(l) => l / (nodes as f64 * nodes as f64),
            StepRule::Tau(t) => t,
        }
    }

    /// `lambda` when the step follows the mesh.
    pub fn lambda(self) -> Option<f64> {
        match self {
            StepRule::Lambda(l) => Some(l),
            StepRule::Tau(_) => None,
        }
    }
}

/// The initial curve of one sweep entry.
#[derive(Clone, Debug, PartialEq)]
pub enum ShapeSpec {
    /// A smooth shape sampled at `nodes` nodes.
    Smooth { shape: Shape, nodes: usize },
    /// A polygon from a CSV file (`path` relative to the sweep file's directory), reversed
    /// first when `reverse`.
    File { path: String, reverse: bool },
}

impl ShapeSpec {
    /// The shape's name as written in sweep files: circle, ellipse, flower, star, file.
    pub fn kind(&self) -> &'static str {
        match self {
            ShapeSpec::Smooth { shape, .. } => shape.kind(),
            ShapeSpec::File { .. } => "file",
        }
    }
}

/// One curve of an expanded sweep.
#[derive(Clone, Debug, PartialEq)]
pub struct CurveSpec {
    /// Index of its `[[curves]]` family in the file (0-based).
    pub family: usize,
    /// The family's `name` (default: the shape name).
    pub name: String,
    pub shape: ShapeSpec,
    pub step: StepRule,
    pub t_end: f64,
    /// The flow it follows (`flow`, `forcing`; mean curvature flow by default).
    pub flow: Flow,
}

/// The kind of values a key takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Float,
    Int,
    Str,
    Bool,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Float => "a number",
            Kind::Int => "an integer",
            Kind::Str => "a string",
            Kind::Bool => "a boolean",
        }
    }
}

type Check = fn(&Value) -> Result<(), String>;

/// What a key accepts.
struct KeySpec {
    key: &'static str,
    kind: Kind,
    /// May it be a list or range (swept)?
    sweepable: bool,
    default: Option<Dflt>,
    check: Check,
}

/// A key's default value.
#[derive(Clone, Copy)]
enum Dflt {
    F(f64),
    I(i64),
    B(bool),
}

impl Dflt {
    fn value(self) -> Value {
        match self {
            Dflt::F(v) => Value::Float(v),
            Dflt::I(v) => Value::Int(v),
            Dflt::B(v) => Value::Bool(v),
        }
    }
}

fn positive(v: &Value) -> Result<(), String> {
    if v.number().is_some_and(|x| x.is_finite() && x > 0.0) {
        Ok(())
    } else {
        Err(format!("must be finite and > 0, found {}", show(v)))
    }
}

fn finite(v: &Value) -> Result<(), String> {
    if v.number().is_some_and(f64::is_finite) {
        Ok(())
    } else {
        Err(format!("must be finite, found {}", show(v)))
    }
}

fn fraction(v: &Value) -> Result<(), String> {
    if v.number()
        .is_some_and(|x| x.is_finite() && x > 0.0 && x < 1.0)
    {
        Ok(())
    } else {
        Err(format!("must lie in (0, 1), found {}", show(v)))
    }
}

fn any(_: &Value) -> Result<(), String> {
    Ok(())
}

fn at_least(v: &Value, min: i64, why: &str) -> Result<(), String> {
    if v.integer().is_some_and(|n| n >= min) {
        Ok(())
    } else {
        Err(format!("must be at least {min}{why}, found {}", show(v)))
    }
}

fn nodes_ok(v: &Value) -> Result<(), String> {
    at_least(v, 3, " (a closed polygon needs 3 nodes)")?;
    if v.integer().is_some_and(|n| n > 1 << 20) {
        return Err(format!("must be at most 2^20 = 1048576, found {}", show(v)));
    }
    Ok(())
}

fn at_most(v: &Value, max: i64, why: &str) -> Result<(), String> {
    if v.integer().is_some_and(|n| n > max) {
        return Err(format!("must be at most {max}{why}, found {}", show(v)));
    }
    Ok(())
}

/// The petals of a flower: at least 1, at most 2^20 (the most nodes of a curve; more
/// petals than nodes only alias).
fn petals_ok(v: &Value) -> Result<(), String> {
    at_least(v, 1, "")?;
    at_most(v, 1 << 20, " (2^20, the most nodes of a curve)")
}

/// The Fourier modes of a star: at least 1, at most 2^16 (its coefficients are held in
/// memory; modes above J/2 alias on a curve of J nodes).
fn modes_ok(v: &Value) -> Result<(), String> {
    at_least(v, 1, "")?;
    at_most(v, 1 << 16, " (2^16)")
}

fn seed_ok(v: &Value) -> Result<(), String> {
    at_least(v, 0, "")
}

fn flower_amplitude(v: &Value) -> Result<(), String> {
    if v.number().is_some_and(|a| a.is_finite() && a.abs() < 1.0) {
        Ok(())
    } else {
        Err(format!(
            "must satisfy |amplitude| < 1 (else the radius vanishes), found {}",
            show(v)
        ))
    }
}

fn star_amplitude(v: &Value) -> Result<(), String> {
    if v.number()
        .is_some_and(|a| a.is_finite() && (0.0..1.0).contains(&a))
    {
        Ok(())
    } else {
        Err(format!(
            "must lie in [0, 1) so the curve stays star-shaped, found {}",
            show(v)
        ))
    }
}

fn backend_ok(v: &Value) -> Result<(), String> {
    text_of(v)?.parse::<crate::backend::Backend>().map(|_| ())
}

fn precision_ok(v: &Value) -> Result<(), String> {
    text_of(v)?
        .parse::<crate::model::real::Precision>()
        .map(|_| ())
}

fn positions_ok(v: &Value) -> Result<(), String> {
    text_of(v)?
        .parse::<crate::model::real::Positions>()
        .map(|_| ())
}

fn format_ok(v: &Value) -> Result<(), String> {
    text_of(v)?.parse::<Format>().map(|_| ())
}

fn output_ok(v: &Value) -> Result<(), String> {
    let name = text_of(v)?;
    if Outputs::NAMES.contains(&name) {
        Ok(())
    } else {
        Err(Outputs::unknown(name))
    }
}

fn shape_ok(v: &Value) -> Result<(), String> {
    match text_of(v)? {
        "circle" | "ellipse" | "flower" | "star" | "file" => Ok(()),
        other => Err(format!(
            "unknown shape `{other}` (expected circle, ellipse, flower, star or file)"
        )),
    }
}

/// The name of a flow (SPEC §7): one of [`FLOW_NAMES`].
fn flow_ok(v: &Value) -> Result<(), String> {
    let name = text_of(v)?;
    if FLOW_NAMES.contains(&name) {
        return Ok(());
    }
    // The name as the message shows it: escaped and cut short (it is user input).
    let mut shown: String = name.escape_debug().take(40).collect();
    if name.escape_debug().nth(40).is_some() {
        shown.push_str("...");
    }
    Flow::from_name(&shown, None).map(|_| ())
}

/// The text of a string value (the kind is checked before, so the error does not occur).
fn text_of(v: &Value) -> Result<&str, String> {
    v.text()
        .ok_or_else(|| format!("expected a string, found {}", show(v)))
}

fn show(v: &Value) -> String {
    match v {
        Value::Int(i) => i.to_string(),
        Value::Float(f) => format!("{f:?}"),
        Value::Str(s) => format!("{s:?}"),
        Value::Bool(b) => b.to_string(),
    }
}

const fn key(
    key: &'static str,
    kind: Kind,
    sweepable: bool,
    default: Option<Dflt>,
    check: Check,
) -> KeySpec {
    KeySpec {
        key,
        kind,
        sweepable,
        default,
        check,
    }
}

const TOP: &[KeySpec] = &[
    key("t_end", Kind::Float, false, None, positive),
    key("lambda", Kind::Float, false, None, positive),
    key("tau", Kind::Float, false, None, positive),
    key("output_every", Kind::Float, false, None, positive),
    key("backend", Kind::Str, false, None, backend_ok),
    key("precision", Kind::Str, false, None, precision_ok),
    key("positions", Kind::Str, false, None, positions_ok),
    key("min_edge_fraction", Kind::Float, false, None, fraction),
    key(
        "extinction_area_fraction",
        Kind::Float,
        false,
        None,
        fraction,
    ),
    key("format", Kind::Str, false, None, format_ok),
    // `outputs` and `save_at` are lists, read by `Sweep::parse` itself.
    key("outputs", Kind::Str, true, None, output_ok),
    key("save_at", Kind::Float, true, None, positive),
];

/// Keys of every family. `lambda`, `tau` and `t_end` default to the top-level settings.
const COMMON: &[KeySpec] = &[
    key("shape", Kind::Str, false, None, shape_ok),
    key("name", Kind::Str, false, None, any),
    key("t_end", Kind::Float, true, None, positive),
    key("lambda", Kind::Float, true, None, positive),
    key("tau", Kind::Float, true, None, positive),
    key("flow", Kind::Str, true, None, flow_ok),
    key("forcing", Kind::Float, true, None, finite),
];

const NODES: KeySpec = key("nodes", Kind::Int, true, Some(Dflt::I(128)), nodes_ok);

fn shape_keys(shape: &str) -> Vec<KeySpec> {
    let f = |v: f64| Some(Dflt::F(v));
    match shape {
        "circle" => vec![
            key("radius", Kind::Float, true, f(1.0), positive),
            key("centre_x", Kind::Float, true, f(0.0), finite),
            key("centre_y", Kind::Float, true, f(0.0), finite),
            NODES,
        ],
        "ellipse" => vec![
            key("a", Kind::Float, true, f(2.0), positive),
            key("b", Kind::Float, true, f(1.0), positive),
            NODES,
        ],
        "flower" => vec![
            key("radius", Kind::Float, true, f(1.0), positive),
            key("petals", Kind::Int, true, Some(Dflt::I(5)), petals_ok),
            key("amplitude", Kind::Float, true, f(0.1), flower_amplitude),
            NODES,
        ],
        "star" => vec![
            key("seed", Kind::Int, true, Some(Dflt::I(0)), seed_ok),
            key("modes", Kind::Int, true, Some(Dflt::I(4)), modes_ok),
            key("amplitude", Kind::Float, true, f(0.15), star_amplitude),
            NODES,
        ],
        "file" => vec![
            key("path", Kind::Str, true, None, any),
            key("reverse", Kind::Bool, true, Some(Dflt::B(false)), any),
        ],
        _ => Vec::new(),
    }
}

/// The run settings at the top of a sweep file, defaults filled in.
#[derive(Clone, Debug, PartialEq)]
pub struct Settings {
    pub t_end: f64,
    pub step: StepRule,
    /// The spacing of the regular grid of output times: `output_every` as written, else
    /// `t_end / 16` when `save_at` is not given either; `None` when only `save_at` is
    /// given (the output times are then the `save_at` times and the end times).
    pub output_every: Option<f64>,
    /// Explicit output times (`save_at`), in the order written; `None` when not given.
    pub save_at: Option<Vec<f64>>,
    /// `save_at` as written (a number, a list or a range), for [`Sweep::record`].
    pub save_at_written: Option<Values>,
    /// The sweep file's `format` (`None`: not given; a `--format` flag overrides it, and
    /// the default is CSV).
    pub format: Option<Format>,
    /// Which tables and plots to write (`outputs`; all when not given).
    pub outputs: Outputs,
    pub backend: Option<crate::backend::Backend>,
    pub precision: Option<crate::model::real::Precision>,
    /// How positions are stored with f32 arithmetic (`None`: the backend's accurate
    /// default, `backend::solver::default_positions`).
    pub positions: Option<crate::model::real::Positions>,
    pub limits: crate::model::record::Limits,
}

/// The format of the tables a run writes (`format` in a sweep file, `--format` on the
/// command line).
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    Hash,
    serde::Serialize,
    serde::Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    /// Comma-separated text (the default).
    #[default]
    Csv,
    /// Apache Parquet: the same tables and columns, typed.
    Parquet,
}

impl Format {
    /// The file name extension of its tables, without the dot.
    pub fn extension(self) -> &'static str {
        match self {
            Format::Csv => "csv",
            Format::Parquet => "parquet",
        }
    }
}

impl fmt::Display for Format {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.extension())
    }
}

impl std::str::FromStr for Format {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "csv" => Ok(Format::Csv),
            "parquet" => Ok(Format::Parquet),
            other => Err(format!(
                "unknown format `{other}` (expected csv or parquet)"
            )),
        }
    }
}

/// Which tables and plots a run writes (`outputs` in a sweep file; all by default).
/// `summary` is always written: the manifest's counts, `bgn merge` and `--resume` read it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Outputs {
    pub summary: bool,
    pub timeseries: bool,
    pub final_polygons: bool,
    pub snapshots: bool,
    pub plots: bool,
}

impl Default for Outputs {
    /// Everything.
    fn default() -> Outputs {
        Outputs {
            summary: true,
            timeseries: true,
            final_polygons: true,
            snapshots: true,
            plots: true,
        }
    }
}

impl Outputs {
    /// The names of the outputs, as written in `outputs = [...]`.
    pub const NAMES: [&str; 5] = [
        "summary",
        "timeseries",
        "final_polygons",
        "snapshots",
        "plots",
    ];

    fn flags(&self) -> [bool; 5] {
        [
            self.summary,
            self.timeseries,
            self.final_polygons,
            self.snapshots,
            self.plots,
        ]
    }

    /// The names of the outputs written, in [`Outputs::NAMES`] order.
    pub fn names(&self) -> Vec<&'static str> {
        Outputs::NAMES
            .iter()
            .zip(self.flags())
            .filter(|(_, on)| *on)
            .map(|(n, _)| *n)
            .collect()
    }

    /// All outputs are written (the default).
    pub fn is_all(&self) -> bool {
        self.flags().iter().all(|on| *on)
    }

    /// The outputs named (repeats are fine). An unknown name is an error listing the
    /// names, and so is a list without `summary`.
    pub fn from_names<'a>(names: impl IntoIterator<Item = &'a str>) -> Result<Outputs, String> {
        let mut o = Outputs {
            summary: false,
            timeseries: false,
            final_polygons: false,
            snapshots: false,
            plots: false,
        };
        for name in names {
            let flag = match name {
                "summary" => &mut o.summary,
                "timeseries" => &mut o.timeseries,
                "final_polygons" => &mut o.final_polygons,
                "snapshots" => &mut o.snapshots,
                "plots" => &mut o.plots,
                other => return Err(Outputs::unknown(other)),
            };
            *flag = true;
        }
        if !o.summary {
            return Err(
                "must include \"summary\" (the manifest's counts, `bgn merge` and `--resume` \
                 read summary); list the other outputs next to it"
                    .to_string(),
            );
        }
        Ok(o)
    }

    fn unknown(name: &str) -> String {
        format!(
            "unknown output `{name}` (allowed: {})",
            Outputs::NAMES.join(", ")
        )
    }
}

/// One swept key of a family: its values in order (a single value when not swept).
#[derive(Clone, Debug, PartialEq)]
pub struct Param {
    pub key: String,
    pub values: Vec<Value>,
    /// The key as written (a scalar, a list or a range; a default as its value), which
    /// is what [`Sweep::record`] keeps.
    pub written: Values,
    /// Written in the file (as opposed to a default).
    pub given: bool,
}

/// One `[[curves]]` table.
#[derive(Clone, Debug, PartialEq)]
pub struct Family {
    pub index: usize,
    pub shape: String,
    pub name: String,
    /// Swept keys in the order written, then the defaults.
    pub params: Vec<Param>,
    /// Number of curves (product of the value counts).
    pub len: usize,
}

impl Family {
    fn get(&self, key: &str) -> Option<&Param> {
        self.params.iter().find(|p| p.key == key)
    }
}

/// A parsed, checked sweep.
#[derive(Clone, Debug, PartialEq)]
pub struct Sweep {
    pub settings: Settings,
    pub families: Vec<Family>,
    /// The TOML text it was parsed from.
    pub source: String,
}

/// Byte span -> 1-based (line, column in characters).
pub fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text[..floor_char_boundary(text, offset)];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let column = before[line_start..].chars().count() + 1;
    (line, column)
}

fn floor_char_boundary(s: &str, mut i: usize) -> usize {
    while i > 0 && !s.is_char_boundary(i) {
        i -= 1;
    }
    i
}

struct Ctx<'t> {
    text: &'t str,
}

impl Ctx<'_> {
    fn err(&self, key: &str, span: &Range<usize>, message: impl Into<String>) -> SweepError {
        let (line, column) = line_col(self.text, span.start);
        SweepError {
            key: key.to_string(),
            line,
            column,
            message: message.into(),
        }
    }
}

fn type_name(v: &DeValue) -> &'static str {
    match v {
        DeValue::String(_) => "a string",
        DeValue::Integer(_) => "an integer",
        DeValue::Float(_) => "a float",
        DeValue::Boolean(_) => "a boolean",
        DeValue::Datetime(_) => "a date-time",
        DeValue::Array(_) => "a list",
        DeValue::Table(_) => "a table",
    }
}

fn parse_int(v: &toml::de::DeInteger) -> Option<i64> {
    i64::from_str_radix(v.as_str(), v.radix()).ok()
}

impl Ctx<'_> {
    /// One scalar of `kind` (integers are accepted where numbers are).
    fn scalar(&self, path: &str, v: &Spanned<DeValue>, kind: Kind) -> Result<Value, SweepError> {
        let span = v.span();
        let wrong = || {
            self.err(
                path,
                &span,
                format!("expected {}, found {}", kind.name(), type_name(v.get_ref())),
            )
        };
        match (kind, v.get_ref()) {
            (Kind::Float, DeValue::Float(f)) => f
                .as_str()
                .parse::<f64>()
                .map(Value::Float)
                .map_err(|_| self.err(path, &span, "not a number")),
            (Kind::Float, DeValue::Integer(i)) => parse_int(i)
                .map(|i| Value::Float(i as f64))
                .ok_or_else(|| self.err(path, &span, "integer out of range")),
            (Kind::Int, DeValue::Integer(i)) => parse_int(i)
                .map(Value::Int)
                .ok_or_else(|| self.err(path, &span, "integer out of range")),
            (Kind::Str, DeValue::String(s)) => Ok(Value::Str(s.to_string())),
            (Kind::Bool, DeValue::Boolean(b)) => Ok(Value::Bool(*b)),
            _ => Err(wrong()),
        }
    }

    /// A range bound: the value as written and as a number.
    fn bound(
        &self,
        path: &str,
        v: &Spanned<DeValue>,
        kind: Kind,
    ) -> Result<(Value, f64), SweepError> {
        let value = self.scalar(path, v, kind)?;
        let x = value
            .number()
            .ok_or_else(|| self.err(path, &v.span(), "expected a number"))?;
        Ok((value, x))
    }

    fn checked(
        &self,
        path: &str,
        v: &Spanned<DeValue>,
        spec: &KeySpec,
    ) -> Result<Value, SweepError> {
        let value = self.scalar(path, v, spec.kind)?;
        (spec.check)(&value).map_err(|m| self.err(path, &v.span(), m))?;
        Ok(value)
    }

    /// A key's values: a scalar, a list, or a range table; with the key as written.
    fn values(
        &self,
        path: &str,
        v: &Spanned<DeValue>,
        spec: &KeySpec,
    ) -> Result<(Vec<Value>, Values), SweepError> {
        let span = v.span();
        match v.get_ref() {
            DeValue::Array(items) if spec.sweepable => {
                if items.is_empty() {
                    return Err(self.err(path, &span, "empty list: give at least one value"));
                }
                let values = items
                    .iter()
                    .enumerate()
                    .map(|(i, item)| self.checked(&format!("{path}[{i}]"), item, spec))
                    .collect::<Result<Vec<_>, _>>()?;
                Ok((values.clone(), Values::Many(values)))
            }
            DeValue::Table(t) if spec.sweepable => {
                let (values, range) = self.range(path, &span, t, spec)?;
                Ok((values, Values::Range(range)))
            }
            DeValue::Array(_) | DeValue::Table(_) => Err(self.err(
                path,
                &span,
                format!(
                    "expected a single value ({}), found {}; {}",
                    spec.kind.name(),
                    type_name(v.get_ref()),
                    if path.starts_with("curves[") {
                        "this key is not swept"
                    } else {
                        "only keys inside a [[curves]] family are swept"
                    }
                ),
            )),
            _ => {
                let value = self.checked(path, v, spec)?;
                Ok((vec![value.clone()], Values::One(value)))
            }
        }
    }

    /// `{ from, to, count }`, `{ from, count [, step] }` or `{ from, to [, step] }`.
    fn range(
        &self,
        path: &str,
        span: &Range<usize>,
        t: &DeTable,
        spec: &KeySpec,
    ) -> Result<(Vec<Value>, RangeRecord), SweepError> {
        if !matches!(spec.kind, Kind::Float | Kind::Int) {
            return Err(self.err(
                path,
                span,
                format!(
                    "a range needs a numeric key; give a list of {}s",
                    spec.kind.name()
                ),
            ));
        }
        let mut from = None;
        let mut to = None;
        let mut count = None;
        let mut step = None;
        for (k, v) in sorted(t) {
            let sub = format!("{path}.{}", k.get_ref());
            // Bounds of an integer key are integers, of a float key any number.
            let num = if spec.kind == Kind::Int {
                Kind::Int
            } else {
                Kind::Float
            };
            match k.get_ref().as_ref() {
                "from" => from = Some(self.bound(&sub, v, num)?),
                "to" => to = Some((self.bound(&sub, v, num)?, v.span())),
                "step" => step = Some((self.bound(&sub, v, num)?, v.span())),
                "count" => {
                    let c = self.scalar(&sub, v, Kind::Int)?;
                    let c = c
                        .integer()
                        .ok_or_else(|| self.err(&sub, &v.span(), "expected an integer"))?;
                    if c <= 0 {
                        return Err(self.err(
                            &sub,
                            &v.span(),
                            format!("empty range: count = {c} must be at least 1"),
                        ));
                    }
                    if c as u64 > MAX_CURVES as u64 {
                        return Err(self.err(
                            &sub,
                            &v.span(),
                            format!("count = {c} is more than the {MAX_CURVES} curves of a sweep"),
                        ));
                    }
                    count = Some(c as u64);
                }
                other => {
                    return Err(self.err(
                        &sub,
                        &k.span(),
                        format!("unknown range key `{other}` (expected from, to, count, step)"),
                    ));
                }
            }
        }
        let Some(from) = from else {
            return Err(self.err(path, span, "a range needs `from`"));
        };
        let written = RangeRecord {
            count,
            from: from.0.clone(),
            step: step.as_ref().map(|(v, _)| v.0.clone()),
            to: to.as_ref().map(|(v, _)| v.0.clone()),
        };
        let values: Vec<Value> = if spec.kind == Kind::Int {
            let int = |v: &Value| v.integer().unwrap_or(0);
            self.int_range(
                path,
                span,
                int(&from.0),
                to.as_ref().map(|(v, sp)| (int(&v.0), sp)),
                count,
                step.as_ref().map(|(v, sp)| (int(&v.0), sp)),
            )?
            .into_iter()
            .map(Value::Int)
            .collect()
        } else {
            self.float_range(
                path,
                span,
                &from,
                to.as_ref().map(|(v, sp)| (v, sp)),
                count,
                step.as_ref().map(|(v, sp)| (v.1, sp)),
            )?
            .into_iter()
            .map(|x| Value::Float(tidy(x)))
            .collect()
        };
        values
            .into_iter()
            .map(|value| {
                (spec.check)(&value)
                    .map_err(|m| self.err(path, span, format!("range value {m}")))?;
                Ok(value)
            })
            .collect::<Result<Vec<_>, _>>()
            .map(|values| (values, written))
    }

    /// The values of a range of an integer key, in exact integer arithmetic (a seed above
    /// 2^53 is an integer like any other).
    fn int_range(
        &self,
        path: &str,
        span: &Range<usize>,
        from: i64,
        to: Option<(i64, &Range<usize>)>,
        count: Option<u64>,
        step: Option<(i64, &Range<usize>)>,
    ) -> Result<Vec<i64>, SweepError> {
        let (f0, d, n): (i128, i128, u64) = match (to, count, step) {
            (Some(_), Some(_), Some((_, s))) => {
                return Err(self.err(
                    &format!("{path}.step"),
                    s,
                    "give two of `to`, `count` and `step`, not all three",
                ));
            }
            (Some((to, _)), Some(n), None) => {
                // Evenly spaced, both ends included, which must all be integers.
                let diff = i128::from(to) - i128::from(from);
                if n == 1 {
                    (from.into(), 0, 1)
                } else if diff % i128::from(n - 1) != 0 {
                    // The second value is the first that is not an integer.
                    let second = from as f64 + diff as f64 / (n - 1) as f64;
                    return Err(self.err(
                        path,
                        span,
                        format!(
                            "range value {second} is not an integer (this key takes \
                             integers): {n} evenly spaced values from {from} to {to}; give \
                             `step` instead of `count`"
                        ),
                    ));
                } else {
                    (from.into(), diff / i128::from(n - 1), n)
                }
            }
            (None, Some(n), s) => (from.into(), s.map_or(1, |(d, _)| d.into()), n),
            (Some((to, to_span)), None, s) => {
                let d = s.map_or(1, |(d, _)| i128::from(d));
                if d <= 0 {
                    let sspan = s.map_or(span, |(_, sp)| sp);
                    return Err(self.err(
                        &format!("{path}.step"),
                        sspan,
                        format!("step = {d} must be > 0"),
                    ));
                }
                if to < from {
                    return Err(self.err(
                        &format!("{path}.to"),
                        to_span,
                        format!("empty range: to = {to} is below from = {from}"),
                    ));
                }
                let n = (i128::from(to) - i128::from(from)) / d + 1;
                if n > MAX_CURVES as i128 {
                    return Err(self.err(path, span, too_many_values(n as f64)));
                }
                (from.into(), d, n as u64)
            }
            (None, None, _) => {
                return Err(self.err(path, span, "a range needs `to` or `count` next to `from`"));
            }
        };
        (0..n)
            .map(|k| {
                let x = f0 + i128::from(k) * d;
                i64::try_from(x).map_err(|_| {
                    self.err(
                        path,
                        span,
                        format!("range value {x} is beyond the 64-bit integers of TOML"),
                    )
                })
            })
            .collect()
    }

    /// The values of a range of a float key. The number of values is computed and checked
    /// in `f64` before it becomes an integer, so a tiny `step` is an error, not a hang or
    /// a wrapped count.
    fn float_range(
        &self,
        path: &str,
        span: &Range<usize>,
        from: &(Value, f64),
        to: Option<(&(Value, f64), &Range<usize>)>,
        count: Option<u64>,
        step: Option<(f64, &Range<usize>)>,
    ) -> Result<Vec<f64>, SweepError> {
        let f0 = from.1;
        match (to, count, step) {
            (Some(_), Some(_), Some((_, s))) => Err(self.err(
                &format!("{path}.step"),
                s,
                "give two of `to`, `count` and `step`, not all three",
            )),
            (Some((to, _)), Some(n), None) => {
                // Evenly spaced, both ends included (numpy.linspace).
                let f1 = to.1;
                Ok((0..n)
                    .map(|k| {
                        if k + 1 == n && n > 1 {
                            f1
                        } else if n == 1 {
                            f0
                        } else {
                            f0 + (f1 - f0) * (k as f64 / (n - 1) as f64)
                        }
                    })
                    .collect())
            }
            (None, Some(n), s) => {
                let d = s.map_or(1.0, |(d, _)| d);
                Ok((0..n).map(|k| f0 + k as f64 * d).collect())
            }
            (Some((to, to_span)), None, s) => {
                let d = s.map_or(1.0, |(d, _)| d);
                let sspan = s.map_or(span, |(_, sp)| sp);
                if !(d.is_finite() && d > 0.0) {
                    return Err(self.err(
                        &format!("{path}.step"),
                        sspan,
                        format!("step = {d} must be finite and > 0"),
                    ));
                }
                let f1 = to.1;
                if f1 < f0 {
                    return Err(self.err(
                        &format!("{path}.to"),
                        to_span,
                        format!(
                            "empty range: to = {} is below from = {}",
                            show(&to.0),
                            show(&from.0)
                        ),
                    ));
                }
                let n = ((f1 - f0) / d * (1.0 + 1e-12) + 1e-9).floor() + 1.0;
                if n.is_nan() || n > MAX_CURVES as f64 {
                    return Err(self.err(path, span, too_many_values(n)));
                }
                if n > 1.0 && (f0 + d == f0 || f1 - d == f1) {
                    return Err(self.err(
                        &format!("{path}.step"),
                        sspan,
                        format!(
                            "step = {d:e} is below the resolution of the values near {:e}: \
                             they would repeat",
                            f0.abs().max(f1.abs())
                        ),
                    ));
                }
                Ok((0..n as u64).map(|k| f0 + k as f64 * d).collect())
            }
            (None, None, _) => {
                Err(self.err(path, span, "a range needs `to` or `count` next to `from`"))
            }
        }
    }
}

/// The message for a range of more values than a sweep may have curves.
fn too_many_values(n: f64) -> String {
    format!(
        "the range has {n:.4e} values, more than the {MAX_CURVES} curves a sweep may have \
         (is `step` too small?)"
    )
}

/// A computed range value rounded to 15 significant digits (every decimal with 15 digits
/// survives the round trip through `f64`), so that `{ from = 0.0, to = 0.3, count = 4 }`
/// gives the 0.1 one means rather than 0.09999999999999999; this moves a value by at most
/// a few units in the last place.
fn tidy(x: f64) -> f64 {
    format!("{x:.14e}").parse().unwrap_or(x)
}

/// Table entries in the order they are written (the parser keeps them sorted by name).
fn sorted<'a, 'i>(
    t: &'a DeTable<'i>,
) -> Vec<(
    &'a Spanned<toml::de::DeString<'i>>,
    &'a Spanned<DeValue<'i>>,
)> {
    let mut v: Vec<_> = t.iter().collect();
    v.sort_by_key(|(k, _)| k.span().start);
    v
}

impl Sweep {
    /// The built-in default sweep.
    pub fn default_sweep() -> Sweep {
        Sweep::parse(DEFAULT_SWEEP).expect("the embedded default sweep is valid")
    }

    /// Parses and checks a sweep file.
    ///
    /// ```
    /// use bgn_ensemble::run::sweep::Sweep;
    ///
    /// let sweep = Sweep::parse(
    ///     r#"
    /// t_end = 0.1
    /// [[curves]]
    /// shape = "circle"
    /// radius = { from = 0.5, to = 1.0, step = 0.25 }
    /// nodes = [64, 128]
    /// "#,
    /// )
    /// .unwrap();
    /// assert_eq!(sweep.len(), 6);
    /// assert_eq!(sweep.expand().len(), 6);
    ///
    /// // An error names the key, its line and its column.
    /// let e = Sweep::parse("t_end = 0.1\n[[curves]]\nshape = \"circle\"\nnodes = 2\n")
    ///     .unwrap_err();
    /// assert_eq!((e.key.as_str(), e.line, e.column), ("curves[0].nodes", 4, 9));
    /// ```
    pub fn parse(text: &str) -> Result<Sweep, SweepError> {
        let ctx = Ctx { text };
        let doc = DeTable::parse(text).map_err(|e| {
            let span = e.span().unwrap_or(0..0);
            let mut err = ctx.err("", &span, format!("TOML syntax error: {}", e.message()));
            err.message = err.message.trim_end().to_string();
            err
        })?;
        let root = doc.get_ref();
        let mut top: Vec<(String, Value, Range<usize>)> = Vec::new();
        let mut curves = None;
        let mut outputs = Outputs::default();
        let mut save_at: Option<(Vec<f64>, Values)> = None;
        for (k, v) in sorted(root) {
            let name = k.get_ref().as_ref();
            if name == "curves" {
                curves = Some(v);
                continue;
            }
            let Some(spec) = TOP.iter().find(|s| s.key == name) else {
                return Err(ctx.err(
                    name,
                    &k.span(),
                    format!(
                        "unknown key `{name}` (top-level keys: t_end, lambda, tau, output_every, \
                         save_at, backend, precision, positions, min_edge_fraction, \
                         extinction_area_fraction, format, outputs, and \
                         [[curves]] tables)"
                    ),
                ));
            };
            match name {
                "outputs" => {
                    outputs = ctx.outputs(v, spec)?;
                    continue;
                }
                "save_at" => {
                    let (values, written) = ctx.values(name, v, spec)?;
                    if values.len() > MAX_OUTPUT_TIMES {
                        return Err(ctx.err(
                            name,
                            &k.span(),
                            format!(
                                "{} output times, more than the {MAX_OUTPUT_TIMES} a run may have",
                                values.len()
                            ),
                        ));
                    }
                    let times = values.iter().filter_map(Value::number).collect();
                    save_at = Some((times, written));
                    continue;
                }
                _ => {}
            }
            let value = ctx.values(name, v, spec)?.0.remove(0);
            top.push((name.to_string(), value, k.span()));
        }
        let get = |k: &str| top.iter().find(|(n, _, _)| n == k);
        if get("t_end").is_none() {
            return Err(ctx.err(
                "t_end",
                &(0..0),
                "missing: the final time `t_end` is required",
            ));
        }
        if let (Some(_), Some((_, _, span))) = (get("lambda"), get("tau")) {
            return Err(ctx.err("tau", span, "give either `lambda` or `tau`, not both"));
        }
        let keys: TopKeys = from_pairs(top.iter().map(|(k, v, _)| (k.as_str(), v)))
            .map_err(|e| ctx.err("", &(0..0), format!("settings: {e}")))?;
        let step = match (keys.lambda, keys.tau) {
            (_, Some(t)) => StepRule::Tau(t),
            (l, None) => StepRule::Lambda(l.unwrap_or(1.0)),
        };
        let defaults = crate::model::record::Limits::default();
        let settings = Settings {
            t_end: keys.t_end,
            step,
            output_every: match (keys.output_every, &save_at) {
                (Some(every), _) => Some(every),
                (None, None) => Some(keys.t_end / 16.0),
                (None, Some(_)) => None,
            },
            save_at_written: save_at.as_ref().map(|(_, w)| w.clone()),
            save_at: save_at.map(|(t, _)| t),
            format: keys.format,
            outputs,
            backend: keys.backend,
            precision: keys.precision,
            positions: keys.positions,
            limits: crate::model::record::Limits {
                min_edge_fraction: keys.min_edge_fraction.unwrap_or(defaults.min_edge_fraction),
                extinction_area_fraction: keys
                    .extinction_area_fraction
                    .unwrap_or(defaults.extinction_area_fraction),
            },
        };
        let Some(curves) = curves else {
            return Err(ctx.err(
                "curves",
                &(text.len()..text.len()),
                "missing: give at least one [[curves]] family",
            ));
        };
        let DeValue::Array(tables) = curves.get_ref() else {
            return Err(ctx.err(
                "curves",
                &curves.span(),
                format!(
                    "expected [[curves]] tables, found {}",
                    type_name(curves.get_ref())
                ),
            ));
        };
        if tables.is_empty() {
            return Err(ctx.err("curves", &curves.span(), "empty: give at least one family"));
        }
        let mut families = Vec::new();
        let mut total = 0usize;
        for (index, table) in tables.iter().enumerate() {
            let fam = ctx.family(index, table)?;
            total = total.saturating_add(fam.len);
            if total > MAX_CURVES {
                return Err(ctx.err(
                    &format!("curves[{index}]"),
                    &table.span(),
                    format!("the sweep expands to more than {MAX_CURVES} curves"),
                ));
            }
            families.push(fam);
        }
        let sweep = Sweep {
            settings,
            families,
            source: text.to_string(),
        };
        // The grid's spacing is `output_every` as written, else `t_end / 16` (which a
        // family's later `t_end` can make far too fine).
        let every_key = get("output_every").or_else(|| get("t_end"));
        if let (Some(every), Some((key, _, span))) = (sweep.settings.output_every, every_key) {
            // Checked before the grid is made: `output_every = 1e-300` would otherwise fill
            // memory making it.
            let t_max = sweep.t_max();
            let n = t_max / every;
            if n.is_nan() || n > MAX_OUTPUT_TIMES as f64 {
                let every_is = if key == "output_every" {
                    format!("output_every = {every:e}")
                } else {
                    format!("the default output_every = t_end / 16 = {every:e}")
                };
                return Err(ctx.err(
                    key,
                    span,
                    format!(
                        "{every_is} gives {n:.4e} output times up to t = {t_max}, more than \
                         the {MAX_OUTPUT_TIMES} a run may have{}",
                        if key == "output_every" {
                            ""
                        } else {
                            ": give output_every"
                        }
                    ),
                ));
            }
        }
        Ok(sweep)
    }

    /// The latest end time of any curve.
    fn t_max(&self) -> f64 {
        let mut t_max = self.settings.t_end;
        for fam in &self.families {
            if let Some(p) = fam.get("t_end") {
                t_max = p
                    .values
                    .iter()
                    .filter_map(Value::number)
                    .fold(t_max, f64::max);
            }
        }
        t_max
    }

    /// Whether some family sets `flow` or `forcing` (its tables then have the flow
    /// columns: `columns::SUMMARY_FLOWS`).
    pub fn sets_flow(&self) -> bool {
        self.families.iter().any(|f| {
            f.params
                .iter()
                .any(|p| matches!(p.key.as_str(), "flow" | "forcing"))
        })
    }

    /// Number of curves.
    pub fn len(&self) -> usize {
        self.families.iter().map(|f| f.len).sum()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Every curve in `curve_id` order: families in file order, each the Cartesian product
    /// of its keys with the first written key varying slowest.
    pub fn expand(&self) -> Vec<CurveSpec> {
        use rayon::prelude::*;
        let mut out = Vec::with_capacity(self.len());
        for fam in &self.families {
            let counts: Vec<usize> = fam.params.iter().map(|p| p.values.len()).collect();
            // Curve `n`'s values, the digits of `n` in the mixed radix of the value counts
            // (the last key varies fastest); in parallel, as a million curves take 0.5 s
            // to deserialize on one core.
            out.par_extend((0..fam.len).into_par_iter().map_init(
                || vec![0usize; counts.len()],
                |idx, n| {
                    let mut rest = n;
                    for (i, &c) in counts.iter().enumerate().rev() {
                        idx[i] = rest % c;
                        rest /= c;
                    }
                    // Every family's keys were checked (and one curve deserialized)
                    // by `parse`.
                    curve(fam, idx, self.settings.step, self.settings.t_end)
                        .expect("the keys of a parsed family deserialize")
                },
            ));
        }
        out
    }

    /// Output times, sorted and without repeats: `k * output_every` up to the latest end
    /// time (when there is a regular grid, see [`Settings::output_every`]), the `save_at`
    /// times up to the latest end time (later ones are dropped), and every family's end
    /// time (so that every shard of a sweep stops at the same times).
    pub fn output_times(&self) -> Vec<f64> {
        let mut ends: Vec<f64> = vec![self.settings.t_end];
        for fam in &self.families {
            if let Some(p) = fam.get("t_end") {
                ends.extend(p.values.iter().filter_map(Value::number));
            }
        }
        let t_max = self.t_max();
        let mut times = match self.settings.output_every {
            Some(every) => crate::backend::solver::RunConfig::every(Some(every), t_max),
            None => Vec::new(),
        };
        if let Some(at) = &self.settings.save_at {
            times.extend(at.iter().copied().filter(|t| *t <= t_max));
        }
        times.extend(ends);
        times.sort_by(f64::total_cmp);
        times.dedup();
        times
    }

    /// The sweep as run, defaults filled in (the `sweep` of `manifest.json`). Every key is
    /// kept as written (a scalar, a list, or a range table with the keys written: never
    /// the expanded values), with the number of curves of each family and of the sweep.
    pub fn record(&self) -> SweepRecord {
        let s = &self.settings;
        SweepRecord {
            backend: s.backend,
            curves: self
                .families
                .iter()
                .map(|f| FamilyRecord {
                    curves: f.len as u64,
                    name: f.name.clone(),
                    shape: f.shape.clone(),
                    params: f
                        .params
                        .iter()
                        .map(|p| (p.key.clone(), p.written.clone()))
                        .collect(),
                })
                .collect(),
            extinction_area_fraction: s.limits.extinction_area_fraction,
            format: s.format,
            lambda: s.step.lambda(),
            min_edge_fraction: s.limits.min_edge_fraction,
            output_every: s.output_every,
            outputs: s.outputs,
            positions: s.positions,
            precision: s.precision,
            save_at: s.save_at_written.clone(),
            t_end: s.t_end,
            tau: match s.step {
                StepRule::Tau(t) => Some(t),
                StepRule::Lambda(_) => None,
            },
            total_curves: self.len() as u64,
        }
    }

    /// [`Sweep::record`] as a JSON value.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self.record()).unwrap_or_default()
    }
}

/// The sweep as run, defaults filled in: the `sweep` object of `manifest.json`. Fields in
/// alphabetical order, the order the manifest has always listed them in.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepRecord {
    /// The backend that ran (in a manifest), or the sweep file's `backend` (`null` if none).
    pub backend: Option<crate::backend::Backend>,
    pub curves: Vec<FamilyRecord>,
    pub extinction_area_fraction: f64,
    /// The sweep file's `format` (absent when not given, and in manifests written before
    /// it existed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub format: Option<Format>,
    /// Either `lambda` or `tau` is written.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lambda: Option<f64>,
    pub min_edge_fraction: f64,
    /// The spacing of the regular output grid ([`Settings::output_every`]; absent when
    /// only `save_at` is given).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub output_every: Option<f64>,
    /// The tables and plots written, as the list of their names (absent when all are, as
    /// in manifests written before `outputs` existed).
    #[serde(
        default,
        skip_serializing_if = "Outputs::is_all",
        with = "output_names"
    )]
    pub outputs: Outputs,
    /// How positions were stored (in a manifest), or the sweep file's `positions`
    /// (absent in manifests written before it existed: plain storage).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub positions: Option<crate::model::real::Positions>,
    /// The precision that ran (in a manifest), or the sweep file's `precision`.
    pub precision: Option<crate::model::real::Precision>,
    /// `save_at` as written (absent when not given).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub save_at: Option<Values>,
    pub t_end: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tau: Option<f64>,
    pub total_curves: u64,
}

impl SweepRecord {
    /// Whether some family sets `flow` or `forcing` (as [`Sweep::sets_flow`]).
    pub fn sets_flow(&self) -> bool {
        self.curves
            .iter()
            .any(|f| f.params.contains_key("flow") || f.params.contains_key("forcing"))
    }
}

/// One `[[curves]]` family as run: its shape, name, size and every key's values. Written
/// with all its keys in alphabetical order, as the manifest always had them.
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct FamilyRecord {
    /// Number of curves of the family.
    pub curves: u64,
    pub name: String,
    pub shape: String,
    /// The shape's keys (defaults included) and the family's `lambda`, `tau`, `t_end`.
    #[serde(flatten)]
    pub params: std::collections::BTreeMap<String, Values>,
}

impl Serialize for FamilyRecord {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        #[derive(Serialize)]
        #[serde(untagged)]
        enum Entry<'a> {
            Count(u64),
            Text(&'a str),
            Values(&'a Values),
        }
        let mut m: std::collections::BTreeMap<&str, Entry> = self
            .params
            .iter()
            .map(|(k, v)| (k.as_str(), Entry::Values(v)))
            .collect();
        m.insert("curves", Entry::Count(self.curves));
        m.insert("name", Entry::Text(&self.name));
        m.insert("shape", Entry::Text(&self.shape));
        m.serialize(s)
    }
}

/// A key as written in the sweep file: one value, a list, or a range table. (Manifests
/// written before ranges were kept have the expanded list of a range instead.)
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Values {
    One(Value),
    Many(Vec<Value>),
    Range(RangeRecord),
}

/// A range table as written: `from` and the keys given of `to`, `count`, `step` (written
/// in alphabetical order, absent keys left out).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RangeRecord {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub count: Option<u64>,
    pub from: Value,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step: Option<Value>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub to: Option<Value>,
}

/// [`Outputs`] in a manifest: the list of its names.
mod output_names {
    use super::Outputs;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(o: &Outputs, s: S) -> Result<S::Ok, S::Error> {
        o.names().serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Outputs, D::Error> {
        let names = Vec::<String>::deserialize(d)?;
        Outputs::from_names(names.iter().map(String::as_str)).map_err(serde::de::Error::custom)
    }
}

/// The curve at `idx` (one value index per key) of a family: its keys deserialized into
/// [`ShapeKeys`] and [`StepKeys`], the step rule and end time of the settings where the
/// family sets none.
fn curve(
    fam: &Family,
    idx: &[usize],
    step_rule: StepRule,
    t_end: f64,
) -> Result<CurveSpec, DeError> {
    let picked = || {
        fam.params
            .iter()
            .zip(idx)
            .map(|(p, &i)| (p.key.as_str(), &p.values[i]))
    };
    let tag = Value::Str(fam.shape.clone());
    let is_step = |k: &str| matches!(k, "lambda" | "tau" | "t_end");
    let is_flow = |k: &str| matches!(k, "flow" | "forcing");
    let shape: ShapeKeys = from_pairs(
        std::iter::once(("shape", &tag))
            .chain(picked().filter(|(k, _)| !is_step(k) && !is_flow(k))),
    )?;
    let step: StepKeys = from_pairs(picked().filter(|(k, _)| is_step(k)))?;
    let mut flow_name = "mcf";
    let mut forcing = None;
    for (k, v) in picked() {
        match (k, v) {
            ("flow", Value::Str(name)) => flow_name = name,
            ("forcing", v) => forcing = v.number(),
            _ => {}
        }
    }
    let flow = Flow::from_name(flow_name, forcing).map_err(serde::de::Error::custom)?;
    Ok(CurveSpec {
        family: fam.index,
        name: fam.name.clone(),
        shape: shape.into(),
        step: match (step.lambda, step.tau) {
            (Some(l), _) => StepRule::Lambda(l),
            (None, Some(t)) => StepRule::Tau(t),
            (None, None) => step_rule,
        },
        t_end: step.t_end.unwrap_or(t_end),
        flow,
    })
}

impl Ctx<'_> {
    /// Checks that every `flow` of a family goes with its `forcing` ([`Flow::from_name`]:
    /// the forced flow needs `forcing`, the others refuse it), the error at the key that
    /// is wrong: `flow` where `forcing` is missing, `forcing` where it does not apply.
    fn flow_and_forcing(
        &self,
        fpath: &str,
        params: &[Param],
        flow_at: Option<Range<usize>>,
        forcing_at: Option<Range<usize>>,
    ) -> Result<(), SweepError> {
        let get = |k: &str| params.iter().find(|p| p.key == k);
        let forcing = get("forcing")
            .and_then(|p| p.values.first())
            .and_then(Value::number);
        let flows: Vec<&str> = match get("flow") {
            Some(p) => p.values.iter().filter_map(Value::text).collect(),
            None => vec!["mcf"],
        };
        for name in flows {
            if let Err(m) = Flow::from_name(name, forcing) {
                let (key, span) = match (&forcing_at, &flow_at) {
                    (Some(at), _) if forcing.is_some() && name != "forced" => ("forcing", at),
                    (_, Some(at)) => ("flow", at),
                    (Some(at), None) => ("forcing", at),
                    (None, None) => ("flow", &(0..0)),
                };
                return Err(self.err(&format!("{fpath}.{key}"), span, m));
            }
        }
        Ok(())
    }

    /// `outputs = [names]`: a list of [`Outputs::NAMES`] that includes `summary`.
    fn outputs(&self, v: &Spanned<DeValue>, spec: &KeySpec) -> Result<Outputs, SweepError> {
        let span = v.span();
        let DeValue::Array(items) = v.get_ref() else {
            return Err(self.err(
                "outputs",
                &span,
                format!(
                    "expected a list of names (from {}), found {}",
                    Outputs::NAMES.join(", "),
                    type_name(v.get_ref())
                ),
            ));
        };
        let names = items
            .iter()
            .enumerate()
            .map(|(i, item)| self.checked(&format!("outputs[{i}]"), item, spec))
            .collect::<Result<Vec<_>, _>>()?;
        Outputs::from_names(names.iter().filter_map(Value::text))
            .map_err(|m| self.err("outputs", &span, m))
    }

    fn family(&self, index: usize, table: &Spanned<DeValue>) -> Result<Family, SweepError> {
        let fpath = format!("curves[{index}]");
        let DeValue::Table(t) = table.get_ref() else {
            return Err(self.err(
                &fpath,
                &table.span(),
                format!("expected a table, found {}", type_name(table.get_ref())),
            ));
        };
        let entries = sorted(t);
        let Some((_, shape_v)) = entries.iter().find(|(k, _)| k.get_ref() == "shape") else {
            return Err(self.err(
                &format!("{fpath}.shape"),
                &table.span(),
                "missing: every family needs `shape = \"circle\" | \"ellipse\" | \"flower\" | \
                 \"star\" | \"file\"`",
            ));
        };
        let shape = self.checked(&format!("{fpath}.shape"), shape_v, &COMMON[0])?;
        let shape = text_of(&shape)
            .map_err(|m| self.err(&format!("{fpath}.shape"), &shape_v.span(), m))?
            .to_string();
        let specific = shape_keys(&shape);
        let mut params: Vec<Param> = Vec::new();
        let mut name = shape.clone();
        let mut step_key: Option<(&str, Range<usize>)> = None;
        // Where `flow` and `forcing` are written (their values' spans).
        let mut flow_at: Option<Range<usize>> = None;
        let mut forcing_at: Option<Range<usize>> = None;
        for (k, v) in &entries {
            let kname: &str = k.get_ref().as_ref();
            let path = format!("{fpath}.{kname}");
            let spec = COMMON
                .iter()
                .chain(specific.iter())
                .find(|s| s.key == kname);
            let Some(spec) = spec else {
                let allowed: Vec<&str> = COMMON
                    .iter()
                    .chain(specific.iter())
                    .map(|s| s.key)
                    .collect();
                return Err(self.err(
                    &path,
                    &k.span(),
                    format!(
                        "unknown key `{kname}` for shape `{shape}` (allowed: {})",
                        allowed.join(", ")
                    ),
                ));
            };
            match kname {
                "shape" => continue,
                "name" => {
                    if let Value::Str(s) = self.checked(&path, v, spec)? {
                        name = s;
                    }
                    continue;
                }
                "lambda" | "tau" => {
                    if let Some((other, _)) = &step_key {
                        return Err(self.err(
                            &path,
                            &k.span(),
                            format!("give either `lambda` or `tau`, not both (`{other}` is set)"),
                        ));
                    }
                    step_key = Some((if kname == "lambda" { "lambda" } else { "tau" }, k.span()));
                }
                "flow" => flow_at = Some(v.span()),
                "forcing" => forcing_at = Some(v.span()),
                _ => {}
            }
            let (values, written) = self.values(&path, v, spec)?;
            params.push(Param {
                key: kname.to_string(),
                values,
                written,
                given: true,
            });
        }
        for spec in &specific {
            if params.iter().any(|p| p.key == spec.key) {
                continue;
            }
            match spec.default {
                Some(d) => params.push(Param {
                    key: spec.key.to_string(),
                    values: vec![d.value()],
                    written: Values::One(d.value()),
                    given: false,
                }),
                None => {
                    return Err(self.err(
                        &format!("{fpath}.{}", spec.key),
                        &table.span(),
                        format!("missing: shape `{shape}` needs `{}`", spec.key),
                    ));
                }
            }
        }
        self.flow_and_forcing(&fpath, &params, flow_at, forcing_at)?;
        let len = params
            .iter()
            .map(|p| p.values.len())
            .try_fold(1usize, |acc, n| acc.checked_mul(n))
            .filter(|n| *n <= MAX_CURVES)
            .ok_or_else(|| {
                self.err(
                    &fpath,
                    &table.span(),
                    format!("the family expands to more than {MAX_CURVES} curves"),
                )
            })?;
        let family = Family {
            index,
            shape,
            name,
            params,
            len,
        };
        // The key tables above and the typed keys agree (else this is a bug, said here
        // rather than while expanding).
        let first = vec![0; family.params.len()];
        curve(&family, &first, StepRule::Lambda(1.0), 1.0)
            .map_err(|e| self.err(&fpath, &table.span(), e.to_string()))?;
        Ok(family)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_col_counts_characters() {
        let t = "a = 1\nbé = [2, 3]\n";
        assert_eq!(line_col(t, 0), (1, 1));
        let off = t.find('[').unwrap();
        assert_eq!(line_col(t, off), (2, 6));
    }

    #[test]
    fn default_sweep_parses() {
        let s = Sweep::default_sweep();
        assert!(s.len() >= 2000, "{}", s.len());
        assert_eq!(s.expand().len(), s.len());
    }

    /// A sweep with `top` (one line) as its line 2.
    fn with_top(top: &str) -> String {
        format!("t_end = 0.1\n{top}\n[[curves]]\nshape = \"circle\"\n")
    }

    fn settings(top: &str) -> Settings {
        match Sweep::parse(&with_top(top)) {
            Ok(s) => s.settings,
            Err(e) => panic!("{top}: {e}"),
        }
    }

    /// `top` fails at `key`, on line 2 at the column of `at`, with a message containing
    /// `message`.
    #[track_caller]
    fn fails(top: &str, key: &str, at: &str, message: &str) {
        let e = Sweep::parse(&with_top(top)).unwrap_err();
        let shown = e.to_string();
        assert_eq!(e.key, key, "{shown}");
        assert_eq!(e.line, 2, "{shown}");
        assert_eq!(e.column, top.find(at).unwrap() + 1, "{shown}");
        assert!(e.message.contains(message), "{shown}");
        assert!(shown.contains(&format!("key `{key}`")), "{shown}");
    }

    #[test]
    fn format_key() {
        assert_eq!(settings("").format, None);
        assert_eq!(settings("format = \"csv\"").format, Some(Format::Csv));
        assert_eq!(
            settings("format = \"parquet\"").format,
            Some(Format::Parquet)
        );
        assert_eq!(Format::default(), Format::Csv);
        assert_eq!(Format::Parquet.to_string(), "parquet");
        assert_eq!(Format::Csv.to_string(), "csv");
        assert_eq!(Format::Parquet.extension(), "parquet");
        assert_eq!(Format::Csv.extension(), "csv");
        fails(
            "format = \"xlsx\"",
            "format",
            "\"xlsx\"",
            "unknown format `xlsx` (expected csv or parquet)",
        );
        fails(
            "format = 3",
            "format",
            "3",
            "expected a string, found an integer",
        );
        fails(
            "format = [\"csv\"]",
            "format",
            "[",
            "expected a single value (a string), found a list",
        );
    }

    #[test]
    fn outputs_key() {
        let all = settings("").outputs;
        assert_eq!(all, Outputs::default());
        assert!(all.is_all());
        assert_eq!(all.names(), Outputs::NAMES.to_vec());
        let o = settings("outputs = [\"plots\", \"summary\", \"plots\"]").outputs;
        assert_eq!(
            o,
            Outputs {
                summary: true,
                timeseries: false,
                final_polygons: false,
                snapshots: false,
                plots: true,
            }
        );
        assert_eq!(o.names(), vec!["summary", "plots"]);
        assert!(!o.is_all());
        let every = format!("outputs = {:?}", Outputs::NAMES);
        assert!(settings(&every).outputs.is_all());
        assert_eq!(Outputs::from_names(Outputs::NAMES), Ok(Outputs::default()));
        fails(
            "outputs = [\"summary\", \"tables\"]",
            "outputs[1]",
            "\"tables\"",
            "unknown output `tables` (allowed: summary, timeseries, final_polygons, \
             snapshots, plots)",
        );
        for top in ["outputs = [\"plots\"]", "outputs = []"] {
            fails(top, "outputs", "[", "must include \"summary\"");
        }
        fails(
            "outputs = [\"summary\", 3]",
            "outputs[1]",
            "3",
            "expected a string, found an integer",
        );
        fails(
            "outputs = \"summary\"",
            "outputs",
            "\"summary\"",
            "expected a list of names (from summary, timeseries, final_polygons, snapshots, \
             plots), found a string",
        );
    }

    #[test]
    fn save_at_key() {
        assert_eq!(settings("").save_at, None);
        assert_eq!(settings("save_at = 0.05").save_at, Some(vec![0.05]));
        assert_eq!(settings("save_at = 1").save_at, Some(vec![1.0]));
        assert_eq!(
            settings("save_at = [0.05, 0.01]").save_at,
            Some(vec![0.05, 0.01])
        );
        assert_eq!(
            settings("save_at = { from = 0.02, to = 0.06, step = 0.02 }").save_at,
            Some(vec![0.02, 0.04, 0.06])
        );
        assert_eq!(
            settings("save_at = { from = 0.01, count = 3 }").save_at,
            Some(vec![0.01, 1.01, 2.01])
        );
        fails(
            "save_at = [0.1, -1]",
            "save_at[1]",
            "-1",
            "must be finite and > 0, found -1.0",
        );
        fails(
            "save_at = 0",
            "save_at",
            "0",
            "must be finite and > 0, found 0.0",
        );
        fails(
            "save_at = nan",
            "save_at",
            "nan",
            "must be finite and > 0, found NaN",
        );
        fails(
            "save_at = { from = 0, count = 3 }",
            "save_at",
            "{",
            "range value must be finite and > 0, found 0.0",
        );
        fails(
            "save_at = \"soon\"",
            "save_at",
            "\"soon\"",
            "expected a number, found a string",
        );
        fails("save_at = []", "save_at", "[", "empty list");
        fails(
            "save_at = { from = 0.1, until = 1 }",
            "save_at.until",
            "until",
            "unknown range key `until`",
        );
    }

    fn times(top: &str) -> Vec<f64> {
        Sweep::parse(&with_top(top)).unwrap().output_times()
    }

    #[test]
    fn output_times_with_and_without_save_at() {
        // Neither: every t_end / 16.
        let t = times("");
        assert_eq!(t.len(), 16);
        assert_eq!(t[0], 0.1 / 16.0);
        assert_eq!(*t.last().unwrap(), 0.1);
        assert_eq!(settings("").output_every, Some(0.1 / 16.0));
        // output_every alone, as before.
        assert_eq!(times("output_every = 0.05"), vec![0.05, 0.1]);
        // save_at alone: its times (sorted, repeats and times after the end dropped) and
        // the end time, no default grid.
        assert_eq!(
            times("save_at = [0.05, 0.02, 0.5, 0.05, 0.1]"),
            vec![0.02, 0.05, 0.1]
        );
        assert_eq!(settings("save_at = 0.05").output_every, None);
        // Both: both grids.
        let s = "output_every = 0.05\nsave_at = [0.025, 0.05, 0.07]";
        assert_eq!(times(s), vec![0.025, 0.05, 0.07, 0.1]);
        assert_eq!(settings(s).output_every, Some(0.05));
        // Every family's end time counts, and so do save_at times up to the latest one.
        let text = "t_end = 0.1\nsave_at = [0.15, 0.3]\n[[curves]]\nshape = \"circle\"\n\
                    t_end = [0.1, 0.2]\n";
        let s = Sweep::parse(text).unwrap();
        assert_eq!(s.output_times(), vec![0.1, 0.15, 0.2]);
    }

    fn json_of(text: &str) -> serde_json::Value {
        Sweep::parse(text).unwrap().to_json()
    }

    #[test]
    fn record_keeps_ranges_as_written_not_expanded() {
        let text =
            "t_end = 0.1\n[[curves]]\nshape = \"star\"\nseed = { from = 0, count = 1000000 }\n";
        let sweep = Sweep::parse(text).unwrap();
        let record = sweep.record();
        let json = serde_json::to_string(&record).unwrap();
        assert!(json.len() < 2048, "{} bytes: {json}", json.len());
        assert_eq!(record.total_curves, 1_000_000);
        assert_eq!(record.curves[0].curves, 1_000_000);
        let j: serde_json::Value = serde_json::from_str(&json).unwrap();
        assert_eq!(j["total_curves"], 1_000_000);
        assert_eq!(
            j["curves"][0]["seed"],
            serde_json::json!({ "count": 1_000_000, "from": 0 })
        );
        // Defaults are filled in as their values.
        assert_eq!(j["curves"][0]["modes"], 4);
        assert_eq!(j["curves"][0]["amplitude"], 0.15);
        // The record reads back, and is the same for the same sweep.
        let back: SweepRecord = serde_json::from_str(&json).unwrap();
        assert_eq!(back, record);
        assert_eq!(Sweep::parse(text).unwrap().record(), record);
    }

    #[test]
    fn record_keeps_scalars_lists_and_every_range_form() {
        let text = "t_end = 0.1\n[[curves]]\nshape = \"flower\"\nnodes = [64]\n\
                    petals = { from = 3, to = 7 }\namplitude = { from = 0.0, to = 0.3, count = 4 }\n\
                    radius = 2\n[[curves]]\nshape = \"ellipse\"\nb = { from = 0.5, to = 2.0, step = 0.5 }\n\
                    a = [1, 2]\n";
        let j = json_of(text);
        let f = &j["curves"][0];
        assert_eq!(f["nodes"], serde_json::json!([64]));
        assert_eq!(f["petals"], serde_json::json!({ "from": 3, "to": 7 }));
        assert_eq!(
            f["amplitude"],
            serde_json::json!({ "count": 4, "from": 0.0, "to": 0.3 })
        );
        assert_eq!(f["radius"], 2.0);
        assert_eq!(f["curves"], 20);
        let e = &j["curves"][1];
        assert_eq!(
            e["b"],
            serde_json::json!({ "from": 0.5, "step": 0.5, "to": 2.0 })
        );
        assert_eq!(e["a"], serde_json::json!([1.0, 2.0]));
        assert_eq!(e["curves"], 8);
        assert_eq!(j["total_curves"], 28);
        let back: SweepRecord = serde_json::from_value(j).unwrap();
        assert_eq!(back, Sweep::parse(text).unwrap().record());
    }

    #[test]
    fn record_has_format_outputs_and_save_at_when_given() {
        let plain = json_of(&with_top(""));
        for k in ["format", "outputs", "save_at"] {
            assert!(plain.get(k).is_none(), "{k}: {plain}");
        }
        assert_eq!(plain["output_every"], 0.1 / 16.0);
        let text = with_top(
            "format = \"parquet\"\noutputs = [\"summary\", \"plots\"]\n\
             save_at = { from = 0.01, to = 0.03, count = 3 }",
        );
        let j = json_of(&text);
        assert_eq!(j["format"], "parquet");
        assert_eq!(j["outputs"], serde_json::json!(["summary", "plots"]));
        assert_eq!(
            j["save_at"],
            serde_json::json!({ "count": 3, "from": 0.01, "to": 0.03 })
        );
        assert!(j.get("output_every").is_none(), "{j}");
        let back: SweepRecord = serde_json::from_value(j).unwrap();
        assert_eq!(back, Sweep::parse(&text).unwrap().record());
        assert_eq!(back.outputs.names(), vec!["summary", "plots"]);
        let j = json_of(&with_top("save_at = [0.02, 0.01]\noutput_every = 0.05"));
        assert_eq!(j["save_at"], serde_json::json!([0.02, 0.01]));
        assert_eq!(j["output_every"], 0.05);
        assert_eq!(json_of(&with_top("save_at = 0.02"))["save_at"], 0.02);
    }

    #[test]
    fn records_written_before_still_read() {
        // The old form: swept keys as expanded lists, no format, outputs or save_at.
        let old = r#"{"backend": "cpu", "curves": [{"curves": 3, "name": "star",
            "shape": "star", "seed": [0, 1, 2], "modes": 4, "amplitude": 0.15,
            "nodes": 128}], "extinction_area_fraction": 0.001, "lambda": 1.0,
            "min_edge_fraction": 0.001, "output_every": 0.00625, "precision": "f64",
            "t_end": 0.1, "total_curves": 3}"#;
        let r: SweepRecord = serde_json::from_str(old).unwrap();
        assert_eq!(
            r.curves[0].params["seed"],
            Values::Many(vec![Value::Int(0), Value::Int(1), Value::Int(2)])
        );
        assert_eq!(r.format, None);
        assert!(r.outputs.is_all());
        assert_eq!(r.save_at, None);
        assert_eq!(r.output_every, Some(0.00625));
        let again: serde_json::Value = serde_json::to_value(&r).unwrap();
        let old: serde_json::Value = serde_json::from_str(old).unwrap();
        assert_eq!(again, old);
    }

    /// A sweep of one circle family with `keys` (one per line), and where it fails.
    fn family_with(keys: &str) -> String {
        format!("t_end = 0.1\n[[curves]]\nshape = \"circle\"\n{keys}\n")
    }

    /// `keys` fail at `key`, on line `line` (of the family text) at the column of `at`.
    #[track_caller]
    fn family_fails(keys: &str, key: &str, line: usize, at: &str, message: &str) {
        let text = family_with(keys);
        let e = Sweep::parse(&text).unwrap_err();
        let shown = e.to_string();
        assert_eq!(e.key, key, "{shown}");
        assert_eq!(e.line, line, "{shown}");
        let line_text = text.lines().nth(line - 1).unwrap();
        assert_eq!(e.column, line_text.find(at).unwrap() + 1, "{shown}");
        assert!(e.message.contains(message), "{shown}");
    }

    #[test]
    fn flow_key_parses_sweeps_and_expands() {
        let s = Sweep::parse(&family_with(
            "flow = [\"mcf\", \"area_preserving\", \"curve_diffusion\"]\nnodes = [16, 32]",
        ))
        .unwrap();
        assert!(s.sets_flow());
        assert!(s.record().sets_flow());
        let flows: Vec<Flow> = s.expand().iter().map(|c| c.flow).collect();
        assert_eq!(
            flows,
            [
                Flow::Mcf,
                Flow::Mcf,
                Flow::AreaPreserving,
                Flow::AreaPreserving,
                Flow::CurveDiffusion,
                Flow::CurveDiffusion
            ]
        );
        let s = Sweep::parse(&family_with(
            "flow = \"forced\"\nforcing = { from = 0.5, to = 1.5, step = 0.5 }",
        ))
        .unwrap();
        let flows: Vec<Flow> = s.expand().iter().map(|c| c.flow).collect();
        assert_eq!(
            flows,
            [0.5, 1.0, 1.5].map(|forcing| Flow::Forced { forcing })
        );
        // The keys are kept as written in the manifest's record.
        let j = s.to_json();
        assert_eq!(j["curves"][0]["flow"], "forced");
        assert_eq!(
            j["curves"][0]["forcing"],
            serde_json::json!({ "from": 0.5, "step": 0.5, "to": 1.5 })
        );
    }

    #[test]
    fn a_sweep_without_flow_is_mean_curvature_flow_and_records_no_flow() {
        let s = Sweep::default_sweep();
        assert!(!s.sets_flow());
        assert!(!s.record().sets_flow());
        assert!(s.expand().iter().all(|c| c.flow == Flow::Mcf));
        let j = serde_json::to_string(&s.record()).unwrap();
        assert!(!j.contains("\"flow\"") && !j.contains("\"forcing\""), "{j}");
        // `flow = "mcf"` written is still a flow sweep (its tables have the flow columns).
        let s = Sweep::parse(&family_with("flow = \"mcf\"")).unwrap();
        assert!(s.sets_flow());
        assert!(s.expand().iter().all(|c| c.flow == Flow::Mcf));
    }

    #[test]
    fn flow_and_forcing_errors_name_the_key_line_and_column() {
        family_fails(
            "flow = \"willmore\"",
            "curves[0].flow",
            4,
            "\"willmore\"",
            "unknown flow `willmore` (expected one of mcf, forced, area_preserving, \
             curve_diffusion)",
        );
        family_fails(
            "flow = [\"mcf\", \"Mcf\"]",
            "curves[0].flow[1]",
            4,
            "\"Mcf\"",
            "unknown flow `Mcf`",
        );
        family_fails(
            "flow = \"forced\"",
            "curves[0].flow",
            4,
            "\"forced\"",
            "flow = \"forced\" needs the key `forcing`",
        );
        family_fails(
            "forcing = 2.0",
            "curves[0].forcing",
            4,
            "2.0",
            "`forcing` applies only to flow = \"forced\", not to flow = \"mcf\"",
        );
        family_fails(
            "flow = [\"forced\", \"area_preserving\"]\nforcing = 1.0",
            "curves[0].forcing",
            5,
            "1.0",
            "not to flow = \"area_preserving\"",
        );
        family_fails(
            "flow = \"forced\"\nforcing = nan",
            "curves[0].forcing",
            5,
            "nan",
            "finite",
        );
        family_fails("flow = 3", "curves[0].flow", 4, "3", "expected a string");
        family_fails(
            "flow = { from = 1, to = 2 }",
            "curves[0].flow",
            4,
            "{",
            "a range needs a numeric key",
        );
        // Hostile names come back escaped and cut short.
        let long = format!("flow = \"{}\\n\"", "x".repeat(500));
        let e = Sweep::parse(&family_with(&long)).unwrap_err();
        assert!(e.message.len() < 200, "{}", e.message);
        assert!(!e.message.contains('\n'), "{}", e.message);
        // The top level has no `flow`: it is a key of a family.
        let e = Sweep::parse("t_end = 0.1\nflow = \"mcf\"\n[[curves]]\nshape = \"circle\"\n")
            .unwrap_err();
        assert_eq!(e.key, "flow");
    }
}
