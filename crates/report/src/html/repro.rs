//! The report of a reproducibility study (`ctcr repro`): the paper's Figs. 8
//! and 9 with the table of σ, its confidence interval and the accuracy
//! against the simulated truth.

use std::path::{Path, PathBuf};

use ctcr_calib::stats::{PValues, SeriesStats};
use serde::Deserialize;

use super::doc::{self, num, page, sci, signed, Html, Section, Table};
use super::provenance;
use super::{read_json, write_into, FolderKind, ReportError};
use crate::{pvalue_svg, reproducibility_svg};

/// The study's result file.
pub(crate) const REPRO_JSON: &str = "repro.json";

/// One series and tube of `repro.json`.
#[derive(Debug, Deserialize)]
struct SeriesRow {
    series: String,
    tube: usize,
    n: usize,
    mean_deg: f64,
    sigma_deg: f64,
    ci_low_deg: f64,
    ci_high_deg: f64,
    #[serde(default)]
    bias_deg: Option<f64>,
    #[serde(default)]
    rms_error_deg: Option<f64>,
}

/// One tube's p-value matrix of `repro.json`.
#[derive(Debug, Deserialize)]
struct PRow {
    tube: usize,
    series: Vec<String>,
    p: Vec<Vec<f64>>,
}

/// `repro.json`.
#[derive(Debug, Deserialize)]
struct Repro {
    runs: usize,
    seed: u64,
    #[serde(default)]
    manual_sigma_deg: Option<f64>,
    #[serde(default = "default_confidence")]
    confidence: f64,
    series: Vec<SeriesRow>,
    #[serde(default)]
    p_values: Vec<PRow>,
}

fn default_confidence() -> f64 {
    0.95
}

/// The report of the study in `dir` (its `repro.json`) as one HTML
/// document. Refused when `repro.json` is missing or does not hold a study.
pub fn repro_report(dir: &Path) -> Result<String, ReportError> {
    let path = dir.join(REPRO_JSON);
    let r: Repro = read_json(&path, FolderKind::Repro)?;
    let stats: Vec<SeriesStats> = r
        .series
        .iter()
        .map(|s| SeriesStats {
            series: s.series.clone(),
            tube: s.tube,
            n: s.n,
            mean_deg: s.mean_deg,
            sigma_deg: s.sigma_deg,
            ci_low_deg: s.ci_low_deg,
            ci_high_deg: s.ci_high_deg,
        })
        .collect();
    let ps: Vec<PValues> = r
        .p_values
        .iter()
        .filter(|m| !m.series.is_empty())
        .map(|m| PValues {
            tube: m.tube,
            series: m.series.clone(),
            p: m.p.clone(),
        })
        .collect();
    let mut sections = Vec::new();
    let mut k = Table::keys();
    k.kv("calibrations per series", r.runs.to_string());
    k.kv("seed", r.seed.to_string());
    if let Some(m) = r.manual_sigma_deg {
        k.kv("σ of the manual (visual) series", format!("{m} deg"));
    }
    k.kv(
        "confidence of the σ interval",
        format!("{:.0} %", r.confidence * 100.0),
    );
    k.kv("ctcr version", env!("CARGO_PKG_VERSION"));
    sections.push(Section::new("summary", "Summary", k.html()));
    let fig8 = "Fig. 8: reproducibility σ of each series per tube on a log scale; whiskers: the confidence interval of σ.";
    let fig9 = "Fig. 9: F-test p-values of each pair of series per tube (H0: equal variances); dashed: the 5 % level.";
    let mut figs = Html::default();
    figs.push(match reproducibility_svg(&stats) {
        Ok(svg) => doc::figure(&svg, fig8),
        Err(e) => doc::missing_figure(fig8, &e.to_string()),
    });
    figs.push(match pvalue_svg(&ps) {
        Ok(svg) => doc::figure(&svg, fig9),
        Err(e) => doc::missing_figure(fig9, &e.to_string()),
    });
    sections.push(Section::new("figures", "Figures 8 and 9", figs));
    let mut t = Table::new(&[
        "series",
        "tube",
        "N",
        "mean α_c (deg)",
        "σ (deg)",
        "CI of σ (deg)",
        "bias vs truth (deg)",
        "RMS error (deg)",
    ]);
    for s in &r.series {
        t.row(vec![
            Html::text(&s.series),
            Html::text(s.tube.to_string()),
            Html::text(s.n.to_string()),
            signed(s.mean_deg, 5),
            num(s.sigma_deg, 6),
            Html::raw(format!(
                "[{}, {}]",
                num(s.ci_low_deg, 6).as_str(),
                num(s.ci_high_deg, 6).as_str()
            )),
            doc::opt(s.bias_deg, |v| signed(v, 6)),
            doc::opt(s.rms_error_deg, |v| num(v, 6)),
        ]);
    }
    let mut body = t.html();
    for m in &ps {
        body.push(Html::raw(format!(
            "<h3>F-test p-values, tube {}</h3>",
            m.tube
        )));
        let mut head: Vec<&str> = vec![""];
        head.extend(m.series.iter().map(String::as_str));
        let mut pt = Table::new(&head);
        for (a, row) in m.p.iter().enumerate() {
            let mut cells = vec![Html::text(m.series.get(a).cloned().unwrap_or_default())];
            cells.extend(row.iter().map(|&p| sci(p)));
            pt.row(cells);
        }
        body.push(pt.html());
    }
    sections.push(Section::new(
        "table",
        "σ, confidence intervals and accuracy",
        body,
    ));
    let files: Vec<PathBuf> = provenance::files_under(dir, 100_000)
        .into_iter()
        .filter(|f| f.parent() == Some(dir))
        .collect();
    let sessions = dir.join("sessions");
    let mut prov = Html::para(format!(
        "The study's files in {}{}.",
        dir.display(),
        if sessions.is_dir() {
            "; each calibration's session folder is under sessions/ (ctcr report sessions/NAME describes one)"
        } else {
            ""
        }
    ));
    prov.push(provenance::table(&provenance::entries(dir, &files)));
    sections.push(Section::new("provenance", "Provenance", prov));
    Ok(page(
        "Reproducibility study",
        "The paper's experiment (III-B) on the simulated bench: repeated calibrations per sensor series",
        &sections,
    ))
}

