//! The pictures of `eddy-sim grid` (issue 28, item 2): a heatmap of one metric of one planner
//! over two axes, each cell's value printed in it, on a colour scale the caller fixes (the
//! same for every planner), and curves of one metric against one axis, one per planner, with
//! their 95 % intervals. Plain numbers in, PNG or SVG out: the grid's bookkeeping is
//! `eddy_sim::grid`.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::render::{PLANNER_COLOURS, RenderError, register_font, viridis};

/// One heatmap.
#[derive(Clone, Debug, PartialEq)]
pub struct Heatmap {
    /// The title (planner and metric).
    pub title: String,
    /// The horizontal axis's description and its values' labels, left to right.
    pub x: (String, Vec<String>),
    /// The vertical axis's description and its values' labels, bottom to top.
    pub y: (String, Vec<String>),
    /// `values[j][i]`: the cell at `y` value `j`, `x` value `i` (`None`: no value, drawn grey).
    pub values: Vec<Vec<Option<f64>>>,
    /// The colour scale: `low` is the darkest colour, `high` the brightest.
    pub scale: (f64, f64),
    /// Decimals of the printed values.
    pub decimals: usize,
}

/// One curve: its label and its points `(x, y, low, high)` (`low..high` its interval).
#[derive(Clone, Debug, PartialEq)]
pub struct Curve {
    /// The legend text.
    pub label: String,
    /// The points, by increasing x.
    pub points: Vec<(f64, f64, f64, f64)>,
}

/// Draws `map` into `out` (.png or .svg).
pub fn heatmap(map: &Heatmap, out: &Path) -> Result<(), RenderError> {
    register_font()?;
    let (nx, ny) = (map.x.1.len(), map.y.1.len());
    if nx == 0 || ny == 0 || map.values.len() != ny || map.values.iter().any(|row| row.len() != nx) {
        return Err(RenderError(format!("{}: the heatmap's values are not {ny} rows of {nx}", out.display())));
    }
    let size = ((110 + 90 * nx as u32).max(680) + 110, (130 + 60 * ny as u32).max(360));
    let result = match out.extension().and_then(|e| e.to_str()) {
        Some("svg") => draw_heatmap(&SVGBackend::new(out, size).into_drawing_area(), map),
        Some("png") => draw_heatmap(&BitMapBackend::new(out, size).into_drawing_area(), map),
        _ => return Err(RenderError(format!("{}: the picture must end in .png or .svg", out.display()))),
    };
    result.map_err(|e| RenderError(format!("{}: {e}", out.display())))
}

fn draw_heatmap<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    map: &Heatmap,
) -> Result<(), Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let (w, _) = root.dim_in_pixel();
    let (body, bar) = root.split_horizontally(w - 110);
    let (nx, ny) = (map.x.1.len(), map.y.1.len());
    let (lo, hi) = map.scale;
    let t = |v: f64| if hi > lo { (v - lo) / (hi - lo) } else { 0.5 };
    let mut chart = ChartBuilder::on(&body)
        .caption(&map.title, ("sans-serif", 15))
        .margin(10)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..nx as f64, 0.0..ny as f64)?;
    // Tick labels at the cells' centres: asking for 2n + 1 labels makes plotters step by 0.5,
    // and only the centres (k + 0.5) are named.
    let tick = |labels: &[String], v: &f64| {
        let k = v - 0.5;
        if (k - k.round()).abs() < 1e-6 && k >= 0.0 {
            labels.get(k.round() as usize).cloned().unwrap_or_default()
        } else {
            String::new()
        }
    };
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(map.x.0.as_str())
        .y_desc(map.y.0.as_str())
        .x_labels(2 * nx + 1)
        .y_labels(2 * ny + 1)
        .x_label_formatter(&|v| tick(&map.x.1, v))
        .y_label_formatter(&|v| tick(&map.y.1, v))
        .label_style(("sans-serif", 13))
        .draw()?;
    let centre = Pos::new(HPos::Center, VPos::Center);
    for (j, row) in map.values.iter().enumerate() {
        for (i, value) in row.iter().enumerate() {
            let (x, y) = (i as f64, j as f64);
            let corners = [(x, y + 1.0), (x + 1.0, y)];
            let (fill, text, ink) = match value {
                Some(v) if v.is_finite() => {
                    let u = t(*v);
                    (viridis(u), format!("{v:.prec$}", prec = map.decimals), if u > 0.6 { BLACK } else { WHITE })
                }
                _ => (RGBColor(200, 200, 200), "-".to_owned(), BLACK),
            };
            chart.draw_series([Rectangle::new(corners, fill.filled())])?;
            chart.draw_series([Rectangle::new(corners, WHITE.stroke_width(1))])?;
            let style = TextStyle::from(("sans-serif", 14).into_font()).color(&ink).pos(centre);
            chart.draw_series([Text::new(text, (x + 0.5, y + 0.5), style)])?;
        }
    }
    // The colour bar: the same scale for every planner, so pictures compare.
    let mut scale = ChartBuilder::on(&bar)
        .margin_top(40)
        .margin_bottom(55)
        .margin_right(10)
        .y_label_area_size(55)
        .build_cartesian_2d(0.0f64..1.0, lo.min(hi)..hi.max(lo + f64::EPSILON))?;
    scale.configure_mesh().disable_mesh().disable_x_axis().label_style(("sans-serif", 12)).draw()?;
    let steps = 100;
    scale.draw_series((0..steps).map(|k| {
        let (a, b) = (lo + (hi - lo) * k as f64 / steps as f64, lo + (hi - lo) * (k + 1) as f64 / steps as f64);
        Rectangle::new([(0.0, a), (1.0, b)], viridis(t((a + b) / 2.0)).filled())
    }))?;
    root.present()?;
    Ok(())
}

