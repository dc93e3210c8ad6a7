//! A failed command: the one-line message and the exit status.

use ctcr_calib::CalibError;

/// What went wrong, as the user will read it, and the exit status.
#[derive(Debug)]
pub struct Failure {
    /// One line, without the `error: ` prefix.
    pub message: String,
    /// 2: unusable input or flags; 1: no result could be computed.
    pub code: u8,
}

impl Failure {
    /// Unusable input or flags (exit 2).
    pub fn input(message: impl std::fmt::Display) -> Self {
        Self {
            message: one_line(message),
            code: 2,
        }
    }
    /// Input was fine but no result could be made (exit 1).
    pub fn failed(message: impl std::fmt::Display) -> Self {
        Self {
            message: one_line(message),
            code: 1,
        }
    }
}

fn one_line(m: impl std::fmt::Display) -> String {
    m.to_string().replace('\n', " ")
}

impl From<CalibError> for Failure {
    fn from(e: CalibError) -> Self {
        // The library names no flags; the flags that fix it are the CLI's.
        let hint = match e {
            CalibError::NoHeader { .. } => {
                " (ctcr calibrate --columns for the signal, --joint-columns for the joint)"
            }
            CalibError::NoOverlap { .. } => " (check --signal-delay-s)",
            _ => "",
        };
        let message = format!("{e}{hint}");
        if e.is_input_error() {
            Failure::input(message)
        } else {
            Failure::failed(message)
        }
    }
}

impl From<ctcr_model::RobotFileError> for Failure {
    /// A robot file that cannot be read or is not a robot is unusable input.
    fn from(e: ctcr_model::RobotFileError) -> Self {
        Failure::input(e)
    }
}

/// Whether a path names standard output (`-`).
pub fn is_stdout(path: &std::path::Path) -> bool {
    path == std::path::Path::new("-")
}

/// Writes `bytes` to the file `path`, or to standard output when it is `-`
/// (the data asked for is written even under `--quiet`).
pub fn write_output(path: &std::path::Path, bytes: &[u8]) -> Result<(), Failure> {
    use std::io::Write as _;
    if is_stdout(path) {
        let mut out = std::io::stdout().lock();
        return out
            .write_all(bytes)
            .and_then(|()| out.flush())
            .map_err(|e| Failure::input(format!("cannot write to standard output: {e}")));
    }
    std::fs::write(path, bytes)
        .map_err(|e| Failure::input(format!("cannot write {}: {e}", path.display())))
}
