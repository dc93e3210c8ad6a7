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

use nalgebra::{DMatrix, DVector, SymmetricEigen};

const EPS: f64 = f64::EPSILON;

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

/// Robust loss ρ(z) with z = f²/C².
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Loss {
    /// ρ(z) = z: ordinary least squares.
    #[default]
    Linear,
    /// ρ(z) = 2(√(1+z) − 1): smooth approximation of l1.
    SoftL1,
    /// ρ(z) = z for z ≤ 1, 2√z − 1 otherwise.
    Huber,
    /// ρ(z) = ln(1 + z).
    Cauchy,
    /// ρ(z) = arctan(z).
    Arctan,
}

impl Loss {
    /// ρ, ρ′, ρ″ at z.
    fn rho(self, z: f64) -> (f64, f64, f64) {
        match self {
            Loss::Linear => (z, 1.0, 0.0),
            Loss::SoftL1 => {
                let t = 1.0 + z;
                (2.0 * (t.sqrt() - 1.0), t.powf(-0.5), -0.5 * t.powf(-1.5))
            }
            Loss::Huber => {
                if z <= 1.0 {
                    (z, 1.0, 0.0)
                } else {
                    let s = z.sqrt();
                    (2.0 * s - 1.0, 1.0 / s, -0.5 / (z * s))
                }
            }
            Loss::Cauchy => {
                let t = 1.0 + z;
                (t.ln(), 1.0 / t, -1.0 / (t * t))
            }
            Loss::Arctan => {
                let t = 1.0 + z * z;
                (z.atan(), 1.0 / t, -2.0 * z / (t * t))
            }
        }
    }
}

/// How parameters are scaled inside the trust region.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum XScale {
    /// Inverse Jacobian column norms, updated as the fit proceeds (SciPy `x_scale='jac'`).
    #[default]
    Jacobian,
    /// A fixed characteristic scale per parameter.
    Fixed(Vec<f64>),
}

/// Why the solver stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TerminationReason {
    /// ‖g·v‖∞ < gtol (first-order optimality, SciPy status 1).
    GradientTolerance,
    /// Relative cost reduction below ftol (status 2).
    CostTolerance,
    /// Relative step below xtol (status 3).
    StepTolerance,
    /// Both ftol and xtol met (status 4).
    CostAndStepTolerance,
    /// The evaluation budget ran out before any tolerance was met (status 0).
    MaxEvaluations,
}

impl TerminationReason {
    /// Whether a convergence criterion (not the budget) ended the run.
    pub fn converged(self) -> bool {
        !matches!(self, TerminationReason::MaxEvaluations)
    }
    /// Short stable name used in JSON diagnostics.
    pub fn as_str(self) -> &'static str {
        match self {
            TerminationReason::GradientTolerance => "gtol",
            TerminationReason::CostTolerance => "ftol",
            TerminationReason::StepTolerance => "xtol",
            TerminationReason::CostAndStepTolerance => "ftol+xtol",
            TerminationReason::MaxEvaluations => "max_nfev",
        }
    }
}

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
    /// Per-parameter active bound: −1 lower, +1 upper, 0 free.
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

/// Trust-region reflective solver. Tolerances follow SciPy's defaults.
#[derive(Debug, Clone)]
pub struct TrustRegionReflective {
    /// Relative cost-reduction tolerance.
    pub ftol: f64,
    /// Relative step tolerance.
    pub xtol: f64,
    /// First-order optimality tolerance.
    pub gtol: f64,
    /// Evaluation budget; `None` means 100·n.
    pub max_nfev: Option<usize>,
    /// Robust loss.
    pub loss: Loss,
    /// Loss scale C (residuals of size ≫ C are down-weighted).
    pub f_scale: f64,
    /// Parameter scaling.
    pub x_scale: XScale,
}

impl Default for TrustRegionReflective {
    fn default() -> Self {
        Self {
            ftol: 1e-8,
            xtol: 1e-8,
            gtol: 1e-8,
            max_nfev: None,
            loss: Loss::Linear,
            f_scale: 1.0,
            x_scale: XScale::Jacobian,
        }
    }
}

