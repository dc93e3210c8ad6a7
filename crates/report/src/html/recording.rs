//! One recording in a report: S-8..S-10 run again on its streams, and what
//! they give drawn and tabled (the same part serves the session report and
//! the single-recording report).

use std::path::{Path, PathBuf};

use ctcr_calib::io::{self, Loaded};
use ctcr_calib::{calibrate_loaded, CalibFailure, Calibration, PassFit, Settings};

use super::doc::{self, callout, num, page, signed, Html, Level, Section, Table};
use super::figures::{fits_svg, time_svg, FcpCurve, TimeView};
use super::provenance;
use super::{read_text, ReportError};

/// What S-8..S-10 made of a recording.
pub(crate) enum Outcome {
    /// A home.
    Calibrated(Box<Calibration>),
    /// A failure, with what was found before it.
    Failed(Box<CalibFailure>),
}

/// A recording read and processed.
pub(crate) struct Processed {
    /// The joint stream.
    pub joint: Loaded,
    /// The sensor stream.
    pub signal: Loaded,
    /// The calibration.
    pub outcome: Outcome,
}

impl Processed {
    /// The calibration, if it succeeded.
    pub(crate) fn calibration(&self) -> Option<&Calibration> {
        match &self.outcome {
            Outcome::Calibrated(c) => Some(c),
            Outcome::Failed(_) => None,
        }
    }

    /// The warnings of the processing (the reader's repairs first).
    pub(crate) fn warnings(&self) -> &[String] {
        match &self.outcome {
            Outcome::Calibrated(c) => &c.warnings,
            Outcome::Failed(f) => &f.diagnostics.warnings,
        }
    }

    /// First and last time stamp of the joint stream (s), if any.
    pub(crate) fn time_span_s(&self) -> Option<(f64, f64)> {
        let t = &self.joint.series.time_s;
        Some((*t.first()?, *t.last()?))
    }
}

/// Calibrates already loaded streams as `ctcr calibrate` and the session
/// workflow do: the raw columns are searched for saturation too, and the
/// reader's repairs lead the warnings.
pub(crate) fn process_loaded(joint: Loaded, signal: Loaded, settings: &Settings) -> Processed {
    let result = calibrate_loaded(&joint, &signal, settings);
    let outcome = match result {
        Ok(c) => Outcome::Calibrated(Box::new(c)),
        Err(f) => Outcome::Failed(Box::new(f)),
    };
    Processed {
        joint,
        signal,
        outcome,
    }
}

/// Reads `joint.csv` and `signal.csv` in `dir` (the contract's columns)
/// and calibrates them; `Err` with the reader's message when a file cannot
/// be read.
pub(crate) fn process_dir(dir: &Path, settings: &Settings) -> Result<Processed, String> {
    let joint = io::read_joint(&dir.join("joint.csv")).map_err(|e| e.to_string())?;
    let signal =
        io::read_signal(&dir.join("signal.csv"), settings.sensor).map_err(|e| e.to_string())?;
    Ok(process_loaded(joint, signal, settings))
}

/// "inductive signal (V)".
pub(crate) fn value_label(settings: &Settings) -> String {
    format!("{} signal ({})", settings.sensor, settings.sensor.unit())
}

