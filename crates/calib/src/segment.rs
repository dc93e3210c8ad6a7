//! S-9: the paper's 5-section blended function f_cp (eq. 1-5).
//!
//! Time and value are normalised to [0, 1]. Sections 1, 3, 5 are constants
//! Y_k, sections 2 and 4 sinusoids f_{s,k}(t) = A sin(2π t/T − π C/T) + B,
//! blended at t_{C,k|k+1} by ½ tanh(5 (t − t_C)/t_R) with one constant t_R.

use ctcr_lsq::{
    NoiseVariance, Precision, Problem, Report, TerminationReason, TrustRegionReflective,
};
use nalgebra::{DMatrix, DVector, Matrix3, Matrix4, Vector3, Vector4};
use serde::Serialize;
use std::cell::RefCell;
use std::f64::consts::PI;

/// Names of the 15 coefficients, in the order of eq. 4: the order of
/// [`SegmentParams::to_vector`], of the solver's parameter vector and of
/// the gradient [`f_cp`] fills.
pub const PARAM_NAMES: [&str; 15] = [
    "t_c12", "t_c23", "t_c34", "t_c45", "A2", "B2", "C2", "T2", "A4", "B4", "C4", "T4", "Y1", "Y3",
    "Y5",
];

/// One sinusoid section of eq. 2, f_s(t) = A sin(2π t/T − π C/T) + B, in
/// normalised units.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Sinusoid {
    /// Amplitude A.
    pub amplitude: f64,
    /// Offset B.
    pub offset: f64,
    /// Phase C (normalised time; the sine's argument is 2πt/T − πC/T).
    pub phase: f64,
    /// Period T (normalised time).
    pub period: f64,
}

impl Sinusoid {
    /// Its argument ψ = 2πt/T − πC/T at normalised time t.
    pub fn psi(&self, t: f64) -> f64 {
        (2.0 * PI * t - PI * self.phase) / self.period
    }

    /// `[A, B, C, T]`.
    pub fn to_array(self) -> [f64; 4] {
        [self.amplitude, self.offset, self.phase, self.period]
    }

    /// From `[A, B, C, T]`.
    pub fn from_array([amplitude, offset, phase, period]: [f64; 4]) -> Self {
        Self {
            amplitude,
            offset,
            phase,
            period,
        }
    }
}

/// The 15 coefficients of eq. 4 by name (normalised units).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct SegmentParams {
    /// Section boundaries t_{C,1|2}, t_{C,2|3}, t_{C,3|4}, t_{C,4|5}.
    pub t_c: [f64; 4],
    /// Section 2: the first pass.
    pub pass1: Sinusoid,
    /// Section 4: the second pass.
    pub pass2: Sinusoid,
    /// Constant levels Y1, Y3, Y5 of sections 1, 3 and 5 (the rests).
    pub levels: [f64; 3],
}

impl SegmentParams {
    /// The solver's parameter vector, in the order of [`PARAM_NAMES`].
    pub fn to_vector(&self) -> [f64; 15] {
        let mut x = [0.0; 15];
        x[T_C_INDICES].copy_from_slice(&self.t_c);
        x[4..8].copy_from_slice(&self.pass1.to_array());
        x[8..12].copy_from_slice(&self.pass2.to_array());
        x[LEVEL_INDICES].copy_from_slice(&self.levels);
        x
    }

    /// From the solver's parameter vector (order of [`PARAM_NAMES`]).
    pub fn from_vector(x: &[f64; 15]) -> Self {
        Self {
            t_c: [x[0], x[1], x[2], x[3]],
            pass1: Sinusoid::from_array([x[4], x[5], x[6], x[7]]),
            pass2: Sinusoid::from_array([x[8], x[9], x[10], x[11]]),
            levels: [x[12], x[13], x[14]],
        }
    }

    /// From the solver's `DVector` (15 entries, as the problem declares).
    fn from_solver(x: &DVector<f64>) -> Self {
        Self::from_vector(&std::array::from_fn(|k| x[k]))
    }
}

/// Bounds of each sinusoid section's period T (normalised time).
const PERIOD_BOUNDS: (f64, f64) = (1e-3, 8.0);

/// Where the boundaries t_C sit in the solver's vector ([`PARAM_NAMES`]).
pub(crate) const T_C_INDICES: std::ops::Range<usize> = 0..4;

/// Where the sections' periods T2 and T4 sit in the solver's vector.
const PERIOD_INDICES: [usize; 2] = [7, 11];

/// Where the levels Y1, Y3, Y5 sit in the solver's vector.
pub(crate) const LEVEL_INDICES: std::ops::Range<usize> = 12..15;

/// Beyond this argument `tanh` rounds to exactly ±1 in f64.
const TANH_SATURATES: f64 = 19.5;

/// f_cp and its gradient with respect to the 15 coefficients (in the order
/// of [`PARAM_NAMES`]) at normalised time t.
pub fn f_cp(t: f64, params: &SegmentParams, t_r: f64, grad: Option<&mut [f64; 15]>) -> f64 {
    let blend = Blend::at(t, params, t_r);
    if let Some(g) = grad {
        blend.gradient(params, g);
    }
    blend.value(params)
}

/// The parts of f_cp at one t that depend only on the coefficients it is
/// nonlinear in (the boundaries, each sinusoid's phase and period): the
/// blending weights and the sinusoids' sin ψ, cos ψ and ψ. Value and
/// gradient follow from them by products alone.
#[derive(Debug, Clone, Copy, Default)]
struct Blend {
    /// 0.5 + blf at each boundary (rising 0 → 1).
    a: [f64; 4],
    /// 1 − a.
    b: [f64; 4],
    /// −d a / d t_c.
    w: [f64; 4],
    /// (sin ψ, cos ψ, ψ) of sections 2 and 4; `None` where the section's
    /// blending weight is exactly zero (tanh saturated in floating point):
    /// it then contributes nothing to f or its gradient.
    sine: [Option<(f64, f64, f64)>; 2],
}

