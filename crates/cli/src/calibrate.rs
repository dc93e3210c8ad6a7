//! `ctcr calibrate`: one recording → one home angle.

use std::path::{Path, PathBuf};

use ctcr_calib::io::{Layout, TimeUnit};
use ctcr_calib::{
    calibrate_loaded, io, Calibration, Diagnostics, RingMagnet, SensorKind, Settings,
};
use serde_json::json;

use crate::failure::{is_stdout, StreamSource};
use crate::Failure;

/// Unit of the recordings' time columns.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum TimeUnitArg {
    /// Seconds.
    S,
    /// Milliseconds.
    Ms,
    /// Microseconds.
    Us,
    /// Nanoseconds.
    Ns,
}

impl From<TimeUnitArg> for TimeUnit {
    fn from(u: TimeUnitArg) -> Self {
        match u {
            TimeUnitArg::S => TimeUnit::S,
            TimeUnitArg::Ms => TimeUnit::Ms,
            TimeUnitArg::Us => TimeUnit::Us,
            TimeUnitArg::Ns => TimeUnit::Ns,
        }
    }
}

/// Where `--mcap` takes its timestamps from.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum StampArg {
    /// Each message's header.stamp (when it was measured).
    Header,
    /// The bag's log time (when the recorder received it).
    Log,
}

impl From<StampArg> for ctcr_bag::Stamp {
    fn from(s: StampArg) -> Self {
        match s {
            StampArg::Header => ctcr_bag::Stamp::Header,
            StampArg::Log => ctcr_bag::Stamp::Log,
        }
    }
}

#[derive(clap::Args)]
pub struct Args {
    /// Reprocess a session folder written by `ctcr run` (instead of --signal/--joint).
    #[arg(long, conflicts_with_all = ["signal", "joint", "sensor", "plot", "time_column", "value_columns", "alpha_column", "columns", "joint_columns", "time_unit", "mcap"])]
    session: Option<PathBuf>,
    /// A ROS 2 bag (MCAP) holding both streams (instead of --signal/--joint):
    /// give --joint-topic, --joint-name and --signal-topic.
    #[arg(long, conflicts_with_all = ["signal", "joint", "time_column", "value_columns", "alpha_column", "columns", "joint_columns", "time_unit"], requires_all = ["joint_topic", "joint_name", "signal_topic"])]
    mcap: Option<PathBuf>,
    /// --mcap: the sensor_msgs/msg/JointState topic.
    #[arg(long, requires = "mcap")]
    joint_topic: Option<String>,
    /// --mcap: the joint's name in the JointState messages.
    #[arg(long, requires = "mcap")]
    joint_name: Option<String>,
    /// --mcap: the signal topic (inductive std_msgs/msg/Float64 or Float32;
    /// hall sensor_msgs/msg/MagneticField; em geometry_msgs/msg/PointStamped,
    /// PoseStamped or TransformStamped).
    #[arg(long, requires = "mcap")]
    signal_topic: Option<String>,
    /// --mcap: the signal field to read instead of the type's (a number, or
    /// x, y, z), e.g. `data`, `magnetic_field`, `pose.position`.
    #[arg(long, requires = "mcap")]
    signal_field: Option<String>,
    /// --mcap: timestamps from each message's header.stamp (default; the log
    /// time for types without a header) or the bag's log time.
    #[arg(long, value_enum, requires = "mcap")]
    stamp: Option<StampArg>,
    /// Sensor kind: inductive, hall or em.
    #[arg(long, required_unless_present = "session")]
    sensor: Option<SensorKind>,
    /// Sensor recording (CSV, comma- or tab-separated; columns per sensor kind).
    #[arg(long, required_unless_present_any = ["session", "mcap"])]
    signal: Option<PathBuf>,
    /// Joint recording (CSV, comma- or tab-separated: time_s,alpha_deg).
    #[arg(long, required_unless_present_any = ["session", "mcap"])]
    joint: Option<PathBuf>,
    /// Name of the time column in both files (default time_s).
    #[arg(long)]
    time_column: Option<String>,
    /// Unit of the time columns.
    #[arg(long, value_enum, default_value = "s")]
    time_unit: TimeUnitArg,
    /// Signal value column(s), comma-separated: inductive one; hall bx,by,bz
    /// or one magnitude; em x,y,z or one y (default: the sensor's contract names).
    #[arg(long, value_delimiter = ',')]
    value_columns: Option<Vec<String>>,
    /// Name of the joint angle column (degrees; default alpha_deg).
    #[arg(long)]
    alpha_column: Option<String>,
    /// The signal file has no header row: its column names, in order, comma-separated.
    #[arg(long, value_delimiter = ',')]
    columns: Option<Vec<String>>,
    /// The joint file has no header row: its column names, in order, comma-separated.
    #[arg(long, value_delimiter = ',')]
    joint_columns: Option<Vec<String>>,
    /// Write the result as JSON here (`-`: standard output); a failed
    /// calibration writes its error and diagnostics.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Draw the segmentation and both pass fits (.svg or .png).
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Write a self-contained HTML report of this recording here.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Sensor clock delay (s): a sample stamped t was taken at t − delay.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    signal_delay_s: f64,
    /// Hall target: outer diameter of the ring magnet (mm).
    #[arg(long, default_value_t = RingMagnet::PAPER_MM[0])]
    magnet_od_mm: f64,
    /// Hall target: inner diameter of the ring magnet (mm).
    #[arg(long, default_value_t = RingMagnet::PAPER_MM[1])]
    magnet_id_mm: f64,
    /// Hall target: total height of the stacked rings (mm).
    #[arg(long, default_value_t = RingMagnet::PAPER_MM[2])]
    magnet_height_mm: f64,
    /// Hall: background field measured without the target, subtracted from
    /// bx,by,bz before the magnitude (mT, "bx,by,bz").
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    hall_background_mt: Option<Vec<f64>>,
}

