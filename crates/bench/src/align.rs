//! S-3 assistance (`ctcr align`): the tube at its S-6 pose, small sweeps
//! about the preliminary home, and after each what the operator needs to
//! place the sensor: the signal against α, where its extremum lies, how far
//! the signal stays from saturation, and its signal-to-noise ratio.

use std::sync::atomic::AtomicBool;

use ctcr_calib::sync::synchronize;
use ctcr_calib::TimeSeries;
use ctcr_devices::Move;
use ctcr_sensors::{SensorDefaults, SensorKind};
use ctcr_workflow::{
    check_stop, execute_move, Bench, JointLimits, MotionSettings, Plan, WorkflowError,
};
use serde::Serialize;

/// What one alignment sweep showed.
#[derive(Debug, Clone, Serialize)]
pub struct AlignReport {
    /// Joint angle at each sensor sample (deg).
    pub alpha_deg: Vec<f64>,
    /// The calibration value at each sample (inductive V, Hall |B| mT, EM y mm).
    pub value: Vec<f64>,
    /// Its unit.
    pub unit: &'static str,
    /// Where the signal departs most from its value at the sweep's ends (deg).
    pub extremum_alpha_deg: f64,
    /// Whether that lies well inside the sweep (not in its outer 15 %).
    pub extremum_inside: bool,
    /// Distance of the signal from the sensor's range limits (its unit);
    /// `None` for a tracker.
    pub saturation_margin: Option<f64>,
    /// Samples at a rail of the readout (a saturated sensor).
    pub flat_samples: usize,
    /// Signal span / noise σ (noise from the second differences).
    pub snr: f64,
    /// What to change, if anything.
    pub advice: Vec<Advice>,
}

/// One change an alignment sweep advises: what to change, and the text
/// the operator reads (it names no flag; the CLI adds the one that makes
/// the change). It reads as its text.
#[derive(Debug, Clone, PartialEq)]
pub struct Advice {
    /// The change.
    pub change: Change,
    text: String,
}

/// What an [`Advice`] asks the operator to change.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Change {
    /// Move the sensor along x: the extremum lies at the sweep's edge.
    MoveAlong,
    /// Move the sensor away from the target: the signal nears its range.
    MoveAway,
    /// Move the sensor closer: the signal spans too little of its noise.
    MoveCloser,
    /// Sweep wider: the tracked tip moves too little against the tracker's
    /// noise.
    SweepWider,
}

impl Advice {
    fn new(change: Change, text: String) -> Self {
        Self { change, text }
    }
}

impl std::ops::Deref for Advice {
    type Target = str;
    fn deref(&self) -> &str {
        &self.text
    }
}

impl std::fmt::Display for Advice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.text)
    }
}

/// The advice is written (as JSON) as its text.
impl Serialize for Advice {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.text)
    }
}

/// What the operator decides after a sweep.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AlignNext {
    /// Sweep again (the sensor was moved).
    Again,
    /// The placement is good.
    Accept,
    /// Stop without accepting.
    Quit,
}

/// The range limits of each sensor's readout (the reference bench's
/// devices): MCP3008 over 3.3 V, TLE493D ±160 mT per axis.
fn range(kind: SensorKind) -> Option<(f64, f64)> {
    SensorDefaults::for_kind(kind)
        .range
        .map(|[lo, hi]| (lo, hi))
}