impl Blend {
    fn at(t: f64, params: &SegmentParams, t_r: f64) -> Self {
        let mut a = [0.0; 4];
        let mut w = [0.0; 4];
        // |t − t_C| beyond which 5 (t − t_C)/t_R is past TANH_SATURATES
        // (or within rounding of it, where tanh is ±1 all the same).
        let far = TANH_SATURATES * t_r / 5.0;
        for k in 0..4 {
            let dt = t - params.t_c[k];
            if dt.abs() > far {
                // tanh = ±1: the same a and a zero derivative, without the
                // two divisions (most samples are far from all but one
                // boundary).
                a[k] = if dt > 0.0 { 1.0 } else { 0.0 };
                continue;
            }
            let x = 5.0 * dt / t_r;
            // tanh is exactly ±1 in f64 beyond |x| ≈ 19.06: skip the call.
            let th = if x.abs() > TANH_SATURATES {
                x.signum()
            } else {
                x.tanh()
            };
            a[k] = 0.5 + 0.5 * th;
            w[k] = 0.5 * (1.0 - th * th) * 5.0 / t_r;
        }
        let b = [1.0 - a[0], 1.0 - a[1], 1.0 - a[2], 1.0 - a[3]];
        let sine = |s: &Sinusoid, weight: f64| {
            (weight != 0.0).then(|| {
                let psi = s.psi(t);
                let (sin, cos) = psi.sin_cos();
                (sin, cos, psi)
            })
        };
        let sine = [
            sine(&params.pass1, a[0] * b[1]),
            sine(&params.pass2, a[2] * b[3]),
        ];
        Self { a, b, w, sine }
    }

    /// Section k's sinusoid A sin ψ + B and its gradient in (A, B, C, T).
    fn sinusoid(&self, k: usize, s: &Sinusoid) -> (f64, [f64; 4]) {
        match self.sine[k] {
            None => (0.0, [0.0; 4]),
            Some((sin, cos, psi)) => {
                let (amp, per) = (s.amplitude, s.period);
                (
                    amp * sin + s.offset,
                    [sin, 1.0, -amp * cos * PI / per, -amp * cos * psi / per],
                )
            }
        }
    }

    fn value(&self, params: &SegmentParams) -> f64 {
        let (a, b) = (&self.a, &self.b);
        let s2 = self.sinusoid(0, &params.pass1).0;
        let s4 = self.sinusoid(1, &params.pass2).0;
        let [y1, y3, y5] = params.levels;
        y1 * b[0] + a[0] * s2 * b[1] + a[1] * y3 * b[2] + a[2] * s4 * b[3] + a[3] * y5
    }

    fn gradient(&self, params: &SegmentParams, g: &mut [f64; 15]) {
        let (a, b, w) = (&self.a, &self.b, &self.w);
        let (s2, ds2) = self.sinusoid(0, &params.pass1);
        let (s4, ds4) = self.sinusoid(1, &params.pass2);
        let [y1, y3, y5] = params.levels;
        g[0] = w[0] * (y1 - s2 * b[1]);
        g[1] = w[1] * (a[0] * s2 - y3 * b[2]);
        g[2] = w[2] * (a[1] * y3 - s4 * b[3]);
        g[3] = w[3] * (a[2] * s4 - y5);
        for k in 0..4 {
            g[4 + k] = a[0] * b[1] * ds2[k];
            g[8 + k] = a[2] * b[3] * ds4[k];
        }
        g[12] = b[0];
        g[13] = a[1] * b[2];
        g[14] = a[3];
    }
}

/// Least-squares problem of eq. 5 on normalised data. Its data are fixed
/// at construction ([`SegmentationProblem::new`]): the blends it keeps
/// between a residual and a Jacobian evaluation belong to them.
pub struct SegmentationProblem<'a> {
    /// The normalised points and their weights.
    points: Points<'a>,
    /// Blending half-width t_R (normalised time).
    t_r: f64,
    /// Each point's [`Blend`] at the coefficients of the last residual
    /// evaluation: the solver asks for the Jacobian where it last evaluated
    /// the residuals, so tanh and sin_cos run once per point, not twice.
    blends: RefCell<(DVector<f64>, Vec<Blend>)>,
}

impl<'a> SegmentationProblem<'a> {
    /// Eq. 5 on `points` with blending half-width `t_r`.
    pub fn new(points: Points<'a>, t_r: f64) -> Self {
        Self {
            points,
            t_r,
            blends: RefCell::new((DVector::zeros(0), Vec::new())),
        }
    }

    fn weight(&self, i: usize) -> f64 {
        self.points.weight.map_or(1.0, |w| w[i])
    }
}

/// A series averaged over bins of equal width in normalised time: the
/// time and value means of the samples in each bin, and √(count) as the
/// weight of its residual, so the weighted cost of eq. 5 on the bins is the
/// full cost up to the spread within bins (a constant) and the curvature of
/// f_cp across a bin. S-9 only has to place the four t_C; with bins of the
/// blending width t_R the blend (which rises over ~0.4 t_R) is still placed
/// to a fraction of a bin, and a recording of thousands of samples fits on
/// a few hundred points.
#[derive(Debug, Clone, PartialEq)]
pub struct Binned {
    /// Mean normalised time per bin.
    pub t: Vec<f64>,
    /// Mean normalised value per bin.
    pub v: Vec<f64>,
    /// √(samples in the bin).
    pub weight: Vec<f64>,
}

