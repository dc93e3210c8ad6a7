//! One sensor sample from a target position: ideal physics, then noise and
//! the device's quantisation and range. Shared by the recording simulator
//! and the simulated bench.

use ctcr_sensors::physics::{EmPhysics, HallPhysics, InductivePhysics};
use ctcr_sensors::{
    RingMagnet, SensorDefaults, SensorKind, AURORA_STEP_MM, MCP3008_CODES, MCP3008_FULL_SCALE_V,
    TLE493D_FULL_SCALE_MT, TLE493D_LSB_PER_MT,
};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::noise::{gaussian, quantize};

/// Shortest sample period the simulators accept (s): it keeps a recording
/// to a sane size (≤ ~10⁸ samples).
pub const MIN_PERIOD_S: f64 = 1e-5;

/// A configured sensor period (s), or the reference bench's for `kind`.
pub fn period_s_or_default(kind: SensorKind, period_s: Option<f64>) -> f64 {
    period_s.unwrap_or(SensorDefaults::for_kind(kind).period_s)
}

/// A configured noise σ (sensor unit), or the reference bench's for `kind`.
pub fn noise_or_default(kind: SensorKind, noise_sigma: Option<f64>) -> f64 {
    noise_sigma.unwrap_or(SensorDefaults::for_kind(kind).noise_sigma)
}

/// How a sensor's sample instants jitter, as a fraction of the period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Jitter {
    /// Each instant lies off a fixed grid by a uniform ±fraction/2 of a
    /// period: a device on its own timer whose samples are stamped with some
    /// jitter (a single simulated recording).
    AboutGrid(f64),
    /// Each interval is longer or shorter by a uniform ±fraction/2 of a
    /// period, so the instants wander: samples taken by a polling host (the
    /// simulated bench). 0: the device's own regular clock.
    PerInterval(f64),
}

impl Jitter {
    /// One jitter draw (s) for a sample period; no draw at all without
    /// jitter, so the random stream does not depend on the period alone.
    fn draw(fraction: f64, period_s: f64, rng: &mut ChaCha8Rng) -> f64 {
        if fraction > 0.0 {
            (rng.gen::<f64>() - 0.5) * fraction * period_s
        } else {
            0.0
        }
    }
}

/// A sensor's sample instants: the first after a random phase within one
/// period of the start, then one a period, with [`Jitter`].
///
/// The caller reads [`SampleClock::next_s`], takes that sample and calls
/// [`SampleClock::advance`]; where it draws the sample's noise relative to
/// `advance` fixes the order of the random stream.
#[derive(Debug, Clone)]
pub struct SampleClock {
    period_s: f64,
    jitter: Jitter,
    /// Start plus phase: the grid's origin.
    grid_origin_s: f64,
    /// Samples taken since the start.
    taken: u64,
    next_s: f64,
}

impl SampleClock {
    /// Starts sampling at time `t0_s` (s) every `period_s` (s).
    pub fn start(t0_s: f64, period_s: f64, jitter: Jitter, rng: &mut ChaCha8Rng) -> Self {
        let phase = rng.gen::<f64>() * period_s;
        let grid_origin_s = t0_s + phase;
        let next_s = match jitter {
            Jitter::AboutGrid(f) => grid_origin_s + Jitter::draw(f, period_s, rng),
            Jitter::PerInterval(_) => grid_origin_s,
        };
        Self {
            period_s,
            jitter,
            grid_origin_s,
            taken: 0,
            next_s,
        }
    }

    /// The next sample instant (s).
    pub fn next_s(&self) -> f64 {
        self.next_s
    }

    /// Moves on to the instant after [`SampleClock::next_s`].
    pub fn advance(&mut self, rng: &mut ChaCha8Rng) {
        self.taken += 1;
        let period = self.period_s;
        self.next_s = match self.jitter {
            Jitter::AboutGrid(f) => {
                let jitter = Jitter::draw(f, period, rng);
                self.grid_origin_s + self.taken as f64 * period + jitter
            }
            Jitter::PerInterval(f) => {
                let jitter = Jitter::draw(f, period, rng);
                self.next_s + (period + jitter)
            }
        };
    }
}

/// The ideal physics of the sensor at its pose.
#[derive(Debug, Clone, Copy)]
pub enum Physics {
    /// Inductive sensor face looking along +y.
    Inductive(InductivePhysics),
    /// 3D Hall sensor.
    Hall(HallPhysics),
    /// EM tracker reference frame.
    Em(EmPhysics),
}

/// A sensor with noise: its physics and the noise σ in its unit (V, mT per
/// axis, mm per axis).
#[derive(Debug, Clone, Copy)]
pub struct Readout {
    /// Physics at the sensor's pose.
    pub physics: Physics,
    /// Noise standard deviation.
    pub noise_sigma: f64,
}

impl Readout {
    /// A `kind` sensor at `position_m` (m, base frame; the inductive face,
    /// the Hall sensor), the EM reference frame `em_reference_y_mm` along y
    /// (mm), noise σ `noise_sigma`. The Hall sensor is tared (no background)
    /// and sees the paper's ring magnet's on-axis field; see
    /// [`Readout::with_hall_field`].
    pub fn new(
        kind: SensorKind,
        position_m: [f64; 3],
        em_reference_y_mm: f64,
        noise_sigma: f64,
    ) -> Self {
        let physics = match kind {
            SensorKind::Inductive => Physics::Inductive(InductivePhysics {
                face_m: position_m,
                ..InductivePhysics::default()
            }),
            SensorKind::Hall => Physics::Hall(HallPhysics {
                position_m,
                magnet: RingMagnet::default(),
                background_t: [0.0; 3],
                dipole_axis: None,
            }),
            SensorKind::Em => Physics::Em(EmPhysics {
                reference_origin_m: [0.0, em_reference_y_mm * 1e-3, 0.0],
            }),
        };
        Self {
            physics,
            noise_sigma,
        }
    }

