//! The report's own figures, drawn like the others with `plotters`' SVG
//! backend into memory: a recording against time with its section
//! boundaries (the paper's Fig. 5, in seconds), each pass's fit against α
//! with its residuals, and the homes of the rounds.
//!
//! Long streams are thinned for drawing only (min/max per pixel column for
//! lines, an even stride for scatter): the page stays small and the shape
//! of the data is kept; every statistic is computed from all samples.

use std::path::Path;

use ctcr_calib::{segment, Normalisation, PassFit};
use ctcr_sensors::PassModel;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use crate::calibration::padded_range;
use crate::error::non_empty;
use crate::style::{
    caption_and_legend, category_tick, model_curve, render_svg, vertical_line, Area, Entry, Marker,
    PALETTE,
};
use crate::PlotError;

/// Colour of fitted curves.
const FIT: RGBColor = RGBColor(230, 120, 0);
/// Colour of the section boundaries.
const BOUNDARY: RGBColor = RGBColor(30, 150, 60);
/// Colour of the pass windows.
const WINDOW: RGBColor = RGBColor(200, 220, 240);
/// Colour of the fitted extremum.
const EXTREMUM: RGBColor = RGBColor(190, 30, 160);
/// Colour of the ±σ noise band.
const NOISE: RGBColor = RGBColor(120, 120, 120);
/// Most points of a line drawn per figure width.
const LINE_BUCKETS: usize = 800;
/// Most dots of a scatter series.
const MAX_DOTS: usize = 300;
/// The time axis of the recording's panels.
const TIME_AXIS: &str = "time since the first sample (s)";
/// The joint-angle axis.
const ALPHA_AXIS: &str = "α (deg)";

/// The fitted segmentation, to draw f_cp in the signal's units.
#[derive(Debug, Clone, Copy)]
pub(crate) struct FcpCurve<'a> {
    /// The 15 coefficients of eq. 4 (normalised units).
    pub params: &'a segment::SegmentParams,
    /// Blending half-width (normalised time).
    pub t_r: f64,
    /// Maps between input and normalised units.
    pub norm: Normalisation,
}

/// What the time figure shows of one recording.
#[derive(Debug, Clone)]
pub(crate) struct TimeView<'a> {
    /// Signal sample times (s, input clock).
    pub signal_t: &'a [f64],
    /// Signal values (sensor unit).
    pub signal_v: &'a [f64],
    /// Joint sample times (s).
    pub joint_t: &'a [f64],
    /// Joint angles (deg).
    pub joint_a: &'a [f64],
    /// The four t_C (s), once segmented.
    pub segments_s: Option<[f64; 4]>,
    /// f_cp, once segmented.
    pub fcp: Option<FcpCurve<'a>>,
    /// Time windows of the samples each pass's fit used (s).
    pub windows: Vec<[f64; 2]>,
    /// Signal axis label, with unit.
    pub value_label: String,
}

/// The (x, y) pairs where both are finite, in order.
fn finite_pairs(x: &[f64], y: &[f64]) -> Vec<(f64, f64)> {
    x.iter()
        .zip(y)
        .map(|(&a, &b)| (a, b))
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .collect()
}

/// Finite (x, y) pairs, thinned to at most 2 × `buckets` points by keeping
/// each bucket's lowest and highest value in time order.
pub(crate) fn decimate(x: &[f64], y: &[f64], buckets: usize) -> Vec<(f64, f64)> {
    let pts = finite_pairs(x, y);
    if pts.len() <= 2 * buckets.max(1) {
        return pts;
    }
    let per = pts.len().div_ceil(buckets);
    let mut out = Vec::with_capacity(2 * buckets);
    for chunk in pts.chunks(per) {
        let lo = chunk
            .iter()
            .enumerate()
            .min_by(|a, b| a.1 .1.total_cmp(&b.1 .1));
        let hi = chunk
            .iter()
            .enumerate()
            .max_by(|a, b| a.1 .1.total_cmp(&b.1 .1));
        if let (Some((i, &p)), Some((j, &q))) = (lo, hi) {
            if i == j {
                out.push(p);
            } else if i < j {
                out.extend([p, q]);
            } else {
                out.extend([q, p]);
            }
        }
    }
    out
}

