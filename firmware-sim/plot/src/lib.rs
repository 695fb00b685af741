//! # eddy-plot: eddy's pictures
//!
//! - [`fonts`]: plotters' ab_glyph text backend has no system font lookup, so every picture
//!   (`eddy-sim render`, `eddy-sim risk-figure`, `eddy-train curves`) registers a TrueType
//!   font first: [`register_font`], once per process.
//! - [`render`]: the paper's Fig. 1 (trajectories over the flow field, [`render::field_rgb`]
//!   the flow's colour map, which the Python package draws too) and Fig. 5 (return
//!   distributions at one IQN decision).
//! - [`risk_figure`]: the distorted fraction sets of risk rules (RESULTS.md section 4).

pub mod fonts;
pub mod render;
pub mod risk_figure;

pub use fonts::{FONT_PATHS, register_font};
