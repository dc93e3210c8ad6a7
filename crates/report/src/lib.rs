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

/// Series colours, in order.
const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// Like the paper's Fig. 8: σ of each series per tube on a log scale with
/// its confidence interval as whiskers.
pub fn reproducibility_figure(
    stats: &[ctcr_calib::stats::SeriesStats],
    path: &Path,
) -> Result<(), PlotError> {
    let mut series: Vec<&str> = Vec::new();
    let mut tubes: Vec<usize> = Vec::new();
    for s in stats {
        if !series.contains(&s.series.as_str()) {
            series.push(&s.series);
        }
        if !tubes.contains(&s.tube) {
            tubes.push(s.tube);
        }
    }
    let lo = stats
        .iter()
        .map(|s| s.ci_low_deg)
        .filter(|v| *v > 0.0)
        .fold(f64::INFINITY, f64::min);
    let hi = stats.iter().map(|s| s.ci_high_deg).fold(0.0, f64::max);
    let (lo, hi) = if lo.is_finite() && hi > 0.0 {
        (lo / 2.0, hi * 2.0)
    } else {
        (1e-4, 1.0)
    };
    let root = SVGBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Reproducibility σ per tube (whiskers: confidence interval)",
            ("sans-serif", 18),
        )
        .margin(15)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(0.5..(tubes.len() as f64 + 0.5), (lo..hi).log_scale())
        .map_err(|e| err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("tube")
        .y_desc("σ (deg)")
        .x_labels(tubes.len())
        .x_label_formatter(&|x| format!("{}", x.round() as i64))
        .draw()
        .map_err(|e| err(path, e))?;
    let w = 0.6 / series.len().max(1) as f64;
    for (k, name) in series.iter().enumerate() {
        let c = PALETTE[k % PALETTE.len()];
        let pts: Vec<(f64, &ctcr_calib::stats::SeriesStats)> = stats
            .iter()
            .filter(|s| s.series == *name)
            .filter_map(|s| {
                tubes
                    .iter()
                    .position(|t| *t == s.tube)
                    .map(|ti| (ti as f64 + 1.0 - 0.3 + w * (k as f64 + 0.5), s))
            })
            .collect();
        chart
            .draw_series(
                pts.iter()
                    .map(|(x, s)| Circle::new((*x, s.sigma_deg.max(lo)), 5, c.filled())),
            )
            .map_err(|e| err(path, e))?
            .label(name.to_string())
            .legend(move |(x, y)| Circle::new((x + 10, y), 5, c.filled()));
        for (x, s) in &pts {
            chart
                .draw_series(LineSeries::new(
                    vec![(*x, s.ci_low_deg.max(lo)), (*x, s.ci_high_deg.max(lo))],
                    BLACK.stroke_width(1),
                ))
                .map_err(|e| err(path, e))?;
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(path, e))?;
    root.present().map_err(|e| err(path, e))
}

/// Like the paper's Fig. 9: F-test p-values of each pair of series per tube
/// on a log scale, with the 5 % significance line.
pub fn pvalue_figure(ps: &[ctcr_calib::stats::PValues], path: &Path) -> Result<(), PlotError> {
    let mut pairs: Vec<String> = Vec::new();
    let mut pts: Vec<(usize, usize, f64)> = Vec::new(); // (tube index, pair index, p)
    for (ti, m) in ps.iter().enumerate() {
        for a in 0..m.series.len() {
            for b in a + 1..m.series.len() {
                let name = format!("{}-{}", m.series[a], m.series[b]);
                let k = pairs.iter().position(|p| *p == name).unwrap_or_else(|| {
                    pairs.push(name.clone());
                    pairs.len() - 1
                });
                pts.push((ti, k, m.p[a][b]));
            }
        }
    }
    let lo = pts
        .iter()
        .map(|p| p.2)
        .filter(|p| *p > 0.0)
        .fold(1e-3, f64::min)
        / 3.0;
    let root = SVGBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "F-test p-values (H0: equal variances); dashed: 5 %",
            ("sans-serif", 18),
        )
        .margin(15)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(
            0.5..(ps.len() as f64 + 0.5),
            (lo.max(1e-300)..1.5).log_scale(),
        )
        .map_err(|e| err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("tube")
        .y_desc("p")
        .x_labels(ps.len())
        .x_label_formatter(&|x| format!("{}", x.round() as i64))
        .draw()
        .map_err(|e| err(path, e))?;
    let w = 0.6 / pairs.len().max(1) as f64;
    for (k, name) in pairs.iter().enumerate() {
        let c = PALETTE[k % PALETTE.len()];
        chart
            .draw_series(pts.iter().filter(|p| p.1 == k).map(|p| {
                Circle::new(
                    (p.0 as f64 + 1.0 - 0.3 + w * (k as f64 + 0.5), p.2.max(lo)),
                    5,
                    c.filled(),
                )
            }))
            .map_err(|e| err(path, e))?
            .label(name.clone())
            .legend(move |(x, y)| Circle::new((x + 10, y), 5, c.filled()));
    }
    chart
        .draw_series(LineSeries::new(
            vec![(0.5, 0.05), (ps.len() as f64 + 0.5, 0.05)],
            BLACK.stroke_width(1),
        ))
        .map_err(|e| err(path, e))?;
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(path, e))?;
    root.present().map_err(|e| err(path, e))
}

