//! Precision-recall figure in the style of the paper's: precision over recall in percent,
//! one curve per class plus the class-agnostic one, AUC in the legend, one panel per radius.

use crate::plot::{class_colour, register_fonts};
use drow_core::error::{Error, Result};
use drow_core::eval::{EvalReport, Scope};
use plotters::prelude::*;
use std::path::Path;

/// Size of one panel, pixels.
const PANEL: (u32, u32) = (640, 600);

fn colour(scope: Scope) -> RGBColor {
    match scope {
        Scope::Class(c) => class_colour(c.index()),
        Scope::Agnostic => BLACK,
    }
}

/// Writes the curves of `report` as a PNG to `path`.
pub fn plot_pr(report: &EvalReport, path: &Path) -> Result<()> {
    register_fonts();
    let fail = |e: &dyn std::fmt::Display| Error::format(path, format!("cannot draw the precision-recall plot: {e}"));
    let panels = report.radii.len().max(1) as u32;
    let root = BitMapBackend::new(path, (PANEL.0 * panels, PANEL.1)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(&e))?;
    for (area, radius) in root.split_evenly((1, panels as usize)).iter().zip(&report.radii) {
        let mut chart = ChartBuilder::on(area)
            .caption(format!("Precision-recall, matching radius {} m", radius.radius), ("sans-serif", 20))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(55)
            .build_cartesian_2d(0f64..100f64, 0f64..100f64)
            .map_err(|e| fail(&e))?;
        chart
            .configure_mesh()
            .x_desc("Recall [%]")
            .y_desc("Precision [%]")
            .label_style(("sans-serif", 14))
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_label_formatter(&|v| format!("{v:.0}"))
            .light_line_style(RGBColor(238, 238, 238))
            .draw()
            .map_err(|e| fail(&e))?;
        let grey = RGBColor(160, 160, 160);
        chart
            .draw_series(DashedLineSeries::new([(0.0, 0.0), (100.0, 100.0)], 6, 4, grey.stroke_width(1)))
            .map_err(|e| fail(&e))?;
        for s in radius.scopes.iter().filter(|s| s.metrics.auc.is_some()) {
            let c = colour(s.scope);
            let points = s.curve.recall.iter().zip(&s.curve.precision).map(|(&r, &p)| (100.0 * r, 100.0 * p));
            let label = format!(
                "{} (AUC {:.1}%, F1 {:.1}%, EER {:.1}%)",
                s.scope.name(),
                100.0 * s.metrics.auc.unwrap_or(0.0),
                100.0 * s.metrics.peak_f1.unwrap_or(0.0),
                100.0 * s.metrics.eer.unwrap_or(0.0)
            );
            // The agnostic curve often lies on a class's: dashed, so both stay visible.
            let drawn = if s.scope == Scope::Agnostic {
                chart.draw_series(DashedLineSeries::new(points, 8, 5, c.stroke_width(2)))
            } else {
                chart.draw_series(LineSeries::new(points, c.stroke_width(2)))
            };
            drawn
                .map_err(|e| fail(&e))?
                .label(label)
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerLeft)
            .label_font(("sans-serif", 14))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| fail(&e))?;
    }
    root.present().map_err(|e| fail(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use drow_core::eval::{pr_curve, Label, RadiusResult, ScopeResult, Scored};
    use super::*;

    #[test]
    fn writes_a_png() {
        let labels: Vec<Label> = (0..20).map(|f| Label { frame: f, x: 0.0, y: 1.0 }).collect();
        let dets: Vec<Scored> = (0..30).map(|i| Scored { frame: i % 20, x: 0.0, y: 1.0 + (i / 20) as f64, score: 1.0 / (1.0 + i as f64) }).collect();
        let curve = pr_curve(&dets, &labels, 0.5);
        let scopes = Scope::ALL.iter().map(|&scope| ScopeResult { scope, metrics: curve.metrics(), curve: curve.clone() }).collect();
        let report = EvalReport { labelled_frames: 20, ignored_detections: 0, detections: dets.iter().map(|d| (d.frame, d.x, d.y)).collect(), radii: vec![RadiusResult { radius: 0.5, scopes }] };
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("pr.png");
        plot_pr(&report, &p).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        assert!(bytes.len() > 5000, "a drawn figure, not a blank one ({} bytes)", bytes.len());
        let e = plot_pr(&report, &dir.path().join("missing/dir/pr.png")).unwrap_err().to_string();
        assert!(e.contains("pr.png"), "{e}");
    }
}