impl Binned {
    /// Bins `(t, v)` (sorted in `t`) at `width`; empty bins are left out.
    pub fn new(t: &[f64], v: &[f64], width: f64) -> Self {
        let mut out = Binned {
            t: Vec::new(),
            v: Vec::new(),
            weight: Vec::new(),
        };
        let (mut sum_t, mut sum_v, mut count, mut bin) = (0.0, 0.0, 0usize, i64::MIN);
        let close = |sum_t: f64, sum_v: f64, count: usize, out: &mut Binned| {
            if count > 0 {
                let n = count as f64;
                out.t.push(sum_t / n);
                out.v.push(sum_v / n);
                out.weight.push(n.sqrt());
            }
        };
        for (&ti, &vi) in t.iter().zip(v) {
            let b = (ti / width).floor() as i64;
            if b != bin {
                close(sum_t, sum_v, count, &mut out);
                (sum_t, sum_v, count, bin) = (0.0, 0.0, 0, b);
            }
            sum_t += ti;
            sum_v += vi;
            count += 1;
        }
        close(sum_t, sum_v, count, &mut out);
        out
    }

    /// The bins as weighted points.
    pub fn points(&self) -> Points<'_> {
        Points {
            t: &self.t,
            v: &self.v,
            weight: Some(&self.weight),
        }
    }

    /// Number of bins.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// Whether there is no bin.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }
}

impl Problem for SegmentationProblem<'_> {
    fn num_params(&self) -> usize {
        15
    }
    fn num_residuals(&self) -> usize {
        self.points.len()
    }
    fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) {
        let p = SegmentParams::from_solver(x);
        let mut cache = self.blends.borrow_mut();
        let (at, blends) = &mut *cache;
        blends.clear();
        blends.extend(self.points.t.iter().map(|&t| Blend::at(t, &p, self.t_r)));
        at.clone_from(x);
        for (i, blend) in blends.iter().enumerate() {
            r[i] = self.weight(i) * (blend.value(&p) - self.points.v[i]);
        }
    }
    fn jacobian(&self, x: &DVector<f64>, j: &mut DMatrix<f64>) {
        let p = SegmentParams::from_solver(x);
        let cache = self.blends.borrow();
        let cached = cache.0 == *x && cache.1.len() == self.points.len();
        let mut g = [0.0; 15];
        for i in 0..self.points.len() {
            let fresh;
            let blend = if cached {
                &cache.1[i]
            } else {
                fresh = Blend::at(self.points.t[i], &p, self.t_r);
                &fresh
            };
            blend.gradient(&p, &mut g);
            let w = self.weight(i);
            for k in 0..15 {
                j[(i, k)] = w * g[k];
            }
        }
    }
    fn bounds(&self) -> (DVector<f64>, DVector<f64>) {
        let inf = f64::INFINITY;
        let mut lb = DVector::from_element(15, -inf);
        let mut ub = DVector::from_element(15, inf);
        for k in T_C_INDICES {
            lb[k] = 0.0;
            ub[k] = 1.0;
        }
        for k in PERIOD_INDICES {
            (lb[k], ub[k]) = PERIOD_BOUNDS;
        }
        (lb, ub)
    }
}

fn params_as_list<S: serde::Serializer>(p: &SegmentParams, s: S) -> Result<S::Ok, S::Error> {
    serde::Serialize::serialize(&p.to_vector(), s)
}

/// Result of the segmentation fit.
#[derive(Debug, Clone, Serialize)]
pub struct Segmentation {
    /// The 15 coefficients of eq. 4 (normalised units); written as the
    /// list in [`PARAM_NAMES`] order, as `result.json` always had it.
    #[serde(serialize_with = "params_as_list")]
    pub params: SegmentParams,
    /// Blending half-width used (normalised).
    pub t_r: f64,
    /// Fit diagnostics.
    pub fit: FitDiagnostics,
}

/// Diagnostics of one least-squares fit, for JSON output.
#[derive(Debug, Clone, Serialize)]
pub struct FitDiagnostics {
    /// Samples used.
    pub samples: usize,
    /// RMS of the residuals (in the fitted data's unit).
    pub residual_rms: f64,
    /// Outer iterations.
    pub iterations: usize,
    /// Residual evaluations.
    pub evaluations: usize,
    /// Why the solver stopped (its SciPy-style short name in JSON).
    pub termination: TerminationReason,
}

impl FitDiagnostics {
    /// From a solver report.
    pub fn from_report(r: &Report) -> Self {
        Self {
            samples: r.residuals.len(),
            residual_rms: r.residual_rms(),
            iterations: r.iterations,
            evaluations: r.nfev,
            termination: r.termination,
        }
    }
}

/// Relative tolerance of the S-9 fit on cost and step. The boundaries only
/// select each pass's samples (trimmed again afterwards), so they are needed
/// to a fraction of the blending width, not to the last digit.
const SEGMENT_TOL: f64 = 1e-4;

/// How near its minimum S-9 may stop, in noise standard errors: each
/// boundary t_C and level Y within this many of where the Gauss–Newton step
/// puts it.
const SEGMENT_PRECISION: f64 = 1.0;

