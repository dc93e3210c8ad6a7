//! The report of a sensitivity study (`ctcr sensitivity`): the paper's
//! Fig. 3 with the first-order and total Sobol' indices and their
//! confidence half-widths.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::doc::{self, num, page, Html, Section, Table};
use super::provenance;
use super::{read_json, write_into, FolderKind, ReportError};
use crate::sensitivity_svg;

/// The study's result file.
pub(crate) const SENSITIVITY_JSON: &str = "sensitivity.json";

/// Indices of one output at one configuration.
#[derive(Debug, Clone, Deserialize)]
struct Indices {
    s1: Vec<f64>,
    s1_conf: Vec<f64>,
    st: Vec<f64>,
    st_conf: Vec<f64>,
}

/// One configuration.
#[derive(Debug, Deserialize)]
struct Config {
    config: usize,
    alpha_deg: Vec<f64>,
    beta_mm: Vec<f64>,
    tip_mm: [f64; 3],
    #[serde(default)]
    mean_position_error_mm: Option<f64>,
    #[serde(default)]
    mean_orientation_error_deg: Option<f64>,
    #[serde(default)]
    position: Option<Indices>,
    #[serde(default)]
    orientation: Option<Indices>,
}

/// `sensitivity.json`.
#[derive(Debug, Deserialize)]
struct Study {
    parameters: Vec<String>,
    samples: usize,
    seed: u64,
    alpha_range_deg: f64,
    beta_range_mm: f64,
    configurations: Vec<Config>,
}

/// The report of the study in `dir` (its `sensitivity.json`) as one HTML
/// document. Refused when the file is missing or does not hold a study, or
/// when an index row's length differs from the number of parameters.
pub fn sensitivity_report(dir: &Path) -> Result<String, ReportError> {
    let path = dir.join(SENSITIVITY_JSON);
    let s: Study = read_json(&path, FolderKind::Sensitivity)?;
    let np = s.parameters.len();
    for c in &s.configurations {
        for ix in [&c.position, &c.orientation].into_iter().flatten() {
            if [&ix.s1, &ix.s1_conf, &ix.st, &ix.st_conf]
                .iter()
                .any(|v| v.len() != np)
            {
                return Err(ReportError::Invalid {
                    path,
                    detail: format!(
                        "configuration {}: an index row does not have one value per parameter ({np})",
                        c.config
                    ),
                });
            }
        }
    }
    type Pick = fn(&Config) -> Option<&Indices>;
    let outputs: [(&str, &str, Pick); 2] = [
        ("position", "tip position error", |c| c.position.as_ref()),
        ("orientation", "tip orientation error", |c| {
            c.orientation.as_ref()
        }),
    ];
    let present: Vec<(&str, &str, Pick)> = outputs
        .into_iter()
        .filter(|(_, _, f)| s.configurations.iter().any(|c| f(c).is_some()))
        .collect();
    let mut sections = Vec::new();
    let mut k = Table::keys();
    k.kv("parameters", s.parameters.join(", "));
    k.kv("configurations", s.configurations.len().to_string());
    k.kv("base samples per configuration", s.samples.to_string());
    k.kv("seed", s.seed.to_string());
    k.kv(
        "offsets",
        format!(
            "Δα uniform in ±{} deg, Δβ uniform in ±{} mm",
            s.alpha_range_deg, s.beta_range_mm
        ),
    );
    k.kv("ctcr version", env!("CARGO_PKG_VERSION"));
    sections.push(Section::new("summary", "Summary", k.html()));

    let panels: Vec<(&str, Vec<Vec<f64>>)> = present
        .iter()
        .map(|(_, title, f)| {
            (
                *title,
                s.configurations
                    .iter()
                    .filter_map(|c| f(c).map(|ix| ix.st.clone()))
                    .collect(),
            )
        })
        .collect();
    let tips: Vec<[f64; 3]> = s.configurations.iter().map(|c| c.tip_mm).collect();
    let cap = "Fig. 3: total effects S_T of each home offset on the tip errors per configuration, and where the configurations put the tip (numbered).";
    let fig = match sensitivity_svg(&s.parameters, &panels, &tips) {
        Ok(svg) => doc::figure(&svg, cap),
        Err(e) => doc::missing_figure(cap, &e.to_string()),
    };
    sections.push(Section::new("figure", "Figure 3", fig));

    for (id, title, f) in &present {
        let mut body = Html::default();
        body.push(Html::raw("<h3>Mean over configurations</h3>"));
        let mut mt = Table::new(&["parameter", "mean S1", "mean S_T"]);
        for (p, name) in s.parameters.iter().enumerate() {
            let rows: Vec<&Indices> = s.configurations.iter().filter_map(|c| f(c)).collect();
            let m = rows.len().max(1) as f64;
            mt.row(vec![
                Html::text(name),
                num(rows.iter().map(|ix| ix.s1[p]).sum::<f64>() / m, 3),
                num(rows.iter().map(|ix| ix.st[p]).sum::<f64>() / m, 3),
            ]);
        }
        body.push(mt.html());
        for (label, pick) in [
            ("S1 (first order) ± confidence half-width", 0usize),
            ("S_T (total effect) ± confidence half-width", 1usize),
        ] {
            body.push(Html::raw(format!("<h3>{}</h3>", doc::escape(label))));
            let mut head: Vec<&str> = vec!["configuration"];
            head.extend(s.parameters.iter().map(String::as_str));
            let mut t = Table::new(&head);
            for c in &s.configurations {
                let Some(ix) = f(c) else { continue };
                let (v, conf) = if pick == 0 {
                    (&ix.s1, &ix.s1_conf)
                } else {
                    (&ix.st, &ix.st_conf)
                };
                let mut cells = vec![Html::text(c.config.to_string())];
                cells.extend(v.iter().zip(conf).map(|(&x, &h)| {
                    Html::raw(format!("{} ± {}", num(x, 3).as_str(), num(h, 3).as_str()))
                }));
                t.row(cells);
            }
            body.push(t.html());
        }
        sections.push(Section::new(
            &format!("indices-{id}"),
            format!("Indices: {title}"),
            body,
        ));
    }

    let mut ct = Table::new(&[
        "configuration",
        "α (deg)",
        "β (mm)",
        "tip (mm)",
        "mean position error (mm)",
        "mean orientation error (deg)",
    ]);
    let list = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:.2}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    for c in &s.configurations {
        ct.row(vec![
            Html::text(c.config.to_string()),
            Html::text(list(&c.alpha_deg)),
            Html::text(list(&c.beta_mm)),
            Html::text(list(&c.tip_mm)),
            doc::opt(c.mean_position_error_mm, |v| num(v, 3)),
            doc::opt(c.mean_orientation_error_deg, |v| num(v, 3)),
        ]);
    }
    sections.push(Section::new("configurations", "Configurations", ct.html()));
    let files: Vec<PathBuf> = provenance::files_under(dir, 100_000)
        .into_iter()
        .filter(|f| f.parent() == Some(dir))
        .collect();
    sections.push(Section::new(
        "provenance",
        "Provenance",
        provenance::table(&provenance::entries(dir, &files)),
    ));
    Ok(page(
        "Sensitivity study",
        "Sobol' indices of the tip errors with respect to home offsets (the paper's Fig. 3)",
        &sections,
    ))
}

