//! When a fit may stop before its tolerances: once the Gauss–Newton estimate
//! of the distance to its minimum is small in standard errors (MINUIT's EDM
//! test), for all parameters together and, tighter, for those of interest.

use nalgebra::{DMatrix, DVector};

use crate::step::Model;

/// A stopping test in standard errors ([`crate::TrustRegionReflective::precision`]).
///
/// At an iterate x with gradient g = Jᵀf and Gram matrix JᵀJ, the
/// Gauss–Newton step δ = −(JᵀJ)⁻¹g estimates how far the minimum is, and
/// σ²(JᵀJ)⁻¹ is the covariance the standard errors come from. The test is
/// met when
/// - all parameters together are within [`all`](Self::all) standard errors:
///   ½ δᵀJᵀJ δ = ½ gᵀ(JᵀJ)⁻¹g < ½ ε² σ² (MINUIT's estimated distance to the
///   minimum, EDM), and
/// - each parameter k of [`each`](Self::each) is within its own ε_k of its
///   standard error: |δ_k| < ε_k σ √((JᵀJ)⁻¹)_kk.
///
/// The second lets a fit whose parameter of interest is well determined stop
/// while poorly determined nuisance parameters still creep along a valley
/// of the cost: they move by less than `all` standard errors, it by less
/// than its ε_k.
///
/// A parameter whose step would cross one of its bounds is held when that
/// bound lies within its tolerance of it (ε_k, else `all`, standard
/// errors; never for an infinite one, which would hold it from any
/// distance), however far the step would overshoot: the fit ends within that
/// tolerance of the bound (its x is not moved onto it), the report marks
/// that bound active ([`crate::Report::active_mask`]), and the test is
/// that of the other parameters, their step recomputed with it fixed where
/// it is. A step across a bound farther away than that is not met. The
/// test is an estimate: where the Gauss–Newton steps fall short of the
/// minimum, so does it.
#[derive(Debug, Clone, PartialEq)]
pub struct Precision {
    /// ε for all parameters together (the EDM test, EDM < ½ ε² σ² in cost
    /// units: Δχ² < ε²), ≥ 0; ∞ leaves the test to [`each`](Self::each).
    pub all: f64,
    /// Parameters of interest, each with its own ε ≥ 0: `(index, ε)` (an
    /// index past the problem's parameters matches none and is ignored).
    pub each: Vec<(usize, f64)>,
    /// The noise variance σ² of the standard errors.
    pub variance: NoiseVariance,
}

/// Where a [`Precision`] test takes the residuals' noise variance from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NoiseVariance {
    /// s² = 2·cost/(m − n), that of the report's covariance.
    #[default]
    Residual,
    /// [`second_difference_variance`] of the residuals in their order: for
    /// residuals in time order about a smooth model it is the
    /// sample-to-sample noise even where the model misses the data by a
    /// smooth misfit, which s² counts as noise.
    SecondDifferences,
}

impl Precision {
    /// All parameters together within `eps` standard errors, σ² = s².
    pub fn within(eps: f64) -> Self {
        Self {
            all: eps,
            each: Vec::new(),
            variance: NoiseVariance::Residual,
        }
    }

