//! The multi-vessel pictures (issue 30): the authors' trajectory figure (every vessel of one
//! episode over the flow field, each with its start and goal ring in its colour) and success
//! per schedule for every planner (with 95 % intervals).

use std::path::Path;

use plotters::prelude::*;

use eddy_sim::multi::{
    MULTI_MAX_ACTIONS, MultiEpisode, MultiLoadedPlanner, MultiScenario, MultiWorld, run_multi_episode,
};
use eddy_sim::world::{Mode, flow_at};

use crate::grid_figure::{Curve, curves};
use crate::render::{FIELD_SIZE, PLANNER_COLOURS, RenderError, Scene, Track, draw_scene, register_font};

/// Runs `planner` on `scenario` (episode number `index`, for random fractions) and draws
/// every vessel's trajectory over the flow field into `out` (.png or .svg). Returns the
/// episode.
pub fn render_multi(
    scenario: &MultiScenario,
    planner: &MultiLoadedPlanner,
    mode: Mode,
    index: u64,
    out: &Path,
) -> Result<MultiEpisode, RenderError> {
    register_font()?;
    let mut world = MultiWorld::from_scenario(scenario, mode).map_err(|e| RenderError(e.to_string()))?;
    let mut p = planner.instantiate(index).map_err(|e| RenderError(e.to_string()))?;
    let episode = run_multi_episode(&mut world, p.as_mut(), MULTI_MAX_ACTIONS);
    let env = &scenario.env;
    let flow = |x: f64, y: f64| flow_at(&env.cores, env.core_radius, x, y);
    let colour = |k: usize| PLANNER_COLOURS[k % PLANNER_COLOURS.len()];
    let scene = Scene {
        flow: &flow,
        width: env.width,
        height: env.height,
        obstacles: &env.obstacles,
        robot_r: scenario.vessels.first().map_or(0.8, |v| v.r),
        goal_r: scenario.vessels.first().map_or(2.0, |v| v.goal_dis),
        ends: scenario.vessels.iter().enumerate().map(|(k, v)| (v.start, v.goal, Some(colour(k)))).collect(),
    };
    let tracks: Vec<Track<'_>> = episode
        .trajectories
        .iter()
        .zip(&episode.vessels)
        .enumerate()
        .map(|(k, (points, v))| Track {
            label: format!("vessel {k} ({}, {} actions)", v.outcome.name(), v.steps),
            points,
        })
        .collect();
    match out.extension().and_then(|e| e.to_str()) {
        Some("svg") => draw_scene(&SVGBackend::new(out, FIELD_SIZE).into_drawing_area(), &scene, &tracks),
        Some("png") => draw_scene(&BitMapBackend::new(out, FIELD_SIZE).into_drawing_area(), &scene, &tracks),
        _ => return Err(RenderError(format!("{}: the picture must end in .png or .svg", out.display()))),
    }
    .map_err(|e| RenderError(format!("{}: {e}", out.display())))?;
    Ok(episode)
}

/// One planner's line of [`success_by_schedule`]: its label and, per schedule, (vessels,
/// successes, episodes).
pub type SuccessRow = (String, Vec<(usize, usize, usize)>);

/// Success (every vessel at its goal) against the number of vessels, one curve per planner.
pub fn success_by_schedule(rows: &[SuccessRow], out: &Path) -> Result<(), RenderError> {
    let list: Vec<Curve> = rows
        .iter()
        .map(|(label, points)| Curve {
            label: label.clone(),
            points: points
                .iter()
                .map(|&(vessels, k, n)| {
                    let (lo, hi) = eddy_sim::protocol::wilson95(k, n);
                    (vessels as f64, k as f64 / n.max(1) as f64, lo, hi)
                })
                .collect(),
        })
        .collect();
    curves(
        "success per schedule (every vessel at its goal), 95 % intervals",
        "vessels (cores, obstacles: one more)",
        "success",
        (0.0, 1.0),
        &list,
        out,
    )
}
