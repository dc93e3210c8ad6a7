//! S-10: fit the sensor's model to one pass, v as a function of α.

use ctcr_lsq::{NoiseVariance, Precision, Problem, Report, TrustRegionReflective};
use ctcr_sensors::{HalfAngle, PassModel};
use nalgebra::{DMatrix, DVector};
use std::cell::RefCell;

/// Least-squares problem: a [`PassModel`] on (α, v) samples, α in radians.
pub struct PassProblem<'a> {
    /// Joint angles (rad).
    pub alpha: &'a [f64],
    /// Signal values.
    pub v: &'a [f64],
    /// The sensor's model.
    pub model: &'a dyn PassModel,
    /// Lower bounds (α0 first).
    pub lb: DVector<f64>,
    /// Upper bounds.
    pub ub: DVector<f64>,
    /// Half of each joint angle, so that an evaluation at one α0 needs one
    /// trigonometric call rather than one per sample.
    half_alpha: Vec<HalfAngle>,
}

impl<'a> PassProblem<'a> {
    /// The problem on `(alpha, v)` within `[lb, ub]`.
    pub fn new(
        alpha: &'a [f64],
        v: &'a [f64],
        model: &'a dyn PassModel,
        lb: DVector<f64>,
        ub: DVector<f64>,
    ) -> Self {
        Self {
            alpha,
            v,
            model,
            lb,
            ub,
            half_alpha: alpha.iter().map(|&a| HalfAngle::of(a)).collect(),
        }
    }
}

impl Problem for PassProblem<'_> {
    fn num_params(&self) -> usize {
        self.model.num_params()
    }
    fn num_residuals(&self) -> usize {
        self.alpha.len()
    }
    fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) {
        let r = r.as_mut_slice();
        self.model.eval_pass(
            &self.half_alpha,
            HalfAngle::of(x[0]),
            x.as_slice(),
            Some(r),
            &mut [],
        );
        for (ri, v) in r.iter_mut().zip(self.v) {
            *ri -= v;
        }
    }
    fn jacobian(&self, x: &DVector<f64>, j: &mut DMatrix<f64>) {
        let m = self.alpha.len();
        let mut columns: Vec<(usize, &mut [f64])> =
            j.as_mut_slice().chunks_exact_mut(m).enumerate().collect();
        self.model.eval_pass(
            &self.half_alpha,
            HalfAngle::of(x[0]),
            x.as_slice(),
            None,
            &mut columns,
        );
    }
    fn bounds(&self) -> (DVector<f64>, DVector<f64>) {
        (self.lb.clone(), self.ub.clone())
    }
}

/// Guess of α0: the centroid of the samples farthest from the pass's end
/// level, where the signal is at its extremum.
pub fn guess_alpha0(alpha: &[f64], v: &[f64]) -> f64 {
    let n = v.len();
    let k = (n / 20).max(1);
    let end_level =
        0.5 * (v[..k].iter().sum::<f64>() / k as f64 + v[n - k..].iter().sum::<f64>() / k as f64);
    let dev: Vec<f64> = v.iter().map(|x| x - end_level).collect();
    let (mx, mn) = dev
        .iter()
        .fold((f64::MIN, f64::MAX), |(a, b), &d| (a.max(d), b.min(d)));
    let (sign, peak) = if mx.abs() >= mn.abs() {
        (1.0, mx)
    } else {
        (-1.0, -mn)
    };
    let cut = 0.7 * peak;
    let (mut sw, mut swa) = (0.0, 0.0);
    for i in 0..n {
        let w = sign * dev[i] - cut;
        if w > 0.0 {
            sw += w;
            swa += w * alpha[i];
        }
    }
    if sw > 0.0 {
        swa / sw
    } else {
        0.5 * (alpha[0] + alpha[n - 1])
    }
}

/// Offset and gain `(c, k)` of the least-squares fit v ≈ c + k·φ, in the
/// centred form (no cancellation when φ has a large mean); `None` when φ
/// is (numerically) constant and k is not determined.
pub fn offset_gain(phi: &[f64], v: &[f64]) -> Option<(f64, f64)> {
    let m = phi.len() as f64;
    let phi_mean = phi.iter().sum::<f64>() / m;
    let v_mean = v.iter().sum::<f64>() / m;
    let (mut spp, mut spv) = (0.0, 0.0);
    for (&x, &y) in phi.iter().zip(v) {
        let dx = x - phi_mean;
        spp += dx * dx;
        spv += dx * (y - v_mean);
    }
    let det = m * spp;
    if det.is_nan() || det < 1e-300 {
        return None;
    }
    let k = spv / spp;
    Some((v_mean - k * phi_mean, k))
}

/// The indices of `model`'s shape parameters: all but α0 (index 0) and the
/// offset and gain it is linear in, in order (the order of
/// [`PassModel::shape_grid`]'s entries).
fn shape_indices(model: &dyn PassModel) -> impl Iterator<Item = usize> {
    let (ic, ik) = model.linear_params();
    (1..model.num_params()).filter(move |&k| k != ic && k != ik)
}

/// Samples of a pass the start grid of [`start_values`] looks at.
const START_GRID_SAMPLES: usize = 128;

/// Start values: for each point of the model's shape grid, the offset and
/// gain are solved linearly (they enter as c + k·φ); the best grid point wins.
pub fn start_values(model: &dyn PassModel, alpha: &[f64], v: &[f64], alpha0: f64) -> Vec<f64> {
    let n = model.num_params();
    let (ic, ik) = model.linear_params();
    let mut best: Option<(f64, Vec<f64>)> = None;
    // The grid only picks the basin the fit starts in: every stride-th
    // sample, at most START_GRID_SAMPLES of them, judge it as well as all.
    let stride = alpha.len().div_ceil(START_GRID_SAMPLES).max(1);
    let alpha: Vec<f64> = alpha.iter().step_by(stride).copied().collect();
    let v: Vec<f64> = v.iter().step_by(stride).copied().collect();
    let (alpha, v) = (&alpha[..], &v[..]);
    // α0 is the same at every grid point: the half angles once.
    let halves: Vec<HalfAngle> = alpha.iter().map(|&a| HalfAngle::of(a - alpha0)).collect();
    let mut phi = vec![0.0; alpha.len()];
    for shape in model.shape_grid() {
        let mut p = vec![0.0; n];
        p[0] = alpha0;
        p[ic] = 0.0;
        p[ik] = 1.0;
        for (k, s) in shape_indices(model).zip(&shape) {
            p[k] = *s;
        }
        // The half angles from α0 as they are (at a zero angle, angle
        // subtraction returns them exactly), through the model's own loop.
        model.eval_pass(&halves, HalfAngle::ZERO, &p, Some(&mut phi), &mut []);
        let Some((c, k)) = offset_gain(&phi, v) else {
            continue;
        };
        let sse: f64 = phi
            .iter()
            .zip(v)
            .map(|(x, y)| (c + k * x - y).powi(2))
            .sum();
        if best.as_ref().is_none_or(|b| sse < b.0) {
            p[ic] = c;
            p[ik] = k;
            best = Some((sse, p));
        }
    }
    best.map(|b| b.1).unwrap_or_else(|| {
        let mut p = vec![0.0; n];
        p[0] = alpha0;
        p
    })
}

