//! # eddy-plot: eddy's pictures
//!
//! - [`fonts`]: plotters' ab_glyph text backend has no system font lookup, so every picture
//!   (`eddy-sim render`, `eddy-sim risk-figure`, `eddy-train curves`) registers a TrueType
//!   font first: [`register_font`], once per process.
//! - [`render`]: the paper's Fig. 1 (trajectories over the flow field, [`render::field_rgb`]
//!   the flow's colour map, which the Python package draws too) and Fig. 5 (return
//!   distributions at one IQN decision).
//! - [`grid_figure`]: `eddy-sim grid`'s heatmaps (one metric of one planner over two axes, the
//!   values printed, one colour scale for all planners) and curves against one axis.
//! - [`risk_figure`]: the distorted fraction sets of risk rules (RESULTS.md section 4).
//! - [`multi_figure`]: many vessels: one episode's trajectories over the flow field, and
//!   success per schedule for every planner.

pub mod fonts;
pub mod grid_figure;
pub mod multi_figure;
pub mod render;
pub mod risk_figure;

pub use fonts::{FONT_PATHS, register_font};
