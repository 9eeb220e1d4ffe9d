//! SVG pictures of an ensemble run, drawn with plotters' SVG backend from a bounded
//! [`Sample`] of the rows of its tables (fed by the writer as it writes them, and by a
//! merge as it merges them, so a single run and a merge of shards draw the same pictures):
//!
//! - `plots/snapshots.svg`: a few curves chosen across the sweep, at every output time;
//! - `plots/area.svg`: `A(t) - A(0)` of every curve against the exact law `-2 pi t`;
//! - `plots/area_law_error.svg`: `A(t) - (A(0) - 2 pi t)` by node count, raw and times
//!   `J^2` (the curves collapse where the error is `O(h^2)`);
//! - `plots/mesh_ratio.svg`: the mesh ratio `max |h_j| / min |h_j|` over time.
//!
//! The module only reads table rows and draws SVGs; it never changes a number. With more
//! than [`MAX_DRAWN`] curves in the sweep, every k-th curve by `curve_id` is kept (and the
//! snapshot curves), so memory stays bounded whatever the number of curves.
//!
//! Plots never fail on data (issue #13): every axis range comes from finite values only
//! and passes `axis` (padded when degenerate, refused when too large, so that plotters
//! is never asked for ticks over a range where its tick search does not end); a curve
//! that cannot be placed is left out with a note in the title; and every text goes
//! through `svg_text`, so that any name or path keeps the SVG well-formed XML.

use std::collections::{BTreeMap, BTreeSet};
use std::f64::consts::PI;
use std::ops::Range;

use plotters::prelude::*;

use crate::run::columns::{Cell, Columns, cell_text};

/// Colours of families (matplotlib's tab10, which reads well on white and in print).
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