/// A θ and the best (offset, gain) there.
type LinearAt = (DVector<f64>, (f64, f64));

/// A [`PassProblem`] with the offset and gain eliminated (variable
/// projection, Golub–Pereyra). Every model is linear in them,
/// v = c + k·φ₁(α; θ) + φ₀(α; θ) with θ the other parameters (α0 and the
/// shape; φ₀ carries a term not scaled by the gain, as EM's cos 2φ), so at
/// every θ the best (c, k) is a linear regression and the solver iterates
/// over θ alone. Its cost at θ is the full model's minimised over (c, k):
/// the two problems share their minimum, but the flat direction along which
/// the gain trades against the shape (the Hall model's (gain, gap, radius)
/// valley) is gone.
///
/// The Jacobian is Kaufman's: the full model's θ-columns at the best
/// (c, k), projected orthogonally to span{1, φ₁} (the term of the exact
/// derivative that vanishes with the residual is dropped).
struct Projected<'p, 'a> {
    pass: &'p PassProblem<'a>,
    /// The full-model index of each of θ's entries.
    free: Vec<usize>,
    /// The offset and gain indices in the full model.
    linear: (usize, usize),
    /// θ of the last residual evaluation and its (c, k): the solver asks for
    /// the Jacobian where it last evaluated the residuals.
    last: RefCell<Option<LinearAt>>,
    /// φ₁ per sample, a buffer every residual and Jacobian evaluation
    /// reuses (no allocation inside the fit).
    phi1: RefCell<Vec<f64>>,
}

impl<'p, 'a> Projected<'p, 'a> {
    fn new(pass: &'p PassProblem<'a>) -> Self {
        let linear = pass.model.linear_params();
        let free = std::iter::once(0)
            .chain(shape_indices(pass.model))
            .collect();
        Self {
            pass,
            free,
            linear,
            last: RefCell::new(None),
            phi1: RefCell::new(vec![0.0; pass.alpha.len()]),
        }
    }

    /// θ's part of full-model parameters.
    fn theta_of(&self, p: &[f64]) -> DVector<f64> {
        DVector::from_iterator(self.free.len(), self.free.iter().map(|&k| p[k]))
    }

    /// Full-model parameters from θ and (c, k).
    fn full_of(&self, theta: &DVector<f64>, (c, k): (f64, f64)) -> DVector<f64> {
        let mut p = DVector::zeros(self.pass.model.num_params());
        for (q, &i) in self.free.iter().enumerate() {
            p[i] = theta[q];
        }
        p[self.linear.0] = c;
        p[self.linear.1] = k;
        p
    }

    /// The best (c, k) at θ; the full model's residuals there into `r`.
    fn solve_linear(&self, theta: &DVector<f64>, r: &mut [f64]) -> (f64, f64) {
        let pass = self.pass;
        let m = pass.alpha.len();
        // At c = k = 0 the value is φ₀ and ∂v/∂k is φ₁.
        let p = self.full_of(theta, (0.0, 0.0));
        let mut phi1 = self.phi1.borrow_mut();
        // φ₀ into r, then the target of the regression, v − φ₀.
        pass.model.eval_pass(
            &pass.half_alpha,
            HalfAngle::of(theta[0]),
            p.as_slice(),
            Some(&mut *r),
            &mut [(self.linear.1, &mut phi1[..])],
        );
        for (ri, v) in r.iter_mut().zip(pass.v) {
            *ri = v - *ri;
        }
        let (c, k) =
            offset_gain(&phi1, r).unwrap_or_else(|| (r.iter().sum::<f64>() / m as f64, 0.0));
        for (ri, x) in r.iter_mut().zip(phi1.iter()) {
            *ri = c + k * x - *ri;
        }
        *self.last.borrow_mut() = Some((theta.clone(), (c, k)));
        (c, k)
    }

    /// The (c, k) of the last residual evaluation if it was at θ.
    fn linear_at(&self, theta: &DVector<f64>) -> (f64, f64) {
        if let Some((t, ck)) = self.last.borrow().as_ref() {
            if t == theta {
                return *ck;
            }
        }
        let mut r = vec![0.0; self.pass.alpha.len()];
        self.solve_linear(theta, &mut r)
    }
}

impl Problem for Projected<'_, '_> {
    fn num_params(&self) -> usize {
        self.free.len()
    }
    fn num_residuals(&self) -> usize {
        self.pass.alpha.len()
    }
    fn residuals(&self, theta: &DVector<f64>, r: &mut DVector<f64>) {
        self.solve_linear(theta, r.as_mut_slice());
    }
    fn jacobian(&self, theta: &DVector<f64>, j: &mut DMatrix<f64>) {
        let pass = self.pass;
        let m = pass.alpha.len();
        let p = self.full_of(theta, self.linear_at(theta));
        let mut phi1 = self.phi1.borrow_mut();
        let cols = j.as_mut_slice();
        {
            let mut columns: Vec<(usize, &mut [f64])> = self
                .free
                .iter()
                .copied()
                .zip(cols.chunks_exact_mut(m))
                .collect();
            columns.push((self.linear.1, &mut phi1[..]));
            pass.model.eval_pass(
                &pass.half_alpha,
                HalfAngle::of(theta[0]),
                p.as_slice(),
                None,
                &mut columns,
            );
        }
        // Project each column orthogonally to 1 and φ₁ (centred).
        let phi_mean = phi1.iter().sum::<f64>() / m as f64;
        for x in phi1.iter_mut() {
            *x -= phi_mean;
        }
        let spp: f64 = phi1.iter().map(|x| x * x).sum();
        for col in cols.chunks_exact_mut(m) {
            let mean = col.iter().sum::<f64>() / m as f64;
            let b = if spp > 0.0 {
                col.iter().zip(phi1.iter()).map(|(g, x)| g * x).sum::<f64>() / spp
            } else {
                0.0
            };
            for (g, x) in col.iter_mut().zip(phi1.iter()) {
                *g -= mean + b * x;
            }
        }
    }
    fn bounds(&self) -> (DVector<f64>, DVector<f64>) {
        (
            self.theta_of(self.pass.lb.as_slice()),
            self.theta_of(self.pass.ub.as_slice()),
        )
    }
}