/// Every k-th finite pair, at most `max` of them.
pub(crate) fn thin(x: &[f64], y: &[f64], max: usize) -> Vec<(f64, f64)> {
    let pts = finite_pairs(x, y);
    let step = pts.len().div_ceil(max.max(1)).max(1);
    pts.into_iter().step_by(step).collect()
}

/// Smallest and largest finite value, if any.
fn bounds(v: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    v.into_iter()
        .filter(|x| x.is_finite())
        .fold(None, |acc, x| match acc {
            None => Some((x, x)),
            Some((a, b)) => Some((a.min(x), b.max(x))),
        })
}

/// A panel's chart on linear axes.
type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// The chart of one signal, joint or residual panel: the same margins and
/// label room in every panel so they line up, axes described, no light
/// grid lines; `y_tick` formats the value axis' ticks where the default
/// does not read well.
fn panel_chart<'a, 'b>(
    plot: &'a Area<'b>,
    x: std::ops::Range<f64>,
    y: std::ops::Range<f64>,
    (x_desc, y_desc): (&str, &str),
    y_tick: Option<&dyn Fn(&f64) -> String>,
) -> Result<Chart<'a, 'b>, String> {
    let mut chart = ChartBuilder::on(plot)
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(70)
        .build_cartesian_2d(x, y)
        .map_err(|e| e.to_string())?;
    let mut mesh = chart.configure_mesh();
    mesh.max_light_lines(0).x_desc(x_desc).y_desc(y_desc);
    if let Some(f) = y_tick {
        mesh.y_label_formatter(f);
    }
    mesh.draw().map_err(|e| e.to_string())?;
    Ok(chart)
}

/// A recording against time: the raw signal with f_cp and the four section
/// boundaries t_C above, the joint angle with the same boundaries below;
/// time counts from the first signal sample. Refused with
/// [`PlotError::Empty`] when the signal has no finite sample.
pub(crate) fn time_svg(v: &TimeView<'_>, label: &Path) -> Result<String, PlotError> {
    let sig = decimate(v.signal_t, v.signal_v, LINE_BUCKETS);
    non_empty(label, sig.len(), "the signal (finite samples)")?;
    let t0 = sig[0].0;
    let joint = decimate(v.joint_t, v.joint_a, LINE_BUCKETS);
    let (tmin, tmax) = bounds(sig.iter().chain(&joint).map(|p| p.0)).unwrap_or((t0, t0 + 1.0));
    let t_range = padded_range(tmin - t0, tmax - t0, 0.01);
    render_svg(label, (1100, 600), |root| {
        let (_, h) = root.dim_in_pixel();
        let (top, bottom) = root.split_vertically(h * 62 / 100);
        signal_panel(v, &sig, t0, t_range.clone(), &top)?;
        joint_panel(v, &joint, t0, t_range, &bottom)
    })
}

