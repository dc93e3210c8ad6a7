//! `ctcr.simulate_recording`: a synthetic recording with its truth, as
//! `ctcr simulate-recording` writes it.

use ctcr_sim::{simulate, CircleTip, RecordingConfig};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::{f64_array, slice};
use crate::calibrate::{one_line, sensor_kind};
use crate::convert::{array1, array2, to_py};
use crate::guarded;

/// Two or three numbers of a setting, as a fixed array.
fn numbers<const N: usize>(obj: &Bound<'_, PyAny>, name: &str, what: &str) -> PyResult<[f64; N]> {
    let arr = f64_array(obj, name)?;
    let v = slice(&arr, name)?;
    v.try_into().map_err(|_| {
        PyValueError::new_err(format!("{name} takes {N} values, {what} (got {})", v.len()))
    })
}

/// Simulates one tube's S-7 motion past a sensor (the CLI's
/// `simulate-recording`; the same seed gives the same samples).
#[pyfunction]
#[pyo3(signature = (
    sensor, seed = 1, *, home_deg = None, backlash_deg = None, latency_s = None,
    radius_mm = None, gap_mm = None, half_range_deg = None, noise = None,
    sensor_period_s = None, clip = None, speed_deg_s = None, rest_s = None,
    hall_background_mt = None, hall_dipole = false
))]
#[allow(clippy::too_many_arguments)]
pub fn simulate_recording<'py>(
    py: Python<'py>,
    sensor: &str,
    seed: u64,
    home_deg: Option<f64>,
    backlash_deg: Option<f64>,
    latency_s: Option<f64>,
    radius_mm: Option<f64>,
    gap_mm: Option<f64>,
    half_range_deg: Option<f64>,
    noise: Option<f64>,
    sensor_period_s: Option<f64>,
    clip: Option<&Bound<'py, PyAny>>,
    speed_deg_s: Option<f64>,
    rest_s: Option<f64>,
    hall_background_mt: Option<&Bound<'py, PyAny>>,
    hall_dipole: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let mut cfg = RecordingConfig::for_sensor(sensor_kind(sensor)?, seed);
    cfg.true_home_deg = home_deg;
    let set = |slot: &mut f64, v: Option<f64>| {
        if let Some(v) = v {
            *slot = v;
        }
    };
    set(&mut cfg.backlash_deg, backlash_deg);
    set(&mut cfg.latency_s, latency_s);
    set(&mut cfg.radius_mm, radius_mm);
    set(&mut cfg.gap_mm, gap_mm);
    set(&mut cfg.speed_deg_s, speed_deg_s);
    set(&mut cfg.rest_s, rest_s);
    cfg.half_range_deg = half_range_deg;
    cfg.noise = noise;
    cfg.sensor_period_s = sensor_period_s;
    cfg.hall_dipole = hall_dipole;
    if let Some(c) = clip {
        cfg.clip = Some(numbers::<2>(c, "clip", "low,high")?);
    }
    if let Some(b) = hall_background_mt {
        cfg.hall_background_mt = numbers::<3>(b, "hall_background_mt", "bx,by,bz in mT")?;
    }
    let finite = [
        cfg.backlash_deg,
        cfg.latency_s,
        cfg.radius_mm,
        cfg.gap_mm,
        cfg.speed_deg_s,
        cfg.rest_s,
    ]
    .into_iter()
    .chain(cfg.true_home_deg)
    .chain(cfg.half_range_deg)
    .chain(cfg.noise)
    .chain(cfg.sensor_period_s)
    .chain(cfg.hall_background_mt)
    .all(f64::is_finite);
    if !finite {
        return Err(PyValueError::new_err(
            "invalid simulation setting: every setting must be a finite number",
        ));
    }
    let mut tip = CircleTip {
        radius_m: cfg.radius_mm * 1e-3,
        center_m: [0.0; 3],
    };
    let rec = py
        .allow_threads(|| guarded("simulate_recording", || simulate(&cfg, &mut tip)))?
        .map_err(|e| PyValueError::new_err(one_line(e)))?;
    let d = PyDict::new(py);
    let (jt, ja): (Vec<f64>, Vec<f64>) = rec.joint.iter().copied().unzip();
    d.set_item("joint_time_s", array1(py, jt))?;
    d.set_item("joint_alpha_deg", array1(py, ja))?;
    let st: Vec<f64> = rec.signal.iter().map(|r| r.0).collect();
    let width = rec.signal_columns.len();
    let values: Vec<f64> = rec
        .signal
        .iter()
        .flat_map(|r| r.1.iter().copied())
        .collect();
    d.set_item("signal_time_s", array1(py, st))?;
    if width == 1 {
        d.set_item("signal", array1(py, values))?;
    } else {
        d.set_item("signal", array2(py, values, width)?)?;
    }
    d.set_item("signal_columns", rec.signal_columns.clone())?;
    d.set_item("truth", to_py(py, &rec.truth)?)?;
    Ok(d)
}
