//! S-9: the paper's 5-section blended function f_cp (eq. 1-5).
//!
//! Time and value are normalised to [0, 1]. Sections 1, 3, 5 are constants
//! Y_k, sections 2 and 4 sinusoids f_{s,k}(t) = A sin(2π t/T − π C/T) + B,
//! blended at t_{C,k|k+1} by ½ tanh(5 (t − t_C)/t_R) with one constant t_R.

use ctcr_lsq::{Problem, Report, TerminationReason, TrustRegionReflective};
use nalgebra::{DMatrix, DVector};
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
        x[..4].copy_from_slice(&self.t_c);
        x[4..8].copy_from_slice(&self.pass1.to_array());
        x[8..12].copy_from_slice(&self.pass2.to_array());
        x[12..].copy_from_slice(&self.levels);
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
    /// Normalised times.
    t: &'a [f64],
    /// Normalised values.
    v: &'a [f64],
    /// Weight of each residual (√ of the samples a bin averages); `None`:
    /// all 1.
    weight: Option<&'a [f64]>,
    /// Blending half-width t_R (normalised time).
    t_r: f64,
    /// Each sample's [`Blend`] at the coefficients of the last residual
    /// evaluation: the solver asks for the Jacobian where it last evaluated
    /// the residuals, so tanh and sin_cos run once per point, not twice.
    blends: RefCell<(DVector<f64>, Vec<Blend>)>,
}

impl<'a> SegmentationProblem<'a> {
    /// Eq. 5 on `(t, v)` with residual weights `weight` (`None`: all 1)
    /// and blending half-width `t_r`.
    pub fn new(t: &'a [f64], v: &'a [f64], weight: Option<&'a [f64]>, t_r: f64) -> Self {
        Self {
            t,
            v,
            weight,
            t_r,
            blends: RefCell::new((DVector::zeros(0), Vec::new())),
        }
    }