/// S-9's stop once its boundaries and levels are within
/// [`SEGMENT_PRECISION`] (the noise from the residuals' second
/// differences: the blend's smooth misfit at the passes' ends is not
/// noise). They are all that the later steps use of it: the boundaries
/// select each pass's samples, the levels trim them. The sinusoids'
/// amplitudes and periods, free to trade along a valley of the cost,
/// would otherwise keep a fit going for several evaluations that move
/// no boundary by a fraction of its uncertainty.
///
/// The other parameters are left out of the test (`all` = ∞), and so are
/// never held on a bound by it: a period whose Gauss–Newton step would
/// cross its bound keeps the fit going.
fn segment_precision() -> Precision {
    Precision {
        all: f64::INFINITY,
        each: T_C_INDICES
            .chain(LEVEL_INDICES)
            .map(|k| (k, SEGMENT_PRECISION))
            .collect(),
        variance: NoiseVariance::SecondDifferences,
    }
}

/// The solver of S-9's fit ([`fit`]).
pub(crate) fn solver() -> TrustRegionReflective {
    TrustRegionReflective {
        ftol: SEGMENT_TOL,
        xtol: SEGMENT_TOL,
        max_nfev: Some(1500),
        precision: Some(segment_precision()),
        ..TrustRegionReflective::default()
    }
}

/// Fits eq. 5 to `points` from start values `p0`.
pub fn fit(
    points: &Points,
    t_r: f64,
    p0: &SegmentParams,
) -> Result<(Segmentation, Report), ctcr_lsq::LsqError> {
    let problem = SegmentationProblem::new(*points, t_r);
    let report = solver().minimize(&problem, DVector::from_column_slice(&p0.to_vector()))?;
    Ok((
        Segmentation {
            params: SegmentParams::from_solver(&report.x),
            t_r,
            fit: FitDiagnostics::from_report(&report),
        },
        report,
    ))
}

/// The indices of the times in [a, b] (empty when b < a): one run, as
/// `tn` increases (a `TimeSeries`' times do), found by two binary searches.
pub(crate) fn time_range(tn: &[f64], a: f64, b: f64) -> std::ops::Range<usize> {
    debug_assert!(tn.windows(2).all(|w| w[1] > w[0]), "times increase");
    let lo = tn.partition_point(|&x| x < a);
    lo..tn.partition_point(|&x| x <= b).max(lo)
}

/// Start values of a sinusoid section that forms one bump between `t_a`
/// and `t_b` from `base` to `extreme` and back: one full period, the
/// minimum of sin at t_a. Suits peaked signals (Hall) whose active part is
/// much shorter than a revolution.
pub fn bump_start(t_a: f64, t_b: f64, base: f64, extreme: f64) -> Sinusoid {
    let per = (t_b - t_a).max(1e-3);
    let amp = 0.5 * (extreme - base);
    Sinusoid::from_array([amp, base + amp, 2.0 * t_a + 0.5 * per, per])
}

/// Points of a series, sorted in time, with the weight of each residual
/// (`None`: all 1): the samples, or the bins S-9 fits ([`Binned`]).
#[derive(Debug, Clone, Copy)]
pub struct Points<'a> {
    /// Normalised times, increasing.
    pub t: &'a [f64],
    /// Normalised values.
    pub v: &'a [f64],
    /// Weight of each residual.
    pub weight: Option<&'a [f64]>,
}

impl<'a> Points<'a> {
    /// The points with t in [a, b].
    pub fn between(&self, a: f64, b: f64) -> Points<'a> {
        let range = time_range(self.t, a, b);
        Points {
            t: &self.t[range.clone()],
            v: &self.v[range.clone()],
            weight: self.weight.map(|w| &w[range]),
        }
    }

    fn len(&self) -> usize {
        self.t.len()
    }

    /// (t, v, weight²) of each point.
    fn weighted(&self) -> impl Iterator<Item = (f64, f64, f64)> + '_ {
        let w = |i: usize| self.weight.map_or(1.0, |w| w[i] * w[i]);
        self.t
            .iter()
            .zip(self.v)
            .enumerate()
            .map(move |(i, (&t, &v))| (t, v, w(i)))
    }

    /// Weighted mean time.
    fn mid_time(&self) -> f64 {
        let (sum_wt, sum_w) = self
            .weighted()
            .fold((0.0, 0.0), |(a, b), (t, _, w)| (a + w * t, b + w));
        sum_wt / sum_w
    }
}

/// A sinusoid as a sin ωτ + b cos ωτ + B in the time τ = t − t_mid from
/// its points' middle: eq. 2's section with amplitude and phase entering
/// linearly for a fixed ω (A sin(ωt − φ) = a sin ωτ + b cos ωτ for
/// a = A cos(φ − ωt_mid), b = −A sin(φ − ωt_mid)), and sin and cos of
/// comparable size over the points.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Centred {
    a: f64,
    b: f64,
    offset: f64,
    omega: f64,
    t_mid: f64,
}

impl Centred {
    /// As eq. 2's sinusoid: its amplitude of the sign of `like`'s, its
    /// phase C (defined modulo 2T) the one nearest `like`'s.
    fn to_sinusoid(self, like: &Sinusoid) -> Sinusoid {
        let period = 2.0 * PI / self.omega;
        let magnitude = self.a.hypot(self.b);
        if magnitude.is_nan() || magnitude <= 0.0 {
            // No sinusoid (flat points): no phase to take from it.
            return Sinusoid {
                amplitude: 0.0,
                offset: self.offset,
                period,
                ..*like
            };
        }
        let sign = if like.amplitude < 0.0 { -1.0 } else { 1.0 };
        let amplitude = sign * magnitude;
        // a sin ωτ + b cos ωτ = A sin(ωτ + θ).
        let theta = (self.b / amplitude).atan2(self.a / amplitude);
        // ψ = ω(t − t_mid) + θ = 2πt/T − πC/T.
        let phase = 2.0 * self.t_mid - theta * period / PI;
        let turns = ((like.phase - phase) / (2.0 * period)).round();
        Sinusoid {
            amplitude,
            offset: self.offset,
            phase: phase + 2.0 * period * turns,
            period,
        }
    }

