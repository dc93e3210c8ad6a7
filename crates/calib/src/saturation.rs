//! S-9's saturation: samples a sensor could not report because its output
//! sat at a limit (an ADC at code 0 or full scale, a Hall axis at ±160 mT, an
//! amplifier rail), found as constant runs at the signal's extremes.
//!
//! A saturated sensor repeats one value exactly, run after run, where noise
//! would make it wander. The run lengths noise alone produces are learnt from
//! the rest phases of the same recording (a quantised signal with little
//! noise repeats values often), so only runs far longer than that count.

use serde::Serialize;

/// Where in a pass saturated samples lie.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Place {
    /// On a flank, toward the rest level: removed before the fit.
    Flank,
    /// At the extremum: the pass is refused (its extremum is unknown).
    Extremum,
}

/// Saturated samples of one pass and what was done with them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Saturation {
    /// Pass number (1 or 2, in time).
    pub pass: usize,
    /// Flank or extremum.
    pub place: Place,
    /// Number of saturated samples in the pass's window.
    pub samples: usize,
    /// The value the sensor sat at, in the sensor's unit (median of the
    /// saturated samples).
    pub level: f64,
}

/// Probability bound for a run of identical values to be noise: runs whose
/// probability under the recording's own statistics is below this count as
/// saturation. (A false run at an extremum is caught by the refit that
/// decides whether the extremum is clipped.)
const FALSE_RUN_PROBABILITY: f64 = 1e-2;

/// Shortest run ever treated as saturation, whatever the statistics say.
pub const MIN_RUN: usize = 5;

/// The shortest run of identical values that noise alone makes improbable:
/// with a probability `p_equal` that two consecutive samples of a resting
/// signal are identical, a run of L has probability ≈ n·p^(L−1) somewhere in
/// `n` samples. Returns `usize::MAX` when identical values are the rule
/// (p ≥ 1: no noise at all), so nothing is marked by repetition alone.
pub fn min_run(p_equal: f64, n: usize) -> usize {
    if p_equal.is_nan() || p_equal <= 0.0 {
        return MIN_RUN;
    }
    if p_equal >= 1.0 {
        return usize::MAX;
    }
    let l = (FALSE_RUN_PROBABILITY / n.max(1) as f64).ln() / p_equal.ln() + 1.0;
    if l.is_finite() && l < 1e9 {
        (l.ceil() as usize).max(MIN_RUN)
    } else {
        usize::MAX
    }
}

/// Fraction of identical consecutive pairs among `pairs` (indices into `v`),
/// ignoring pairs that touch a sample at the signal's minimum `lo` or
/// maximum `hi` (where saturation would sit). `None` with fewer than 10
/// usable pairs.
pub fn equal_pair_rate(
    v: &[f64],
    pairs: impl Iterator<Item = usize>,
    lo: f64,
    hi: f64,
) -> Option<f64> {
    let (mut eq, mut all) = (0usize, 0usize);
    for i in pairs {
        let (a, b) = (v[i], v[i + 1]);
        if a == lo || a == hi || b == lo || b == hi {
            continue;
        }
        all += 1;
        eq += usize::from(a == b);
    }
    (all >= 10).then(|| eq as f64 / all as f64)
}

/// Marks samples of `v` (time order) that belong to a run of at least
/// `min_run` identical values at the signal's minimum or maximum, or that
/// `flagged` marks (the reader saw a raw column at its limit). `flagged` may
/// be empty.
pub fn mark(v: &[f64], flagged: &[bool], min_run: usize) -> Vec<bool> {
    let n = v.len();
    let mut out: Vec<bool> = (0..n)
        .map(|i| flagged.get(i).copied().unwrap_or(false))
        .collect();
    if n == 0 || min_run == usize::MAX {
        return out;
    }
    let (lo, hi) = crate::identify::min_max(v);
    let mut start = 0;
    for i in 1..=n {
        if i == n || v[i] != v[start] {
            let at_limit = v[start] == lo || v[start] == hi;
            if at_limit && i - start >= min_run {
                out[start..i].iter_mut().for_each(|m| *m = true);
            }
            start = i;
        }
    }
    out
}

/// Marks samples of each raw column that sit in a run of at least
/// `min_run` identical values at that column's own minimum or maximum: a
/// vector sensor whose one axis saturates (the magnitude computed from it
/// is then not constant, but wrong). `columns[c][i]` is column c, sample i.
pub fn mark_columns(columns: &[Vec<f64>], min_run: usize) -> Vec<bool> {
    let n = columns.first().map_or(0, Vec::len);
    let mut out = vec![false; n];
    for c in columns {
        for (o, m) in out.iter_mut().zip(mark(c, &[], min_run)) {
            *o |= m;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_at_the_extremes_are_marked_and_runs_inside_the_range_are_not() {
        // A run of 6 at the maximum 3.0, a run of 6 inside the range at 2.0.
        let v = [
            1.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 1.5, 3.0, 3.0, 3.0, 3.0, 3.0, 3.0, 1.2, 0.5,
        ];
        let m = mark(&v, &[], 5);
        for (i, &x) in v.iter().enumerate() {
            assert_eq!(m[i], x == 3.0, "sample {i}");
        }
        // The same run is too short when noise allows runs of 7.
        assert!(mark(&v, &[], 7).iter().all(|m| !m));
    }

    #[test]
    fn the_shortest_suspicious_run_grows_with_the_rate_of_identical_pairs() {
        // p = 0.5 over 1000 samples: 0.5^(L−1) < 1e-5 ⇒ L − 1 ≥ 16.6.
        assert_eq!(min_run(0.5, 1000), 18);
        assert_eq!(min_run(0.0, 1000), MIN_RUN);
        assert_eq!(min_run(1.0, 1000), usize::MAX);
        assert!(min_run(0.9, 1000) > min_run(0.5, 1000));
    }

    #[test]
    fn a_saturated_axis_marks_the_samples_of_the_magnitude() {
        let bx = vec![0.1, 0.2, 0.3, 0.2, 0.1, 0.0, -0.1];
        let by = vec![150.0, 160.0, 160.0, 160.0, 160.0, 160.0, 150.0];
        assert_eq!(
            mark_columns(&[bx, by], 5),
            vec![false, true, true, true, true, true, false]
        );
    }

    #[test]
    fn pairs_at_the_extremes_do_not_count_toward_the_noise_statistics() {
        let v = [
            0.0, 1.0, 1.0, 2.0, 1.0, 1.0, 5.0, 5.0, 1.0, 2.0, 2.0, 1.0, 1.0, 2.0, 2.0,
        ];
        // 14 pairs, 4 touch 0.0 or 5.0; of the other 10, 5 are identical.
        let r = equal_pair_rate(&v, 0..v.len() - 1, 0.0, 5.0).unwrap();
        assert!((r - 0.5).abs() < 1e-12, "{r}");
    }
}
