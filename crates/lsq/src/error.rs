//! Errors raised before or during a solve.

/// Errors raised before or during a solve.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum LsqError {
    /// The problem has no parameters or fewer residuals than parameters.
    #[error(
        "least squares needs at least one parameter and m >= n residuals (got m = {m}, n = {n})"
    )]
    BadDimensions { m: usize, n: usize },
    /// The initial guess lies outside the bounds (or bounds are inverted).
    #[error(
        "initial guess for parameter {index} ({value}) is outside its bounds [{lower}, {upper}]"
    )]
    InfeasibleStart {
        index: usize,
        value: f64,
        lower: f64,
        upper: f64,
    },
    /// Residuals or Jacobian at the start are not finite.
    #[error("residuals or Jacobian are not finite at the initial guess")]
    NonFiniteStart,
    /// `x_scale` has the wrong length or a non-positive entry.
    #[error("x_scale must have one positive entry per parameter")]
    BadScale,
}