fn palette(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// The viridis colour map at `x` in [0, 1] (piecewise linear through 6 of its colours).
fn viridis(x: f64) -> RGBColor {
    const STOPS: [(f64, f64, f64); 6] = [
        (68.0, 1.0, 84.0),
        (65.0, 68.0, 135.0),
        (42.0, 120.0, 142.0),
        (34.0, 168.0, 132.0),
        (122.0, 209.0, 81.0),
        (253.0, 231.0, 37.0),
    ];
    let x = if x.is_finite() {
        x.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let s = x * (STOPS.len() - 1) as f64;
    let i = (s.floor() as usize).min(STOPS.len() - 2);
    let f = s - i as f64;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    let mix = |p: f64, q: f64| (p + (q - p) * f).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// What the plots need of one curve.
#[derive(Debug)]
struct Curve {
    family: usize,
    family_name: String,
    nodes: usize,
    label: String,
    extinct: bool,
    area0: f64,
    /// Follows mean curvature flow (its summary row has no `flow`, or `mcf`): only such
    /// curves have the area law `A(0) - 2 pi t`.
    mcf: bool,
    /// `(t, area, mesh_ratio)` at the output times.
    series: Vec<(f64, f64, f64)>,
    snapshots: Vec<(f64, Vec<(f64, f64)>)>,
}

/// A number from a CSV field with at most 4 significant digits (for labels only).
fn short_num(s: &str) -> String {
    match s.parse::<f64>() {
        Ok(x) if x.fract() != 0.0 || x.abs() >= 1e15 => num_label(x),
        _ => s.to_string(),
    }
}

/// `x` with at most 4 significant digits, in exponent form when it is very small or very
/// large (Rust's `{}` writes 1e300 as 301 digits).
fn num_label(x: f64) -> String {
    let v = sig(x, 4);
    if v == 0.0 || (1e-4..1e6).contains(&v.abs()) {
        trim(&format!("{:.4}", v))
            .parse::<f64>()
            .map_or_else(|_| format!("{v}"), |w| format!("{}", sig(w, 4)))
    } else {
        exponent_label(x, 4)
    }
}

/// `x` in exponent form with at most `digits` significant digits, trailing zeros dropped
/// (`1e308`, `1.235e-7`; rounding through `sig` would write 1e308 as 1.0000000000000004e308).
fn exponent_label(x: f64, digits: usize) -> String {
    let s = format!("{x:.*e}", digits.saturating_sub(1));
    match s.split_once('e') {
        Some((m, e)) => format!("{}e{e}", trim(m)),
        None => s,
    }
}

/// `x` rounded to `n` significant digits (`x` itself where that cannot be represented).
fn sig(x: f64, n: i32) -> f64 {
    if x == 0.0 || !x.is_finite() {
        return x;
    }
    let e = 10f64.powi(n - 1 - x.abs().log10().floor() as i32);
    let r = (x * e).round() / e;
    if r.is_finite() && e.is_finite() && e != 0.0 {
        r
    } else {
        x
    }
}

/// Drops trailing zeros of a fixed-point number (and the sign of a zero).
fn trim(s: &str) -> String {
    let t = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.')
    } else {
        s
    };
    if t == "-0" { "0".into() } else { t.to_string() }
}

/// Axis tick labels for `r`: enough digits to tell ticks about a tenth of the range
/// apart, in exponent form for very small or very large values.
fn ticks(r: &Range<f64>) -> impl Fn(&f64) -> String + use<> {
    let mag = r.start.abs().max(r.end.abs());
    let step = ((r.end - r.start) / 10.0).log10().floor();
    move |x: &f64| {
        if *x == 0.0 {
            "0".into()
        } else if (1e-3..1e6).contains(&mag) {
            let d = (-step).clamp(0.0, 12.0) as usize;
            trim(&format!("{x:.d$}"))
        } else {
            let d = (mag.log10().floor() - step).clamp(0.0, 15.0) as usize;
            format!("{x:.d$e}")
        }
    }
}

/// Longest user-given text (a family name, a file path) shown in a plot, in characters.
const LABEL_CHARS: usize = 80;

/// Longest title, caption, legend entry or note, in characters.
const TITLE_CHARS: usize = 200;

/// Whether `c` is shown as itself in a plot's text. XML 1.0 forbids, even escaped, the
/// C0 controls but tab and line breaks, U+FFFE and U+FFFF (a `&str` holds no surrogates);
/// the line breaks and tab themselves, the C1 controls, the noncharacters U+FDD0..U+FDEF
/// and the line/paragraph separators are shown visibly too (a label is one line), and so
/// are the bidirectional controls, which would otherwise reorder the text around them.
fn shown_as_is(c: char) -> bool {
    !matches!(c,
        '\u{0}'..='\u{1f}'
        | '\u{7f}'..='\u{9f}'
        | '\u{61c}'
        | '\u{200e}'
        | '\u{200f}'
        | '\u{2028}'..='\u{202e}'
        | '\u{2066}'..='\u{2069}'
        | '\u{fdd0}'..='\u{fdef}'
        | '\u{fffe}'
        | '\u{ffff}')
}

/// `s` made safe to show as SVG text, at most `max` characters (more ends in an
/// ellipsis): every character that [`shown_as_is`] refuses is written as its Rust escape
/// (`\n`, `\u{1b}`, `\u{0}`, `\u{202e}`), which XML allows and a reader can still see.
///
/// `<`, `&`, `>`, `"` and `'` are left alone: plotters' SVG backend escapes them itself, in
/// text and in attributes (plotters-svg 0.3.7, `SVGBackend::escape_and_push`), and escaping
/// them here as well would show `&amp;lt;` in the picture.
fn svg_text(s: &str, max: usize) -> String {
    let max = max.max(1);
    let mut out = String::new();
    // Characters in `out`, and the length of `out` where its first `max - 1` end.
    let (mut n, mut cut) = (0, 0);
    for c in s.chars() {
        let piece: String = if shown_as_is(c) {
            c.into()
        } else {
            c.escape_default().collect()
        };
        let k = piece.chars().count();
        if n + k > max {
            out.truncate(cut);
            out.push('…');
            return out;
        }
        if n + k < max {
            cut = out.len() + piece.len();
        }
        out.push_str(&piece);
        n += k;
    }
    out
}

/// A cell as plain text: text cells as they are (not quoted the way CSV writes them),
/// numbers as the CSV writes them.
fn plain(cell: Cell<'_>) -> String {
    match cell {
        Cell::Text(s) => s.to_string(),
        other => cell_text(other),
    }
}

/// The finite extent of some values (NaN and infinities are skipped).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Extent {
    lo: f64,
    hi: f64,
}

impl Extent {
    const NONE: Extent = Extent {
        lo: f64::INFINITY,
        hi: f64::NEG_INFINITY,
    };

    fn of(values: impl IntoIterator<Item = f64>) -> Extent {
        let mut e = Extent::NONE;
        for v in values {
            e.add(v);
        }
        e
    }

    fn add(&mut self, v: f64) {
        if v.is_finite() {
            self.lo = self.lo.min(v);
            self.hi = self.hi.max(v);
        }
    }

    fn union(self, o: Extent) -> Extent {
        Extent {
            lo: self.lo.min(o.lo),
            hi: self.hi.max(o.hi),
        }
    }

    fn is_empty(self) -> bool {
        self.lo > self.hi
    }

    fn magnitude(self) -> f64 {
        self.lo.abs().max(self.hi.abs())
    }
}

/// Largest |value| a plot places. Beyond it the width of a range, its padding or plotters'
/// tick arithmetic (which starts from a power of ten above the width and multiplies it by
/// 10) can overflow, and with an infinite step plotters 0.3.7's tick search
/// (`compute_f64_key_points`, or the log-scale one with an infinite end) never ends: the
/// hang of a radius 1e308 circle.
const MAX_COORD: f64 = 1e300;

/// Smallest width of a range relative to its magnitude. Plotters divides its tick step by
/// 10 until enough ticks fit, which never happens once the step is below the spacing of
/// the values themselves (near 1e20 a width of one ulp loops until the step underflows to
/// 0, then on NaN); at 1e-6 the step stays more than 5 orders of magnitude above an ulp
/// even with 10^4 ticks asked for.
const MIN_REL_WIDTH: f64 = 1e-6;

/// Smallest absolute width: differences of values this close to the subnormals lose
/// precision, so a narrower range is widened around its centre.
const MIN_WIDTH: f64 = 1e-290;

/// Writes a magnitude for a note.
fn magnitude_label(m: f64) -> String {
    exponent_label(m, 2)
}

/// The range plotters draws an axis over for values of extent `e`: padded by `pad.0` and
/// `pad.1` of its width below and above, widened around its centre to at least
/// [`MIN_REL_WIDTH`] of its magnitude (a single point, a constant series, values 1e-300
/// apart), or refused with the reason when there are no finite values or they reach
/// beyond [`MAX_COORD`] (`what` names them in that reason).
fn axis(e: Extent, pad: (f64, f64), what: &str) -> Result<Range<f64>, String> {
    if e.is_empty() {
        return Err(format!("no finite {what}"));
    }
    let mag = e.magnitude();
    if mag > MAX_COORD {
        return Err(format!(
            "too large to plot (|{what}| up to {})",
            magnitude_label(mag)
        ));
    }
    let (mut lo, mut hi) = (e.lo, e.hi);
    let min = (mag * MIN_REL_WIDTH).max(MIN_WIDTH);
    if hi - lo < min {
        let c = 0.5 * lo + 0.5 * hi;
        (lo, hi) = (c - 0.5 * min, c + 0.5 * min);
    }
    let w = hi - lo;
    drawable(lo - pad.0 * w..hi + pad.1 * w)
}

/// `r` if plotters can draw a linear axis over it without overflow or an endless tick
/// search: finite ends within a few [`MAX_COORD`] and a width of at least about
/// [`MIN_REL_WIDTH`] of its magnitude and [`MIN_WIDTH`]. Every linear axis of every plot
/// passes here on its way to `build_cartesian_2d`.
fn drawable(r: Range<f64>) -> Result<Range<f64>, String> {
    let mag = r.start.abs().max(r.end.abs());
    let w = r.end - r.start;
    if r.start.is_finite()
        && r.end.is_finite()
        && mag <= 16.0 * MAX_COORD
        && w.is_finite()
        && w >= 0.5 * (mag * MIN_REL_WIDTH).max(MIN_WIDTH)
    {
        Ok(r)
    } else {
        Err(format!("no axis can be drawn over {r:?}"))
    }
}

/// Largest ratio of the ends of a log-scale axis: plotters 0.3.7 counts its decades as
/// `ln(end / start)`, and with `end / start` infinite (1 over a subnormal) that count
/// saturates to `usize::MAX` and its tick loop runs for as long.
const MAX_DECADES: f64 = 1e300;

/// `r` if plotters can draw a log-scale axis over it: positive finite ends within a few
/// [`MAX_COORD`], the end above the start (with an infinite end its tick loop never ends)
/// by a ratio of at most [`MAX_DECADES`].
fn drawable_log(r: Range<f64>) -> Result<Range<f64>, String> {
    if r.start > 0.0
        && r.end.is_finite()
        && r.end <= 16.0 * MAX_COORD
        && r.end > r.start * 1.01
        && r.end / r.start <= MAX_DECADES
    {
        Ok(r)
    } else {
        Err(format!("no log axis can be drawn over {r:?}"))
    }
}

fn finite(p: (f64, f64)) -> bool {
    p.0.is_finite() && p.1.is_finite()
}

/// A `timeseries` row as the plots keep it: `(t, area, mesh_ratio)`.
type Row = (f64, f64, f64);

/// The curves of `ran` that a plot of `point(curve, row)` can place (those with a finite
/// point and every finite point within [`MAX_COORD`]), and a note on the others.
fn fit<'c>(
    ran: &[&'c Curve],
    point: impl Fn(&Curve, &Row) -> (f64, f64),
) -> (Vec<&'c Curve>, String) {
    let (mut kept, mut none, mut large, mut largest) = (Vec::new(), 0, 0, 0.0f64);
    for &c in ran {
        let (x, y) = extents(&[c], &point);
        if x.is_empty() {
            none += 1;
            continue;
        }
        let m = x.magnitude().max(y.magnitude());
        if m > MAX_COORD {
            large += 1;
            largest = largest.max(m);
            continue;
        }
        kept.push(c);
    }
    let curves = |n: usize| if n == 1 { "curve" } else { "curves" };
    let mut notes = Vec::new();
    if large > 0 {
        notes.push(format!(
            "{large} {} left out: values too large to plot (up to {})",
            curves(large),
            magnitude_label(largest)
        ));
    }
    if none > 0 {
        notes.push(format!(
            "{none} {} left out: no finite values",
            curves(none)
        ));
    }
    (kept, notes.join("; "))
}

/// The extents of the finite points `point(curve, row)` of `curves`, in x and in y.
fn extents(curves: &[&Curve], point: impl Fn(&Curve, &Row) -> (f64, f64)) -> (Extent, Extent) {
    let (mut x, mut y) = (Extent::NONE, Extent::NONE);
    for c in curves {
        for s in &c.series {
            let p = point(c, s);
            if finite(p) {
                x.add(p.0);
                y.add(p.1);
            }
        }
    }
    (x, y)
}

/// `a` and `b` joined by "; ", either of them possibly empty.
fn join(a: &str, b: &str) -> String {
    match (a.is_empty(), b.is_empty()) {
        (true, _) => b.to_string(),
        (_, true) => a.to_string(),
        _ => format!("{a}; {b}"),
    }
}

/// Line opacity for a family of `n` curves: many curves get fainter lines so that the
/// density shows.
fn alpha(n: usize) -> f64 {
    (40.0 / n.max(1) as f64).clamp(0.15, 0.6)
}

type PlotResult<T> = Result<T, Box<dyn std::error::Error>>;

/// Draws one plot into an SVG string.
type Draw = fn(&Sample, &mut String) -> PlotResult<()>;

/// Shape parameters shown in a curve's label: (short name, column of `summary`); an
/// empty short name shows the bare value.
const LABEL_PARAMS: [(&str, &str); 10] = [
    ("R", "radius"),
    ("a", "a"),
    ("b", "b"),
    ("k", "petals"),
    ("A", "amplitude"),
    ("seed", "seed"),
    ("modes", "modes"),
    ("", "path"),
    ("", "flow"),
    ("F", "forcing"),
];

/// At most about this many curves are drawn per plot (an SVG of millions of lines helps
/// nobody).
pub const MAX_DRAWN: usize = 3000;

/// The curves the plots draw, gathered from table rows in `curve_id` order: every k-th
/// curve of the sweep (k = 1 up to [`MAX_DRAWN`] curves) and the snapshot curves.
#[derive(Debug)]
pub struct Sample {
    stride: usize,
    curves: BTreeMap<usize, Curve>,
    /// Curves seen in `snapshots` (fed before `summary` for the same curves).
    snapshot_ids: BTreeSet<usize>,
    /// Curves with at least one finite `timeseries` row, and with at least two.
    ran: usize,
    ran_twice: usize,
    /// Curves with `timeseries` rows, none of them finite (a curve that failed at once).
    ran_not_finite: usize,
    /// The curve of the last `timeseries` row fed and its finite rows so far.
    series_run: Option<(usize, usize)>,
}

impl Sample {
    /// An empty sample for a sweep of `sweep_curves` curves.
    pub fn new(sweep_curves: usize) -> Sample {
        Sample {
            stride: sweep_curves.div_ceil(MAX_DRAWN).max(1),
            curves: BTreeMap::new(),
            snapshot_ids: BTreeSet::new(),
            ran: 0,
            ran_twice: 0,
            ran_not_finite: 0,
            series_run: None,
        }
    }

    fn keeps(&self, id: usize) -> bool {
        id.is_multiple_of(self.stride) || self.snapshot_ids.contains(&id)
    }

    /// Takes what the plots need from a block of rows of `summary`, `timeseries` or
    /// `snapshots` (other tables are ignored). Blocks of one table come in `curve_id`
    /// order; the snapshots of a curve come before its summary row.
    pub fn feed(&mut self, block: &Columns) {
        match block.schema.name {
            "summary" => self.feed_summary(block),
            "timeseries" => self.feed_series(block),
            "snapshots" => self.feed_snapshots(block),
            _ => {}
        }
    }

    fn feed_summary(&mut self, b: &Columns) {
        // User-given text (a family name, a path) is made safe and short here, once.
        let text = |k: &str, r: usize| svg_text(&plain(b.get(k, r)), LABEL_CHARS);
        let float = |k: &str, r: usize| match b.get(k, r) {
            Cell::F64(x) => x,
            _ => f64::NAN,
        };
        for r in 0..b.len() {
            let id = b.curve_id(r) as usize;
            if !self.keeps(id) {
                continue;
            }
            let (nodes, status) = (text("nodes", r), text("status", r));
            let mut label = format!("#{id} {}", text("shape", r));
            for (short, k) in LABEL_PARAMS {
                let v = text(k, r);
                if v.is_empty() {
                    continue;
                }
                if short.is_empty() {
                    label.push_str(&format!(" {v}"));
                } else {
                    label.push_str(&format!(" {short}={}", short_num(&v)));
                }
            }
            label.push_str(&format!(" J={nodes} · {status}"));
            let label = svg_text(&label, TITLE_CHARS);
            let c = self.curves.entry(id).or_insert_with(|| Curve {
                family: 0,
                family_name: String::new(),
                nodes: 0,
                label: String::new(),
                extinct: false,
                area0: f64::NAN,
                mcf: true,
                series: Vec::new(),
                snapshots: Vec::new(),
            });
            c.family = match b.get("family", r) {
                Cell::U64(f) => f as usize,
                _ => 0,
            };
            c.family_name = text("name", r);
            c.nodes = nodes.parse().unwrap_or(0);
            c.label = label;
            c.extinct = status == "extinct";
            c.area0 = float("area0", r);
            c.mcf = !matches!(b.get("flow", r), Cell::Text(f) if f != "mcf");
        }
    }

    fn end_series_run(&mut self) {
        if let Some((_, n)) = self.series_run.take() {
            self.ran_not_finite += usize::from(n == 0);
            self.ran += usize::from(n >= 1);
            self.ran_twice += usize::from(n >= 2);
        }
    }

    fn feed_series(&mut self, b: &Columns) {
        let f = |k: &str, r: usize| match b.get(k, r) {
            Cell::F64(x) => x,
            _ => f64::NAN,
        };
        for r in 0..b.len() {
            let id = b.curve_id(r) as usize;
            if self.series_run.is_some_and(|(i, _)| i != id) {
                self.end_series_run();
            }
            let run = self.series_run.get_or_insert((id, 0));
            // A failed curve may end in NaN or infinity: such rows are not drawn.
            let row = (f("t", r), f("area", r), f("mesh_ratio", r));
            if !(row.0.is_finite() && row.1.is_finite() && row.2.is_finite()) {
                continue;
            }
            run.1 += 1;
            if let Some(c) = self.curves.get_mut(&id) {
                c.series.push(row);
            }
        }
    }

    fn feed_snapshots(&mut self, b: &Columns) {
        let f = |k: &str, r: usize| match b.get(k, r) {
            Cell::F64(x) => x,
            _ => f64::NAN,
        };
        for r in 0..b.len() {
            let id = b.curve_id(r) as usize;
            self.snapshot_ids.insert(id);
            let c = self.curves.entry(id).or_insert_with(|| Curve {
                family: 0,
                family_name: String::new(),
                nodes: 0,
                label: format!("#{id}"),
                extinct: false,
                area0: f64::NAN,
                mcf: true,
                series: Vec::new(),
                snapshots: Vec::new(),
            });
            let (t, p) = (f("t", r), (f("x", r), f("y", r)));
            let first_node = b.get("node", r) == Cell::U64(0);
            match c.snapshots.last_mut() {
                Some((t0, pts)) if *t0 == t && !first_node => pts.push(p),
                _ => c.snapshots.push((t, vec![p])),
            }
        }
    }

    /// The curves to draw among `all` (those kept), with a note for the title when only
    /// every k-th of `total` curves is drawn.
    fn thin<'a>(&self, all: Vec<&'a Curve>, total: usize) -> (Vec<&'a Curve>, String) {
        let note = if self.stride > 1 {
            format!(" (1 in {} of {total} drawn)", self.stride)
        } else {
            String::new()
        };
        (all, note)
    }

    /// Every plot as (file name under the output directory, SVG text).
    pub fn draw(mut self) -> Result<Vec<(&'static str, String)>, String> {
        self.end_series_run();
        let plots: [(&str, Draw); 4] = [
            ("plots/snapshots.svg", snapshots),
            ("plots/area.svg", area),
            ("plots/area_law_error.svg", area_law_error),
            ("plots/mesh_ratio.svg", mesh_ratio),
        ];
        let mut out = Vec::new();
        for (name, draw) in plots {
            let mut svg = String::new();
            draw(&self, &mut svg).map_err(|e| format!("{name}: cannot draw: {e}"))?;
            out.push((name, svg));
        }
        Ok(out)
    }
}