/// Writes [`repro_report`] to `dir/report.html` and returns its path.
pub fn write_repro_report(dir: &Path) -> Result<PathBuf, ReportError> {
    write_into(dir, &repro_report(dir)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A study's figures and tables are in the page, series names are
    /// escaped, and a file that is not a study is refused with its path.
    #[test]
    fn a_study_reports_figures_tables_and_escapes_names() {
        let d = tempfile::tempdir().unwrap();
        let json = r#"{"runs": 3, "seed": 1, "manual_sigma_deg": 0.5, "confidence": 0.95,
          "series": [
            {"series": "<em>", "tube": 1, "n": 3, "values_deg": [1,2,3], "mean_deg": 2.0,
             "sigma_deg": 1.0, "ci_low_deg": 0.5, "ci_high_deg": 6.0, "bias_deg": 0.1, "rms_error_deg": 0.2},
            {"series": "hall", "tube": 1, "n": 3, "mean_deg": 2.0,
             "sigma_deg": 0.01, "ci_low_deg": 0.005, "ci_high_deg": 0.06}],
          "p_values": [{"tube": 1, "series": ["<em>", "hall"], "p": [[1, 1e-6], [1e-6, 1]]}]}"#;
        std::fs::write(d.path().join(REPRO_JSON), json).unwrap();
        let html = repro_report(d.path()).unwrap();
        assert_eq!(html.matches("<svg").count(), 2);
        assert!(!html.contains("<em>"));
        assert!(html.contains("&lt;em&gt;"));
        assert!(html.contains("F-test p-values, tube 1"));
        std::fs::write(d.path().join(REPRO_JSON), "{\"runs\": \"x\"}").unwrap();
        let e = repro_report(d.path()).unwrap_err();
        assert!(e.to_string().contains("repro.json"), "{e}");
    }
}
