//! Self-contained HTML reports: one file per session folder, reproducibility
//! study, sensitivity study or single recording, with every figure inline
//! as SVG and the style sheet inline. The page loads nothing from elsewhere,
//! needs no JavaScript, and prints on A4.
//!
//! * [`session_report`] / [`write_session_report`]: a `ctcr run` folder.
//! * [`repro_report`] / [`write_repro_report`]: a `ctcr repro` folder.
//! * [`sensitivity_report`] / [`write_sensitivity_report`]: a
//!   `ctcr sensitivity` folder.
//! * [`recording_report`]: one recording already loaded (`ctcr calibrate`);
//!   [`recording_dir_report`]: a folder holding `joint.csv` and `signal.csv`.
//! * [`identify_report`] / [`write_identify_report`]: a `ctcr identify`
//!   folder (`identify.json`); a session with Level 2 shows it as a section.
//! * [`detect`], [`report`], [`write_report`]: any of these folders.
//!
//! Every text that comes from a file (robot names, notes, warnings, bench
//! text) is HTML-escaped.

use std::path::{Path, PathBuf};

use crate::PlotError;

mod doc;
mod figures;
mod level2;
mod provenance;
mod recording;
mod repro;
mod sensitivity;
mod session;
mod sha256;

pub use doc::escape;
pub use level2::{identify_report, write_identify_report};
pub use recording::{recording_dir_report, recording_report, RecordingSource};
pub use repro::{repro_report, write_repro_report};
pub use sensitivity::{sensitivity_report, write_sensitivity_report};
pub use session::{session_report, write_session_report};

/// The report's file name inside the folder it describes.
pub const REPORT_FILE: &str = "report.html";

/// Why a report could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// An input file is missing or unreadable.
    #[error("cannot read {path}: {detail}")]
    Read {
        /// The file.
        path: PathBuf,
        /// What went wrong, and what to do.
        detail: String,
    },
    /// An input file was read but does not hold what it should.
    #[error("{path}: {detail}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        detail: String,
    },
    /// A folder's `repro.json`, `sensitivity.json` or `identify.json` that
    /// does not hold what that kind of folder holds (the CLI adds which
    /// command writes it).
    #[error("{path}: not {} ({source})", kind.a_what())]
    NotItsKind {
        /// The file.
        path: PathBuf,
        /// The kind of folder it defines.
        kind: FolderKind,
        /// The parser's error.
        #[source]
        source: serde_json::Error,
    },
    /// The folder is none of the kinds a report describes.
    #[error("{path} holds no session.toml, repro.json, sensitivity.json, identify.json or joint.csv + signal.csv: give a folder written by ctcr run, repro, sensitivity, identify or a recording folder")]
    UnknownFolder {
        /// The folder.
        path: PathBuf,
    },
    /// A recording folder outside a session, whose sensor kind nothing
    /// names.
    #[error("{path}: no session.toml above this recording names its sensor; say which sensor recorded it")]
    NoSensor {
        /// The folder.
        path: PathBuf,
    },
    /// A figure could not be drawn.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// The report could not be written.
    #[error("cannot write {path}: {detail}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The system's message.
        detail: String,
    },
}

/// What kind of folder a report describes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FolderKind {
    /// A session (`session.toml`).
    Session,
    /// A reproducibility study (`repro.json`).
    Repro,
    /// A sensitivity study (`sensitivity.json`).
    Sensitivity,
    /// A Level-2 identification (`identify.json`).
    Identify,
    /// One recording (`joint.csv` and `signal.csv`).
    Recording,
}

impl FolderKind {
    /// What its defining file holds, with its article.
    fn a_what(self) -> &'static str {
        match self {
            FolderKind::Session => "a session",
            FolderKind::Repro | FolderKind::Sensitivity => "a study",
            FolderKind::Identify => "an identification",
            FolderKind::Recording => "a recording",
        }
    }
}

/// Which kind of folder `dir` is, by the files that define each kind, in
/// this order: `session.toml`, `repro.json`, `sensitivity.json`,
/// `identify.json`, `joint.csv` with `signal.csv`.
pub fn detect(dir: &Path) -> Result<FolderKind, ReportError> {
    if !dir.is_dir() {
        return Err(ReportError::Read {
            path: dir.to_path_buf(),
            detail: "no such folder".into(),
        });
    }
    let has = |f: &str| dir.join(f).is_file();
    if has("session.toml") {
        Ok(FolderKind::Session)
    } else if has(repro::REPRO_JSON) {
        Ok(FolderKind::Repro)
    } else if has(sensitivity::SENSITIVITY_JSON) {
        Ok(FolderKind::Sensitivity)
    } else if has(level2::IDENTIFY_JSON) {
        Ok(FolderKind::Identify)
    } else if has("joint.csv") && has("signal.csv") {
        Ok(FolderKind::Recording)
    } else {
        Err(ReportError::UnknownFolder {
            path: dir.to_path_buf(),
        })
    }
}