/// Fits one pass, `alpha` in radians, α0 bounded to the pass's angle range;
/// start values from `start` (a fit of nearly the same samples, or
/// [`shape_start`]) or found from the data.
///
/// A first fit over the whole pass (every k-th sample of a pass of over
/// [`FIRST_FIT_SAMPLES`]) gives α0; the pass is then refitted on the
/// samples within a window symmetric about it. A real tip path is never
/// exactly the model's, and an even (symmetric) misfit biases α0 only when
/// the window is asymmetric about the extremum (a sweep not centred on the
/// home, a signal that never saturates): the symmetric refit removes that.
///
/// Returns the final fit and the indices of the samples it used.
pub fn fit_pass(
    model: &dyn PassModel,
    alpha: &[f64],
    v: &[f64],
    start: Option<&[f64]>,
) -> Result<(Report, Vec<usize>), ctcr_lsq::LsqError> {
    fit_pass_with(model, alpha, v, start, Some(pass_precision()))
}

/// [`fit_pass`] with its fits stopping at `precision` from their minimum
/// (`None`: at their tolerances alone).
fn fit_pass_with(
    model: &dyn PassModel,
    alpha: &[f64],
    v: &[f64],
    start: Option<&[f64]>,
    precision: Option<Precision>,
) -> Result<(Report, Vec<usize>), ctcr_lsq::LsqError> {
    let fit = |alpha: &[f64], v: &[f64], start: Option<&[f64]>, tol: f64, precision| {
        fit_window_with(model, alpha, v, start, &pass_solver(tol, precision))
    };
    // The first fit only places the symmetric window (to well within its
    // width): a loose tolerance, α0 to WINDOW_HOME_PRECISION and, on a long
    // pass, every k-th sample will do. The fit that is reported is tight
    // and uses every sample.
    let window_precision = precision.clone().map(|p| Precision {
        each: vec![(0, WINDOW_HOME_PRECISION)],
        ..p
    });
    let (_, a, w) = first_fit_samples(alpha, v);
    let first = fit(&a, &w, start, WINDOW_TOL, window_precision)?;
    let all: Vec<usize> = (0..alpha.len()).collect();
    let a0 = first.x[0];
    let (amin, amax) = min_max(alpha);
    let half = (a0 - amin).min(amax - a0);
    let keep: Vec<usize> = (0..alpha.len())
        .filter(|&k| (alpha[k] - a0).abs() <= half)
        .collect();
    let need = 3 * model.num_params();
    if keep.len() == alpha.len() || keep.len() < need || !first.termination.converged() {
        // No refit: the first fit is the result, so finish it tightly.
        let tight = fit(alpha, v, Some(first.x.as_slice()), FINAL_TOL, precision)?;
        return Ok((tight, all));
    }
    let a: Vec<f64> = keep.iter().map(|&k| alpha[k]).collect();
    let w: Vec<f64> = keep.iter().map(|&k| v[k]).collect();
    Ok((
        fit(&a, &w, Some(first.x.as_slice()), FINAL_TOL, precision)?,
        keep,
    ))
}

/// Start values for a pass from another pass's fit of the same model:
/// its shape (the parameters other than α0, offset and gain) with α0
/// guessed from this pass's samples (offset and gain are solved for at
/// every step of the fit, so their start values do not matter). `None`
/// when that fit did not converge: the start grid decides then. A shape on
/// a bound is a start like any other: it is where the model ends on this
/// tip path, e.g. a point-dipole field, which the ring-magnet model can
/// only follow at the gap's upper bound, as it then does on the other pass
/// too (a start there spared "dipole gap 6" 13 % of its process's
/// instructions; its home moved by 5e-12°). A first pass that ended on a
/// bound in the wrong basin would now start the second there; none of the
/// 51 speed recordings, the 200-run study or the variants did. (The fit's
/// rank is no guide: by the covariance's unscaled criterion most Hall fits
/// have rank 4 of 5, the gain–shape valley.)
pub fn shape_start(other: &Report, alpha: &[f64], v: &[f64]) -> Option<Vec<f64>> {
    other.termination.converged().then(|| {
        let mut p = other.x.as_slice().to_vec();
        p[0] = guess_alpha0(alpha, v);
        p
    })
}

/// The first fit of [`fit_pass`] alone (every k-th sample of a pass of
/// over [`FIRST_FIT_SAMPLES`], to the tolerance that places the symmetric
/// window, but α0 to [`HOME_PRECISION`] rather than
/// [`WINDOW_HOME_PRECISION`]: its α0 starts a fit, not a window), finished
/// tightly if it ran out of budget. EM's fit of both passes together
/// starts from it and uses all samples, so it needs no symmetric refit
/// first. Returns the fit and the indices
/// into `alpha` it used.
pub fn fit_pass_whole(
    model: &dyn PassModel,
    alpha: &[f64],
    v: &[f64],
) -> Result<(Report, Vec<usize>), ctcr_lsq::LsqError> {
    let (used, a, w) = first_fit_samples(alpha, v);
    let fit = fit_window(model, &a, &w, None, WINDOW_TOL)?;
    if fit.termination.converged() {
        return Ok((fit, used));
    }
    // As `fit_pass` finishes a first fit that ran out of budget.
    let fit = fit_window(model, &a, &w, Some(fit.x.as_slice()), FINAL_TOL)?;
    Ok((fit, used))
}

/// The samples a pass's first fit uses: every k-th beyond
/// [`FIRST_FIT_SAMPLES`] (see [`thinned_indices`]); their indices, angles
/// and values.
fn first_fit_samples(alpha: &[f64], v: &[f64]) -> (Vec<usize>, Vec<f64>, Vec<f64>) {
    let used = thinned_indices(alpha.len(), FIRST_FIT_SAMPLES);
    let (a, w) = used.iter().map(|&k| (alpha[k], v[k])).unzip();
    (used, a, w)
}

/// (smallest, largest) of `x`.
pub(crate) fn min_max(x: &[f64]) -> (f64, f64) {
    x.iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &v| (a.min(v), b.max(v)))
}

