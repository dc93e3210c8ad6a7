//! Dense, bounded nonlinear least squares: a trust-region reflective (TRF)
//! solver in the manner of SciPy's `least_squares(method = "trf")`.
//!
//! The problem is a trait ([`Problem`]) that fills a residual vector and its
//! Jacobian; the solver is a plain struct ([`TrustRegionReflective`]) with
//! explicit options and an explicit [`TerminationReason`].
//!
//! Design points:
//!
//! * **m ≫ n in n × n.** All trust-region algebra works on the Gram matrix
//!   `JᵀJ` (n × n), `Jᵀf` and `fᵀf`, accumulated in one pass over the rows.
//!   No m × m (nor even an (m + n) × n) matrix is ever formed.
//! * **Box bounds** through Coleman–Li scaling and reflective steps: the iterate
//!   stays strictly feasible; parameters may converge onto an active bound.
//! * **Robust losses** (`soft_l1`, `huber`, `cauchy`, `arctan`) applied as
//!   `C² ρ(f²/C²)` with `C = f_scale`, by the same residual/Jacobian rescaling
//!   SciPy uses, so the Gauss–Newton model stays valid.
//! * **Covariance** as SciPy's `curve_fit`: `pcov = V diag(1/s²) Vᵀ · 2 cost/(m − n)`,
//!   with singular directions dropped so a rank-deficient fit yields finite
//!   (pseudo-inverse) values rather than NaN.
//!
//! ```
//! use ctcr_lsq::{Problem, TrustRegionReflective, TerminationReason};
//! use nalgebra::{DMatrix, DVector};
//!
//! /// Rosenbrock written as residuals: r = (10 (x1 − x0²), 1 − x0).
//! struct Rosenbrock;
//! impl Problem for Rosenbrock {
//!     fn num_params(&self) -> usize { 2 }
//!     fn num_residuals(&self) -> usize { 2 }
//!     fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) {
//!         r[0] = 10.0 * (x[1] - x[0] * x[0]);
//!         r[1] = 1.0 - x[0];
//!     }
//!     fn jacobian(&self, x: &DVector<f64>, j: &mut DMatrix<f64>) {
//!         j[(0, 0)] = -20.0 * x[0]; j[(0, 1)] = 10.0;
//!         j[(1, 0)] = -1.0;         j[(1, 1)] = 0.0;
//!     }
//! }
//!
//! let report = TrustRegionReflective::default()
//!     .minimize(&Rosenbrock, DVector::from_vec(vec![-1.2, 1.0]))
//!     .unwrap();
//! assert!(report.termination.converged());
//! assert!((report.x[0] - 1.0).abs() < 1e-8 && (report.x[1] - 1.0).abs() < 1e-8);
//! ```

mod bounds;
mod error;
mod loss;
mod precision;
mod problem;
mod report;
mod solver;
mod step;
mod termination;

pub use error::LsqError;
pub use loss::Loss;
pub use precision::{second_difference_variance, NoiseVariance, Precision};
pub use problem::Problem;
pub use report::{covariance, Report};
pub use solver::{TrustRegionReflective, XScale};
pub use termination::TerminationReason;

/// Machine epsilon, the unit of every relative threshold.
const EPS: f64 = f64::EPSILON;