/// The Gauss–Newton model at the current iterate, reduced to n × n.
struct Model {
    /// JᵀJ of the (loss-scaled) Jacobian.
    gram: DMatrix<f64>,
    /// Jᵀf, the gradient of the cost.
    grad: DVector<f64>,
}

impl Model {
    /// ‖J s‖² = sᵀ JᵀJ s for a step s in the original variables.
    fn jnorm2(&self, s: &DVector<f64>) -> f64 {
        s.dot(&(&self.gram * s))
    }
    /// (Js)ᵀ(Jt).
    fn jdot(&self, s: &DVector<f64>, t: &DVector<f64>) -> f64 {
        s.dot(&(&self.gram * t))
    }
}

impl TrustRegionReflective {
    /// Solver with a robust loss and its scale.
    pub fn with_loss(loss: Loss, f_scale: f64) -> Self {
        Self {
            loss,
            f_scale,
            ..Self::default()
        }
    }

    /// Robust cost ½ Σ C² ρ(f²/C²).
    fn cost(&self, f: &DVector<f64>) -> f64 {
        if self.loss == Loss::Linear {
            return 0.5 * f.norm_squared();
        }
        let c2 = self.f_scale * self.f_scale;
        0.5 * f
            .iter()
            .map(|&r| c2 * self.loss.rho(r * r / c2).0)
            .sum::<f64>()
    }

    /// Gram matrix and gradient of the loss-scaled problem (SciPy
    /// `scale_for_robust_loss_function`), in one pass over the rows.
    fn model(&self, f: &DVector<f64>, jac: &mut DMatrix<f64>, fs: &mut DVector<f64>) -> Model {
        fs.copy_from(f);
        if self.loss != Loss::Linear {
            let c2 = self.f_scale * self.f_scale;
            for i in 0..f.len() {
                let z = f[i] * f[i] / c2;
                let (_, r1, r2) = self.loss.rho(z);
                let r2 = r2 / c2;
                let js = (r1 + 2.0 * r2 * f[i] * f[i]).max(EPS).sqrt();
                fs[i] = f[i] * r1 / js;
                let mut row = jac.row_mut(i);
                row *= js;
            }
        }
        // Column dot products on contiguous column-major storage: much faster
        // than a generic product for tall, thin J.
        let n = jac.ncols();
        let m = jac.nrows();
        let cols = jac.as_slice();
        let col = |k: usize| &cols[k * m..(k + 1) * m];
        // Rows outside a column's non-zero range contribute nothing, and many
        // models (segmentations, piecewise functions) are banded: restrict
        // each dot product to the overlap of the two ranges.
        let ranges: Vec<(usize, usize)> = (0..n)
            .map(|k| {
                let c = col(k);
                match c.iter().position(|&v| v != 0.0) {
                    Some(a) => (a, m - c.iter().rev().position(|&v| v != 0.0).unwrap_or(0)),
                    None => (0, 0),
                }
            })
            .collect();
        let mut gram = DMatrix::zeros(n, n);
        let mut grad = DVector::zeros(n);
        for i in 0..n {
            for j in i..n {
                let (a, b) = (ranges[i].0.max(ranges[j].0), ranges[i].1.min(ranges[j].1));
                let d = if a < b {
                    dot(&col(i)[a..b], &col(j)[a..b])
                } else {
                    0.0
                };
                gram[(i, j)] = d;
                gram[(j, i)] = d;
            }
            let (a, b) = ranges[i];
            grad[i] = if a < b {
                dot(&col(i)[a..b], &fs.as_slice()[a..b])
            } else {
                0.0
            };
        }
        Model { gram, grad }
    }

