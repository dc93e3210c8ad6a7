//! One clock for every stream.
//!
//! Devices that count their own samples (the Galil servo sample number, the
//! Aurora frame number, a microcontroller's `t_us`) tick regularly, but their
//! replies reach the host after a variable transport delay. Stamping a sample
//! with its arrival time puts that jitter into the S-8 synchronisation;
//! stamping it with a running linear fit of host arrival time against device
//! time keeps the device's regular spacing and only inherits the smallest
//! transport delay.
//!
//! [`ClockSync`] is that fit: host_s ≈ offset + rate · device_s over a window
//! of recent (device, arrival) pairs, fitted to their lower envelope: the
//! rate absorbs the drift of the device's crystal, and both rate and offset
//! come from the soonest arrivals, because delays are one-sided: a loaded
//! host or a burst of buffered replies makes arrivals late, never early. [`CounterUnwrap`] turns a wrapping counter (the Galil
//! sample number is a `u16`) into a monotonic one first.

use std::collections::VecDeque;

/// Fewest pairs per quarter of the window before a rate is fitted.
const MIN_PAIRS_PER_QUARTER: usize = 16;

/// Shortest span of device time over which a rate is fitted (s): below it
/// the device clock is taken to run at the host's rate, and the window's
/// sliding envelope follows any drift.
const MIN_RATE_SPAN_S: f64 = 30.0;

/// Running fit of host arrival time against device time.
///
/// ```
/// use ctcr_devices::ClockSync;
/// let mut sync = ClockSync::new(256);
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
#[derive(Debug, Clone)]
pub struct ClockSync {
    window: usize,
    /// (device time, arrival time), both relative to the first pair, so the
    /// sums keep their precision with Unix-epoch host times.
    pairs: VecDeque<(f64, f64)>,
    origin: Option<(f64, f64)>,
    /// The last stamp handed out (device time, host time, both relative).
    last: Option<(f64, f64)>,
}

impl ClockSync {
    /// A fit over the last `window` pairs (at least 2).
    pub fn new(window: usize) -> Self {
        Self {
            window: window.max(2),
            pairs: VecDeque::new(),
            origin: None,
            last: None,
        }
    }

    /// Forgets every pair (a new stream, or the device restarted its counter).
    pub fn reset(&mut self) {
        self.pairs.clear();
        self.origin = None;
        self.last = None;
    }

    /// Number of pairs in the window.
    pub fn len(&self) -> usize {
        self.pairs.len()
    }

    /// Whether no pair has been seen.
    pub fn is_empty(&self) -> bool {
        self.pairs.is_empty()
    }

