//! The calibration paper's data processing, from two recordings to the
//! rotational home of one tube.
//!
//! * S-8 [`sync`]: the joint angle interpolated onto the sensor timestamps.
//! * S-9 [`segment`]: the 5-section blended function f_cp (eq. 1-5) fitted to
//!   the normalised signal; its t_C,k|k+1 select the two passes.
//! * S-10 [`identify`]: the sensor's model (eq. 6-8) fitted to each pass as a
//!   function of α; the extrema α_cl (first pass) and α_cr (second) average
//!   to the home α_c, cancelling backlash and latency, which shift the two
//!   passes oppositely.
//!
//! The entry point is [`calibrate`]. The library never prints: repairs of the
//! input are returned as warnings in [`Calibration::warnings`].

use serde::Serialize;

pub mod crb;
pub mod error;
pub mod identify;
pub mod io;
pub mod segment;
pub mod series;
pub mod stats;
pub mod sync;

pub use ctcr_sensors::{RingMagnet, SensorKind};
pub use error::CalibError;
pub use segment::{FitDiagnostics, Segmentation};
pub use series::TimeSeries;
pub use sync::{MotionPhases, Synced};

use ctcr_sensors::{EmModel, HallModel, InductiveModel, PassModel};

/// Processing settings.
#[derive(Debug, Clone, Copy)]
pub struct Settings {
    /// Sensor kind: chooses the identification model.
    pub sensor: SensorKind,
    /// Shift of the sensor clock (s): a sample stamped t was taken at t − delay.
    pub signal_delay_s: f64,
    /// The Hall target's geometry.
    pub magnet: RingMagnet,
}

impl Settings {
    /// Defaults for a sensor kind (no delay, the paper's magnet).
    pub fn new(sensor: SensorKind) -> Self {
        Self {
            sensor,
            signal_delay_s: 0.0,
            magnet: RingMagnet::default(),
        }
    }

    /// The identification model of the sensor kind.
    pub fn model(&self) -> Box<dyn PassModel> {
        match self.sensor {
            SensorKind::Inductive => Box::new(InductiveModel),
            SensorKind::Hall => Box::new(HallModel {
                magnet: self.magnet,
            }),
            SensorKind::Em => Box::new(EmModel),
        }
    }
}

/// The identification of one pass.
#[derive(Debug, Clone, Serialize)]
pub struct PassFit {
    /// Joint angle of the fitted extremum (deg).
    pub alpha_extremum_deg: f64,
    /// Its standard error from the fit covariance (deg).
    pub std_err_deg: f64,
    /// Time window of the samples used (s, input clock).
    pub window_s: [f64; 2],
    /// Fitted model parameters by name (α0 in rad, lengths in m).
    pub params: std::collections::BTreeMap<String, f64>,
    /// Fit diagnostics (residual RMS in the sensor's unit).
    pub fit: FitDiagnostics,
    /// Joint angles of the samples used (deg), for plots.
    #[serde(skip)]
    pub alpha_deg: Vec<f64>,
    /// Signal values of the samples used, for plots.
    #[serde(skip)]
    pub value: Vec<f64>,
    /// Fitted parameter vector, for evaluating the model.
    #[serde(skip)]
    pub p: Vec<f64>,
}

/// The home of one tube from one recording.
#[derive(Debug, Clone, Serialize)]
pub struct Calibration {
    /// Sensor kind.
    pub sensor: SensorKind,
    /// Home α_c = ½(α_cl + α_cr), joint reading (deg).
    pub alpha_c_deg: f64,
    /// Extremum of the first pass in time (deg).
    pub alpha_cl_deg: f64,
    /// Extremum of the second pass (deg).
    pub alpha_cr_deg: f64,
    /// Standard error of α_c propagated from both fits (deg).
    pub alpha_c_std_err_deg: f64,
    /// ½(α_cl − α_cr): the lag of backlash plus latency per direction (deg);
    /// positive when the first pass runs toward increasing α.
    pub half_hysteresis_deg: f64,
    /// The four t_C,k|k+1 in the input clock (s).
    pub segments_s: [f64; 4],
    /// Sensor-clock shift applied (s).
    pub signal_delay_s: f64,
    /// Motion phases found in the joint stream.
    #[serde(skip)]
    pub motion: MotionPhases,
    /// Segmentation fit (normalised units) and its diagnostics.
    pub segmentation: Segmentation,
    /// Per-pass identification.
    pub passes: [PassFit; 2],
    /// Repairs and remarks on the input.
    pub warnings: Vec<String>,
    /// Normalisation used by the segmentation: time origin/span, value min/span.
    #[serde(skip)]
    pub normalisation: Normalisation,
    /// The synchronised data.
    #[serde(skip)]
    pub synced: Synced,
}