/// Draws `curves` (`y` against `x`, with interval bars) into `out` (.png or .svg); `y` is drawn
/// on `y_range`.
pub fn curves(
    title: &str,
    x_label: &str,
    y_label: &str,
    y_range: (f64, f64),
    curves: &[Curve],
    out: &Path,
) -> Result<(), RenderError> {
    register_font()?;
    let size = (900, 600);
    let args = (title, x_label, y_label, y_range, curves);
    let result = match out.extension().and_then(|e| e.to_str()) {
        Some("svg") => draw_curves(&SVGBackend::new(out, size).into_drawing_area(), args),
        Some("png") => draw_curves(&BitMapBackend::new(out, size).into_drawing_area(), args),
        _ => return Err(RenderError(format!("{}: the picture must end in .png or .svg", out.display()))),
    };
    result.map_err(|e| RenderError(format!("{}: {e}", out.display())))
}

type CurveArgs<'a> = (&'a str, &'a str, &'a str, (f64, f64), &'a [Curve]);

fn draw_curves<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    (title, x_label, y_label, (y_lo, y_hi), curves): CurveArgs<'_>,
) -> Result<(), Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let xs = curves.iter().flat_map(|c| c.points.iter().map(|p| p.0));
    let (x_lo, x_hi) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)));
    let (x_lo, x_hi) =
        if x_lo.is_finite() && x_hi > x_lo { (x_lo, x_hi) } else { (x_lo.min(0.0), x_lo.max(0.0) + 1.0) };
    let pad = (x_hi - x_lo) * 0.03;
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(x_lo - pad..x_hi + pad, y_lo..y_hi)?;
    chart.configure_mesh().x_desc(x_label).y_desc(y_label).light_line_style(RGBColor(235, 235, 235)).draw()?;
    for (k, curve) in curves.iter().enumerate() {
        let colour = PLANNER_COLOURS[k % PLANNER_COLOURS.len()];
        let line: Vec<(f64, f64)> = curve.points.iter().map(|p| (p.0, p.1)).collect();
        chart
            .draw_series(LineSeries::new(line.clone(), colour.stroke_width(2)))?
            .label(curve.label.as_str())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], colour.stroke_width(2)));
        chart.draw_series(line.iter().map(|&p| Circle::new(p, 3, colour.filled())))?;
        chart.draw_series(
            curve
                .points
                .iter()
                .map(|&(x, _, lo, hi)| PathElement::new([(x, lo), (x, hi)], colour.mix(0.6).stroke_width(1))),
        )?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()?;
    root.present()?;
    Ok(())
}
