//! `ctcr report DIR`: one self-contained HTML page for a session, a
//! reproducibility or sensitivity study, or a single recording's folder.

use std::path::PathBuf;

use ctcr_calib::{SensorKind, Settings};
use ctcr_report::html::{self, FolderKind, ReportError};

use crate::Failure;

#[derive(clap::Args)]
pub struct Args {
    /// Folder written by `ctcr run` (session.toml), `ctcr repro`
    /// (repro.json), `ctcr sensitivity` (sensitivity.json), `ctcr identify`
    /// (identify.json), or a recording folder (joint.csv + signal.csv). The
    /// report goes to DIR/report.html.
    dir: PathBuf,
    /// Sensor of a recording folder that lies in no session (inductive,
    /// hall or em); a session's recordings take theirs from session.toml.
    #[arg(long)]
    sensor: Option<SensorKind>,
    /// Sensor clock delay (s) for such a recording: a sample stamped t was
    /// taken at t − delay.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    signal_delay_s: f64,
}

pub fn run(a: Args) -> Result<(), Failure> {
    crate::failure::finite_signal_delay(a.signal_delay_s)?;
    let settings = a.sensor.map(|s| Settings {
        signal_delay_s: a.signal_delay_s,
        ..Settings::new(s)
    });
    let (kind, path) = html::write_report(&a.dir, settings).map_err(|e| match e {
        ReportError::NoSensor { .. } => Failure::input(format!("{e} with --sensor")),
        ReportError::UnknownFolder { .. } | ReportError::Read { .. } => Failure::input(e),
        ReportError::Invalid { .. } => Failure::input(e),
        // The library names no command; the CLI says which writes the file.
        ReportError::NotItsKind { kind, .. } => Failure::input(format!(
            "{e}; {} writes it",
            match kind {
                FolderKind::Repro => "ctcr repro",
                FolderKind::Sensitivity => "ctcr sensitivity",
                FolderKind::Identify => "ctcr identify or ctcr run --level2",
                FolderKind::Session => "ctcr run",
                FolderKind::Recording => "a recorder or ctcr simulate-recording",
            }
        )),
        other => Failure::failed(other),
    })?;
    let what = match kind {
        FolderKind::Session => "session",
        FolderKind::Repro => "reproducibility study",
        FolderKind::Sensitivity => "sensitivity study",
        FolderKind::Identify => "Level-2 identification",
        FolderKind::Recording => "recording",
    };
    crate::outln!("wrote the {what} report {}", path.display());
    Ok(())
}
