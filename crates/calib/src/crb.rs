//! The Cramér–Rao bound of a pass's extremum, for judging efficiency.

use ctcr_sensors::PassModel;
use nalgebra::DMatrix;

/// Lower bound on the standard deviation of α0 (rad) for samples at `alpha`
/// (rad) with white noise `sigma`, the model at parameters `p`, and the
/// parameters listed in `nuisance` (indices) estimated jointly with α0.
pub fn alpha0_bound(
    model: &dyn PassModel,
    p: &[f64],
    alpha: &[f64],
    sigma: f64,
    nuisance: &[usize],
) -> f64 {
    let cols: Vec<usize> = std::iter::once(0).chain(nuisance.iter().copied()).collect();
    let k = cols.len();
    let mut fisher = DMatrix::<f64>::zeros(k, k);
    let mut g = vec![0.0; model.num_params()];
    for &a in alpha {
        model.eval(a, p, &mut g);
        for i in 0..k {
            for j in 0..k {
                fisher[(i, j)] += g[cols[i]] * g[cols[j]];
            }
        }
    }
    fisher /= sigma * sigma;
    match fisher.try_inverse() {
        Some(inv) => inv[(0, 0)].max(0.0).sqrt(),
        None => f64::INFINITY,
    }
}
