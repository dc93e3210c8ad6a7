//! Box-bound geometry: Coleman–Li scaling, strictly feasible points and
//! the distance to the nearest bound along a step.

use nalgebra::DVector;

/// Coleman–Li scaling vector v and its derivative sign dv.
pub(crate) fn cl_scaling_vector(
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
pub(crate) fn make_strictly_feasible(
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
pub(crate) fn step_size_to_bound(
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
}