    /// Whether the minimum is estimated nearer than this from `x`, where
    /// the Gauss–Newton model is `model`, the cost `cost` and the residuals
    /// `f`, in the box `[lb, ub]`: `Some` with the parameters held at a
    /// bound (index, −1 lower or +1 upper), or `None`, also when m ≤ n, the
    /// variance is not positive and finite, or a Gram matrix does not
    /// factor.
    pub(crate) fn reached(
        &self,
        model: &Model,
        cost: f64,
        f: &DVector<f64>,
        x: &DVector<f64>,
        (lb, ub): (&DVector<f64>, &DVector<f64>),
    ) -> Option<Vec<(usize, i8)>> {
        let Model { gram, grad } = model;
        let n = grad.len();
        let m = f.len();
        if m <= n {
            return None;
        }
        let var = match self.variance {
            NoiseVariance::Residual => 2.0 * cost / (m - n) as f64,
            NoiseVariance::SecondDifferences => second_difference_variance(f.as_slice()),
        };
        if !(var > 0.0 && var.is_finite()) {
            return None;
        }
        let eps_of = |k: usize| {
            self.each
                .iter()
                .find(|&&(i, _)| i == k)
                .map_or(self.all, |&(_, e)| e)
        };
        let mut free: Vec<usize> = (0..n).collect();
        let mut held = Vec::new();
        // Each round holds at least one more parameter, or ends.
        loop {
            if free.is_empty() {
                return Some(held);
            }
            // The first round holds nothing: one copy of the Gram matrix
            // instead of two selections (0.4 % of a Hall calibration).
            let g = if held.is_empty() {
                gram.clone()
            } else {
                gram.select_rows(&free).select_columns(&free)
            };
            let cholesky = g.cholesky()?;
            let grad_free = DVector::from_iterator(free.len(), free.iter().map(|&k| grad[k]));
            let step = -cholesky.solve(&grad_free);
            let before = held.len();
            for (q, &k) in free.iter().enumerate() {
                let to = x[k] + step[q];
                let (bound, side) = if to > ub[k] {
                    (ub[k], 1)
                } else if to < lb[k] {
                    (lb[k], -1)
                } else {
                    continue;
                };
                let std_err = (var * inverse_diagonal(cholesky.l_dirty(), q)).sqrt();
                let eps = eps_of(k);
                // A NaN ε or standard error compares false: nothing is held.
                // Nor is a parameter of infinite ε (one that `all` = ∞
                // leaves out of the test): its step across a bound fails
                // the test, and the solver's steps move it first.
                let within = eps.is_finite() && (bound - x[k]).abs() <= eps * std_err;
                if !within {
                    return None;
                }
                held.push((k, side));
            }
            if held.len() == before {
                let edm = -0.5 * grad_free.dot(&step);
                let each_within = free.iter().enumerate().all(|(q, &k)| {
                    let e = eps_of(k);
                    // An infinite ε admits any finite step: no need of
                    // its standard error.
                    let bound = if e.is_infinite() {
                        f64::INFINITY
                    } else {
                        e * e * var * inverse_diagonal(cholesky.l_dirty(), q)
                    };
                    step[q] * step[q] < bound
                });
                return (edm < 0.5 * self.all * self.all * var && each_within).then_some(held);
            }
            free.retain(|k| held.iter().all(|&(h, _)| h != *k));
        }
    }
}

/// (G⁻¹)_qq for G = LLᵀ, `l` holding L in its lower triangle (what is
/// above it is not read): ‖L⁻¹e_q‖², one forward substitution from row q
/// (the rows above it are zero), a fraction of the whole inverse where
/// only a few standard errors are wanted.
fn inverse_diagonal(l: &DMatrix<f64>, q: usize) -> f64 {
    let n = l.nrows();
    let mut y = vec![0.0; n];
    let mut sum = 0.0;
    for i in q..n {
        let mut s = if i == q { 1.0 } else { 0.0 };
        for j in q..i {
            s -= l[(i, j)] * y[j];
        }
        y[i] = s / l[(i, i)];
        sum += y[i] * y[i];
    }
    sum
}

