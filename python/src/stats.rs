//! `ctcr.stats` and `ctcr.f_test`: the paper's reproducibility statistics
//! (eq. 9-10, F-test) as `ctcr stats` computes them, in columns that
//! `pandas.DataFrame` takes.

use ctcr_calib::stats::{f_test as f_test_of, summarize, Alternative, Summary};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::arrays::{f64_array, slice};
use crate::calibrate::one_line;
use crate::guarded;

/// (series, tube, α_c) rows from three columns of equal length.
fn rows<'py>(
    series: &Bound<'py, PyAny>,
    tube: &Bound<'py, PyAny>,
    alpha_c_deg: &Bound<'py, PyAny>,
) -> PyResult<Vec<(String, usize, f64)>> {
    let py = series.py();
    // Lists, tuples, numpy arrays, pandas columns: whatever `list()` takes.
    let list = |obj: &Bound<'py, PyAny>| -> PyResult<Vec<Bound<'py, PyAny>>> {
        let l = py.get_type::<PyList>().call1((obj,))?;
        Ok(l.downcast::<PyList>()?.iter().collect())
    };
    let names: Vec<String> = list(series)?
        .iter()
        .map(|s| Ok(s.str()?.to_string()))
        .collect::<PyResult<_>>()?;
    let tubes: Vec<usize> = list(tube)?
        .iter()
        .enumerate()
        .map(|(i, t)| {
            let number = t
                .extract::<i64>()
                .ok()
                .or_else(|| {
                    t.extract::<f64>()
                        .ok()
                        .filter(|x| x.fract() == 0.0)
                        .map(|x| x as i64)
                })
                .filter(|k| *k >= 1);
            number.map(|k| k as usize).ok_or_else(|| {
                PyValueError::new_err(format!(
                    "tube[{i}] is {}, not a tube number (1, 2, …)",
                    t.repr().map(|r| r.to_string()).unwrap_or_default()
                ))
            })
        })
        .collect::<PyResult<_>>()?;
    let arr = f64_array(alpha_c_deg, "alpha_c_deg")?;
    let alpha = slice(&arr, "alpha_c_deg")?;
    if names.len() != tubes.len() || names.len() != alpha.len() {
        return Err(PyValueError::new_err(format!(
            "series, tube and alpha_c_deg must have one entry per calibration (got {}, {} and {})",
            names.len(),
            tubes.len(),
            alpha.len()
        )));
    }
    if names.is_empty() {
        return Err(PyValueError::new_err("no calibrations were given"));
    }
    if let Some(i) = alpha.iter().position(|v| !v.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "alpha_c_deg[{i}] is not a finite number"
        )));
    }
    Ok(names
        .into_iter()
        .zip(tubes)
        .zip(alpha.iter().copied())
        .map(|((s, t), a)| (s, t, a))
        .collect())
}

fn alternative(name: &str) -> PyResult<Alternative> {
    match name {
        "two-sided" => Ok(Alternative::TwoSided),
        "greater" => Ok(Alternative::Greater),
        "less" => Ok(Alternative::Less),
        other => Err(PyValueError::new_err(format!(
            "alternative must be two-sided, greater or less (got '{other}')"
        ))),
    }
}

fn summary(rows: &[(String, usize, f64)], level: f64, alt: Alternative) -> PyResult<Summary> {
    guarded("stats", || summarize(rows, level, alt))?
        .map_err(|e| PyValueError::new_err(one_line(e)))
}

