//! `ctcr.calibrate`: one recording as arrays → one home angle, as
//! `ctcr calibrate` computes it from the same samples in files.

use ctcr_calib::io::TimeUnit;
use ctcr_calib::{calibrate_columns, CalibError, RingMagnet, SensorKind, Settings, TimeSeries};
use numpy::prelude::*;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use serde_json::json;

use crate::arrays::{
    check_finite, check_increasing, check_not_empty, f64_array, shape_str, slice, vector,
};
use crate::convert::{array1, json_to_py, to_py};
use crate::{guarded, CalibrationError};

/// One line, as the CLI prints it after `error: `.
pub fn one_line(m: impl std::fmt::Display) -> String {
    m.to_string().replace('\n', " ")
}

/// A sensor kind from its name (`inductive`, `hall`, `em`).
pub fn sensor_kind(name: &str) -> PyResult<SensorKind> {
    name.parse().map_err(|e| PyValueError::new_err(one_line(e)))
}

/// A calibration error as the exception the CLI's exit status stands for:
/// unusable input → `ValueError`, data that gives no home → `CalibrationError`.
pub fn calib_err(e: &CalibError) -> PyErr {
    if e.is_input_error() {
        PyValueError::new_err(one_line(e))
    } else {
        CalibrationError::new_err(one_line(e))
    }
}

/// The home of one tube from one recording (what `ctcr calibrate --json`
/// writes, as attributes; [`Calibration::to_dict`] gives the JSON itself).
#[pyclass(module = "ctcr", frozen)]
pub struct Calibration {
    inner: ctcr_calib::Calibration,
    /// Wall time of the Rust pipeline alone (s).
    compute_time_s: f64,
}

#[pymethods]
impl Calibration {
    /// Sensor kind (`inductive`, `hall`, `em`).
    #[getter]
    fn sensor(&self) -> &'static str {
        self.inner.sensor.as_str()
    }

    /// Home α_c = ½(α_cl + α_cr), a joint reading (deg).
    #[getter]
    fn alpha_c_deg(&self) -> f64 {
        self.inner.alpha_c_deg
    }

    /// Standard error of α_c from both fits (deg).
    #[getter]
    fn alpha_c_std_err_deg(&self) -> f64 {
        self.inner.alpha_c_std_err_deg
    }

    /// Extremum of the first pass in time (deg).
    #[getter]
    fn alpha_cl_deg(&self) -> f64 {
        self.inner.alpha_cl_deg
    }

    /// Extremum of the second pass (deg).
    #[getter]
    fn alpha_cr_deg(&self) -> f64 {
        self.inner.alpha_cr_deg
    }

    /// ½(α_cl − α_cr): backlash plus latency per direction (deg).
    #[getter]
    fn half_hysteresis_deg(&self) -> f64 {
        self.inner.half_hysteresis_deg
    }

    /// The four segment boundaries t_C,k|k+1 in the input clock (s).
    #[getter]
    fn segments_s(&self) -> (f64, f64, f64, f64) {
        let s = self.inner.segments_s;
        (s[0], s[1], s[2], s[3])
    }

    /// Sensor-clock shift applied (s).
    #[getter]
    fn signal_delay_s(&self) -> f64 {
        self.inner.signal_delay_s
    }

    /// Both passes' fits: `alpha_extremum_deg`, `std_err_deg`, `window_s`,
    /// `params`, `fit` (diagnostics), and the samples used as arrays
    /// `alpha_deg` and `value` (for plots).
    #[getter]
    fn passes<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyAny>>> {
        self.inner
            .passes
            .iter()
            .map(|p| {
                let d = to_py(py, p)?;
                let dict = d.downcast::<PyDict>()?;
                dict.set_item("alpha_deg", array1(py, p.alpha_deg.clone()))?;
                dict.set_item("value", array1(py, p.value.clone()))?;
                Ok(d)
            })
            .collect()
    }

    /// What the pipeline saw: `segmentation` (fit diagnostics), `rest_noise`
    /// (sensor unit), `saturation` (samples removed), `motion` (phases of
    /// the joint stream, s), `synced_samples`.
    #[getter]
    fn diagnostics<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let c = &self.inner;
        json_to_py(
            py,
            &json!({
                "segmentation": c.segmentation,
                "rest_noise": c.rest_noise,
                "saturation": c.saturation,
                "motion": c.motion,
                "synced_samples": c.synced.time_s.len(),
            }),
        )
    }

    /// Wall time of the Rust pipeline (S-8..S-10) alone (s): what the call
    /// took beyond it is the binding's overhead (array checks, copies).
    #[getter]
    fn compute_time_s(&self) -> f64 {
        self.compute_time_s
    }

    /// Repairs of the input and remarks on it, in the order found.
    #[getter]
    fn warnings(&self) -> Vec<String> {
        self.inner.warnings.clone()
    }

    /// The result as `ctcr calibrate --json` writes it (equal to its
    /// `json.load`).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_py(py, &self.inner)
    }

    fn __repr__(&self) -> String {
        format!(
            "Calibration(sensor='{}', alpha_c_deg={:.5}, alpha_c_std_err_deg={:.5})",
            self.inner.sensor, self.inner.alpha_c_deg, self.inner.alpha_c_std_err_deg
        )
    }
}

