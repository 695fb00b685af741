//! Pictures: the paper's Fig. 1 (a scenario's flow field, obstacles, start, goal and one
//! trajectory per planner) and Fig. 5 (the return distributions of the 9 actions at one
//! IQN decision), to PNG or SVG.

use std::path::Path;

use eddy_core::{IqnPlanner, N_ACTIONS, Observation as CoreObservation, Planner};
use plotters::coord::Shift;
use plotters::prelude::*;

use eddy_sim::harness::{EpisodeRecord, LoopConfig, run_episode};
use eddy_sim::planner_spec::LoadedPlanner;
use eddy_sim::protocol::outcome_name;
use eddy_sim::scenario::Scenario;
use eddy_sim::world::{Mode, World};

/// A picture that could not be drawn.
#[derive(Debug)]
pub struct RenderError(pub String);

impl std::fmt::Display for RenderError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for RenderError {}

fn err(e: impl std::fmt::Display) -> RenderError {
    RenderError(e.to_string())
}

/// Registers the pictures' font ([`crate::register_font`]).
pub fn register_font() -> Result<(), RenderError> {
    crate::register_font().map_err(RenderError)
}

/// A perceptually ordered colour map (viridis, 5 anchors, linear in between).
pub(crate) fn viridis(t: f64) -> RGBColor {
    const ANCHORS: [(f64, f64, f64); 5] =
        [(68.0, 1.0, 84.0), (59.0, 82.0, 139.0), (33.0, 145.0, 140.0), (94.0, 201.0, 98.0), (253.0, 231.0, 37.0)];
    let t = t.clamp(0.0, 1.0) * 4.0;
    let i = (t.floor() as usize).min(3);
    let f = t - i as f64;
    let (a, b) = (ANCHORS[i], ANCHORS[i + 1]);
    let mix = |x: f64, y: f64| (x + (y - x) * f).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

pub(crate) const PLANNER_COLOURS: [RGBColor; 8] = [
    RGBColor(228, 26, 28),
    RGBColor(55, 126, 184),
    RGBColor(255, 127, 0),
    RGBColor(152, 78, 163),
    RGBColor(166, 86, 40),
    RGBColor(247, 129, 191),
    RGBColor(255, 255, 51),
    RGBColor(153, 153, 153),
];

/// Runs each planner on the scenario and draws Fig. 1. Returns the episode records.
pub fn render_scenario(
    scenario: &Scenario,
    planners: &[LoadedPlanner],
    mode: Mode,
    index: u64,
    out: &Path,
) -> Result<Vec<EpisodeRecord>, RenderError> {
    register_font()?;
    let config = LoopConfig { record_trajectory: true, ..LoopConfig::default() };
    let mut records = Vec::new();
    for planner in planners {
        let mut world = World::from_scenario(scenario, mode).map_err(err)?;
        let mut instance = planner.instantiate(index).map_err(err)?;
        records.push(run_episode(&mut world, instance.as_mut(), &config));
    }
    let world = World::from_scenario(scenario, mode).map_err(err)?;
    let tracks: Vec<Track<'_>> = planners
        .iter()
        .zip(&records)
        .map(|(planner, record)| Track {
            label: track_label(&short_label(&planner.spec.text), Some(record.outcome), record.steps),
            points: &record.trajectory,
        })
        .collect();
    match out.extension().and_then(|e| e.to_str()) {
        Some("svg") => draw_field(&SVGBackend::new(out, FIELD_SIZE).into_drawing_area(), &world, &tracks),
        Some("png") => draw_field(&BitMapBackend::new(out, FIELD_SIZE).into_drawing_area(), &world, &tracks),
        _ => return Err(RenderError(format!("{}: the picture must end in .png or .svg", out.display()))),
    }
    .map_err(|e| RenderError(format!("{}: {e}", out.display())))?;
    Ok(records)
}

/// Width and height of the Fig. 1 picture, pixels.
pub const FIELD_SIZE: (u32, u32) = (900, 800);

/// One trajectory of a Fig. 1 picture: its legend text and the vessel's positions.
#[derive(Clone, Debug)]
pub struct Track<'a> {
    /// Legend text ([`track_label`]).
    pub label: String,
    /// Positions, the start first.
    pub points: &'a [[f64; 2]],
}