/// Tolerance (cost, step, gradient) of the fit that places the symmetric
/// window.
const WINDOW_TOL: f64 = 1e-6;

/// Samples of a pass beyond which its first fit takes every k-th (leaving
/// at most this many, at least about half). That fit only places the
/// symmetric window, or starts EM's joint fit, and α0 from a hundred-odd
/// samples is within either's needs many times over: the reported fits
/// end where they did, or, where a symmetric window gains or loses an
/// edge sample, within a few thousandths of their standard error (the 2k
/// homes equal to 1e-10°; `ctcr run`'s tube 2 moved 1.5e-6°, 0.002 σ). On
/// the 2k recordings the first fits were a fifth of Hall's
/// process and a tenth of EM's.
pub const FIRST_FIT_SAMPLES: usize = 250;

/// Indices 0..len up to `at_most` of them; else every k-th, for a k that
/// leaves at most `at_most` with the last index added, so a pass keeps its
/// ends.
fn thinned_indices(len: usize, at_most: usize) -> Vec<usize> {
    debug_assert!(at_most >= 2, "room for both ends");
    if len <= at_most {
        return (0..len).collect();
    }
    let step = len.div_ceil(at_most - 1);
    let mut out: Vec<usize> = (0..len).step_by(step).collect();
    if !(len - 1).is_multiple_of(step) {
        out.push(len - 1);
    }
    out
}

/// Tolerance of the reported fit. Relative cost change 1e-10 moves α0 by far
/// less than its standard error.
const FINAL_TOL: f64 = 1e-10;

/// How near its minimum a pass fit may stop, in standard errors of the
/// noise seen in the residuals' second differences, those the reported
/// standard errors use (`noise_scaled_std_err`): α0 within
/// [`HOME_PRECISION`] of its standard error, all parameters together
/// within [`SHAPE_PRECISION`] ([`Precision`]).
///
/// Hall's closest approach and radius are poorly determined and trade
/// against each other along a narrow, curved valley of the cost, which the
/// fits followed in short steps, moving them by a fraction of their
/// uncertainty per iteration while α0, nearly uncorrelated with them, had
/// long stopped moving. Measured in the residuals' variance s², the test
/// was also lax wherever the model misses a smooth part of the signal (a
/// point-dipole field fitted with the ring-magnet model: s ≈ 25 noise σ),
/// so it is taken in the noise's.
fn pass_precision() -> Precision {
    Precision {
        all: SHAPE_PRECISION,
        each: vec![(0, HOME_PRECISION)],
        variance: NoiseVariance::SecondDifferences,
    }
}

/// How near its minimum a pass fit's α0 may stop, in its standard errors
/// (MINUIT's MIGRAD at its usual tolerance, 0.1, stops all parameters at
/// about 0.014: EDM < 2e-4 in χ² units).
const HOME_PRECISION: f64 = 5e-3;

/// How near its minimum the α0 of [`fit_pass`]'s first fit may stop, in
/// its standard errors: that fit only places the symmetric window, whose
/// edges move by a sample at the most for such a change. Against
/// [`HOME_PRECISION`] there, Hall "radius 8" took 9 % fewer instructions
/// and the 51 speed recordings' homes moved by at most 0.0004 of their
/// standard error.
const WINDOW_HOME_PRECISION: f64 = 0.05;

/// How near its minimum a pass fit's parameters may stop together, in
/// standard errors: the shape may be left short of its least-squares
/// value by up to this much of its uncertainty (EDM < ½ σ² in cost units,
/// Δχ² < 1).
const SHAPE_PRECISION: f64 = 1.0;

/// The solver that stops at `tol` on cost, step and gradient alike, or after
/// `max_nfev` evaluations.
fn solver_to(tol: f64, max_nfev: usize) -> TrustRegionReflective {
    TrustRegionReflective {
        ftol: tol,
        xtol: tol,
        gtol: tol,
        max_nfev: Some(max_nfev),
        ..TrustRegionReflective::default()
    }
}

/// One bounded fit to `tol` by variable projection ([`Projected`]); start
/// values from `start` or found from the data.
fn fit_window(
    model: &dyn PassModel,
    alpha: &[f64],
    v: &[f64],
    start: Option<&[f64]>,
    tol: f64,
) -> Result<Report, ctcr_lsq::LsqError> {
    fit_window_with(
        model,
        alpha,
        v,
        start,
        &pass_solver(tol, Some(pass_precision())),
    )
}

/// A pass fit's solver: it stops at `tol` on cost, step and gradient, at
/// `precision` from the minimum, or after 5000 evaluations.
fn pass_solver(tol: f64, precision: Option<Precision>) -> TrustRegionReflective {
    TrustRegionReflective {
        precision,
        ..solver_to(tol, 5000)
    }
}

/// [`fit_window`] with the given solver.
fn fit_window_with(
    model: &dyn PassModel,
    alpha: &[f64],
    v: &[f64],
    start: Option<&[f64]>,
    solver: &TrustRegionReflective,
) -> Result<Report, ctcr_lsq::LsqError> {
    let (amin, amax) = min_max(alpha);
    let mut p0 = match start {
        Some(p) => p.to_vec(),
        None => {
            let a0 = guess_alpha0(alpha, v).clamp(amin, amax);
            start_values(model, alpha, v, a0)
        }
    };
    let (slb, sub) = model.shape_bounds();
    let n = model.num_params();
    let mut lb = DVector::from_element(n, f64::NEG_INFINITY);
    let mut ub = DVector::from_element(n, f64::INFINITY);
    lb[0] = amin;
    ub[0] = amax;
    p0[0] = p0[0].clamp(amin, amax);
    for k in 1..n {
        lb[k] = slb[k - 1];
        ub[k] = sub[k - 1];
        p0[k] = p0[k].clamp(lb[k], ub[k]);
    }
    let problem = PassProblem::new(alpha, v, model, lb, ub);
    let projected = Projected::new(&problem);
    let reduced = solver.minimize(&projected, projected.theta_of(&p0))?;
    // The full model at the solution: its residuals and its covariance
    // (offset and gain included, as the fit of all parameters reports it).
    // The reduced residuals are the full model's at the best (c, k).
    let m = alpha.len();
    let x = projected.full_of(&reduced.x, projected.linear_at(&reduced.x));
    let residuals = reduced.residuals;
    let mut jac = DMatrix::zeros(m, n);
    problem.jacobian(&x, &mut jac);
    let cost = 0.5 * residuals.norm_squared();
    let (covariance, rank) = ctcr_lsq::covariance(&jac.tr_mul(&jac), cost, m, n);
    let mut active_mask = vec![0; n];
    for (q, &k) in projected.free.iter().enumerate() {
        active_mask[k] = reduced.active_mask[q];
    }
    Ok(Report {
        x,
        cost,
        residuals,
        termination: reduced.termination,
        nfev: reduced.nfev,
        njev: reduced.njev + 1,
        iterations: reduced.iterations,
        optimality: reduced.optimality,
        active_mask,
        covariance,
        rank,
    })
}

