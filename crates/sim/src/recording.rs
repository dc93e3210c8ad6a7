//! One tube's S-7 calibration motion past a sensor, as recorded streams.

use std::io::Write;
use std::path::Path;

use ctcr_devices::MotionDefaults;
use ctcr_sensors::{SensorDefaults, SensorKind};

use crate::bench::BenchConfig;
use crate::readout::{Jitter, Readout, SampleClock, MIN_PERIOD_S};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::motion::{Backlash, Trapezoid};
use crate::noise::quantize;
use crate::SimError;

/// Where the target is for a given tube angle (rad, 0 = home).
///
/// The circle of the paper's assumption is [`CircleTip`]; a Cosserat-driven
/// source replaces it on the full bench.
pub trait TipSource {
    /// Target position (m, base frame) at tube angle `phi_rad` relative to home.
    fn tip_m(&mut self, phi_rad: f64) -> Result<[f64; 3], SimError>;
}

/// The tip on a circle of radius r in a plane parallel to x-y, at its lowest
/// point (−y) when the tube is at home.
#[derive(Debug, Clone, Copy)]
pub struct CircleTip {
    /// Circle radius (m).
    pub radius_m: f64,
    /// Circle centre (m).
    pub center_m: [f64; 3],
}

impl TipSource for CircleTip {
    fn tip_m(&mut self, phi: f64) -> Result<[f64; 3], SimError> {
        let c = self.center_m;
        Ok([
            c[0] + self.radius_m * phi.sin(),
            c[1] - self.radius_m * phi.cos(),
            c[2],
        ])
    }
}

/// Settings of a simulated recording. Units at the boundary (deg, mm, s).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default)]
pub struct RecordingConfig {
    /// Sensor kind.
    pub sensor: SensorKind,
    /// Seed of every random choice.
    pub seed: u64,
    /// Radius of the tip circle (mm).
    pub radius_mm: f64,
    /// Target–sensor distance at home (mm): inductive and Hall.
    pub gap_mm: f64,
    /// Offset of the EM reference frame along y (mm).
    pub em_reference_y_mm: f64,
    /// Sweep half-range about the preliminary home (deg); `None`: per-sensor default.
    pub half_range_deg: Option<f64>,
    /// Rotation speed (deg/s).
    pub speed_deg_s: f64,
    /// Rotation acceleration (deg/s²).
    pub accel_deg_s2: f64,
    /// Rest before, between and after the passes (s).
    pub rest_s: f64,
    /// True home (joint reading, deg); `None`: uniform in ±`home_spread_deg`.
    pub true_home_deg: Option<f64>,
    /// Spread of the random true home (deg).
    pub home_spread_deg: f64,
    /// Total backlash between motor and tube (deg).
    pub backlash_deg: f64,
    /// Sensor latency: a sample is stamped this long after it was taken (s).
    pub latency_s: f64,
    /// Joint encoder resolution (counts/deg).
    pub encoder_counts_per_deg: f64,
    /// Joint stream period (s).
    pub joint_period_s: f64,
    /// Sensor period (s); `None`: per-sensor default (4 / 32 / 128 ms).
    pub sensor_period_s: Option<f64>,
    /// Sensor noise (V, mT per axis or mm per axis); `None`: per-sensor default.
    pub noise: Option<f64>,
    /// Residual background field at the Hall sensor (mT) after taring. A
    /// component along x (across the sweep) biases the magnitude-based fit;
    /// see the calib README.
    pub hall_background_mt: [f64; 3],
    /// Hall field model: a point dipole along z instead of the on-axis
    /// ring-magnet field (to test the fit against physics it does not assume).
    pub hall_dipole: bool,
    /// Clock origin (s): Unix epoch seconds, as real loggers write.
    pub clock_origin_s: f64,
    /// Output range `[low, high]` of the recorded readout, in the sensor's
    /// unit and applied to every column after noise and quantisation: an
    /// amplifier rail or an ADC full scale narrower than the sensor's own
    /// range, which clips the signal (the saturation of S-9). `None`: only
    /// the device's own range (MCP3008 0..3.3 V, TLE493D ±160 mT per axis).
    pub clip: Option<[f64; 2]>,
}

impl Default for RecordingConfig {
    /// One S-7 recording on the simulated reference bench: its motion and
    /// truths are [`BenchConfig::default`]'s.
    fn default() -> Self {
        let bench = BenchConfig::default();
        Self {
            sensor: SensorKind::Inductive,
            seed: 1,
            radius_mm: 20.0,
            gap_mm: 0.0,
            em_reference_y_mm: bench.em_reference_y_mm,
            half_range_deg: None,
            speed_deg_s: bench.rotation_speed_deg_s,
            accel_deg_s2: bench.rotation_accel_deg_s2,
            rest_s: MotionDefaults::REFERENCE.rest_s,
            true_home_deg: None,
            home_spread_deg: bench.home_spread_deg,
            backlash_deg: bench.backlash_deg,
            latency_s: bench.sensor_latency_s,
            encoder_counts_per_deg: bench.counts_per_deg,
            joint_period_s: bench.encoder_period_s,
            sensor_period_s: None,
            noise: None,
            hall_background_mt: [0.0; 3],
            hall_dipole: false,
            clock_origin_s: 1.7e9,
            clip: None,
        }
    }
}