/// The legend text `eddy-sim render` gives a trajectory: `NAME (OUTCOME, N actions)`, with
/// `under way` for an episode that has not ended.
pub fn track_label(name: &str, outcome: Option<eddy_sim::world::Outcome>, steps: u32) -> String {
    format!("{name} ({}, {steps} actions)", outcome.map_or("under way", outcome_name))
}

/// Fig. 1 of `world` (its flow field, obstacles, start and goal) with `tracks`, as RGB bytes
/// row by row from the top (`FIELD_SIZE`, 3 bytes a pixel): the pixels `eddy-sim render`
/// writes to a PNG (the Python environment's `render()`).
pub fn field_rgb(world: &World, tracks: &[Track<'_>]) -> Result<Vec<u8>, RenderError> {
    register_font()?;
    let (w, h) = FIELD_SIZE;
    let mut buffer = vec![0u8; w as usize * h as usize * 3];
    draw_field(&BitMapBackend::with_buffer(&mut buffer, FIELD_SIZE).into_drawing_area(), world, tracks)
        .map_err(|e| RenderError(format!("drawing the picture: {e}")))?;
    Ok(buffer)
}

/// What a field picture shows besides the tracks: the current, the map, the obstacles (with
/// the ring where a vessel's centre touches them), every start and goal. One vessel's
/// ([`Scene::of_world`]) or many (`crate::multi_figure`).
pub(crate) struct Scene<'a> {
    pub(crate) flow: &'a dyn Fn(f64, f64) -> [f64; 2],
    pub(crate) width: f64,
    pub(crate) height: f64,
    pub(crate) obstacles: &'a [eddy_sim::Obstacle],
    /// The vessels' collision radius.
    pub(crate) robot_r: f64,
    pub(crate) goal_r: f64,
    /// Start and goal of each vessel, with the colour of its ring (None: the single vessel's
    /// red ring and black start).
    pub(crate) ends: Vec<([f64; 2], [f64; 2], Option<RGBColor>)>,
}

impl<'a> Scene<'a> {
    pub(crate) fn of_world(world: &'a World, flow: &'a dyn Fn(f64, f64) -> [f64; 2]) -> Scene<'a> {
        Scene {
            flow,
            width: world.env().width,
            height: world.env().height,
            obstacles: world.obstacles(),
            robot_r: world.robot().r,
            goal_r: world.env().goal_dis,
            ends: vec![(world.env().start, world.goal(), None)],
        }
    }
}

fn draw_field<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    world: &World,
    tracks: &[Track<'_>],
) -> Result<(), Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    let flow = |x: f64, y: f64| world.flow_at(x, y);
    draw_scene(root, &Scene::of_world(world, &flow), tracks)
}