/// Writes [`sensitivity_report`] to `dir/report.html` and returns its path.
pub fn write_sensitivity_report(dir: &Path) -> Result<PathBuf, ReportError> {
    write_into(dir, &sensitivity_report(dir)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn study(params: &str, st: &str) -> String {
        format!(
            r#"{{"parameters": {params}, "samples": 10, "seed": 1, "alpha_range_deg": 5, "beta_range_mm": 3,
             "configurations": [{{"config": 1, "alpha_deg": [1, 2], "beta_mm": [-3, -2], "tip_mm": [1, 2, 3],
               "mean_position_error_mm": 0.5, "mean_orientation_error_deg": 0.1,
               "position": {{"s1": [0.5, 0.2], "s1_conf": [0.1, 0.1], "st": {st}, "st_conf": [0.1, 0.1]}}}}]}}"#
        )
    }

    /// Fig. 3 and the S1/S_T tables with their intervals are in the page;
    /// parameter names are escaped; rows of the wrong length are refused.
    #[test]
    fn a_study_reports_fig3_and_index_tables() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join(SENSITIVITY_JSON);
        std::fs::write(&p, study(r#"["<i>a", "b"]"#, "[0.6, 0.3]")).unwrap();
        let html = sensitivity_report(d.path()).unwrap();
        assert_eq!(html.matches("<svg").count(), 1);
        assert!(html.contains("S1 (first order)") && html.contains("S_T (total effect)"));
        assert!(html.contains("0.600</span> ± <span class=\"num\">0.100"));
        assert!(!html.contains("<i>a") && html.contains("&lt;i&gt;a"));
        // Only the output that was computed gets a section.
        assert!(!html.contains("Indices: tip orientation error"));
        std::fs::write(&p, study(r#"["a", "b"]"#, "[0.6]")).unwrap();
        let e = sensitivity_report(d.path()).unwrap_err();
        assert!(e.to_string().contains("one value per parameter"), "{e}");
    }
}
