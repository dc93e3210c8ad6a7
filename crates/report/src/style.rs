//! What the figures share: colours, tick labels that read as numbers, and a
//! legend band between the caption and the plot, so a legend never covers
//! data and long labels wrap instead of running off the figure.

use std::path::Path;

use ctcr_sensors::PassModel;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::error::draw_err;
use crate::PlotError;

/// The drawing area every figure draws on.
pub(crate) type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;

/// Draws a `size` figure with `draw` into an SVG document in memory (a
/// white background first); failures are named after `label`, the file the
/// figure is for or a description of it.
pub(crate) fn render_svg(
    label: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&Area) -> Result<(), String>,
) -> Result<String, PlotError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| draw_err(label, e))?;
        draw(&root).map_err(|e| draw_err(label, e))?;
        root.present().map_err(|e| draw_err(label, e))?;
    }
    Ok(svg)
}

/// Writes a rendered SVG document to `path`.
pub(crate) fn write_svg(path: &Path, svg: &str) -> Result<(), PlotError> {
    std::fs::write(path, svg).map_err(|e| draw_err(path, e))
}

/// Series colours, in order.
pub(crate) const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// A vertical line at `x` across `y` (an extremum, a boundary).
pub(crate) fn vertical_line<DB: DrawingBackend>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    x: f64,
    y: &std::ops::Range<f64>,
    style: ShapeStyle,
) -> Result<(), String> {
    chart
        .draw_series(LineSeries::new(vec![(x, y.start), (x, y.end)], style))
        .map(|_| ())
        .map_err(|e| e.to_string())
}

/// The pass model with parameters `p` at `n + 1` angles evenly from
/// `amin` to `amax` (deg), as (α, value).
pub(crate) fn model_curve<'m>(
    model: &'m dyn PassModel,
    p: &'m [f64],
    (amin, amax): (f64, f64),
    n: usize,
) -> impl Iterator<Item = (f64, f64)> + 'm {
    let mut g = vec![0.0; model.num_params()];
    (0..=n).map(move |i| {
        let a = amin + (amax - amin) * i as f64 / n as f64;
        (a, model.eval(a.to_radians(), p, &mut g))
    })
}

/// Caption font.
pub(crate) const CAPTION: (&str, u32) = ("sans-serif", 18);
/// Legend font size (px).
const LEGEND_FONT_PX: u32 = 14;
/// Height of one legend row (px).
const LEGEND_ROW_PX: u32 = 22;
/// A legend marker and the gap before its label (px).
const MARKER_PX: u32 = 28;
/// Gap after a label (px).
const ENTRY_GAP_PX: u32 = 18;
/// Left and right margin of the legend band (px).
const BAND_MARGIN_PX: u32 = 12;
/// Longest label drawn in full; longer ones end in "…".
const MAX_LABEL_CHARS: usize = 80;

/// How a legend entry shows its series.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Marker {
    /// A filled dot (scatter series).
    Dot(RGBColor),
    /// A filled block (bars).
    Bar(RGBColor),
    /// A solid line.
    Line(RGBColor),
    /// A dashed line.
    Dashed(RGBColor),
}

/// One legend entry.
#[derive(Debug, Clone)]
pub(crate) struct Entry {
    /// Label text.
    pub label: String,
    /// Marker before it.
    pub marker: Marker,
}

impl Entry {
    /// An entry from a label and a marker.
    pub fn new(label: impl Into<String>, marker: Marker) -> Self {
        Self {
            label: label.into(),
            marker,
        }
    }
}

/// Estimated advance of `text` in the legend font: sans-serif averages
/// about 0.6 em per character (the viewer measures SVG text, not we).
fn text_px(text: &str) -> u32 {
    (text.chars().count() as u32 * LEGEND_FONT_PX * 6).div_ceil(10)
}

/// `label`, cut with "…" to at most [`MAX_LABEL_CHARS`] characters and to
/// what fits one row of a band `width` pixels wide.
fn fit_label(label: &str, width: u32) -> String {
    let room = width.saturating_sub(2 * BAND_MARGIN_PX + MARKER_PX);
    let fits = (room * 10 / (LEGEND_FONT_PX * 6)) as usize;
    let max = MAX_LABEL_CHARS.min(fits).max(2);
    if label.chars().count() <= max {
        label.to_string()
    } else {
        let mut s: String = label.chars().take(max - 1).collect();
        s.push('…');
        s
    }
}

/// Where each entry goes in a band `width` pixels wide: (x offset, row),
/// left to right, wrapping to a new row when the next one would not fit;
/// with the labels as drawn.
pub(crate) fn legend_layout(entries: &[Entry], width: u32) -> Vec<(u32, u32, String)> {
    let mut out = Vec::with_capacity(entries.len());
    let (mut x, mut row) = (BAND_MARGIN_PX, 0);
    for e in entries {
        let label = fit_label(&e.label, width);
        let w = MARKER_PX + text_px(&label);
        if x > BAND_MARGIN_PX && x + w > width.saturating_sub(BAND_MARGIN_PX) {
            x = BAND_MARGIN_PX;
            row += 1;
        }
        out.push((x, row, label));
        x += w + ENTRY_GAP_PX;
    }
    out
}

/// Height of the legend band for `entries` in `width` pixels (0 without
/// entries).
pub(crate) fn legend_height(entries: &[Entry], width: u32) -> u32 {
    match legend_layout(entries, width).last() {
        Some((_, row, _)) => (row + 1) * LEGEND_ROW_PX + 6,
        None => 0,
    }
}