/// Draws `scene` and `tracks` (track `k` in planner colour `k`).
pub(crate) fn draw_scene<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    scene: &Scene<'_>,
    tracks: &[Track<'_>],
) -> Result<(), Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let (area, bar) = root.split_horizontally(790);
    let (w, h) = (scene.width, scene.height);
    let mut chart = ChartBuilder::on(&area)
        .caption("vortex flow, obstacles (ring: collision distance) and trajectories", ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(40)
        .build_cartesian_2d(-2.0..w + 2.0, -2.0..h + 2.0)?;
    chart.configure_mesh().disable_mesh().x_desc("x (m)").y_desc("y (m)").draw()?;

    // Flow speed, clipped at 2 m/s (the vessel's top speed) so that the cores do not wash
    // out the rest of the map.
    let cells = 150;
    let (dx, dy) = (w / cells as f64, h / cells as f64);
    let v_max = 2.0;
    chart.draw_series((0..cells * cells).map(|k| {
        let (i, j) = ((k % cells) as f64, (k / cells) as f64);
        let (x, y) = (i * dx, j * dy);
        let v = (scene.flow)(x + dx / 2.0, y + dy / 2.0);
        let speed = (v[0] * v[0] + v[1] * v[1]).sqrt();
        Rectangle::new([(x, y), (x + dx, y + dy)], viridis(speed / v_max).filled())
    }))?;
    // Arrows on a coarse grid, length proportional to the clipped speed.
    let step = 2.5;
    let mut arrows = Vec::new();
    let mut y = step / 2.0;
    while y < h {
        let mut x = step / 2.0;
        while x < w {
            let v = (scene.flow)(x, y);
            let speed = (v[0] * v[0] + v[1] * v[1]).sqrt();
            if speed > 1e-6 {
                let len = 1.1 * speed.min(v_max) / v_max + 0.3;
                let (ux, uy) = (v[0] / speed, v[1] / speed);
                let tip = (x + ux * len, y + uy * len);
                arrows.push(vec![(x, y), tip]);
                let (hx, hy) = (-ux * 0.35, -uy * 0.35);
                arrows.push(vec![tip, (tip.0 + hx - uy * 0.2, tip.1 + hy + ux * 0.2)]);
                arrows.push(vec![tip, (tip.0 + hx + uy * 0.2, tip.1 + hy - ux * 0.2)]);
            }
            x += step;
        }
        y += step;
    }
    chart.draw_series(arrows.into_iter().map(|pts| PathElement::new(pts, WHITE.mix(0.7).stroke_width(1))))?;
    // Obstacles, as filled circles in data units (a polygon, so that SVG and PNG agree).
    for obstacle in scene.obstacles {
        let poly: Vec<(f64, f64)> = (0..48)
            .map(|k| {
                let a = k as f64 / 48.0 * std::f64::consts::TAU;
                (obstacle.x + obstacle.r * a.cos(), obstacle.y + obstacle.r * a.sin())
            })
            .collect();
        chart.draw_series(std::iter::once(Polygon::new(poly, RGBColor(60, 60, 60).filled())))?;
        // Where the vessel's centre collides: obstacle radius + robot radius.
        let reach = obstacle.r + scene.robot_r;
        let ring: Vec<(f64, f64)> = (0..=48)
            .map(|k| {
                let a = k as f64 / 48.0 * std::f64::consts::TAU;
                (obstacle.x + reach * a.cos(), obstacle.y + reach * a.sin())
            })
            .collect();
        chart.draw_series(std::iter::once(PathElement::new(ring, RGBColor(60, 60, 60).mix(0.6).stroke_width(1))))?;
    }
    // Boundary of the map.
    chart.draw_series(std::iter::once(PathElement::new(
        vec![(0.0, 0.0), (w, 0.0), (w, h), (0.0, h), (0.0, 0.0)],
        BLACK.stroke_width(2),
    )))?;
    // Goal regions and starts.
    for (start, goal, colour) in &scene.ends {
        let r_goal = scene.goal_r;
        let ring: Vec<(f64, f64)> = (0..=48)
            .map(|k| {
                let a = k as f64 / 48.0 * std::f64::consts::TAU;
                (goal[0] + r_goal * a.cos(), goal[1] + r_goal * a.sin())
            })
            .collect();
        let (ring_colour, start_colour) = colour.map_or((RED, BLACK), |c| (c, c));
        chart.draw_series(std::iter::once(PathElement::new(ring, ring_colour.stroke_width(2))))?;
        chart.draw_series(std::iter::once(Circle::new((start[0], start[1]), 6, start_colour.filled())))?;
    }
    // Trajectories.
    for (k, track) in tracks.iter().enumerate() {
        let colour = PLANNER_COLOURS[k % PLANNER_COLOURS.len()];
        let pts: Vec<(f64, f64)> = track.points.iter().map(|p| (p[0], p[1])).collect();
        chart
            .draw_series(std::iter::once(PathElement::new(pts, colour.stroke_width(3))))?
            .label(track.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(3)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(SeriesLabelPosition::UpperLeft)
        .draw()?;

    // Colour bar.
    let mut cb = ChartBuilder::on(&bar)
        .margin_top(45)
        .margin_bottom(45)
        .margin_right(10)
        .y_label_area_size(0)
        .right_y_label_area_size(60)
        .build_cartesian_2d(0.0..1.0, 0.0..v_max)?;
    cb.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_desc("flow speed (m/s, clipped at 2)")
        .label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 14))
        .draw()?;
    cb.draw_series((0..100).map(|k| {
        let v = k as f64 / 100.0 * v_max;
        Rectangle::new([(0.0, v), (1.0, v + v_max / 100.0)], viridis(v / v_max).filled())
    }))?;
    root.present()?;
    Ok(())
}

