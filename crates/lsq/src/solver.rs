//! The trust-region reflective solver: options and the outer iteration.

use nalgebra::{DMatrix, DVector};

use crate::bounds::{cl_scaling_vector, make_strictly_feasible};
use crate::precision::Precision;
use crate::report::covariance;
use crate::step::{select_step, update_radius, HatModel, Model, Region, Subproblem};
use crate::termination::check_termination;
use crate::{Loss, LsqError, Problem, Report, TerminationReason, EPS};

/// How parameters are scaled inside the trust region.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum XScale {
    /// Inverse Jacobian column norms, updated as the fit proceeds (SciPy `x_scale='jac'`).
    #[default]
    Jacobian,
    /// A fixed characteristic scale per parameter.
    Fixed(Vec<f64>),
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
    /// Stop once the Gauss–Newton estimate of the distance to the minimum
    /// is below so many standard errors (`None`, the default: only `ftol`,
    /// `xtol` and `gtol`, as SciPy). [`Precision::within`]`(ε)` is MINUIT's
    /// EDM test, ½ gᵀ(JᵀJ)⁻¹g < ½ ε² s² with s² = 2·cost/(m − n), the
    /// covariance the report gives; [`Precision`] also sets a tighter ε
    /// for parameters of interest and where σ² comes from.
    ///
    /// Within ε no parameter is estimated to move by more than ε of its
    /// standard error, so a fit whose cost falls ever more slowly along a
    /// poorly determined direction ends there instead of when the cost
    /// stops changing in its tenth digit. Checked before each step but the
    /// first (at the start the model has not been tried by a step), after
    /// `gtol`; a fit that `ftol`, `xtol` or `gtol` ends keeps that reason.
    /// Written with the linear loss in mind (with a robust loss the Gram
    /// matrix and cost are the loss-scaled ones, while `SecondDifferences`
    /// takes the raw residuals); it never applies when JᵀJ does not factor,
    /// m ≤ n, or σ² is not positive and finite.
    pub precision: Option<Precision>,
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
            precision: None,
        }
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
        let ranges: Vec<(usize, usize)> = (0..n).map(|k| nonzero_range(col(k))).collect();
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
        if !all_finite(f.as_slice()) || !all_finite(jac.as_slice()) {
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
        // Parameters the precision test ended on a bound (index, side).
        let mut held_at_bound = Vec::new();
        let mut termination = None;
        let mut iterations = 0;
        let mut f_new = DVector::zeros(m);
        let mut optimality;
        loop {
            let (mut v, dv) = cl_scaling_vector(&x, &model.grad, &lb, &ub);
            optimality = model.grad.component_mul(&v).amax();
            if optimality < self.gtol {
                termination = Some(TerminationReason::GradientTolerance);
            } else if termination.is_none() && iterations > 0 {
                // Not at the start: there the Gauss–Newton model has not
                // yet been tried by a step, and a start can sit where it
                // is far from the cost (an S-9 start with a boundary 5.5
                // standard errors from the minimum and the estimate under
                // 1).
                if let Some(held) = self
                    .precision
                    .as_ref()
                    .and_then(|p| p.reached(&model, cost, &f, &x, (&lb, &ub)))
                {
                    termination = Some(TerminationReason::Precision);
                    held_at_bound = held;
                }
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
            // The subproblem on J_h = J D augmented by diag(√diag_h), from
            // its Gram matrix.
            let mut aug = model.gram.clone();
            for r in 0..n {
                for c in 0..n {
                    aug[(r, c)] *= d[r] * d[c];
                }
                aug[(r, r)] += diag_h[r];
            }
            let mut subproblem = Subproblem::new(m, aug, &g_h);
            let theta = (1.0 - optimality).max(0.995);

            let mut actual_reduction = -1.0;
            let mut x_new = x.clone();
            let mut cost_new = cost;
            while actual_reduction <= 0.0 && nfev < max_nfev {
                let (p_h, a) = subproblem.solve(delta, alpha);
                alpha = a;
                let p = d.component_mul(&p_h);
                let region = Region {
                    x: &x,
                    lb: &lb,
                    ub: &ub,
                    delta,
                };
                let hat = HatModel {
                    model: &model,
                    d: &d,
                    diag_h: &diag_h,
                    g_h: &g_h,
                };
                let (step, step_h, predicted) = select_step(&region, &hat, p, p_h, theta);
                x_new = make_strictly_feasible(&(&x + &step), &lb, &ub, 0.0);
                problem.residuals(&x_new, &mut f_new);
                nfev += 1;
                let step_h_norm = step_h.norm();
                if !all_finite(f_new.as_slice()) {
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
                if let Some(&(_, side)) = held_at_bound.iter().find(|&&(h, _)| h == k) {
                    side
                } else if lb[k].is_finite() && x[k] - lb[k] <= tol {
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

/// The rows [a, b) from a column's first to its last non-zero element
/// ((0, 0) when all are zero; NaN counts as non-zero, −0 as zero). Eight
/// elements are tested at a time without an early exit inside the block,
/// which the compiler vectorises: a scan element by element cost about 3 %
/// of a fit on long, banded columns.
fn nonzero_range(c: &[f64]) -> (usize, usize) {
    const BLOCK: usize = 8;
    let any_nonzero = |block: &[f64]| block.iter().fold(false, |acc, &v| acc | (v != 0.0));
    let first_block = c.chunks(BLOCK).position(any_nonzero);
    let Some(fb) = first_block else {
        return (0, 0);
    };
    let start = fb * BLOCK;
    let first = start
        + c[start..]
            .iter()
            .position(|&v| v != 0.0)
            .expect("the block has a non-zero element");
    // The last block may be short: blocks from the end, aligned to it.
    let last_block = c
        .rchunks(BLOCK)
        .position(any_nonzero)
        .expect("one was found");
    let end = c.len() - last_block * BLOCK;
    let last = c[..end]
        .iter()
        .rposition(|&v| v != 0.0)
        .expect("the block has a non-zero element");
    (first, last + 1)
}

/// Whether every element is finite, tested a block at a time without an
/// early exit inside it (vectorised; nalgebra's element iterator over a
/// Jacobian cost about 15 instructions an element).
fn all_finite(x: &[f64]) -> bool {
    x.chunks(8)
        .all(|block| block.iter().fold(true, |acc, v| acc & v.is_finite()))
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

#[cfg(test)]
mod tests {
    use super::{all_finite, nonzero_range};

    /// One NaN or infinity anywhere (in a block or its short tail) makes a
    /// vector non-finite.
    #[test]
    fn all_finite_finds_any_nan_or_infinity() {
        for len in [0, 1, 7, 8, 9, 17, 64] {
            let x = vec![1.5; len];
            assert!(all_finite(&x), "{len}");
            for k in 0..len {
                for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                    let mut y = x.clone();
                    y[k] = bad;
                    assert!(!all_finite(&y), "{len} {k} {bad}");
                }
            }
        }
    }

    /// The blocked search finds what an element-by-element search finds:
    /// columns of every length around the block size, non-zero runs at the
    /// start, the end, inside and nowhere, NaN and −0 entries.
    #[test]
    fn nonzero_range_is_the_first_and_last_non_zero() {
        let reference = |c: &[f64]| match c.iter().position(|&v| v != 0.0) {
            Some(a) => (
                a,
                c.len() - c.iter().rev().position(|&v| v != 0.0).unwrap_or(0),
            ),
            None => (0, 0),
        };
        for len in 0..40 {
            for a in 0..=len {
                for b in a..=len {
                    let mut c = vec![0.0; len];
                    for v in &mut c[a..b] {
                        *v = 1.5;
                    }
                    if b > a + 2 {
                        // Zeros inside the run do not end it.
                        c[a + 1] = 0.0;
                    }
                    assert_eq!(nonzero_range(&c), reference(&c), "{c:?}");
                }
            }
        }
        let special = [
            vec![-0.0; 19],
            vec![0.0, 0.0, f64::NAN, 0.0],
            vec![-0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 2.0, -0.0],
        ];
        for c in special {
            assert_eq!(nonzero_range(&c), reference(&c), "{c:?}");
        }
    }
}