/// Like the paper's Fig. 3: total effects S_T of each parameter per
/// configuration, one panel per output, and a panel of the configurations'
/// tip positions (x-y and x-z, numbered).
pub fn sensitivity_figure(
    names: &[String],
    panels: &[(&str, Vec<Vec<f64>>)],
    tips_mm: &[[f64; 3]],
    path: &Path,
) -> Result<(), PlotError> {
    let root = SVGBackend::new(path, (1400, 420 * (panels.len() as u32 + 1))).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let areas = root.split_evenly((panels.len() + 1, 1));
    for (area, (title, st)) in areas.iter().zip(panels) {
        let configs = st.len();
        let mut chart = ChartBuilder::on(area)
            .caption(format!("Total effects S_T: {title}"), ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(45)
            .build_cartesian_2d(0.5..(configs as f64 + 0.5), 0.0..1.05)
            .map_err(|e| err(path, e))?;
        chart
            .configure_mesh()
            .x_desc("configuration")
            .y_desc("S_T")
            .x_labels(configs.min(25))
            .x_label_formatter(&|x| format!("{}", x.round() as i64))
            .draw()
            .map_err(|e| err(path, e))?;
        let w = 0.7 / names.len().max(1) as f64;
        for (k, name) in names.iter().enumerate() {
            let c = PALETTE[k % PALETTE.len()];
            let pts = st.iter().enumerate().map(|(ci, v)| {
                (
                    ci as f64 + 1.0 - 0.35 + w * (k as f64 + 0.5),
                    v[k].clamp(0.0, 1.05),
                )
            });
            chart
                .draw_series(pts.map(|(x, y)| {
                    Rectangle::new([(x - 0.4 * w, 0.0), (x + 0.4 * w, y)], c.filled())
                }))
                .map_err(|e| err(path, e))?
                .label(name.clone())
                .legend(move |(x, y)| Rectangle::new([(x, y - 4), (x + 12, y + 4)], c.filled()));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(path, e))?;
    }
    let halves = areas[panels.len()].split_evenly((1, 2));
    for (h, (label, axis)) in halves.iter().zip([("y (mm)", 1usize), ("z (mm)", 2usize)]) {
        let (xmin, xmax) = tips_mm
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), t| (a.min(t[0]), b.max(t[0])));
        let (vmin, vmax) = tips_mm.iter().fold((f64::MAX, f64::MIN), |(a, b), t| {
            (a.min(t[axis]), b.max(t[axis]))
        });
        let (px, pv) = (0.1 * (xmax - xmin).max(1.0), 0.1 * (vmax - vmin).max(1.0));
        let mut chart = ChartBuilder::on(h)
            .caption(
                format!("Configurations: tip {label} against x"),
                ("sans-serif", 18),
            )
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d((xmin - px)..(xmax + px), (vmin - pv)..(vmax + pv))
            .map_err(|e| err(path, e))?;
        chart
            .configure_mesh()
            .x_desc("x (mm)")
            .y_desc(label)
            .draw()
            .map_err(|e| err(path, e))?;
        chart
            .draw_series(tips_mm.iter().enumerate().map(|(i, t)| {
                EmptyElement::at((t[0], t[axis]))
                    + Circle::new((0, 0), 4, BLUE.filled())
                    + Text::new(format!("{}", i + 1), (6, -6), ("sans-serif", 12))
            }))
            .map_err(|e| err(path, e))?;
    }
    root.present().map_err(|e| err(path, e))
}