/// The figures, tables and warnings of one recording; `what` names it in
/// captions (e.g. "tube 2, round 3, others from above").
pub(crate) fn body(p: &Processed, settings: &Settings, what: &str) -> Html {
    let mut out = Html::default();
    let (segments, passes, rest_noise, fcp, segmentation_fit) = match &p.outcome {
        Outcome::Calibrated(c) => (
            Some(c.segments_s),
            c.passes.iter().collect::<Vec<&PassFit>>(),
            c.rest_noise,
            Some(FcpCurve {
                params: &c.segmentation.params,
                t_r: c.segmentation.t_r,
                norm: c.normalisation,
            }),
            Some(&c.segmentation.fit),
        ),
        Outcome::Failed(f) => {
            out.push(callout(
                Level::Error,
                "S-8..S-10 failed on this recording",
                &[f.error.to_string()],
            ));
            let d = &f.diagnostics;
            (
                d.segments_s,
                d.passes.iter().collect(),
                d.rest_noise,
                None,
                d.segmentation.as_ref(),
            )
        }
    };
    out.push(callout(
        Level::Warning,
        "Warnings from processing",
        p.warnings(),
    ));
    if let Some(c) = p.calibration() {
        out.push(result_table(c));
    }
    out.push(diagnostics_table(segmentation_fit, &passes, rest_noise));
    if let Outcome::Calibrated(c) = &p.outcome {
        let sat: Vec<String> = c
            .saturation
            .iter()
            .map(|s| {
                let place = match s.place {
                    ctcr_calib::Place::Flank => "on a flank (removed before the fit)",
                    ctcr_calib::Place::Extremum => "at the extremum",
                };
                format!(
                    "pass {}: {} samples at {:.4} {} {place}",
                    s.pass,
                    s.samples,
                    s.level,
                    settings.sensor.unit()
                )
            })
            .collect();
        out.push(callout(
            Level::Note,
            "Saturated samples removed from the passes (S-9)",
            &sat,
        ));
    }
    let label = value_label(settings);
    let view = TimeView {
        signal_t: &p.signal.series.time_s,
        signal_v: &p.signal.series.value,
        joint_t: &p.joint.series.time_s,
        joint_a: &p.joint.series.value,
        segments_s: segments,
        fcp,
        windows: passes.iter().map(|x| x.window_s).collect(),
        value_label: label.clone(),
    };
    let time_caption = format!(
        "{what}: the raw signal and the joint angle against time (as in the paper's Fig. 5). \
         Green lines: the four section boundaries t_C found by S-9, labelled k|k+1; shaded: the \
         samples each pass's fit used; orange: the fitted f_cp. Lines are thinned to the figure's resolution."
    );
    out.push(
        match time_svg(&view, Path::new("the signal-against-time figure")) {
            Ok(svg) => doc::figure(&svg, &time_caption),
            Err(e) => doc::missing_figure(&time_caption, &e.to_string()),
        },
    );
    let fits_caption = format!(
        "{what}: each pass's samples against α with the fitted S-10 model and its extremum, \
         and below each the residuals with ±σ of the noise at rest (grey lines). At most 300 \
         samples of a pass are drawn; statistics use all."
    );
    if passes.is_empty() {
        out.push(doc::missing_figure(
            &fits_caption,
            "no pass was identified, so there is no fit to draw",
        ));
    } else {
        let model = settings.model();
        out.push(
            match fits_svg(
                &passes,
                model.as_ref(),
                rest_noise,
                &label,
                Path::new("the pass-fit figure"),
            ) {
                Ok(svg) => doc::figure(&svg, &fits_caption),
                Err(e) => doc::missing_figure(&fits_caption, &e.to_string()),
            },
        );
    }
    out
}

/// The home and lag of a calibrated recording.
fn result_table(c: &Calibration) -> Html {
    let mut t = Table::new(&[
        "α_cl (deg)",
        "α_cr (deg)",
        "α_c (deg)",
        "std err (deg)",
        "lag per direction (deg)",
        "noise at rest",
        "signal delay (s)",
        "samples used (synced)",
    ]);
    t.row(vec![
        signed(c.alpha_cl_deg, 5),
        signed(c.alpha_cr_deg, 5),
        signed(c.alpha_c_deg, 5),
        num(c.alpha_c_std_err_deg, 5),
        signed(c.half_hysteresis_deg, 5),
        doc::opt(c.rest_noise, doc::sci),
        num(c.signal_delay_s, 4),
        Html::text(c.synced.time_s.len().to_string()),
    ]);
    t.html()
}