impl RecordingConfig {
    /// Defaults for a sensor kind.
    pub fn for_sensor(sensor: SensorKind, seed: u64) -> Self {
        Self {
            sensor,
            seed,
            ..Self::default()
        }
    }

    /// Sensor sample period (s).
    pub fn sensor_period(&self) -> f64 {
        crate::readout::period_s_or_default(self.sensor, self.sensor_period_s)
    }

    /// Sensor noise standard deviation in its unit (V, mT, mm).
    pub fn noise_sigma(&self) -> f64 {
        crate::readout::noise_or_default(self.sensor, self.noise)
    }

    /// Sweep half-range (deg), defaulting per sensor
    /// ([`SensorDefaults::half_range_deg`]).
    pub fn half_range(&self) -> f64 {
        self.half_range_deg
            .unwrap_or(SensorDefaults::for_kind(self.sensor).half_range_deg)
    }

    /// Gap at home (mm), defaulting per sensor
    /// ([`SensorDefaults::recording_gap_mm`]).
    pub fn gap(&self) -> f64 {
        if self.gap_mm > 0.0 {
            self.gap_mm
        } else {
            SensorDefaults::for_kind(self.sensor).recording_gap_mm
        }
    }
}

/// A simulated recording: the two streams and the truth.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// Joint stream: (time_s, alpha_deg).
    pub joint: Vec<(f64, f64)>,
    /// Signal stream: time_s and the sensor's columns.
    pub signal: Vec<(f64, Vec<f64>)>,
    /// Column names of the signal stream (after `time_s`).
    pub signal_columns: Vec<&'static str>,
    /// Ground truth and settings.
    pub truth: Truth,
}

/// What only a simulation knows.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Truth {
    /// Joint reading at which the tube is at home (deg).
    pub alpha_true_deg: f64,
    /// Sensor kind.
    pub sensor: String,
    /// Seed.
    pub seed: u64,
    /// Backlash (deg).
    pub backlash_deg: f64,
    /// Latency (s).
    pub latency_s: f64,
    /// Sensor noise σ in its unit.
    pub noise_sigma: f64,
    /// Sensor period (s).
    pub sensor_period_s: f64,
}