    /// The least-squares a, b and B for `points` at `omega`; `None` when
    /// their normal equations are singular to 1e-10 of their scale (the
    /// points see too little of the sinusoid to tell the three apart).
    fn linear_fit(omega: f64, points: &Points) -> Option<Self> {
        if points.len() < 4 {
            return None;
        }
        let t_mid = points.mid_time();
        let mut normal = Matrix3::<f64>::zeros();
        let mut rhs = Vector3::<f64>::zeros();
        for (t, v, w) in points.weighted() {
            let (sin, cos) = (omega * (t - t_mid)).sin_cos();
            let basis = Vector3::new(sin, cos, 1.0);
            normal += w * basis * basis.transpose();
            rhs += w * v * basis;
        }
        let scale = normal.diagonal().max();
        let chol = normal.cholesky()?;
        let pivot = chol.l_dirty().diagonal().min();
        // A NaN (a non-finite point) is refused too.
        if (pivot * pivot).is_nan() || pivot * pivot <= 1e-10 * scale {
            return None;
        }
        let [a, b, offset] = chol.solve(&rhs).into();
        // A non-finite value, which the normal matrix does not see.
        if !(a.is_finite() && b.is_finite() && offset.is_finite()) {
            return None;
        }
        Some(Self {
            a,
            b,
            offset,
            omega,
            t_mid,
        })
    }
}

/// `s` with its amplitude, phase and offset the least-squares ones for
/// `points` at its period (see [`Centred`]); where the points do not tell
/// the three apart (a section that sees only a sliver of a long
/// sinusoid), its amplitude and offset alone at its phase; `s` unchanged
/// where they do not determine even those.
pub fn with_linear_fit(s: Sinusoid, points: &Points) -> Sinusoid {
    match Centred::linear_fit(2.0 * PI / s.period, points) {
        Some(c) => c.to_sinusoid(&s),
        None => with_amplitude_fit(s, points),
    }
}

/// `s` fitted to `points` with its period free as well: from
/// [`with_linear_fit`]'s amplitude, phase and offset at its period,
/// Gauss–Newton steps in all four (a, b, B and ω of [`Centred`]), each
/// kept only where it lowers the cost (halved up to
/// [`PERIOD_FIT_HALVINGS`] times until it does), until a full step has
/// moved ω by less than [`SEGMENT_TOL`] of itself or after
/// [`PERIOD_FIT_ITERATIONS`] steps, the period within S-9's bounds.
///
/// A sinusoid section's period follows from the joint speed only roughly
/// (the speed averages over the pass's acceleration, the tip path is not
/// a circle about the tube axis), and S-9 from a period a few per cent
/// off crawls along the valley of period and amplitude for ten
/// evaluations or more. A four-parameter fit from a start this near
/// needs no trust region: a few Gauss–Newton steps on 4 × 4 normal
/// equations, a fifth of what the general solver spends on its
/// bookkeeping. `s`'s linear fit where the points do not determine the
/// three linear terms (see [`Centred::linear_fit`]).
pub fn with_period_fit(s: Sinusoid, points: &Points) -> Sinusoid {
    let Some(mut here) = Centred::linear_fit(2.0 * PI / s.period, points) else {
        return with_amplitude_fit(s, points);
    };
    let (omega_lo, omega_hi) = (2.0 * PI / PERIOD_BOUNDS.1, 2.0 * PI / PERIOD_BOUNDS.0);
    let Some(mut lin) = here.linearised(points) else {
        return here.to_sinusoid(&s);
    };
    'steps: for _ in 0..PERIOD_FIT_ITERATIONS {
        let mut step = lin.step;
        for halvings in 0..=PERIOD_FIT_HALVINGS {
            let trial = here.moved_by(&step);
            if (omega_lo..=omega_hi).contains(&trial.omega) {
                if let Some(trial_lin) = trial.linearised(points) {
                    if trial_lin.cost < lin.cost {
                        (here, lin) = (trial, trial_lin);
                        // Converged when a full step moved ω that little
                        // (near the minimum the next is smaller still); a
                        // small halved step says nothing of the distance.
                        if halvings == 0 && step[3].abs() < SEGMENT_TOL * here.omega {
                            break 'steps;
                        }
                        continue 'steps;
                    }
                }
            }
            step *= 0.5;
        }
        break;
    }
    here.to_sinusoid(&s)
}

/// Gauss–Newton steps of [`with_period_fit`] at most.
const PERIOD_FIT_ITERATIONS: usize = 20;

/// Halvings of a Gauss–Newton step that does not lower the cost before
/// [`with_period_fit`] stops.
const PERIOD_FIT_HALVINGS: usize = 4;

/// A [`Centred`] sinusoid's fit to points, linearised at its coefficients.
struct Linearised {
    /// ½ Σ w² r².
    cost: f64,
    /// The Gauss–Newton step in (a, b, B, ω).
    step: Vector4<f64>,
}

impl Centred {
    /// The coefficients moved by `step` in (a, b, B, ω).
    fn moved_by(&self, step: &Vector4<f64>) -> Self {
        Self {
            a: self.a + step[0],
            b: self.b + step[1],
            offset: self.offset + step[2],
            omega: self.omega + step[3],
            t_mid: self.t_mid,
        }
    }

