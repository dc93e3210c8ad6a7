//! `ctcr.read_session`: a session folder written by `ctcr run`, its
//! records and every recording's streams.

use std::path::PathBuf;

use ctcr_calib::io;
use ctcr_workflow::layout::{RecordingDir, SessionLayout, JOINT_FILE, SIGNAL_FILE};
use ctcr_workflow::session::{read_info, read_result};
use ctcr_workflow::Approach;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::calibrate::one_line;
use crate::convert::{array1, array2, to_py};

fn input_err(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(one_line(e))
}

/// Reads a session folder: `info` (session.toml), `result` (result.json,
/// or None before the first tube finished) and `recordings`, one dict per
/// recording folder with streams on disk: `tube`, `round` (None for the
/// settled copies in `tubeN/`), `folder` (as result.json names it),
/// `path`, `complete`, and the streams as the calibration reads them —
/// `joint_time_s`, `joint_alpha_deg`, `signal_time_s`, `signal` (the
/// scalar fitted: inductive value, Hall magnitude, EM y), `signal_axes`
/// (Hall bx,by,bz as N×3, else None) — with the reader's `warnings`.
#[pyfunction]
pub fn read_session<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    // The library's message names no command; as the CLI, say which one
    // writes session folders.
    let info = read_info(&path).map_err(|e| input_err(format!("{e}{}", e.not_a_session_hint())))?;
    let robot = ctcr_model::Robot::from_toml_str(&info.robot_toml).map_err(|e| {
        input_err(format!(
            "session {}: its robot does not parse ({e})",
            path.display()
        ))
    })?;
    let layout = SessionLayout::new(&path, robot.len());
    let result = if layout.result_path().is_file() {
        Some(read_result(&path).map_err(input_err)?)
    } else {
        None
    };
    let mut found: Vec<(usize, Option<usize>, RecordingDir)> = Vec::new();
    for tube in 1..=robot.len() {
        if robot.len() > 1 {
            for round in layout.rounds_on_disk(tube) {
                for rec in layout.round(tube, round) {
                    found.push((tube, Some(round), rec));
                }
            }
        }
        for approach in [Approach::Preliminary, Approach::FromAbove] {
            found.push((tube, None, layout.final_recording(tube, approach)));
        }
    }
    let recordings = found
        .into_iter()
        .filter(|(_, _, rec)| rec.has_streams())
        .map(|(tube, round, rec)| recording(py, info.sensor, tube, round, &rec))
        .collect::<PyResult<Vec<_>>>()?;
    let d = PyDict::new(py);
    d.set_item("path", path.display().to_string())?;
    d.set_item("info", to_py(py, &info)?)?;
    d.set_item("result", to_py(py, &result)?)?;
    d.set_item("recordings", recordings)?;
    Ok(d)
}

fn recording<'py>(
    py: Python<'py>,
    sensor: ctcr_calib::SensorKind,
    tube: usize,
    round: Option<usize>,
    rec: &RecordingDir,
) -> PyResult<Bound<'py, PyDict>> {
    let joint = io::read_joint(&rec.path.join(JOINT_FILE)).map_err(input_err)?;
    let signal = io::read_signal(&rec.path.join(SIGNAL_FILE), sensor).map_err(input_err)?;
    let d = PyDict::new(py);
    d.set_item("tube", tube)?;
    d.set_item("round", round)?;
    d.set_item("folder", &rec.name)?;
    d.set_item("path", rec.path.display().to_string())?;
    d.set_item("complete", rec.is_complete())?;
    d.set_item("joint_time_s", array1(py, joint.series.time_s))?;
    d.set_item("joint_alpha_deg", array1(py, joint.series.value))?;
    d.set_item("signal_time_s", array1(py, signal.series.time_s))?;
    d.set_item("signal", array1(py, signal.series.value))?;
    if signal.columns.len() == 3 {
        let rows = signal.columns[0].len();
        let axes: Vec<f64> = (0..rows)
            .flat_map(|i| signal.columns.iter().map(move |c| c[i]))
            .collect();
        d.set_item("signal_axes", array2(py, axes, 3)?)?;
    } else {
        d.set_item("signal_axes", py.None())?;
    }
    let warnings: Vec<String> = joint.warnings.into_iter().chain(signal.warnings).collect();
    d.set_item("warnings", warnings)?;
    Ok(d)
}
