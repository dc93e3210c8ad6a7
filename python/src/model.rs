//! `ctcr.Robot`: the Cosserat model, one configuration or N at once.

use ctcr_model::{FkSolution, FkSolver, Joints, ModelError};
use numpy::prelude::*;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;

use crate::arrays::{check_finite, f64_array, shape_str, slice};
use crate::calibrate::one_line;
use crate::convert::{array1, array2};
use crate::guarded;

/// Unusable robots and joints are input errors (`ValueError`).
fn input_err(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(one_line(e))
}

/// A concentric tube robot (tubes innermost first) and its model.
#[pyclass(module = "ctcr", frozen)]
pub struct Robot {
    robot: ctcr_model::Robot,
}

/// The reference paper's three-tube robot.
#[pyfunction]
pub fn paper_robot() -> Robot {
    Robot {
        robot: ctcr_model::Robot::paper(),
    }
}

/// The solver with `ctcr fk --tolerance-mm`'s setting (default: the model's).
fn solver(tolerance_mm: Option<f64>) -> PyResult<FkSolver> {
    let default = FkSolver::default();
    let tolerance_mm = tolerance_mm.unwrap_or(default.tolerance_mm);
    if !(tolerance_mm.is_finite() && tolerance_mm > 0.0) {
        return Err(PyValueError::new_err(format!(
            "tolerance_mm {tolerance_mm} is not a positive length; give e.g. 0.0001"
        )));
    }
    Ok(FkSolver {
        tolerance_mm,
        ..default
    })
}

/// A batch row: tip (mm) and tangent, or why it was not solved.
type RowResult = Result<([f64; 3], [f64; 3]), String>;

/// Tip position (mm) and tangent of a solution.
fn tip_and_tangent(s: &FkSolution) -> ([f64; 3], [f64; 3]) {
    let (p, t) = (s.tip_m * 1e3, s.tangent());
    ([p.x, p.y, p.z], [t.x, t.y, t.z])
}

#[pymethods]
impl Robot {
    /// A robot from a `robot.toml` file (a path, `str` or `os.PathLike`) or
    /// from its text (a `str` holding a newline or `=`).
    #[staticmethod]
    fn from_toml(path_or_text: &Bound<'_, PyAny>) -> PyResult<Robot> {
        let py = path_or_text.py();
        let is_path_like = path_or_text.is_instance(&py.import("os")?.getattr("PathLike")?)?;
        let robot = if is_path_like {
            let path: std::path::PathBuf = path_or_text.extract()?;
            ctcr_model::Robot::from_file(&path).map_err(input_err)
        } else {
            let s: String = path_or_text.extract().map_err(|_| {
                PyValueError::new_err("from_toml takes a path or the text of a robot.toml")
            })?;
            if s.contains('\n') || s.contains('=') {
                ctcr_model::Robot::from_toml_str(&s).map_err(input_err)
            } else {
                ctcr_model::Robot::from_file(std::path::Path::new(&s)).map_err(input_err)
            }
        };
        robot.map(|robot| Robot { robot })
    }

    /// The robot's name.
    #[getter]
    fn name(&self) -> &str {
        &self.robot.name
    }

    /// Number of tubes.
    #[getter]
    fn n_tubes(&self) -> usize {
        self.robot.len()
    }