    /// Adds a sample taken at `device_s` on the device's clock that arrived
    /// at `arrival_s` on the host clock, and returns its host time on the fit.
    pub fn map(&mut self, device_s: f64, arrival_s: f64) -> f64 {
        let (d0, a0) = *self.origin.get_or_insert((device_s, arrival_s));
        let (x, y) = (device_s - d0, arrival_s - a0);
        self.pairs.push_back((x, y));
        if self.pairs.len() > self.window {
            self.pairs.pop_front();
        }
        let mut stamp = self.predict_relative(x);
        // A soonest arrival lowers the envelope and with it every later
        // stamp; stamps handed out stay in device order, closing up to the
        // lowered line at half their device spacing.
        if let Some((lx, ls)) = self.last {
            if x > lx {
                stamp = stamp.max(ls + 0.5 * self.envelope_rate() * (x - lx));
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
        Some(a0 + self.predict_relative(device_s - d0))
    }

    /// The fitted rate (host seconds per device second); 1 until the
    /// window spans time.
    pub fn rate(&self) -> f64 {
        self.envelope_rate()
    }

    /// The rate: the slope between the soonest-arriving pair of the oldest
    /// quarter of the window and that of the newest quarter (the lower envelope,
    /// which late arrivals do not move); 1 until the window spans time,
    /// and 1 when the slope says the device clock is off by more than 1 %,
    /// which is no crystal drift but a burst of delays.
    fn envelope_rate(&self) -> f64 {
        let n = self.pairs.len();
        let span = match (self.pairs.front(), self.pairs.back()) {
            (Some(a), Some(b)) => b.0 - a.0,
            _ => 0.0,
        };
        // The soonest arrival of a quarter still sits up to a fraction of
        // the delay jitter above the true minimum: over a short span that
        // scatter makes a worse rate than a crystal's drift (≤ 1e-4) does.
        if n < 4 * MIN_PAIRS_PER_QUARTER || span < MIN_RATE_SPAN_S {
            return 1.0;
        }
        // The soonest arrival of each quarter relative to a trial rate;
        // the quarters' soonest pairs give the next rate (twice: the first
        // pick, at rate 1, leans toward one end of a drifting quarter).
        let slope = |rate: f64| {
            let soonest = |range: std::ops::Range<usize>| {
                range
                    .map(|k| self.pairs[k])
                    .min_by(|a, b| (a.1 - rate * a.0).total_cmp(&(b.1 - rate * b.0)))
            };
            // The oldest and the newest quarter: at least half the window apart.
            let (p, q) = (soonest(0..n / 4)?, soonest(n - n / 4..n)?);
            let dx = q.0 - p.0;
            (dx.abs() > 1e-6).then(|| (q.1 - p.1) / dx)
        };
        let rate = slope(1.0).and_then(slope).unwrap_or(1.0);
        if (0.99..=1.01).contains(&rate) {
            rate
        } else {
            1.0
        }
    }

    /// The rate with the offset at the lower envelope of the window:
    /// transport delays are one-sided (a reply is never early, it is late
    /// by a scheduling hiccup or a burst), so the pairs that arrived soonest
    /// locate the clock, and late arrivals move no stamp.
    fn predict_relative(&self, x: f64) -> f64 {
        let rate = self.envelope_rate();
        let offset = self
            .pairs
            .iter()
            .map(|&(px, py)| py - rate * px)
            .fold(f64::INFINITY, f64::min);
        let offset = if offset.is_finite() { offset } else { 0.0 };
        offset + rate * x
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

    #[test]
    fn fit_follows_a_drifting_device_clock_and_removes_transport_jitter() {
        // Device crystal 100 ppm off (either way), delays uniform in 1..5 ms,
        // and every 50th reply 40 ms late (a loaded host); 25 Hz for 160 s.
        for drift in [1e-4, -1e-4] {
            let mut sync = ClockSync::new(1000);
            let mut worst: f64 = 0.0;
            let mut state = 12345u64;
            for k in 0..4000 {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1);
                let u = (state >> 11) as f64 / (1u64 << 53) as f64;
                let device_s = k as f64 * 0.04;
                let true_host = 1.7e9 + device_s * (1.0 + drift);
                let spike = if k % 50 == 0 { 0.040 } else { 0.0 };
                let stamp = sync.map(device_s, true_host + 0.001 + 0.004 * u + spike);
                if k > 1000 {
                    worst = worst.max((stamp - (true_host + 0.001)).abs());
                }
            }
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
    fn a_short_window_takes_the_host_rate_and_follows_the_envelope() {
        // 2 s of 4 ms samples: too short to fit a rate against 4 ms jitter.
        let mut sync = ClockSync::new(500);
        let mut worst: f64 = 0.0;
        let mut state = 7u64;
        for k in 0..3000 {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1);
            let u = (state >> 11) as f64 / (1u64 << 53) as f64;
            let device_s = k as f64 * 0.004;
            let true_host = 1.7e9 + device_s * (1.0 - 2e-5);
            let stamp = sync.map(device_s, true_host + 0.001 + 0.004 * u);
            if k > 500 {
                worst = worst.max((stamp - (true_host + 0.001)).abs());
            }
        }
        assert_eq!(sync.rate(), 1.0);
        // 20 ppm over the 2 s window is 40 µs; the envelope a few 8 µs gaps.
        assert!(worst < 1e-4, "worst stamp error {worst}");
    }

    #[test]
    fn a_burst_of_buffered_replies_keeps_its_stamps_in_device_order() {
        let mut sync = ClockSync::new(100);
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
        let mut sync = ClockSync::new(10);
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