    fn weight(&self, i: usize) -> f64 {
        self.weight.map_or(1.0, |w| w[i])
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
        self.t.len()
    }
    fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) {
        let p = SegmentParams::from_solver(x);
        let mut cache = self.blends.borrow_mut();
        let (at, blends) = &mut *cache;
        blends.clear();
        blends.extend(self.t.iter().map(|&t| Blend::at(t, &p, self.t_r)));
        at.clone_from(x);
        for (i, blend) in blends.iter().enumerate() {
            r[i] = self.weight(i) * (blend.value(&p) - self.v[i]);
        }
    }
    fn jacobian(&self, x: &DVector<f64>, j: &mut DMatrix<f64>) {
        let p = SegmentParams::from_solver(x);
        let cache = self.blends.borrow();
        let cached = cache.0 == *x && cache.1.len() == self.t.len();
        let mut g = [0.0; 15];
        for i in 0..self.t.len() {
            let fresh;
            let blend = if cached {
                &cache.1[i]
            } else {
                fresh = Blend::at(self.t[i], &p, self.t_r);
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
        for k in 0..4 {
            lb[k] = 0.0;
            ub[k] = 1.0;
        }
        for k in [7, 11] {
            lb[k] = 1e-3;
            ub[k] = 8.0;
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

/// Fits eq. 5 from start values `p0`; `weight` as in
/// [`SegmentationProblem`].
pub fn fit(
    t: &[f64],
    v: &[f64],
    weight: Option<&[f64]>,
    t_r: f64,
    p0: &SegmentParams,
) -> Result<(Segmentation, Report), ctcr_lsq::LsqError> {
    let problem = SegmentationProblem::new(t, v, weight, t_r);
    let solver = TrustRegionReflective {
        ftol: SEGMENT_TOL,
        xtol: SEGMENT_TOL,
        max_nfev: Some(1500),
        ..TrustRegionReflective::default()
    };
    let report = solver.minimize(&problem, DVector::from_column_slice(&p0.to_vector()))?;
    Ok((
        Segmentation {
            params: SegmentParams::from_solver(&report.x),
            t_r,
            fit: FitDiagnostics::from_report(&report),
        },
        report,
    ))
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

/// `s` with its amplitude and offset the least-squares ones for the
/// samples `(t, v)` at its phase and period (unchanged when they do not
/// determine both).
pub fn with_linear_fit(s: Sinusoid, samples: &[(f64, f64)]) -> Sinusoid {
    let n = samples.len() as f64;
    if samples.len() < 3 {
        return s;
    }
    // The regression of `identify::offset_gain`, but refusing a basis
    // whose spread is below 1e-12 of its square sum (a section that sees
    // only the top of a long sinusoid): its amplitude would be ill
    // determined, and the start from one sample and an edge is kept.
    let (mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0);
    for &(t, v) in samples {
        let x = s.psi(t).sin();
        sx += x;
        sy += v;
        sxx += x * x;
        sxy += x * v;
    }
    let sxx_c = sxx - sx * sx / n;
    if sxx_c.is_nan() || sxx_c <= 1e-12 * sxx.max(1e-300) {
        return s;
    }
    let amplitude = (sxy - sx * sy / n) / sxx_c;
    let offset = (sy - amplitude * sx) / n;
    Sinusoid {
        amplitude,
        offset,
        ..s
    }
}

/// Sum of squared (weighted) residuals of eq. 5 at `p`.
pub fn cost(t: &[f64], v: &[f64], weight: Option<&[f64]>, t_r: f64, p: &SegmentParams) -> f64 {
    t.iter()
        .zip(v)
        .enumerate()
        .map(|(i, (&ti, &vi))| {
            let w = weight.map_or(1.0, |w| w[i]);
            (w * (f_cp(ti, p, t_r, None) - vi)).powi(2)
        })
        .sum()
}

/// Start values of a sinusoid section from the physics of the
/// pass: the signal is close to a sinusoid of the *tip angle*, so its period
/// in time is one revolution at the joint speed, `period = 360° / speed`
/// (normalised time). Its extremum `extreme` lies at `t_ext`; at `t_edge`, a
/// time where the section meets the adjacent constant, it equals `edge`.
pub fn sinusoid_start(period: f64, t_ext: f64, extreme: f64, t_edge: f64, edge: f64) -> Sinusoid {
    let per = period.clamp(2e-3, 8.0);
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
        let full = cost(&t, &v, None, 0.01, &p);
        let spread = 2.0 + 2.0; // (1-2)²+(3-2)² and (5-6)²+(7-6)²
        let binned = cost(&b.t, &b.v, Some(&b.weight), 0.01, &p);
        assert!((full - spread - binned).abs() < 1e-9, "{full} {binned}");
    }

    /// The least-squares amplitude and offset at a given phase and period:
    /// exact for samples of such a sinusoid; a section whose samples all
    /// share one sin ψ (nothing to tell amplitude from offset) keeps them.
    #[test]
    fn linear_fit_recovers_amplitude_and_offset() {
        let truth = Sinusoid::from_array([-0.8, 0.9, 0.3, 1.7]);
        let samples: Vec<(f64, f64)> = (0..40)
            .map(|k| {
                let t = 0.2 + 0.01 * f64::from(k);
                (t, f_cp_section(&truth, t))
            })
            .collect();
        let start = Sinusoid::from_array([0.1, 0.2, 0.3, 1.7]);
        let fitted = with_linear_fit(start, &samples);
        assert!(
            (fitted.amplitude - truth.amplitude).abs() < 1e-12,
            "{fitted:?}"
        );
        assert!((fitted.offset - truth.offset).abs() < 1e-12, "{fitted:?}");
        assert_eq!((fitted.phase, fitted.period), (start.phase, start.period));
        let flat = vec![(0.5, 0.3); 5];
        assert_eq!(with_linear_fit(start, &flat), start);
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