    /// The tubes, innermost first, in `robot.toml`'s keys and units.
    #[getter]
    fn tubes<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
        self.robot
            .tubes
            .iter()
            .map(|t| {
                let d = PyDict::new(py);
                d.set_item("od_mm", t.od_m * 1e3)?;
                d.set_item("id_mm", t.id_m * 1e3)?;
                d.set_item("straight_mm", t.straight_m * 1e3)?;
                d.set_item("curved_mm", t.curved_m * 1e3)?;
                d.set_item("kappa_per_m", t.kappa_per_m)?;
                d.set_item("youngs_gpa", t.youngs_pa * 1e-9)?;
                d.set_item("poisson", t.poisson)?;
                Ok(d)
            })
            .collect()
    }

    /// Forward kinematics. `alpha_deg` and `beta_mm` with n values (one
    /// configuration) give `tip_mm`, `tangent`, `frame`, `converged`,
    /// `uz0_per_m`, `iterations`, `residual_per_m`, `min_singular_value`
    /// (as `ctcr fk --json`; unconverged: NaN and `error`). N×n arrays give
    /// `tip_mm` and `tangent` (N×3), `converged` (N) and `error` (N
    /// strings, empty where solved), as `ctcr fk --configs`; the rows are
    /// solved in parallel without the GIL. `tolerance_mm`: the tip
    /// integration tolerance (`--tolerance-mm`; default the model's).
    #[pyo3(signature = (alpha_deg, beta_mm, *, tolerance_mm = None))]
    fn fk<'py>(
        &self,
        py: Python<'py>,
        alpha_deg: &Bound<'py, PyAny>,
        beta_mm: &Bound<'py, PyAny>,
        tolerance_mm: Option<f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let solver = solver(tolerance_mm)?;
        let n = self.robot.len();
        let a_arr = f64_array(alpha_deg, "alpha_deg")?;
        let b_arr = f64_array(beta_mm, "beta_mm")?;
        let (a, b) = (slice(&a_arr, "alpha_deg")?, slice(&b_arr, "beta_mm")?);
        let shape_err = || {
            PyValueError::new_err(format!(
                "robot '{}' has {n} tubes: give alpha_deg and beta_mm with {n} values each (one configuration) or as N×{n} arrays; got shapes {} and {}",
                self.robot.name,
                shape_str(a_arr.shape()),
                shape_str(b_arr.shape())
            ))
        };
        if a_arr.shape() != b_arr.shape() {
            return Err(shape_err());
        }
        match *a_arr.shape() {
            [k] if k == n => self.fk_one(py, &solver, a, b),
            [rows, k] if k == n => self.fk_batch(py, &solver, a, b, rows),
            _ => Err(shape_err()),
        }
    }

    /// The backbone of one configuration every `step_mm` from the base
    /// plate to the tip: `s_mm`, `x_mm`, `y_mm`, `z_mm` (as `ctcr fk
    /// --backbone`). A configuration that does not solve raises
    /// `RuntimeError`.
    #[pyo3(signature = (alpha_deg, beta_mm, step_mm = 1.0, *, tolerance_mm = None))]
    fn backbone<'py>(
        &self,
        py: Python<'py>,
        alpha_deg: &Bound<'py, PyAny>,
        beta_mm: &Bound<'py, PyAny>,
        step_mm: f64,
        tolerance_mm: Option<f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let solver = solver(tolerance_mm)?;
        let q = self.one_config(alpha_deg, beta_mm)?;
        if step_mm.is_nan() || step_mm <= 0.0 {
            return Err(PyValueError::new_err("step_mm must be a positive length"));
        }
        let robot = &self.robot;
        let points = py.allow_threads(|| {
            guarded("backbone", || {
                let sol = solver.solve(robot, &q)?;
                solver.backbone(robot, &q, &sol, step_mm * 1e-3)
            })
        })?;
        let points = points.map_err(|e| match e {
            ModelError::NotConverged { .. } | ModelError::Singular => {
                PyRuntimeError::new_err(one_line(e))
            }
            other => input_err(other),
        })?;
        let d = PyDict::new(py);
        d.set_item(
            "s_mm",
            array1(py, points.iter().map(|p| p.s_m * 1e3).collect()),
        )?;
        for (k, key) in ["x_mm", "y_mm", "z_mm"].into_iter().enumerate() {
            let v = points.iter().map(|p| p.position_m[k] * 1e3).collect();
            d.set_item(key, array1(py, v))?;
        }
        Ok(d)
    }

    fn __len__(&self) -> usize {
        self.robot.len()
    }

    fn __repr__(&self) -> String {
        format!(
            "Robot(name='{}', n_tubes={})",
            self.robot.name,
            self.robot.len()
        )
    }
}

impl Robot {
    /// One configuration's joints from two arrays of n values.
    fn one_config(&self, alpha: &Bound<'_, PyAny>, beta: &Bound<'_, PyAny>) -> PyResult<Joints> {
        let n = self.robot.len();
        let a_arr = f64_array(alpha, "alpha_deg")?;
        let b_arr = f64_array(beta, "beta_mm")?;
        let (a, b) = (slice(&a_arr, "alpha_deg")?, slice(&b_arr, "beta_mm")?);
        if a_arr.shape() != [n] || b_arr.shape() != [n] {
            return Err(PyValueError::new_err(format!(
                "robot '{}' has {n} tubes: give alpha_deg and beta_mm with {n} values each; got shapes {} and {}",
                self.robot.name,
                shape_str(a_arr.shape()),
                shape_str(b_arr.shape())
            )));
        }
        check_finite(a, "alpha_deg")?;
        check_finite(b, "beta_mm")?;
        Ok(Joints::from_deg_mm(a, b))
    }

