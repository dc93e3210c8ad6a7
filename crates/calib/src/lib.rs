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
pub mod saturation;
pub mod segment;
pub mod series;
pub mod stats;
pub mod sync;

pub use ctcr_sensors::{RingMagnet, SensorKind};
pub use error::{CalibError, ColumnRole};
pub use saturation::{Place, Saturation};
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
    /// Noise σ of the signal in its rest phases (sensor unit), if measurable.
    pub rest_noise: Option<f64>,
    /// Saturated samples removed from the passes' flanks (S-9).
    pub saturation: Vec<Saturation>,
    /// Repairs of the input and remarks on it (saturation, implausible lag,
    /// sweep or speed, model misfit), in the order found.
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
    r.std_err(k) * noise_scale(r, n_params)
}

/// The factor [`noise_scaled_std_err`] applies to the fit's standard errors
/// (1 when the residuals are too few to tell).
fn noise_scale(r: &ctcr_lsq::Report, n_params: usize) -> f64 {
    let res = r.residuals.as_slice();
    let m = res.len();
    if m < n_params + 2 {
        return 1.0;
    }
    let fit_var = 2.0 * r.cost / (m - n_params) as f64;
    let diff_var = ctcr_lsq::second_difference_variance(res);
    if fit_var.is_nan() || fit_var <= 0.0 || !diff_var.is_finite() {
        return 1.0;
    }
    (diff_var / fit_var).sqrt()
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

/// The smallest blending half-width t_R of S-9 (normalised time).
const MIN_BLEND_HALF_WIDTH: f64 = 0.004;

/// S-9's blending half-width t_R for the normalised times `tn` (0 to 1):
/// twice the median sample spacing, at least [`MIN_BLEND_HALF_WIDTH`].
/// At least half of the n − 1 spacings are at or above their median, and
/// all of them add up to the span, 1, so the median is at most 2/(n − 1):
/// from n = 1,001 on, twice it cannot exceed the floor. A long recording
/// (a few thousand samples) skips the median's copy and selection; with
/// a margin for rounding, from 1,100 samples.
fn blend_half_width(tn: &[f64]) -> f64 {
    if tn.len() >= 1100 {
        return MIN_BLEND_HALF_WIDTH;
    }
    let dt = median(&tn.windows(2).map(|w| w[1] - w[0]).collect::<Vec<_>>()).unwrap_or(0.0);
    (2.0 * dt).max(MIN_BLEND_HALF_WIDTH)
}

fn median(v: &[f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut w = v.to_vec();
    let mid = w.len() / 2;
    Some(*w.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1)
}

/// Residual RMS above this multiple of the rests' noise is reported as a
/// model misfit: a model that describes the signal leaves residuals at the
/// noise level (the simulated sensors stay below 1.5×).
const MISFIT_RATIO: f64 = 3.0;

/// A lag per direction (backlash plus latency) above this is implausible for
/// a geared rotation stage and hints at a clock offset between the streams.
const MAX_PLAUSIBLE_LAG_DEG: f64 = 2.0;

/// Joint sweeps narrower than this look like radians written as degrees.
const MIN_PLAUSIBLE_SWEEP_DEG: f64 = 1.0;

/// Plausible rotation speeds of a calibration pass (deg/s); outside, the
/// time column's unit is probably not seconds.
const PLAUSIBLE_SPEED_DEG_S: (f64, f64) = (0.05, 5000.0);

/// A saturated extremum is refused when the fit of the rest of the pass puts
/// the true extremum beyond the saturated level by more than this many
/// noise σ (a flat top that is only quantisation stays within about one).
const CLIP_OVERSHOOT_SIGMAS: f64 = 4.0;

/// What a calibration found before it finished or stopped: a failed
/// calibration still tells how far it got (`ctcr calibrate --json` writes it).
#[derive(Debug, Clone, Default, Serialize)]
pub struct Diagnostics {
    /// Signal samples inside the joint stream's time range (after the delay shift).
    pub synced_samples: usize,
    /// Motion phases found in the joint stream.
    pub motion: Option<MotionPhases>,
    /// Joint sweep |α_far − α_start| (deg).
    pub sweep_deg: Option<f64>,
    /// Joint speed of each pass by the recording's clock (deg/s).
    pub pass_speed_deg_s: Option<[f64; 2]>,
    /// Noise σ of the signal in its rest phases (sensor unit), from
    /// sample-to-sample differences; `None` when the rests are too short or
    /// saturated.
    pub rest_noise: Option<f64>,
    /// Shortest run of identical values at the signal's extremes treated as
    /// saturation (learnt from the rests); `None`: repetition marks nothing.
    pub saturation_min_run: Option<usize>,
    /// Section boundaries t_C,k|k+1 (s, input clock) once segmented.
    pub segments_s: Option<[f64; 4]>,
    /// Segmentation fit diagnostics once segmented.
    pub segmentation: Option<FitDiagnostics>,
    /// Saturated samples found, per pass.
    pub saturation: Vec<Saturation>,
    /// Passes identified before the stop.
    pub passes: Vec<PassFit>,
    /// Repairs and remarks so far.
    pub warnings: Vec<String>,
}

/// A failed calibration: the error, and the [`Diagnostics`] gathered before it.
#[derive(Debug, thiserror::Error)]
#[error("{error}")]
pub struct CalibFailure {
    /// What went wrong.
    pub error: CalibError,
    /// What was found before.
    pub diagnostics: Box<Diagnostics>,
}

/// Calibrates one tube from its joint and signal streams.
///
/// Saturation is found from the scalar signal alone (runs of identical
/// values at its extremes); [`calibrate_loaded`] also uses what the reader
/// saw in the raw columns and keeps the reader's warnings.
pub fn calibrate(
    joint: &TimeSeries,
    signal: &TimeSeries,
    settings: &Settings,
) -> Result<Calibration, CalibError> {
    calibrate_columns(joint, signal, &[], settings).map_err(|f| f.error)
}

/// [`calibrate`] on recordings read by [`io`]: the signal's raw columns
/// ([`io::Loaded::columns`], e.g. a Hall sensor's axes) are searched for
/// saturation too, and the reader's repairs lead the result's warnings.
pub fn calibrate_loaded(
    joint: &io::Loaded,
    signal: &io::Loaded,
    settings: &Settings,
) -> Result<Calibration, CalibFailure> {
    let mut read: Vec<String> = joint
        .warnings
        .iter()
        .chain(&signal.warnings)
        .cloned()
        .collect();
    match calibrate_columns(&joint.series, &signal.series, &signal.columns, settings) {
        Ok(mut c) => {
            read.append(&mut c.warnings);
            c.warnings = read;
            Ok(c)
        }
        Err(mut f) => {
            read.append(&mut f.diagnostics.warnings);
            f.diagnostics.warnings = read;
            Err(f)
        }
    }
}

/// [`calibrate`] that also searches raw columns the signal was computed from
/// for saturation (`columns[c][i]` is column c at `signal` sample i; columns
/// of another length are ignored), and keeps the diagnostics of a failure.
pub fn calibrate_columns(
    joint: &TimeSeries,
    signal: &TimeSeries,
    columns: &[Vec<f64>],
    settings: &Settings,
) -> Result<Calibration, CalibFailure> {
    let mut d = Diagnostics::default();
    run(joint, signal, columns, settings, &mut d).map_err(|error| CalibFailure {
        error,
        diagnostics: Box::new(d),
    })
}

fn run(
    joint: &TimeSeries,
    signal: &TimeSeries,
    columns: &[Vec<f64>],
    settings: &Settings,
    d: &mut Diagnostics,
) -> Result<Calibration, CalibError> {
    let synced = sync::synchronize(joint, signal, settings.signal_delay_s)?;
    d.synced_samples = synced.time_s.len();
    // The joint stream over the overlap only: rests outside it carry no signal.
    let motion = sync::motion_phases(joint)?;
    d.motion = Some(motion);
    let sweep_deg = (motion.alpha_far_deg - motion.alpha_start_deg).abs();
    d.sweep_deg = Some(sweep_deg);
    if sweep_deg < MIN_PLAUSIBLE_SWEEP_DEG {
        d.warnings.push(format!(
            "the joint sweeps only {sweep_deg:.4}°: if alpha_deg holds radians, convert it to degrees (× 57.2958)"
        ));
    }
    let pass_speed = [
        sweep_deg / (motion.pass1_end_s - motion.pass1_start_s),
        (motion.alpha_far_deg - motion.alpha_end_deg).abs()
            / (motion.pass2_end_s - motion.pass2_start_s),
    ];
    d.pass_speed_deg_s = Some(pass_speed);
    let (slow, fast) = (
        pass_speed[0].min(pass_speed[1]),
        pass_speed[0].max(pass_speed[1]),
    );
    if slow < PLAUSIBLE_SPEED_DEG_S.0 || fast > PLAUSIBLE_SPEED_DEG_S.1 {
        d.warnings.push(format!(
            "by the recording's clock the passes run at {slow:.3}..{fast:.3}°/s: {}",
            error::TIME_UNIT_REMARK
        ));
    }
    let (t, v) = (&synced.time_s, &synced.value);
    let n = t.len();
    let (vmin, vmax) = identify::min_max(v);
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
    let speed = [
        sweep_deg / (m[1] - m[0]).max(1e-9),
        (motion.alpha_far_deg - motion.alpha_end_deg).abs() / (m[3] - m[2]).max(1e-9),
    ];
    let t_r = blend_half_width(&tn);
    let (starts, sigma_n) = segmentation_start(&tn, &vn, m, speed)?;
    // S-9 fits bins of the blending width when that at least halves the
    // points (a densely sampled recording); sparser ones as they are. The
    // homes do not move: 200 runs per sensor give the same RMS error to
    // 0.00001° with and without (`examples/accuracy.rs`).
    let binned = segment::Binned::new(&tn, &vn, t_r);
    let points = if 2 * binned.len() <= n {
        binned.points()
    } else {
        segment::Points {
            t: &tn,
            v: &vn,
            weight: None,
        }
    };
    let p0 = starts.choose(&points, t_r);
    // The rests' noise and saturation marks do not depend on S-9: on a long
    // recording they are found on a second thread while it runs (handing
    // work over costs about 0.1 ms here).
    let axis_full_scale = (settings.sensor == SensorKind::Hall).then_some(HALL_FULL_SCALE_MT);
    let rests_of = || Rests::new(&synced, &motion, columns, signal.len(), axis_full_scale);
    let (seg, rests) = join(
        || segment::fit(&points, t_r, &p0),
        rests_of,
        n >= PARALLEL_RESTS_SAMPLES,
    );
    let (seg, _report) = seg?;
    d.segmentation = Some(seg.fit.clone());
    let tc = seg.params.t_c;
    if !(tc[0] < tc[1] && tc[1] <= tc[2] && tc[2] < tc[3]) {
        return Err(CalibError::Segmentation(format!(
            "the fitted section boundaries are out of order ({:.4}, {:.4}, {:.4}, {:.4} normalised); the signal may not show one clear pass per direction",
            tc[0], tc[1], tc[2], tc[3]
        )));
    }
    d.segments_s = Some(tc.map(|x| norm.t_inv(x)));
    // The segmentation only selects each pass's samples (which are trimmed
    // again below); an exhausted budget with ordered boundaries is usable.
    if seg.fit.termination == ctcr_lsq::TerminationReason::MaxEvaluations {
        d.warnings.push("segmentation (eq. 5) used its whole evaluation budget; its section boundaries were used as found".into());
    }
    d.rest_noise = rests.noise;
    d.saturation_min_run = (rests.min_run != usize::MAX).then_some(rests.min_run);
    let model = settings.model();
    let levels = seg.params.levels;
    let need = model.num_params() + 3;
    // Each pass's samples: the window, its saturated samples and what is
    // left after trimming. The passes do not depend on each other.
    let preps: Vec<PassSamples> = (0..2)
        .map(|pass| {
            // Window: the fitted section, widened by the blending half-width
            // and kept inside the pass's motion.
            let (ta, tb) = (
                (tc[2 * pass] - t_r).max(m[2 * pass]),
                (tc[2 * pass + 1] + t_r).min(m[2 * pass + 1]),
            );
            let window: Vec<usize> = segment::time_range(&tn, ta, tb).collect();
            // Saturated samples nearer the pass's extremum than its rest
            // level are at the extremum; the others lie on a flank.
            let base = 0.5 * (levels[pass] + levels[pass + 1]);
            let ext = window
                .iter()
                .map(|&i| vn[i])
                .max_by(|a, b| (a - base).abs().total_cmp(&(b - base).abs()))
                .unwrap_or(base);
            let at_extremum = |i: usize| (vn[i] - ext).abs() < (vn[i] - base).abs();
            let (at_ext, on_flank): (Vec<usize>, Vec<usize>) = window
                .iter()
                .copied()
                .filter(|&i| rests.marked[i])
                .partition(|&i| at_extremum(i));
            let idx = trim_constant(&window, &vn, levels[pass], levels[pass + 1], sigma_n);
            // Without the flank's saturated samples (a test per sample, not
            // a search of the list).
            let idx: Vec<usize> = idx
                .into_iter()
                .filter(|&i| !rests.marked[i] || at_extremum(i))
                .collect();
            PassSamples {
                base,
                ext,
                at_ext,
                on_flank,
                idx,
            }
        })
        .collect();
    let stage = PassStage {
        preps: &preps,
        model: model.as_ref(),
        settings,
        synced: &synced,
        rests: &rests,
        need,
    };
    // EM refits its passes together on all their samples (below): the
    // symmetric per-pass refits are needed only if that fit cannot be used.
    let em = settings.sensor == SensorKind::Em;
    let (warnings_before, saturation_before) = (d.warnings.len(), d.saturation.len());
    // The paper's per-pass processing, from scratch: what the pass stage
    // said before is taken back.
    let symmetric_fits = |d: &mut Diagnostics| {
        d.warnings.truncate(warnings_before);
        d.saturation.truncate(saturation_before);
        d.passes.clear();
        stage.fit(true, d)
    };
    let (pass_samples, symmetric) = match stage.fit(!em, d) {
        Ok(samples) => (samples, !em),
        // A pass that the fit over its whole range refuses (its checks ran on
        // a thinned pass: a weak one fails the F-test sooner) is judged by
        // the paper's processing instead, whose error then stands.
        Err(_) if em => (symmetric_fits(d)?, true),
        Err(e) => return Err(e),
    };
    let mut home_std_err_deg = None;
    if em {
        home_std_err_deg = em_both_passes(&synced, &pass_samples, &mut d.passes)?;
        if home_std_err_deg.is_some() {
            // The joint fit is what is reported: its residuals are judged.
            for pass in 0..2 {
                stage.misfit_warning(pass, d.passes[pass].fit.residual_rms, d);
            }
        } else if !symmetric {
            // The per-pass fits are the result: the paper's, symmetric, with
            // their own checks and remarks.
            symmetric_fits(d)?;
        }
    }
    let second = d.passes.pop().expect("two passes");
    let first = d.passes.pop().expect("two passes");
    let (al, ar) = (first.alpha_extremum_deg, second.alpha_extremum_deg);
    let half_hysteresis_deg = 0.5 * (al - ar);
    if half_hysteresis_deg.abs() > MAX_PLAUSIBLE_LAG_DEG {
        d.warnings.push(format!(
            "the lag per direction is {:.3}° (over {MAX_PLAUSIBLE_LAG_DEG}°, more than backlash and latency explain): the two streams may not share one clock; {}",
            half_hysteresis_deg.abs(),
            error::CLOCK_REMARK
        ));
    }
    Ok(Calibration {
        sensor: settings.sensor,
        alpha_c_deg: 0.5 * (al + ar),
        alpha_cl_deg: al,
        alpha_cr_deg: ar,
        alpha_c_std_err_deg: home_std_err_deg.unwrap_or_else(|| {
            0.5 * (first.std_err_deg.powi(2) + second.std_err_deg.powi(2)).sqrt()
        }),
        half_hysteresis_deg,
        segments_s: tc.map(|x| norm.t_inv(x)),
        signal_delay_s: settings.signal_delay_s,
        motion,
        segmentation: seg,
        passes: [first, second],
        rest_noise: rests.noise,
        saturation: std::mem::take(&mut d.saturation),
        warnings: std::mem::take(&mut d.warnings),
        normalisation: norm,
        synced,
    })
}

/// |A₂| / std err below which the EM fit drops its cos 2φ term: a term the
/// data cannot tell from zero only spends the few samples' information.
const EM_SECOND_HARMONIC_Z: f64 = 2.0;

/// EM: both passes refitted in one model with the tip path shared
/// ([`identify::EmBothPasses`]) on all their samples, the cos 2φ term kept
/// only when it is significant. The per-pass fits of 40-odd samples each
/// spend their information on a path estimated twice and on a symmetric
/// window; sharing it brings the home to the Cramér–Rao bound of the
/// per-pass circle model while a non-circular path keeps its second
/// harmonic and stays unbiased. Updates the passes and returns the home's
/// standard error (deg, from the joint covariance); `None` leaves the
/// per-pass fits as they are (a joint fit that does not converge or puts an
/// extremum on its pass's edge).
fn em_both_passes(
    synced: &Synced,
    pass_samples: &[Vec<usize>],
    passes: &mut [PassFit],
) -> Result<Option<f64>, CalibError> {
    #[cfg(test)]
    if em_fallback_tests::REFUSE_JOINT_FIT.get() {
        return Ok(None);
    }
    if pass_samples.len() != 2 || passes.len() != 2 {
        return Ok(None);
    }
    let alpha: Vec<Vec<f64>> = pass_samples
        .iter()
        .map(|idx| {
            idx.iter()
                .map(|&i| synced.alpha_deg[i].to_radians())
                .collect()
        })
        .collect();
    let y: Vec<Vec<f64>> = pass_samples
        .iter()
        .map(|idx| idx.iter().map(|&i| synced.value[i]).collect())
        .collect();
    let mut problem = identify::EmBothPasses::new([&alpha[0], &alpha[1]], [&y[0], &y[1]]);
    let (p1, p2) = (&passes[0].p, &passes[1].p);
    let start = [
        p1[0],
        p2[0],
        p1[1],
        p2[1],
        0.5 * (p1[2] + p2[2]),
        0.5 * (p1[3] + p2[3]),
    ];
    let usable = |r: &ctcr_lsq::Report| {
        r.termination.converged() && r.active_mask[0] == 0 && r.active_mask[1] == 0
    };
    let Ok(mut r) = identify::fit_em_both_passes(&problem, start) else {
        return Ok(None);
    };
    if !usable(&r) {
        return Ok(None);
    }
    let mut n = 6;
    let z = r.x[5] / (r.std_err(5) * noise_scale(&r, n));
    if z.is_nan() || z.abs() < EM_SECOND_HARMONIC_Z {
        problem.second_harmonic = false;
        let mut s = start;
        s[..5].copy_from_slice(&r.x.as_slice()[..5]);
        match identify::fit_em_both_passes(&problem, s) {
            Ok(r5) if usable(&r5) => {
                r = r5;
                n = 5;
            }
            _ => return Ok(None),
        }
    }
    let scale = noise_scale(&r, n);
    let cov = |i: usize, j: usize| r.covariance[(i, j)] * scale * scale;
    let home_var = 0.25 * (cov(0, 0) + cov(1, 1) + 2.0 * cov(0, 1));
    let a2 = if n == 6 { r.x[5] } else { 0.0 };
    let mut offset = 0;
    for (k, pass) in passes.iter_mut().enumerate() {
        let m = pass_samples[k].len();
        let res = &r.residuals.as_slice()[offset..offset + m];
        offset += m;
        let p = vec![r.x[k], r.x[2 + k], r.x[4], a2];
        pass.alpha_extremum_deg = p[0].to_degrees();
        pass.std_err_deg = cov(k, k).max(0.0).sqrt().to_degrees();
        pass.window_s = [
            synced.time_s[pass_samples[k][0]],
            synced.time_s[pass_samples[k][m - 1]],
        ];
        pass.params = EmModel
            .param_names()
            .iter()
            .zip(&p)
            .map(|(name, v)| (name.to_string(), *v))
            .collect();
        pass.fit = FitDiagnostics {
            samples: m,
            residual_rms: (res.iter().map(|x| x * x).sum::<f64>() / m.max(1) as f64).sqrt(),
            iterations: r.iterations,
            evaluations: r.nfev,
            termination: r.termination,
        };
        pass.alpha_deg = alpha[k].iter().map(|a| a.to_degrees()).collect();
        pass.value = y[k].clone();
        pass.p = p;
    }
    Ok(Some(home_var.max(0.0).sqrt().to_degrees()))
}

/// The TLE493D-W2B6's full scale per axis (mT, ×1 range).
const HALL_FULL_SCALE_MT: f64 = ctcr_sensors::TLE493D_FULL_SCALE_MT;

/// A raw axis within this fraction of its full scale sits at its limit.
const AXIS_AT_FULL_SCALE: f64 = 0.99;

/// The rest phases' statistics and the saturated samples they reveal.
struct Rests {
    /// Per synced sample: saturated.
    marked: Vec<bool>,
    /// Shortest run of identical values counted as saturation.
    min_run: usize,
    /// Noise σ in the rests (sensor unit), if measurable.
    noise: Option<f64>,
    /// Smallest step between consecutive values (the quantisation, if any).
    quantum: f64,
}

impl Rests {
    /// `axis_full_scale`: the readout limit of each raw column (the
    /// TLE493D's ±160 mT), when known. A raw axis saturates only there: a
    /// run of equal values at a smooth component's own extreme elsewhere is
    /// quantisation, and with the axes at hand the magnitude's own runs say
    /// nothing more.
    fn new(
        synced: &Synced,
        motion: &MotionPhases,
        columns: &[Vec<f64>],
        n_signal: usize,
        axis_full_scale: Option<f64>,
    ) -> Self {
        let (t, v) = (&synced.time_s, &synced.value);
        let n = t.len();
        let moving = |x: f64| {
            (motion.pass1_start_s..=motion.pass1_end_s).contains(&x)
                || (motion.pass2_start_s..=motion.pass2_end_s).contains(&x)
        };
        // The cores of the rests: their ends next to a pass are left out, as
        // the tube settles and the sensor's latency lets motion leak in.
        let (t0, t1) = (t[0], t[n - 1]);
        let cores = [
            (
                t0,
                motion.pass1_start_s - 0.25 * (motion.pass1_start_s - t0),
            ),
            (
                motion.pass1_end_s + 0.25 * (motion.pass2_start_s - motion.pass1_end_s),
                motion.pass2_start_s - 0.25 * (motion.pass2_start_s - motion.pass1_end_s),
            ),
            (motion.pass2_end_s + 0.25 * (t1 - motion.pass2_end_s), t1),
        ];
        let at_rest = |x: f64| cores.iter().any(|(a, b)| x >= *a && x <= *b);
        let moving_pairs = || (0..n - 1).filter(move |&i| moving(t[i]) && moving(t[i + 1]));
        let n_moving = t.iter().filter(|&&x| moving(x)).count();
        // A sensor at its limit repeats one value while the target moves;
        // how long noise and quantisation alone repeat values is learnt from
        // the moving samples away from the extremes.
        let min_run_of = |x: &[f64], (lo, hi): (f64, f64)| {
            let p_equal = saturation::equal_pair_rate(x, moving_pairs(), lo, hi);
            p_equal.map_or(saturation::MIN_RUN, |p| saturation::min_run(p, n_moving))
        };
        let marks = |x: &[f64]| -> (Vec<bool>, usize) {
            let (lo, hi) = identify::min_max(x);
            let min_run = min_run_of(x, (lo, hi));
            // A column that never varies (an unused axis) has no limit to sit at.
            if lo >= hi {
                return (vec![false; x.len()], min_run);
            }
            // An extreme far from the rest level is reached only while the
            // target passes; a short run there already is saturation (a
            // quantised flat top is told apart by the refit of the pass).
            // Near the rest level, slow changes repeat values for a while.
            let rest: Vec<f64> = (0..n).filter(|&k| at_rest(t[k])).map(|k| x[k]).collect();
            let rest_level = median(&rest).unwrap_or(0.5 * (lo + hi));
            let run_for = |level: f64| {
                if (level - rest_level).abs() > 0.5 * (hi - lo) {
                    saturation::MIN_RUN
                } else {
                    min_run
                }
            };
            let mut marked = saturation::mark(x, &[], 1);
            // Keep the runs with enough samples in motion.
            let mut start = 0;
            for i in 1..=x.len() {
                if i == x.len() || marked[i] != marked[start] || x[i] != x[start] {
                    if marked[start] {
                        let in_motion = (start..i).filter(|&k| moving(t[k])).count();
                        if in_motion < run_for(x[start]) {
                            marked[start..i].iter_mut().for_each(|m| *m = false);
                        }
                    }
                    start = i;
                }
            }
            (marked, min_run)
        };
        let axes: Vec<&Vec<f64>> = columns.iter().filter(|c| c.len() == n_signal).collect();
        let (marked, min_run) = if let (Some(full), false) = (axis_full_scale, axes.is_empty()) {
            // Only the axes mark saturation, and only where they reach full
            // scale: an axis that never does (the usual recording) marks
            // nothing, and its runs need not be found.
            let mut marked = vec![false; n];
            let at_limit = AXIS_AT_FULL_SCALE * full;
            for c in axes {
                if synced.index.iter().all(|&i| c[i].abs() < at_limit) {
                    continue;
                }
                let synced_c: Vec<f64> = synced.index.iter().map(|&i| c[i]).collect();
                let (cm, _) = marks(&synced_c);
                for ((m, x), value) in marked.iter_mut().zip(cm).zip(&synced_c) {
                    *m |= x && value.abs() >= at_limit;
                }
            }
            (marked, min_run_of(v, identify::min_max(v)))
        } else {
            let (mut marked, min_run) = marks(v);
            for c in axes {
                let synced_c: Vec<f64> = synced.index.iter().map(|&i| c[i]).collect();
                for (m, x) in marked.iter_mut().zip(marks(&synced_c).0) {
                    *m |= x;
                }
            }
            (marked, min_run)
        };
        let (mut s2, mut count) = (0.0, 0usize);
        for i in 0..n - 1 {
            if at_rest(t[i]) && at_rest(t[i + 1]) && !marked[i] && !marked[i + 1] {
                s2 += (v[i + 1] - v[i]).powi(2);
                count += 1;
            }
        }
        let noise = (count >= 6 && s2 > 0.0).then(|| (s2 / (2.0 * count as f64)).sqrt());
        let quantum = v
            .windows(2)
            .map(|w| (w[1] - w[0]).abs())
            .filter(|d| *d > 0.0)
            .fold(f64::INFINITY, f64::min);
        Self {
            marked,
            min_run,
            noise,
            quantum: if quantum.is_finite() { quantum } else { 0.0 },
        }
    }
}

/// Runs `a` and `b`, `b` on a second (scoped) thread when `parallel` and
/// the system gives one, else one after the other; a panic in either is
/// propagated. The results are the same either way.
pub fn join<A: Send, B: Send>(
    a: impl FnOnce() -> A + Send,
    b: impl FnOnce() -> B + Send,
    parallel: bool,
) -> (A, B) {
    if !parallel {
        return (a(), b());
    }
    // `b` stays here until the thread takes it: when no thread can be
    // started, it is run on this one.
    let b = std::sync::Mutex::new(Some(b));
    let take = || b.lock().unwrap_or_else(|e| e.into_inner()).take();
    std::thread::scope(|s| {
        let spawned = std::thread::Builder::new().spawn_scoped(s, || take().map(|b| b()));
        let ra = a();
        let rb = match spawned {
            Ok(handle) => handle
                .join()
                .unwrap_or_else(|panic| std::panic::resume_unwind(panic)),
            Err(_) => take().map(|b| b()),
        };
        (ra, rb.expect("run once, on one thread or the other"))
    })
}

// A second thread's start in a fresh `ctcr` process costs 0.1-0.35 ms on a
// small VM and its core is not always free, while within a longer-lived
// process it is cheaper: the thresholds keep a 2k recording of any sensor
// on one thread and give longer ones two (the rests cost 200-700
// instructions per sample). Hall's pass fits, the costliest per sample,
// were measured slower with a thread in the process on every Hall variant
// (passes of up to 730 samples). The calib README has the measurements.

/// Samples each pass needs before the two pass fits run on two threads.
/// It also picks the second fit's start: on two threads each pass starts
/// from its own grid, one after the other the second from the first's
/// shape (`PassStage::fit`), which moves the homes within the fits'
/// tolerance.
const PARALLEL_PASS_SAMPLES: usize = 1000;

/// Synchronised samples from which the rests are measured beside S-9.
const PARALLEL_RESTS_SAMPLES: usize = 3000;

/// The pass stage of [`run`] (S-10 and its checks), with what it needs of
/// the stages before.
struct PassStage<'a> {
    preps: &'a [PassSamples],
    model: &'a dyn PassModel,
    settings: &'a Settings,
    synced: &'a Synced,
    rests: &'a Rests,
    /// Samples a pass needs for its fit.
    need: usize,
}

impl PassStage<'_> {
    /// A warning when pass `pass`'s reported fit leaves residuals of RMS
    /// `residual_rms` far above the rests' noise.
    fn misfit_warning(&self, pass: usize, residual_rms: f64, d: &mut Diagnostics) {
        let Some(noise) = self.rests.noise else {
            return;
        };
        let unit = self.settings.sensor.unit();
        // Quantisation adds q²/12 of variance that differences may miss.
        let floor = noise.max(self.rests.quantum / 12f64.sqrt());
        let ratio = residual_rms / floor;
        if ratio > MISFIT_RATIO {
            d.warnings.push(format!(
                "pass {}: the fit's residuals (RMS {residual_rms:.4} {unit}) are {ratio:.1}× the noise in the rests ({floor:.4} {unit}): the {} model does not describe this signal well and the home may be biased; {}",
                pass + 1,
                self.settings.sensor,
                error::MODEL_REMARK
            ));
        }
    }

    /// Fits both passes and checks them, pushing each into `d.passes`;
    /// returns each pass's samples after trimming. `symmetric`: the paper's
    /// processing, each pass refitted on a window symmetric about its
    /// extremum (what is reported). Without it each pass is fitted once over
    /// its whole range (`identify::fit_pass_whole`, thinned), which is all
    /// EM's joint fit of both passes needs (its start, and residuals for
    /// the checks).
    fn fit(&self, symmetric: bool, d: &mut Diagnostics) -> Result<Vec<Vec<usize>>, CalibError> {
        let PassStage {
            preps,
            model,
            settings,
            synced,
            rests,
            need,
        } = *self;
        let (t, v) = (&synced.time_s, &synced.value);
        let unit = settings.sensor.unit();
        // The two pass fits (S-10), the bulk of the work; the checks below
        // take them in pass order, so the outcome and its messages are those
        // of one pass after the other. `other_fit`: the other pass's fit,
        // whose shape starts this one.
        let fit_of = |p: &PassSamples, other_fit: Option<&ctcr_lsq::Report>| {
            (p.idx.len() >= need).then(|| {
                let alpha: Vec<f64> = p
                    .idx
                    .iter()
                    .map(|&i| synced.alpha_deg[i].to_radians())
                    .collect();
                let vals: Vec<f64> = p.idx.iter().map(|&i| v[i]).collect();
                if symmetric {
                    let start = other_fit.and_then(|fit| identify::shape_start(fit, &alpha, &vals));
                    identify::fit_pass(model, &alpha, &vals, start.as_deref())
                } else {
                    identify::fit_pass_whole(model, &alpha, &vals)
                }
            })
        };
        // Long passes are fitted on two cores, each from its own start (a
        // second thread is worth it only then). Otherwise one after the
        // other, and the second starts from the first's shape: both sweep
        // the same tip path past the same sensor, so they share the model's
        // shape (Hall's closest approach and radius, the inductive ρ, the
        // EM cos 2φ amplitude where its joint fit is not used), and the
        // second fit is spared its start grid and, for Hall, the crawl
        // along the shape's valley (Hall 2k: its first fit 14 iterations →
        // 6, the home the same to 1e-13°).
        let (first, second) = if preps.iter().all(|p| p.idx.len() >= PARALLEL_PASS_SAMPLES) {
            join(|| fit_of(&preps[0], None), || fit_of(&preps[1], None), true)
        } else {
            let first = fit_of(&preps[0], None);
            let first_fit = first
                .as_ref()
                .and_then(|fit| fit.as_ref().ok())
                .map(|(fit, _)| fit);
            let second = fit_of(&preps[1], first_fit);
            (first, second)
        };
        // Each pass's samples after trimming (before the symmetric window).
        let mut pass_samples: Vec<Vec<usize>> = Vec::with_capacity(2);
        for ((pass, prep), fitted) in preps.iter().enumerate().zip([first, second]) {
            let PassSamples {
                base,
                ext,
                at_ext,
                on_flank,
                idx,
            } = prep;
            let (base, ext) = (*base, *ext);
            if !on_flank.is_empty() {
                let level =
                    median(&on_flank.iter().map(|&i| v[i]).collect::<Vec<_>>()).unwrap_or(0.0);
                d.saturation.push(Saturation {
                    pass: pass + 1,
                    place: saturation::Place::Flank,
                    samples: on_flank.len(),
                    level,
                });
                d.warnings.push(format!(
                    "pass {}: removed {} samples where the sensor sat at its limit ({level:.4} {unit}) on a flank before the fit (S-9)",
                    pass + 1,
                    on_flank.len()
                ));
            }
            // The pass's fit (`fitted`) is kept until the clipping check below
            // has had its say (a clipped pass is refused as such, whatever its
            // fit did); the check starts from it.
            if at_ext.len() >= 2 {
                let ctx = ClipCheck {
                    model,
                    settings,
                    synced,
                    idx,
                    at_ext,
                    side: (ext - base).signum(),
                    noise: rests.noise,
                    quantum: rests.quantum,
                    need,
                    start: match &fitted {
                        Some(Ok((r, _))) => Some(r.x.as_slice()),
                        _ => None,
                    },
                };
                if let Some(e) = ctx.refuse(pass + 1)? {
                    d.saturation.push(Saturation {
                        pass: pass + 1,
                        place: saturation::Place::Extremum,
                        samples: at_ext.len(),
                        level: median(&at_ext.iter().map(|&i| v[i]).collect::<Vec<_>>())
                            .unwrap_or(0.0),
                    });
                    return Err(e);
                }
            }
            let Some(fitted) = fitted else {
                return Err(CalibError::NoExtremum {
                    pass: pass + 1,
                    detail: format!(
                        "only {} samples vary in this pass, {need} are needed",
                        idx.len()
                    ),
                });
            };
            let (r, used) = fitted?;
            pass_samples.push(idx.clone());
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
            let fit = FitDiagnostics::from_report(&r);
            if symmetric {
                self.misfit_warning(pass, fit.residual_rms, d);
            }
            d.passes.push(PassFit {
                alpha_extremum_deg: r.x[0].to_degrees(),
                std_err_deg: noise_scaled_std_err(&r, 0, model.num_params()).to_degrees(),
                window_s: [t[idx[0]], t[idx[idx.len() - 1]]],
                params: model
                    .param_names()
                    .iter()
                    .zip(r.x.iter())
                    .map(|(k, v)| (k.to_string(), *v))
                    .collect(),
                fit,
                alpha_deg: idx.iter().map(|&i| synced.alpha_deg[i]).collect(),
                value: vals,
                p: r.x.as_slice().to_vec(),
            });
        }
        Ok(pass_samples)
    }
}

