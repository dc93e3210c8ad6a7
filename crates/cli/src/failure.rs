//! A failed command: the one-line message and the exit status.

use ctcr_calib::{CalibError, ColumnRole};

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
            CalibError::MissingColumn { role, .. } => match role {
                ColumnRole::Time => " (another name: --time-column)",
                ColumnRole::Alpha => " (another name: --alpha-column)",
                ColumnRole::Values => " (other names: --value-columns)",
            },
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

/// Where a calibration's two streams were read from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StreamSource {
    /// `--signal` and `--joint` CSV files (or a session's).
    Csv,
    /// A ROS 2 bag (`--mcap`).
    Bag,
}

/// A calibration warning with the flag its closing remark is about, if any
/// (the library names none). A bag's times are nanosecond stamps, never in
/// another unit: there the time-unit remark becomes the bag's own question,
/// whether its header stamps are the measurement times.
pub fn with_calib_flag(w: &str, source: StreamSource) -> String {
    use ctcr_calib::error::{CLOCK_REMARK, MODEL_REMARK, TIME_UNIT_REMARK};
    if source == StreamSource::Bag {
        if let Some(head) = w.strip_suffix(TIME_UNIT_REMARK) {
            return format!(
                "{head}if the messages' header stamps are not when they were measured, read the bag's log time (--stamp log)"
            );
        }
    }
    let flag = [
        (TIME_UNIT_REMARK, " (--time-unit ms, us or ns)"),
        (MODEL_REMARK, " (--sensor)"),
        (CLOCK_REMARK, " (--signal-delay-s)"),
    ]
    .iter()
    .find(|(remark, _)| w.ends_with(remark))
    .map_or("", |(_, flag)| flag);
    format!("{w}{flag}")
}

/// `--signal-delay-s` (of `ctcr calibrate` and `ctcr report`) is a finite
/// number; clap reads `nan` and `inf` as numbers too.
pub fn finite_signal_delay(signal_delay_s: f64) -> Result<(), Failure> {
    if signal_delay_s.is_finite() {
        Ok(())
    } else {
        Err(Failure::input(format!(
            "--signal-delay-s must be a finite number of seconds (got {signal_delay_s})"
        )))
    }
}

impl From<ctcr_model::RobotFileError> for Failure {
    /// A robot file that cannot be read or is not a robot is unusable input.
    fn from(e: ctcr_model::RobotFileError) -> Self {
        Failure::input(e)
    }
}

/// The CLI's advice for a device that was lost during a workflow run:
/// check it with `ctcr devices check` before resuming.
pub fn device_hint(e: &ctcr_workflow::WorkflowError) -> &'static str {
    use ctcr_devices::DeviceError;
    use ctcr_workflow::WorkflowError;
    let lost = |d: &DeviceError| matches!(d, DeviceError::Disconnected { .. });
    match e {
        WorkflowError::Device(d) if lost(d) => "; run ctcr devices check first",
        WorkflowError::Level2(inner) => match inner.as_ref() {
            WorkflowError::Device(d) if lost(d) => "; run ctcr devices check first",
            _ => "",
        },
        _ => "",
    }
}

/// The flags that ask for a Level-2 design, for a resumed Level 2 whose
/// recorded poses are another design's (the library's message names none).
pub fn design_hint(e: &ctcr_workflow::WorkflowError) -> &'static str {
    use ctcr_workflow::WorkflowError;
    match e {
        WorkflowError::Level2(inner) => design_hint(inner),
        WorkflowError::Level2OtherDesign { .. } => " (--level2 N and --level2-params)",
        _ => "",
    }
}

