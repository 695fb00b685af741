//! The figure of the distorted fraction sets (issue 19, RESULTS.md): for each risk measure,
//! the paper's 32 fractions tau and what each rule feeds the cosine embedding instead,
//! `beta(tau)`, as eddy-core computes them (`Distortion::apply_all`); an adaptive rule is
//! drawn at a few distances to the nearest sonar return (`Risk::level`).
//! `eddy-sim risk-figure --risk wang:-0.75 --risk wang:-1.5..0 ... --out FILE.svg|png`.

use std::path::Path;

use eddy_core::{Distortion, K, Observation, PAPER_TAUS, Risk};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::render::{RenderError, register_font};

/// The distances at which an adaptive rule is drawn (m); the last is open water.
const DISTANCES: [f32; 5] = [1.0, 2.5, 5.0, 7.5, 10.0];

/// One curve: its label and the 32 distorted fractions of the paper's set.
type Curve = (String, [f32; K]);

/// The curves of one panel: every fixed rule of one measure, or one adaptive rule.
fn panels(rules: &[(String, Risk)]) -> Vec<(String, Vec<Curve>)> {
    let mut out: Vec<(String, Vec<Curve>)> = Vec::new();
    for d in Distortion::ALL {
        let curves: Vec<Curve> = rules
            .iter()
            .filter_map(|(text, risk)| match risk.parts() {
                (m, Ok(eta)) if m == d => Some((text.clone(), fractions(*risk, eta))),
                _ => None,
            })
            .collect();
        if !curves.is_empty() {
            out.push((format!("{}, fixed", d.name()), curves));
        }
    }
    for (text, risk) in rules {
        if risk.parts().1.is_err() {
            let curves = DISTANCES
                .iter()
                .map(|&d| {
                    let eta = risk.level(&obstacle_at(d));
                    let label = if d >= 10.0 { format!("d >= 10 m: {eta:.3}") } else { format!("d = {d} m: {eta:.3}") };
                    (label, fractions(*risk, eta))
                })
                .collect();
            out.push((format!("{text} (parameter at distance d)"), curves));
        }
    }
    out
}

/// An observation whose nearest (only) sonar return is `d` metres ahead.
fn obstacle_at(d: f32) -> Observation {
    let mut obs = Observation::ZERO;
    obs.sonar[5] = [d, 0.0];
    obs
}

/// `beta(tau)` of the paper's fractions at parameter `eta`.
fn fractions(risk: Risk, eta: f32) -> [f32; K] {
    let mut out = [0.0; K];
    risk.distortion().apply_all(eta, &PAPER_TAUS, &mut out);
    out
}

/// Draws the figure of `rules` (specification text and rule) into `out` (.svg or .png).
pub fn draw(rules: &[(String, Risk)], out: &Path) -> Result<(), RenderError> {
    if rules.is_empty() {
        return Err(RenderError("no --risk rule to draw".into()));
    }
    register_font()?;
    let panels = panels(rules);
    let cols = 3usize;
    let rows = panels.len().div_ceil(cols);
    let size = (420 * cols as u32, 400 * rows as u32 + 40);
    let result = match out.extension().and_then(|e| e.to_str()) {
        Some("svg") => draw_on(&SVGBackend::new(out, size).into_drawing_area(), &panels, (rows, cols)),
        Some("png") => draw_on(&BitMapBackend::new(out, size).into_drawing_area(), &panels, (rows, cols)),
        _ => return Err(RenderError(format!("{}: the picture must end in .png or .svg", out.display()))),
    };
    result.map_err(|e| RenderError(format!("{}: {e}", out.display())))
}

fn draw_on<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    panels: &[(String, Vec<Curve>)],
    (rows, cols): (usize, usize),
) -> Result<(), Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let (title, body) = root.split_vertically(40);
    title.titled(
        "distorted fractions beta(tau) of the paper's 32 taus (what the cosine embedding is fed); grey: tau",
        ("sans-serif", 16),
    )?;
    for ((name, curves), area) in panels.iter().zip(body.split_evenly((rows, cols)).iter()) {
        let mut chart = ChartBuilder::on(area)
            .caption(name, ("sans-serif", 15))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(36)
            .build_cartesian_2d(0.0f64..1.0, 0.0f64..1.0)?;
        chart.configure_mesh().x_desc("tau").y_desc("beta(tau)").light_line_style(WHITE).draw()?;
        chart.draw_series(LineSeries::new([(0.0, 0.0), (1.0, 1.0)], RGBColor(180, 180, 180)))?;
        for (i, (label, beta)) in curves.iter().enumerate() {
            let colour = Palette99::pick(i).to_rgba();
            let points: Vec<(f64, f64)> =
                PAPER_TAUS.iter().zip(beta.iter()).map(|(&t, &b)| (f64::from(t), f64::from(b))).collect();
            chart
                .draw_series(LineSeries::new(points.clone(), colour.stroke_width(2)))?
                .label(label.as_str())
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], colour.stroke_width(2)));
            chart.draw_series(points.iter().map(|&p| Circle::new(p, 2, colour.filled())))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 12))
            .draw()?;
    }
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn panels_group_fixed_rules_by_measure_and_draw_adaptive_ones_by_distance() {
        let rules: Vec<(String, Risk)> = ["wang:-0.75", "cvar:0.25", "wang:0.75", "pow:-2..0"]
            .iter()
            .map(|t| (t.to_string(), eddy_sim::planner_spec::parse_risk(t).expect("rule")))
            .collect();
        let p = panels(&rules);
        let names: Vec<&str> = p.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["cvar, fixed", "wang, fixed", "pow:-2..0 (parameter at distance d)"]);
        assert_eq!(p[1].1.len(), 2);
        // Open water: the adaptive Pow is neutral there, so its fractions are the taus.
        assert_eq!(p[2].1.len(), DISTANCES.len());
        assert_eq!(p[2].1[4].1.map(f32::to_bits), PAPER_TAUS.map(f32::to_bits));
        // CVaR(0.25): the paper's product.
        assert_eq!(p[0].1[0].1.map(f32::to_bits), PAPER_TAUS.map(|t| (t * 0.25).to_bits()));
    }
}