    /// The cost and Gauss–Newton step of its fit to `points`, from one
    /// pass over them (the residual r = a sin ωτ + b cos ωτ + B − v and its
    /// gradient (sin ωτ, cos ωτ, 1, τ(a cos ωτ − b sin ωτ))); `None` where
    /// the normal equations do not factor or are not finite.
    fn linearised(&self, points: &Points) -> Option<Linearised> {
        let mut normal = Matrix4::<f64>::zeros();
        let mut rhs = Vector4::<f64>::zeros();
        let mut cost = 0.0;
        for (t, v, w) in points.weighted() {
            let tau = t - self.t_mid;
            let (sin, cos) = (self.omega * tau).sin_cos();
            let r = self.a * sin + self.b * cos + self.offset - v;
            let grad = Vector4::new(sin, cos, 1.0, tau * (self.a * cos - self.b * sin));
            normal += w * grad * grad.transpose();
            rhs += w * r * grad;
            cost += w * r * r;
        }
        if !cost.is_finite() {
            return None;
        }
        let step = -normal.cholesky()?.solve(&rhs);
        step.iter().all(|x| x.is_finite()).then_some(Linearised {
            cost: 0.5 * cost,
            step,
        })
    }
}

/// The time nearest `t0` at which `s` takes the value `y`: where a
/// sinusoid section meets the constant level beside it. `t0` when `s`
/// never takes that value, or only more than a quarter period away.
pub fn crossing(s: &Sinusoid, y: f64, t0: f64) -> f64 {
    let u = (y - s.offset) / s.amplitude;
    // NaN (a zero amplitude over a zero difference) is refused too.
    if u.is_nan() || u.abs() > 1.0 {
        return t0;
    }
    let psi0 = s.psi(t0);
    let nearest = |root: f64| root + 2.0 * PI * ((psi0 - root) / (2.0 * PI)).round();
    let (r1, r2) = (nearest(u.asin()), nearest(PI - u.asin()));
    let psi = if (r1 - psi0).abs() <= (r2 - psi0).abs() {
        r1
    } else {
        r2
    };
    if (psi - psi0).abs() > 0.5 * PI {
        return t0;
    }
    (psi * s.period + PI * s.phase) / (2.0 * PI)
}

