//! One clock for every stream.
//!
//! Devices that count their own samples (the Galil servo sample number, the
//! Aurora frame number, a microcontroller's `t_us`) tick regularly, but their
//! replies reach the host after a variable transport delay. Stamping a sample
//! with its arrival time puts that jitter into the S-8 synchronisation;
//! stamping it with a linear fit of host arrival time against device time
//! keeps the device's regular spacing and only inherits the smallest
//! transport delay.
//!
//! [`ClockSync`] is that fit: host_s ≈ offset + rate · device_s, fitted to
//! the lower envelope of every (device, arrival) pair since the stream
//! started. Delays are one-sided (a loaded host or a burst of buffered
//! replies makes arrivals late, never early), so the line lies below every
//! pair: it is the edge of their lower convex hull that supports them at
//! their mean device time, the linear-programming estimator of Moon,
//! Skelly and Towsley (1999). The rate absorbs the drift of the device's
//! crystal. Because every pair since the start counts, a stretch of
//! sustained delay (the host busy for seconds) moves no stamp; a fit over a
//! sliding window would follow it up and shift one stream against the
//! other between a sweep's forward and backward pass, which is a shift of
//! the home. A stream lasts one recording (minutes), over which a crystal's
//! drift is linear. [`CounterUnwrap`] turns a wrapping counter (the Galil
//! sample number is a `u16`) into a monotonic one first.

/// Largest plausible rate error of a device clock: a slope further from 1
/// than this is no crystal drift but a burst of delays over a short span,
/// and the host's rate is taken instead.
const MAX_RATE_ERROR: f64 = 0.01;

/// Fit of host arrival time against device time over a whole stream.
///
/// ```
/// use ctcr_devices::ClockSync;
/// let mut sync = ClockSync::new();
/// // A device ticking every 1 ms whose replies arrive 1.5 or 2.5 ms later.
/// let mut last = 0.0;
/// for k in 0..200 {
///     let device_s = k as f64 * 1e-3;
///     let jitter = if k % 2 == 0 { 0.0005 } else { -0.0005 };
///     last = sync.map(device_s, 1000.0 + device_s + 0.002 + jitter);
/// }
/// // The jitter is gone: the last stamp is the smallest delay after the tick.
/// assert!((last - (1000.0 + 0.199 + 0.0015)).abs() < 1e-6);
/// ```
#[derive(Debug, Clone, Default)]
pub struct ClockSync {
    /// Lower convex hull of the pairs (device time, arrival time), both
    /// relative to the first pair so the arithmetic keeps its precision
    /// with Unix-epoch host times; device time strictly increasing.
    hull: Vec<(f64, f64)>,
    /// Pairs seen and the sum of their relative device times (the
    /// estimator supports the line at their mean).
    count: usize,
    sum_x: f64,
    origin: Option<(f64, f64)>,
    /// The last stamp handed out (device time, host time, both relative).
    last: Option<(f64, f64)>,
}

impl ClockSync {
    /// An empty fit.
    pub fn new() -> Self {
        Self::default()
    }

    /// Forgets every pair (a new stream, or the device restarted its counter).
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// Number of pairs fitted.
    pub fn len(&self) -> usize {
        self.count
    }

    /// Whether no pair has been seen.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Adds a sample taken at `device_s` on the device's clock that arrived
    /// at `arrival_s` on the host clock, and returns its host time on the fit.
    pub fn map(&mut self, device_s: f64, arrival_s: f64) -> f64 {
        let (d0, a0) = *self.origin.get_or_insert((device_s, arrival_s));
        let (x, y) = (device_s - d0, arrival_s - a0);
        self.add_to_hull(x, y);
        self.count += 1;
        self.sum_x += x;
        let (rate, offset) = self.line();
        let mut stamp = offset + rate * x;
        // A soonest arrival lowers the envelope and with it every later
        // stamp; stamps handed out stay in device order, closing up to the
        // lowered line at half their device spacing.
        if let Some((lx, ls)) = self.last {
            if x > lx {
                stamp = stamp.max(ls + 0.5 * rate * (x - lx));
            }
        }
        if self.last.is_none_or(|(lx, _)| x > lx) {
            self.last = Some((x, stamp));
        }
        a0 + stamp
    }

    /// Host time of `device_s` on the current fit, without adding a pair;
    /// `None` before the first pair.
    pub fn host_time(&self, device_s: f64) -> Option<f64> {
        let (d0, a0) = self.origin?;
        let (rate, offset) = self.line();
        Some(a0 + offset + rate * (device_s - d0))
    }

    /// The fitted rate (host seconds per device second); 1 until the pairs
    /// span enough time to tell a rate from a burst of delays.
    pub fn rate(&self) -> f64 {
        self.line().0
    }