/// The signal, f_cp, the pass windows and the boundaries.
fn signal_panel(
    v: &TimeView<'_>,
    sig: &[(f64, f64)],
    t0: f64,
    t_range: std::ops::Range<f64>,
    area: &Area,
) -> Result<(), String> {
    let mut entries = vec![Entry::new("signal", Marker::Line(PALETTE[0]))];
    if v.fcp.is_some() {
        entries.push(Entry::new("f_cp fit (S-9)", Marker::Line(FIT)));
    }
    if v.segments_s.is_some() {
        entries.push(Entry::new("t_C boundaries", Marker::Line(BOUNDARY)));
    }
    if !v.windows.is_empty() {
        entries.push(Entry::new("samples fitted per pass", Marker::Bar(WINDOW)));
    }
    let plot = caption_and_legend(
        area,
        "Raw signal against time with the four section boundaries",
        &entries,
    )?;
    let (lo, hi) = bounds(sig.iter().map(|p| p.1)).unwrap_or((0.0, 1.0));
    let y = padded_range(lo, hi, 0.06);
    let mut chart = panel_chart(
        &plot,
        t_range,
        y.clone(),
        (TIME_AXIS, v.value_label.as_str()),
        None,
    )?;
    for w in &v.windows {
        if w[0].is_finite() && w[1].is_finite() {
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(w[0] - t0, y.start), (w[1] - t0, y.end)],
                    WINDOW.mix(0.55).filled(),
                )))
                .map_err(|e| e.to_string())?;
        }
    }
    // f_cp first and wide, so the signal stays visible on top of it.
    if let Some(f) = v.fcp {
        if f.norm.t_span > 0.0 {
            let curve = (0..=LINE_BUCKETS).map(|k| {
                let tn = k as f64 / LINE_BUCKETS as f64;
                let value = f.norm.v0 + f.norm.v_span * segment::f_cp(tn, f.params, f.t_r, None);
                (f.norm.t_inv(tn) - t0, value)
            });
            chart
                .draw_series(LineSeries::new(curve, FIT.mix(0.8).stroke_width(4)))
                .map_err(|e| e.to_string())?;
        }
    }
    chart
        .draw_series(LineSeries::new(
            sig.iter().map(|&(t, s)| (t - t0, s)),
            PALETTE[0].stroke_width(1),
        ))
        .map_err(|e| e.to_string())?;
    boundaries(&mut chart, v.segments_s, t0, y, true)
}

/// Vertical lines at the t_C, labelled k|k+1 when `label`.
fn boundaries<DB: DrawingBackend>(
    chart: &mut ChartContext<
        '_,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    segments_s: Option<[f64; 4]>,
    t0: f64,
    y: std::ops::Range<f64>,
    label: bool,
) -> Result<(), String> {
    let Some(seg) = segments_s else {
        return Ok(());
    };
    for (k, &tc) in seg.iter().enumerate() {
        if !tc.is_finite() {
            continue;
        }
        let x = tc - t0;
        vertical_line(chart, x, &y, BOUNDARY.stroke_width(2))?;
        if label {
            let top = y.end - 0.04 * (y.end - y.start);
            chart
                .draw_series(std::iter::once(
                    EmptyElement::at((x, top))
                        + Text::new(
                            format!("{}|{}", k + 1, k + 2),
                            (5, 0),
                            ("sans-serif", 13).into_font().color(&BOUNDARY),
                        ),
                ))
                .map_err(|e| e.to_string())?;
        }
    }
    Ok(())
}

/// The joint angle against time with the boundaries.
fn joint_panel(
    v: &TimeView<'_>,
    joint: &[(f64, f64)],
    t0: f64,
    t_range: std::ops::Range<f64>,
    area: &Area,
) -> Result<(), String> {
    let plot = caption_and_legend(
        area,
        "Joint angle α against time",
        &[Entry::new("α (joint reading)", Marker::Line(PALETTE[2]))],
    )?;
    let (lo, hi) = bounds(joint.iter().map(|p| p.1)).unwrap_or((-1.0, 1.0));
    let y = padded_range(lo, hi, 0.06);
    let mut chart = panel_chart(&plot, t_range, y.clone(), (TIME_AXIS, ALPHA_AXIS), None)?;
    chart
        .draw_series(LineSeries::new(
            joint.iter().map(|&(t, a)| (t - t0, a)),
            PALETTE[2].stroke_width(2),
        ))
        .map_err(|e| e.to_string())?;
    boundaries(&mut chart, v.segments_s, t0, y, false)
}

