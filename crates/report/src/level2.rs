//! The Level-2 figure: each pose's tip error with the nominal robot and with
//! the identified one, on a log scale (held-out poses as triangles).

use std::path::Path;

use ctcr_level2::IdentifyReport;
use plotters::prelude::*;

use crate::error::non_empty;
use crate::style::{caption_and_legend, log_tick, render_svg, write_svg, Entry, Marker};
use crate::PlotError;

/// Tip errors with the nominal robot.
const BEFORE: RGBColor = RGBColor(200, 40, 40);
/// Tip errors with the identified robot.
const AFTER: RGBColor = RGBColor(30, 90, 200);
/// Errors below this are drawn at it (a log axis has no zero), mm.
const FLOOR_MM: f64 = 1e-4;

/// The tip errors of `report` as SVG text. Refused with
/// [`PlotError::Empty`] when no pose has a finite error.
pub fn tip_error_svg(report: &IdentifyReport) -> Result<String, PlotError> {
    tip_error_svg_for(report, Path::new("the tip error figure"))
}

/// [`tip_error_svg`] with failures named after `label`.
fn tip_error_svg_for(report: &IdentifyReport, label: &Path) -> Result<String, PlotError> {
    let points: Vec<(f64, f64, f64, bool)> = report
        .tip_errors
        .iter()
        .filter(|t| t.before_mm.is_finite() && t.after_mm.is_finite())
        .map(|t| (t.pose as f64, t.before_mm, t.after_mm, t.held_out))
        .collect();
    non_empty(label, points.len(), "the poses with a finite tip error")?;
    let values = || points.iter().flat_map(|p| [p.1, p.2]);
    let lo = values().fold(f64::INFINITY, f64::min).max(FLOOR_MM) / 2.0;
    let hi = values().fold(0.0, f64::max).max(lo * 4.0) * 2.0;
    let xmax = points.iter().map(|p| p.0).fold(1.0, f64::max) + 1.0;
    let mut entries = vec![
        Entry::new(
            format!(
                "before, nominal robot (RMS {:.3} mm)",
                report.tip_rms_before_mm
            ),
            Marker::Dot(BEFORE),
        ),
        Entry::new(
            format!("after, identified (RMS {:.3} mm)", report.tip_rms_after_mm),
            Marker::Dot(AFTER),
        ),
    ];
    if let (Some(b), Some(a)) = (
        report.holdout_tip_rms_before_mm,
        report.holdout_tip_rms_after_mm,
    ) {
        entries.push(Entry::new(
            format!("held out (triangles): RMS {b:.3} → {a:.3} mm"),
            Marker::Line(RGBColor(90, 90, 90)),
        ));
    }
    render_svg(label, (900, 460), |root| {
        let plot = caption_and_legend(root, "Tip error per pose", &entries)?;
        let mut chart = ChartBuilder::on(&plot)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(64)
            .build_cartesian_2d(0f64..xmax, (lo..hi).log_scale())
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("pose")
            .y_desc("tip error (mm)")
            .y_label_formatter(&log_tick)
            .draw()
            .map_err(|e| e.to_string())?;
        for (colour, pick) in [(BEFORE, 1usize), (AFTER, 2)] {
            let at = |p: &(f64, f64, f64, bool)| {
                let v = if pick == 1 { p.1 } else { p.2 };
                (p.0, v.max(lo))
            };
            chart
                .draw_series(
                    points
                        .iter()
                        .filter(|p| !p.3)
                        .map(|p| Circle::new(at(p), 4, colour.filled())),
                )
                .map_err(|e| e.to_string())?;
            chart
                .draw_series(
                    points
                        .iter()
                        .filter(|p| p.3)
                        .map(|p| TriangleMarker::new(at(p), 6, colour.filled())),
                )
                .map_err(|e| e.to_string())?;
        }
        Ok(())
    })
}

/// [`tip_error_svg`] written to `path` (`.svg`).
pub fn tip_error_figure(path: &Path, report: &IdentifyReport) -> Result<(), PlotError> {
    let svg = tip_error_svg_for(report, path)?;
    write_svg(path, &svg)
}