/// What a failed calibration had gathered when it stopped.
#[derive(Default)]
struct Gathered {
    /// Reader repairs and pipeline remarks.
    warnings: Vec<String>,
    /// The pipeline's diagnostics, once it ran.
    diagnostics: Option<Diagnostics>,
}

pub fn run(a: Args) -> Result<(), Failure> {
    if let Some(dir) = &a.session {
        return reprocess(dir, a.json.as_deref());
    }
    if let Some(p) = &a.plot {
        crate::figure::format_of(p, "--plot")?;
    }
    let mut gathered = Gathered::default();
    let source = if a.mcap.is_some() {
        StreamSource::Bag
    } else {
        StreamSource::Csv
    };
    match calibrate_files(&a, &mut gathered) {
        Ok((cal, settings, joint, signal)) => {
            for w in &cal.warnings {
                warn(w, source);
            }
            let to_stderr = a.json.as_deref().is_some_and(is_stdout);
            print_summary(&cal, signal.series.len(), joint.series.len(), to_stderr);
            if let Some(path) = &a.report {
                let files: Vec<PathBuf> = [&a.signal, &a.joint, &a.mcap]
                    .into_iter()
                    .flatten()
                    .cloned()
                    .collect();
                let html =
                    ctcr_report::html::recording_report(&ctcr_report::html::RecordingSource {
                        title: format!("{} recording", cal.sensor),
                        joint: &joint,
                        signal: &signal,
                        settings,
                        files,
                    })
                    .map_err(Failure::failed)?;
                ctcr_report::html::write_file(path, &html).map_err(Failure::input)?;
                crate::outln!("report written to {}", path.display());
            }
            if let Some(path) = &a.json {
                write_json(path, &cal)?;
            }
            if let Some(path) = &a.plot {
                crate::figure::write(path, "--plot", |svg| {
                    ctcr_report::calibration_figure(&cal, &settings, svg)
                })?;
            }
            Ok(())
        }
        Err(f) => {
            if let Some(d) = &gathered.diagnostics {
                // Warnings found before the stop may explain it.
                for w in &d.warnings {
                    warn(w, source);
                }
            } else {
                for w in &gathered.warnings {
                    warn(w, source);
                }
            }
            if let Some(path) = &a.json {
                let warnings = gathered
                    .diagnostics
                    .as_ref()
                    .map_or(&gathered.warnings, |d| &d.warnings);
                write_json(
                    path,
                    &json!({
                        "error": f.message,
                        "exit_status": f.code,
                        "warnings": warnings,
                        "diagnostics": gathered.diagnostics,
                    }),
                )?;
            }
            Err(f)
        }
    }
}

/// Prints a warning of the reader or the pipeline, with the flag that acts
/// on it (the library names none).
fn warn(w: &str, source: StreamSource) {
    crate::warn(crate::failure::with_calib_flag(w, source));
}