/// Amplitude and offset alone (see [`with_linear_fit`]).
fn with_amplitude_fit(s: Sinusoid, points: &Points) -> Sinusoid {
    if points.len() < 3 {
        return s;
    }
    // The regression of `identify::offset_gain`, weighted, but refusing a
    // basis whose spread is below 1e-12 of its square sum (a section that
    // sees only the top of a long sinusoid): its amplitude would be ill
    // determined, and the start from one sample and an edge is kept.
    let (mut sw, mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (t, v, w) in points.weighted() {
        let x = s.psi(t).sin();
        sw += w;
        sx += w * x;
        sy += w * v;
        sxx += w * x * x;
        sxy += w * x * v;
    }
    let sxx_c = sxx - sx * sx / sw;
    if sxx_c.is_nan() || sxx_c <= 1e-12 * sxx.max(1e-300) {
        return s;
    }
    let amplitude = (sxy - sx * sy / sw) / sxx_c;
    let offset = (sy - amplitude * sx) / sw;
    Sinusoid {
        amplitude,
        offset,
        ..s
    }
}

/// Sum of squared (weighted) residuals of eq. 5 at `p`.
pub fn cost(points: &Points, t_r: f64, p: &SegmentParams) -> f64 {
    points
        .weighted()
        .map(|(t, v, w2)| w2 * (f_cp(t, p, t_r, None) - v).powi(2))
        .sum()
}

/// Start values of a sinusoid section from the physics of the
/// pass: the signal is close to a sinusoid of the *tip angle*, so its period
/// in time is one revolution at the joint speed, `period = 360° / speed`
/// (normalised time). Its extremum `extreme` lies at `t_ext`; at `t_edge`, a
/// time where the section meets the adjacent constant, it equals `edge`.
pub fn sinusoid_start(period: f64, t_ext: f64, extreme: f64, t_edge: f64, edge: f64) -> Sinusoid {
    // Inside the fit's bounds, twice the lowest from it.
    let per = period.clamp(2.0 * PERIOD_BOUNDS.0, PERIOD_BOUNDS.1);
    // A sin(2πt/T − πC/T) + B peaks (for A > 0) where the argument is π/2.
    let c = 2.0 * (t_ext - 0.25 * per);
    let drop = 1.0 - (2.0 * PI * (t_ext - t_edge) / per).cos();
    let amp = if drop > 1e-3 {
        (extreme - edge) / drop
    } else {
        0.5 * (extreme - edge)
    };
    Sinusoid::from_array([amp, extreme - amp, c, per])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jacobian_matches_finite_differences() {
        let p = [
            0.2, 0.4, 0.6, 0.8, 0.3, 0.5, 0.45, 0.2, -0.2, 0.5, 1.25, 0.2, 0.9, 0.8, 0.9,
        ];
        let mut g = [0.0; 15];
        for &t in &[0.1, 0.21, 0.3, 0.41, 0.55, 0.62, 0.7, 0.79, 0.95] {
            f_cp(t, &SegmentParams::from_vector(&p), 0.02, Some(&mut g));
            for k in 0..15 {
                let h = 1e-7;
                let mut q = p;
                q[k] += h;
                let up = f_cp(t, &SegmentParams::from_vector(&q), 0.02, None);
                q[k] -= 2.0 * h;
                let dn = f_cp(t, &SegmentParams::from_vector(&q), 0.02, None);
                let fd = (up - dn) / (2.0 * h);
                assert!(
                    (fd - g[k]).abs() < 1e-5 * (1.0 + fd.abs()),
                    "k={k} t={t}: {fd} vs {}",
                    g[k]
                );
            }
        }
    }

    /// The named struct and the solver's vector are one parameter set in
    /// the order of the names, both ways.
    #[test]
    fn named_parameters_round_trip_through_the_solver_vector() {
        let x: [f64; 15] = std::array::from_fn(|k| k as f64 + 0.5);
        let p = SegmentParams::from_vector(&x);
        assert_eq!(p.to_vector(), x);
        assert_eq!(p.t_c, [0.5, 1.5, 2.5, 3.5]);
        assert_eq!((p.pass1.amplitude, p.pass1.period), (4.5, 7.5));
        assert_eq!((p.pass2.offset, p.pass2.phase), (9.5, 10.5));
        assert_eq!(p.levels, [12.5, 13.5, 14.5]);
        assert_eq!(PARAM_NAMES[7], "T2");
        assert_eq!(PARAM_NAMES[13], "Y3");
    }

    #[test]
    fn bins_average_time_and_value_and_weigh_by_their_counts() {
        let t = [0.01, 0.02, 0.03, 0.26, 0.27, 0.9];
        let v = [1.0, 2.0, 3.0, 5.0, 7.0, 4.0];
        let b = Binned::new(&t, &v, 0.25);
        // Bins [0, 0.25), [0.25, 0.5) and [0.75, 1): the empty one is left out.
        assert_eq!(b.len(), 3);
        assert!((b.t[0] - 0.02).abs() < 1e-15 && b.v[0] == 2.0);
        assert!((b.t[1] - 0.265).abs() < 1e-15 && b.v[1] == 6.0);
        assert_eq!((b.t[2], b.v[2]), (0.9, 4.0));
        assert_eq!(b.weight, vec![3f64.sqrt(), 2f64.sqrt(), 1.0]);
        // The weighted cost of a constant model on the bins is the full
        // cost less the (constant) spread within the bins.
        let p = [
            2.0, 2.0, 2.0, 2.0, 0.0, 4.0, 0.0, 1.0, 0.0, 4.0, 0.0, 1.0, 4.0, 4.0, 4.0,
        ];
        let p = SegmentParams::from_vector(&p);
        let full = cost(&unweighted(&t, &v), 0.01, &p);
        let spread = 2.0 + 2.0; // (1-2)²+(3-2)² and (5-6)²+(7-6)²
        let binned = cost(&b.points(), 0.01, &p);
        assert!((full - spread - binned).abs() < 1e-9, "{full} {binned}");
    }

    fn unweighted<'a>(t: &'a [f64], v: &'a [f64]) -> Points<'a> {
        Points { t, v, weight: None }
    }

    /// Samples of `s` at `t`.
    fn samples_of(s: &Sinusoid, t: &[f64]) -> Vec<f64> {
        t.iter().map(|&t| f_cp_section(s, t)).collect()
    }

    /// The least-squares amplitude, phase and offset at a given period:
    /// exact for samples of such a sinusoid, from a start of the wrong
    /// phase (the phase the one nearest the start's of those equal modulo
    /// 2T); a section whose samples all share one time (nothing to tell
    /// amplitude from offset) keeps them.
    #[test]
    fn linear_fit_recovers_amplitude_phase_and_offset() {
        let truth = Sinusoid::from_array([-0.8, 0.9, 0.3, 1.7]);
        let t: Vec<f64> = (0..40).map(|k| 0.2 + 0.01 * f64::from(k)).collect();
        let v = samples_of(&truth, &t);
        for turns in [-1.0, 0.0, 2.0] {
            let start = Sinusoid::from_array([-0.1, 0.2, 0.5 + 2.0 * 1.7 * turns, 1.7]);
            let fitted = with_linear_fit(start, &unweighted(&t, &v));
            let want = [-0.8, 0.9, 0.3 + 2.0 * 1.7 * turns, 1.7];
            for (got, want) in fitted.to_array().into_iter().zip(want) {
                assert!((got - want).abs() < 1e-10, "{fitted:?} vs {want:?}");
            }
        }
        // A positive start amplitude: the same function, half a period on.
        let start = Sinusoid::from_array([0.1, 0.2, 0.3, 1.7]);
        let fitted = with_linear_fit(start, &unweighted(&t, &v));
        assert!((fitted.amplitude - 0.8).abs() < 1e-10, "{fitted:?}");
        for (got, want) in samples_of(&fitted, &t).iter().zip(&v) {
            assert!((got - want).abs() < 1e-10);
        }
        let (flat_t, flat_v) = ([0.5; 5], [0.3; 5]);
        assert_eq!(with_linear_fit(start, &unweighted(&flat_t, &flat_v)), start);
    }

    /// A section that sees a sliver of a long sinusoid (1/400 of its
    /// period) cannot tell cos from the offset: the linear fit refuses the
    /// three, and amplitude and offset alone at the start's phase and
    /// period are the least-squares ones, exact for samples of a sinusoid
    /// of that phase and period.
    #[test]
    fn a_sliver_gets_amplitude_and_offset_at_its_phase() {
        let (phase, period) = (0.3, 8.0);
        let truth = Sinusoid::from_array([0.6, 0.1, phase, period]);
        let t: Vec<f64> = (0..20).map(|k| 1.0 + 0.001 * f64::from(k)).collect();
        let v = samples_of(&truth, &t);
        let points = unweighted(&t, &v);
        assert!(Centred::linear_fit(2.0 * PI / period, &points).is_none());
        let start = Sinusoid::from_array([0.2, 0.0, phase, period]);
        let fitted = with_linear_fit(start, &points);
        for (got, want) in fitted.to_array().into_iter().zip(truth.to_array()) {
            assert!((got - want).abs() < 1e-8, "{fitted:?} vs {truth:?}");
        }
    }

    /// A point of weight w counts as w² points of weight 1 (the weight is
    /// that of its residual): the bins' fit is the samples'.
    #[test]
    fn a_weighted_point_counts_as_its_squared_weight_in_points() {
        let truth = Sinusoid::from_array([0.7, 0.2, 0.1, 1.3]);
        let t: Vec<f64> = (0..30).map(|k| 0.1 + 0.02 * f64::from(k)).collect();
        // Off the sinusoid, so that weights matter.
        let v: Vec<f64> = samples_of(&truth, &t)
            .iter()
            .enumerate()
            .map(|(k, v)| v + 0.05 * ((k * 7 % 5) as f64 - 2.0))
            .collect();
        let weight: Vec<f64> = (0..30)
            .map(|k| if k % 3 == 0 { 2.0 } else { 1.0 })
            .collect();
        let (mut t4, mut v4) = (Vec::new(), Vec::new());
        for k in 0..30 {
            let copies = if k % 3 == 0 { 4 } else { 1 };
            t4.extend(std::iter::repeat_n(t[k], copies));
            v4.extend(std::iter::repeat_n(v[k], copies));
        }
        let start = Sinusoid::from_array([0.5, 0.0, 0.0, 1.2]);
        let weighted = Points {
            t: &t,
            v: &v,
            weight: Some(&weight),
        };
        for fit in [with_linear_fit, with_period_fit] {
            let a = fit(start, &weighted).to_array();
            let b = fit(start, &unweighted(&t4, &v4)).to_array();
            for (a, b) in a.into_iter().zip(b) {
                assert!((a - b).abs() < 1e-6 * (1.0 + b.abs()), "{a} vs {b}");
            }
        }
    }

    /// With its period free, the fit finds a sinusoid's period from a
    /// start 10 % off, over half a period, where the period and amplitude
    /// trade along a valley.
    #[test]
    fn period_fit_recovers_the_period_from_a_start_off_by_a_tenth() {
        let truth = Sinusoid::from_array([-0.93, 0.95, 0.07, 0.93]);
        let t: Vec<f64> = (0..150).map(|k| 0.03 + 0.003 * f64::from(k)).collect();
        let v = samples_of(&truth, &t);
        for period in [0.84, 1.02] {
            let start = Sinusoid::from_array([-0.8, 0.9, 0.1, period]);
            let points = unweighted(&t, &v);
            let fitted = with_period_fit(start, &points);
            for (got, want) in fitted.to_array().into_iter().zip(truth.to_array()) {
                assert!((got - want).abs() < 1e-6, "{fitted:?} vs {truth:?}");
            }
            let linear = with_linear_fit(start, &points);
            assert_eq!(linear.period, period, "the linear fit keeps T");
        }
    }

    /// Where a sinusoid takes a value: the root nearest the time given, of
    /// the two per period; none (the time given) beyond its range or more
    /// than a quarter period away.
    #[test]
    fn crossing_finds_the_time_nearest_where_the_section_takes_a_level() {
        let s = Sinusoid::from_array([-0.9, 0.95, 0.06, 0.92]);
        for t_true in [0.03, 0.17, 0.42, 0.49] {
            let y = f_cp_section(&s, t_true);
            let found = crossing(&s, y, t_true + 0.01);
            assert!((found - t_true).abs() < 1e-12, "{t_true}: {found}");
        }
        assert_eq!(crossing(&s, 2.0, 0.3), 0.3, "above the sinusoid's top");
        // The sinusoid's top: its level is reached only there, 0.3 T away.
        let top = 0.5 * s.phase + 0.75 * s.period;
        let level = f_cp_section(&s, top);
        assert_eq!(
            crossing(&s, level - 1e-9, top + 0.3 * s.period),
            top + 0.3 * s.period
        );
        let flat = Sinusoid::from_array([0.0, 0.5, 0.0, 1.0]);
        assert_eq!(crossing(&flat, 0.5, 0.2), 0.2, "a zero amplitude");
    }

    fn f_cp_section(s: &Sinusoid, t: f64) -> f64 {
        s.amplitude * s.psi(t).sin() + s.offset
    }

    /// f64 tanh is exactly ±1 from well below TANH_SATURATES on, so the
    /// blend may treat a sample as saturated on either test: its argument
    /// past the constant, or its distance past the constant's time (the two
    /// differ by rounding).
    #[test]
    fn tanh_is_exactly_one_before_the_saturation_threshold() {
        for k in 0..=1000 {
            let x = 19.1 + (TANH_SATURATES - 19.1) * 1.001 * f64::from(k) / 1000.0;
            assert_eq!(x.tanh(), 1.0, "tanh({x})");
            assert_eq!((-x).tanh(), -1.0, "tanh(-{x})");
        }
    }

    #[test]
    fn blended_function_takes_the_section_values_away_from_the_joints() {
        let p = [
            0.2, 0.4, 0.6, 0.8, 0.3, 0.5, 0.45, 0.2, -0.2, 0.5, 1.25, 0.2, 0.9, 0.8, 0.7,
        ];
        let p = SegmentParams::from_vector(&p);
        assert!((f_cp(0.05, &p, 0.01, None) - 0.9).abs() < 1e-9);
        assert!((f_cp(0.5, &p, 0.01, None) - 0.8).abs() < 1e-9);
        assert!((f_cp(0.95, &p, 0.01, None) - 0.7).abs() < 1e-9);
        let s2 = 0.3 * (2.0 * PI * 0.3 / 0.2 - PI * 0.45 / 0.2).sin() + 0.5;
        assert!((f_cp(0.3, &p, 0.01, None) - s2).abs() < 1e-9);
    }
}