/// Both EM passes in one fit: y = c_k + A cos φ + A₂ cos 2φ with φ = α − α0_k
/// for pass k. The tip path (A, A₂) is the same circle-like curve in both
/// passes, so it is shared; what differs between the passes is where the
/// extremum lies in joint angle (lag, backlash) and the tracker's offset,
/// so α0_k and c_k are per pass. Parameters: `[α0_1, α0_2, c_1, c_2, A, A₂]`,
/// or without A₂ when `second_harmonic` is off.
pub struct EmBothPasses<'a> {
    /// (sin α, cos α) of each pass's samples: the model needs φ = α − α0_k
    /// only through its sine and cosine, which angle subtraction gives at
    /// every α0 without a trigonometric call per sample.
    sin_cos_alpha: [Vec<(f64, f64)>; 2],
    /// y (mm) of each pass's samples.
    y: [&'a [f64]; 2],
    /// Whether the cos 2φ term is fitted.
    pub second_harmonic: bool,
    /// Bounds of α0_1 and α0_2 (rad): each pass's swept range.
    pub alpha0_bounds: [(f64, f64); 2],
}

impl<'a> EmBothPasses<'a> {
    /// Both passes' joint angles `alpha` (rad) and tip y (mm), with the
    /// cos 2φ term; α0_k bounded by pass k's swept range.
    pub fn new(alpha: [&[f64]; 2], y: [&'a [f64]; 2]) -> Self {
        Self {
            sin_cos_alpha: alpha.map(|a| a.iter().map(|x| x.sin_cos()).collect()),
            y,
            second_harmonic: true,
            alpha0_bounds: alpha.map(min_max),
        }
    }

    /// The rows of pass 1 and of pass 2 in the residual vector.
    fn pass_rows(&self) -> [std::ops::Range<usize>; 2] {
        let n1 = self.y[0].len();
        [0..n1, n1..n1 + self.y[1].len()]
    }

    /// (cos φ, sin φ, y) of pass k's samples at `x`. One pass at a time:
    /// a loop per pass costs about half of one chained iterator over both.
    fn pass<'s>(
        &'s self,
        k: usize,
        x: &DVector<f64>,
    ) -> impl Iterator<Item = (f64, f64, f64)> + 's {
        let (s0, c0) = x[k].sin_cos();
        self.sin_cos_alpha[k]
            .iter()
            .zip(self.y[k])
            .map(move |(&(sa, ca), &y)| (ca * c0 + sa * s0, sa * c0 - ca * s0, y))
    }
}

impl Problem for EmBothPasses<'_> {
    fn num_params(&self) -> usize {
        if self.second_harmonic {
            6
        } else {
            5
        }
    }
    fn num_residuals(&self) -> usize {
        self.y[0].len() + self.y[1].len()
    }
    fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) {
        let a2 = if self.second_harmonic { x[5] } else { 0.0 };
        let r = r.as_mut_slice();
        for (k, rows) in self.pass_rows().into_iter().enumerate() {
            let (offset, amplitude) = (x[2 + k], x[4]);
            let pass = self.pass(k, x);
            for (out, (c, s, y)) in r[rows].iter_mut().zip(pass) {
                *out = offset + amplitude * c + a2 * (c * c - s * s) - y;
            }
        }
    }
    fn jacobian(&self, x: &DVector<f64>, j: &mut DMatrix<f64>) {
        let a2 = if self.second_harmonic { x[5] } else { 0.0 };
        let m = self.num_residuals();
        // Column-major: column c of row i at c·m + i. Every element is
        // written, the other pass's α0 and offset columns with zeros.
        let j = j.as_mut_slice();
        for (k, rows) in self.pass_rows().into_iter().enumerate() {
            let other = 1 - k;
            for (i, (c, s, _)) in rows.zip(self.pass(k, x)) {
                let (s2, c2) = (2.0 * s * c, c * c - s * s);
                j[k * m + i] = x[4] * s + 2.0 * a2 * s2;
                j[other * m + i] = 0.0;
                j[(2 + k) * m + i] = 1.0;
                j[(2 + other) * m + i] = 0.0;
                j[4 * m + i] = c;
                if self.second_harmonic {
                    j[5 * m + i] = c2;
                }
            }
        }
    }
    fn bounds(&self) -> (DVector<f64>, DVector<f64>) {
        let n = self.num_params();
        let mut lb = DVector::from_element(n, f64::NEG_INFINITY);
        let mut ub = DVector::from_element(n, f64::INFINITY);
        for k in 0..2 {
            lb[k] = self.alpha0_bounds[k].0;
            ub[k] = self.alpha0_bounds[k].1;
        }
        (lb, ub)
    }
}