/// Calibrates one tube from its joint and signal streams (S-8..S-10); the
/// magnet geometry defaults to the paper's ring magnet, as `ctcr calibrate`.
#[pyfunction]
#[pyo3(signature = (
    joint_time_s, joint_alpha_deg, signal_time_s, signal, sensor = "inductive", *,
    signal_delay_s = 0.0, time_unit = "s", magnet_od_mm = RingMagnet::PAPER_MM[0],
    magnet_id_mm = RingMagnet::PAPER_MM[1], magnet_height_mm = RingMagnet::PAPER_MM[2],
    hall_background_mt = None
))]
#[allow(clippy::too_many_arguments)]
pub fn calibrate(
    py: Python<'_>,
    joint_time_s: &Bound<'_, PyAny>,
    joint_alpha_deg: &Bound<'_, PyAny>,
    signal_time_s: &Bound<'_, PyAny>,
    signal: &Bound<'_, PyAny>,
    sensor: &str,
    signal_delay_s: f64,
    time_unit: &str,
    magnet_od_mm: f64,
    magnet_id_mm: f64,
    magnet_height_mm: f64,
    hall_background_mt: Option<&Bound<'_, PyAny>>,
) -> PyResult<Calibration> {
    let kind = sensor_kind(sensor)?;
    let unit: TimeUnit = time_unit.parse().map_err(|e: CalibError| calib_err(&e))?;
    if !(magnet_od_mm > magnet_id_mm && magnet_id_mm >= 0.0 && magnet_height_mm > 0.0) {
        return Err(PyValueError::new_err(
            "magnet geometry needs OD > ID ≥ 0 and height > 0 (mm)",
        ));
    }
    // Checked here, as the magnet is, so that the message names this
    // function's keyword rather than the CLI's flag.
    if !signal_delay_s.is_finite() {
        return Err(PyValueError::new_err(
            "signal_delay_s must be a finite number of seconds",
        ));
    }
    let background = match hall_background_mt {
        None => None,
        Some(b) => {
            let arr = f64_array(b, "hall_background_mt")?;
            match *slice(&arr, "hall_background_mt")? {
                [x, y, z] => Some([x, y, z]),
                ref other => {
                    return Err(PyValueError::new_err(format!(
                        "hall_background_mt takes three values, bx,by,bz in mT (got {})",
                        other.len()
                    )))
                }
            }
        }
    };
    if background.is_some() && kind != SensorKind::Hall {
        return Err(PyValueError::new_err(format!(
            "hall_background_mt applies to a Hall sensor's bx,by,bz, not to an {kind} signal"
        )));
    }
    let settings = Settings {
        sensor: kind,
        signal_delay_s,
        magnet: RingMagnet::from_mm(magnet_od_mm, magnet_id_mm, magnet_height_mm, 1.0),
    };
    let scale = unit.seconds();
    let seconds = |t: &[f64]| -> Vec<f64> {
        if scale == 1.0 {
            t.to_vec()
        } else {
            t.iter().map(|x| x * scale).collect()
        }
    };

    let jt_arr = vector(joint_time_s, "joint_time_s")?;
    let ja_arr = vector(joint_alpha_deg, "joint_alpha_deg")?;
    let (jt, ja) = (
        slice(&jt_arr, "joint_time_s")?,
        slice(&ja_arr, "joint_alpha_deg")?,
    );
    if jt.len() != ja.len() {
        return Err(PyValueError::new_err(format!(
            "joint_time_s has {} samples and joint_alpha_deg {}: give one angle per time",
            jt.len(),
            ja.len()
        )));
    }
    check_not_empty(jt, "joint_time_s")?;
    check_finite(jt, "joint_time_s")?;
    check_finite(ja, "joint_alpha_deg")?;
    let joint = TimeSeries {
        time_s: seconds(jt),
        value: ja.to_vec(),
    };
    check_increasing(&joint.time_s, "joint_time_s")?;

    let st_arr = vector(signal_time_s, "signal_time_s")?;
    let st = slice(&st_arr, "signal_time_s")?;
    check_not_empty(st, "signal_time_s")?;
    check_finite(st, "signal_time_s")?;
    let sig_arr = f64_array(signal, "signal")?;
    let sig = slice(&sig_arr, "signal")?;
    let width = match sig_arr.shape() {
        [n] if *n == st.len() => 1,
        [n, k] if *n == st.len() => *k,
        shape => {
            return Err(PyValueError::new_err(format!(
                "signal has shape {}, signal_time_s {} samples: give one value (1-D) or one row (N×k) per time",
                shape_str(shape),
                st.len()
            )))
        }
    };
    let (value, columns) = signal_values(kind, sig, width, background)?;
    check_finite(&value, "signal")?;
    let signal = TimeSeries {
        time_s: seconds(st),
        value,
    };
    check_increasing(&signal.time_s, "signal_time_s")?;

    let start = std::time::Instant::now();
    let result = py.allow_threads(|| {
        guarded("calibrate", || {
            calibrate_columns(&joint, &signal, &columns, &settings)
        })
    })?;
    let compute_time_s = start.elapsed().as_secs_f64();
    match result {
        Ok(inner) => Ok(Calibration {
            inner,
            compute_time_s,
        }),
        Err(f) => {
            let err = calib_err(&f.error);
            let value = err.value(py);
            value.setattr("diagnostics", to_py(py, &*f.diagnostics)?)?;
            value.setattr("warnings", f.diagnostics.warnings.clone())?;
            Err(err)
        }
    }
}

