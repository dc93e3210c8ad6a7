//! Errors of the calibration pipeline.

use std::path::PathBuf;

/// How the warning ends that a recording's passes are implausibly slow or
/// fast by its clock; a front end recognises the warning by it and adds
/// how to give the unit (the library names no flag).
pub const TIME_UNIT_REMARK: &str = "if the time column is not in seconds, give its unit";

/// How the warning ends that a pass's fit is much worse than the noise
/// (a front end adds how to give the sensor kind).
pub const MODEL_REMARK: &str =
    "check the sensor kind, the target's geometry, or a disturbed or clipped signal";

/// How the warning ends that the two streams seem to run on different
/// clocks (a front end adds how to give the signal delay).
pub const CLOCK_REMARK: &str = "check the signal delay and the recorders' clocks";

/// Everything that can go wrong between a recording and a home angle.
///
/// [`CalibError::is_input_error`] separates unusable input (the CLI's exit 2)
/// from data that was read but allows no calibration (exit 1).
#[derive(Debug, thiserror::Error)]
pub enum CalibError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path} is empty: record the calibration motion first (S-7)")]
    Empty { path: PathBuf },
    #[error("{path} is not a readable text CSV ({detail}); export the recording as comma-separated UTF-8 text")]
    NotText { path: PathBuf, detail: String },
    #[error("{path} looks semicolon-separated; ctcr reads commas or tabs (semicolon files usually carry decimal commas: export with decimal points and commas, or e.g. `tr ';' ','` when the numbers use points)")]
    Semicolon { path: PathBuf },
    #[error("{path} has no header row (its first line '{first}' is all numbers): name its columns in order")]
    NoHeader { path: PathBuf, first: String },
    #[error("{path} has no column '{column}' (found: {found}); {hint}")]
    MissingColumn {
        path: PathBuf,
        column: String,
        found: String,
        hint: String,
        /// What the column is for (the CLI names the flag that renames it).
        role: ColumnRole,
    },
    #[error("{path} line {line}: {detail}")]
    BadRow {
        path: PathBuf,
        line: u64,
        detail: String,
    },
    #[error("{what} has {n} samples, at least {need} are needed")]
    TooFewSamples { what: String, n: usize, need: usize },
    #[error("the signal ({s0:.3}..{s1:.3} s) and joint ({j0:.3}..{j1:.3} s) streams do not overlap in time: they must share one clock")]
    NoOverlap { s0: f64, s1: f64, j0: f64, j1: f64 },
    #[error("the joint angle never moves (range {range_deg:.4}°): the recording holds no calibration motion")]
    NoMotion { range_deg: f64 },
    #[error(
        "the recording holds only one pass: S-7 must drive α from start to end and back again"
    )]
    OnePass,
    #[error(
        "the signal is constant: the target never reached the sensor (check sensor placement, S-3)"
    )]
    ConstantSignal,
    #[error("segmentation failed: {0}")]
    Segmentation(String),
    #[error("pass {pass} has no extremum inside its swept range ({detail}); widen the sweep or move the sensor so the target passes it")]
    NoExtremum { pass: usize, detail: String },
    #[error("the {what} fit did not converge ({reason}); the recording may not match the {sensor} model")]
    NotConverged {
        what: String,
        reason: String,
        sensor: String,
    },
    #[error("pass {pass}: the sensor saturates at the extremum ({samples} samples stuck at {level:.4} {unit}; {detail}), so the pass's extremum and the home are unknown; {advice}")]
    SaturatedExtremum {
        pass: usize,
        samples: usize,
        level: f64,
        unit: &'static str,
        detail: String,
        advice: String,
    },
    #[error("invalid setting: {0}")]
    Setting(String),
    #[error(transparent)]
    Lsq(#[from] ctcr_lsq::LsqError),
}

impl CalibError {
    /// True when the input itself is unusable (bad file, missing column, no
    /// overlap); false when the data was read but no calibration was possible.
    pub fn is_input_error(&self) -> bool {
        matches!(
            self,
            CalibError::Io { .. }
                | CalibError::Empty { .. }
                | CalibError::NotText { .. }
                | CalibError::Semicolon { .. }
                | CalibError::NoHeader { .. }
                | CalibError::MissingColumn { .. }
                | CalibError::BadRow { .. }
                | CalibError::TooFewSamples { .. }
                | CalibError::NoOverlap { .. }
                | CalibError::Setting(_)
        )
    }
}

/// What a column of a recording is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColumnRole {
    /// The timestamps of either stream.
    Time,
    /// The joint reading.
    Alpha,
    /// The signal's values.
    Values,
}