/// Analyses one sweep's streams: `joint` (time, α of the tube) and the
/// sensor samples (time, values in `columns` order).
pub fn analyse(
    kind: SensorKind,
    joint: Vec<(f64, f64)>,
    signal: Vec<(f64, Vec<f64>)>,
) -> Result<AlignReport, WorkflowError> {
    let calib = |e| WorkflowError::Calibration { tube: 0, source: e };
    let limit = range(kind);
    let mut margin = limit.map(|_| f64::INFINITY);
    let value_of = |v: &[f64]| -> f64 {
        match kind {
            SensorKind::Inductive => v.first().copied().unwrap_or(f64::NAN),
            SensorKind::Hall => v.iter().map(|c| c * c).sum::<f64>().sqrt(),
            SensorKind::Em => v.get(1).copied().unwrap_or(f64::NAN),
        }
    };
    let mut rows = Vec::with_capacity(signal.len());
    for (t, v) in &signal {
        if let (Some((lo, hi)), Some(m)) = (limit, margin.as_mut()) {
            for c in v {
                *m = m.min(c - lo).min(hi - c);
            }
        }
        rows.push((*t, value_of(v)));
    }
    let (joint, _) = TimeSeries::repaired("joint", joint);
    let (sig, _) = TimeSeries::repaired("signal", rows);
    let s = synchronize(&joint, &sig, 0.0).map_err(calib)?;
    let (lo, hi) = s
        .alpha_deg
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), a| {
            (l.min(*a), h.max(*a))
        });
    // The signal at the sweep's two ends (its outer 5 %), which a sweep
    // there and back passes twice: the extremum departs most from them.
    let mean_near = |edge: f64| {
        let near: Vec<f64> = s
            .alpha_deg
            .iter()
            .zip(&s.value)
            .filter(|(a, _)| (*a - edge).abs() <= 0.05 * (hi - lo))
            .map(|(_, v)| *v)
            .collect();
        near.iter().sum::<f64>() / near.len().max(1) as f64
    };
    let ends = 0.5 * (mean_near(lo) + mean_near(hi));
    let (k, _) = s
        .value
        .iter()
        .enumerate()
        .map(|(k, v)| (k, (v - ends).abs()))
        .fold((0, f64::MIN), |a, b| if b.1 > a.1 { b } else { a });
    let extremum = s.alpha_deg[k];
    let inside = extremum > lo + 0.15 * (hi - lo) && extremum < hi - 0.15 * (hi - lo);
    // Samples at a rail of the readout (within 0.5 % of its range): an
    // ADC or a field component at its limit. Repeated codes elsewhere are
    // only quantisation.
    let flat = match limit {
        Some((l, h)) => signal
            .iter()
            .filter(|(_, v)| {
                v.iter()
                    .any(|c| c - l < 0.005 * (h - l) || h - c < 0.005 * (h - l))
            })
            .count(),
        None => 0,
    };
    // Noise from second differences: σ² = var(Δ²v)/6 for white noise.
    let mut d2: Vec<f64> = s
        .value
        .windows(3)
        .map(|w| (w[2] - 2.0 * w[1] + w[0]).abs())
        .collect();
    d2.sort_by(f64::total_cmp);
    let sigma = d2.get(d2.len() / 2).copied().unwrap_or(0.0) / 0.6745 / 6f64.sqrt();
    let span = s.value.iter().fold(f64::NEG_INFINITY, |a, b| a.max(*b))
        - s.value.iter().fold(f64::INFINITY, |a, b| a.min(*b));
    let snr = if sigma > 0.0 {
        span / sigma
    } else {
        f64::INFINITY
    };
    let mut advice = Vec::new();
    if !inside {
        advice.push(Advice::new(Change::MoveAlong, format!(
            "the extremum lies at {extremum:+.1}°, at the edge of the {lo:+.0}..{hi:+.0}° sweep: the home is not in front of the sensor; move the sensor along x (or check the preliminary home)"
        )));
    }
    if let (Some(m), Some((l, h))) = (margin, limit) {
        if m < 0.05 * (h - l) || flat > 0 {
            advice.push(Advice::new(Change::MoveAway, format!(
                "the signal comes within {m:.3} of the sensor's range ({flat} samples flat): move the sensor away from the target"
            )));
        }
    }
    if snr < 30.0 {
        advice.push(match kind {
            SensorKind::Em => Advice::new(
                Change::SweepWider,
                format!("the tip moves only {snr:.0}× the tracker's noise: sweep wider"),
            ),
            _ => Advice::new(
                Change::MoveCloser,
                format!(
                    "the signal spans only {snr:.0}× its noise: move the sensor closer to the target"
                ),
            ),
        });
    }
    Ok(AlignReport {
        alpha_deg: s.alpha_deg,
        value: s.value,
        unit: match kind {
            SensorKind::Inductive => "V",
            SensorKind::Hall => "mT",
            SensorKind::Em => "mm",
        },
        extremum_alpha_deg: extremum,
        extremum_inside: inside,
        saturation_margin: margin,
        flat_samples: flat,
        snr,
        advice,
    })
}

/// Which tube an alignment sweeps, how far, and within which limits.
#[derive(Debug, Clone, Copy)]
pub struct AlignSweep<'a> {
    /// The session's plan (S-5 retraction, S-6 poses, planned sweeps).
    pub plan: &'a Plan,
    /// The tube to sweep (1-based).
    pub tube: usize,
    /// Half the sweep about the preliminary home (deg), kept inside the
    /// planned sweep.
    pub half_range_deg: f64,
    /// The joint limits every move is checked against.
    pub limits: &'a JointLimits,
    /// Speeds, polling and the encoder stream's period.
    pub motion: &'a MotionSettings,
}