    /// Minimise `problem` from `x0`.
    pub fn minimize<P: Problem + ?Sized>(
        &self,
        problem: &P,
        x0: DVector<f64>,
    ) -> Result<Report, LsqError> {
        let n = problem.num_params();
        let m = problem.num_residuals();
        if n == 0 || m < n || x0.len() != n {
            return Err(LsqError::BadDimensions { m, n });
        }
        let (lb, ub) = problem.bounds();
        for k in 0..n {
            if !(x0[k] >= lb[k] && x0[k] <= ub[k]) || lb[k] >= ub[k] {
                return Err(LsqError::InfeasibleStart {
                    index: k,
                    value: x0[k],
                    lower: lb[k],
                    upper: ub[k],
                });
            }
        }
        let fixed_scale = match &self.x_scale {
            XScale::Jacobian => None,
            XScale::Fixed(s) => {
                if s.len() != n || s.iter().any(|&v| !(v > 0.0 && v.is_finite())) {
                    return Err(LsqError::BadScale);
                }
                Some(DVector::from_column_slice(s))
            }
        };
        let max_nfev = self.max_nfev.unwrap_or(100 * n).max(1);

        let mut x = make_strictly_feasible(&x0, &lb, &ub, 1e-10);
        let mut f = DVector::zeros(m);
        let mut jac = DMatrix::zeros(m, n);
        let mut fs = DVector::zeros(m);
        problem.residuals(&x, &mut f);
        problem.jacobian(&x, &mut jac);
        if f.iter().chain(jac.iter()).any(|v| !v.is_finite()) {
            return Err(LsqError::NonFiniteStart);
        }
        let mut nfev = 1;
        let mut njev = 1;
        let mut cost = self.cost(&f);
        let mut model = self.model(&f, &mut jac, &mut fs);

        let mut scale_inv = match &fixed_scale {
            Some(s) => s.map(|v| 1.0 / v),
            None => jac_scale_inv(&model.gram, None),
        };
        let (v0, dv0) = cl_scaling_vector(&x, &model.grad, &lb, &ub);
        let mut delta = {
            let mut v = v0;
            for k in 0..n {
                if dv0[k] != 0.0 {
                    v[k] *= scale_inv[k];
                }
            }
            let d: f64 = (0..n)
                .map(|k| (x0[k] * scale_inv[k] / v[k].sqrt()).powi(2))
                .sum::<f64>()
                .sqrt();
            if d == 0.0 || !d.is_finite() {
                1.0
            } else {
                d
            }
        };

        let mut alpha = 0.0;
        let mut termination = None;
        let mut iterations = 0;
        let mut f_new = DVector::zeros(m);
        let mut optimality;
        loop {
            let (mut v, dv) = cl_scaling_vector(&x, &model.grad, &lb, &ub);
            optimality = model.grad.component_mul(&v).amax();
            if optimality < self.gtol {
                termination = Some(TerminationReason::GradientTolerance);
            }
            if termination.is_some() || nfev >= max_nfev {
                break;
            }
            let scale = scale_inv.map(|v| 1.0 / v);
            for k in 0..n {
                if dv[k] != 0.0 {
                    v[k] *= scale_inv[k];
                }
            }
            // Variables in the "hat" space: x = x_k + d ∘ x̂.
            let d = DVector::from_iterator(n, (0..n).map(|k| v[k].sqrt() * scale[k]));
            let diag_h =
                DVector::from_iterator(n, (0..n).map(|k| model.grad[k] * dv[k] * scale[k]));
            let g_h = d.component_mul(&model.grad);
            // SVD of the augmented [J D; diag(√diag_h)] from its Gram matrix.
            let mut aug = model.gram.clone();
            for r in 0..n {
                for c in 0..n {
                    aug[(r, c)] *= d[r] * d[c];
                }
                aug[(r, r)] += diag_h[r];
            }
            let eig = SymmetricEigen::new(aug);
            let mut order: Vec<usize> = (0..n).collect();
            order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
            let s = DVector::from_iterator(
                n,
                order.iter().map(|&k| eig.eigenvalues[k].max(0.0).sqrt()),
            );
            let vmat = DMatrix::from_fn(n, n, |r, c| eig.eigenvectors[(r, order[c])]);
            let suf = vmat.tr_mul(&g_h);
            let theta = (1.0 - optimality).max(0.995);

            let mut actual_reduction = -1.0;
            let mut x_new = x.clone();
            let mut cost_new = cost;
            while actual_reduction <= 0.0 && nfev < max_nfev {
                let (p_h, a) = solve_trust_region(m, &suf, &s, &vmat, delta, alpha);
                alpha = a;
                let p = d.component_mul(&p_h);
                let (step, step_h, predicted) = select_step(
                    &x, &model, &diag_h, &g_h, p, p_h, &d, delta, &lb, &ub, theta,
                );
                x_new = make_strictly_feasible(&(&x + &step), &lb, &ub, 0.0);
                problem.residuals(&x_new, &mut f_new);
                nfev += 1;
                let step_h_norm = step_h.norm();
                if f_new.iter().any(|v| !v.is_finite()) {
                    delta = 0.25 * step_h_norm;
                    continue;
                }
                cost_new = self.cost(&f_new);
                actual_reduction = cost - cost_new;
                let (delta_new, ratio) = update_radius(
                    delta,
                    actual_reduction,
                    predicted,
                    step_h_norm,
                    step_h_norm > 0.95 * delta,
                );
                let step_norm = step.norm();
                termination = check_termination(
                    actual_reduction,
                    cost,
                    step_norm,
                    x.norm(),
                    ratio,
                    self.ftol,
                    self.xtol,
                );
                if termination.is_some() {
                    break;
                }
                if delta_new > 0.0 {
                    alpha *= delta / delta_new;
                }
                delta = delta_new;
            }
            if actual_reduction > 0.0 {
                x = x_new;
                std::mem::swap(&mut f, &mut f_new);
                cost = cost_new;
                problem.jacobian(&x, &mut jac);
                njev += 1;
                model = self.model(&f, &mut jac, &mut fs);
                if fixed_scale.is_none() {
                    scale_inv = jac_scale_inv(&model.gram, Some(&scale_inv));
                }
            }
            iterations += 1;
        }
        let termination = termination.unwrap_or(TerminationReason::MaxEvaluations);
        let (covariance, rank) = covariance(&model.gram, cost, m, n);
        let active_mask = (0..n)
            .map(|k| {
                let tol = self.xtol * lb[k].abs().max(1.0);
                let tolu = self.xtol * ub[k].abs().max(1.0);
                if lb[k].is_finite() && x[k] - lb[k] <= tol {
                    -1
                } else if ub[k].is_finite() && ub[k] - x[k] <= tolu {
                    1
                } else {
                    0
                }
            })
            .collect();
        Ok(Report {
            x,
            cost,
            residuals: f,
            termination,
            nfev,
            njev,
            iterations,
            optimality,
            active_mask,
            covariance,
            rank,
        })
    }
}

