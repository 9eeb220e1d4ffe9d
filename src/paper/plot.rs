//! Log-log convergence plots of the paper's error and defect columns (`bgn paper`).

use std::path::Path;

use plotters::prelude::*;

/// One line of a convergence plot: its label and its `(h, value)` points.
pub struct ConvergenceSeries {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

/// An SVG log–log plot of error or defect columns against `h`, with dashed-grey reference
/// lines `C h^p` for each `p` in `slopes`, drawn through the geometric middle of the value
/// range at the largest `h`. Used by `bgn paper` for both approximation flows. Points that
/// are not positive and finite are left out (a log axis cannot show them).
pub fn convergence_svg(
    path: &Path,
    title: &str,
    series: &[ConvergenceSeries],
    slopes: &[i32],
) -> Result<(), String> {
    let err = |e: &dyn std::fmt::Display| format!("plot {}: {e}", path.display());
    let series: Vec<(&str, Vec<(f64, f64)>)> = series
        .iter()
        .map(|s| {
            let pts = s
                .points
                .iter()
                .copied()
                .filter(|(h, v)| *v > 0.0 && v.is_finite() && *h > 0.0)
                .collect();
            (s.label.as_str(), pts)
        })
        .collect();
    let all = || series.iter().flat_map(|(_, p)| p.iter().copied());
    let hmin = all().map(|p| p.0).fold(f64::INFINITY, f64::min);
    let hmax = all().map(|p| p.0).fold(0.0, f64::max);
    let vmin = all().map(|p| p.1).fold(f64::INFINITY, f64::min);
    let vmax = all().map(|p| p.1).fold(0.0, f64::max);
    if hmin >= hmax || vmin > vmax {
        return Err(err(&"need two levels and positive values to plot"));
    }
    let root = SVGBackend::new(path, (1000, 750)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(80)
        // x is log2(h) on a linear axis, so the levels h = 2^-k get their own labels.
        .build_cartesian_2d(
            hmin.log2() - 0.3..hmax.log2() + 0.3,
            (vmin / 3.0..vmax * 3.0).log_scale(),
        )
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc("h")
        .y_desc("value")
        .x_labels(((hmax / hmin).log2().round() as usize + 1) * 2 + 1)
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .x_label_formatter(&|v| {
            if (v - v.round()).abs() < 1e-6 {
                format!("2^{}", v.round())
            } else {
                String::new()
            }
        })
        .draw()
        .map_err(|e| err(&e))?;
    for (c, (label, pts)) in series.iter().enumerate() {
        let color = Palette99::pick(c).to_rgba();
        chart
            .draw_series(LineSeries::new(
                pts.iter().map(|&(h, v)| (h.log2(), v)),
                color.stroke_width(2),
            ))
            .map_err(|e| err(&e))?
            .label(*label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
        chart
            .draw_series(
                pts.iter()
                    .map(|&(h, v)| Circle::new((h.log2(), v), 3, color.filled())),
            )
            .map_err(|e| err(&e))?;
    }
    let mid = (vmin * vmax).sqrt();
    let hs: Vec<f64> = {
        let mut h: Vec<f64> = all().map(|p| p.0).collect();
        h.sort_by(f64::total_cmp);
        h.dedup();
        h
    };
    for (k, &p) in slopes.iter().enumerate() {
        let pts: Vec<(f64, f64)> = hs
            .iter()
            .map(|h| (h.log2(), mid * (h / hmax).powi(p)))
            .filter(|(_, v)| *v >= vmin / 3.0)
            .collect();
        let grey = RGBColor(0, 0, 0).mix(0.3 + 0.2 * k as f64);
        chart
            .draw_series(LineSeries::new(pts, grey.stroke_width(1)))
            .map_err(|e| err(&e))?
            .label(format!("slope {p}"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], grey));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}