    /// Adds a pair to the lower hull (Andrew's monotone chain: device times
    /// arrive in order). A pair at or before the newest device time is a
    /// repeated or stale sample: it only counts if it arrived sooner than
    /// the hull's pair at the same device time.
    fn add_to_hull(&mut self, x: f64, y: f64) {
        if let Some(&(lx, ly)) = self.hull.last() {
            if x < lx {
                return;
            }
            if x == lx {
                if y >= ly {
                    return;
                }
                self.hull.pop();
            }
        }
        while let [.., a, b] = self.hull[..] {
            // Drop b unless it lies strictly below the chord from a to p.
            let cross = (b.0 - a.0) * (y - a.1) - (b.1 - a.1) * (x - a.0);
            if cross <= 0.0 {
                self.hull.pop();
            } else {
                break;
            }
        }
        self.hull.push((x, y));
    }

    /// (rate, offset) of the fit, relative to the origin: the hull edge
    /// under the pairs' mean device time, which minimises the summed gap
    /// between the line and the pairs among the lines below every pair.
    /// With one hull point, or a slope no crystal has, the host's rate
    /// through the soonest pair.
    fn line(&self) -> (f64, f64) {
        if self.hull.is_empty() {
            return (1.0, 0.0);
        }
        let mean_x = self.sum_x / self.count as f64;
        // First vertex right of the mean (at least the second vertex).
        let right = self
            .hull
            .partition_point(|&(x, _)| x <= mean_x)
            .clamp(1, self.hull.len().max(1));
        if right < self.hull.len() {
            let (a, b) = (self.hull[right - 1], self.hull[right]);
            let rate = (b.1 - a.1) / (b.0 - a.0);
            if (rate - 1.0).abs() <= MAX_RATE_ERROR {
                return (rate, a.1 - rate * a.0);
            }
        }
        let offset = self
            .hull
            .iter()
            .map(|&(x, y)| y - x)
            .fold(f64::INFINITY, f64::min);
        (1.0, offset)
    }
}

/// Unwraps a counter that wraps at `modulus` (e.g. 65,536 for a `u16`) into
/// a monotonic count, assuming fewer than `modulus / 2` ticks between reads.
///
/// ```
/// use ctcr_devices::CounterUnwrap;
/// let mut u = CounterUnwrap::new(65_536);
/// assert_eq!(u.unwrap(65_530), 65_530);
/// assert_eq!(u.unwrap(4), 65_540);
/// ```
#[derive(Debug, Clone, Copy)]
pub struct CounterUnwrap {
    modulus: u64,
    last: Option<u64>,
    total: u64,
}

impl CounterUnwrap {
    /// A counter wrapping at `modulus`.
    pub fn new(modulus: u64) -> Self {
        Self {
            modulus: modulus.max(2),
            last: None,
            total: 0,
        }
    }

