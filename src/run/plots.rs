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

use std::collections::{BTreeMap, BTreeSet};
use std::f64::consts::PI;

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
    /// `(t, area, mesh_ratio)` at the output times.
    series: Vec<(f64, f64, f64)>,
    snapshots: Vec<(f64, Vec<(f64, f64)>)>,
}

/// A number from a CSV field with at most 4 significant digits (for labels only).
fn short_num(s: &str) -> String {
    match s.parse::<f64>() {
        Ok(x) if x.fract() != 0.0 => trim(&format!("{:.4}", x))
            .parse::<f64>()
            .map_or_else(|_| s.to_string(), |v| format!("{}", sig(v, 4))),
        _ => s.to_string(),
    }
}

/// `x` rounded to `n` significant digits.
fn sig(x: f64, n: i32) -> f64 {
    if x == 0.0 || !x.is_finite() {
        return x;
    }
    let e = 10f64.powi(n - 1 - x.abs().log10().floor() as i32);
    (x * e).round() / e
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

/// An axis tick with two decimals, trailing zeros dropped.
fn tick(x: &f64) -> String {
    trim(&format!("{x:.2}"))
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
const LABEL_PARAMS: [(&str, &str); 8] = [
    ("R", "radius"),
    ("a", "a"),
    ("b", "b"),
    ("k", "petals"),
    ("A", "amplitude"),
    ("seed", "seed"),
    ("modes", "modes"),
    ("", "path"),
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
        let text = |k: &str, r: usize| cell_text(b.get(k, r));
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
            let c = self.curves.entry(id).or_insert_with(|| Curve {
                family: 0,
                family_name: String::new(),
                nodes: 0,
                label: String::new(),
                extinct: false,
                area0: f64::NAN,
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
        }
    }

    fn end_series_run(&mut self) {
        if let Some((_, n)) = self.series_run.take() {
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

fn empty_note(svg: &mut String, title: &str) -> PlotResult<()> {
    let root = SVGBackend::with_string(svg, (640, 200)).into_drawing_area();
    root.fill(&WHITE)?;
    root.draw_text(
        &format!("{title}: no data (no curve ran)"),
        &("sans-serif", 18).into_text_style(&root),
        (20, 90),
    )?;
    root.present()?;
    Ok(())
}

fn snapshots(sample: &Sample, svg: &mut String) -> PlotResult<()> {
    let curves = &sample.curves;
    let chosen: Vec<&Curve> = curves
        .values()
        .filter(|c| !c.snapshots.is_empty())
        .collect();
    if chosen.is_empty() {
        return empty_note(svg, "Snapshots");
    }
    let cols = chosen.len().min(4);
    let rows = chosen.len().div_ceil(cols);
    let t_end = t_max(curves);
    let root = SVGBackend::with_string(svg, (330 * cols as u32, 340 * rows as u32 + 50))
        .into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(
        &format!(
            "Curves at the output times: colour = time, from t = 0 (dark blue, thick) to t = {} \
             (yellow)",
            sig(t_end, 4)
        ),
        ("sans-serif", 18),
    )?;
    for (panel, c) in root.split_evenly((rows, cols)).iter().zip(&chosen) {
        let pts = c
            .snapshots
            .iter()
            .flat_map(|s| s.1.iter())
            .filter(|p| p.0.is_finite() && p.1.is_finite());
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for p in pts {
            x0 = x0.min(p.0);
            x1 = x1.max(p.0);
            y0 = y0.min(p.1);
            y1 = y1.max(p.1);
        }
        if x0 > x1 {
            continue;
        }
        // Equal scales on both axes: a square box around the curves, 5% margin.
        let half = 0.525 * (x1 - x0).max(y1 - y0).max(1e-9);
        let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
        let mut chart = ChartBuilder::on(panel)
            .caption(&c.label, ("sans-serif", 12))
            .margin(6)
            .x_label_area_size(22)
            .y_label_area_size(40)
            .build_cartesian_2d(cx - half..cx + half, cy - half..cy + half)?;
        chart
            .configure_mesh()
            .light_line_style(WHITE.mix(0.0))
            .x_labels(5)
            .y_labels(5)
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .label_style(("sans-serif", 10))
            .draw()?;
        for (t, p) in &c.snapshots {
            if p.iter().any(|q| !(q.0.is_finite() && q.1.is_finite())) {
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

/// The curves of `ran` grouped by family (in family order), labelled by `label(name, n)`.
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
                label: label(&name, members.len()),
                curves: members,
            }
        })
        .collect()
}

/// One line per curve through `point(curve, (t, area, mesh_ratio))`, fainter the more
/// curves a group has; each group labelled once in the legend.
fn draw_groups<'a, DB, CT>(
    chart: &mut ChartContext<'a, DB, CT>,
    groups: &[Group<'_>],
    point: impl Fn(&Curve, &(f64, f64, f64)) -> (f64, f64),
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
                c.series.iter().map(|s| point(c, s)),
                g.colour.mix(a).stroke_width(1),
            ))?;
            if i == 0 {
                let col = g.colour;
                s.label(g.label.clone()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(3))
                });
            }
        }
    }
    Ok(())
}