/// The part of the exact law `A - A(0) = -2 pi t`, `0 <= t <= t1`, inside the axes
/// `x` by `y` (none: an empty segment): plotters maps points outside its axes to pixels
/// beyond them, which overflow `i32` for a line that runs far out.
fn exact_law_segment(
    x: &std::ops::Range<f64>,
    y: &std::ops::Range<f64>,
    t1: f64,
) -> Vec<(f64, f64)> {
    let law = |t: f64| -2.0 * PI * t;
    let lo = x.start.max(0.0).max(-y.end / (2.0 * PI));
    let hi = x.end.min(t1).min(-y.start / (2.0 * PI));
    if lo < hi && [lo, hi, law(lo), law(hi)].iter().all(|v| v.is_finite()) {
        vec![(lo, law(lo)), (hi, law(hi))]
    } else {
        Vec::new()
    }
}

fn t_max(curves: &BTreeMap<usize, Curve>) -> f64 {
    curves
        .values()
        .flat_map(|c| c.series.iter().map(|s| s.0))
        .filter(|t| t.is_finite())
        .fold(0.0, f64::max)
        .max(1e-12)
}

/// Families in order with their names, for legends.
fn families(curves: &BTreeMap<usize, Curve>) -> BTreeMap<usize, String> {
    let mut f = BTreeMap::new();
    for c in curves.values() {
        f.entry(c.family).or_insert_with(|| c.family_name.clone());
    }
    f
}