    /// The monotonic count for a raw reading; a reading that goes backwards
    /// by less than half the modulus (a repeated or stale frame) keeps the
    /// count where it was.
    pub fn unwrap(&mut self, raw: u64) -> u64 {
        let raw = raw % self.modulus;
        match self.last {
            None => {
                self.total = raw;
            }
            Some(last) => {
                let forward = (raw + self.modulus - last) % self.modulus;
                if forward < self.modulus / 2 {
                    self.total += forward;
                } else {
                    // Backwards: stale; report the older count unchanged.
                    return self.total - (self.modulus - forward).min(self.total);
                }
            }
        }
        self.last = Some(raw);
        self.total
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The next of a reproducible sequence uniform in [0, 1) (a 64-bit LCG's
    /// top 53 bits), advancing `state`.
    fn uniform(state: &mut u64) -> f64 {
        *state = state.wrapping_mul(6364136223846793005).wrapping_add(1);
        (*state >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Maps `n` device times `period_s` apart through `sync`, the k-th
    /// arriving at `arrival(k, device_s, u)` with `u` the next [`uniform`]
    /// from `seed`, and returns the worst |stamp − `ideal(device_s)`| of
    /// the samples after the first `settle`.
    fn worst_stamp_error(
        sync: &mut ClockSync,
        (n, period_s, settle): (usize, f64, usize),
        seed: u64,
        arrival: impl Fn(usize, f64, f64) -> f64,
        ideal: impl Fn(f64) -> f64,
    ) -> f64 {
        let mut worst: f64 = 0.0;
        let mut state = seed;
        for k in 0..n {
            let u = uniform(&mut state);
            let device_s = k as f64 * period_s;
            let stamp = sync.map(device_s, arrival(k, device_s, u));
            if k > settle {
                worst = worst.max((stamp - ideal(device_s)).abs());
            }
        }
        worst
    }

    #[test]
    fn fit_follows_a_drifting_device_clock_and_removes_transport_jitter() {
        // Device crystal 100 ppm off (either way), delays uniform in 1..5 ms,
        // and every 50th reply 40 ms late (a loaded host); 25 Hz for 160 s.
        for drift in [1e-4, -1e-4] {
            let mut sync = ClockSync::new();
            let true_host = |device_s: f64| 1.7e9 + device_s * (1.0 + drift);
            let worst = worst_stamp_error(
                &mut sync,
                (4000, 0.04, 1000),
                12345,
                |k, device_s, u| {
                    let spike = if k % 50 == 0 { 0.040 } else { 0.0 };
                    true_host(device_s) + 0.001 + 0.004 * u + spike
                },
                |device_s| true_host(device_s) + 0.001,
            );
            // The lower envelope of 250 uniform delays per quarter-window
            // lies within a few of the 16 µs gaps between them of the 1 ms
            // minimum; the rate fitted between the quarters (≥ 20 s apart)
            // is within ~2e-6, tens of µs over the 40 s window. Without the
            // rate the drift alone would be 4 ms; raw arrivals scatter over
            // 4 ms, spikes 40 ms.
            assert!(worst < 1e-4, "drift {drift}: worst stamp error {worst}");
            assert!(
                (sync.rate() - (1.0 + drift)).abs() < 3e-6,
                "{}",
                sync.rate()
            );
        }
    }

    #[test]
    fn a_short_stream_fits_its_rate_without_the_jitter() {
        // 12 s of 4 ms samples from a crystal 20 ppm slow, delays uniform in
        // 1..5 ms.
        let mut sync = ClockSync::new();
        let true_host = |device_s: f64| 1.7e9 + device_s * (1.0 - 2e-5);
        let worst = worst_stamp_error(
            &mut sync,
            (3000, 0.004, 500),
            7,
            |_, device_s, u| true_host(device_s) + 0.001 + 0.004 * u,
            |device_s| true_host(device_s) + 0.001,
        );
        // Raw arrivals scatter over 4 ms; the hull's pairs sit within a few
        // of the ~1.3 µs gaps between 3000 uniform delays of the minimum.
        assert!(worst < 5e-5, "worst stamp error {worst}");
        assert!((sync.rate() - (1.0 - 2e-5)).abs() < 5e-6, "{}", sync.rate());
    }

    #[test]
    fn seconds_of_sustained_delay_move_no_stamp() {
        // A loaded host: for 3 s in the middle of a 10 s stream every reply
        // is 2 ms later than before. The stamps of both a stream that sees
        // the load and one that does not stay on the device's clock, so the
        // two streams keep their relative timing (a shift between them
        // between a sweep's two passes would shift the home).
        let mut sync = ClockSync::new();
        let worst = worst_stamp_error(
            &mut sync,
            (2500, 0.004, 250),
            99,
            |_, device_s, u| {
                let loaded = (4.0..7.0).contains(&device_s);
                let delay = 0.0005 + 0.0003 * u + if loaded { 0.002 } else { 0.0 };
                1.7e9 + device_s + delay
            },
            |device_s| 1.7e9 + device_s + 0.0005,
        );
        assert!(worst < 2e-5, "worst stamp error {worst}");
    }

    #[test]
    fn a_burst_of_buffered_replies_keeps_its_stamps_in_device_order() {
        let mut sync = ClockSync::new();
        // Three samples 1 ms apart that arrive in one read, then live ones.
        let stamps: Vec<f64> = [
            (0.000, 10.0),
            (0.001, 10.0),
            (0.002, 10.0),
            (0.003, 10.0005),
        ]
        .iter()
        .chain(&[(0.004, 10.0015), (0.005, 10.0025)])
        .map(|&(d, a)| sync.map(d, a))
        .collect();
        assert!(stamps.windows(2).all(|w| w[1] > w[0]), "{stamps:?}");
        // Once live, the stamps follow the soonest arrivals again.
        assert!((stamps[5] - 10.0025).abs() < 1e-3, "{stamps:?}");
    }

    #[test]
    fn a_single_pair_maps_to_its_arrival() {
        let mut sync = ClockSync::new();
        assert_eq!(sync.host_time(3.0), None);
        assert_eq!(sync.map(3.0, 100.0), 100.0);
        assert_eq!(sync.host_time(4.0), Some(101.0));
    }

    #[test]
    fn counter_unwraps_across_several_wraps_and_ignores_stale_frames() {
        let mut u = CounterUnwrap::new(65_536);
        let mut expected = 60_000u64;
        assert_eq!(u.unwrap(60_000), expected);
        for _ in 0..300 {
            expected += 1000;
            assert_eq!(u.unwrap(expected % 65_536), expected);
        }
        // A repeated older frame does not move the count forward.
        assert_eq!(u.unwrap((expected - 3) % 65_536), expected - 3);
        assert_eq!(u.unwrap((expected + 1) % 65_536), expected + 1);
    }
}
