//! `ctcr calibrate`: one recording → one home angle.

use std::path::PathBuf;

use ctcr_calib::{calibrate, io, Calibration, RingMagnet, SensorKind, Settings};

use crate::Failure;

#[derive(clap::Args)]
pub struct Args {
    /// Reprocess a session folder written by `ctcr run` (instead of --signal/--joint).
    #[arg(long, conflicts_with_all = ["signal", "joint", "sensor", "plot"])]
    session: Option<PathBuf>,
    /// Sensor kind: inductive, hall or em.
    #[arg(long, required_unless_present = "session")]
    sensor: Option<SensorKind>,
    /// Sensor recording (CSV; columns per sensor kind).
    #[arg(long, required_unless_present = "session")]
    signal: Option<PathBuf>,
    /// Joint recording (CSV: time_s,alpha_deg).
    #[arg(long, required_unless_present = "session")]
    joint: Option<PathBuf>,
    /// Write the result as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Draw the segmentation and both pass fits (SVG).
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Sensor clock delay (s): a sample stamped t was taken at t − delay.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    signal_delay_s: f64,
    /// Hall target: outer diameter of the ring magnet (mm).
    #[arg(long, default_value_t = 5.0)]
    magnet_od_mm: f64,
    /// Hall target: inner diameter of the ring magnet (mm).
    #[arg(long, default_value_t = 1.5)]
    magnet_id_mm: f64,
    /// Hall target: total height of the stacked rings (mm).
    #[arg(long, default_value_t = 4.0)]
    magnet_height_mm: f64,
    /// Hall: background field measured without the target, subtracted from
    /// bx,by,bz before the magnitude (mT, "bx,by,bz").
    #[arg(
        long,
        value_delimiter = ',',
        num_args = 3,
        allow_negative_numbers = true
    )]
    hall_background_mt: Option<Vec<f64>>,
}

pub fn run(a: Args) -> Result<(), Failure> {
    if let Some(dir) = &a.session {
        return reprocess(dir, a.json.as_deref());
    }
    let (Some(sensor), Some(signal_path), Some(joint_path)) =
        (a.sensor, a.signal.clone(), a.joint.clone())
    else {
        return Err(Failure::input(
            "give --sensor, --signal and --joint, or --session DIR",
        ));
    };
    let magnet = RingMagnet::from_mm(a.magnet_od_mm, a.magnet_id_mm, a.magnet_height_mm, 1.0);
    if !(a.magnet_od_mm > a.magnet_id_mm && a.magnet_id_mm >= 0.0 && a.magnet_height_mm > 0.0) {
        return Err(Failure::input(
            "magnet geometry needs OD > ID ≥ 0 and height > 0 (mm)",
        ));
    }
    let background = match a.hall_background_mt.as_deref() {
        Some([x, y, z]) => [*x, *y, *z],
        _ => [0.0; 3],
    };
    let settings = Settings {
        sensor,
        signal_delay_s: a.signal_delay_s,
        magnet,
    };
    let joint = io::read_joint(&joint_path)?;
    let signal = io::read_signal_with(&signal_path, sensor, background)?;
    for w in joint.warnings.iter().chain(&signal.warnings) {
        eprintln!("warning: {w}");
    }
    let cal = calibrate(&joint.series, &signal.series, &settings)?;
    for w in &cal.warnings {
        eprintln!("warning: {w}");
    }
    print_summary(&cal, signal.series.len(), joint.series.len());
    if let Some(path) = &a.json {
        write_json(path, &cal)?;
    }
    if let Some(path) = &a.plot {
        ctcr_report::calibration_figure(&cal, &settings, path).map_err(Failure::failed)?;
    }
    Ok(())
}

fn print_summary(cal: &Calibration, n_signal: usize, n_joint: usize) {
    crate::outln!(
        "{} recording: {n_signal} signal and {n_joint} joint samples",
        cal.sensor
    );
    crate::outln!(
        "  home  alpha_c  = {:.5} deg  ± {:.5} deg (1 sigma)",
        cal.alpha_c_deg,
        cal.alpha_c_std_err_deg
    );
    for (k, p) in cal.passes.iter().enumerate() {
        crate::outln!(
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
        );
    }
    crate::outln!(
        "  lag per direction (backlash + latency): {:.4} deg",
        cal.half_hysteresis_deg
    );
}

/// Reprocesses a session folder and prints/writes its `tubes` structure.
fn reprocess(dir: &std::path::Path, json: Option<&std::path::Path>) -> Result<(), Failure> {
    let result = ctcr_workflow::reprocess(dir).map_err(|e| match e {
        ctcr_workflow::WorkflowError::Calibration { .. } => Failure::failed(e),
        other => Failure::input(other),
    })?;
    crate::outln!(
        "{} session {} ({} rounds)",
        result.sensor,
        dir.display(),
        result.rounds
    );
    for t in &result.tubes {
        crate::outln!(
            "  tube {}: alpha_c = {:+.5} deg ± {:.5} deg from round {}{}",
            t.tube,
            t.alpha_c_deg,
            t.alpha_c_std_err_deg,
            t.round,
            t.error_deg
                .map(|e| format!(" (error vs simulated truth {e:+.5} deg)"))
                .unwrap_or_default()
        );
    }
    for n in &result.notes {
        crate::outln!("note: {n}");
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

/// Writes the calibration as JSON (contract keys at the top level).
pub fn write_json(path: &std::path::Path, value: &impl serde::Serialize) -> Result<(), Failure> {
    let text = serde_json::to_string_pretty(value).map_err(Failure::failed)? + "\n";
    std::fs::write(path, text)
        .map_err(|e| Failure::input(format!("cannot write {}: {e}", path.display())))
}
