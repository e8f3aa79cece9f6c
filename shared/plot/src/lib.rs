//! Pictures: one frame's scan, labels and detections ([`render`]) and precision-recall curves
//! ([`eval_plot`]), drawn with plotters and an embedded font ([`plot`]).

pub mod eval_plot;
pub mod plot;
pub mod render;