    fn fk_one<'py>(
        &self,
        py: Python<'py>,
        solver: &FkSolver,
        a: &[f64],
        b: &[f64],
    ) -> PyResult<Bound<'py, PyDict>> {
        check_finite(a, "alpha_deg")?;
        check_finite(b, "beta_mm")?;
        let q = Joints::from_deg_mm(a, b);
        let robot = &self.robot;
        let d = PyDict::new(py);
        match py.allow_threads(|| guarded("fk", || solver.solve(robot, &q)))? {
            Ok(sol) => {
                let (p, t) = tip_and_tangent(&sol);
                let f = sol.frame;
                let frame: Vec<f64> = (0..3)
                    .flat_map(|r| (0..3).map(move |c| f[(r, c)]))
                    .collect();
                d.set_item("tip_mm", array1(py, p.to_vec()))?;
                d.set_item("tangent", array1(py, t.to_vec()))?;
                d.set_item("converged", true)?;
                d.set_item("uz0_per_m", array1(py, sol.uz0_per_m.clone()))?;
                d.set_item("iterations", sol.iterations)?;
                d.set_item("residual_per_m", sol.residual_per_m)?;
                d.set_item("min_singular_value", sol.min_singular_value())?;
                d.set_item("frame", array2(py, frame, 3)?)?;
            }
            Err(e @ (ModelError::NotConverged { .. } | ModelError::Singular)) => {
                d.set_item("tip_mm", array1(py, vec![f64::NAN; 3]))?;
                d.set_item("tangent", array1(py, vec![f64::NAN; 3]))?;
                d.set_item("converged", false)?;
                d.set_item("error", one_line(e))?;
            }
            Err(e) => return Err(input_err(e)),
        }
        Ok(d)
    }

    fn fk_batch<'py>(
        &self,
        py: Python<'py>,
        solver: &FkSolver,
        a: &[f64],
        b: &[f64],
        rows: usize,
    ) -> PyResult<Bound<'py, PyDict>> {
        let n = self.robot.len();
        let robot = &self.robot;
        // A row that cannot be solved is reported in its row, as the CLI's
        // batch does; the others are solved.
        let results: Vec<RowResult> = py.allow_threads(|| {
            guarded("fk", || {
                (0..rows)
                    .into_par_iter()
                    .map(|r| {
                        let (ar, br) = (&a[r * n..(r + 1) * n], &b[r * n..(r + 1) * n]);
                        if let Some(c) = ar.iter().chain(br).position(|v| !v.is_finite()) {
                            let (name, col) = if c < n {
                                ("alpha_deg", c)
                            } else {
                                ("beta_mm", c - n)
                            };
                            return Err(format!("{name}[{r}, {col}] is not a finite number"));
                        }
                        solver
                            .solve(robot, &Joints::from_deg_mm(ar, br))
                            .map(|s| tip_and_tangent(&s))
                            .map_err(one_line)
                    })
                    .collect()
            })
        })?;
        let mut tip = Vec::with_capacity(3 * rows);
        let mut tangent = Vec::with_capacity(3 * rows);
        let mut converged = Vec::with_capacity(rows);
        let mut error = Vec::with_capacity(rows);
        for r in results {
            match r {
                Ok((p, t)) => {
                    tip.extend(p);
                    tangent.extend(t);
                    converged.push(true);
                    error.push(String::new());
                }
                Err(e) => {
                    tip.extend([f64::NAN; 3]);
                    tangent.extend([f64::NAN; 3]);
                    converged.push(false);
                    error.push(e);
                }
            }
        }
        let d = PyDict::new(py);
        d.set_item("tip_mm", array2(py, tip, 3)?)?;
        d.set_item("tangent", array2(py, tangent, 3)?)?;
        d.set_item("converged", array1(py, converged))?;
        d.set_item("error", error)?;
        Ok(d)
    }
}