/// The noise variance seen in second differences of `r` in its order,
/// Σ(r_{i+1} − 2r_i + r_{i−1})² / (6(m − 2)): each second difference of
/// independent noise of variance σ² has variance 6σ², and a linear trend
/// in `r` cancels. NaN for fewer than 3 values.
pub fn second_difference_variance(r: &[f64]) -> f64 {
    if r.len() < 3 {
        return f64::NAN;
    }
    r.windows(3)
        .map(|w| (w[2] - 2.0 * w[1] + w[0]).powi(2))
        .sum::<f64>()
        / (6.0 * (r.len() - 2) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Second differences cancel a linear trend exactly in exact
    /// arithmetic, and to rounding here.
    #[test]
    fn second_difference_variance_ignores_a_linear_trend() {
        let noise = [0.3, -1.2, 0.7, 0.1, -0.4, 0.9, -0.6];
        let trended: Vec<f64> = noise
            .iter()
            .enumerate()
            .map(|(i, e)| e + 2.0 - 0.25 * i as f64)
            .collect();
        let a = second_difference_variance(&noise);
        let b = second_difference_variance(&trended);
        assert!((a - b).abs() < 1e-14 * a, "{a} vs {b}");
        assert!(second_difference_variance(&[1.0, 2.0]).is_nan());
    }

    /// The diagonal from forward substitutions is the inverse's, on a
    /// Gram matrix of a 7 × 5 matrix with mixed scales.
    #[test]
    fn inverse_diagonal_is_that_of_the_inverse() {
        let j = DMatrix::from_fn(7, 5, |i, k| {
            ((i * 5 + k) as f64 * 0.7).sin() * 10f64.powi(k as i32 - 2)
                + if i == k { 1.0 } else { 0.0 }
        });
        let gram = j.transpose() * &j;
        let cholesky = gram.clone().cholesky().expect("positive definite");
        let inverse = cholesky.inverse();
        for q in 0..5 {
            let d = inverse_diagonal(cholesky.l_dirty(), q);
            assert!(
                (d - inverse[(q, q)]).abs() < 1e-12 * inverse[(q, q)],
                "{q}: {d} vs {}",
                inverse[(q, q)]
            );
        }
    }

    /// One parameter with Gram matrix 4 and σ² = 1: standard error 0.5.
    /// A gradient of −0.16 makes the Gauss–Newton step 0.04, 0.08 of it.
    #[test]
    fn a_step_shorter_than_eps_standard_errors_is_within_precision() {
        let model = Model {
            gram: nalgebra::DMatrix::from_element(1, 1, 4.0),
            grad: DVector::from_element(1, -0.16),
        };
        // σ² = 2·cost/(m − n) = 1 with m = 5.
        let f = DVector::from_element(5, 1.0);
        let cost = 2.0;
        let x = DVector::from_element(1, 0.0);
        let lb = DVector::from_element(1, f64::NEG_INFINITY);
        let ub = DVector::from_element(1, f64::INFINITY);
        let reached = |eps, ub: &DVector<f64>| {
            Precision::within(eps).reached(&model, cost, &f, &x, (&lb, ub))
        };
        assert_eq!(reached(0.1, &ub), Some(vec![]));
        assert_eq!(reached(0.05, &ub), None);
        // The same step held back by a bound 0.01 away (0.02 standard
        // errors): the fit ends there, on its upper bound, within 0.05 but
        // not within 0.01.
        let near = DVector::from_element(1, 0.01);
        assert_eq!(reached(0.05, &near), Some(vec![(0, 1)]));
        assert_eq!(reached(0.01, &near), None);
        // A NaN ε is never met, with or without a bound.
        assert_eq!(reached(f64::NAN, &ub), None);
        assert_eq!(reached(f64::NAN, &near), None);
        // An infinite ε is met by any step that stays inside the bounds,
        // and holds no parameter on a bound, however near.
        assert_eq!(reached(f64::INFINITY, &ub), Some(vec![]));
        assert_eq!(reached(f64::INFINITY, &near), None);
    }

    /// `each`: a parameter of interest tighter than the rest. Two
    /// uncorrelated parameters with standard errors 0.5 and steps 0.04
    /// (0.08 of it) and 0.2 (0.4 of it): within `all` = 1 with the first
    /// within 0.1, not within 0.05; the second's 0.4 fails `all` = 0.3.
    #[test]
    fn each_tightens_the_test_for_its_parameters_alone() {
        let model = Model {
            gram: nalgebra::DMatrix::from_diagonal_element(2, 2, 4.0),
            grad: DVector::from_vec(vec![-0.16, -0.8]),
        };
        let f = DVector::from_element(6, 1.0);
        let cost = 2.0;
        let x = DVector::zeros(2);
        let lb = DVector::from_element(2, f64::NEG_INFINITY);
        let ub = DVector::from_element(2, f64::INFINITY);
        let reached = |all, first| {
            Precision {
                all,
                each: vec![(0, first)],
                variance: NoiseVariance::Residual,
            }
            .reached(&model, cost, &f, &x, (&lb, &ub))
            .is_some()
        };
        assert!(reached(1.0, 0.1));
        assert!(!reached(1.0, 0.05));
        assert!(!reached(0.3, 0.1));
    }
}