/// A plot that says, instead of drawing, why it has nothing to draw.
fn empty_note(svg: &mut String, title: &str, why: &str) -> PlotResult<()> {
    let root = SVGBackend::with_string(svg, (900, 200)).into_drawing_area();
    root.fill(&WHITE)?;
    root.draw_text(
        &svg_text(&format!("{title}: {why}"), TITLE_CHARS),
        &("sans-serif", 18).into_text_style(&root),
        (20, 90),
    )?;
    root.present()?;
    Ok(())
}

/// Why a plot of the `ran` curves that ran (with `note` on those left out) has nothing
/// to draw.
fn nothing_drawn(sample: &Sample, ran: usize, note: &str) -> String {
    let n = sample.ran_not_finite;
    if ran > 0 && !note.is_empty() {
        format!("nothing to draw ({note})")
    } else if n > 0 {
        let curves = if n == 1 { "curve" } else { "curves" };
        format!("no data ({n} {curves} ran, with no finite area, time or mesh ratio)")
    } else {
        "no data (no curve ran)".into()
    }
}

/// `note` in parentheses after a title, or nothing.
fn aside(note: &str) -> String {
    if note.is_empty() {
        String::new()
    } else {
        format!(" ({note})")
    }
}

fn snapshots(sample: &Sample, svg: &mut String) -> PlotResult<()> {
    let curves = &sample.curves;
    let chosen: Vec<&Curve> = curves
        .values()
        .filter(|c| !c.snapshots.is_empty())
        .collect();
    if chosen.is_empty() {
        return empty_note(svg, "Snapshots", "no data (no curve ran)");
    }
    let cols = chosen.len().min(4);
    let rows = chosen.len().div_ceil(cols);
    // The latest time drawn (a curve that failed at once has snapshots but no series).
    let t_end = t_max(curves).max(
        chosen
            .iter()
            .flat_map(|c| c.snapshots.iter().map(|s| s.0))
            .filter(|t| t.is_finite())
            .fold(0.0, f64::max),
    );
    let root = SVGBackend::with_string(svg, (330 * cols as u32, 340 * rows as u32 + 50))
        .into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(
        &svg_text(
            &format!(
                "Curves at the output times: colour = time, from t = 0 (dark blue, thick) to \
                 t = {} (yellow)",
                num_label(t_end)
            ),
            TITLE_CHARS,
        ),
        ("sans-serif", 18),
    )?;
    for (panel, c) in root.split_evenly((rows, cols)).iter().zip(&chosen) {
        let pts = || c.snapshots.iter().flat_map(|s| s.1.iter());
        let (ex, ey) = (
            Extent::of(pts().map(|p| p.0)),
            Extent::of(pts().map(|p| p.1)),
        );
        // Equal scales on both axes: a square box around the curves, 5% margin.
        let square = axis(ex, (0.025, 0.025), "x").and_then(|rx| {
            let ry = axis(ey, (0.025, 0.025), "y")?;
            let half = 0.5 * (rx.end - rx.start).max(ry.end - ry.start);
            let (cx, cy) = (0.5 * rx.start + 0.5 * rx.end, 0.5 * ry.start + 0.5 * ry.end);
            Ok((
                drawable(cx - half..cx + half)?,
                drawable(cy - half..cy + half)?,
            ))
        });
        let (rx, ry) = match square {
            Ok(r) => r,
            // No finite point at all: nothing to place, as before (an empty panel).
            Err(_) if ex.is_empty() || ey.is_empty() => continue,
            Err(why) => {
                panel.draw_text(
                    &svg_text(&c.label, TITLE_CHARS),
                    &("sans-serif", 12).into_text_style(panel),
                    (10, 20),
                )?;
                panel.draw_text(
                    &svg_text(&format!("coordinates {why}"), TITLE_CHARS),
                    &("sans-serif", 12).into_text_style(panel),
                    (10, 160),
                )?;
                continue;
            }
        };
        let mut chart = ChartBuilder::on(panel)
            .caption(svg_text(&c.label, TITLE_CHARS), ("sans-serif", 12))
            .margin(6)
            .x_label_area_size(22)
            .y_label_area_size(40)
            .build_cartesian_2d(rx.clone(), ry.clone())?;
        chart
            .configure_mesh()
            .light_line_style(WHITE.mix(0.0))
            .x_labels(5)
            .y_labels(5)
            .x_label_formatter(&ticks(&rx))
            .y_label_formatter(&ticks(&ry))
            .label_style(("sans-serif", 10))
            .draw()?;
        for (t, p) in &c.snapshots {
            if p.iter().any(|q| !finite(*q)) {
                continue;
            }
            let closed = p.iter().chain(p.first()).copied();
            let width = if *t == 0.0 { 2 } else { 1 };
            chart.draw_series(LineSeries::new(
                closed,
                viridis(t / t_end).stroke_width(width),
            ))?;
        }
    }
    root.present()?;
    Ok(())
}

