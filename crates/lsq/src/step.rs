//! One trust-region step: the Gauss–Newton model, the subproblem (by
//! Cholesky factorisations, or on the SVD), the choice among reflected and
//! gradient steps, and the radius update.

use nalgebra::{DMatrix, DVector, SymmetricEigen};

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

/// The trust-region subproblem of one iteration in hat variables,
/// min ½ pᵀA p + gᵀp subject to ‖p‖ ≤ Δ with A = J_hᵀJ_h + diag_h, solved
/// by Moré's method (SciPy `solve_lsq_trust_region`): the Gauss–Newton
/// step when it lies inside the region, else the α ≥ 0 with ‖(A + αI)⁻¹g‖
/// = Δ found by Newton's method on 1/‖p(α)‖.
///
/// SciPy works on the SVD of J_h, which gives p(α) for every α from one
/// decomposition. A numerically positive definite A (every iteration of a
/// well-posed fit) is instead factored by Cholesky once per α tried: the
/// same steps in exact arithmetic, for a fraction of the cost of an
/// eigendecomposition (about four factorisations per step of S-9's
/// 15 × 15 problem, each about a fifteenth of nalgebra's
/// eigendecomposition). A rank-deficient or nearly singular A takes SciPy's
/// path on the eigendecomposition, which also handles the zero singular
/// values.
pub(crate) enum Subproblem {
    /// A = LLᵀ; A, g and the Gauss–Newton step kept for the α iteration.
    Cholesky(CholeskySubproblem),
    /// The eigendecomposition of A: the singular values `s` (descending)
    /// of the augmented J_h (J_h over diag(√diag_h)), its right singular
    /// vectors `v`, and `suf = Vᵀg`.
    Svd {
        /// Rows of the Jacobian (for SciPy's rank threshold).
        m: usize,
        /// Vᵀ g.
        suf: DVector<f64>,
        /// Singular values, descending.
        s: DVector<f64>,
        /// Right singular vectors, in the order of `s`.
        v: DMatrix<f64>,
    },
}

/// The Cholesky form of [`Subproblem`].
pub(crate) struct CholeskySubproblem {
    n: usize,
    /// Rows of the Jacobian (for the SVD form, should it be needed).
    m: usize,
    /// A (symmetric, so its column-major storage reads as row-major too).
    a: DMatrix<f64>,
    /// The gradient g in hat variables.
    g: DVector<f64>,
    /// The Gauss–Newton step −A⁻¹g.
    newton: Vec<f64>,
    /// (‖p(0)‖ − Δ)'s two ingredients at α = 0: ‖p‖ and pᵀA⁻¹p.
    newton_norm: f64,
    newton_dsum: f64,
    /// Scratch: the factor L (row-major, lower triangle) and two vectors.
    l: Vec<f64>,
    y: Vec<f64>,
    p: Vec<f64>,
}

/// Smallest Cholesky pivot, relative to A's largest diagonal element, for
/// which A is treated as positive definite: far above rounding, far below
/// what a well-posed fit shows (its scaled Gram matrix has pivots of order
/// one). Below it the eigendecomposition decides the rank, as in SciPy.
const MIN_RELATIVE_PIVOT: f64 = 1e-12;

/// a · b for the few elements of a row of L: one accumulator, inlined.
#[inline(always)]
fn short_dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

impl CholeskySubproblem {
    /// Factors A + shift·I into `self.l` (row-major, lower triangle), row
    /// by row; false when a pivot is not above `min_pivot`. (A
    /// right-looking, column-wise form with axpy updates costs more here:
    /// its vectors are too short.)
    fn factor(&mut self, shift: f64, min_pivot: f64) -> bool {
        let n = self.n;
        for i in 0..n {
            let (done, rest) = self.l.split_at_mut(i * n);
            let row = &mut rest[..n];
            let a = &self.a.as_slice()[i * n..(i + 1) * n];
            for k in 0..i {
                let lk = &done[k * n..k * n + k + 1];
                row[k] = (a[k] - short_dot(&row[..k], &lk[..k])) / lk[k];
            }
            let d = a[i] + shift - short_dot(&row[..i], &row[..i]);
            if d.is_nan() || d <= min_pivot {
                return false;
            }
            row[i] = d.sqrt();
        }
        true
    }