/// Each pass's samples against α with the fitted model and its extremum,
/// and below each its residuals against α with the noise seen at rest
/// (±σ, dashed). Refused with [`PlotError::Empty`] without passes or when a
/// pass has no finite sample.
pub(crate) fn fits_svg(
    passes: &[&PassFit],
    model: &dyn PassModel,
    rest_noise: Option<f64>,
    value_label: &str,
    label: &Path,
) -> Result<String, PlotError> {
    non_empty(label, passes.len(), "the list of fitted passes")?;
    for (k, p) in passes.iter().enumerate() {
        let finite = finite_pairs(&p.alpha_deg, &p.value).len();
        non_empty(label, finite, &format!("pass {} (finite samples)", k + 1))?;
    }
    render_svg(label, (1100, 640), |root| {
        let cols = root.split_evenly((1, passes.len()));
        for (k, (p, col)) in passes.iter().zip(cols.iter()).enumerate() {
            let (_, h) = col.dim_in_pixel();
            let (top, bottom) = col.split_vertically(h * 60 / 100);
            let residuals = residuals_of(p, model);
            fit_panel(k, p, model, value_label, &top)?;
            residual_panel(k, p, &residuals, rest_noise, value_label, &bottom)?;
        }
        Ok(())
    })
}

/// v − model(α) at every sample of a pass (NaN where the model cannot be
/// evaluated with the fitted parameters).
fn residuals_of(p: &PassFit, model: &dyn PassModel) -> Vec<f64> {
    let mut g = vec![0.0; model.num_params()];
    p.alpha_deg
        .iter()
        .zip(&p.value)
        .map(|(&a, &v)| {
            if p.p.len() == model.num_params() {
                v - model.eval(a.to_radians(), &p.p, &mut g)
            } else {
                f64::NAN
            }
        })
        .collect()
}

/// One pass: samples, model, extremum.
fn fit_panel(
    k: usize,
    p: &PassFit,
    model: &dyn PassModel,
    value_label: &str,
    area: &Area,
) -> Result<(), String> {
    let name = if k == 0 { "α_cl" } else { "α_cr" };
    let caption = format!(
        "Pass {}: fit against α ({name} = {:.4}° ± {:.4}°)",
        k + 1,
        p.alpha_extremum_deg,
        p.std_err_deg
    );
    let plot = caption_and_legend(
        area,
        &caption,
        &[
            Entry::new("samples", Marker::Dot(PALETTE[0])),
            Entry::new("model (S-10)", Marker::Line(FIT)),
            Entry::new(name, Marker::Line(EXTREMUM)),
        ],
    )?;
    let dots = thin(&p.alpha_deg, &p.value, MAX_DOTS);
    let (amin, amax) = bounds(dots.iter().map(|d| d.0)).unwrap_or((-1.0, 1.0));
    let (vmin, vmax) = bounds(dots.iter().map(|d| d.1)).unwrap_or((0.0, 1.0));
    let x = padded_range(amin, amax, 0.02);
    let y = padded_range(vmin, vmax, 0.06);
    let mut chart = panel_chart(&plot, x, y.clone(), (ALPHA_AXIS, value_label), None)?;
    chart
        .draw_series(
            dots.iter()
                .map(|&d| Circle::new(d, 2, PALETTE[0].mix(0.55).filled())),
        )
        .map_err(|e| e.to_string())?;
    if p.p.len() == model.num_params() {
        let curve: Vec<(f64, f64)> = model_curve(model, &p.p, (amin, amax), 300)
            .filter(|(_, v)| v.is_finite())
            .collect();
        chart
            .draw_series(LineSeries::new(curve, FIT.stroke_width(1)))
            .map_err(|e| e.to_string())?;
    }
    let a0 = p.alpha_extremum_deg;
    if a0.is_finite() {
        vertical_line(&mut chart, a0, &y, EXTREMUM.stroke_width(1))?;
    }
    Ok(())
}