/// Iterations, termination and residual RMS of each fit, and the passes'
/// RMS against the noise seen at rest (≈ 1 when the model describes the
/// signal).
fn diagnostics_table(
    segmentation: Option<&ctcr_calib::FitDiagnostics>,
    passes: &[&PassFit],
    rest_noise: Option<f64>,
) -> Html {
    let mut t = Table::new(&[
        "fit",
        "samples",
        "iterations",
        "evaluations",
        "termination",
        "residual RMS",
        "RMS / noise at rest",
    ]);
    if let Some(f) = segmentation {
        t.row(vec![
            Html::text("S-9 segmentation (normalised)"),
            Html::text(f.samples.to_string()),
            Html::text(f.iterations.to_string()),
            Html::text(f.evaluations.to_string()),
            Html::text(f.termination.as_str()),
            doc::sci(f.residual_rms),
            Html::text("–"),
        ]);
    }
    for (k, p) in passes.iter().enumerate() {
        let ratio = rest_noise
            .filter(|n| *n > 0.0)
            .map(|n| p.fit.residual_rms / n);
        t.row(vec![
            Html::text(format!(
                "S-10 pass {} (extremum {:+.5}° ± {:.5}°)",
                k + 1,
                p.alpha_extremum_deg,
                p.std_err_deg
            )),
            Html::text(p.fit.samples.to_string()),
            Html::text(p.fit.iterations.to_string()),
            Html::text(p.fit.evaluations.to_string()),
            Html::text(p.fit.termination.as_str()),
            doc::sci(p.fit.residual_rms),
            doc::opt(ratio, |r| num(r, 2)),
        ]);
    }
    t.html()
}

/// A recording already loaded, for [`recording_report`].
pub struct RecordingSource<'a> {
    /// Page title (e.g. the signal file's name).
    pub title: String,
    /// The joint stream as read.
    pub joint: &'a Loaded,
    /// The sensor stream as read.
    pub signal: &'a Loaded,
    /// Processing settings.
    pub settings: Settings,
    /// The input files, for provenance (size and SHA-256 of each).
    pub files: Vec<PathBuf>,
}

/// The report of one recording: S-8..S-10 run on the loaded streams, the
/// home or the failure, the figures, the fit diagnostics and the input
/// files' provenance. A recording that does not calibrate still gets a
/// report showing how far it got.
pub fn recording_report(src: &RecordingSource<'_>) -> Result<String, ReportError> {
    let p = process_loaded(src.joint.clone(), src.signal.clone(), &src.settings);
    let root = common_parent(&src.files);
    Ok(single_page(
        &src.title,
        &p,
        &src.settings,
        &root,
        &src.files,
    ))
}

/// The report of a recording folder holding `joint.csv` and `signal.csv`
/// (the contract's columns): its sensor and settings come from the
/// `session.toml` of the session it lies in (up to three folders up), else
/// from `settings`; refused with [`ReportError::NoSensor`] when neither
/// names one.
pub fn recording_dir_report(dir: &Path, settings: Option<Settings>) -> Result<String, ReportError> {
    let from_session = dir
        .ancestors()
        .skip(1)
        .take(3)
        .find(|a| a.join("session.toml").is_file())
        .map(|a| -> Result<Settings, ReportError> {
            let info = ctcr_workflow::session::read_info(a).map_err(|e| ReportError::Invalid {
                path: a.join("session.toml"),
                detail: e.to_string(),
            })?;
            Ok(info.settings())
        })
        .transpose()?;
    let settings = from_session
        .or(settings)
        .ok_or_else(|| ReportError::NoSensor {
            path: dir.to_path_buf(),
        })?;
    for f in ["joint.csv", "signal.csv"] {
        // Unreadable files are refused here with the path; a readable file
        // with bad rows is the reader's to describe.
        read_text(&dir.join(f))?;
    }
    let p = process_dir(dir, &settings).map_err(|detail| ReportError::Invalid {
        path: dir.to_path_buf(),
        detail,
    })?;
    let files = provenance::files_under(dir, 10_000)
        .into_iter()
        .filter(|f| f.parent() == Some(dir))
        .collect::<Vec<_>>();
    let title = format!("Recording {}", dir.display());
    Ok(single_page(&title, &p, &settings, dir, &files))
}