    /// A Hall sensor with a residual background field `background_mt` (mT)
    /// and, with `dipole`, a point-dipole field along z instead of the
    /// on-axis ring-magnet field; other kinds are unchanged.
    pub fn with_hall_field(mut self, background_mt: [f64; 3], dipole: bool) -> Self {
        if let Physics::Hall(hall) = &mut self.physics {
            hall.background_t = background_mt.map(|b| b * 1e-3);
            hall.dipole_axis = dipole.then_some([0.0, 0.0, 1.0]);
        }
        self
    }

    /// Sensor kind.
    pub fn kind(&self) -> SensorKind {
        match self.physics {
            Physics::Inductive(_) => SensorKind::Inductive,
            Physics::Hall(_) => SensorKind::Hall,
            Physics::Em(_) => SensorKind::Em,
        }
    }

    /// `signal.csv` columns after `time_s`.
    pub fn columns(&self) -> Vec<&'static str> {
        match self.physics {
            Physics::Inductive(_) => vec!["value"],
            Physics::Hall(_) => vec!["bx_mT", "by_mT", "bz_mT"],
            Physics::Em(_) => vec!["x_mm", "y_mm", "z_mm"],
        }
    }

    /// One sample for a target at `p` (m).
    pub fn read(&self, p: [f64; 3], rng: &mut ChaCha8Rng) -> Vec<f64> {
        let sigma = self.noise_sigma;
        match &self.physics {
            Physics::Inductive(ind) => {
                // 10-bit MCP3008 over 3.3 V after the analog noise.
                let (full_scale, codes) = (MCP3008_FULL_SCALE_V, MCP3008_CODES);
                let v = ind.volts(p) + sigma * gaussian(rng);
                let code = (v / full_scale * codes).round().clamp(0.0, codes - 1.0);
                vec![code * full_scale / codes]
            }
            Physics::Hall(hall) => {
                // TLE493D: 7.7 LSB/mT, ±160 mT.
                let (lsb, full) = (1.0 / TLE493D_LSB_PER_MT, TLE493D_FULL_SCALE_MT);
                let b = hall.field_t(p);
                b.iter()
                    .map(|&c| quantize(c * 1e3 + sigma * gaussian(rng), lsb).clamp(-full, full))
                    .collect()
            }
            Physics::Em(em) => em
                .position_m(p)
                .iter()
                .map(|&c| quantize(c * 1e3 + sigma * gaussian(rng), AURORA_STEP_MM))
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn instants(jitter: Jitter, n: usize, rng: &mut ChaCha8Rng) -> Vec<f64> {
        let mut clock = SampleClock::start(2.0, 0.01, jitter, rng);
        (0..n)
            .map(|_| {
                let t = clock.next_s();
                clock.advance(rng);
                t
            })
            .collect()
    }

    /// A device on its own timer: every instant stays within ±5 % of a
    /// period of one grid that starts within a period of the start, however
    /// many samples pass (the jitter does not accumulate).
    #[test]
    fn jitter_about_a_grid_does_not_accumulate() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let t = instants(Jitter::AboutGrid(0.1), 10_000, &mut rng);
        let origin = t[0];
        assert!((2.0 - 0.0005..2.01 + 0.0005).contains(&origin));
        for (k, w) in t.windows(2).enumerate() {
            let off = w[1] - (origin + (k + 1) as f64 * 0.01);
            assert!(off.abs() <= 0.001 + 1e-12, "sample {}: {off}", k + 1);
        }
    }

    /// A polling host: every interval lies within a period ±5 %, and the
    /// instants wander off the grid like a random walk.
    #[test]
    fn jitter_per_interval_wanders() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let t = instants(Jitter::PerInterval(0.1), 10_000, &mut rng);
        assert!(t
            .windows(2)
            .all(|w| (w[1] - w[0] - 0.01).abs() <= 0.0005 + 1e-12));
        let drift = t
            .iter()
            .enumerate()
            .map(|(k, x)| (x - (t[0] + k as f64 * 0.01)).abs())
            .fold(0.0, f64::max);
        assert!(drift > 0.001, "largest distance from the grid {drift}");
    }

    /// Without jitter the instants are the grid itself and only the phase
    /// is drawn: the random stream then carries on exactly as after one draw.
    #[test]
    fn no_jitter_is_the_grid_and_one_draw() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let t = instants(Jitter::PerInterval(0.0), 100, &mut rng);
        let mut reference = ChaCha8Rng::seed_from_u64(5);
        let phase = reference.gen::<f64>() * 0.01;
        assert_eq!(t[0], 2.0 + phase);
        assert!(t.windows(2).all(|w| (w[1] - w[0] - 0.01).abs() < 1e-12));
        assert_eq!(rng.gen::<u64>(), reference.gen::<u64>());
    }

    /// The MCP3008 readout is 10 bit over 3.3 V: a value is a whole number
    /// of LSBs, clamped to codes 0..1023.
    #[test]
    fn inductive_readout_is_whole_adc_codes() {
        let lsb = SensorDefaults::for_kind(SensorKind::Inductive).quantum;
        let r = Readout::new(SensorKind::Inductive, [0.0, -0.02, 0.0], 0.0, 0.002);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for y_mm in [-20.0, -19.0, -17.5, 0.0] {
            let v = r.read([0.0, y_mm * 1e-3, 0.0], &mut rng)[0];
            let code = v / lsb;
            assert!((code - code.round()).abs() < 1e-9, "{v} V");
            assert!((0.0..=1023.0).contains(&code.round()), "{v} V");
        }
    }
}