/// σ (eq. 9) with its χ² interval (eq. 10) per series and tube: columns
/// `series`, `tube`, `n`, `mean_deg`, `sigma_deg`, `ci_low_deg`,
/// `ci_high_deg`, `note`. A series with one calibration has NaN σ and
/// interval; it and a series without spread say why in `note` (empty
/// otherwise). Rows in the order of `ctcr stats --json`, then the N = 1 ones.
#[pyfunction]
#[pyo3(signature = (series, tube, alpha_c_deg, confidence = 0.95))]
pub fn stats<'py>(
    py: Python<'py>,
    series: &Bound<'py, PyAny>,
    tube: &Bound<'py, PyAny>,
    alpha_c_deg: &Bound<'py, PyAny>,
    confidence: f64,
) -> PyResult<Bound<'py, PyDict>> {
    if !(confidence > 0.0 && confidence < 1.0) {
        return Err(PyValueError::new_err(format!(
            "confidence must lie strictly between 0 and 1 (got {confidence})"
        )));
    }
    let rows = rows(series, tube, alpha_c_deg)?;
    let s = summary(&rows, confidence, Alternative::TwoSided)?;
    let note_of = |name: &str, t: usize| {
        s.notes
            .iter()
            .find(|n| n.series == name && n.tube == t)
            .map(|n| n.reason.clone())
            .unwrap_or_default()
    };
    let mut cols: (Vec<String>, Vec<usize>, Vec<usize>) = Default::default();
    let mut nums: [Vec<f64>; 4] = Default::default();
    let mut notes = Vec::new();
    for x in &s.series {
        cols.0.push(x.series.clone());
        cols.1.push(x.tube);
        cols.2.push(x.n);
        for (v, col) in [x.mean_deg, x.sigma_deg, x.ci_low_deg, x.ci_high_deg]
            .into_iter()
            .zip(nums.iter_mut())
        {
            col.push(v);
        }
        notes.push(note_of(&x.series, x.tube));
    }
    for x in s.notes.iter().filter(|n| n.n < 2) {
        cols.0.push(x.series.clone());
        cols.1.push(x.tube);
        cols.2.push(x.n);
        for (v, col) in [x.mean_deg, f64::NAN, f64::NAN, f64::NAN]
            .into_iter()
            .zip(nums.iter_mut())
        {
            col.push(v);
        }
        notes.push(x.reason.clone());
    }
    let d = PyDict::new(py);
    d.set_item("series", cols.0)?;
    d.set_item("tube", cols.1)?;
    d.set_item("n", cols.2)?;
    for (key, col) in ["mean_deg", "sigma_deg", "ci_low_deg", "ci_high_deg"]
        .into_iter()
        .zip(nums)
    {
        d.set_item(key, col)?;
    }
    d.set_item("note", notes)?;
    Ok(d)
}

/// F-tests of equal variances between the series of each tube, as the
/// p-value matrices of `ctcr stats`: one row per ordered pair (the
/// diagonal included, p = 1), columns `tube`, `series_a`, `series_b`, `f`
/// (s_a²/s_b²), `p`. Series with one calibration or no spread are left
/// out, as in the CLI. `alternative`: `two-sided`, `greater` (σ_a > σ_b)
/// or `less`.
#[pyfunction]
#[pyo3(signature = (series, tube, alpha_c_deg, alternative = "two-sided"))]
pub fn f_test<'py>(
    py: Python<'py>,
    series: &Bound<'py, PyAny>,
    tube: &Bound<'py, PyAny>,
    alpha_c_deg: &Bound<'py, PyAny>,
    alternative: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let alt = self::alternative(alternative)?;
    let rows = rows(series, tube, alpha_c_deg)?;
    let s = summary(&rows, 0.95, alt)?;
    let values = |name: &str, t: usize| -> Vec<f64> {
        rows.iter()
            .filter(|r| r.0 == name && r.1 == t)
            .map(|r| r.2)
            .collect()
    };
    let (mut tubes, mut sa, mut sb, mut fs, mut ps) = (vec![], vec![], vec![], vec![], vec![]);
    for m in &s.p_values {
        for (i, a) in m.series.iter().enumerate() {
            for (j, b) in m.series.iter().enumerate() {
                let f = if i == j {
                    1.0
                } else {
                    f_test_of(&values(a, m.tube), &values(b, m.tube), alt)
                        .map_err(|e| PyValueError::new_err(one_line(e)))?
                        .f
                };
                tubes.push(m.tube);
                sa.push(a.clone());
                sb.push(b.clone());
                fs.push(f);
                ps.push(m.p[i][j]);
            }
        }
    }
    let d = PyDict::new(py);
    d.set_item("tube", tubes)?;
    d.set_item("series_a", sa)?;
    d.set_item("series_b", sb)?;
    d.set_item("f", fs)?;
    d.set_item("p", ps)?;
    Ok(d)
}