/// One pass's residuals against α, with ±σ of the rests.
fn residual_panel(
    k: usize,
    p: &PassFit,
    residuals: &[f64],
    rest_noise: Option<f64>,
    value_label: &str,
    area: &Area,
) -> Result<(), String> {
    let mut entries = vec![Entry::new("residual", Marker::Dot(PALETTE[3]))];
    let noise = rest_noise.filter(|n| n.is_finite() && *n > 0.0);
    if noise.is_some() {
        entries.push(Entry::new("± noise σ at rest", Marker::Line(NOISE)));
    }
    let caption = format!("Pass {} residuals (RMS {:.3e})", k + 1, p.fit.residual_rms);
    let plot = caption_and_legend(area, &caption, &entries)?;
    let dots = thin(&p.alpha_deg, residuals, MAX_DOTS);
    let (amin, amax) = bounds(dots.iter().map(|d| d.0)).unwrap_or((-1.0, 1.0));
    let r_max = bounds(dots.iter().map(|d| d.1.abs()))
        .map(|b| b.1)
        .unwrap_or(1.0)
        .max(noise.unwrap_or(0.0) * 1.2)
        .max(1e-12);
    let x = padded_range(amin, amax, 0.02);
    let y = (-1.1 * r_max)..(1.1 * r_max);
    // One power of ten for the whole axis: "residual (V) × 1e-3" with
    // ticks 2.0, 4.0, … reads better than 2.0e-3, 4.0e-3, ….
    let exp = r_max.log10().floor() as i32;
    let scale = 10f64.powi(exp);
    let unit = value_label
        .rsplit_once('(')
        .map(|(_, u)| format!("residual ({u}"))
        .unwrap_or_else(|| "residual".into());
    let unit = if exp == 0 {
        unit
    } else {
        format!("{unit} × 1e{exp}")
    };
    let tick = |v: &f64| {
        let t = v / scale;
        if t.abs() < 1e-9 {
            "0".to_string()
        } else {
            format!("{t:.1}")
        }
    };
    let mut chart = panel_chart(&plot, x.clone(), y, (ALPHA_AXIS, &unit), Some(&tick))?;
    chart
        .draw_series(LineSeries::new(
            vec![(x.start, 0.0), (x.end, 0.0)],
            BLACK.stroke_width(1),
        ))
        .map_err(|e| e.to_string())?;
    if let Some(n) = noise {
        for s in [-n, n] {
            chart
                .draw_series(LineSeries::new(
                    vec![(x.start, s), (x.end, s)],
                    NOISE.stroke_width(2),
                ))
                .map_err(|e| e.to_string())?;
        }
    }
    chart
        .draw_series(
            dots.iter()
                .map(|&d| Circle::new(d, 2, PALETTE[3].mix(0.6).filled())),
        )
        .map_err(|e| e.to_string())?;
    Ok(())
}

/// One tube's homes per round, for [`convergence_svg`].
#[derive(Debug, Clone)]
pub(crate) struct TubeRounds {
    /// Tube number.
    pub tube: usize,
    /// (round, α_c (deg), standard error (deg)) per processed round.
    pub points: Vec<(usize, f64, f64)>,
    /// True home (simulation only, deg).
    pub truth: Option<f64>,
}

/// The home of each tube per round with ±1 standard error as whiskers (and
/// the true home, dashed, in simulation): one panel per tube. Refused with
/// [`PlotError::Empty`] when no tube has a round.
pub(crate) fn convergence_svg(tubes: &[TubeRounds], label: &Path) -> Result<String, PlotError> {
    let with: Vec<&TubeRounds> = tubes.iter().filter(|t| !t.points.is_empty()).collect();
    non_empty(
        label,
        with.len(),
        "the list of tubes with a processed round",
    )?;
    let width = (380 * with.len() as u32).clamp(600, 1200);
    render_svg(label, (width, 400), |root| {
        let cols = root.split_evenly((1, with.len()));
        for (t, col) in with.iter().zip(cols.iter()) {
            convergence_panel(t, col)?;
        }
        Ok(())
    })
}

