//! numpy arrays in: float64, C order, checked; read in place where possible.

use numpy::prelude::*;
use numpy::{PyArrayDyn, PyReadonlyArrayDyn};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

/// `obj` as a read-only C-contiguous float64 array. An array that already
/// is one is borrowed as it is (no copy); anything else (lists, other
/// dtypes, strided views, Fortran order) goes through
/// `numpy.ascontiguousarray(obj, "float64")` once.
pub fn f64_array<'py>(
    obj: &Bound<'py, PyAny>,
    name: &str,
) -> PyResult<PyReadonlyArrayDyn<'py, f64>> {
    let py = obj.py();
    let arr = match obj.downcast::<PyArrayDyn<f64>>() {
        Ok(a) if a.is_c_contiguous() => a.clone(),
        _ => {
            let converted = py
                .import("numpy")?
                .call_method1("ascontiguousarray", (obj, "float64"))
                .map_err(|e| {
                    PyValueError::new_err(format!(
                        "{name} must be an array of numbers ({})",
                        e.value(py)
                    ))
                })?;
            converted
                .downcast_into::<PyArrayDyn<f64>>()
                .map_err(|_| PyValueError::new_err(format!("{name} must be an array of numbers")))?
        }
    };
    arr.try_readonly().map_err(|e| {
        PyValueError::new_err(format!(
            "{name} cannot be read while it is borrowed for writing ({e})"
        ))
    })
}

/// The numbers of an array from [`f64_array`] (always C-contiguous).
pub fn slice<'a>(arr: &'a PyReadonlyArrayDyn<'_, f64>, name: &str) -> PyResult<&'a [f64]> {
    arr.as_slice()
        .map_err(|e| PyValueError::new_err(format!("{name}: {e}")))
}

/// A shape as Python prints it: `(5,)`, `(5, 3)`.
pub fn shape_str(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(usize::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// A 1-D float64 array (one value per sample).
pub fn vector<'py>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<PyReadonlyArrayDyn<'py, f64>> {
    let arr = f64_array(obj, name)?;
    if arr.ndim() != 1 {
        return Err(PyValueError::new_err(format!(
            "{name} must be 1-D (one value per sample), its shape is {}",
            shape_str(arr.shape())
        )));
    }
    Ok(arr)
}

/// Refuses NaN and infinities, naming the first one.
pub fn check_finite(values: &[f64], name: &str) -> PyResult<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(PyValueError::new_err(format!(
            "{name}[{i}] is NaN or infinite; remove or re-record the sample"
        ))),
        None => Ok(()),
    }
}

/// Refuses timestamps that do not strictly increase, naming the first pair.
pub fn check_increasing(time_s: &[f64], name: &str) -> PyResult<()> {
    match time_s.windows(2).position(|w| w[1] <= w[0]) {
        Some(i) => Err(PyValueError::new_err(format!(
            "{name} must increase strictly, but {name}[{}] = {} follows {name}[{i}] = {}: sort the samples by time (numpy.argsort) and drop repeated timestamps",
            i + 1,
            time_s[i + 1],
            time_s[i]
        ))),
        None => Ok(()),
    }
}

/// Refuses an empty stream, as the CLI refuses an empty file.
pub fn check_not_empty(values: &[f64], name: &str) -> PyResult<()> {
    if values.is_empty() {
        return Err(PyValueError::new_err(format!(
            "{name} is empty: record the calibration motion first (S-7)"
        )));
    }
    Ok(())
}