/// Dot product with four accumulators (lets the compiler vectorise).
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0; 4];
    let chunks = a.len() / 4;
    for c in 0..chunks {
        for l in 0..4 {
            acc[l] += a[4 * c + l] * b[4 * c + l];
        }
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for k in 4 * chunks..a.len() {
        s += a[k] * b[k];
    }
    s
}

/// Inverse characteristic scale from Jacobian column norms (√ diag JᵀJ),
/// never decreasing, as SciPy `compute_jac_scale`.
fn jac_scale_inv(gram: &DMatrix<f64>, old: Option<&DVector<f64>>) -> DVector<f64> {
    let n = gram.nrows();
    DVector::from_iterator(
        n,
        (0..n).map(|k| {
            let mut s = gram[(k, k)].max(0.0).sqrt();
            if let Some(o) = old {
                s = s.max(o[k]);
            }
            if s == 0.0 {
                1.0
            } else {
                s
            }
        }),
    )
}

/// Coleman–Li scaling vector v and its derivative sign dv.
fn cl_scaling_vector(
    x: &DVector<f64>,
    g: &DVector<f64>,
    lb: &DVector<f64>,
    ub: &DVector<f64>,
) -> (DVector<f64>, DVector<f64>) {
    let n = x.len();
    let mut v = DVector::from_element(n, 1.0);
    let mut dv = DVector::zeros(n);
    for k in 0..n {
        if g[k] < 0.0 && ub[k].is_finite() {
            v[k] = ub[k] - x[k];
            dv[k] = -1.0;
        }
        if g[k] > 0.0 && lb[k].is_finite() {
            v[k] = x[k] - lb[k];
            dv[k] = 1.0;
        }
    }
    (v, dv)
}