/// A planner specification without its (long) weight path.
pub fn short_label(spec: &str) -> String {
    match spec.split_once(':') {
        Some((kind, rest)) => {
            let options: Vec<&str> = rest.split(',').skip(1).collect();
            if options.is_empty() { kind.to_owned() } else { format!("{kind} {}", options.join(" ")) }
        }
        None => spec.to_owned(),
    }
}

/// What Fig. 5 shows at one decision.
#[derive(Clone, Debug, PartialEq)]
pub struct DistributionPicture {
    /// The decision index (0-based action count).
    pub step: u32,
    /// The planner's phi at that state.
    pub phi: f32,
    /// Action chosen by the planner (its risk rule).
    pub action: usize,
    /// Action a greedy (phi = 1) IQN with the same taus would choose.
    pub greedy_action: usize,
    /// Q values under the planner's phi.
    pub q: [f32; N_ACTIONS],
    /// Q values at phi = 1 with the same taus.
    pub greedy_q: [f32; N_ACTIONS],
}

/// Replays the IQN planner's episode to decision `step` and draws the 9 return
/// distributions there (quantile value against tau, sorted), with the Q values.
pub fn render_distribution(
    scenario: &Scenario,
    planner: &LoadedPlanner,
    mode: Mode,
    index: u64,
    step: u32,
    out: &Path,
) -> Result<DistributionPicture, RenderError> {
    register_font()?;
    let mut world = World::from_scenario(scenario, mode).map_err(err)?;
    let mut iqn: IqnPlanner<'_> = planner
        .instantiate_iqn(index)
        .map_err(|_| RenderError(format!("--distribution needs an iqn: planner, got `{}`", planner.spec.text)))?;
    let mut observation = world.reset();
    for k in 0..step {
        let decision = iqn.decide(&CoreObservation::from_f64(&observation));
        let result = world.step(eddy_sim::action::action(decision.action.index()).map_err(err)?);
        if result.done() {
            return Err(RenderError(format!("the episode ended after {} actions, before decision {step}", k + 1)));
        }
        observation = result.observation;
    }
    let obs = CoreObservation::from_f64(&observation);
    let decision = iqn.decide(&obs);
    let quantiles = *iqn.quantiles();
    let taus = *iqn.taus();
    // What the embedding was fed: tau * phi for CVaR, beta(tau) for the other measures.
    let distorted = iqn.distorted_taus();
    let weights = planner.iqn_weights().ok_or_else(|| RenderError("no IQN weights".into()))?;
    let mut greedy =
        IqnPlanner::new(weights, eddy_core::Risk::Fixed(1.0), eddy_core::TauSource::Custom(taus)).map_err(err)?;
    let greedy_decision = greedy.decide(&obs);
    let picture = DistributionPicture {
        step,
        phi: decision.phi.unwrap_or(1.0),
        action: decision.action.index(),
        greedy_action: greedy_decision.action.index(),
        q: decision.q_values.unwrap_or([0.0; N_ACTIONS]),
        greedy_q: greedy_decision.q_values.unwrap_or([0.0; N_ACTIONS]),
    };
    let greedy_quantiles = *greedy.quantiles();
    let args = (&picture, &quantiles, &taus, &distorted, &greedy_quantiles);
    match out.extension().and_then(|e| e.to_str()) {
        Some("svg") => draw_distributions(&SVGBackend::new(out, (1000, 800)).into_drawing_area(), args),
        Some("png") => draw_distributions(&BitMapBackend::new(out, (1000, 800)).into_drawing_area(), args),
        _ => return Err(RenderError(format!("{}: the picture must end in .png or .svg", out.display()))),
    }
    .map_err(|e| RenderError(format!("{}: {e}", out.display())))?;
    Ok(picture)
}

