//! Shared plotting setup (plotters, bitmap backend). The font is embedded so that plots
//! render the same on a machine without any font installed.

use std::sync::Once;

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Registers the embedded DejaVu Sans as plotters' "sans-serif" (all styles). Idempotent.
pub fn register_fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        use plotters::style::FontStyle;
        for style in [FontStyle::Normal, FontStyle::Bold, FontStyle::Italic, FontStyle::Oblique] {
            // Only fails on an unparsable font, which the embedded one is not.
            let _ = plotters::style::register_font("sans-serif", style, FONT);
        }
    });
}

/// Colour of each class in every figure: background grey, wheelchair blue, walker green, person red.
pub fn class_colour(class: usize) -> plotters::style::RGBColor {
    use plotters::style::RGBColor;
    [RGBColor(128, 128, 128), RGBColor(31, 119, 180), RGBColor(44, 160, 44), RGBColor(214, 39, 40)][class.min(3)]
}