/// One pass's samples (indices into the synchronised recording).
struct PassSamples {
    /// Normalised value halfway between the pass's two rest levels.
    base: f64,
    /// Normalised value farthest from `base` in the window: the extremum.
    ext: f64,
    /// Saturated samples at the extremum.
    at_ext: Vec<usize>,
    /// Saturated samples on a flank (left out of the fit).
    on_flank: Vec<usize>,
    /// The samples the pass is fitted to.
    idx: Vec<usize>,
}

/// Whether saturated samples at a pass's extremum hide the extremum.
struct ClipCheck<'a> {
    model: &'a dyn ctcr_sensors::PassModel,
    settings: &'a Settings,
    synced: &'a Synced,
    /// The pass's samples after trimming, saturated ones included.
    idx: &'a [usize],
    /// The saturated samples at the extremum.
    at_ext: &'a [usize],
    /// +1 when the extremum is a maximum, −1 a minimum.
    side: f64,
    noise: Option<f64>,
    quantum: f64,
    need: usize,
    /// The pass's fit with the saturated samples, as start values.
    start: Option<&'a [f64]>,
}

impl ClipCheck<'_> {
    /// Fits the pass without the saturated samples: if the model then puts
    /// the extremum beyond their level by more than the noise allows, the
    /// sensor clipped it and the pass is refused; a flat top that is only
    /// quantisation stays within the noise and is kept.
    fn refuse(&self, pass: usize) -> Result<Option<CalibError>, CalibError> {
        let v = &self.synced.value;
        let level = median(&self.at_ext.iter().map(|&i| v[i]).collect::<Vec<_>>()).unwrap_or(0.0);
        let unit = self.settings.sensor.unit();
        let clipped = |overshoot: Option<f64>, advice: String| CalibError::SaturatedExtremum {
            pass,
            samples: self.at_ext.len(),
            level,
            unit,
            detail: match overshoot {
                Some(o) => format!("fitted without them, the extremum lies {o:.4} {unit} beyond"),
                None => "too little of the pass is left without them to fit it".into(),
            },
            advice,
        };
        let rest: Vec<usize> = self
            .idx
            .iter()
            .copied()
            .filter(|i| !self.at_ext.contains(i))
            .collect();
        let generic = || self.generic_advice();
        if rest.len() < self.need {
            return Ok(Some(clipped(None, generic())));
        }
        let alpha: Vec<f64> = rest
            .iter()
            .map(|&i| self.synced.alpha_deg[i].to_radians())
            .collect();
        let vals: Vec<f64> = rest.iter().map(|&i| v[i]).collect();
        let Ok((r, _)) = identify::fit_pass(self.model, &alpha, &vals, self.start) else {
            return Ok(Some(clipped(None, generic())));
        };
        if !r.termination.converged() {
            return Ok(Some(clipped(None, generic())));
        }
        let p = r.x.as_slice();
        let mut g = vec![0.0; p.len()];
        let peak = self.model.eval(p[0], p, &mut g);
        let overshoot = self.side * (peak - level);
        let noise = self.noise.unwrap_or_else(|| r.residual_rms());
        let limit = (CLIP_OVERSHOOT_SIGMAS * noise).max(2.0 * self.quantum);
        // NaN (no usable fit) counts as no evidence of clipping.
        if overshoot.is_nan() || overshoot <= limit {
            return Ok(None);
        }
        let advice = match self.settings.sensor {
            SensorKind::Hall => self.hall_advice(p, level).unwrap_or_else(generic),
            _ => generic(),
        };
        Ok(Some(clipped(Some(overshoot), advice)))
    }

    fn generic_advice(&self) -> String {
        match self.settings.sensor {
            SensorKind::Em => "keep the tracked coil inside the tracker's measurement volume (move the field generator or the reference) and record again".into(),
            _ => "move the sensor farther from the target until its reading at the home stays inside the sensor's range with some margin (check it live while placing the sensor, S-3), and record again".into(),
        }
    }

    /// The Hall model knows the magnet's field as a function of distance, so
    /// it can say how much farther the sensor must be for the field at the
    /// home to stay 10 % below the saturated level.
    fn hall_advice(&self, p: &[f64], level: f64) -> Option<String> {
        let (c, k, e) = (p[1], p[2], p[3]);
        let unit = RingMagnet {
            remanence_t: 1.0,
            ..self.settings.magnet
        };
        let b = |s: f64| unit.on_axis(s).0;
        let target = 0.9 * (level - c) / k;
        if !(target > 0.0 && target.is_finite()) {
            return None;
        }
        // The field falls beyond its on-axis peak; search there.
        let s_peak = (0..=400)
            .map(|i| i as f64 * 5e-5)
            .max_by(|a, b_| b(*a).total_cmp(&b(*b_)))?;
        let (mut lo, mut hi) = (e.max(s_peak), 0.3);
        if !(b(lo) > target && b(hi) < target) {
            return None;
        }
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if b(mid) > target {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        // Gain and gap trade off in the fit, so only the change is reliable.
        let farther_mm = (hi - e) * 1e3;
        Some(format!(
            "move the sensor about {farther_mm:.1} mm farther from the target, so the field at the home stays inside the sensor's range, and record again"
        ))
    }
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

/// The samples `(t, v)` of a normalised series with t in [a, b].
fn section(tn: &[f64], vn: &[f64], a: f64, b: f64) -> Vec<(f64, f64)> {
    segment::time_range(tn, a, b)
        .map(|i| (tn[i], vn[i]))
        .collect()
}

/// Candidate start values of eq. 5 (see [`segmentation_start`]); all three
/// shapes share the boundaries, where each pass's signal leaves and
/// rejoins its rests, and the joint's motion phases are the other
/// candidate for them.
struct Starts {
    /// Sinusoids of one revolution's period (signals sinusoidal in the tip
    /// angle: inductive, EM).
    sine: segment::SegmentParams,
    /// Single-period bumps spanning each pass's active part, from one
    /// boundary to the other: the bump shape on the sinusoid's footing, to
    /// choose between the two.
    edge_bump: segment::SegmentParams,
    /// Single-period bumps fitted to each pass's peak (peaked signals:
    /// Hall; see [`peak_bump`]). A peaked field's flanks (a Hall field
    /// falls off as a power of the distance) are far wider than the period
    /// of the sinusoid that fits its peak, so the edge bump starts the fit
    /// across a wide valley of boundaries and widths (on the 2k Hall
    /// recording: 24 evaluations to a minimum of residual RMS 0.20; from
    /// this one, 6 to one of 0.12). The boundaries stay at the edges: the
    /// fitted ones end up near there, beyond the bump's feet (with the
    /// start's boundaries at the feet instead, S-9 took 246 evaluations
    /// over the 2k Hall recordings of the process bench, against 129).
    bump: segment::SegmentParams,
    /// The joint's motion phases: the other candidate for the boundaries.
    /// Where the signal leaves its rests by the threshold lies inside a
    /// pass's true boundaries by the time the signal takes to rise that
    /// far; the joint's starts and stops are off by the sensor's latency.
    motion: [f64; 4],
}

impl Starts {
    /// The start S-9 fits from, on the points it fits: the start of
    /// [`Starts::choose_boundaries`], and for a sinusoid that start refined
    /// ([`Starts::refine`]) where that fits better.
    fn choose(&self, points: &segment::Points, t_r: f64) -> segment::SegmentParams {
        let (chosen, sine, cost) = self.choose_boundaries(points, t_r);
        if !sine {
            return chosen;
        }
        let refined = Self::refine(&chosen, points);
        if segment::cost(points, t_r, &refined) < cost {
            refined
        } else {
            chosen
        }
    }

    /// The bump on the peak where the bump shape fits better than the
    /// sinusoid, judged on the edge bump, which spans the same active part
    /// as the sinusoid (a fair comparison of the two shapes); else the
    /// sinusoid (and then `true`). Its four boundaries are where the signal
    /// leaves its rests, or the joint's motion phases (all four together)
    /// when those fit S-9's points better. The shape keeps the amplitudes,
    /// phases and offsets found between the signal's boundaries either way.
    /// Also returns the start's cost.
    fn choose_boundaries(
        &self,
        points: &segment::Points,
        t_r: f64,
    ) -> (segment::SegmentParams, bool, f64) {
        let (shape, sine) = self.choose_shape(points, t_r);
        let at_motion = segment::SegmentParams {
            t_c: self.motion,
            ..shape
        };
        let (cost_motion, cost_shape) = (
            segment::cost(points, t_r, &at_motion),
            segment::cost(points, t_r, &shape),
        );
        if cost_motion < cost_shape {
            (at_motion, sine, cost_motion)
        } else {
            (shape, sine, cost_shape)
        }
    }

    /// The shape [`Starts::choose`] starts from, on the signal's
    /// boundaries, and whether it is the sinusoid.
    fn choose_shape(&self, points: &segment::Points, t_r: f64) -> (segment::SegmentParams, bool) {
        let Starts {
            sine,
            edge_bump,
            bump,
            motion: _,
        } = *self;
        if segment::cost(points, t_r, &edge_bump) < segment::cost(points, t_r, &sine) {
            return (bump, false);
        }
        // The sinusoid's amplitude and phase come from one extreme sample
        // and an edge; the extremum of a pass that spans half a period or
        // less is flat and its time noisy, and over a short sweep (a sixth
        // of a period at ±30°) amplitude and offset trade against the
        // period along a valley that the fit then crawls along. The
        // least-squares ones for each pass's points at its period start it
        // nearer.
        let fitted = segment::SegmentParams {
            pass1: segment::with_linear_fit(sine.pass1, &points.between(sine.t_c[0], sine.t_c[1])),
            pass2: segment::with_linear_fit(sine.pass2, &points.between(sine.t_c[2], sine.t_c[3])),
            ..sine
        };
        (fitted, true)
    }

    /// A sinusoid start `p` with each section's period fitted as well, on
    /// the points between its boundaries ([`segment::with_period_fit`]),
    /// and its boundaries then where each section meets the rest level
    /// beside it ([`segment::crossing`]); its boundaries left as they are
    /// where the new ones would be out of order. The period fit takes the
    /// points between `p`'s boundaries, the motion phases where
    /// [`Starts::choose_boundaries`] chose those.
    fn refine(p: &segment::SegmentParams, points: &segment::Points) -> segment::SegmentParams {
        let mut q = *p;
        q.pass1 = segment::with_period_fit(q.pass1, &points.between(q.t_c[0], q.t_c[1]));
        q.pass2 = segment::with_period_fit(q.pass2, &points.between(q.t_c[2], q.t_c[3]));
        let [y1, y3, y5] = q.levels;
        let t_c = [
            segment::crossing(&q.pass1, y1, q.t_c[0]),
            segment::crossing(&q.pass1, y3, q.t_c[1]),
            segment::crossing(&q.pass2, y3, q.t_c[2]),
            segment::crossing(&q.pass2, y5, q.t_c[3]),
        ]
        .map(|x| x.clamp(0.0, 1.0));
        if t_c[0] < t_c[1] && t_c[1] <= t_c[2] && t_c[2] < t_c[3] {
            q.t_c = t_c;
        }
        q
    }
}

/// Candidate start values of eq. 5 from the motion phases `m` and joint
/// speeds (normalised) and the signal's activity (see [`Starts`]). Also
/// returns the noise level of the normalised signal.
fn segmentation_start(
    tn: &[f64],
    vn: &[f64],
    m: [f64; 4],
    speed: [f64; 2],
) -> Result<(Starts, f64), CalibError> {
    let in_range = |a: f64, b: f64| vn[segment::time_range(tn, a, b)].to_vec();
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
    let mut p = segment::SegmentParams::default();
    let mut edge_bump = segment::SegmentParams::default();
    let mut bump = segment::SegmentParams::default();
    for (pass, (a, b, ya, yb)) in [(m[0], m[1], y1, y3), (m[2], m[3], y3, y5)]
        .into_iter()
        .enumerate()
    {
        let samples = section(tn, vn, a, b);
        if samples.len() < 3 {
            return Err(CalibError::Segmentation(format!(
                "pass {} holds only {} signal samples; record at a higher rate or sweep more slowly",
                pass + 1,
                samples.len()
            )));
        }
        let base = 0.5 * (ya + yb);
        // The first sample farthest from the base (none when all sit on it).
        let dev = |k: usize| (samples[k].1 - base).abs();
        let top = (0..samples.len())
            .filter(|&k| dev(k) > 0.0)
            .reduce(|best, k| if dev(k) > dev(best) { k } else { best });
        let (t_ext, ext) = top.map_or((a, base), |k| samples[k]);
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
        p.t_c[2 * pass] = ta;
        p.t_c[2 * pass + 1] = tb;
        // Average position: the extremum sample alone is noisy; the edge
        // nearer the extremum in time anchors the amplitude.
        let (t_edge, edge) = if t_ext - ta < tb - t_ext {
            (ta, ya)
        } else {
            (tb, yb)
        };
        let sine = segment::sinusoid_start(360.0 / speed[pass], t_ext, ext, t_edge, edge);
        let edges = segment::bump_start(ta, tb, base, ext);
        let peak = top
            .and_then(|k| peak_bump(&samples, k, base))
            .unwrap_or(edges);
        let [sine_pass, edge_pass, peak_pass] = if pass == 0 {
            [&mut p.pass1, &mut edge_bump.pass1, &mut bump.pass1]
        } else {
            [&mut p.pass2, &mut edge_bump.pass2, &mut bump.pass2]
        };
        (*sine_pass, *edge_pass, *peak_pass) = (sine, edges, peak);
    }
    p.levels = [y1, y3, y5];
    for candidate in [&mut edge_bump, &mut bump] {
        candidate.levels = p.levels;
        candidate.t_c = p.t_c;
    }
    Ok((
        Starts {
            sine: p,
            edge_bump,
            bump,
            motion: m,
        },
        sigma,
    ))
}

/// The single-period bump that fits the peak of a pass's `samples` (time,
/// value) on `base`, its extreme at sample `top`: centred between the
/// half-maximum crossings on either side of it (walking out from it, so
/// that a spike or a second lobe elsewhere does not count), its period
/// twice their distance, as a bump 1 − cos is at half height a quarter
/// period either side of its top. `None` when fewer than three samples lie
/// above half the peak: too few to measure its width.
fn peak_bump(samples: &[(f64, f64)], top: usize, base: f64) -> Option<segment::Sinusoid> {
    let ext = samples[top].1;
    let half = 0.5 * (ext - base).abs();
    let above = |k: usize| (samples[k].1 - base).abs() > half;
    let (mut lo, mut hi) = (top, top);
    while lo > 0 && above(lo - 1) {
        lo -= 1;
    }
    while hi + 1 < samples.len() && above(hi + 1) {
        hi += 1;
    }
    if hi - lo < 2 {
        return None;
    }
    let (t_lo, t_hi) = (samples[lo].0, samples[hi].0);
    let (centre, fwhm) = (0.5 * (t_lo + t_hi), t_hi - t_lo);
    Some(segment::bump_start(centre - fwhm, centre + fwhm, base, ext))
}

#[cfg(test)]
mod blend_tests {
    use super::*;

    /// However unevenly a recording is sampled, twice its median spacing
    /// stays within the floor once it has 1,100 samples or more, which is
    /// why the median is skipped there; below, it can exceed it.
    #[test]
    fn the_floor_bounds_twice_the_median_spacing_of_a_long_recording() {
        // Half the spacings as wide as they can be (the rest nearly zero):
        // the largest median n samples over [0, 1] can have.
        for n in [1100usize, 1500, 4000] {
            let wide = (n - 1).div_ceil(2);
            let gap = 1.0 / wide as f64;
            let mut tn = vec![0.0];
            for k in 1..n {
                let last = tn[k - 1];
                tn.push(if k % 2 == 1 && k / 2 < wide {
                    last + gap
                } else {
                    last
                });
            }
            let spacing: Vec<f64> = tn.windows(2).map(|w| w[1] - w[0]).collect();
            let med = median(&spacing).unwrap();
            assert!(2.0 * med <= MIN_BLEND_HALF_WIDTH, "n {n}: 2 × {med}");
            assert_eq!(blend_half_width(&tn), MIN_BLEND_HALF_WIDTH);
        }
        // 500 even samples: twice the spacing, 1/499 · 2, is above the floor.
        let tn: Vec<f64> = (0..500).map(|k| k as f64 / 499.0).collect();
        assert!((blend_half_width(&tn) - 2.0 / 499.0).abs() < 1e-15);
    }
}

#[cfg(test)]
mod start_tests {
    use super::*;

    /// Samples every 1/2000 of a normalised recording: rests at zero and,
    /// per pass, `pass(t)`.
    fn recording(pass: impl Fn(f64) -> f64) -> (Vec<f64>, Vec<f64>) {
        let t: Vec<f64> = (0..2000).map(|i| i as f64 / 2000.0).collect();
        let v = t.iter().map(|&t| pass(t)).collect();
        (t, v)
    }

    /// The motion phases of [`recording`]'s passes and a joint speed.
    const PHASES: [f64; 4] = [0.1, 0.4, 0.6, 0.9];
    const SPEED: [f64; 2] = [1200.0, 1200.0];

    /// The joint angle (deg) at normalised time `t` of a sweep over
    /// ±`half_range_deg` at constant speed in each of [`PHASES`]' passes:
    /// −half before pass 1, +half between the passes, −half after.
    fn joint_deg(t: f64, half_range_deg: f64) -> f64 {
        let sweep = |a: f64, b: f64, from: f64| {
            let x = ((t - a) / (b - a)).clamp(0.0, 1.0);
            from * (1.0 - 2.0 * x)
        };
        if t < 0.5 {
            sweep(PHASES[0], PHASES[1], -half_range_deg)
        } else {
            sweep(PHASES[2], PHASES[3], half_range_deg)
        }
    }

    /// Half the sweep of [`tracked`].
    const TRACKED_HALF_RANGE_DEG: f64 = 30.0;

    /// The joint speed of [`tracked`]'s passes (normalised time).
    const TRACKED_SPEED: f64 = 2.0 * TRACKED_HALF_RANGE_DEG / (PHASES[1] - PHASES[0]);

    /// A tracker's coordinate over a ±30° sweep: the cosine of the joint
    /// angle, a sinusoid of period 360°/speed in each pass.
    fn tracked(t: f64) -> f64 {
        joint_deg(t, TRACKED_HALF_RANGE_DEG).to_radians().cos()
    }

    /// The field of a dipole passing at closest distance w = 0.02 at
    /// `centre`, 1 / (1 + x²)^{3/2} with x = (t − centre) / w: its flanks
    /// reach far beyond its peak, as a Hall field's do.
    fn dipole(t: f64, centre: f64) -> f64 {
        (1.0 + ((t - centre) / 0.02).powi(2)).powf(-1.5)
    }

    /// Two passes of a dipole's field; the first with a narrow second lobe
    /// at 0.3 of 0.8 times the peak (above half of it) on its late flank.
    fn peaked(t: f64) -> f64 {
        let lobe = 0.8 * (-((t - 0.3) / 0.003).powi(2)).exp();
        dipole(t, 0.2) + lobe + dipole(t, 0.75)
    }

    /// The bump start of a peaked pass sits on its peak: its top at the
    /// peak's centre and its half maximum where the signal's is (a bump
    /// 1 − cos is at half height a quarter period either side of its top),
    /// whatever lies beyond the crossings around the peak (the lobe); the
    /// edge bump spans the active part, from boundary to boundary.
    #[test]
    fn the_bump_start_sits_on_the_peak_and_the_edge_bump_spans_the_active_part() {
        let (t, v) = recording(peaked);
        let (starts, _) = segmentation_start(&t, &v, PHASES, SPEED).expect("start");
        // The dipole field is at half its peak at x = √(2^{2/3} − 1).
        let half_x = 0.02 * (2f64.powf(2.0 / 3.0) - 1.0).sqrt();
        for (pass, centre) in [(starts.bump.pass1, 0.2), (starts.bump.pass2, 0.75)] {
            let top = 0.5 * pass.phase + 0.25 * pass.period;
            assert!((top - centre).abs() < 1e-3, "top {top} vs {centre}");
            let quarter = 0.25 * pass.period;
            assert!((quarter - half_x).abs() < 1e-3, "{quarter} vs {half_x}");
        }
        let tc = starts.sine.t_c;
        for (k, edges) in [(0, starts.edge_bump.pass1), (2, starts.edge_bump.pass2)] {
            assert!((edges.period - (tc[k + 1] - tc[k])).abs() < 1e-12);
        }
        // The lobe lies inside the first pass's active part: its edge bump
        // is off the peak.
        let edge_top = 0.5 * starts.edge_bump.pass1.phase + 0.25 * starts.edge_bump.pass1.period;
        assert!((edge_top - 0.2).abs() > 0.02, "edge bump top {edge_top}");
    }

    /// Too few samples above half the peak to measure its width: the bump
    /// start is the edge bump.
    #[test]
    fn a_peak_of_fewer_than_three_samples_above_half_starts_from_the_edge_bump() {
        let at = |values: &[f64]| -> Vec<(f64, f64)> {
            values
                .iter()
                .enumerate()
                .map(|(i, &v)| (0.1 + 0.01 * i as f64, v))
                .collect()
        };
        let narrow = at(&[0.0, 0.1, 0.3, 0.4, 1.0, 0.45, 0.3, 0.1, 0.0]);
        assert!(peak_bump(&narrow, 4, 0.0).is_none());
        let (t, v) = recording(|t| {
            let spike = (t - 0.25).abs() < 2.5e-4;
            if spike || (t - 0.75).abs() < 2.5e-4 {
                1.0
            } else {
                0.0
            }
        });
        let (starts, _) = segmentation_start(&t, &v, PHASES, SPEED).expect("start");
        assert_eq!(starts.bump, starts.edge_bump);
        // Three samples above half, at 0.13..0.15: the top at the middle
        // one, the period twice their spread.
        let wide = at(&[0.0, 0.1, 0.3, 0.6, 1.0, 0.7, 0.3, 0.1, 0.0]);
        let bump = peak_bump(&wide, 4, 0.0).expect("wide enough");
        assert!((0.5 * bump.phase + 0.25 * bump.period - 0.14).abs() < 1e-12);
        assert!((bump.period - 0.04).abs() < 1e-12);
    }

    /// The shape is chosen on the edge bump: a peaked signal starts from
    /// the bump on its peak; an inductive sensor's (its own model over a
    /// ±60° sweep, ρ = 0.5) from the sinusoid of one revolution's period,
    /// although the bump on its peak costs less than the sinusoid's start
    /// there, so that judged on it this pass would start from the bump.
    #[test]
    fn a_peaked_signal_starts_from_the_peak_bump_and_an_inductive_one_from_the_sinusoid() {
        let half_range_deg = 60.0;
        let speed = [2.0 * half_range_deg / (PHASES[1] - PHASES[0]); 2];
        let inductive = |t: f64| {
            let alpha_deg = joint_deg(t, half_range_deg);
            let mut g = [0.0; 4];
            InductiveModel.eval(alpha_deg.to_radians(), &[0.0, 0.0, 1.0, 0.5], &mut g)
        };
        let t_r = 0.004;
        for (signal, speed, peaked_signal) in [
            (&peaked as &dyn Fn(f64) -> f64, SPEED, true),
            (&inductive, speed, false),
        ] {
            let (t, v) = recording(signal);
            let (starts, _) = segmentation_start(&t, &v, PHASES, speed).expect("start");
            let (bump, sine) = (starts.bump, starts.sine);
            let binned = segment::Binned::new(&t, &v, t_r);
            let points = binned.points();
            let cost = |p| segment::cost(&points, t_r, p);
            let peak_beats_sine = cost(&bump) < cost(&sine);
            let (chosen, ..) = starts.choose_boundaries(&points, t_r);
            if peaked_signal {
                assert_eq!(chosen, bump);
            } else {
                assert!(peak_beats_sine, "the case the rule is for");
                assert_eq!(chosen.t_c, sine.t_c);
                assert_eq!(chosen.pass1.period, 360.0 / speed[0]);
            }
        }
    }

    /// The boundaries S-9 starts from: where a peaked signal leaves its
    /// rests (its flanks are flat near the joint's starts and stops); the
    /// joint's motion phases for a tracker's coordinate over a ±30° sweep,
    /// which leaves its rest as soon as the joint moves, so that where it
    /// has risen by the threshold lies inside the pass.
    #[test]
    fn s9_starts_from_the_boundaries_that_fit_better() {
        let t_r = 0.004;
        for (signal, speed, motion_fits_better) in [
            (&peaked as &dyn Fn(f64) -> f64, SPEED, false),
            (&tracked, [TRACKED_SPEED; 2], true),
        ] {
            let (t, v) = recording(signal);
            let (starts, _) = segmentation_start(&t, &v, PHASES, speed).expect("start");
            let signal_edges = starts.sine.t_c;
            let binned = segment::Binned::new(&t, &v, t_r);
            let points = binned.points();
            let (shape, _) = starts.choose_shape(&points, t_r);
            let (chosen, ..) = starts.choose_boundaries(&points, t_r);
            if motion_fits_better {
                for pass in [0, 2] {
                    assert!(
                        signal_edges[pass] > PHASES[pass]
                            && signal_edges[pass + 1] < PHASES[pass + 1],
                        "the signal's edges {signal_edges:?} lie inside the passes"
                    );
                }
                let at_motion = segment::SegmentParams {
                    t_c: PHASES,
                    ..shape
                };
                assert_eq!(chosen, at_motion, "the shape, on the motion phases");
            } else {
                assert_eq!(chosen, shape, "the shape, on the signal's edges");
                assert_eq!(chosen.t_c, signal_edges);
            }
        }
    }

    /// A sinusoid start refined: a tracker's coordinate over a ±30° sweep
    /// is a sinusoid of period 360°/speed in each pass, here with the
    /// joint speed stated 6 % high (the start's period 6 % short). The
    /// refined start has the true period and its boundaries where the
    /// passes meet the rests, the motion phases; S-9 from it takes fewer
    /// evaluations than from the start before refining, to a fit as good.
    #[test]
    fn s9_refines_a_sinusoid_start_to_the_period_and_edges_of_its_passes() {
        let t_r = 0.004;
        let (t, v) = recording(tracked);
        let (starts, _) =
            segmentation_start(&t, &v, PHASES, [1.06 * TRACKED_SPEED; 2]).expect("start");
        let binned = segment::Binned::new(&t, &v, t_r);
        let points = binned.points();
        let (unrefined, sine, _) = starts.choose_boundaries(&points, t_r);
        assert!(sine, "a tracked coordinate starts from the sinusoid");
        let refined = Starts::refine(&unrefined, &points);
        assert_eq!(starts.choose(&points, t_r), refined, "it fits better");
        for s in [refined.pass1, refined.pass2] {
            let want = 360.0 / TRACKED_SPEED;
            assert!(
                (s.period - want).abs() < 1e-4 * want,
                "{} vs {want}",
                s.period
            );
        }
        for (got, want) in refined.t_c.iter().zip(PHASES) {
            assert!((got - want).abs() < 0.1 * t_r, "{:?}", refined.t_c);
        }
        let fit = |p0| {
            let (seg, report) = segment::fit(&points, t_r, &p0).expect("fit");
            (seg.fit.residual_rms, report.nfev)
        };
        let (rms_refined, nfev_refined) = fit(refined);
        let (rms_unrefined, nfev_unrefined) = fit(unrefined);
        assert!(
            nfev_refined < nfev_unrefined,
            "{nfev_refined} vs {nfev_unrefined}"
        );
        // Both fits end at the blend's misfit at the passes' kinks, about
        // 1e-5 of the span, the refined start's no worse.
        assert!(rms_unrefined < 2e-5, "{rms_unrefined}");
        assert!(
            rms_refined <= rms_unrefined,
            "{rms_refined} vs {rms_unrefined}"
        );
    }

    /// S-9 stops once each boundary and level is within one noise standard
    /// error of where the Gauss–Newton step puts it: on noisy tracked
    /// coordinates (16 seeds), at least half of the fits stop so, each in
    /// fewer evaluations than the fit run to its relative tolerances
    /// alone, and every fit's boundaries and levels are within two
    /// standard errors of where that fit ends. Two, not one: the blend is
    /// far from linear in a boundary over its standard error (0.1–0.7 t_R
    /// here), and the Gauss–Newton estimate falls short (9 of the 16 stop
    /// early; seeds 14 and 15 with t_C12 1.15 and t_C45 1.79 standard
    /// errors away, every other boundary and level within 0.93). Made at
    /// the start too, the test would end seed 7 there, t_C23 5.5 standard
    /// errors away: lsq makes it from the second iterate on.
    #[test]
    fn s9_stops_once_its_boundaries_and_levels_are_within_their_noise() {
        use rand::SeedableRng;
        let t_r = 0.004;
        let mut stopped_early = 0;
        for seed in 0..16 {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let (t, clean) = recording(tracked);
            // 1 % of the span (1 − cos 30°).
            let sigma = 0.01 * (1.0 - TRACKED_HALF_RANGE_DEG.to_radians().cos());
            let v: Vec<f64> = clean
                .iter()
                .map(|x| x + sigma * ctcr_sim::noise::gaussian(&mut rng))
                .collect();
            let (starts, _) =
                segmentation_start(&t, &v, PHASES, [TRACKED_SPEED; 2]).expect("start");
            let binned = segment::Binned::new(&t, &v, t_r);
            let points = binned.points();
            let p0 = starts.choose(&points, t_r);
            let (_, stopped) = segment::fit(&points, t_r, &p0).expect("fit");
            let problem = segment::SegmentationProblem::new(points, t_r);
            let full = ctcr_lsq::TrustRegionReflective {
                precision: None,
                ..segment::solver()
            }
            .minimize(
                &problem,
                nalgebra::DVector::from_column_slice(&p0.to_vector()),
            )
            .expect("fit");
            if stopped.termination == ctcr_lsq::TerminationReason::Precision {
                stopped_early += 1;
                assert!(
                    stopped.nfev < full.nfev,
                    "{} vs {}",
                    stopped.nfev,
                    full.nfev
                );
            }
            for k in segment::T_C_INDICES.chain(segment::LEVEL_INDICES) {
                let se = noise_scaled_std_err(&full, k, 15);
                let off = (stopped.x[k] - full.x[k]).abs();
                assert!(
                    off < 2.0 * se,
                    "seed {seed}, {}: {off} vs {se}",
                    segment::PARAM_NAMES[k]
                );
            }
        }
        assert!(
            stopped_early >= 8,
            "the precision stop ended {stopped_early} of 16"
        );
    }

    /// From the bump on the peak, S-9 ends in a better fit of a peaked
    /// signal than from the edge bump, and in fewer evaluations.
    #[test]
    fn s9_from_the_peak_bump_fits_better_and_sooner() {
        let (t, v) = recording(|t| dipole(t, 0.25) + dipole(t, 0.75));
        let (starts, _) = segmentation_start(&t, &v, PHASES, SPEED).expect("start");
        let t_r = 0.004;
        let binned = segment::Binned::new(&t, &v, t_r);
        let fit = |p0| {
            let (seg, report) = segment::fit(&binned.points(), t_r, &p0).expect("fit");
            (seg.fit.residual_rms, report.nfev)
        };
        let (rms_peak, nfev_peak) = fit(starts.bump);
        let (rms_edges, nfev_edges) = fit(starts.edge_bump);
        assert!(rms_peak < rms_edges, "{rms_peak} vs {rms_edges}");
        assert!(nfev_peak < nfev_edges, "{nfev_peak} vs {nfev_edges}");
    }
}

#[cfg(test)]
mod join_tests {
    use super::join;

    /// Both closures run, their results in order, on one thread or two; a
    /// panic on the second thread reaches the caller.
    #[test]
    fn join_runs_both_closures_and_propagates_a_panic() {
        for parallel in [false, true] {
            let (a, b) = join(|| 1, || "two", parallel);
            assert_eq!((a, b), (1, "two"));
        }
        let caught = std::panic::catch_unwind(|| join(|| 1, || -> i32 { panic!("second") }, true));
        assert!(caught.is_err());
    }
}

#[cfg(test)]
mod em_fallback_tests {
    use super::*;
    use std::cell::Cell;
    use std::path::Path;

    thread_local! {
        /// Makes `em_both_passes` refuse its joint fit, as a fit that does
        /// not converge or ends on a pass's edge does.
        pub(super) static REFUSE_JOINT_FIT: Cell<bool> = const { Cell::new(false) };
    }

    /// EM fits each pass over its whole range only to start the joint fit
    /// of both; when that fit cannot be used, the result is the paper's
    /// per-pass processing: each pass refitted on the window symmetric about
    /// its extremum, exactly as `identify::fit_pass` does it (the second
    /// from the first's shape, as the pass stage starts it), and the home's
    /// standard error from the two fits.
    #[test]
    fn em_without_its_joint_fit_reports_the_symmetric_per_pass_fits() {
        // As recorded, and with the readout clipped below the rests (the
        // flanks next to them saturate: the pass stage removes samples and
        // says so, once, whichever way it runs).
        for clip in [None, Some([0.0, 28.0])] {
            check_fallback(clip);
        }
    }

    fn check_fallback(clip: Option<[f64; 2]>) {
        let mut cfg = ctcr_sim::RecordingConfig::for_sensor(SensorKind::Em, 5);
        cfg.clip = clip;
        let mut tip = ctcr_sim::CircleTip {
            radius_m: cfg.radius_mm * 1e-3,
            center_m: [0.0; 3],
        };
        let rec = ctcr_sim::simulate(&cfg, &mut tip).expect("simulation");
        let joint = io::read_joint_bytes(Path::new("joint.csv"), rec.joint_csv().as_bytes())
            .expect("joint csv")
            .series;
        let signal = io::read_signal_bytes(
            Path::new("signal.csv"),
            rec.signal_csv().as_bytes(),
            SensorKind::Em,
        )
        .expect("signal csv")
        .series;
        let settings = Settings::new(SensorKind::Em);
        let both = calibrate(&joint, &signal, &settings).expect("joint fit");
        REFUSE_JOINT_FIT.set(true);
        let per_pass = calibrate(&joint, &signal, &settings);
        REFUSE_JOINT_FIT.set(false);
        let per_pass = per_pass.expect("per-pass fits");
        let model = settings.model();
        let mut first_fit: Option<ctcr_lsq::Report> = None;
        for (k, (b, p)) in both.passes.iter().zip(&per_pass.passes).enumerate() {
            // The joint fit reports every trimmed sample of the pass.
            let alpha: Vec<f64> = b.alpha_deg.iter().map(|a| a.to_radians()).collect();
            let start = first_fit
                .as_ref()
                .and_then(|f| identify::shape_start(f, &alpha, &b.value));
            let (fit, used) =
                identify::fit_pass(model.as_ref(), &alpha, &b.value, start.as_deref())
                    .expect("pass fit");
            assert!(
                used.len() < alpha.len(),
                "pass {k}: a symmetric window, not all samples"
            );
            assert_eq!(p.fit.samples, used.len(), "pass {k}");
            // (The angles went through degrees and back, and where the pass
            // stage's first fit gives no start its second pass starts from
            // the grid: equal to ~1e-10° either way.)
            let symmetric = (p.alpha_extremum_deg - fit.x[0].to_degrees()).abs();
            assert!(symmetric < 1e-8, "pass {k}: {symmetric}° from fit_pass");
            let (all, _) = identify::fit_pass_whole(model.as_ref(), &alpha, &b.value).expect("fit");
            let from_whole = (p.alpha_extremum_deg - all.x[0].to_degrees()).abs();
            assert!(
                from_whole > 1e-6,
                "pass {k}: {from_whole}° from the fit over the whole pass"
            );
            first_fit.get_or_insert(fit);
        }
        let [l, r] = [&per_pass.passes[0], &per_pass.passes[1]];
        let expected = 0.5 * (l.std_err_deg.powi(2) + r.std_err_deg.powi(2)).sqrt();
        assert_eq!(per_pass.alpha_c_std_err_deg, expected);
        let truth = rec.truth.alpha_true_deg;
        assert!((per_pass.alpha_c_deg - truth).abs() < 4.0 * expected);
        // The pass stage's remarks of the first attempt were taken back.
        assert_eq!(per_pass.saturation, both.saturation, "{clip:?}");
        let removed = |c: &Calibration| -> Vec<String> {
            c.warnings
                .iter()
                .filter(|w| w.contains("removed"))
                .cloned()
                .collect()
        };
        assert_eq!(removed(&per_pass), removed(&both), "{clip:?}");
        assert_eq!(removed(&both).len(), both.saturation.len(), "{clip:?}");
        if clip.is_some() {
            assert_eq!(both.saturation.len(), 2, "both passes' clipped flanks");
        }
    }
}
