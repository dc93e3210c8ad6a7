//! The result of a solve and its `curve_fit`-style covariance.

use nalgebra::{DMatrix, DVector, SymmetricEigen};

use crate::{TerminationReason, EPS};

/// Result of a solve.
#[derive(Debug, Clone)]
pub struct Report {
    /// Solution.
    pub x: DVector<f64>,
    /// Final cost ½ Σ ρ(r²) (robust cost when a loss is used).
    pub cost: f64,
    /// Residuals at the solution (unscaled, even with a robust loss).
    pub residuals: DVector<f64>,
    /// Why the solver stopped.
    pub termination: TerminationReason,
    /// Number of residual evaluations.
    pub nfev: usize,
    /// Number of Jacobian evaluations.
    pub njev: usize,
    /// Outer iterations.
    pub iterations: usize,
    /// First-order optimality ‖g·v‖∞ at the solution.
    pub optimality: f64,
    /// Per-parameter active bound: −1 lower, +1 upper, 0 free. A bound is
    /// active where the solution lies on it (within `xtol`) or where the
    /// precision test ended the fit with the parameter held there.
    pub active_mask: Vec<i8>,
    /// Covariance estimate as SciPy `curve_fit` (absolute_sigma = false).
    pub covariance: DMatrix<f64>,
    /// Rank of the Jacobian used for the covariance.
    pub rank: usize,
}

impl Report {
    /// Standard error of parameter k (√ of the covariance diagonal).
    pub fn std_err(&self, k: usize) -> f64 {
        self.covariance[(k, k)].max(0.0).sqrt()
    }
    /// Root-mean-square of the (unscaled) residuals.
    pub fn residual_rms(&self) -> f64 {
        (self.residuals.norm_squared() / self.residuals.len().max(1) as f64).sqrt()
    }
}

/// Covariance as `curve_fit`: pseudo-inverse of JᵀJ over its numerically
/// non-zero spectrum, times the residual variance 2·cost/(m − n).
///
/// The spectrum comes from the Gram matrix, whose eigenvalues carry absolute
/// error ~ε·λ_max; directions with λ ≤ ε·max(m,n)·λ_max are therefore treated
/// as singular (the Gram analogue of SciPy's `s ≤ ε·max(m,n)·s₀` on J).
pub fn covariance(gram: &DMatrix<f64>, cost: f64, m: usize, n: usize) -> (DMatrix<f64>, usize) {
    let eig = SymmetricEigen::new(gram.clone());
    let lmax = eig.eigenvalues.iter().cloned().fold(0.0, f64::max);
    let thresh = EPS * m.max(n) as f64 * lmax;
    let mut pinv = DMatrix::zeros(n, n);
    let mut rank = 0;
    for k in 0..n {
        let l = eig.eigenvalues[k];
        if l > thresh && l > 0.0 {
            rank += 1;
            let vk = eig.eigenvectors.column(k);
            pinv += (vk * vk.transpose()) / l;
        }
    }
    let dof = m.saturating_sub(n);
    let s_sq = if dof > 0 {
        2.0 * cost / dof as f64
    } else {
        f64::INFINITY
    };
    if s_sq.is_finite() {
        (pinv * s_sq, rank)
    } else {
        (DMatrix::from_element(n, n, f64::INFINITY), rank)
    }
}