/// Affine maps between the input units and the normalised [0, 1] ranges.
#[derive(Debug, Clone, Copy, Default)]
pub struct Normalisation {
    /// First sample time (s).
    pub t0: f64,
    /// Time span (s).
    pub t_span: f64,
    /// Minimum value.
    pub v0: f64,
    /// Value span.
    pub v_span: f64,
}

impl Normalisation {
    /// Normalised time of an input time.
    pub fn t(&self, t: f64) -> f64 {
        (t - self.t0) / self.t_span
    }
    /// Input time of a normalised time.
    pub fn t_inv(&self, tn: f64) -> f64 {
        self.t0 + tn * self.t_span
    }
}

/// A pass's fit must beat a constant by this F statistic: noise alone gives
/// F ≈ 1, and 25 lies far in its tail for any realistic sample count.
const MIN_VARIATION_F: f64 = 25.0;

/// Standard error of parameter `k` with the covariance scaled by the noise
/// seen in second differences of the residuals (time order),
/// σ² = Σ(Δ²r)²/(6(m − 2)), instead of by the residual variance.
///
/// The model is only ever an approximation of the real tip path and field.
/// A smooth, symmetric misfit leaves α0 unbiased, but it inflates the
/// residual variance, and the uncertainty with it (25× for a dipole field
/// fitted with the ring-magnet model); second differences cancel a locally
/// linear misfit and see the sample-to-sample noise.
fn noise_scaled_std_err(r: &ctcr_lsq::Report, k: usize, n_params: usize) -> f64 {
    let res = r.residuals.as_slice();
    let m = res.len();
    if m < n_params + 2 {
        return r.std_err(k);
    }
    let fit_var = 2.0 * r.cost / (m - n_params) as f64;
    let diff_var = res
        .windows(3)
        .map(|w| (w[2] - 2.0 * w[1] + w[0]).powi(2))
        .sum::<f64>()
        / (6.0 * (m - 2) as f64);
    if fit_var.is_nan() || fit_var <= 0.0 || !diff_var.is_finite() {
        return r.std_err(k);
    }
    r.std_err(k) * (diff_var / fit_var).sqrt()
}

/// Robust noise level of a sequence: MAD of first differences / √2.
fn noise_sigma(v: &[f64]) -> f64 {
    if v.len() < 3 {
        return 0.0;
    }
    let mut d: Vec<f64> = v.windows(2).map(|w| (w[1] - w[0]).abs()).collect();
    let mid = d.len() / 2;
    let med = *d.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1;
    med / 0.6745 / std::f64::consts::SQRT_2
}

