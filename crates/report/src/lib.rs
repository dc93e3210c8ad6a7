//! SVG figures for ctcr results, drawn with `plotters`' SVG backend, which
//! writes text as SVG `<text>` and needs no system fonts.

use std::path::Path;

use ctcr_calib::{segment, Calibration, Settings};
use plotters::prelude::*;

/// A figure could not be drawn or written.
#[derive(Debug, thiserror::Error)]
#[error("cannot draw {path}: {detail}")]
pub struct PlotError {
    /// Output path.
    pub path: String,
    /// What went wrong.
    pub detail: String,
}

fn err(path: &Path, e: impl std::fmt::Display) -> PlotError {
    PlotError {
        path: path.display().to_string(),
        detail: e.to_string(),
    }
}

/// The paper's Fig. 5 for one recording (normalised signal, fitted f_cp and
/// the section boundaries t_C) beside each pass's v(α) with its fitted model
/// and extremum.
pub fn calibration_figure(
    cal: &Calibration,
    settings: &Settings,
    path: &Path,
) -> Result<(), PlotError> {
    let root = SVGBackend::new(path, (1500, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let panels = root.split_evenly((1, 3));
    let norm = cal.normalisation;
    let seg = &cal.segmentation;
    {
        let mut chart = ChartBuilder::on(&panels[0])
            .caption("S-9 segmentation (normalised)", ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(45)
            .build_cartesian_2d(0.0..1.0, -0.05..1.05)
            .map_err(|e| err(path, e))?;
        chart
            .configure_mesh()
            .x_desc("t (normalised)")
            .y_desc("v (normalised)")
            .draw()
            .map_err(|e| err(path, e))?;
        let pts = cal
            .synced
            .time_s
            .iter()
            .zip(&cal.synced.value)
            .map(|(&t, &v)| (norm.t(t), (v - norm.v0) / norm.v_span));
        chart
            .draw_series(pts.map(|p| Circle::new(p, 1, RED.mix(0.6).filled())))
            .map_err(|e| err(path, e))?
            .label("data")
            .legend(|(x, y)| Circle::new((x + 10, y), 3, RED.filled()));
        let curve = (0..=1000).map(|k| {
            let t = k as f64 / 1000.0;
            (t, segment::f_cp(t, &seg.params, seg.t_r, None))
        });
        chart
            .draw_series(LineSeries::new(
                curve,
                RGBColor(230, 160, 0).stroke_width(2),
            ))
            .map_err(|e| err(path, e))?
            .label("f_cp")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RGBColor(230, 160, 0)));
        for &tc in &seg.params[..4] {
            chart
                .draw_series(LineSeries::new(
                    vec![(tc, -0.05), (tc, 1.05)],
                    GREEN.stroke_width(1),
                ))
                .map_err(|e| err(path, e))?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(path, e))?;
    }
    let model = settings.model();
    for (k, pass) in cal.passes.iter().enumerate() {
        let (amin, amax) = pass
            .alpha_deg
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
        let (vmin, vmax) = pass
            .value
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
        let pad = 0.05 * (vmax - vmin).max(1e-12);
        let name = if k == 0 { "α_cl" } else { "α_cr" };
        let mut chart = ChartBuilder::on(&panels[k + 1])
            .caption(
                format!(
                    "S-10 pass {} ({name} = {:.4}°)",
                    k + 1,
                    pass.alpha_extremum_deg
                ),
                ("sans-serif", 18),
            )
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(amin..amax.max(amin + 1e-9), (vmin - pad)..(vmax + pad))
            .map_err(|e| err(path, e))?;
        chart
            .configure_mesh()
            .x_desc("α (deg)")
            .y_desc(format!("{} signal ({})", cal.sensor, cal.sensor.unit()))
            .draw()
            .map_err(|e| err(path, e))?;
        chart
            .draw_series(
                pass.alpha_deg
                    .iter()
                    .zip(&pass.value)
                    .map(|(&a, &v)| Circle::new((a, v), 2, BLUE.mix(0.6).filled())),
            )
            .map_err(|e| err(path, e))?;
        let mut g = vec![0.0; model.num_params()];
        let curve = (0..=400).map(|i| {
            let a = amin + (amax - amin) * i as f64 / 400.0;
            (a, model.eval(a.to_radians(), &pass.p, &mut g))
        });
        chart
            .draw_series(LineSeries::new(curve, RED.stroke_width(1)))
            .map_err(|e| err(path, e))?;
        let a0 = pass.alpha_extremum_deg;
        chart
            .draw_series(LineSeries::new(
                vec![(a0, vmin - pad), (a0, vmax + pad)],
                MAGENTA.stroke_width(1),
            ))
            .map_err(|e| err(path, e))?;
    }
    root.present().map_err(|e| err(path, e))?;
    Ok(())
}