/// One tube's rounds.
fn convergence_panel(t: &TubeRounds, area: &Area) -> Result<(), String> {
    let mut entries = vec![Entry::new("α_c ± std err", Marker::Dot(PALETTE[0]))];
    if t.truth.is_some() {
        entries.push(Entry::new("true home", Marker::Dashed(PALETTE[3])));
    }
    let plot = caption_and_legend(area, &format!("Tube {}", t.tube), &entries)?;
    let rounds = t.points.iter().map(|p| p.0).max().unwrap_or(1);
    let names: Vec<String> = (1..=rounds).map(|r| r.to_string()).collect();
    let ys = t
        .points
        .iter()
        .flat_map(|p| [p.1 - p.2.abs(), p.1 + p.2.abs()])
        .chain(t.truth);
    let (lo, hi) = bounds(ys).unwrap_or((-1.0, 1.0));
    let y = padded_range(lo, hi, 0.12);
    let mut chart = ChartBuilder::on(&plot)
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(80)
        .build_cartesian_2d(0.5..(rounds as f64 + 0.5), y)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .max_light_lines(0)
        .x_desc("round")
        .y_desc("α_c (deg)")
        .x_labels(rounds.min(20))
        .x_label_formatter(&|x| category_tick(*x, &names))
        .y_label_formatter(&|v| format!("{v:.4}"))
        .draw()
        .map_err(|e| e.to_string())?;
    if let Some(h) = t.truth.filter(|h| h.is_finite()) {
        chart
            .draw_series(DashedLineSeries::new(
                vec![(0.5, h), (rounds as f64 + 0.5, h)],
                8,
                6,
                PALETTE[3].stroke_width(1),
            ))
            .map_err(|e| e.to_string())?;
    }
    for &(r, a, se) in t.points.iter().filter(|p| p.1.is_finite()) {
        let x = r as f64;
        if se.is_finite() {
            chart
                .draw_series(LineSeries::new(
                    vec![(x, a - se.abs()), (x, a + se.abs())],
                    BLACK.stroke_width(1),
                ))
                .map_err(|e| e.to_string())?;
            for end in [a - se.abs(), a + se.abs()] {
                chart
                    .draw_series(LineSeries::new(
                        vec![(x - 0.08, end), (x + 0.08, end)],
                        BLACK.stroke_width(1),
                    ))
                    .map_err(|e| e.to_string())?;
            }
        }
        chart
            .draw_series(std::iter::once(Circle::new((x, a), 5, PALETTE[0].filled())))
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Thinning for drawing keeps each bucket's extremes, so a one-sample
    /// spike survives, and drops non-finite samples.
    #[test]
    fn decimation_keeps_spikes_and_drops_non_finite_samples() {
        let t: Vec<f64> = (0..10_000).map(|i| i as f64).collect();
        let mut v = vec![0.0; 10_000];
        v[4321] = 5.0;
        v[10] = f64::NAN;
        let d = decimate(&t, &v, 100);
        assert!(d.len() <= 200);
        assert!(d.iter().any(|p| p == &(4321.0, 5.0)));
        assert!(d.iter().all(|p| p.1.is_finite()));
        assert!(d.windows(2).all(|w| w[0].0 < w[1].0), "time order kept");
        let s = thin(&t, &v, 400);
        assert!(s.len() <= 400 && s.len() >= 300);
    }

    /// The convergence figure has a whisker pair per round and refuses a
    /// session without rounds.
    #[test]
    fn convergence_draws_whiskers_and_refuses_nothing_to_show() {
        let t = TubeRounds {
            tube: 2,
            points: vec![(1, -4.1, 0.01), (2, -4.19, 0.001)],
            truth: Some(-4.195),
        };
        let svg = convergence_svg(&[t], Path::new("x")).unwrap();
        assert!(svg.contains("Tube 2"));
        assert!(svg.matches("<circle").count() >= 2);
        let empty = TubeRounds {
            tube: 1,
            points: vec![],
            truth: None,
        };
        assert!(matches!(
            convergence_svg(&[empty], Path::new("x")),
            Err(PlotError::Empty { .. })
        ));
    }

    /// A signal of NaNs only is refused with a typed error, not drawn.
    #[test]
    fn a_signal_without_finite_samples_is_refused() {
        let v = TimeView {
            signal_t: &[0.0, 1.0],
            signal_v: &[f64::NAN, f64::NAN],
            joint_t: &[],
            joint_a: &[],
            segments_s: None,
            fcp: None,
            windows: vec![],
            value_label: "v".into(),
        };
        assert!(matches!(
            time_svg(&v, Path::new("x")),
            Err(PlotError::Empty { .. })
        ));
    }
}
