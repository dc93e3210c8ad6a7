//! The paper's Fig. 5 for one recording.

use std::path::Path;

use ctcr_calib::{segment, Calibration, Settings};
use plotters::prelude::*;

use crate::error::{non_empty, same_len};
use crate::style::{
    caption_and_legend, model_curve, render_svg, vertical_line, write_svg, Entry, Marker,
};
use crate::PlotError;

/// Colour of the fitted f_cp.
const FCP: RGBColor = RGBColor(230, 160, 0);

/// The paper's Fig. 5 for one recording (normalised signal, fitted f_cp and
/// the section boundaries t_C) beside each pass's v(α) with its fitted model
/// and extremum.
///
/// Refused with [`PlotError::Empty`] when the recording or a pass has no
/// samples, and [`PlotError::Mismatch`] when a pass's angles and values
/// differ in number.
pub fn calibration_figure(
    cal: &Calibration,
    settings: &Settings,
    path: &Path,
) -> Result<(), PlotError> {
    write_svg(path, &render(cal, settings, path)?)
}

/// [`calibration_figure`] as an SVG document in memory (for inline use, e.g.
/// in an HTML report), refused for the same inputs.
pub fn calibration_svg(cal: &Calibration, settings: &Settings) -> Result<String, PlotError> {
    render(cal, settings, Path::new("the calibration figure"))
}

/// Checks the input and draws the figure; failures name `path`.
fn render(cal: &Calibration, settings: &Settings, path: &Path) -> Result<String, PlotError> {
    non_empty(path, cal.synced.time_s.len(), "the synchronised recording")?;
    same_len(
        path,
        cal.synced.time_s.len(),
        cal.synced.value.len(),
        "synchronised times and values",
    )?;
    for (k, pass) in cal.passes.iter().enumerate() {
        non_empty(path, pass.alpha_deg.len(), &format!("pass {}", k + 1))?;
        same_len(
            path,
            pass.alpha_deg.len(),
            pass.value.len(),
            &format!("pass {} angles and values", k + 1),
        )?;
    }
    render_svg(path, (1500, 500), |root| {
        let panels = root.split_evenly((1, 3));
        segmentation_panel(cal, &panels[0])?;
        for (k, pass) in cal.passes.iter().enumerate() {
            pass_panel(cal, settings, k, pass, &panels[k + 1])?;
        }
        Ok(())
    })
}

/// S-9: the normalised recording, f_cp and the four section boundaries.
fn segmentation_panel(cal: &Calibration, area: &crate::style::Area) -> Result<(), String> {
    let norm = cal.normalisation;
    let seg = &cal.segmentation;
    let plot = caption_and_legend(
        area,
        "S-9 segmentation (normalised)",
        &[
            Entry::new("data", Marker::Dot(RED)),
            Entry::new("f_cp", Marker::Line(FCP)),
            Entry::new("t_C", Marker::Line(GREEN)),
        ],
    )?;
    let mut chart = ChartBuilder::on(&plot)
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(0.0..1.0, -0.05..1.05)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("t (normalised)")
        .y_desc("v (normalised)")
        .draw()
        .map_err(|e| e.to_string())?;
    let pts = cal
        .synced
        .time_s
        .iter()
        .zip(&cal.synced.value)
        .map(|(&t, &v)| (norm.t(t), (v - norm.v0) / norm.v_span));
    chart
        .draw_series(pts.map(|p| Circle::new(p, 1, RED.mix(0.6).filled())))
        .map_err(|e| e.to_string())?;
    let curve = (0..=1000).map(|k| {
        let t = k as f64 / 1000.0;
        (t, segment::f_cp(t, &seg.params, seg.t_r, None))
    });
    chart
        .draw_series(LineSeries::new(curve, FCP.stroke_width(2)))
        .map_err(|e| e.to_string())?;
    for &tc in &seg.params.t_c {
        chart
            .draw_series(LineSeries::new(
                vec![(tc, -0.05), (tc, 1.05)],
                GREEN.stroke_width(1),
            ))
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// S-10: one pass's v(α), the fitted model and its extremum.
fn pass_panel(
    cal: &Calibration,
    settings: &Settings,
    k: usize,
    pass: &ctcr_calib::PassFit,
    area: &crate::style::Area,
) -> Result<(), String> {
    let (amin, amax) = pass
        .alpha_deg
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
    let (vmin, vmax) = pass
        .value
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
    let alpha = padded_range(amin, amax, 0.0);
    let v = padded_range(vmin, vmax, 0.05);
    let name = if k == 0 { "α_cl" } else { "α_cr" };
    let caption = format!(
        "S-10 pass {} ({name} = {:.4}°)",
        k + 1,
        pass.alpha_extremum_deg
    );
    let plot = caption_and_legend(
        area,
        &caption,
        &[
            Entry::new("samples", Marker::Dot(BLUE)),
            Entry::new("model", Marker::Line(RED)),
            Entry::new(name, Marker::Line(MAGENTA)),
        ],
    )?;
    let mut chart = ChartBuilder::on(&plot)
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(55)
        .build_cartesian_2d(alpha, v.clone())
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("α (deg)")
        .y_desc(format!("{} signal ({})", cal.sensor, cal.sensor.unit()))
        .draw()
        .map_err(|e| e.to_string())?;
    chart
        .draw_series(
            pass.alpha_deg
                .iter()
                .zip(&pass.value)
                .map(|(&a, &v)| Circle::new((a, v), 2, BLUE.mix(0.6).filled())),
        )
        .map_err(|e| e.to_string())?;
    let model = settings.model();
    let curve = model_curve(&*model, &pass.p, (amin, amax), 400);
    chart
        .draw_series(LineSeries::new(curve, RED.stroke_width(1)))
        .map_err(|e| e.to_string())?;
    vertical_line(
        &mut chart,
        pass.alpha_extremum_deg,
        &v,
        MAGENTA.stroke_width(1),
    )
}

/// `lo..hi` widened by `pad` of its span on each side, and to at least a
/// thousandth of its magnitude (or 0.001 near zero): a pass of a single
/// sample has no span, and plotters cannot place ticks on an empty range.
pub(crate) fn padded_range(lo: f64, hi: f64, pad: f64) -> std::ops::Range<f64> {
    let min_span = 1e-3 * lo.abs().max(hi.abs()).max(1.0);
    let span = (hi - lo).max(min_span);
    let mid = 0.5 * (lo + hi);
    let half = 0.5 * span * (1.0 + 2.0 * pad);
    (mid - half)..(mid + half)
}