/// Fits [`EmBothPasses`] from `start` (`[α0_1, α0_2, c_1, c_2, A, A₂]`; A₂
/// ignored without the second harmonic) to the reported fit's tolerance.
pub fn fit_em_both_passes(
    problem: &EmBothPasses,
    start: [f64; 6],
) -> Result<Report, ctcr_lsq::LsqError> {
    let n = problem.num_params();
    let mut p0 = DVector::from_column_slice(&start[..n]);
    for k in 0..2 {
        let (lo, hi) = problem.alpha0_bounds[k];
        p0[k] = p0[k].clamp(lo, hi);
    }
    solver_to(FINAL_TOL, 2000).minimize(problem, p0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ctcr_sensors::{EmModel, HallModel, InductiveModel, RingMagnet};
    use rand::{Rng, SeedableRng};
    use std::sync::atomic::{AtomicUsize, Ordering};

    /// A pass of `model` at `p` over ±0.5 rad, with Gaussian-like noise σ.
    fn pass(model: &dyn PassModel, p: &[f64], sigma: f64) -> (Vec<f64>, Vec<f64>) {
        pass_seeded(model, p, sigma, 7)
    }

    /// [`pass`] with the noise of `seed`.
    fn pass_seeded(
        model: &dyn PassModel,
        p: &[f64],
        sigma: f64,
        seed: u64,
    ) -> (Vec<f64>, Vec<f64>) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut g = vec![0.0; p.len()];
        let alpha: Vec<f64> = (0..300).map(|i| -0.5 + i as f64 / 299.0).collect();
        let v = alpha
            .iter()
            .map(|&a| {
                // Sum of 12 uniforms: mean 6, variance 1.
                let z: f64 = (0..12).map(|_| rng.gen::<f64>()).sum::<f64>() - 6.0;
                model.eval(a, p, &mut g) + sigma * z
            })
            .collect();
        (alpha, v)
    }

    /// A model that counts its outputs: per sample, the value and each
    /// derivative asked for (the work of a fit and of the start grid in
    /// one unit).
    struct Counted<'m> {
        model: &'m dyn PassModel,
        outputs: AtomicUsize,
    }

    impl<'m> Counted<'m> {
        fn new(model: &'m dyn PassModel) -> Self {
            Self {
                model,
                outputs: AtomicUsize::new(0),
            }
        }
    }

    impl PassModel for Counted<'_> {
        fn param_names(&self) -> &'static [&'static str] {
            self.model.param_names()
        }
        fn eval_half(&self, half: HalfAngle, p: &[f64], grad: &mut [f64]) -> f64 {
            self.outputs.fetch_add(1 + grad.len(), Ordering::Relaxed);
            self.model.eval_half(half, p, grad)
        }
        fn eval_pass(
            &self,
            half_alpha: &[HalfAngle],
            h0: HalfAngle,
            p: &[f64],
            values: Option<&mut [f64]>,
            columns: &mut [(usize, &mut [f64])],
        ) {
            let per_sample = usize::from(values.is_some()) + columns.len();
            self.outputs
                .fetch_add(per_sample * half_alpha.len(), Ordering::Relaxed);
            self.model.eval_pass(half_alpha, h0, p, values, columns);
        }
        fn shape_bounds(&self) -> (Vec<f64>, Vec<f64>) {
            self.model.shape_bounds()
        }
        fn shape_grid(&self) -> Vec<Vec<f64>> {
            self.model.shape_grid()
        }
        fn linear_params(&self) -> (usize, usize) {
            self.model.linear_params()
        }
    }

    /// Angle subtraction of a zero angle returns a half angle bit for bit,
    /// so the start grid's values through `eval_pass` are those of
    /// `eval_half` at the same half angles.
    #[test]
    fn subtracting_a_zero_angle_changes_no_bit() {
        for k in 0..2000 {
            let h = HalfAngle::of((k as f64 - 1000.0) * 3.7e-3);
            let back = HalfAngle::between(h, HalfAngle::ZERO);
            assert_eq!(
                (back.sin.to_bits(), back.cos.to_bits()),
                (h.sin.to_bits(), h.cos.to_bits())
            );
        }
    }

    /// Thinning keeps short passes whole and long ones at most `at_most`
    /// samples long, evenly spaced, with both ends.
    #[test]
    fn thinning_keeps_the_ends_and_the_bound() {
        for len in [1usize, 5, 10, 11, 12, 19, 20, 21, 999, 8191] {
            let t = thinned_indices(len, 10);
            if len <= 10 {
                assert_eq!(t, (0..len).collect::<Vec<_>>());
                continue;
            }
            assert!(t.len() <= 10, "{len}: {}", t.len());
            assert_eq!((t[0], t[t.len() - 1]), (0, len - 1), "{len}");
            let step = t[1] - t[0];
            assert!(
                t.windows(2).all(|w| w[1] > w[0] && w[1] - w[0] <= step),
                "{len}: {t:?}"
            );
        }
    }

    /// Variable projection minimises the same cost as the fit of all
    /// parameters (the cost at θ is the full cost minimised over offset and
    /// gain), and its covariance is the full model's: the home and its
    /// standard error agree with a fit of the full model from the same start,
    /// including a model with a term not scaled by the gain (EM's cos 2φ).
    #[test]
    fn projected_fit_reaches_the_full_models_minimum_and_covariance() {
        let hall = HallModel {
            magnet: RingMagnet::default(),
        };
        let cases: [(&dyn PassModel, Vec<f64>, f64); 2] = [
            (&hall, vec![0.05, 0.1, 2.0, 3e-3, 20e-3], 0.002),
            (&EmModel, vec![0.05, -30.0, -20.0, 1.5], 0.05),
        ];
        for (model, p, sigma) in cases {
            let (alpha, v) = pass(model, &p, sigma);
            // Both fits to their minimum (not stopping at pass_precision()).
            let vp =
                fit_window_with(model, &alpha, &v, None, &pass_solver(FINAL_TOL, None)).unwrap();
            assert!(vp.termination.converged());
            // The fit of all parameters from the same start values, tight.
            let (amin, amax) = min_max(&alpha);
            let a0 = guess_alpha0(&alpha, &v).clamp(amin, amax);
            let p0 = start_values(model, &alpha, &v, a0);
            let (slb, sub) = model.shape_bounds();
            let n = model.num_params();
            let lb = DVector::from_iterator(n, std::iter::once(amin).chain(slb));
            let ub = DVector::from_iterator(n, std::iter::once(amax).chain(sub));
            let full_problem = PassProblem::new(&alpha, &v, model, lb, ub);
            let full = solver_to(1e-14, 20_000)
                .minimize(&full_problem, DVector::from_vec(p0))
                .unwrap();
            let se = full.std_err(0);
            assert!(
                (vp.x[0] - full.x[0]).abs() < 1e-3 * se,
                "α0 {} vs {} (std err {se})",
                vp.x[0],
                full.x[0]
            );
            assert!((vp.std_err(0) / se - 1.0).abs() < 1e-3);
            assert!(vp.cost <= full.cost * (1.0 + 1e-9));
            assert!((vp.x[0] - p[0]).abs() < 5.0 * se, "the home itself");
        }
    }

    /// Two passes over the same tip path (the same shape; their own α0,
    /// offset, gain and noise): the second pass's fits, started from the
    /// first pass's shape, end where those from the start grid end, for
    /// Hall (its first fit in fewer evaluations: the valley of closest
    /// approach and radius is not crawled again) and for the inductive
    /// model.
    #[test]
    fn a_pass_started_from_the_other_passs_shape_ends_where_the_grid_start_does() {
        let hall = HallModel {
            magnet: RingMagnet::default(),
        };
        // A model, both passes' parameters (unused ones NaN), the noise.
        type Case<'m> = (&'m dyn PassModel, [f64; 5], [f64; 5], f64);
        let cases: [Case; 2] = [
            (
                &hall,
                [0.05, 0.1, 2.0, 3e-3, 20e-3],
                [0.02, 0.13, 1.9, 3e-3, 20e-3],
                0.002,
            ),
            (
                &InductiveModel,
                [0.05, 0.3, 1.2, 0.4, f64::NAN],
                [0.02, 0.35, 1.1, 0.4, f64::NAN],
                0.002,
            ),
        ];
        for (model, p1, p2, sigma) in cases {
            let n = model.num_params();
            let (a1, v1) = pass_seeded(model, &p1[..n], sigma, 7);
            let (a2, v2) = pass_seeded(model, &p2[..n], sigma, 8);
            // The first pass at its minimum (the pass stage's own first
            // pass, which may stop short of it, starts the fits below that
            // stop so too).
            let (first, _) = fit_pass_with(model, &a1, &v1, None, None).unwrap();
            let start = shape_start(&first, &a2, &v2).expect("a converged fit");
            assert_eq!(
                &start[3..],
                &first.x.as_slice()[3..],
                "the first pass's shape"
            );
            assert_eq!(start[0], guess_alpha0(&a2, &v2), "α0 from this pass");
            // The first fits to their tolerances (`None`), or stopping at
            // pass_precision() as the pass stage's do.
            let (_, a, w) = first_fit_samples(&a2, &v2);
            let first_fit = |start, precision| {
                fit_window_with(model, &a, &w, start, &pass_solver(WINDOW_TOL, precision))
            };
            let from_grid = first_fit(None, None).unwrap();
            let from_shape = first_fit(Some(&start), None).unwrap();
            if n == 5 {
                assert!(
                    from_shape.nfev < from_grid.nfev,
                    "Hall: {} evaluations from the shape, {} from the grid",
                    from_shape.nfev,
                    from_grid.nfev
                );
            }
            assert!((from_shape.x[0] - from_grid.x[0]).abs() < 1e-3 * from_grid.std_err(0));
            let (grid_fit, _) = fit_pass_with(model, &a2, &v2, None, None).unwrap();
            let (shape_fit, _) = fit_pass_with(model, &a2, &v2, Some(&start), None).unwrap();
            let se = grid_fit.std_err(0);
            assert!(
                (shape_fit.x[0] - grid_fit.x[0]).abs() < 1e-6 * se,
                "n = {n}"
            );
            // As the pass stage fits: each α0 within HOME_PRECISION of its
            // (noise-scaled) standard error of that minimum, and for Hall,
            // from the pass stage's own first pass, fewer model outputs
            // than the start grid and its fit compute.
            let (grid_near, _) = fit_pass(model, &a2, &v2, None).unwrap();
            let (shape_near, _) = fit_pass(model, &a2, &v2, Some(&start)).unwrap();
            let home_se = crate::noise_scaled_std_err(&grid_fit, 0, n);
            assert!(
                (shape_near.x[0] - grid_near.x[0]).abs() < 2.0 * HOME_PRECISION * home_se,
                "n = {n}"
            );
            if n == 5 {
                let (first_near, _) = fit_pass(model, &a1, &v1, None).unwrap();
                let start = shape_start(&first_near, &a2, &v2).expect("a converged fit");
                let counted = Counted::new(model);
                fit_pass(&counted, &a2, &v2, None).unwrap();
                let from_grid = counted.outputs.swap(0, Ordering::Relaxed);
                fit_pass(&counted, &a2, &v2, Some(&start)).unwrap();
                let from_shape = counted.outputs.swap(0, Ordering::Relaxed);
                assert!(
                    from_shape < from_grid,
                    "Hall: {from_shape} model outputs from the shape, {from_grid} from the grid"
                );
            }
            assert!((shape_fit.x[0] - p2[0]).abs() < 5.0 * se, "the home itself");
        }
    }

    /// A pass fit stops once its α0 is estimated nearer its minimum than
    /// [`HOME_PRECISION`] standard errors and all parameters within
    /// [`SHAPE_PRECISION`]: on noisy Hall passes, whose closest approach
    /// and radius trade against each other, in fewer evaluations than the
    /// cost tolerance alone needs over these seeds. Each stop is within
    /// Δχ² < SHAPE_PRECISION² of the converged cost, and its α0 within 0.02
    /// of its standard error of the converged fit's: the estimate is a
    /// Gauss–Newton one and falls short along a valley that is flat far
    /// beyond its quadratic model (two of these seeds' least-squares shapes
    /// lie tens of mm along one that stays within Δχ² 0.15; their α0
    /// stopped 0.010 and 0.017 of a standard error short, the others within
    /// 0.008).
    #[test]
    fn a_hall_pass_fit_stops_near_its_minimum_in_fewer_evaluations() {
        let hall = HallModel {
            magnet: RingMagnet::default(),
        };
        let (mut with_precision, mut without) = (0, 0);
        for seed in 0..8 {
            let (a, v) = pass_seeded(&hall, &[0.05, 0.1, 2.0, 3e-3, 20e-3], 0.02, seed);
            let near = fit_window(&hall, &a, &v, None, FINAL_TOL).unwrap();
            let full = fit_window_with(&hall, &a, &v, None, &pass_solver(FINAL_TOL, None)).unwrap();
            let se = crate::noise_scaled_std_err(&full, 0, 5);
            let z = (near.x[0] - full.x[0]) / se;
            assert!(z.abs() < 0.02, "seed {seed}: α0 {z} standard errors short");
            let noise_var = ctcr_lsq::second_difference_variance(full.residuals.as_slice());
            let chi2 = 2.0 * (near.cost - full.cost) / noise_var;
            assert!(
                chi2 < SHAPE_PRECISION * SHAPE_PRECISION,
                "seed {seed}: Δχ² {chi2}"
            );
            with_precision += near.nfev;
            without += full.nfev;
        }
        assert!(
            with_precision < without,
            "{with_precision} evaluations with the precision test, {without} without"
        );
    }

    /// A fit that ran out of budget gives no start: the grid decides then.
    /// Any converged fit does, whatever its active bounds.
    #[test]
    fn shape_start_declines_an_unconverged_fit() {
        let hall = HallModel {
            magnet: RingMagnet::default(),
        };
        let (a, v) = pass(&hall, &[0.05, 0.1, 2.0, 3e-3, 20e-3], 0.002);
        let (fit, _) = fit_pass(&hall, &a, &v, None).unwrap();
        assert!(shape_start(&fit, &a, &v).is_some());
        let mut ran_out = fit.clone();
        ran_out.termination = ctcr_lsq::TerminationReason::MaxEvaluations;
        assert!(shape_start(&ran_out, &a, &v).is_none());
        for k in [2, 3, 4] {
            let mut on_bound = fit.clone();
            on_bound.active_mask[k] = -1;
            assert!(shape_start(&on_bound, &a, &v).is_some(), "parameter {k}");
        }
    }

    /// A point-dipole field (|B| ∝ 1/r³) swept past the sensor, fitted by
    /// the ring-magnet model: the fit follows it only with the closest
    /// approach at its upper bound (the ring's far field). The other pass
    /// over the same path, started from that bounded shape, ends where the
    /// start grid's fit ends, in fewer evaluations.
    #[test]
    fn a_pass_started_from_a_shape_on_a_bound_ends_where_the_grid_start_does() {
        let magnet = RingMagnet::default();
        let hall = HallModel { magnet };
        let (gap_m, radius_m) = (6e-3, 20e-3);
        let physics = ctcr_sensors::physics::HallPhysics {
            position_m: [0.0, -radius_m - gap_m, 0.0],
            magnet,
            background_t: [0.0; 3],
            dipole_axis: Some([0.0, 0.0, 1.0]),
        };
        let dipole_pass = |alpha0: f64, seed: u64| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let alpha: Vec<f64> = (0..300).map(|i| -0.5 + i as f64 / 299.0).collect();
            let v: Vec<f64> = alpha
                .iter()
                .map(|&a| {
                    let phi = a - alpha0;
                    let b = physics.field_t([radius_m * phi.sin(), -radius_m * phi.cos(), 0.0]);
                    let z: f64 = (0..12).map(|_| rng.gen::<f64>()).sum::<f64>() - 6.0;
                    1e3 * (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt() + 0.01 * z
                })
                .collect();
            (alpha, v)
        };
        let (a1, v1) = dipole_pass(0.05, 7);
        let (a2, v2) = dipole_pass(0.02, 8);
        // At its minimum: the pass stage's fit may stop short of the bound
        // in the far field's flat valley, which the test is not about.
        let (first, _) = fit_pass_with(&hall, &a1, &v1, None, None).unwrap();
        assert_eq!(
            first.active_mask[3], 1,
            "the gap on its upper bound: {first:?}"
        );
        let start = shape_start(&first, &a2, &v2).expect("a converged fit");
        let (_, a, w) = first_fit_samples(&a2, &v2);
        let from_grid = fit_window(&hall, &a, &w, None, WINDOW_TOL).unwrap();
        let from_shape = fit_window(&hall, &a, &w, Some(&start), WINDOW_TOL).unwrap();
        assert!(
            from_shape.nfev < from_grid.nfev,
            "{} evaluations from the shape, {} from the grid",
            from_shape.nfev,
            from_grid.nfev
        );
        // To the minimum, and as the pass stage fits (each α0 within
        // HOME_PRECISION of its noise-scaled standard error of it: the
        // residuals' variance, inflated by the misfit, would allow 25×).
        let (grid_fit, _) = fit_pass_with(&hall, &a2, &v2, None, None).unwrap();
        let (shape_fit, _) = fit_pass_with(&hall, &a2, &v2, Some(&start), None).unwrap();
        let se = grid_fit.std_err(0);
        assert!((shape_fit.x[0] - grid_fit.x[0]).abs() < 1e-6 * se);
        assert!((shape_fit.x[0] - 0.02).abs() < 5.0 * se, "the home itself");
        let (grid_near, _) = fit_pass(&hall, &a2, &v2, None).unwrap();
        let (shape_near, _) = fit_pass(&hall, &a2, &v2, Some(&start)).unwrap();
        let home_se = crate::noise_scaled_std_err(&grid_fit, 0, 5);
        assert!((shape_near.x[0] - grid_near.x[0]).abs() < 2.0 * HOME_PRECISION * home_se);
    }

    /// The both-pass EM model's analytic Jacobian is its residuals' central
    /// difference quotient, column by column (the other pass's α0 and
    /// offset columns zero), with and without the cos 2φ term, on two
    /// passes of different lengths; the residuals are pass 1's rows first.
    #[test]
    fn em_both_passes_jacobian_is_the_difference_quotient() {
        let alpha1: Vec<f64> = (0..37).map(|i| -0.4 + 0.8 * i as f64 / 36.0).collect();
        let alpha2: Vec<f64> = (0..52).map(|i| 0.45 - 0.9 * i as f64 / 51.0).collect();
        let y1: Vec<f64> = alpha1
            .iter()
            .map(|a| 3.0 + 20.0 * (a - 0.01).cos())
            .collect();
        let y2: Vec<f64> = alpha2
            .iter()
            .map(|a| 2.5 + 20.0 * (a + 0.02).cos())
            .collect();
        for second_harmonic in [true, false] {
            let mut problem = EmBothPasses::new([&alpha1, &alpha2], [&y1, &y2]);
            problem.second_harmonic = second_harmonic;
            let n = problem.num_params();
            let m = problem.num_residuals();
            let x = DVector::from_column_slice(&[0.013, -0.021, 2.9, 2.6, 19.5, 0.3][..n]);
            let mut r = DVector::zeros(m);
            problem.residuals(&x, &mut r);
            // Pass 1's first row and pass 2's first row, by the model itself.
            let row = |a: f64, c: f64, a0: f64, y: f64| {
                let phi = a - a0;
                let a2 = if second_harmonic { x[5] } else { 0.0 };
                c + x[4] * phi.cos() + a2 * (2.0 * phi).cos() - y
            };
            assert!((r[0] - row(alpha1[0], x[2], x[0], y1[0])).abs() < 1e-12);
            assert!((r[37] - row(alpha2[0], x[3], x[1], y2[0])).abs() < 1e-12);
            let mut j = DMatrix::from_element(m, n, f64::NAN);
            problem.jacobian(&x, &mut j);
            for c in 0..n {
                let h = 1e-6;
                let (mut xp, mut xm) = (x.clone(), x.clone());
                xp[c] += h;
                xm[c] -= h;
                let (mut rp, mut rm) = (DVector::zeros(m), DVector::zeros(m));
                problem.residuals(&xp, &mut rp);
                problem.residuals(&xm, &mut rm);
                for i in 0..m {
                    let fd = (rp[i] - rm[i]) / (2.0 * h);
                    assert!(
                        (j[(i, c)] - fd).abs() < 1e-6,
                        "harmonic {second_harmonic}, row {i}, column {c}: {} vs {fd}",
                        j[(i, c)]
                    );
                }
            }
        }
    }
}
