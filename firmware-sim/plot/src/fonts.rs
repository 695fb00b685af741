//! The font of every picture: plotters' ab_glyph text backend has no system font lookup, so
//! every picture of eddy registers a TrueType font first: [`register_font`], once per process.

use plotters::style::FontStyle;

/// The font paths tried after `EDDY_FONT`.
pub const FONT_PATHS: [&str; 4] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

/// Registers a TrueType font as plotters' "sans-serif": the file `EDDY_FONT` names, else the
/// first of [`FONT_PATHS`] that loads. Done once per process; later calls return the first
/// call's answer. The error says what to install.
pub fn register_font() -> Result<(), String> {
    static DONE: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    DONE.get_or_init(|| {
        let env = std::env::var("EDDY_FONT").unwrap_or_default();
        let candidates: Vec<&str> = std::iter::once(env.as_str()).chain(FONT_PATHS).filter(|p| !p.is_empty()).collect();
        for path in &candidates {
            if let Ok(bytes) = std::fs::read(path) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return Ok(());
                }
            }
        }
        Err(format!(
            "no TrueType font found (tried {candidates:?}): install fonts-dejavu-core or set EDDY_FONT=/path/to/font.ttf"
        ))
    })
    .clone()
}
