//! One trust-region step: the Gauss–Newton model, the subproblem on its
//! SVD, the choice among reflected and gradient steps, and the radius update.

use nalgebra::{DMatrix, DVector};

use crate::bounds::step_size_to_bound;
use crate::EPS;

/// The Gauss–Newton model at the current iterate, reduced to n × n.
pub(crate) struct Model {
    /// JᵀJ of the (loss-scaled) Jacobian.
    pub(crate) gram: DMatrix<f64>,
    /// Jᵀf, the gradient of the cost.
    pub(crate) grad: DVector<f64>,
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

/// The model in the "hat" variables of one iteration: x = x_k + d ∘ x̂,
/// with the Coleman–Li diagonal term and the scaled gradient.
#[derive(Clone, Copy)]
pub(crate) struct HatModel<'a> {
    /// The Gauss–Newton model in the original variables.
    pub(crate) model: &'a Model,
    /// The scaling d.
    pub(crate) d: &'a DVector<f64>,
    /// The diagonal term (gradient × derivative of the scaling).
    pub(crate) diag_h: &'a DVector<f64>,
    /// The gradient in hat variables, d ∘ g.
    pub(crate) g_h: &'a DVector<f64>,
}

impl HatModel<'_> {
    /// ½ ‖J_h s‖² + ½ sᵀ diag s + g_hᵀ s for a hat-space step (J_h = J D).
    fn quadratic(&self, s_h: &DVector<f64>) -> f64 {
        let s = self.d.component_mul(s_h);
        let q = self.model.jnorm2(&s) + s_h.component_mul(self.diag_h).dot(s_h);
        0.5 * q + s_h.dot(self.g_h)
    }
}

/// Where a step starts and what confines it: the iterate, its bounds and
/// the trust-region radius (hat variables).
#[derive(Clone, Copy)]
pub(crate) struct Region<'a> {
    /// The iterate.
    pub(crate) x: &'a DVector<f64>,
    /// Lower bounds.
    pub(crate) lb: &'a DVector<f64>,
    /// Upper bounds.
    pub(crate) ub: &'a DVector<f64>,
    /// Trust-region radius Δ.
    pub(crate) delta: f64,
}

/// Trust-region subproblem by Moré's method on the SVD (SciPy
/// `solve_lsq_trust_region`), with `suf = s ∘ (Uᵀf) = Vᵀ ĝ`.
pub(crate) fn solve_trust_region(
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
/// original and hat variables and the predicted reduction. `p` and `p_h`
/// are the trust-region step in original and hat variables; steps stop
/// short of a bound by the factor `theta`.
pub(crate) fn select_step(
    region: &Region<'_>,
    hat: &HatModel<'_>,
    mut p: DVector<f64>,
    mut p_h: DVector<f64>,
    theta: f64,
) -> (DVector<f64>, DVector<f64>, f64) {
    let Region { x, lb, ub, delta } = *region;
    let HatModel {
        model,
        d,
        diag_h,
        g_h,
    } = *hat;
    let xp = x + &p;
    if (0..x.len()).all(|k| xp[k] >= lb[k] && xp[k] <= ub[k]) {
        let val = hat.quadratic(&p_h);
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
    let p_value = hat.quadratic(&p_h);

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

pub(crate) fn update_radius(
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
