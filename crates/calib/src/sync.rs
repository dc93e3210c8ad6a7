//! S-8: the joint angle on the sensor's timestamps, and the motion phases.

use crate::{CalibError, TimeSeries};

/// Sensor samples with the joint angle interpolated at their timestamps.
#[derive(Debug, Clone, Default)]
pub struct Synced {
    /// Sensor timestamps (s) after the delay correction, input clock.
    pub time_s: Vec<f64>,
    /// Sensor values.
    pub value: Vec<f64>,
    /// Joint angle at each sensor timestamp (degrees).
    pub alpha_deg: Vec<f64>,
    /// Index of each kept sample in the input signal series.
    pub index: Vec<usize>,
}

/// Interpolates the joint stream onto the sensor timestamps shifted by
/// `signal_delay_s` (a sensor that reports late has a positive delay: its
/// sample stamped t was taken at t − delay). Sensor samples outside the
/// joint stream's time range are dropped.
pub fn synchronize(
    joint: &TimeSeries,
    signal: &TimeSeries,
    signal_delay_s: f64,
) -> Result<Synced, CalibError> {
    if !signal_delay_s.is_finite() {
        return Err(CalibError::Setting(format!(
            "the signal delay must be a finite number of seconds (got {signal_delay_s})"
        )));
    }
    for (what, s, need) in [
        ("joint stream", joint, 4usize),
        ("signal stream", signal, 8),
    ] {
        if s.len() < need {
            return Err(CalibError::TooFewSamples {
                what: what.into(),
                n: s.len(),
                need,
            });
        }
    }
    let (j0, j1) = (joint.time_s[0], joint.time_s[joint.len() - 1]);
    // Each column at most as long as the signal: one allocation each, not a
    // doubling chain of copies.
    let n = signal.len();
    let mut out = Synced {
        time_s: Vec::with_capacity(n),
        alpha_deg: Vec::with_capacity(n),
        value: Vec::with_capacity(n),
        index: Vec::with_capacity(n),
    };
    let mut hint = 0;
    for (i, (&t, &v)) in signal.time_s.iter().zip(&signal.value).enumerate() {
        let tc = t - signal_delay_s;
        if tc < j0 || tc > j1 {
            continue;
        }
        out.index.push(i);
        out.alpha_deg.push(joint.interpolate(tc, &mut hint));
        out.time_s.push(tc);
        out.value.push(v);
    }
    if out.time_s.len() < 8 {
        let (s0, s1) = (
            signal.time_s[0] - signal_delay_s,
            signal.time_s[signal.len() - 1] - signal_delay_s,
        );
        if out.time_s.is_empty() || s1 < j0 || s0 > j1 {
            return Err(CalibError::NoOverlap { s0, s1, j0, j1 });
        }
        return Err(CalibError::TooFewSamples {
            what: "the overlap of the signal and joint streams".into(),
            n: out.time_s.len(),
            need: 8,
        });
    }
    Ok(out)
}

/// Start and end of the two passes of the S-7 motion, from the joint stream.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct MotionPhases {
    /// Pass 1 starts moving (s).
    pub pass1_start_s: f64,
    /// Pass 1 reaches the far end (s).
    pub pass1_end_s: f64,
    /// Pass 2 leaves the far end (s).
    pub pass2_start_s: f64,
    /// Pass 2 arrives back (s).
    pub pass2_end_s: f64,
    /// Joint angle at rest before pass 1 (deg).
    pub alpha_start_deg: f64,
    /// Joint angle at the far end (deg).
    pub alpha_far_deg: f64,
    /// Joint angle at rest after pass 2 (deg).
    pub alpha_end_deg: f64,
}

/// Finds the two passes: the motion from the start angle to the angle
/// farthest from it, and the motion back.
pub fn motion_phases(joint: &TimeSeries) -> Result<MotionPhases, CalibError> {
    let (t, a) = (&joint.time_s, &joint.value);
    let n = a.len();
    let a_start = a[0];
    let (far_idx, _) = a
        .iter()
        .enumerate()
        .map(|(i, &v)| (i, (v - a_start).abs()))
        .fold((0, 0.0), |acc, x| if x.1 > acc.1 { x } else { acc });
    let a_far = a[far_idx];
    let span = (a_far - a_start).abs();
    if span < 1e-3 {
        return Err(CalibError::NoMotion { range_deg: span });
    }
    let a_end = a[n - 1];
    // The return must cover most of the sweep, or the second pass is missing.
    if (a_end - a_far).abs() < 0.5 * span {
        return Err(CalibError::OnePass);
    }
    let tol = 0.01 * span;
    let near = |i: usize, target: f64| (a[i] - target).abs() <= tol;
    let i1 = (0..n)
        .find(|&i| !near(i, a_start))
        .unwrap_or(0)
        .saturating_sub(1);
    let i2 = (i1..n).find(|&i| near(i, a_far)).unwrap_or(far_idx);
    let i3 = (i2..n).rev().find(|&i| near(i, a_far)).unwrap_or(i2);
    let i4 = (i3..n).find(|&i| near(i, a_end)).unwrap_or(n - 1);
    if !(i1 < i2 && i2 <= i3 && i3 < i4) {
        return Err(CalibError::OnePass);
    }
    Ok(MotionPhases {
        pass1_start_s: t[i1],
        pass1_end_s: t[i2],
        pass2_start_s: t[i3],
        pass2_end_s: t[i4],
        alpha_start_deg: a_start,
        alpha_far_deg: a_far,
        alpha_end_deg: a_end,
    })
}