/// The legend box, at `position`.
fn legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<'a, DB, impl CoordTranslate>,
    position: SeriesLabelPosition,
) -> PlotResult<()>
where
    DB::ErrorType: 'static,
{
    chart
        .configure_series_labels()
        .position(position)
        .border_style(BLACK.mix(0.4))
        .background_style(WHITE.mix(0.85))
        .label_font(("sans-serif", 13))
        .draw()?;
    Ok(())
}

/// Curves drawn in one colour under one legend entry.
struct Group<'c> {
    colour: RGBColor,
    label: String,
    curves: Vec<&'c Curve>,
}

/// The curves of `ran` grouped by family (in family order), labelled by `label(name, n)`;
/// families with no curve in `ran` are left out.
fn by_family<'c>(
    curves: &BTreeMap<usize, Curve>,
    ran: &[&'c Curve],
    label: impl Fn(&str, usize) -> String,
) -> Vec<Group<'c>> {
    families(curves)
        .into_iter()
        .map(|(f, name)| {
            let members: Vec<&Curve> = ran.iter().copied().filter(|c| c.family == f).collect();
            Group {
                colour: palette(f),
                label: svg_text(&label(&name, members.len()), TITLE_CHARS),
                curves: members,
            }
        })
        .filter(|g| !g.curves.is_empty())
        .collect()
}

/// One line per curve through its finite points `point(curve, (t, area, mesh_ratio))`,
/// fainter the more curves a group has; each group labelled once in the legend.
fn draw_groups<'a, DB, CT>(
    chart: &mut ChartContext<'a, DB, CT>,
    groups: &[Group<'_>],
    point: impl Fn(&Curve, &Row) -> (f64, f64),
) -> PlotResult<()>
where
    DB: DrawingBackend + 'a,
    DB::ErrorType: 'static,
    CT: CoordTranslate<From = (f64, f64)>,
{
    for g in groups {
        let a = alpha(g.curves.len());
        for (i, c) in g.curves.iter().enumerate() {
            let s = chart.draw_series(LineSeries::new(
                c.series.iter().map(|s| point(c, s)).filter(|p| finite(*p)),
                g.colour.mix(a).stroke_width(1),
            ))?;
            if i == 0 {
                let col = g.colour;
                s.label(svg_text(&g.label, TITLE_CHARS))
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(3))
                    });
            }
        }
    }
    Ok(())
}

fn area(sample: &Sample, svg: &mut String) -> PlotResult<()> {
    let curves = &sample.curves;
    let (ran, thinned) = sample.thin(
        curves.values().filter(|c| !c.series.is_empty()).collect(),
        sample.ran,
    );
    // Both panels draw the same curves: those that fit in both.
    let (left, note_a) = fit(&ran, |_, s| (s.0, s.1));
    let (kept, note_b) = fit(&left, |c, s| (s.0, s.1 - c.area0));
    let note = join(&note_a, &note_b);
    if kept.is_empty() {
        return empty_note(svg, "Area", &nothing_drawn(sample, ran.len(), &note));
    }
    let (t, a) = extents(&kept, |_, s| (s.0, s.1));
    let t1 = t.hi.max(1e-12);
    // Only values `fit` checked reach an axis (not `A(0)` itself, nor the exact law
    // where `2 pi t` would pass MAX_COORD), so that `axis` cannot refuse them.
    let a = a.union(Extent::of([0.0]));
    let (_, da) = extents(&kept, |c, s| (s.0, s.1 - c.area0));
    let law = -2.0 * PI * t1;
    let da = da.union(Extent::of([
        0.0,
        if law.abs() <= MAX_COORD { law } else { 0.0 },
    ]));
    let rt = axis(t.union(Extent::of([0.0])), (0.0, 0.02), "t")?;
    let root = SVGBackend::with_string(svg, (1300, 600)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(
        &svg_text(
            &format!(
                "Area of {} curves{thinned}: A(t) (left) and A(t) − A(0) against the exact law \
                 −2π t (right){}",
                kept.len(),
                aside(&note)
            ),
            TITLE_CHARS,
        ),
        ("sans-serif", 19),
    )?;
    let panels = root.split_evenly((1, 2));
    let groups = by_family(curves, &kept, |name, n| format!("{name} ({n} curves)"));
    for (k, panel) in panels.iter().enumerate() {
        let y = |c: &Curve, a: f64| if k == 0 { a } else { a - c.area0 };
        let range = if k == 0 {
            axis(a, (0.02, 0.4), "A")?
        } else {
            axis(da, (0.05, 0.02), "A - A(0)")?
        };
        let mut chart = ChartBuilder::on(panel)
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(drawable(rt.clone())?, drawable(range.clone())?)?;
        chart
            .configure_mesh()
            .light_line_style(BLACK.mix(0.04))
            .bold_line_style(BLACK.mix(0.15))
            .x_desc("time t")
            .y_desc(if k == 0 { "A(t)" } else { "A(t) − A(0)" })
            .x_label_formatter(&ticks(&rt))
            .y_label_formatter(&ticks(&range))
            .axis_desc_style(("sans-serif", 15))
            .draw()?;
        draw_groups(&mut chart, &groups, |c, s| (s.0, y(c, s.1)))?;
        if k == 0 {
            // Where the exact flow of each vanished curve's initial area ends: A0 / (2 pi).
            let ends: Vec<(f64, f64)> = kept
                .iter()
                .filter(|c| c.extinct)
                .map(|c| (c.area0 / (2.0 * PI), 0.0))
                .filter(|p| finite(*p))
                // Only those inside the axes: plotters maps a point far outside them to a
                // pixel beyond i32.
                .filter(|p| rt.contains(&p.0) && range.start <= p.1 && p.1 <= range.end)
                .collect();
            if !ends.is_empty() {
                chart
                    .draw_series(
                        ends.iter()
                            .map(|p| Cross::new(*p, 5, BLACK.stroke_width(2))),
                    )?
                    .label("exact extinction time A(0)/2π")
                    .legend(|(x, y)| Cross::new((x + 10, y), 5, BLACK.stroke_width(2)));
            }
            legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        } else {
            chart
                .draw_series(DashedLineSeries::new(
                    exact_law_segment(&rt, &range, t1),
                    8,
                    5,
                    BLACK.stroke_width(2),
                ))?
                .label("exact law  −2π t")
                .legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2))
                });
            legend(&mut chart, SeriesLabelPosition::LowerLeft)?;
        }
    }
    root.present()?;
    Ok(())
}