/// The deepest folder holding every file (for showing relative paths).
fn common_parent(files: &[PathBuf]) -> PathBuf {
    let mut root = match files.first().and_then(|f| f.parent()) {
        Some(p) => p.to_path_buf(),
        None => return PathBuf::new(),
    };
    for f in files {
        while !f.starts_with(&root) {
            if !root.pop() {
                return PathBuf::new();
            }
        }
    }
    root
}

/// The single-recording page.
fn single_page(
    title: &str,
    p: &Processed,
    settings: &Settings,
    root: &Path,
    files: &[PathBuf],
) -> String {
    let mut summary = Table::keys();
    summary.kv("sensor", settings.sensor.to_string());
    summary.kv(
        "status",
        match &p.outcome {
            Outcome::Calibrated(c) => Html::raw(format!(
                "<span class=\"status-ok\">calibrated: α_c = {:+.5}° ± {:.5}°</span>",
                c.alpha_c_deg, c.alpha_c_std_err_deg
            )),
            Outcome::Failed(f) => Html::raw(format!(
                "<span class=\"status-bad\">{}</span>",
                doc::escape(&f.error.to_string())
            )),
        },
    );
    summary.kv(
        "samples",
        format!(
            "{} signal, {} joint",
            p.signal.series.len(),
            p.joint.series.len()
        ),
    );
    if let Some((a, b)) = p.time_span_s() {
        let start = doc::utc(a).unwrap_or_else(|| format!("t = {a:.3} s (bench clock)"));
        summary.kv("recorded", format!("{start}, {}", doc::duration(b - a)));
    }
    summary.kv(
        "signal delay applied (s)",
        format!("{}", settings.signal_delay_s),
    );
    summary.kv("ctcr version", env!("CARGO_PKG_VERSION"));
    let sections = vec![
        Section::new("summary", "Summary", summary.html()),
        Section::new(
            "recording",
            "Recording",
            body(p, settings, "this recording"),
        ),
        Section::new(
            "provenance",
            "Provenance",
            provenance::table(&provenance::entries(root, files)),
        ),
    ];
    page(
        title,
        "Rotational home calibration of one recording (S-8..S-10)",
        &sections,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A folder outside any session needs the sensor to be named.
    #[test]
    fn a_lone_recording_needs_its_sensor_named() {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join("joint.csv"), "time_s,alpha_deg\n").unwrap();
        std::fs::write(d.path().join("signal.csv"), "time_s,value\n").unwrap();
        let e = recording_dir_report(d.path(), None).unwrap_err();
        assert!(matches!(e, ReportError::NoSensor { .. }), "{e}");
    }

    /// Garbage files give a report-free typed error, never a panic.
    #[test]
    fn garbage_recordings_are_refused_with_the_readers_message() {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join("joint.csv"), [0xff, 0xfe, 0x00]).unwrap();
        std::fs::write(d.path().join("signal.csv"), "time_s,value\n1,2\n").unwrap();
        let s = Settings::new(ctcr_calib::SensorKind::Inductive);
        let e = recording_dir_report(d.path(), Some(s)).unwrap_err();
        assert!(e.to_string().contains("joint.csv"), "{e}");
        std::fs::write(d.path().join("joint.csv"), "time_s,alpha_deg\n0,1\n").unwrap();
        let e = recording_dir_report(d.path(), Some(s));
        // A readable but useless recording still gets a page that says why.
        match e {
            Ok(html) => assert!(html.contains("S-8..S-10 failed"), "{html}"),
            Err(e) => assert!(matches!(e, ReportError::Invalid { .. }), "{e}"),
        }
    }
}