    /// Solves L y = `self.y` in place.
    fn forward(&mut self) {
        let n = self.n;
        for i in 0..n {
            let row = &self.l[i * n..i * n + i + 1];
            self.y[i] = (self.y[i] - short_dot(&row[..i], &self.y[..i])) / row[i];
        }
    }

    /// With the factor of A + αI in `self.l`: p = −(A + αI)⁻¹g into
    /// `self.p`; returns (‖p‖, pᵀ(A + αI)⁻¹p).
    fn step(&mut self) -> (f64, f64) {
        let n = self.n;
        for (y, g) in self.y.iter_mut().zip(&self.g) {
            *y = -g;
        }
        self.forward();
        // Lᵀ p = y, a row of L at a time.
        self.p.copy_from_slice(&self.y);
        for i in (0..n).rev() {
            let row = &self.l[i * n..i * n + i + 1];
            self.p[i] /= row[i];
            let pi = self.p[i];
            for (pk, lk) in self.p[..i].iter_mut().zip(&row[..i]) {
                *pk -= lk * pi;
            }
        }
        self.y.copy_from_slice(&self.p);
        self.forward();
        (
            short_dot(&self.p, &self.p).sqrt(),
            short_dot(&self.y, &self.y),
        )
    }

    /// [`Subproblem::solve`] by factorisations of A + αI; `None` when one
    /// of them fails.
    fn solve(&mut self, delta: f64, initial_alpha: f64) -> Option<(DVector<f64>, f64)> {
        if self.newton_norm <= delta {
            return Some((DVector::from_column_slice(&self.newton), 0.0));
        }
        let g_norm = self.g.iter().map(|x| x * x).sum::<f64>().sqrt();
        let phi0 = phi_of(self.newton_norm, self.newton_dsum, delta);
        let mut failed = false;
        let mut phi = |alpha: f64| -> (f64, f64) {
            if !self.factor(alpha, 0.0) {
                failed = true;
                // (0, 0) ends the iteration; the step is not used.
                return (0.0, 0.0);
            }
            let (pn, dsum) = self.step();
            phi_of(pn, dsum, delta)
        };
        let alpha = more_alpha(&mut phi, Some(phi0), g_norm, delta, initial_alpha);
        if failed || !self.factor(alpha, 0.0) {
            return None;
        }
        self.step();
        Some((to_radius(DVector::from_column_slice(&self.p), delta), alpha))
    }
}

impl Subproblem {
    /// The subproblem for A (n × n, symmetric) and g; `m` is the number of
    /// residuals.
    pub(crate) fn new(m: usize, a: DMatrix<f64>, g: &DVector<f64>) -> Self {
        let n = g.len();
        let max_diag = (0..n).map(|k| a[(k, k)]).fold(0.0, f64::max);
        let mut c = CholeskySubproblem {
            n,
            m,
            a,
            g: g.clone(),
            newton: vec![0.0; n],
            newton_norm: 0.0,
            newton_dsum: 0.0,
            l: vec![0.0; n * n],
            y: vec![0.0; n],
            p: vec![0.0; n],
        };
        if max_diag > 0.0 && c.factor(0.0, MIN_RELATIVE_PIVOT * max_diag) {
            (c.newton_norm, c.newton_dsum) = c.step();
            c.newton.copy_from_slice(&c.p);
            return Subproblem::Cholesky(c);
        }
        Self::svd(m, c.a, g)
    }

    /// The SVD form, whatever A's rank.
    fn svd(m: usize, a: DMatrix<f64>, g: &DVector<f64>) -> Self {
        let n = g.len();
        let eig = SymmetricEigen::new(a);
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let s =
            DVector::from_iterator(n, order.iter().map(|&k| eig.eigenvalues[k].max(0.0).sqrt()));
        let v = DMatrix::from_fn(n, n, |r, c| eig.eigenvectors[(r, order[c])]);
        let suf = v.tr_mul(g);
        Subproblem::Svd { m, suf, s, v }
    }

