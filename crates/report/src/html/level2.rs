//! The Level-2 part of a report: what `identify.json` holds (the
//! parameters with their uncertainties, the identifiability check, the
//! correlations, the tip errors before and after), as a section of a
//! session's report (`DIR/level2/`) or as the page of a `ctcr identify`
//! folder.

use std::path::Path;

use ctcr_level2::IdentifyReport;

use super::doc::{self, num, page, sci, signed, Html, Section, Table};
use super::provenance;
use super::{read_json, write_into, FolderKind, ReportError};

/// The identification's record in its folder.
pub(crate) const IDENTIFY_JSON: &str = "identify.json";

/// The identification in `dir/identify.json`.
pub(crate) fn load(dir: &Path) -> Result<IdentifyReport, ReportError> {
    read_json(&dir.join(IDENTIFY_JSON), FolderKind::Identify)
}

/// The body of the Level-2 section for `r`.
pub(crate) fn body(r: &IdentifyReport) -> Html {
    let mut out = Html::default();
    let mut k = Table::keys();
    k.kv("poses fitted", r.poses_fitted.to_string());
    if let Some(h) = &r.holdout_poses {
        k.kv("poses held out (scored only)", h.len().to_string());
    }
    k.kv(
        "tip RMS error, fitted poses",
        format!(
            "{} mm with the nominal robot → {} mm identified",
            num(r.tip_rms_before_mm, 4).as_str(),
            num(r.tip_rms_after_mm, 4).as_str()
        ),
    );
    if let (Some(b), Some(a)) = (r.holdout_tip_rms_before_mm, r.holdout_tip_rms_after_mm) {
        k.kv(
            "tip RMS error, held-out poses",
            format!("{} mm → {} mm", num(b, 4).as_str(), num(a, 4).as_str()),
        );
    }
    k.kv(
        "tracker noise estimated from the residuals",
        format!("{} mm per axis", num(r.noise_sigma_mm, 4).as_str()),
    );
    k.kv(
        "least squares",
        format!(
            "{} after {} model evaluations",
            r.termination, r.evaluations
        ),
    );
    out.push(k.html());
    let held: Vec<String> = r
        .params
        .iter()
        .filter(|p| p.held)
        .map(|p| format!("{}: {}", p.name, p.held_reason.as_deref().unwrap_or("held")))
        .collect();
    if !held.is_empty() {
        out.push(doc::callout(
            doc::Level::Warning,
            "Held at nominal: the poses cannot determine these",
            &held,
        ));
    }
    let dropped: Vec<String> = r
        .dropped
        .iter()
        .map(|d| format!("pose {}: {}", d.pose, d.reason))
        .collect();
    if !dropped.is_empty() {
        out.push(doc::callout(doc::Level::Warning, "Poses dropped", &dropped));
    }
    if !r.outliers.is_empty() {
        let list: Vec<String> = r.outliers.iter().map(|p| format!("pose {p}")).collect();
        out.push(doc::callout(
            doc::Level::Note,
            "Down-weighted as outliers by the robust loss",
            &list,
        ));
    }
    let mut t = Table::new(&["parameter", "nominal", "identified", "std err", "change"]);
    for p in &r.params {
        t.row(vec![
            Html::text(&p.name),
            num(p.nominal, 5),
            if p.held {
                Html::text("held")
            } else {
                num(p.value, 5)
            },
            if p.held {
                Html::text("–")
            } else {
                sci(p.std_err)
            },
            signed(p.value - p.nominal, 5),
        ]);
    }
    out.push(t.html());
    let caption = "Tip error per pose with the nominal robot (red) and the identified one (blue), log scale; triangles: held out of the fit.";
    out.push(match crate::tip_error_svg(r) {
        Ok(svg) => doc::figure(&svg, caption),
        Err(e) => doc::missing_figure(caption, &e.to_string()),
    });
    if !r.correlation.is_empty() {
        let names: Vec<String> = (1..=r.params.len()).map(|k| k.to_string()).collect();
        let mut head = vec!["correlation"];
        head.extend(names.iter().map(String::as_str));
        let mut c = Table::new(&head);
        for (k, row) in r.correlation.iter().enumerate() {
            let mut cells = vec![Html::text(format!(
                "{} {}",
                k + 1,
                r.params.get(k).map_or("", |p| p.name.as_str())
            ))];
            cells.extend(row.iter().map(|v| signed(*v, 2)));
            c.row(cells);
        }
        out.push(c.html());
    }
    let sv: Vec<String> = r
        .singular_values
        .iter()
        .map(|v| format!("{v:.3e}"))
        .collect();
    out.push(Html::para(format!(
        "Singular values of the column-scaled Jacobian (the identifiability check): {}.",
        sv.join(", ")
    )));
    out
}

/// The Level-2 section of a report on the identification in `dir`, or a
/// section saying why it cannot be shown.
pub(crate) fn section(dir: &Path) -> Section {
    let content = match load(dir) {
        Ok(r) => body(&r),
        Err(e) => doc::callout(doc::Level::Error, "No identification", &[e.to_string()]),
    };
    Section::new("level2", "Level 2: geometric calibration", content)
}

/// The report of a `ctcr identify` output folder as one HTML document.
/// Refused when `identify.json` is missing or unreadable.
pub fn identify_report(dir: &Path) -> Result<String, ReportError> {
    let r = load(dir)?;
    let files = provenance::files_under(dir, 200);
    let sections = vec![
        Section::new("level2", "Level 2: geometric calibration", body(&r)),
        Section::new(
            "provenance",
            "Provenance",
            provenance::table(&provenance::entries(dir, &files)),
        ),
    ];
    Ok(page(
        "Level-2 identification",
        &format!("folder {}", dir.display()),
        &sections,
    ))
}

/// Writes [`identify_report`] to `dir/report.html` and returns its path.
pub fn write_identify_report(dir: &Path) -> Result<std::path::PathBuf, ReportError> {
    write_into(dir, &identify_report(dir)?)
}