/// Moves points on or outside a bound strictly inside (rstep = 0: next float).
fn make_strictly_feasible(
    x: &DVector<f64>,
    lb: &DVector<f64>,
    ub: &DVector<f64>,
    rstep: f64,
) -> DVector<f64> {
    let mut out = x.clone();
    for k in 0..x.len() {
        let (l, u) = (lb[k], ub[k]);
        let low = x[k] - l <= rstep * l.abs().max(1.0);
        let high = u - x[k] <= rstep * u.abs().max(1.0);
        if low && l.is_finite() {
            out[k] = if rstep == 0.0 {
                next_toward(l, u)
            } else {
                l + rstep * l.abs().max(1.0)
            };
        } else if high && u.is_finite() {
            out[k] = if rstep == 0.0 {
                next_toward(u, l)
            } else {
                u - rstep * u.abs().max(1.0)
            };
        }
        if out[k] < l || out[k] > u {
            out[k] = 0.5 * (l + u);
        }
    }
    out
}

/// The adjacent float from `a` in the direction of `b`.
fn next_toward(a: f64, b: f64) -> f64 {
    if a == b || !a.is_finite() {
        return a;
    }
    let bits = a.to_bits();
    let up = b > a;
    let next = if a == 0.0 {
        if up {
            1
        } else {
            (1u64 << 63) | 1
        }
    } else if (a > 0.0) == up {
        bits + 1
    } else {
        bits - 1
    };
    f64::from_bits(next)
}

/// Smallest step multiple along `s` that reaches a bound, and which
/// components hit it (±1 by direction).
fn step_size_to_bound(
    x: &DVector<f64>,
    s: &DVector<f64>,
    lb: &DVector<f64>,
    ub: &DVector<f64>,
) -> (f64, Vec<i8>) {
    let n = x.len();
    let steps: Vec<f64> = (0..n)
        .map(|k| {
            if s[k] == 0.0 {
                f64::INFINITY
            } else {
                ((lb[k] - x[k]) / s[k]).max((ub[k] - x[k]) / s[k])
            }
        })
        .collect();
    let min = steps.iter().cloned().fold(f64::INFINITY, f64::min);
    let hits = (0..n)
        .map(|k| {
            if steps[k] == min && s[k] != 0.0 {
                s[k].signum() as i8
            } else {
                0
            }
        })
        .collect();
    (min, hits)
}

/// The two step lengths t at which ‖x + t s‖ = Δ (x inside).
fn intersect_trust_region(x: &DVector<f64>, s: &DVector<f64>, delta: f64) -> (f64, f64) {
    let a = s.norm_squared();
    if a == 0.0 {
        return (0.0, 0.0);
    }
    let b = x.dot(s);
    let c = (x.norm_squared() - delta * delta).min(0.0);
    let d = (b * b - a * c).max(0.0).sqrt();
    let q = -(b + d.copysign(b));
    if q == 0.0 {
        return (0.0, 0.0);
    }
    let (t1, t2) = (q / a, c / q);
    if t1 < t2 {
        (t1, t2)
    } else {
        (t2, t1)
    }
}

/// Minimiser of a t² + b t + c on [lb, ub] and its value.
fn minimize_quadratic_1d(a: f64, b: f64, lb: f64, ub: f64, c: f64) -> (f64, f64) {
    let mut best = (lb, lb * (a * lb + b) + c);
    let mut consider = |t: f64| {
        let y = t * (a * t + b) + c;
        if y < best.1 {
            best = (t, y);
        }
    };
    consider(ub);
    if a != 0.0 {
        let e = -0.5 * b / a;
        if lb < e && e < ub {
            consider(e);
        }
    }
    best
}

/// ½ ‖J_h s‖² + ½ sᵀ diag s + g_hᵀ s for a hat-space step (J_h = J D).
fn evaluate_quadratic(
    model: &Model,
    d: &DVector<f64>,
    diag_h: &DVector<f64>,
    g_h: &DVector<f64>,
    s_h: &DVector<f64>,
) -> f64 {
    let s = d.component_mul(s_h);
    let q = model.jnorm2(&s) + s_h.component_mul(diag_h).dot(s_h);
    0.5 * q + s_h.dot(g_h)
}