    /// Whether the Cholesky form is used (A numerically positive definite).
    #[cfg(test)]
    pub(crate) fn is_cholesky(&self) -> bool {
        matches!(self, Subproblem::Cholesky(_))
    }

    /// The step for radius `delta`, starting the α iteration at
    /// `initial_alpha` (the previous iteration's α, rescaled); returns the
    /// step and its α.
    pub(crate) fn solve(&mut self, delta: f64, initial_alpha: f64) -> (DVector<f64>, f64) {
        if let Subproblem::Cholesky(c) = self {
            if let Some(step) = c.solve(delta, initial_alpha) {
                return step;
            }
            // A + αI did not factor (an α the last Newton update left below
            // zero): the SVD form, which takes every α, from here on.
            let a = std::mem::replace(&mut c.a, DMatrix::zeros(0, 0));
            let (m, g) = (c.m, std::mem::replace(&mut c.g, DVector::zeros(0)));
            *self = Self::svd(m, a, &g);
        }
        match self {
            Subproblem::Svd { m, suf, s, v } => {
                svd_trust_region(*m, suf, s, v, delta, initial_alpha)
            }
            Subproblem::Cholesky(_) => unreachable!("replaced by the SVD form above"),
        }
    }
}

/// Moré's iteration for α (SciPy `solve_lsq_trust_region`): `phi(α)` is
/// (‖p(α)‖ − Δ, its derivative); `phi0` that pair at α = 0 when A is of
/// full rank (`None` otherwise); `g_norm` = ‖g‖.
fn more_alpha(
    phi: &mut impl FnMut(f64) -> (f64, f64),
    phi0: Option<(f64, f64)>,
    g_norm: f64,
    delta: f64,
    initial_alpha: f64,
) -> f64 {
    let mut alpha_upper = g_norm / delta;
    let mut alpha_lower = match phi0 {
        Some((ph, dph)) if dph != 0.0 => -ph / dph,
        _ => 0.0,
    };
    let mut alpha = if phi0.is_none() && initial_alpha == 0.0 {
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
    alpha
}

/// [`Subproblem::solve`] on the SVD, SciPy's way, with `suf = Vᵀĝ`.
fn svd_trust_region(
    m: usize,
    suf: &DVector<f64>,
    s: &DVector<f64>,
    v: &DMatrix<f64>,
    delta: f64,
    initial_alpha: f64,
) -> (DVector<f64>, f64) {
    let n = s.len();
    let mut phi = |alpha: f64| -> (f64, f64) {
        let mut pn2 = 0.0;
        let mut dsum = 0.0;
        for k in 0..n {
            let den = s[k] * s[k] + alpha;
            if den > 0.0 {
                pn2 += (suf[k] / den).powi(2);
                dsum += suf[k] * suf[k] / (den * den * den);
            }
        }
        phi_of(pn2.sqrt(), dsum, delta)
    };
    let threshold = EPS * m.max(n) as f64 * s[0];
    let full_rank = s[n - 1] > threshold;
    if full_rank {
        let p = -(v * DVector::from_iterator(n, (0..n).map(|k| suf[k] / (s[k] * s[k]))));
        if p.norm() <= delta {
            return (p, 0.0);
        }
    }
    let phi0 = full_rank.then(|| phi(0.0));
    let alpha = more_alpha(&mut phi, phi0, suf.norm(), delta, initial_alpha);
    let p = -(v * DVector::from_iterator(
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
    (to_radius(p, delta), alpha)
}

/// (‖p‖ − Δ, its derivative in α) from ‖p‖ and pᵀ(A + αI)⁻¹p: Moré's
/// function, for either form of the subproblem.
fn phi_of(p_norm: f64, dsum: f64, delta: f64) -> (f64, f64) {
    (
        p_norm - delta,
        if p_norm > 0.0 { -dsum / p_norm } else { 0.0 },
    )
}

/// `p` scaled to length `delta` (unchanged when zero).
fn to_radius(mut p: DVector<f64>, delta: f64) -> DVector<f64> {
    let pn = p.norm();
    if pn > 0.0 {
        p *= delta / pn;
    }
    p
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

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A = JᵀJ + diag for a random tall J, and a random g.
    fn random_problem(rng: &mut ChaCha8Rng, m: usize, n: usize) -> (DMatrix<f64>, DVector<f64>) {
        let j = DMatrix::from_fn(m, n, |_, _| rng.gen_range(-1.0..1.0));
        let mut a = j.tr_mul(&j);
        for k in 0..n {
            a[(k, k)] += rng.gen_range(0.0..0.1);
        }
        let g = DVector::from_fn(n, |_, _| rng.gen_range(-1.0..1.0));
        (a, g)
    }

    /// The Cholesky form solves the same subproblem as SciPy's SVD form:
    /// the same Gauss–Newton step inside the region and, outside it, the
    /// same α iteration (Newton on 1/‖p(α)‖ − 1/Δ from the same start), so
    /// the same step and α to rounding.
    #[test]
    fn cholesky_and_svd_forms_give_the_same_step() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for case in 0..200 {
            let n = 1 + case % 15;
            let (a, g) = random_problem(&mut rng, n + 5, n);
            let mut chol = Subproblem::new(n + 5, a.clone(), &g);
            assert!(chol.is_cholesky(), "case {case}: a positive definite A");
            let mut svd = Subproblem::svd(n + 5, a, &g);
            let newton = match &chol {
                Subproblem::Cholesky(c) => c.newton_norm,
                Subproblem::Svd { .. } => unreachable!(),
            };
            for (delta, alpha0) in [
                (2.0 * newton, 0.0),
                (0.5 * newton, 0.0),
                (0.1 * newton, 0.0),
                (0.01 * newton, 0.3),
            ] {
                let (p1, a1) = chol.solve(delta, alpha0);
                let (p2, a2) = svd.solve(delta, alpha0);
                let scale = p2.norm().max(1e-300);
                assert!(
                    (&p1 - &p2).norm() <= 1e-9 * scale,
                    "case {case}, Δ {delta}: steps {p1} and {p2}"
                );
                assert!(
                    (a1 - a2).abs() <= 1e-9 * a2.abs().max(1e-12),
                    "case {case}: α {a1} vs {a2}"
                );
                assert!(p1.norm() <= delta * (1.0 + 1e-12));
            }
        }
    }

    /// Should A + αI fail to factor (an α pushed below zero by the last
    /// Newton update; forced here by making the kept A indefinite after the
    /// Gauss–Newton step was found outside the region), the step is the SVD
    /// form's, and later steps of the iteration take it too.
    #[test]
    fn a_failed_factorisation_falls_back_to_the_svd_form() {
        let mut rng = ChaCha8Rng::seed_from_u64(13);
        let (a, g) = random_problem(&mut rng, 12, 6);
        let mut sub = Subproblem::new(12, a, &g);
        let Subproblem::Cholesky(c) = &mut sub else {
            panic!("a positive definite A");
        };
        let delta = 0.1 * c.newton_norm;
        for k in 0..6 {
            c.a[(k, k)] = -1e9;
        }
        let indefinite = c.a.clone();
        let expected = Subproblem::svd(12, indefinite, &g).solve(delta, 0.0);
        assert_eq!(sub.solve(delta, 0.0), expected);
        assert!(!sub.is_cholesky());
    }

    /// A singular A (J of rank n − 1) takes SciPy's SVD path, which skips
    /// the Gauss–Newton step it cannot form.
    #[test]
    fn a_singular_matrix_takes_the_svd_path() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let n = 5;
        let mut j = DMatrix::from_fn(12, n, |_, _| rng.gen_range(-1.0..1.0));
        let dup = j.column(0).clone_owned();
        j.set_column(n - 1, &dup);
        let g = DVector::from_fn(n, |_, _| rng.gen_range(-1.0..1.0));
        let mut sub = Subproblem::new(12, j.tr_mul(&j), &g);
        assert!(!sub.is_cholesky());
        let (p, alpha) = sub.solve(0.5, 0.0);
        assert!(alpha > 0.0 && (p.norm() - 0.5).abs() < 1e-12);
    }
}
