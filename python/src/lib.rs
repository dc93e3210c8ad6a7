//! `ctcr._ctcr`: the native module behind the Python package `ctcr`.
//!
//! A thin layer over the workspace's libraries, as the CLI is: it checks
//! the arrays it is given, calls `ctcr_calib`, `ctcr_model`, `ctcr_sim` and
//! `ctcr_workflow`, and turns their errors into Python exceptions carrying
//! the CLI's one-line messages (`ValueError` where the CLI exits 2,
//! [`CalibrationError`] where it exits 1). Float64 arrays that are
//! C-contiguous are read in place; anything else is converted once by
//! `numpy.ascontiguousarray`. Long computations release the GIL.

use pyo3::prelude::*;

mod arrays;
mod calibrate;
mod convert;
mod model;
mod session;
mod sim;
mod stats;

pyo3::create_exception!(
    ctcr,
    CalibrationError,
    pyo3::exceptions::PyException,
    "The data was read but allows no calibration (the CLI's exit status 1); \
     `diagnostics` and `warnings` say what was found before the stop."
);

/// Runs library code so that a panic (a bug) becomes a `RuntimeError`
/// naming it, rather than pyo3's `PanicException`, which derives from
/// `BaseException` and escapes `except Exception`.
pub fn guarded<T>(what: &str, f: impl FnOnce() -> T) -> PyResult<T> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).map_err(|payload| {
        let detail = payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_default();
        pyo3::exceptions::PyRuntimeError::new_err(format!(
            "internal error in {what} ({detail}); please report it with the input that caused it"
        ))
    })
}

/// Where the ctcr functions read `a`'s numbers: `a.ctypes.data` itself for
/// a C-contiguous float64 array (read in place, no copy), the address of a
/// converted copy otherwise.
#[pyfunction]
fn input_address(a: &Bound<'_, PyAny>) -> PyResult<usize> {
    let arr = arrays::f64_array(a, "a")?;
    Ok(arrays::slice(&arr, "a")?.as_ptr() as usize)
}

/// The native module (`ctcr._ctcr`); `ctcr` re-exports it.
#[pymodule]
fn _ctcr(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("CalibrationError", py.get_type::<CalibrationError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    // calibrate's magnet defaults, from their one definition.
    let [od, id, height] = ctcr_sensors::RingMagnet::PAPER_MM;
    m.add("PAPER_MAGNET_MM", (od, id, height))?;
    m.add_class::<calibrate::Calibration>()?;
    m.add_class::<model::Robot>()?;
    m.add_function(wrap_pyfunction!(calibrate::calibrate, m)?)?;
    m.add_function(wrap_pyfunction!(model::paper_robot, m)?)?;
    m.add_function(wrap_pyfunction!(stats::stats, m)?)?;
    m.add_function(wrap_pyfunction!(stats::f_test, m)?)?;
    m.add_function(wrap_pyfunction!(sim::simulate_recording, m)?)?;
    m.add_function(wrap_pyfunction!(session::read_session, m)?)?;
    m.add_function(wrap_pyfunction!(input_address, m)?)?;
    Ok(())
}