fn area(sample: &Sample, svg: &mut String) -> PlotResult<()> {
    let curves = &sample.curves;
    let (ran, note) = sample.thin(
        curves.values().filter(|c| !c.series.is_empty()).collect(),
        sample.ran,
    );
    if ran.is_empty() {
        return empty_note(svg, "Area");
    }
    let t1 = t_max(curves);
    let a_max = ran
        .iter()
        .map(|c| c.area0)
        .filter(|a| a.is_finite())
        .fold(0.0, f64::max)
        .max(1e-12);
    let y_min = ran
        .iter()
        .flat_map(|c| c.series.iter().map(move |s| s.1 - c.area0))
        .filter(|y| y.is_finite())
        .fold(-2.0 * PI * t1, f64::min);
    let root = SVGBackend::with_string(svg, (1300, 600)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(
        &format!(
            "Area of {} curves{note}: A(t) (left) and A(t) − A(0) against the exact law −2π t \
             (right)",
            ran.len()
        ),
        ("sans-serif", 19),
    )?;
    let panels = root.split_evenly((1, 2));
    let groups = by_family(curves, &ran, |name, n| format!("{name} ({n} curves)"));
    for (k, panel) in panels.iter().enumerate() {
        let y = |c: &Curve, a: f64| if k == 0 { a } else { a - c.area0 };
        let range = if k == 0 {
            -0.02 * a_max..a_max * 1.4
        } else {
            y_min * 1.05..0.02 * -y_min
        };
        let mut chart = ChartBuilder::on(panel)
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t1 * 1.02, range)?;
        chart
            .configure_mesh()
            .light_line_style(BLACK.mix(0.04))
            .bold_line_style(BLACK.mix(0.15))
            .x_desc("time t")
            .y_desc(if k == 0 { "A(t)" } else { "A(t) − A(0)" })
            .y_label_formatter(&tick)
            .axis_desc_style(("sans-serif", 15))
            .draw()?;
        draw_groups(&mut chart, &groups, |c, s| (s.0, y(c, s.1)))?;
        if k == 0 {
            // Where the exact flow of each vanished curve's initial area ends: A0 / (2 pi).
            let ends: Vec<(f64, f64)> = ran
                .iter()
                .filter(|c| c.extinct)
                .map(|c| (c.area0 / (2.0 * PI), 0.0))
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
                    [(0.0, 0.0), (t1, -2.0 * PI * t1)],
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
    let (ran, note) = sample.thin(
        curves.values().filter(|c| c.series.len() > 1).collect(),
        sample.ran_twice,
    );
    if ran.is_empty() {
        return empty_note(svg, "Area-law error");
    }
    let t1 = t_max(curves);
    let mut js: Vec<usize> = ran.iter().map(|c| c.nodes).collect();
    js.sort_unstable();
    js.dedup();
    let err = |c: &Curve, s: &(f64, f64, f64)| s.1 - (c.area0 - 2.0 * PI * s.0);
    let root = SVGBackend::with_string(svg, (1200, 560)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(
        &format!(
            "Area-law error A(t) − (A(0) − 2π t) by node count J{note}: raw (left), times J² \
             (right)"
        ),
        ("sans-serif", 19),
    )?;
    let panels = root.split_evenly((1, 2));
    for (k, panel) in panels.iter().enumerate() {
        let scale = |c: &Curve| {
            if k == 0 {
                1.0
            } else {
                (c.nodes as f64).powi(2)
            }
        };
        let (mut lo, mut hi) = (0.0f64, 0.0f64);
        for c in &ran {
            for s in &c.series {
                let y = err(c, s) * scale(c);
                if y.is_finite() {
                    lo = lo.min(y);
                    hi = hi.max(y);
                }
            }
        }
        let pad = 0.05 * (hi - lo).max(1e-15);
        let mut chart = ChartBuilder::on(panel)
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(80)
            .build_cartesian_2d(0.0..t1 * 1.02, lo - pad..hi + pad)?;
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
                curves: ran.iter().copied().filter(|c| c.nodes == *j).collect(),
            })
            .collect();
        draw_groups(&mut chart, &groups, |c, s| (s.0, err(c, s) * scale(c)))?;
        legend(&mut chart, SeriesLabelPosition::LowerLeft)?;
    }
    root.present()?;
    Ok(())
}

fn mesh_ratio(sample: &Sample, svg: &mut String) -> PlotResult<()> {
    let curves = &sample.curves;
    let (ran, note) = sample.thin(
        curves.values().filter(|c| !c.series.is_empty()).collect(),
        sample.ran,
    );
    if ran.is_empty() {
        return empty_note(svg, "Mesh ratio");
    }
    let t1 = t_max(curves);
    let hi = ran
        .iter()
        .flat_map(|c| c.series.iter().map(|s| s.2))
        .filter(|y| y.is_finite())
        .fold(1.0, f64::max);
    let root = SVGBackend::with_string(svg, (900, 600)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("Mesh ratio max|h_j| / min|h_j|{note}: BGN moves nodes towards equal edges"),
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..t1 * 1.02, (1.0..hi * 1.3).log_scale())?;
    chart
        .configure_mesh()
        .light_line_style(BLACK.mix(0.04))
        .bold_line_style(BLACK.mix(0.15))
        .x_desc("time t")
        .y_desc("mesh ratio (log scale)")
        .y_label_formatter(&tick)
        .axis_desc_style(("sans-serif", 15))
        .draw()?;
    let groups = by_family(curves, &ran, |name, _| name.to_string());
    draw_groups(&mut chart, &groups, |_, s| (s.0, s.2))?;
    legend(&mut chart, SeriesLabelPosition::UpperRight)?;
    root.present()?;
    Ok(())
}