/// Trust-region subproblem by Moré's method on the SVD (SciPy
/// `solve_lsq_trust_region`), with `suf = s ∘ (Uᵀf) = Vᵀ ĝ`.
fn solve_trust_region(
    m: usize,
    suf: &DVector<f64>,
    s: &DVector<f64>,
    v: &DMatrix<f64>,
    delta: f64,
    initial_alpha: f64,
) -> (DVector<f64>, f64) {
    let n = s.len();
    let phi = |alpha: f64| -> (f64, f64) {
        let mut pn2 = 0.0;
        let mut dsum = 0.0;
        for k in 0..n {
            let den = s[k] * s[k] + alpha;
            if den > 0.0 {
                pn2 += (suf[k] / den).powi(2);
                dsum += suf[k] * suf[k] / (den * den * den);
            }
        }
        let pn = pn2.sqrt();
        (pn - delta, if pn > 0.0 { -dsum / pn } else { 0.0 })
    };
    let threshold = EPS * m.max(n) as f64 * s[0];
    let full_rank = s[n - 1] > threshold;
    if full_rank {
        let p = -(v * DVector::from_iterator(n, (0..n).map(|k| suf[k] / (s[k] * s[k]))));
        if p.norm() <= delta {
            return (p, 0.0);
        }
    }
    let mut alpha_upper = suf.norm() / delta;
    let mut alpha_lower = if full_rank {
        let (ph, dph) = phi(0.0);
        if dph != 0.0 {
            -ph / dph
        } else {
            0.0
        }
    } else {
        0.0
    };
    let mut alpha = if !full_rank && initial_alpha == 0.0 {
        (0.001 * alpha_upper).max((alpha_lower * alpha_upper).sqrt())
    } else {
        initial_alpha
    };
    for _ in 0..10 {
        if alpha < alpha_lower || alpha > alpha_upper {
            alpha = (0.001 * alpha_upper).max((alpha_lower * alpha_upper).sqrt());
        }
        let (ph, dph) = phi(alpha);
        if ph < 0.0 {
            alpha_upper = alpha;
        }
        if dph == 0.0 {
            break;
        }
        let ratio = ph / dph;
        alpha_lower = alpha_lower.max(alpha - ratio);
        alpha -= (ph + delta) * ratio / delta;
        if ph.abs() < 1e-2 * delta {
            break;
        }
    }
    let mut p = -(v * DVector::from_iterator(
        n,
        (0..n).map(|k| {
            let den = s[k] * s[k] + alpha;
            if den > 0.0 {
                suf[k] / den
            } else {
                0.0
            }
        }),
    ));
    let pn = p.norm();
    if pn > 0.0 {
        p *= delta / pn;
    }
    (p, alpha)
}