/// Simulates the S-7 motion of one tube: rest, sweep from −half-range to
/// +half-range about the preliminary home (joint 0), rest, sweep back, rest.
pub fn simulate(cfg: &RecordingConfig, tip: &mut dyn TipSource) -> Result<Recording, SimError> {
    let bad = |m: &str| Err(SimError::Setting(m.to_string()));
    if !(cfg.speed_deg_s > 0.0 && cfg.accel_deg_s2 > 0.0) {
        return bad("speed and acceleration must be positive");
    }
    if !(cfg.radius_mm > 0.0 && cfg.joint_period_s > 0.0 && cfg.sensor_period() > 0.0) {
        return bad("radius and sample periods must be positive");
    }
    // A NaN latency would keep every stamp short of the end: no end at all.
    let finite = [
        cfg.latency_s,
        cfg.backlash_deg,
        cfg.noise_sigma(),
        cfg.gap(),
        cfg.home_spread_deg,
        cfg.em_reference_y_mm,
        cfg.clock_origin_s,
        cfg.true_home_deg.unwrap_or(0.0),
    ];
    if !finite
        .iter()
        .chain(&cfg.hall_background_mt)
        .all(|v| v.is_finite())
    {
        return bad("every setting must be a finite number");
    }
    if cfg.backlash_deg < 0.0 || cfg.latency_s < 0.0 || cfg.noise_sigma() < 0.0 {
        return bad("backlash, latency and noise must not be negative");
    }
    if cfg.joint_period_s < MIN_PERIOD_S || cfg.sensor_period() < MIN_PERIOD_S {
        return bad("sample periods must be at least 10 µs");
    }
    let sweep_ok = cfg.half_range() > 0.0 && cfg.half_range() <= 360.0;
    if !sweep_ok || !(0.0..=60.0).contains(&cfg.rest_s) {
        return bad("the sweep half-range must be in (0, 360] deg and rests at most 60 s");
    }
    if cfg.speed_deg_s < 0.1 {
        return bad("the rotation speed must be at least 0.1 deg/s");
    }
    if let Some([lo, hi]) = cfg.clip {
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return bad("the clip range must be two finite values, low < high");
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let home = cfg
        .true_home_deg
        .unwrap_or_else(|| (rng.gen::<f64>() * 2.0 - 1.0) * cfg.home_spread_deg);
    let h = cfg.half_range();
    let go = Trapezoid::new(-h, h, cfg.speed_deg_s, cfg.accel_deg_s2);
    let back = Trapezoid::new(h, -h, cfg.speed_deg_s, cfg.accel_deg_s2);
    let t1 = cfg.rest_s;
    let t2 = t1 + go.duration();
    let t3 = t2 + cfg.rest_s;
    let t4 = t3 + back.duration();
    let t_end = t4 + cfg.rest_s;
    let motor = |t: f64| {
        if t < t1 {
            -h
        } else if t < t2 {
            go.position(t - t1)
        } else if t < t3 {
            h
        } else {
            back.position(t - t3)
        }
    };
    // Physics at 0.5 ms: motor → backlash → tube angle (deg).
    let dt = 5e-4;
    let steps = (t_end / dt).ceil() as usize + 1;
    let mut bl = Backlash::new(cfg.backlash_deg, -h);
    let tube: Vec<f64> = (0..steps).map(|k| bl.step(motor(k as f64 * dt))).collect();
    let tube_at = |t: f64| {
        let x = (t / dt).clamp(0.0, (steps - 1) as f64);
        let k = (x.floor() as usize).min(steps - 2);
        let w = x - k as f64;
        tube[k] + w * (tube[k + 1] - tube[k])
    };
    let origin = cfg.clock_origin_s + rng.gen::<f64>();
    let quant = 1.0 / cfg.encoder_counts_per_deg;
    let n_joint = (t_end / cfg.joint_period_s).floor() as usize + 1;
    let joint = (0..n_joint)
        .map(|k| {
            let t = k as f64 * cfg.joint_period_s;
            (origin + t, quantize(motor(t), quant))
        })
        .collect();

    let r = cfg.radius_mm * 1e-3;
    let gap = cfg.gap() * 1e-3;
    let below = [0.0, -(r + gap), 0.0];
    let sigma = cfg.noise_sigma();
    let period = cfg.sensor_period();
    let readout = Readout::new(cfg.sensor, below, cfg.em_reference_y_mm, sigma)
        .with_hall_field(cfg.hall_background_mt, cfg.hall_dipole);
    // Samples on the device's timer, stamped latency later with mild jitter.
    let mut clock = SampleClock::start(0.0, period, Jitter::AboutGrid(0.1), &mut rng);
    let mut signal = Vec::new();
    loop {
        let t_take = clock.next_s();
        let stamp = t_take + cfg.latency_s;
        if stamp > t_end {
            break;
        }
        let phi = (tube_at(t_take) - home).to_radians();
        let p = tip.tip_m(phi)?;
        let mut row = readout.read(p, &mut rng);
        if let Some([lo, hi]) = cfg.clip {
            row.iter_mut().for_each(|x| *x = x.clamp(lo, hi));
        }
        signal.push((origin + stamp, row));
        clock.advance(&mut rng);
    }
    Ok(Recording {
        joint,
        signal,
        signal_columns: readout.columns(),
        truth: Truth {
            alpha_true_deg: home,
            sensor: cfg.sensor.to_string(),
            seed: cfg.seed,
            backlash_deg: cfg.backlash_deg,
            latency_s: cfg.latency_s,
            noise_sigma: sigma,
            sensor_period_s: period,
        },
    })
}

impl Recording {
    /// `joint.csv` text.
    pub fn joint_csv(&self) -> String {
        ctcr_calib::io::joint_csv(&self.joint)
    }

    /// `signal.csv` text.
    pub fn signal_csv(&self) -> String {
        ctcr_calib::io::signal_csv(&self.signal_columns, &self.signal)
            .expect("the simulator writes one value per column")
    }

    /// Writes `signal.csv`, `joint.csv` and `truth.json` into `dir`.
    pub fn write(&self, dir: &Path) -> Result<(), SimError> {
        let io = |path: &Path, e| SimError::Io {
            path: path.to_path_buf(),
            source: e,
        };
        std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
        for (name, text) in [
            ("signal.csv", self.signal_csv()),
            ("joint.csv", self.joint_csv()),
            (
                "truth.json",
                serde_json::to_string_pretty(&self.truth).expect("truth serialises") + "\n",
            ),
        ] {
            let path = dir.join(name);
            let mut f = std::fs::File::create(&path).map_err(|e| io(&path, e))?;
            f.write_all(text.as_bytes()).map_err(|e| io(&path, e))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A NaN latency would keep every stamp short of the recording's end;
    /// it is refused instead of recording forever.
    #[test]
    fn a_non_finite_setting_is_refused() {
        let mut cfg = RecordingConfig::for_sensor(SensorKind::Inductive, 1);
        cfg.latency_s = f64::NAN;
        let mut tip = CircleTip {
            radius_m: 0.02,
            center_m: [0.0; 3],
        };
        let err = simulate(&cfg, &mut tip).expect_err("NaN latency");
        assert!(err.to_string().contains("finite"), "{err}");
    }
}