/// Reads both recordings and calibrates; whatever was learnt before a
/// failure is left in `gathered`.
fn calibrate_files(
    a: &Args,
    gathered: &mut Gathered,
) -> Result<(Calibration, Settings, io::Loaded, io::Loaded), Failure> {
    let Some(sensor) = a.sensor else {
        return Err(Failure::input(
            "give --sensor with --signal and --joint (or --mcap), or --session DIR",
        ));
    };
    crate::failure::finite_signal_delay(a.signal_delay_s)?;
    if !(a.magnet_od_mm > a.magnet_id_mm && a.magnet_id_mm >= 0.0 && a.magnet_height_mm > 0.0) {
        return Err(Failure::input(
            "magnet geometry needs OD > ID ≥ 0 and height > 0 (mm)",
        ));
    }
    let magnet = RingMagnet::from_mm(a.magnet_od_mm, a.magnet_id_mm, a.magnet_height_mm, 1.0);
    let background = match a.hall_background_mt.as_deref() {
        None => [0.0; 3],
        Some(&[x, y, z]) => [x, y, z],
        Some(other) => {
            return Err(Failure::input(format!(
                "--hall-background-mt takes three values, bx,by,bz in mT (got {})",
                other.len()
            )))
        }
    };
    let settings = Settings {
        sensor,
        signal_delay_s: a.signal_delay_s,
        magnet,
    };
    let (joint, signal) = match &a.mcap {
        Some(bag) => read_bag(a, bag, sensor, background, gathered)?,
        None => read_csv(a, sensor, background, gathered)?,
    };
    let cal = calibrate_loaded(&joint, &signal, &settings).map_err(|f| {
        let failure = Failure::from(f.error);
        gathered.diagnostics = Some(*f.diagnostics);
        failure
    })?;
    Ok((cal, settings, joint, signal))
}

/// Both streams from a ROS 2 bag (`--mcap`); the same `Loaded` as from CSV.
fn read_bag(
    a: &Args,
    path: &Path,
    sensor: SensorKind,
    background: [f64; 3],
    gathered: &mut Gathered,
) -> Result<(io::Loaded, io::Loaded), Failure> {
    let (Some(joint_topic), Some(joint_name), Some(signal_topic)) = (
        a.joint_topic.as_deref(),
        a.joint_name.as_deref(),
        a.signal_topic.as_deref(),
    ) else {
        return Err(Failure::input(
            "--mcap needs --joint-topic, --joint-name and --signal-topic (see ctcr inspect FILE.mcap)",
        ));
    };
    let bag = ctcr_bag::Bag::open(path).map_err(Failure::input)?;
    let stamp = a.stamp.map(ctcr_bag::Stamp::from);
    let joint = bag
        .joint(joint_topic, joint_name, stamp)
        .map_err(bag_failure)?;
    gathered
        .warnings
        .extend(joint.loaded.warnings.iter().cloned());
    let mut signal = bag
        .signal(&ctcr_bag::SignalRequest {
            topic: signal_topic,
            sensor,
            field: a.signal_field.as_deref(),
            stamp,
            hall_background_mt: background,
        })
        .map_err(bag_failure)?;
    // Header stamps and log times are different clocks, unless the
    // header-stamped stream was logged at its stamps.
    if joint.stamp != signal.stamp && !(joint.on_log_clock && signal.on_log_clock) {
        signal.loaded.warnings.push(format!(
            "{joint_topic} is stamped by {}, {signal_topic} ({}) by {}: both must be on one clock (--stamp log uses the log time for both)",
            joint.stamp, signal.message_type, signal.stamp
        ));
    }
    gathered
        .warnings
        .extend(signal.loaded.warnings.iter().cloned());
    Ok((joint.loaded, signal.loaded))
}

/// A stream that cannot be read from the bag, with the flag or command
/// that helps (the library names none): a signal topic of another type
/// can still be read through a field named with `--signal-field`, and
/// missing header stamps through the log time (`--stamp log`).
fn bag_failure(e: ctcr_bag::BagError) -> Failure {
    use ctcr_bag::BagError;
    match &e {
        BagError::NoTopic { path, .. } => {
            Failure::input(format!("{e}; see `ctcr inspect {}`", path.display()))
        }
        BagError::NoJoint { .. } => {
            Failure::input(format!("{e}; give one of them with --joint-name"))
        }
        BagError::NoField { .. } => Failure::input(format!("{e}; name one with --signal-field")),
        BagError::NoHeader { .. } | BagError::ZeroStamps { .. } => {
            Failure::input(format!("{e} (--stamp log)"))
        }
        BagError::WrongType { what, .. } if what.ends_with(" signal") => {
            Failure::input(format!("{e} (or name a field with --signal-field)"))
        }
        _ => Failure::input(e),
    }
}

