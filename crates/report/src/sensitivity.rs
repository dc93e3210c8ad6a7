//! The paper's Fig. 3: total effects per configuration, and where the
//! configurations put the tip.

use std::path::Path;

use plotters::prelude::*;

use crate::error::{non_empty, same_len};
use crate::style::{
    caption_and_legend, category_tick, render_svg, write_svg, Area, Entry, Marker, CAPTION, PALETTE,
};
use crate::PlotError;

/// Like the paper's Fig. 3: total effects S_T of each parameter per
/// configuration, one panel per output, and a panel of the configurations'
/// tip positions (x-y and x-z, numbered).
///
/// `panels` holds, per output, one row of S_T per configuration with one
/// value per name. Refused with [`PlotError::Empty`] without names, panels,
/// configurations or tips, and [`PlotError::Mismatch`] when a row's length
/// differs from the number of names.
pub fn sensitivity_figure(
    names: &[String],
    panels: &[(&str, Vec<Vec<f64>>)],
    tips_mm: &[[f64; 3]],
    path: &Path,
) -> Result<(), PlotError> {
    write_svg(path, &render(names, panels, tips_mm, path)?)
}

/// [`sensitivity_figure`] as an SVG document in memory (for inline use, e.g.
/// in an HTML report), refused for the same inputs.
pub fn sensitivity_svg(
    names: &[String],
    panels: &[(&str, Vec<Vec<f64>>)],
    tips_mm: &[[f64; 3]],
) -> Result<String, PlotError> {
    render(names, panels, tips_mm, Path::new("the sensitivity figure"))
}

/// Checks the input and draws the figure; failures name `path`.
fn render(
    names: &[String],
    panels: &[(&str, Vec<Vec<f64>>)],
    tips_mm: &[[f64; 3]],
    path: &Path,
) -> Result<String, PlotError> {
    non_empty(path, names.len(), "the list of parameter names")?;
    non_empty(path, panels.len(), "the list of output panels")?;
    non_empty(path, tips_mm.len(), "the list of configuration tips")?;
    for (title, st) in panels {
        non_empty(path, st.len(), &format!("panel '{title}'"))?;
        for (c, row) in st.iter().enumerate() {
            let what = format!(
                "panel '{title}', configuration {}: S_T values and names",
                c + 1
            );
            same_len(path, row.len(), names.len(), &what)?;
        }
    }
    let size = (1400, 420 * (panels.len() as u32 + 1));
    render_svg(path, size, |root| {
        let areas = root.split_evenly((panels.len() + 1, 1));
        for (area, (title, st)) in areas.iter().zip(panels) {
            effects_panel(names, title, st, area)?;
        }
        let halves = areas[panels.len()].split_evenly((1, 2));
        for (h, (label, axis)) in halves.iter().zip([("y (mm)", 1usize), ("z (mm)", 2usize)]) {
            tips_panel(tips_mm, label, axis, h)?;
        }
        Ok(())
    })
}

/// Bars of S_T per parameter for each configuration of one output.
fn effects_panel(
    names: &[String],
    title: &str,
    st: &[Vec<f64>],
    area: &Area,
) -> Result<(), String> {
    let configs = st.len();
    let entries: Vec<Entry> = names
        .iter()
        .enumerate()
        .map(|(k, n)| Entry::new(n.clone(), Marker::Bar(PALETTE[k % PALETTE.len()])))
        .collect();
    let plot = caption_and_legend(area, &format!("Total effects S_T: {title}"), &entries)?;
    let config_names: Vec<String> = (1..=configs).map(|c| c.to_string()).collect();
    let mut chart = ChartBuilder::on(&plot)
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(0.5..(configs as f64 + 0.5), 0.0..1.05)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("configuration")
        .y_desc("S_T")
        .x_labels(configs.min(25))
        .x_label_formatter(&|x| category_tick(*x, &config_names))
        .draw()
        .map_err(|e| e.to_string())?;
    let w = 0.7 / names.len() as f64;
    for k in 0..names.len() {
        let c = PALETTE[k % PALETTE.len()];
        let pts = st.iter().enumerate().map(|(ci, v)| {
            (
                ci as f64 + 1.0 - 0.35 + w * (k as f64 + 0.5),
                v[k].clamp(0.0, 1.05),
            )
        });
        chart
            .draw_series(
                pts.map(|(x, y)| {
                    Rectangle::new([(x - 0.4 * w, 0.0), (x + 0.4 * w, y)], c.filled())
                }),
            )
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// The configurations' tips, numbered: `axis` (1 = y, 2 = z) against x.
fn tips_panel(tips_mm: &[[f64; 3]], label: &str, axis: usize, area: &Area) -> Result<(), String> {
    let (xmin, xmax) = tips_mm
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), t| (a.min(t[0]), b.max(t[0])));
    let (vmin, vmax) = tips_mm.iter().fold((f64::MAX, f64::MIN), |(a, b), t| {
        (a.min(t[axis]), b.max(t[axis]))
    });
    let (px, pv) = (0.1 * (xmax - xmin).max(1.0), 0.1 * (vmax - vmin).max(1.0));
    let mut chart = ChartBuilder::on(area)
        .caption(format!("Configurations: tip {label} against x"), CAPTION)
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(55)
        .build_cartesian_2d((xmin - px)..(xmax + px), (vmin - pv)..(vmax + pv))
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("x (mm)")
        .y_desc(label)
        .draw()
        .map_err(|e| e.to_string())?;
    chart
        .draw_series(tips_mm.iter().enumerate().map(|(i, t)| {
            EmptyElement::at((t[0], t[axis]))
                + Circle::new((0, 0), 4, BLUE.filled())
                + Text::new(format!("{}", i + 1), (6, -6), ("sans-serif", 12))
        }))
        .map_err(|e| e.to_string())?;
    Ok(())
}