const ACTION_NAMES: [&str; N_ACTIONS] =
    ["a-0.4 w-", "a-0.4 w0", "a-0.4 w+", "a0 w-", "a0 w0", "a0 w+", "a+0.4 w-", "a+0.4 w0", "a+0.4 w+"];

type Quantiles = [[f32; N_ACTIONS]; eddy_core::K];

fn draw_distributions<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    (picture, quantiles, taus, distorted, greedy_quantiles): (
        &DistributionPicture,
        &Quantiles,
        &[f32; eddy_core::K],
        &[f32; eddy_core::K],
        &Quantiles,
    ),
) -> Result<(), Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let title = format!(
        "decision {}: phi = {:.2} chooses {} (risk-aware); phi = 1 chooses {} (greedy)",
        picture.step, picture.phi, ACTION_NAMES[picture.action], ACTION_NAMES[picture.greedy_action]
    );
    let (head, body) = root.split_vertically(62);
    let (line1, line2) = head.split_vertically(34);
    line1.titled(&title, ("sans-serif", 20))?;
    line2.titled(
        "quantile functions Z(a, t): black/red at t = beta(tau) (tau * phi for CVaR; risk-aware Q = their mean), blue at t = tau (greedy)",
        ("sans-serif", 14),
    )?;
    let panels = body.split_evenly((3, 3));
    let all = quantiles.iter().chain(greedy_quantiles.iter()).flatten().copied();
    let (lo, hi) = all.fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), v| (l.min(v), h.max(v)));
    let pad = 0.05 * (hi - lo).max(1.0);
    for (a, panel) in panels.iter().enumerate() {
        let mut order: Vec<usize> = (0..taus.len()).collect();
        order.sort_by(|&i, &j| taus[i].total_cmp(&taus[j]));
        let scaled: Vec<(f64, f64)> =
            order.iter().map(|&j| (f64::from(quantiles[j][a]), f64::from(distorted[j]))).collect();
        let greedy: Vec<(f64, f64)> =
            order.iter().map(|&j| (f64::from(greedy_quantiles[j][a]), f64::from(taus[j]))).collect();
        let chosen = a == picture.action;
        let tag = match (chosen, a == picture.greedy_action) {
            (true, true) => " [both]",
            (true, false) => " [risk-aware]",
            (false, true) => " [greedy]",
            _ => "",
        };
        let mut chart = ChartBuilder::on(panel)
            .caption(
                format!("{}{tag}: Q {:.1}, greedy {:.1}", ACTION_NAMES[a], picture.q[a], picture.greedy_q[a]),
                ("sans-serif", 14),
            )
            .margin(6)
            .x_label_area_size(30)
            .y_label_area_size(34)
            .build_cartesian_2d(f64::from(lo - pad)..f64::from(hi + pad), 0.0..1.0)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(5)
            .y_labels(3)
            .x_desc("return")
            .y_desc("t")
            .label_style(("sans-serif", 11))
            .axis_desc_style(("sans-serif", 12))
            .draw()?;
        chart.draw_series(LineSeries::new(greedy, BLUE.mix(0.5).stroke_width(2)))?;
        let colour = if chosen { RED } else { BLACK };
        chart.draw_series(LineSeries::new(scaled.clone(), colour.stroke_width(2)))?;
        chart.draw_series(scaled.iter().map(|&p| Circle::new(p, 2, colour.filled())))?;
        chart.draw_series(std::iter::once(PathElement::new(
            vec![(f64::from(picture.q[a]), 0.0), (f64::from(picture.q[a]), 1.0)],
            colour.mix(0.6).stroke_width(1),
        )))?;
    }
    root.present()?;
    Ok(())
}