/// The report of `dir`, whatever kind of folder it is ([`detect`]); a
/// recording folder takes its sensor from the `session.toml` of the
/// session it lies in, or from `settings` when it lies in none.
pub fn report(
    dir: &Path,
    settings: Option<ctcr_calib::Settings>,
) -> Result<(FolderKind, String), ReportError> {
    let kind = detect(dir)?;
    let html = match kind {
        FolderKind::Session => session_report(dir)?,
        FolderKind::Repro => repro_report(dir)?,
        FolderKind::Sensitivity => sensitivity_report(dir)?,
        FolderKind::Identify => identify_report(dir)?,
        FolderKind::Recording => recording_dir_report(dir, settings)?,
    };
    Ok((kind, html))
}

/// Writes [`report`] to `dir/report.html` and returns its path.
pub fn write_report(
    dir: &Path,
    settings: Option<ctcr_calib::Settings>,
) -> Result<(FolderKind, PathBuf), ReportError> {
    let (kind, html) = report(dir, settings)?;
    Ok((kind, write_into(dir, &html)?))
}

/// Writes `html` to `dir/report.html` and returns its path.
fn write_into(dir: &Path, html: &str) -> Result<PathBuf, ReportError> {
    let path = dir.join(REPORT_FILE);
    write_file(&path, html)?;
    Ok(path)
}

/// Writes `html` to `path` through a temporary file beside it, so that a
/// reader never sees half a report.
pub fn write_file(path: &Path, html: &str) -> Result<(), ReportError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| REPORT_FILE.to_string());
    let tmp = path.with_file_name(format!(".{name}.tmp"));
    let result = std::fs::write(&tmp, html).and_then(|()| std::fs::rename(&tmp, path));
    result.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        ReportError::Write {
            path: path.to_path_buf(),
            detail: e.to_string(),
        }
    })
}

/// The defining JSON file of a `kind` folder at `path`, read and parsed.
pub(crate) fn read_json<T: serde::de::DeserializeOwned>(
    path: &Path,
    kind: FolderKind,
) -> Result<T, ReportError> {
    let text = read_text(path)?;
    serde_json::from_str(&text).map_err(|source| ReportError::NotItsKind {
        path: path.to_path_buf(),
        kind,
        source,
    })
}

/// A file read as UTF-8 text, or why not.
pub(crate) fn read_text(path: &Path) -> Result<String, ReportError> {
    let bytes = std::fs::read(path).map_err(|e| ReportError::Read {
        path: path.to_path_buf(),
        detail: e.to_string(),
    })?;
    String::from_utf8(bytes).map_err(|e| ReportError::Invalid {
        path: path.to_path_buf(),
        detail: format!(
            "not UTF-8 text (invalid byte at {}); it is not a file ctcr wrote",
            e.utf8_error().valid_up_to()
        ),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Folder kinds are told apart by their defining files; anything else
    /// is refused with a message naming the kinds.
    #[test]
    fn folder_kinds_are_detected_by_their_defining_files() {
        let d = tempfile::tempdir().unwrap();
        let e = detect(d.path()).unwrap_err();
        assert!(e.to_string().contains("session.toml"), "{e}");
        std::fs::write(d.path().join("joint.csv"), "").unwrap();
        std::fs::write(d.path().join("signal.csv"), "").unwrap();
        assert_eq!(detect(d.path()).unwrap(), FolderKind::Recording);
        std::fs::write(d.path().join("sensitivity.json"), "{}").unwrap();
        assert_eq!(detect(d.path()).unwrap(), FolderKind::Sensitivity);
        std::fs::write(d.path().join("repro.json"), "{}").unwrap();
        assert_eq!(detect(d.path()).unwrap(), FolderKind::Repro);
        std::fs::write(d.path().join("session.toml"), "").unwrap();
        assert_eq!(detect(d.path()).unwrap(), FolderKind::Session);
        assert!(matches!(
            detect(&d.path().join("nope")),
            Err(ReportError::Read { .. })
        ));
    }

    /// A report is written whole: no temporary file is left beside it.
    #[test]
    fn reports_are_written_whole() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join(REPORT_FILE);
        write_file(&p, "<!DOCTYPE html>").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "<!DOCTYPE html>");
        let names: Vec<_> = std::fs::read_dir(d.path()).unwrap().collect();
        assert_eq!(names.len(), 1);
        let e = write_file(&d.path().join("no/such/dir/r.html"), "x").unwrap_err();
        assert!(matches!(e, ReportError::Write { .. }), "{e}");
    }
}
