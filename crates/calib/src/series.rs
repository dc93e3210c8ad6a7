//! Time series: sorted, finite, strictly increasing timestamps.

use serde::Serialize;

/// A scalar time series on one clock (seconds).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct TimeSeries {
    /// Sample times (s), strictly increasing.
    pub time_s: Vec<f64>,
    /// Values, one per time.
    pub value: Vec<f64>,
}

impl TimeSeries {
    /// Builds a series, repairing what can be repaired: rows are sorted by
    /// time, and samples that repeat an earlier timestamp are dropped (the
    /// first is kept). Each repair is described in the returned warnings.
    pub fn repaired(name: &str, rows: Vec<(f64, f64)>) -> (Self, Vec<String>) {
        let (time_s, value) = rows.into_iter().unzip();
        let (s, _, w) = Self::repair(name, time_s, value);
        (s, w)
    }

    /// [`TimeSeries::repaired`] that also returns, for each sample kept, its
    /// index in `rows` (so other per-row data can follow the repair).
    pub fn repaired_indexed(name: &str, rows: Vec<(f64, f64)>) -> (Self, Vec<usize>, Vec<String>) {
        let n = rows.len();
        let (time_s, value) = rows.into_iter().unzip();
        let (series, kept, warnings) = Self::repair(name, time_s, value);
        (series, kept.unwrap_or_else(|| (0..n).collect()), warnings)
    }

    /// [`TimeSeries::repaired_indexed`] of the times and values as two
    /// columns, with `None` for the indices of a series that needed no
    /// repair (every sample kept in its place): a recorder writes its rows
    /// in time order, and the index list would be as large as the series.
    pub(crate) fn repair(
        name: &str,
        time_s: Vec<f64>,
        value: Vec<f64>,
    ) -> (Self, Option<Vec<usize>>, Vec<String>) {
        debug_assert_eq!(time_s.len(), value.len(), "one value per time");
        if time_s.windows(2).all(|w| w[1] > w[0]) {
            // Already strictly increasing (as a recorder writes): nothing to
            // repair, and no indexed copy of the rows to make.
            return (Self { time_s, value }, None, Vec::new());
        }
        let mut warnings = Vec::new();
        let mut rows: Vec<(usize, (f64, f64))> =
            time_s.into_iter().zip(value).enumerate().collect();
        if rows.windows(2).any(|w| w[1].1 .0 < w[0].1 .0) {
            warnings.push(format!("{name}: rows were not in time order; sorted them"));
            // Stable: of rows with one timestamp, the first in the file stays first.
            rows.sort_by(|a, b| a.1 .0.total_cmp(&b.1 .0));
        }
        let before = rows.len();
        rows.dedup_by(|b, a| b.1 .0 == a.1 .0);
        if rows.len() < before {
            warnings.push(format!(
                "{name}: dropped {} samples with a duplicate timestamp",
                before - rows.len()
            ));
        }
        let kept = rows.iter().map(|r| r.0).collect();
        let (time_s, value) = rows.into_iter().map(|r| r.1).unzip();
        (Self { time_s, value }, Some(kept), warnings)
    }

    /// [`TimeSeries::repaired_indexed`] of samples read from any source,
    /// after the check every reader applies: a NaN or infinite time or value
    /// is refused, `Err` holding the index of the first such row.
    pub fn checked(
        name: &str,
        rows: Vec<(f64, f64)>,
    ) -> Result<(Self, Vec<usize>, Vec<String>), usize> {
        match rows
            .iter()
            .position(|(t, v)| !t.is_finite() || !v.is_finite())
        {
            Some(i) => Err(i),
            None => Ok(Self::repaired_indexed(name, rows)),
        }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.time_s.len()
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.time_s.is_empty()
    }

    /// Linear interpolation at `t` (clamped to the end values outside).
    /// `hint` is the index to start searching from; the index used is returned
    /// in it, so monotone queries cost O(1) each.
    pub fn interpolate(&self, t: f64, hint: &mut usize) -> f64 {
        let n = self.len();
        if t <= self.time_s[0] {
            return self.value[0];
        }
        if t >= self.time_s[n - 1] {
            return self.value[n - 1];
        }
        let mut i = (*hint).min(n - 2);
        if self.time_s[i] > t {
            i = self.time_s.partition_point(|&x| x <= t).saturating_sub(1);
        }
        while self.time_s[i + 1] < t {
            i += 1;
        }
        *hint = i;
        let (t0, t1) = (self.time_s[i], self.time_s[i + 1]);
        let w = (t - t0) / (t1 - t0);
        self.value[i] + w * (self.value[i + 1] - self.value[i])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repair_sorts_and_drops_duplicates_with_warnings() {
        let (s, w) = TimeSeries::repaired(
            "x",
            vec![(2.0, 20.0), (1.0, 10.0), (2.0, 99.0), (3.0, 30.0)],
        );
        assert_eq!(s.time_s, vec![1.0, 2.0, 3.0]);
        assert_eq!(s.value, vec![10.0, 20.0, 30.0]);
        assert_eq!(w.len(), 2);
    }

    /// A strictly increasing recording passes unchanged, every row kept in
    /// order, without a warning; one repeated timestamp anywhere still takes
    /// the repair.
    #[test]
    fn an_increasing_series_passes_unrepaired() {
        let rows: Vec<(f64, f64)> = (0..20)
            .map(|k| (f64::from(k) * 0.5, f64::from(k)))
            .collect();
        let (s, kept, w) = TimeSeries::repaired_indexed("x", rows.clone());
        assert_eq!(kept, (0..20).collect::<Vec<_>>());
        assert!(w.is_empty());
        assert_eq!(s.time_s, rows.iter().map(|r| r.0).collect::<Vec<_>>());
        assert_eq!(s.value, rows.iter().map(|r| r.1).collect::<Vec<_>>());
        let mut repeated = rows;
        repeated[7].0 = repeated[6].0;
        let (s, kept, w) = TimeSeries::repaired_indexed("x", repeated);
        assert_eq!(s.len(), 19);
        assert!(!kept.contains(&7));
        assert_eq!(w.len(), 1, "{w:?}");
    }

    #[test]
    fn interpolation_is_linear_and_clamped() {
        let s = TimeSeries {
            time_s: vec![0.0, 1.0, 3.0],
            value: vec![0.0, 10.0, 30.0],
        };
        let mut h = 0;
        assert_eq!(s.interpolate(-1.0, &mut h), 0.0);
        assert_eq!(s.interpolate(0.5, &mut h), 5.0);
        assert_eq!(s.interpolate(2.0, &mut h), 20.0);
        assert_eq!(s.interpolate(0.25, &mut h), 2.5);
        assert_eq!(s.interpolate(9.0, &mut h), 30.0);
    }
}
