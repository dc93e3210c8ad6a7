//! The paper's Figs. 8 and 9: reproducibility σ and F-test p-values per tube.

use std::path::Path;

use ctcr_calib::stats::{PValues, SeriesStats};
use plotters::coord::combinators::LogCoord;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use crate::error::non_empty;
use crate::style::{
    caption_and_legend, category_tick, log_tick, render_svg, write_svg, Area, Entry, Marker,
    PALETTE,
};
use crate::PlotError;

/// The 5 % significance level drawn on the p-value figure.
const SIGNIFICANCE: f64 = 0.05;

/// Like the paper's Fig. 8: σ of each series per tube on a log scale with
/// its confidence interval as whiskers. Refused with [`PlotError::Empty`]
/// without statistics.
pub fn reproducibility_figure(stats: &[SeriesStats], path: &Path) -> Result<(), PlotError> {
    write_svg(path, &reproducibility(stats, path)?)
}

/// [`reproducibility_figure`] as an SVG document in memory (for inline use,
/// e.g. in an HTML report), refused for the same inputs.
pub fn reproducibility_svg(stats: &[SeriesStats]) -> Result<String, PlotError> {
    reproducibility(stats, Path::new("the reproducibility figure"))
}

/// Checks the input and draws Fig. 8; failures name `path`.
fn reproducibility(stats: &[SeriesStats], path: &Path) -> Result<String, PlotError> {
    non_empty(path, stats.len(), "the list of series statistics")?;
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
    let entries = dot_entries(&series);
    let tube_names: Vec<String> = tubes.iter().map(|t| t.to_string()).collect();
    let caption = "Reproducibility σ per tube (whiskers: confidence interval)";
    log_figure(
        path,
        caption,
        &entries,
        &tube_names,
        lo..hi,
        "σ (deg)",
        |chart| {
            let w = 0.6 / series.len() as f64;
            for (k, name) in series.iter().enumerate() {
                let c = PALETTE[k % PALETTE.len()];
                let pts: Vec<(f64, &SeriesStats)> = stats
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
                    .map_err(|e| e.to_string())?;
                for (x, s) in &pts {
                    chart
                        .draw_series(LineSeries::new(
                            vec![(*x, s.ci_low_deg.max(lo)), (*x, s.ci_high_deg.max(lo))],
                            BLACK.stroke_width(1),
                        ))
                        .map_err(|e| e.to_string())?;
                }
            }
            Ok(())
        },
    )
}

/// Like the paper's Fig. 9: F-test p-values of each pair of series per tube
/// on a log scale, with the 5 % significance line (dashed). Refused with
/// [`PlotError::Empty`] when no tube has two series to compare.
pub fn pvalue_figure(ps: &[PValues], path: &Path) -> Result<(), PlotError> {
    write_svg(path, &pvalues(ps, path)?)
}

/// [`pvalue_figure`] as an SVG document in memory (for inline use, e.g. in
/// an HTML report), refused for the same inputs.
pub fn pvalue_svg(ps: &[PValues]) -> Result<String, PlotError> {
    pvalues(ps, Path::new("the p-value figure"))
}

/// Checks the input and draws Fig. 9; failures name `path`.
fn pvalues(ps: &[PValues], path: &Path) -> Result<String, PlotError> {
    let mut pairs: Vec<String> = Vec::new();
    let mut pts: Vec<(usize, usize, f64)> = Vec::new(); // (tube index, pair index, p)
    for (ti, m) in ps.iter().enumerate() {
        let n = m.series.len();
        if m.p.len() != n || m.p.iter().any(|row| row.len() != n) {
            return Err(PlotError::Mismatch {
                path: path.display().to_string(),
                detail: format!(
                    "tube {}: {n} series need a {n} × {n} p-value matrix",
                    m.tube
                ),
            });
        }
        for a in 0..n {
            for b in a + 1..n {
                let name = format!("{}-{}", m.series[a], m.series[b]);
                let k = pairs.iter().position(|p| *p == name).unwrap_or_else(|| {
                    pairs.push(name.clone());
                    pairs.len() - 1
                });
                pts.push((ti, k, m.p[a][b]));
            }
        }
    }
    non_empty(path, pts.len(), "the list of series pairs to compare")?;
    let lo = pts
        .iter()
        .map(|p| p.2)
        .filter(|p| *p > 0.0)
        .fold(1e-3, f64::min)
        / 3.0;
    let mut entries = dot_entries(&pairs);
    entries.push(Entry::new("p = 0.05", Marker::Dashed(BLACK)));
    let tube_names: Vec<String> = ps.iter().map(|m| m.tube.to_string()).collect();
    let caption = "F-test p-values (H0: equal variances); dashed: 5 %";
    log_figure(
        path,
        caption,
        &entries,
        &tube_names,
        lo.max(1e-300)..1.5,
        "p",
        |chart| {
            let w = 0.6 / pairs.len() as f64;
            for (k, _) in pairs.iter().enumerate() {
                let c = PALETTE[k % PALETTE.len()];
                chart
                    .draw_series(pts.iter().filter(|p| p.1 == k && p.2.is_finite()).map(|p| {
                        Circle::new(
                            (p.0 as f64 + 1.0 - 0.3 + w * (k as f64 + 0.5), p.2.max(lo)),
                            5,
                            c.filled(),
                        )
                    }))
                    .map_err(|e| e.to_string())?;
            }
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(0.5, SIGNIFICANCE), (ps.len() as f64 + 0.5, SIGNIFICANCE)],
                    8,
                    6,
                    BLACK.stroke_width(1),
                ))
                .map_err(|e| e.to_string())?;
            Ok(())
        },
    )
}

/// One dot legend entry per name, in palette order.
fn dot_entries<S: AsRef<str>>(names: &[S]) -> Vec<Entry> {
    names
        .iter()
        .enumerate()
        .map(|(k, n)| Entry::new(n.as_ref(), Marker::Dot(PALETTE[k % PALETTE.len()])))
        .collect()
}

/// The chart both figures draw on: tubes against a log axis.
type LogChart<'a, 'b> =
    ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, LogCoord<f64>>>;

/// A 900 × 500 figure for `path`: caption, legend band, and a log chart of
/// the tubes against `y` that `body` draws on.
fn log_figure(
    path: &Path,
    caption: &str,
    entries: &[Entry],
    tube_names: &[String],
    y: std::ops::Range<f64>,
    y_desc: &str,
    body: impl FnOnce(&mut LogChart) -> Result<(), String>,
) -> Result<String, PlotError> {
    render_svg(path, (900, 500), |root| {
        let plot = caption_and_legend(root, caption, entries)?;
        let mut chart = log_chart(&plot, y, y_desc, tube_names)?;
        body(&mut chart)
    })
}

/// Tubes 1..=n (labelled by `tube_names`) against a log-scaled `y`.
fn log_chart<'a, 'b>(
    plot: &'a Area<'b>,
    y: std::ops::Range<f64>,
    y_desc: &str,
    tube_names: &[String],
) -> Result<LogChart<'a, 'b>, String> {
    let n = tube_names.len();
    let mut chart = ChartBuilder::on(plot)
        .margin(15)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(0.5..(n as f64 + 0.5), y.log_scale())
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("tube")
        .y_desc(y_desc)
        .x_labels(n)
        .x_label_formatter(&|x| category_tick(*x, tube_names))
        .y_label_formatter(&log_tick)
        .draw()
        .map_err(|e| e.to_string())?;
    Ok(chart)
}