/// Draws the caption and the legend band on `area` and returns the area
/// left for the plot below them.
pub(crate) fn caption_and_legend<'a>(
    area: &Area<'a>,
    caption: &str,
    entries: &[Entry],
) -> Result<Area<'a>, String> {
    let body = area.titled(caption, CAPTION).map_err(|e| e.to_string())?;
    let (w, _) = body.dim_in_pixel();
    let h = legend_height(entries, w);
    let (band, plot) = body.split_vertically(h);
    for ((x, row, label), e) in legend_layout(entries, w).into_iter().zip(entries) {
        let (x, y) = (x as i32, (row * LEGEND_ROW_PX + LEGEND_ROW_PX / 2) as i32);
        draw_marker(&band, e.marker, x, y)?;
        band.draw(&Text::new(
            label,
            (x + MARKER_PX as i32, y - LEGEND_FONT_PX as i32 / 2),
            ("sans-serif", LEGEND_FONT_PX),
        ))
        .map_err(|e| e.to_string())?;
    }
    Ok(plot)
}

/// A legend marker 20 px wide starting at (x, y centre).
fn draw_marker(band: &Area, marker: Marker, x: i32, y: i32) -> Result<(), String> {
    let r = match marker {
        Marker::Dot(c) => band.draw(&Circle::new((x + 10, y), 4, c.filled())),
        Marker::Bar(c) => band.draw(&Rectangle::new(
            [(x + 3, y - 5), (x + 17, y + 5)],
            c.filled(),
        )),
        Marker::Line(c) => band.draw(&PathElement::new(
            vec![(x, y), (x + 20, y)],
            c.stroke_width(2),
        )),
        Marker::Dashed(c) => (0..3).try_for_each(|k| {
            band.draw(&PathElement::new(
                vec![(x + 8 * k, y), (x + 8 * k + 5, y)],
                c.stroke_width(1),
            ))
        }),
    };
    r.map_err(|e| e.to_string())
}

/// A log-axis tick as a person writes it (1e-5, 0.001, 0.05, 1, 20):
/// plotters computes decades in floating point (9.999999999999999e-6), so
/// the value is first rounded to three significant digits.
pub(crate) fn log_tick(v: &f64) -> String {
    let v = *v;
    if !(v.is_finite() && v > 0.0) {
        return format!("{v}");
    }
    let mut e = v.log10().floor() as i32;
    let mut m = (v / 10f64.powi(e) * 100.0).round() / 100.0;
    if m >= 10.0 {
        m /= 10.0;
        e += 1;
    }
    if (-3..=4).contains(&e) {
        let decimals = (2 - e).max(0) as usize;
        trim_zeros(format!("{:.*}", decimals, m * 10f64.powi(e)))
    } else {
        format!("{}e{e}", trim_zeros(format!("{m:.2}")))
    }
}

/// "0.0500" → "0.05", "1.00" → "1".
fn trim_zeros(s: String) -> String {
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// Labels of an axis whose integer positions 1..=n stand for `names`:
/// other positions get no label, so a tick between two categories cannot
/// read as one of them.
pub(crate) fn category_tick(x: f64, names: &[String]) -> String {
    let k = x.round();
    if (x - k).abs() > 1e-6 || k < 1.0 || k as usize > names.len() {
        return String::new();
    }
    names[k as usize - 1].clone()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Decades computed in floating point read as their round values.
    #[test]
    fn log_ticks_read_as_numbers() {
        assert_eq!(log_tick(&9.999999999999999e-6), "1e-5");
        assert_eq!(log_tick(&1.0000000000000002e-7), "1e-7");
        assert_eq!(log_tick(&0.0009999999999999998), "0.001");
        assert_eq!(log_tick(&0.05000000000000001), "0.05");
        assert_eq!(log_tick(&0.2), "0.2");
        assert_eq!(log_tick(&1.0), "1");
        assert_eq!(log_tick(&20.000000000000004), "20");
        assert_eq!(log_tick(&2.5e-12), "2.5e-12");
        assert_eq!(log_tick(&3e5), "3e5");
    }

    /// Entries wrap to new rows instead of running past the band, and an
    /// over-long label is cut with an ellipsis.
    #[test]
    fn legend_entries_wrap_and_long_labels_are_cut() {
        let e = |l: &str| Entry::new(l, Marker::Dot(PALETTE[0]));
        let entries: Vec<Entry> = (0..6).map(|k| e(&format!("series number {k}"))).collect();
        let layout = legend_layout(&entries, 400);
        assert!(layout.iter().any(|(_, row, _)| *row > 0));
        for (x, _, label) in &layout {
            assert!(
                x + MARKER_PX + text_px(label) <= 400 - BAND_MARGIN_PX,
                "{label}"
            );
        }
        let long = "x".repeat(200);
        let cut = &legend_layout(&[e(&long)], 2000)[0].2;
        assert_eq!(cut.chars().count(), MAX_LABEL_CHARS);
        assert!(cut.ends_with('…'));
        assert_eq!(legend_height(&[], 400), 0);
    }

    /// Category axes label only the category positions.
    #[test]
    fn category_ticks_label_only_integer_positions() {
        let names = vec!["2".to_string(), "3".to_string()];
        assert_eq!(category_tick(1.0, &names), "2");
        assert_eq!(category_tick(2.0000000001, &names), "3");
        assert_eq!(category_tick(1.5, &names), "");
        assert_eq!(category_tick(0.0, &names), "");
        assert_eq!(category_tick(3.0, &names), "");
    }
}
