//! Drawing one frame of a sequence: scan returns in the DROW x/y frame (x right, y forward),
//! the frame's labels as circles of their class radius (the association radii of
//! Sec. III-B: wheelchair 0.6 m, walker 0.4 m, person 0.35 m) and detections as crosses with
//! their class colour and score. Used to compare simulated scans with real recordings.

use crate::plot::{class_colour, register_fonts};
use drow_core::dataset::{Class, Sequence};
use drow_core::detections::Detection;
use drow_core::error::{Error, Result};
use drow_core::geometry::rphi_to_xy;
use drow_core::sensor::is_no_return;
use drow_core::targets::ClassRadii;
use plotters::prelude::*;
use std::path::Path;

/// How a frame is drawn.
#[derive(Clone, Debug)]
pub struct RenderOptions {
    /// Image size in pixels.
    pub size: (u32, u32),
    /// Half-width of the view in metres; `None` fits the returns (up to the sensor's range).
    pub extent_m: Option<f64>,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions { size: (1000, 800), extent_m: None }
    }
}

fn draw_error(out: &Path, e: impl std::fmt::Display) -> Error {
    Error::format(out, format!("drawing failed: {e}"))
}

/// Renders scan `row` of `seq` into the PNG `out`. Only the detections of that frame
/// (same sequence name and `seq`) are drawn.
pub fn render_frame(seq: &Sequence, row: usize, detections: &[Detection], out: &Path, opts: &RenderOptions) -> Result<()> {
    let scan = seq.scans.get(row).ok_or_else(|| {
        Error::Invalid(format!("frame {row} is out of range: {} has {} scans", seq.prefix.display(), seq.scans.len()))
    })?;
    let points: Vec<(f64, f64)> = scan
        .ranges
        .iter()
        .enumerate()
        .filter(|(_, r)| !is_no_return(**r))
        .map(|(i, &r)| rphi_to_xy(r as f64, seq.sensor.beam_angle(i)))
        .collect();
    let labels: Vec<(Class, (f64, f64))> = seq
        .labels_at(row)
        .map(|l| l.iter().map(|(c, (r, phi))| (c, rphi_to_xy(r, phi))).collect())
        .unwrap_or_default();
    let frame_dets: Vec<&Detection> =
        detections.iter().filter(|d| d.sequence == seq.name && d.seq == scan.seq).collect();

    let (x_range, y_range) = view(&points, &labels, seq.sensor.max_range_m, opts);

    register_fonts();
    let root = BitMapBackend::new(out, opts.size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| draw_error(out, e))?;
    let labelled = if seq.labels_at(row).is_some() { "labelled" } else { "unlabelled" };
    let caption = format!(
        "{}  row {row}  seq {}  t={:.2}s  {} ({} beams)  {labelled}",
        seq.name, scan.seq, scan.time, seq.sensor.name, seq.sensor.n_beams
    );
    let mut chart = ChartBuilder::on(&root)
        .caption(caption, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(44)
        .build_cartesian_2d(x_range.0..x_range.1, y_range.0..y_range.1)
        .map_err(|e| draw_error(out, e))?;
    chart
        .configure_mesh()
        .x_desc("x [m] (right)")
        .y_desc("y [m] (forward)")
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(|e| draw_error(out, e))?;

    let grey = RGBColor(40, 40, 40);
    chart
        .draw_series(points.iter().map(|&p| Circle::new(p, 2, grey.filled())))
        .map_err(|e| draw_error(out, e))?;
    // The sensor: a small triangle pointing forward.
    chart
        .draw_series(std::iter::once(Polygon::new(vec![(0.0, 0.25), (-0.15, -0.1), (0.15, -0.1)], BLACK.mix(0.6).filled())))
        .map_err(|e| draw_error(out, e))?;

    for &(class, (x, y)) in &labels {
        let colour = class_colour(class.index());
        let r = ClassRadii::default().of(class);
        let ring: Vec<(f64, f64)> = (0..=48)
            .map(|k| {
                let a = k as f64 / 48.0 * std::f64::consts::TAU;
                (x + r * a.cos(), y + r * a.sin())
            })
            .collect();
        chart
            .draw_series(std::iter::once(PathElement::new(ring, colour.stroke_width(2))))
            .map_err(|e| draw_error(out, e))?;
    }

    for d in &frame_dets {
        let class = Class::likeliest_foreground(&d.probs).index();
        let score = d.probs[class];
        let colour = class_colour(class);
        let s = 0.15;
        for seg in [[(d.x - s, d.y - s), (d.x + s, d.y + s)], [(d.x - s, d.y + s), (d.x + s, d.y - s)]] {
            chart
                .draw_series(std::iter::once(PathElement::new(seg.to_vec(), colour.stroke_width(3))))
                .map_err(|e| draw_error(out, e))?;
        }
        chart
            .draw_series(std::iter::once(Text::new(
                format!("{score:.2}"),
                (d.x + s, d.y + s),
                ("sans-serif", 13).into_font().color(&colour),
            )))
            .map_err(|e| draw_error(out, e))?;
    }

    // Legend: the class colours and what the marks mean.
    let legend = [
        (Class::Person, "person (label: circle r=0.35 m)"),
        (Class::Walker, "walker (r=0.4 m)"),
        (Class::Wheelchair, "wheelchair (r=0.6 m)"),
    ];
    for (k, (class, text)) in legend.iter().enumerate() {
        let y = 60 + 18 * k as i32;
        root.draw(&Text::new(*text, (70, y), ("sans-serif", 14).into_font().color(&class_colour(class.index()))))
            .map_err(|e| draw_error(out, e))?;
    }
    let note = format!("{} returns, {} labels, {} detections (x = detection)", points.len(), labels.len(), frame_dets.len());
    root.draw(&Text::new(note, (70, 60 + 18 * 3), ("sans-serif", 14).into_font().color(&grey)))
        .map_err(|e| draw_error(out, e))?;
    root.present().map_err(|e| draw_error(out, e))?;
    Ok(())
}

/// The foreground class with the highest probability, and that probability.
/// The x and y ranges of the view, with equal scale on both axes.
fn view(points: &[(f64, f64)], labels: &[(Class, (f64, f64))], max_range: f64, opts: &RenderOptions) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) = (-1.0f64, 1.0f64, -0.5f64, 1.0f64);
    let limit = opts.extent_m.unwrap_or(max_range.min(15.0));
    for &(x, y) in points.iter().chain(labels.iter().map(|(_, p)| p)) {
        if x.abs() <= limit && y.abs() <= limit {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if let Some(e) = opts.extent_m {
        (x0, x1, y0, y1) = (-e, e, y0.max(-e), e);
    }
    let pad = 0.5;
    let (mut x0, mut x1, mut y0, mut y1) = (x0 - pad, x1 + pad, y0 - pad, y1 + pad);
    // Equal metres per pixel: widen the narrower axis around its centre.
    let (w, h) = ((opts.size.0 as f64 - 80.0).max(1.0), (opts.size.1 as f64 - 90.0).max(1.0));
    let scale = ((x1 - x0) / w).max((y1 - y0) / h);
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    (x0, x1) = (cx - scale * w / 2.0, cx + scale * w / 2.0);
    (y0, y1) = (cy - scale * h / 2.0, cy + scale * h / 2.0);
    ((x0, x1), (y0, y1))
}

#[cfg(test)]
mod tests {
    use drow_core::dataset::{FrameLabels, Scan};
    use drow_core::sensor::SensorProfile;
    use super::*;

    #[test]
    fn renders_a_png_and_rejects_a_bad_row() {
        let mut sensor = SensorProfile::drow_s300();
        sensor.n_beams = 5;
        let scan = Scan { seq: 7, time: 0.5, ranges: vec![1.0, 2.0, 29.96, 2.5, 3.0] };
        let mut labels = std::collections::BTreeMap::new();
        labels.insert(7, FrameLabels { persons: vec![(2.0, 0.1)], ..Default::default() });
        let seq = Sequence { name: "s".into(), prefix: "s".into(), sensor, scans: vec![scan], labels, odom: None };
        let det = Detection { sequence: "s".into(), seq: 7, x: 0.0, y: 2.0, probs: [0.1, 0.0, 0.0, 0.9], votes: None };
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("f.png");
        render_frame(&seq, 0, &[det], &out, &RenderOptions::default()).unwrap();
        let bytes = std::fs::read(&out).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        let e = render_frame(&seq, 3, &[], &out, &RenderOptions::default()).unwrap_err().to_string();
        assert!(e.contains("frame 3") && e.contains("1 scans"), "{e}");
    }

    #[test]
    fn view_keeps_equal_scale() {
        let ((x0, x1), (y0, y1)) = view(&[(5.0, 1.0), (-2.0, 8.0)], &[], 30.0, &RenderOptions::default());
        let opts = RenderOptions::default();
        let sx = (x1 - x0) / (opts.size.0 as f64 - 80.0);
        let sy = (y1 - y0) / (opts.size.1 as f64 - 90.0);
        assert!((sx - sy).abs() < 1e-9 && x0 < -2.0 && x1 > 5.0 && y1 > 8.0);
    }
}