/// Where column `name` is in the `header` of the CSV file `path`; missing,
/// unusable input that names the columns found and what was `expected`.
pub fn column(
    header: &[String],
    name: &str,
    path: &std::path::Path,
    expected: &str,
) -> Result<usize, Failure> {
    header.iter().position(|h| h == name).ok_or_else(|| {
        Failure::input(format!(
            "{} has no column '{name}' (found: {}); {expected}",
            path.display(),
            header.join(",")
        ))
    })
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

#[cfg(test)]
mod device_hint_tests {
    use super::device_hint;
    use ctcr_devices::DeviceError;
    use ctcr_workflow::WorkflowError;

    /// A lost device gets the CLI's `ctcr devices check` advice, also when
    /// it was lost during Level 2; other failures get none (the library's
    /// message no longer names the command).
    #[test]
    fn a_lost_device_is_sent_to_devices_check() {
        let lost = || DeviceError::Disconnected {
            device: "Galil".into(),
            detail: "connection reset".into(),
        };
        assert!(device_hint(&WorkflowError::Device(lost())).contains("ctcr devices check"));
        let in_level2 = WorkflowError::Level2(Box::new(WorkflowError::Device(lost())));
        assert!(device_hint(&in_level2).contains("ctcr devices check"));
        let timeout = WorkflowError::Device(DeviceError::Timeout {
            device: "Aurora".into(),
            what: "frames".into(),
            waited_s: 1.0,
        });
        assert_eq!(device_hint(&timeout), "");
        assert!(!lost().to_string().contains("ctcr"));
    }
}

#[cfg(test)]
mod session_hint_tests {
    use ctcr_workflow::{ResumeError, WorkflowError};

    /// A folder without session.toml is sent to `ctcr run`, also when it
    /// stopped a resume; the library's own message names no command.
    #[test]
    fn a_folder_without_a_session_names_ctcr_run() {
        let tmp = tempfile::tempdir().unwrap();
        let e = ctcr_workflow::session::read_info(tmp.path()).unwrap_err();
        assert!(!e.to_string().contains("ctcr"), "{e}");
        assert!(e.not_a_session_hint().contains("written by `ctcr run`"));
        let resume = WorkflowError::Resume {
            path: tmp.path().into(),
            problem: ResumeError::Unreadable(Box::new(e)),
        };
        assert!(resume.not_a_session_hint().contains("`ctcr run`"));
        assert_eq!(WorkflowError::Interrupted.not_a_session_hint(), "");
    }
}

#[cfg(test)]
mod calib_flag_tests {
    use super::{with_calib_flag, StreamSource};
    use ctcr_calib::error::{CLOCK_REMARK, MODEL_REMARK, TIME_UNIT_REMARK};

    /// The library's remarks name no flag; the CLI adds the one that acts
    /// on each, and leaves other warnings as they are.
    #[test]
    fn each_remark_gets_its_flag() {
        let csv = |w: String| with_calib_flag(&w, StreamSource::Csv);
        assert!(csv(format!("slow: {TIME_UNIT_REMARK}")).ends_with("(--time-unit ms, us or ns)"));
        assert!(csv(format!("misfit; {MODEL_REMARK}")).ends_with(" (--sensor)"));
        assert!(csv(format!("lag; {CLOCK_REMARK}")).ends_with(" (--signal-delay-s)"));
        assert_eq!(csv("dropped a row".into()), "dropped a row");
    }

    /// A bag has no time unit to give (its stamps are nanoseconds): the
    /// remark asks about its header stamps instead; the others keep theirs.
    #[test]
    fn a_bag_is_not_told_to_give_a_time_unit() {
        let bag = |w: String| with_calib_flag(&w, StreamSource::Bag);
        let slow = bag(format!("slow: {TIME_UNIT_REMARK}"));
        assert!(
            !slow.contains("--time-unit") && !slow.contains(TIME_UNIT_REMARK),
            "{slow}"
        );
        assert!(
            slow.starts_with("slow: ") && slow.ends_with("(--stamp log)"),
            "{slow}"
        );
        assert!(bag(format!("lag; {CLOCK_REMARK}")).ends_with(" (--signal-delay-s)"));
    }
}

#[cfg(test)]
mod design_hint_tests {
    use super::design_hint;
    use ctcr_workflow::WorkflowError;

    /// Poses of another design get the flags that ask for a design, also
    /// inside the Level-2 failure; the library's message names none.
    #[test]
    fn another_design_names_the_level2_flags() {
        let e = WorkflowError::Level2OtherDesign {
            pose: 3,
            path: "s/level2/poses.csv".into(),
        };
        assert!(!e.to_string().contains("--"), "{e}");
        assert_eq!(design_hint(&e), " (--level2 N and --level2-params)");
        let in_level2 = WorkflowError::Level2(Box::new(e));
        assert_eq!(design_hint(&in_level2), " (--level2 N and --level2-params)");
        assert_eq!(design_hint(&WorkflowError::Interrupted), "");
    }
}