fn median(v: &[f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut w = v.to_vec();
    let mid = w.len() / 2;
    Some(*w.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1)
}

/// Calibrates one tube from its joint and signal streams.
pub fn calibrate(
    joint: &TimeSeries,
    signal: &TimeSeries,
    settings: &Settings,
) -> Result<Calibration, CalibError> {
    let synced = sync::synchronize(joint, signal, settings.signal_delay_s)?;
    // The joint stream over the overlap only: rests outside it carry no signal.
    let motion = sync::motion_phases(joint)?;
    let (t, v) = (&synced.time_s, &synced.value);
    let n = t.len();
    let (vmin, vmax) = v
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
    // Inputs are finite here (the readers reject NaN).
    if vmax - vmin <= 1e-12 * vmax.abs().max(vmin.abs()).max(1e-300) {
        return Err(CalibError::ConstantSignal);
    }
    let norm = Normalisation {
        t0: t[0],
        t_span: t[n - 1] - t[0],
        v0: vmin,
        v_span: vmax - vmin,
    };
    let tn: Vec<f64> = t.iter().map(|&x| norm.t(x)).collect();
    let vn: Vec<f64> = v.iter().map(|&x| (x - vmin) / norm.v_span).collect();
    let m = [
        norm.t(motion.pass1_start_s),
        norm.t(motion.pass1_end_s),
        norm.t(motion.pass2_start_s),
        norm.t(motion.pass2_end_s),
    ];
    // Joint speed during the passes, in degrees per normalised time.
    let sweep_deg = (motion.alpha_far_deg - motion.alpha_start_deg).abs();
    let speed = [
        sweep_deg / (m[1] - m[0]).max(1e-9),
        (motion.alpha_far_deg - motion.alpha_end_deg).abs() / (m[3] - m[2]).max(1e-9),
    ];
    let dt = median(&tn.windows(2).map(|w| w[1] - w[0]).collect::<Vec<_>>()).unwrap_or(0.0);
    let t_r = (2.0 * dt).max(0.004);
    let (starts, sigma_n) = segmentation_start(&tn, &vn, m, speed)?;
    let p0 = starts
        .into_iter()
        .min_by(|a, b| segment::cost(&tn, &vn, t_r, a).total_cmp(&segment::cost(&tn, &vn, t_r, b)))
        .expect("two start candidates");
    let (seg, _report) = segment::fit(&tn, &vn, t_r, &p0)?;
    let tc = [seg.params[0], seg.params[1], seg.params[2], seg.params[3]];
    if !(tc[0] < tc[1] && tc[1] <= tc[2] && tc[2] < tc[3]) {
        return Err(CalibError::Segmentation(format!(
            "the fitted section boundaries are out of order ({:.4}, {:.4}, {:.4}, {:.4} normalised); the signal may not show one clear pass per direction",
            tc[0], tc[1], tc[2], tc[3]
        )));
    }
    let model = settings.model();
    let levels = [seg.params[12], seg.params[13], seg.params[14]];
    let mut fits = Vec::with_capacity(2);
    for pass in 0..2 {
        // Window: the fitted section, widened by the blending half-width and
        // kept inside the pass's motion.
        let (ta, tb) = (
            (tc[2 * pass] - t_r).max(m[2 * pass]),
            (tc[2 * pass + 1] + t_r).min(m[2 * pass + 1]),
        );
        let idx: Vec<usize> = (0..n).filter(|&i| tn[i] >= ta && tn[i] <= tb).collect();
        let idx = trim_constant(&idx, &vn, levels[pass], levels[pass + 1], sigma_n);
        let need = model.num_params() + 3;
        if idx.len() < need {
            return Err(CalibError::NoExtremum {
                pass: pass + 1,
                detail: format!(
                    "only {} samples vary in this pass, {need} are needed",
                    idx.len()
                ),
            });
        }
        let alpha: Vec<f64> = idx
            .iter()
            .map(|&i| synced.alpha_deg[i].to_radians())
            .collect();
        let vals: Vec<f64> = idx.iter().map(|&i| v[i]).collect();
        let (r, used) = identify::fit_pass(model.as_ref(), &alpha, &vals)?;
        let idx: Vec<usize> = used.iter().map(|&k| idx[k]).collect();
        let vals: Vec<f64> = idx.iter().map(|&i| v[i]).collect();
        if !r.termination.converged() {
            return Err(CalibError::NotConverged {
                what: format!("pass {} identification", pass + 1),
                reason: r.termination.as_str().into(),
                sensor: settings.sensor.to_string(),
            });
        }
        if r.active_mask[0] != 0 {
            return Err(CalibError::NoExtremum {
                pass: pass + 1,
                detail: "the fitted extremum lies on the edge of the swept range".into(),
            });
        }
        // Does the model explain the pass significantly better than a
        // constant? F = ((SS_tot − SS_res)/(k − 1)) / (SS_res/(m − k)); pure
        // noise gives F ≈ 1. (A single parameter's z-score would mislead:
        // over a narrow window the shape terms are nearly collinear.)
        let m_used = vals.len() as f64;
        let k = model.num_params() as f64;
        let mean_v = vals.iter().sum::<f64>() / m_used;
        let ss_tot: f64 = vals.iter().map(|x| (x - mean_v).powi(2)).sum();
        let ss_res = r.residuals.norm_squared();
        let f_stat = ((ss_tot - ss_res) / (k - 1.0)) / (ss_res / (m_used - k)).max(1e-300);
        if f_stat.is_nan() || f_stat <= MIN_VARIATION_F {
            return Err(CalibError::NoExtremum {
                pass: pass + 1,
                detail: format!("the signal's variation is not significant (F = {f_stat:.1} against a constant)"),
            });
        }
        fits.push(PassFit {
            alpha_extremum_deg: r.x[0].to_degrees(),
            std_err_deg: noise_scaled_std_err(&r, 0, model.num_params()).to_degrees(),
            window_s: [t[idx[0]], t[idx[idx.len() - 1]]],
            params: model
                .param_names()
                .iter()
                .zip(r.x.iter())
                .map(|(k, v)| (k.to_string(), *v))
                .collect(),
            fit: FitDiagnostics::from_report(&r),
            alpha_deg: idx.iter().map(|&i| synced.alpha_deg[i]).collect(),
            value: vals,
            p: r.x.as_slice().to_vec(),
        });
    }
    let second = fits.pop().expect("two passes");
    let first = fits.pop().expect("two passes");
    let (al, ar) = (first.alpha_extremum_deg, second.alpha_extremum_deg);
    let mut warnings = Vec::new();
    // The segmentation only selects each pass's samples (which are trimmed
    // again below); an exhausted budget with ordered boundaries is usable.
    if seg.fit.termination == "max_nfev" {
        warnings.push("segmentation (eq. 5) used its whole evaluation budget; its section boundaries were used as found".into());
    }
    Ok(Calibration {
        sensor: settings.sensor,
        alpha_c_deg: 0.5 * (al + ar),
        alpha_cl_deg: al,
        alpha_cr_deg: ar,
        alpha_c_std_err_deg: 0.5 * (first.std_err_deg.powi(2) + second.std_err_deg.powi(2)).sqrt(),
        half_hysteresis_deg: 0.5 * (al - ar),
        segments_s: tc.map(|x| norm.t_inv(x)),
        signal_delay_s: settings.signal_delay_s,
        motion,
        segmentation: seg,
        passes: [first, second],
        warnings,
        normalisation: norm,
        synced,
    })
}

/// S-9's "removing constant sensor values": drops samples at either end of a
/// pass window that sit at the adjacent constant level (saturation or rest).
/// The threshold is relative to the pass's own amplitude, so the cut is
/// symmetric about the extremum and does not bias it.
fn trim_constant(
    idx: &[usize],
    vn: &[f64],
    level_before: f64,
    level_after: f64,
    sigma: f64,
) -> Vec<usize> {
    if idx.is_empty() {
        return Vec::new();
    }
    let amp = idx
        .iter()
        .map(|&i| {
            (vn[i] - level_before)
                .abs()
                .max((vn[i] - level_after).abs())
        })
        .fold(0.0, f64::max);
    let tol = (0.02 * amp).max(4.0 * sigma);
    let first = idx.iter().position(|&i| (vn[i] - level_before).abs() > tol);
    let last = idx.iter().rposition(|&i| (vn[i] - level_after).abs() > tol);
    match (first, last) {
        (Some(a), Some(b)) if a < b => idx[a..=b].to_vec(),
        _ => Vec::new(),
    }
}

/// Candidate start values of eq. 5 from the motion phases `m` and joint
/// speeds (normalised) and the signal's activity: sinusoids of one
/// revolution's period (signals sinusoidal in the tip angle: inductive, EM)
/// and single-period bumps (peaked signals: Hall). Also returns the noise
/// level of the normalised signal.
fn segmentation_start(
    tn: &[f64],
    vn: &[f64],
    m: [f64; 4],
    speed: [f64; 2],
) -> Result<([[f64; 15]; 2], f64), CalibError> {
    let in_range = |a: f64, b: f64| -> Vec<f64> {
        tn.iter()
            .zip(vn)
            .filter(|(t, _)| **t >= a && **t <= b)
            .map(|(_, v)| *v)
            .collect()
    };
    let rest1 = in_range(0.0, m[0]);
    let rest3 = in_range(m[1], m[2]);
    let rest5 = in_range(m[3], 1.0);
    let first = |k: usize| vn[..k.min(vn.len())].to_vec();
    let last = |k: usize| vn[vn.len().saturating_sub(k)..].to_vec();
    let y1 = median(&rest1).unwrap_or_else(|| median(&first(3)).unwrap_or(0.0));
    let y5 = median(&rest5).unwrap_or_else(|| median(&last(3)).unwrap_or(0.0));
    let y3 = median(&rest3).unwrap_or(0.5 * (y1 + y5));
    let mut rests: Vec<f64> = Vec::new();
    for r in [&rest1, &rest3, &rest5] {
        if r.len() > 3 {
            rests.push(noise_sigma(r));
        }
    }
    let sigma = median(&rests).unwrap_or_else(|| noise_sigma(vn));
    let mut p = [0.0; 15];
    let mut bump = [0.0; 15];
    for (pass, (a, b, ya, yb)) in [(m[0], m[1], y1, y3), (m[2], m[3], y3, y5)]
        .into_iter()
        .enumerate()
    {
        let samples: Vec<(f64, f64)> = tn
            .iter()
            .zip(vn)
            .filter(|(t, _)| **t >= a && **t <= b)
            .map(|(t, v)| (*t, *v))
            .collect();
        if samples.len() < 3 {
            return Err(CalibError::Segmentation(format!(
                "pass {} holds only {} signal samples; record at a higher rate or sweep more slowly",
                pass + 1,
                samples.len()
            )));
        }
        let base = 0.5 * (ya + yb);
        let (t_ext, ext, _) = samples
            .iter()
            .map(|&(t, v)| (t, v, (v - base).abs()))
            .fold((a, base, 0.0), |acc, x| if x.2 > acc.2 { x } else { acc });
        let amp = (ext - base).abs();
        let tol = (0.05 * amp).max(5.0 * sigma);
        let ta = samples
            .iter()
            .find(|(_, v)| (v - ya).abs() > tol)
            .map(|s| s.0)
            .unwrap_or(a);
        let tb = samples
            .iter()
            .rev()
            .find(|(_, v)| (v - yb).abs() > tol)
            .map(|s| s.0)
            .unwrap_or(b);
        let (ta, tb) = if ta < tb { (ta, tb) } else { (a, b) };
        p[2 * pass] = ta;
        p[2 * pass + 1] = tb;
        // Average position: the extremum sample alone is noisy; the edge
        // nearer the extremum in time anchors the amplitude.
        let (t_edge, edge) = if t_ext - ta < tb - t_ext {
            (ta, ya)
        } else {
            (tb, yb)
        };
        let s = segment::sinusoid_start(360.0 / speed[pass], t_ext, ext, t_edge, edge);
        p[4 + 4 * pass..8 + 4 * pass].copy_from_slice(&s);
        let s = segment::bump_start(ta, tb, base, ext);
        bump[4 + 4 * pass..8 + 4 * pass].copy_from_slice(&s);
    }
    for q in [&mut p, &mut bump] {
        q[12] = y1;
        q[13] = y3;
        q[14] = y5;
    }
    bump[..4].copy_from_slice(&p[..4]);
    Ok(([p, bump], sigma))
}