/// The scalar the calibration fits, per sample, and the raw columns it came
/// from (searched for saturation), as the CLI's reader makes them: Hall
/// bx,by,bz → the magnitude after subtracting the background; EM x,y,z → y;
/// a single column → itself.
fn signal_values(
    kind: SensorKind,
    sig: &[f64],
    width: usize,
    background: Option<[f64; 3]>,
) -> PyResult<(Vec<f64>, Vec<Vec<f64>>)> {
    let rows = || sig.chunks_exact(width);
    match (kind, width) {
        (SensorKind::Hall, 1) if background.is_some() => Err(PyValueError::new_err(
            "hall_background_mt is subtracted from bx,by,bz: pass the signal as N×3, not the magnitude",
        )),
        (_, 1) => Ok((sig.to_vec(), Vec::new())),
        (SensorKind::Hall, 3) => {
            let [gx, gy, gz] = background.unwrap_or([0.0; 3]);
            // The reader's magnitude, term for term (identical results).
            let value = rows()
                .map(|r| ((r[0] - gx).powi(2) + (r[1] - gy).powi(2) + (r[2] - gz).powi(2)).sqrt())
                .collect();
            let columns = (0..3).map(|c| rows().map(|r| r[c]).collect()).collect();
            Ok((value, columns))
        }
        (SensorKind::Em, 3) => Ok((rows().map(|r| r[1]).collect(), Vec::new())),
        (kind, k) => Err(PyValueError::new_err(format!(
            "{kind} signals have {}, not {k} columns",
            match kind {
                SensorKind::Inductive => "one value per sample (1-D)",
                SensorKind::Hall => "bx,by,bz (N×3) or the magnitude (1-D)",
                SensorKind::Em => "x,y,z (N×3; y is used) or y (1-D)",
            }
        ))),
    }
}