/// Brings tube `sweep.tube` to its S-6 pose (after the S-5 retraction) and
/// sweeps it ±`sweep.half_range_deg` about the preliminary home until
/// `next` accepts or quits; returns the last report and the decision.
pub fn align(
    bench: &mut Bench<'_>,
    sweep: &AlignSweep<'_>,
    stop: &AtomicBool,
    next: &mut dyn FnMut(&AlignReport) -> AlignNext,
) -> Result<(AlignReport, AlignNext), WorkflowError> {
    let AlignSweep {
        plan,
        tube,
        half_range_deg,
        limits,
        motion,
    } = *sweep;
    let tp = plan
        .tubes
        .iter()
        .find(|t| t.tube == tube)
        .ok_or(WorkflowError::NoSuchTube { tube })?;
    let half = half_range_deg
        .abs()
        .min(tp.alpha_end_deg)
        .min(-tp.alpha_start_deg);
    if !(half.is_finite() && half > 1.0) {
        return Err(WorkflowError::AlignSweepTooSmall { tube });
    }
    let n = plan.tubes.len();
    let mv = |alpha: Vec<f64>, beta: Option<&[f64]>, speed: f64| Move {
        alpha_deg: alpha.into_iter().map(Some).collect(),
        beta_mm: match beta {
            Some(b) => b.iter().map(|&x| Some(x)).collect(),
            None => vec![None; n],
        },
        rotation_speed_deg_s: speed,
        translation_speed_mm_s: motion.translation_speed_mm_s,
    };
    let nothing = &mut |_: &mut Bench<'_>| Ok(());
    let (poll, pos) = (motion.poll_s, motion.positioning_speed_deg_s);
    execute_move(
        bench,
        &mv(vec![0.0; n], Some(&plan.retract_beta_mm), pos),
        limits,
        poll,
        stop,
        nothing,
    )?;
    bench.operator.place_sensor(tube, tp)?;
    let mut alpha = vec![0.0; n];
    alpha[tube - 1] = -half;
    execute_move(
        bench,
        &mv(alpha.clone(), Some(&tp.beta_mm), pos),
        limits,
        poll,
        stop,
        nothing,
    )?;
    let kind = bench.sensor.kind();
    loop {
        let mut joint = Vec::new();
        let mut signal = Vec::new();
        bench.actuators.start_stream(motion.encoder_period_s)?;
        bench.sensor.start()?;
        let mut collect = |b: &mut Bench<'_>| -> Result<(), WorkflowError> {
            for s in b.actuators.drain_stream()? {
                joint.push((
                    s.time_s,
                    s.alpha_deg.get(tube - 1).copied().unwrap_or(f64::NAN),
                ));
            }
            for s in b.sensor.drain()? {
                signal.push((s.time_s, s.values));
            }
            Ok(())
        };
        let swept = (|| {
            for target in [half, -half] {
                alpha[tube - 1] = target;
                execute_move(
                    bench,
                    &mv(alpha.clone(), None, motion.rotation_speed_deg_s),
                    limits,
                    poll,
                    stop,
                    &mut collect,
                )?;
            }
            check_stop(bench, stop)
        })();
        let _ = bench.sensor.stop();
        let _ = bench.actuators.stop_stream();
        swept?;
        let report = analyse(kind, joint, signal)?;
        match next(&report) {
            AlignNext::Again => continue,
            decision => return Ok((report, decision)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn analysis_finds_the_extremum_the_margin_and_flat_runs() {
        // An inductive dip at +5° over a ±30° sweep, 4 ms samples.
        let joint: Vec<(f64, f64)> = (0..=3000)
            .map(|k| (k as f64 * 1e-3, -30.0 + 0.02 * k as f64))
            .collect();
        let signal: Vec<(f64, Vec<f64>)> = (0..750)
            .map(|k| {
                let t = k as f64 * 4e-3;
                let a: f64 = -30.0 + 20.0 * t;
                let noise = if k % 2 == 0 { 0.001 } else { -0.001 };
                (
                    t,
                    vec![1.0 + 0.5 * (1.0 - ((a - 5.0).to_radians()).cos()) * 10.0 + noise],
                )
            })
            .collect();
        let r = analyse(SensorKind::Inductive, joint.clone(), signal.clone()).unwrap();
        assert!(
            (r.extremum_alpha_deg - 5.0).abs() < 0.2,
            "{}",
            r.extremum_alpha_deg
        );
        assert!(r.extremum_inside);
        assert!((r.saturation_margin.unwrap() - 1.0).abs() < 0.01);
        assert_eq!(r.flat_samples, 0);
        assert!(r.advice.is_empty(), "{:?}", r.advice);
        // Clipped at the ADC's 0 V rail (saturation): said so.
        let clipped: Vec<(f64, Vec<f64>)> = signal
            .iter()
            .map(|(t, v)| (*t, vec![(v[0] - 1.1).max(0.0)]))
            .collect();
        let r = analyse(SensorKind::Inductive, joint.clone(), clipped).unwrap();
        assert!(r.flat_samples > 5);
        assert!(
            r.advice.iter().any(|a| a.contains("move the sensor away")),
            "{:?}",
            r.advice
        );
        // The dip at the sweep's end: not in front of the sensor.
        let edge: Vec<(f64, Vec<f64>)> = (0..750)
            .map(|k| {
                let t = k as f64 * 4e-3;
                let a: f64 = -30.0 + 20.0 * t;
                (
                    t,
                    vec![
                        1.0 + 0.2 * (a - 30.0).powi(2) / 900.0
                            + if k % 2 == 0 { 1e-3 } else { -1e-3 },
                    ],
                )
            })
            .collect();
        let r = analyse(SensorKind::Inductive, joint, edge).unwrap();
        assert!(!r.extremum_inside);
        assert!(
            r.advice.iter().any(|a| a.contains("edge")),
            "{:?}",
            r.advice
        );
    }
}