/// Choose among the trust-region step, its reflection at the first bound hit,
/// and the scaled gradient step (SciPy `select_step`). Returns the step in
/// original and hat variables and the predicted reduction.
#[allow(clippy::too_many_arguments)]
fn select_step(
    x: &DVector<f64>,
    model: &Model,
    diag_h: &DVector<f64>,
    g_h: &DVector<f64>,
    mut p: DVector<f64>,
    mut p_h: DVector<f64>,
    d: &DVector<f64>,
    delta: f64,
    lb: &DVector<f64>,
    ub: &DVector<f64>,
    theta: f64,
) -> (DVector<f64>, DVector<f64>, f64) {
    let xp = x + &p;
    if (0..x.len()).all(|k| xp[k] >= lb[k] && xp[k] <= ub[k]) {
        let val = evaluate_quadratic(model, d, diag_h, g_h, &p_h);
        return (p, p_h, -val);
    }
    let (p_stride, hits) = step_size_to_bound(x, &p, lb, ub);
    let mut r_h = p_h.clone();
    for (k, &h) in hits.iter().enumerate() {
        if h != 0 {
            r_h[k] = -r_h[k];
        }
    }
    let r = d.component_mul(&r_h);
    p *= p_stride;
    p_h *= p_stride;
    let x_on_bound = x + &p;
    let (_, to_tr) = intersect_trust_region(&p_h, &r_h, delta);
    let (to_bound, _) = step_size_to_bound(&x_on_bound, &r, lb, ub);
    let r_stride = to_bound.min(to_tr);
    let (r_l, r_u) = if r_stride > 0.0 {
        let l = (1.0 - theta) * p_stride / r_stride;
        let u = if r_stride == to_bound {
            theta * to_bound
        } else {
            to_tr
        };
        (l, u)
    } else {
        (0.0, -1.0)
    };
    let mut r_value = f64::INFINITY;
    let mut r_step_h = r_h.clone();
    if r_l <= r_u {
        // Quadratic along p_h + t r_h.
        let dr = d.component_mul(&r_h);
        let dp = d.component_mul(&p_h);
        let a = 0.5 * (model.jnorm2(&dr) + r_h.component_mul(diag_h).dot(&r_h));
        let b = g_h.dot(&r_h) + model.jdot(&dp, &dr) + p_h.component_mul(diag_h).dot(&r_h);
        let c = 0.5 * (model.jnorm2(&dp) + p_h.component_mul(diag_h).dot(&p_h)) + g_h.dot(&p_h);
        let (t, val) = minimize_quadratic_1d(a, b, r_l, r_u, c);
        r_step_h = &p_h + r_h * t;
        r_value = val;
    }
    p *= theta;
    p_h *= theta;
    let p_value = evaluate_quadratic(model, d, diag_h, g_h, &p_h);

    let ag_h = -g_h;
    let ag = d.component_mul(&ag_h);
    let agn = ag_h.norm();
    let to_tr = if agn > 0.0 { delta / agn } else { 0.0 };
    let (to_bound, _) = step_size_to_bound(x, &ag, lb, ub);
    let ag_stride = if to_bound < to_tr {
        theta * to_bound
    } else {
        to_tr
    };
    let dag = d.component_mul(&ag_h);
    let a = 0.5 * (model.jnorm2(&dag) + ag_h.component_mul(diag_h).dot(&ag_h));
    let b = g_h.dot(&ag_h);
    let (t, ag_value) = minimize_quadratic_1d(a, b, 0.0, ag_stride, 0.0);
    let ag_step_h = &ag_h * t;

    if p_value < r_value && p_value < ag_value {
        (p, p_h, -p_value)
    } else if r_value < p_value && r_value < ag_value {
        (d.component_mul(&r_step_h), r_step_h, -r_value)
    } else {
        (d.component_mul(&ag_step_h), ag_step_h, -ag_value)
    }
}

fn update_radius(
    delta: f64,
    actual: f64,
    predicted: f64,
    step_norm: f64,
    bound_hit: bool,
) -> (f64, f64) {
    let ratio = if predicted > 0.0 {
        actual / predicted
    } else if predicted == actual && actual == 0.0 {
        1.0
    } else {
        0.0
    };
    let delta = if ratio < 0.25 {
        0.25 * step_norm
    } else if ratio > 0.75 && bound_hit {
        2.0 * delta
    } else {
        delta
    };
    (delta, ratio)
}

fn check_termination(
    d_cost: f64,
    cost: f64,
    dx_norm: f64,
    x_norm: f64,
    ratio: f64,
    ftol: f64,
    xtol: f64,
) -> Option<TerminationReason> {
    let f_ok = d_cost < ftol * cost && ratio > 0.25;
    let x_ok = dx_norm < xtol * (xtol + x_norm);
    match (f_ok, x_ok) {
        (true, true) => Some(TerminationReason::CostAndStepTolerance),
        (true, false) => Some(TerminationReason::CostTolerance),
        (false, true) => Some(TerminationReason::StepTolerance),
        _ => None,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn next_toward_moves_one_ulp() {
        assert!(next_toward(1.0, 2.0) > 1.0);
        assert!(next_toward(1.0, 0.0) < 1.0);
        assert!(next_toward(0.0, 1.0) > 0.0);
        assert!(next_toward(-1.0, 0.0) > -1.0);
    }

    #[test]
    fn huber_is_continuous_at_one() {
        let a = Loss::Huber.rho(1.0 - 1e-12);
        let b = Loss::Huber.rho(1.0 + 1e-12);
        assert!((a.0 - b.0).abs() < 1e-9 && (a.1 - b.1).abs() < 1e-6);
    }
}
