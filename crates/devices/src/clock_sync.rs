//! One clock for every stream.
//!
//! Devices that count their own samples (the Galil servo sample number, the
//! Aurora frame number, a microcontroller's `t_us`) tick regularly, but their
//! replies reach the host after a variable transport delay. Stamping a sample
//! with its arrival time puts that jitter into the S-8 synchronisation;
//! stamping it with a running linear fit of host arrival time against device
//! time keeps the device's regular spacing and only inherits the mean delay.
//!
//! [`ClockSync`] is that fit: host_s ≈ offset + rate · device_s over a window
//! of recent (device, arrival) pairs. The rate absorbs the drift of the
//! device's crystal. [`CounterUnwrap`] turns a wrapping counter (the Galil
//! sample number is a `u16`) into a monotonic one first.

use std::collections::VecDeque;

/// Running least-squares fit of host arrival time against device time.
///
/// ```
/// use ctcr_devices::ClockSync;
/// let mut sync = ClockSync::new(256);
/// // A device ticking every 1 ms whose replies arrive 2 ms ± 0.5 ms later.
/// let mut last = 0.0;
/// for k in 0..200 {
///     let device_s = k as f64 * 1e-3;
///     let jitter = if k % 2 == 0 { 0.0005 } else { -0.0005 };
///     last = sync.map(device_s, 1000.0 + device_s + 0.002 + jitter);
/// }
/// // The jitter is gone: the last stamp is the mean delay after the tick.
/// assert!((last - (1000.0 + 0.199 + 0.002)).abs() < 1e-4);
/// ```
#[derive(Debug, Clone)]
pub struct ClockSync {
    window: usize,
    /// (device time, arrival time), both relative to the first pair, so the
    /// sums keep their precision with Unix-epoch host times.
    pairs: VecDeque<(f64, f64)>,
    origin: Option<(f64, f64)>,
    sums: Sums,
}

#[derive(Debug, Clone, Copy, Default)]
struct Sums {
    n: f64,
    x: f64,
    y: f64,
    xx: f64,
    xy: f64,
}

impl Sums {
    fn add(&mut self, x: f64, y: f64, sign: f64) {
        self.n += sign;
        self.x += sign * x;
        self.y += sign * y;
        self.xx += sign * x * x;
        self.xy += sign * x * y;
    }
}

impl ClockSync {
    /// A fit over the last `window` pairs (at least 2).
    pub fn new(window: usize) -> Self {
        Self {
            window: window.max(2),
            pairs: VecDeque::new(),
            origin: None,
            sums: Sums::default(),
        }
    }

    /// Forgets every pair (a new stream, or the device restarted its counter).
    pub fn reset(&mut self) {
        self.pairs.clear();
        self.origin = None;
        self.sums = Sums::default();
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
        self.sums.add(x, y, 1.0);
        if self.pairs.len() > self.window {
            if let Some((ox, oy)) = self.pairs.pop_front() {
                self.sums.add(ox, oy, -1.0);
            }
        }
        a0 + self.predict_relative(x)
    }

    /// Host time of `device_s` on the current fit, without adding a pair;
    /// `None` before the first pair.
    pub fn host_time(&self, device_s: f64) -> Option<f64> {
        let (d0, a0) = self.origin?;
        Some(a0 + self.predict_relative(device_s - d0))
    }

    /// The fitted rate (host seconds per device second); 1 until two
    /// distinct device times have been seen.
    pub fn rate(&self) -> f64 {
        self.line().1
    }

    fn line(&self) -> (f64, f64) {
        let s = self.sums;
        if s.n < 1.0 {
            return (0.0, 1.0);
        }
        let (mx, my) = (s.x / s.n, s.y / s.n);
        let sxx = s.xx - s.n * mx * mx;
        let sxy = s.xy - s.n * mx * my;
        // Before the device time has spread, hold the rate at 1 and fit the
        // offset alone.
        let span = self.pairs.back().map(|p| p.0).unwrap_or(0.0)
            - self.pairs.front().map(|p| p.0).unwrap_or(0.0);
        if s.n < 2.0 || span.abs() < 1e-9 || sxx <= 0.0 {
            return (my - mx, 1.0);
        }
        let rate = sxy / sxx;
        // A device clock off by more than 1 % is no clock drift: a fit that
        // says so is fooled by a burst of delays; keep the offset model.
        if !(0.99..=1.01).contains(&rate) {
            return (my - mx, 1.0);
        }
        (my - rate * mx, rate)
    }

    fn predict_relative(&self, x: f64) -> f64 {
        let (offset, rate) = self.line();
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
        // Device crystal 100 ppm fast, delays uniform in 1..5 ms.
        let mut sync = ClockSync::new(500);
        let mut worst: f64 = 0.0;
        let mut state = 12345u64;
        for k in 0..3000 {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1);
            let u = (state >> 11) as f64 / (1u64 << 53) as f64;
            let device_s = k as f64 * 0.004;
            let true_host = 1.7e9 + device_s * (1.0 - 1e-4);
            let stamp = sync.map(device_s, true_host + 0.001 + 0.004 * u);
            if k > 500 {
                worst = worst.max((stamp - (true_host + 0.003)).abs());
            }
        }
        // Delays of σ = 4 ms/√12 = 1.15 ms; a line fitted to 500 of them and
        // read at the window's newest end is off by σ·2/√500 = 0.10 ms (1σ):
        // over 2500 stamps every one stays within 6σ of the mean delay,
        // where raw arrival stamps scatter ±2 ms.
        assert!(worst < 6e-4, "worst stamp error {worst}");
        // The slope of 500 pairs over 2 s: σ = 1.15 ms / √(500·(2 s)²/12) = 9e-5.
        assert!((sync.rate() - (1.0 - 1e-4)).abs() < 5e-4);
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