/// Both streams from CSV files (`--signal`, `--joint`).
fn read_csv(
    a: &Args,
    sensor: SensorKind,
    background: [f64; 3],
    gathered: &mut Gathered,
) -> Result<(io::Loaded, io::Loaded), Failure> {
    let (Some(signal_path), Some(joint_path)) = (a.signal.as_deref(), a.joint.as_deref()) else {
        return Err(Failure::input(
            "give --sensor, --signal and --joint, or --session DIR",
        ));
    };
    for (flag, names) in [
        ("--columns", &a.columns),
        ("--joint-columns", &a.joint_columns),
        ("--value-columns", &a.value_columns),
    ] {
        if let Some(n) = names {
            if n.iter().any(|c| c.trim().is_empty()) {
                return Err(Failure::input(format!(
                    "{flag} has an empty column name ('{}')",
                    n.join(",")
                )));
            }
        }
    }
    let layout = |names: &Option<Vec<String>>, values: Option<Vec<String>>| Layout {
        names: names.clone(),
        time_column: a.time_column.clone(),
        time_unit: a.time_unit.into(),
        value_columns: values,
    };
    let joint = io::read_joint_as(
        joint_path,
        &layout(&a.joint_columns, a.alpha_column.clone().map(|c| vec![c])),
    )?;
    gathered.warnings.extend(joint.warnings.iter().cloned());
    // One file after the other: reading them on two threads was measured
    // no faster (300 alternated runs on each 2k recording), and slower by
    // a thread's start (0.15 ms) on a short one.
    let signal = io::read_signal_as(
        signal_path,
        sensor,
        background,
        &layout(&a.columns, a.value_columns.clone()),
    )?;
    gathered.warnings.extend(signal.warnings.iter().cloned());
    Ok((joint, signal))
}

fn print_summary(cal: &Calibration, n_signal: usize, n_joint: usize, to_stderr: bool) {
    if crate::quiet() {
        return;
    }
    let mut lines = vec![
        format!(
            "{} recording: {n_signal} signal and {n_joint} joint samples",
            cal.sensor
        ),
        format!(
            "  home  alpha_c  = {:.5} deg  ± {:.5} deg (1 sigma)",
            cal.alpha_c_deg, cal.alpha_c_std_err_deg
        ),
    ];
    for (k, p) in cal.passes.iter().enumerate() {
        lines.push(format!(
            "  pass {}  alpha_c{} = {:.5} deg  ± {:.5}  ({} samples, {:.3}..{:.3} s, residual RMS {:.4} {}, {} iterations, {})",
            k + 1,
            if k == 0 { 'l' } else { 'r' },
            p.alpha_extremum_deg,
            p.std_err_deg,
            p.fit.samples,
            p.window_s[0],
            p.window_s[1],
            p.fit.residual_rms,
            cal.sensor.unit(),
            p.fit.iterations,
            p.fit.termination
        ));
    }
    lines.push(format!(
        "  lag per direction (backlash + latency): {:.4} deg",
        cal.half_hysteresis_deg
    ));
    for l in lines {
        // With `--json -` standard output carries the JSON alone.
        if to_stderr {
            eprintln!("{l}");
        } else {
            crate::outln!("{l}");
        }
    }
}

/// Reprocesses a session folder and prints/writes its `tubes` structure.
fn reprocess(dir: &Path, json: Option<&Path>) -> Result<(), Failure> {
    let result = match ctcr_workflow::reprocess(dir) {
        Ok(r) => r,
        Err(e) => {
            let f = match e {
                ctcr_workflow::WorkflowError::Calibration { .. } => Failure::failed(e),
                other => Failure::input(format!("{other}{}", other.not_a_session_hint())),
            };
            // As for one recording: the JSON asked for says what went wrong.
            if let Some(path) = json {
                write_json(path, &json!({"error": f.message, "exit_status": f.code}))?;
            }
            return Err(f);
        }
    };
    let to_stderr = json.is_some_and(is_stdout);
    let say = |line: String| crate::summary_line(to_stderr, &line);
    say(format!(
        "{} session {} ({} rounds)",
        result.sensor,
        dir.display(),
        result.rounds
    ));
    for t in &result.tubes {
        say(format!(
            "  tube {}: alpha_c = {:+.5} deg ± {:.5} deg from round {}{}",
            t.tube,
            t.alpha_c_deg,
            t.alpha_c_std_err_deg,
            t.round,
            t.error_deg
                .map(|e| format!(" (error vs simulated truth {e:+.5} deg)"))
                .unwrap_or_default()
        ));
    }
    for n in &result.notes {
        say(format!("note: {n}"));
    }
    if let Some(path) = json {
        write_json(path, &result)?;
    }
    match &result.error {
        Some(e) => Err(Failure::failed(format!("{e} ({})", kept(&result)))),
        None => Ok(()),
    }
}

/// What an incomplete session kept, said exactly.
pub(crate) fn kept(result: &ctcr_workflow::SessionResult) -> String {
    if result.tubes.is_empty() {
        return "no tube has a complete calibration".into();
    }
    let list: Vec<String> = result
        .tubes
        .iter()
        .map(|t| format!("tube {} from round {}", t.tube, t.round))
        .collect();
    format!("calibrated: {}", list.join(", "))
}

/// Writes a value as pretty JSON to `path` (`-`: standard output).
pub fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<(), Failure> {
    let text = serde_json::to_string_pretty(value).map_err(Failure::failed)? + "\n";
    crate::write_output(path, text.as_bytes())
}