fn area_law_error(sample: &Sample, svg: &mut String) -> PlotResult<()> {
    let curves = &sample.curves;
    // The law is that of mean curvature flow: curves of other flows are left out.
    let other_flows = curves
        .values()
        .filter(|c| c.series.len() > 1 && !c.mcf)
        .count();
    let (ran, thinned) = sample.thin(
        curves
            .values()
            .filter(|c| c.series.len() > 1 && c.mcf)
            .collect(),
        sample.ran_twice,
    );
    if ran.is_empty() && other_flows > 0 {
        return empty_note(
            svg,
            "Area-law error",
            &format!(
                "nothing to draw ({other_flows} curves of other flows than mean curvature flow \
                 left out: the law A(0) − 2π t is that flow's)"
            ),
        );
    }
    // `A(0) - 2 pi t` and the `J^2` scaling may overflow: such points are not finite and
    // are skipped, and a curve with none left is left out (see `fit`).
    let err = |c: &Curve, s: &Row| s.1 - (c.area0 - 2.0 * PI * s.0);
    let scale = |k: usize, c: &Curve| {
        if k == 0 {
            1.0
        } else {
            (c.nodes as f64).powi(2)
        }
    };
    let point = |k: usize| move |c: &Curve, s: &Row| (s.0, err(c, s) * scale(k, c));
    let (raw, note_a) = fit(&ran, point(0));
    let (kept, note_b) = fit(&raw, point(1));
    let mut note = join(&note_a, &note_b);
    if other_flows > 0 {
        note = join(
            &note,
            &format!("{other_flows} curves of other flows left out: the law is that of mcf"),
        );
    }
    if kept.is_empty() {
        return empty_note(
            svg,
            "Area-law error",
            &nothing_drawn(sample, ran.len(), &note),
        );
    }
    let (t, _) = extents(&kept, point(0));
    let rt = axis(t.union(Extent::of([0.0])), (0.0, 0.02), "t")?;
    let mut js: Vec<usize> = kept.iter().map(|c| c.nodes).collect();
    js.sort_unstable();
    js.dedup();
    let root = SVGBackend::with_string(svg, (1200, 560)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(
        &svg_text(
            &format!(
                "Area-law error A(t) − (A(0) − 2π t) by node count J{thinned}: raw (left), times \
                 J² (right){}",
                aside(&note)
            ),
            TITLE_CHARS,
        ),
        ("sans-serif", 19),
    )?;
    let panels = root.split_evenly((1, 2));
    for (k, panel) in panels.iter().enumerate() {
        let (_, e) = extents(&kept, point(k));
        let range = axis(e.union(Extent::of([0.0])), (0.05, 0.05), "error")?;
        let mut chart = ChartBuilder::on(panel)
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(80)
            .build_cartesian_2d(drawable(rt.clone())?, drawable(range)?)?;
        chart
            .configure_mesh()
            .light_line_style(BLACK.mix(0.04))
            .bold_line_style(BLACK.mix(0.15))
            .x_desc("time t")
            .y_desc(if k == 0 {
                "A(t) − (A(0) − 2π t)"
            } else {
                "J² · (A(t) − (A(0) − 2π t))"
            })
            .x_label_formatter(&ticks(&rt))
            .y_label_formatter(&|y| format!("{y:.2e}"))
            .axis_desc_style(("sans-serif", 15))
            .draw()?;
        // Finest meshes first, so that the coarse ones (largest errors) stay visible.
        let groups: Vec<Group> = js
            .iter()
            .enumerate()
            .rev()
            .map(|(n, j)| Group {
                colour: palette(n),
                label: format!("J = {j}"),
                curves: kept.iter().copied().filter(|c| c.nodes == *j).collect(),
            })
            .collect();
        draw_groups(&mut chart, &groups, point(k))?;
        legend(&mut chart, SeriesLabelPosition::LowerLeft)?;
    }
    root.present()?;
    Ok(())
}

fn mesh_ratio(sample: &Sample, svg: &mut String) -> PlotResult<()> {
    let curves = &sample.curves;
    let (ran, thinned) = sample.thin(
        curves.values().filter(|c| !c.series.is_empty()).collect(),
        sample.ran,
    );
    // A log scale: a ratio that is not positive is not a point.
    let point = |_: &Curve, s: &Row| (s.0, if s.2 > 0.0 { s.2 } else { f64::NAN });
    let (kept, note) = fit(&ran, point);
    if kept.is_empty() {
        return empty_note(svg, "Mesh ratio", &nothing_drawn(sample, ran.len(), &note));
    }
    let (t, r) = extents(&kept, point);
    let rt = axis(t.union(Extent::of([0.0])), (0.0, 0.02), "t")?;
    // From 1 (equal edges) or below, but not so far below the top that plotters cannot
    // count the decades (a lower point is drawn at the bottom edge).
    let hi = (r.hi * 1.3).max(1.3);
    let lo = r.lo.min(1.0).max(hi * 10.0 / MAX_DECADES);
    let ry = drawable_log(lo..hi)?;
    let root = SVGBackend::with_string(svg, (900, 600)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            svg_text(
                &format!(
                    "Mesh ratio max|h_j| / min|h_j|{thinned}: BGN moves nodes towards equal \
                     edges{}",
                    aside(&note)
                ),
                TITLE_CHARS,
            ),
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(drawable(rt.clone())?, ry.clone().log_scale())?;
    chart
        .configure_mesh()
        .light_line_style(BLACK.mix(0.04))
        .bold_line_style(BLACK.mix(0.15))
        .x_desc("time t")
        .y_desc("mesh ratio (log scale)")
        .x_label_formatter(&ticks(&rt))
        .y_label_formatter(&ticks(&ry))
        .axis_desc_style(("sans-serif", 15))
        .draw()?;
    let groups = by_family(curves, &kept, |name, _| name.to_string());
    draw_groups(&mut chart, &groups, point)?;
    legend(&mut chart, SeriesLabelPosition::UpperRight)?;
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::columns::{SNAPSHOTS, SUMMARY, TIMESERIES};
    use std::sync::mpsc;
    use std::time::Duration;

    /// A `summary` block of one curve: `(curve_id, family, name, path, nodes, area0)`.
    fn summary(id: u64, family: u64, name: &str, path: &str, nodes: u64, area0: f64) -> Columns {
        let mut b = Columns::new(&SUMMARY, 1);
        let mut cells = vec![Cell::Null; SUMMARY.columns.len()];
        let mut set = |k: &str, c| {
            if let Some(i) = SUMMARY.index(k) {
                cells[i] = c;
            }
        };
        set("curve_id", Cell::U64(id));
        set("family", Cell::U64(family));
        set(
            "shape",
            Cell::Text(if path.is_empty() { "circle" } else { "file" }),
        );
        if !path.is_empty() {
            set("path", Cell::Text(path));
        }
        set("radius", Cell::F64(1.0));
        set("nodes", Cell::U64(nodes));
        set("status", Cell::Text("extinct"));
        set("name", Cell::Text(name));
        set("t_end", Cell::F64(1.0));
        set("area0", Cell::F64(area0));
        b.push(&cells);
        b
    }

    /// A `timeseries` block of one curve from `(t, area, mesh_ratio)` rows.
    fn series(id: u64, rows: &[Row]) -> Columns {
        let mut b = Columns::new(&TIMESERIES, rows.len());
        for &(t, a, m) in rows {
            b.push(&[
                Cell::U64(id),
                Cell::F64(t),
                Cell::F64(a),
                Cell::F64(1.0),
                Cell::F64(m),
                Cell::F64(1.0),
            ]);
        }
        b
    }

    /// A `snapshots` block of one curve: its polygon `pts` at each of the times `ts`.
    fn snaps(id: u64, ts: &[f64], pts: &[(f64, f64)]) -> Columns {
        let mut b = Columns::new(&SNAPSHOTS, ts.len() * pts.len());
        for &t in ts {
            for (j, &(x, y)) in pts.iter().enumerate() {
                b.push(&[
                    Cell::U64(id),
                    Cell::F64(t),
                    Cell::U64(j as u64),
                    Cell::F64(x),
                    Cell::F64(y),
                ]);
            }
        }
        b
    }

    /// A polygon of `n` nodes on a circle of radius `r` about `(cx, cy)`.
    fn circle(n: usize, r: f64, cx: f64, cy: f64) -> Vec<(f64, f64)> {
        (0..n)
            .map(|j| {
                let a = 2.0 * PI * j as f64 / n as f64;
                (cx + r * a.cos(), cy + r * a.sin())
            })
            .collect()
    }

    /// One curve (snapshots, summary, series, in the order the writer feeds them).
    struct Data<'a> {
        name: &'a str,
        path: &'a str,
        area0: f64,
        polygon: Vec<(f64, f64)>,
        rows: Vec<Row>,
    }

    fn sample(curves: &[Data<'_>]) -> Sample {
        let mut s = Sample::new(curves.len());
        for (id, c) in curves.iter().enumerate() {
            s.feed(&snaps(id as u64, &[0.0, 0.5], &c.polygon));
        }
        for (id, c) in curves.iter().enumerate() {
            let f = id as u64 % 2;
            s.feed(&summary(id as u64, f, c.name, c.path, 16, c.area0));
        }
        for (id, c) in curves.iter().enumerate() {
            s.feed(&series(id as u64, &c.rows));
        }
        s
    }

    /// `draw()` in a thread, failing (instead of hanging the suite) after a minute; every
    /// SVG must be well-formed XML. The plots by name, with all their text.
    fn draw(s: Sample) -> BTreeMap<&'static str, (String, String)> {
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let _ = tx.send(s.draw());
        });
        let plots = rx
            .recv_timeout(Duration::from_secs(60))
            .expect("draw() did not return within a minute (a hang)")
            .expect("draw() failed");
        assert_eq!(plots.len(), 4);
        plots
            .into_iter()
            .map(|(name, svg)| {
                let doc = roxmltree::Document::parse(&svg)
                    .unwrap_or_else(|e| panic!("{name} is not well-formed XML: {e}\n{svg}"));
                let text: Vec<&str> = doc
                    .descendants()
                    .filter_map(|n| n.text())
                    .map(str::trim)
                    .collect();
                (name, (svg.clone(), text.join("\n")))
            })
            .collect()
    }

    fn lines(svg: &str) -> usize {
        svg.matches("<polyline").count()
    }

    fn ordinary<'a>(name: &'a str) -> Data<'a> {
        Data {
            name,
            path: "",
            area0: PI,
            polygon: circle(16, 1.0, 0.0, 0.0),
            rows: vec![
                (0.0, PI, 1.0),
                (0.25, PI - 1.5, 1.02),
                (0.5, PI - 3.1, 1.05),
            ],
        }
    }

    #[test]
    fn ordinary_data_draws_every_curve() {
        let p = draw(sample(&[ordinary("discs"), ordinary("rings")]));
        for (name, (svg, text)) in &p {
            assert!(!text.contains("left out"), "{name}: {text}");
            assert!(!text.contains("no data"), "{name}: {text}");
            assert!(lines(svg) >= 2, "{name} draws no curve:\n{svg}");
        }
        let (svg, text) = &p["plots/area.svg"];
        assert!(text.contains("discs (1 curves)") && text.contains("rings (1 curves)"));
        assert!(text.contains("Area of 2 curves"), "{text}");
        // Two panels of two curves, and a snapshot panel per curve with two times.
        assert!(lines(svg) >= 4);
        assert!(lines(&p["plots/snapshots.svg"].0) >= 4);
    }

    #[test]
    fn huge_coordinates_are_left_out_with_a_note() {
        // A circle of radius 1e308: its coordinates are finite, its width and area are not.
        let huge = Data {
            name: "huge",
            path: "",
            area0: f64::INFINITY,
            polygon: circle(16, 1e308, 0.0, 0.0),
            rows: vec![(0.0, f64::INFINITY, 1.0), (0.01, f64::NAN, f64::NAN)],
        };
        let p = draw(sample(&[huge]));
        let text = &p["plots/snapshots.svg"].1;
        assert!(
            text.contains("coordinates too large to plot (|x| up to 1e308)"),
            "{text}"
        );
        for k in [
            "plots/area.svg",
            "plots/area_law_error.svg",
            "plots/mesh_ratio.svg",
        ] {
            let note = "no data (1 curve ran, with no finite area, time or mesh ratio)";
            assert!(p[k].1.contains(note), "{k}: {}", p[k].1);
        }
        // Finite but huge series, beside an ordinary curve that is still drawn.
        let big = Data {
            name: "big",
            path: "",
            area0: 1e305,
            polygon: circle(16, 1e150, 1e307, -1e307),
            rows: vec![(0.0, 1e305, 1e305), (1.0, 9e304, 1e306)],
        };
        let p = draw(sample(&[big, ordinary("ok")]));
        assert!(p["plots/snapshots.svg"].1.contains("too large to plot"));
        for k in ["plots/area.svg", "plots/mesh_ratio.svg"] {
            let (svg, text) = &p[k];
            assert!(
                text.contains("1 curve left out: values too large to plot (up to 1e306)")
                    || text.contains("1 curve left out: values too large to plot (up to 1e305)"),
                "{k}: {text}"
            );
            assert!(lines(svg) >= 1, "{k} no longer draws the ordinary curve");
        }
        assert!(p["plots/area_law_error.svg"].1.contains("left out"));
        // Values just within MAX_COORD, whose differences and `2 pi t` are not.
        let edge = Data {
            name: "edge",
            path: "",
            area0: 1.5e300,
            polygon: circle(16, 1e299, 0.0, 0.0),
            rows: vec![(0.0, 1e300, 1e300), (1e300, -1e300, 1.0)],
        };
        let p = draw(sample(&[edge, ordinary("ok")]));
        for (k, (svg, _)) in &p {
            assert!(lines(svg) >= 1, "{k}");
        }
    }

    #[test]
    fn tiny_equal_and_constant_values_draw() {
        let tiny = Data {
            name: "tiny",
            path: "",
            area0: PI * 1e-600,
            polygon: circle(16, 1e-300, 1e-300, 0.0),
            rows: vec![(0.0, 1e-300, 1.0), (1e-300, 2e-300, 1.0)],
        };
        let subnormal = Data {
            name: "subnormal",
            path: "",
            area0: 5e-324,
            polygon: vec![(5e-324, 0.0), (1e-323, 5e-324), (0.0, 1e-323)],
            rows: vec![(0.0, 5e-324, 5e-324), (5e-324, 0.0, 1.0)],
        };
        let point = Data {
            name: "point",
            path: "",
            area0: 0.0,
            polygon: vec![(2.0, 3.0); 8],
            rows: vec![(0.0, 0.0, 1.0), (0.5, 0.0, 1.0)],
        };
        let constant = Data {
            name: "constant",
            path: "",
            area0: 3.0,
            polygon: circle(16, 1.0, 5.0, 5.0),
            rows: vec![(0.0, 3.0, 1.0), (0.5, 3.0, 1.0), (1.0, 3.0, 1.0)],
        };
        // One ulp apart near 1e20: plotters' own tick search never ends on such a range.
        let ulp = Data {
            name: "ulp",
            path: "",
            area0: 1e20,
            polygon: vec![(1e20, 1e20), (1e20 + 16384.0, 1e20), (1e20, 1e20 + 16384.0)],
            rows: vec![(0.0, 1e20, 1e20), (1.0, 1e20 + 16384.0, 1e20 + 16384.0)],
        };
        for d in [tiny, subnormal, point, constant, ulp] {
            let name = d.name;
            let p = draw(sample(&[d]));
            for (k, (svg, text)) in &p {
                assert!(!text.contains("no data"), "{name}, {k}: {text}");
                assert!(lines(svg) >= 1, "{name}, {k} draws no curve");
            }
        }
    }

    #[test]
    fn nan_and_infinity_are_skipped() {
        let d = Data {
            name: "holes",
            path: "",
            area0: PI,
            polygon: vec![
                (0.0, 0.0),
                (f64::NAN, 1.0),
                (1.0, f64::INFINITY),
                (1.0, 0.0),
            ],
            rows: vec![
                (0.0, PI, 1.0),
                (f64::NAN, 1.0, 1.0),
                (0.1, f64::INFINITY, 1.0),
                (0.2, 2.0, f64::NEG_INFINITY),
                (0.3, 1.0, -1.0),
                (f64::INFINITY, 1.0, 1.0),
                (0.4, 0.5, 1.2),
            ],
        };
        let p = draw(sample(&[d, ordinary("ok")]));
        for (k, (svg, text)) in &p {
            assert!(
                !text.contains("NaN") && !text.contains("inf"),
                "{k}: {text}"
            );
            assert!(lines(svg) >= 1, "{k}");
        }
    }

    /// Every character of issue #13 that broke a plot or an XML reader.
    const NASTY: &str = "a<b>&\"c'\u{0}\u{1}\u{1b}[31m]]><!--\n\r\t\u{7f}\u{85}\u{ffff}\u{fffe}\
                         \u{202e}\u{200f}\u{2028}שלום&amp;\\";

    #[test]
    fn names_and_paths_of_any_characters_stay_well_formed() {
        let long = "x<&".repeat(4000);
        let mut d = ordinary(NASTY);
        d.path = NASTY;
        let mut l = ordinary(&long);
        l.path = &long;
        let p = draw(sample(&[d, l]));
        let (svg, text) = &p["plots/area.svg"];
        // plotters escapes `<&>"'` once (read back as themselves), the rest is shown visibly.
        assert!(
            text.contains("a<b>&\"c'\\u{0}\\u{1}\\u{1b}[31m]]><!--\\n\\r\\t"),
            "{text}"
        );
        assert!(text.contains(&svg_text(NASTY, LABEL_CHARS)), "{text}");
        assert!(!svg.contains("&amp;lt;") && !svg.contains('\u{1b}') && !svg.contains('\u{0}'));
        // The long name is cut to LABEL_CHARS characters with an ellipsis.
        let cut: String = long.chars().take(LABEL_CHARS - 1).collect();
        assert!(text.contains(&format!("{cut}… (1 curves)")), "{text}");
        for (k, (svg, text)) in &p {
            assert!(lines(svg) >= 1, "{k}");
            for line in text.lines() {
                assert!(line.chars().count() <= TITLE_CHARS, "{k}: {line}");
            }
        }
        // Snapshot captions carry the path.
        let snapshots = &p["plots/snapshots.svg"].1;
        assert!(
            snapshots.contains("#0 file R=1.0 a<b>&\"c'\\u{0}"),
            "{snapshots}"
        );
    }

    #[test]
    fn mixtures_of_hostile_values_always_draw() {
        const POOL: [f64; 20] = [
            0.0,
            -0.0,
            1.0,
            -3.0,
            1e308,
            -1e308,
            f64::MAX,
            f64::MIN,
            5e-324,
            -1e-300,
            1e20,
            1e20 + 16384.0,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            1e300,
            -1.5e300,
            1e-310,
            2.5e-7,
            1e15,
        ];
        // A fixed xorshift stream: values from the pool or any bit pattern.
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            if state.is_multiple_of(4) {
                f64::from_bits(state.rotate_left(17))
            } else {
                POOL[(state >> 33) as usize % POOL.len()]
            }
        };
        for _ in 0..200 {
            let curves: Vec<Data> = (0..3)
                .map(|_| Data {
                    name: "mix",
                    path: "",
                    area0: next(),
                    polygon: (0..5).map(|_| (next(), next())).collect(),
                    rows: (0..4).map(|_| (next(), next(), next())).collect(),
                })
                .collect();
            draw(sample(&curves));
        }
    }

    #[test]
    fn svg_text_escapes_what_xml_forbids_and_caps_length() {
        assert_eq!(svg_text("a\u{0}b\nc", 80), "a\\u{0}b\\nc");
        assert_eq!(svg_text("<&>\"'", 80), "<&>\"'");
        assert_eq!(svg_text("abcdef", 4), "abc…");
        assert_eq!(svg_text("abcd", 4), "abcd");
        // An escape is never cut in the middle.
        assert_eq!(svg_text("ab\u{1b}", 4), "ab…");
        assert_eq!(svg_text(&svg_text(NASTY, 30), 30), svg_text(NASTY, 30));
        for c in svg_text(NASTY, 1000).chars() {
            let u = c as u32;
            assert!(
                u >= 0x20 && !(0x7f..=0x9f).contains(&u) && u != 0xfffe && u != 0xffff,
                "{c:?}"
            );
        }
    }

    #[test]
    fn axes_are_finite_and_wide_enough() {
        let e = |lo, hi| Extent { lo, hi };
        assert!(axis(Extent::NONE, (0.0, 0.0), "x").is_err());
        let huge = axis(e(-1e308, 1e308), (0.0, 0.0), "x").unwrap_err();
        assert_eq!(huge, "too large to plot (|x| up to 1e308)");
        for (lo, hi) in [
            (0.0, 0.0),
            (2.0, 2.0),
            (1e-300, 3e-300),
            (5e-324, 5e-324),
            (1e20, 1e20 + 16384.0),
            (-1e300, 1e300),
            (-1e300, -1e300),
        ] {
            let r = axis(e(lo, hi), (0.05, 0.4), "x").unwrap();
            assert!(drawable(r.clone()).is_ok(), "{r:?}");
            assert!(r.start <= lo && hi <= r.end, "{r:?}");
        }
        assert!(drawable(f64::NEG_INFINITY..0.0).is_err());
        assert!(drawable(1.0..1.0).is_err());
        assert!(drawable_log(1.0..f64::INFINITY).is_err());
        assert!(drawable_log(0.0..2.0).is_err());
        assert!(drawable_log(5e-324..1.3).is_err());
        assert_eq!(num_label(1e300), "1e300");
        assert_eq!(num_label(0.123456), "0.1235");
        assert_eq!(short_num("1e-300"), "1e-300");
    }
}
