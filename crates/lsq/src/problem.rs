//! The problem a caller implements: residuals, Jacobian and box bounds.

use nalgebra::{DMatrix, DVector};

/// A nonlinear least-squares problem: minimise ½ Σ ρ(r_i(x)²) over a box.
pub trait Problem {
    /// Number of parameters n.
    fn num_params(&self) -> usize;
    /// Number of residuals m.
    fn num_residuals(&self) -> usize;
    /// Fill `r` (length m) with the residuals at `x`.
    fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>);
    /// Fill `j` (m × n) with ∂r_i/∂x_k at `x`.
    fn jacobian(&self, x: &DVector<f64>, j: &mut DMatrix<f64>);
    /// Lower and upper bounds (`±∞` for none). Default: unbounded.
    fn bounds(&self) -> (DVector<f64>, DVector<f64>) {
        let n = self.num_params();
        (
            DVector::from_element(n, f64::NEG_INFINITY),
            DVector::from_element(n, f64::INFINITY),
        )
    }
}
