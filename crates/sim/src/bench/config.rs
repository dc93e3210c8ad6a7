//! `bench.toml`'s top-level keys: the simulated world's settings, their
//! defaults (the paper's bench) and their validation.

use ctcr_devices::MotionDefaults;
use ctcr_sensors::{SensorDefaults, SensorKind};
use serde::{Deserialize, Serialize};

use crate::readout::MIN_PERIOD_S;
use crate::SimError;

/// Bench settings (`bench.toml`); the defaults are the paper's bench.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct BenchConfig {
    /// Seed of noise and timing (and of the true homes unless `home_seed` is set).
    pub seed: u64,
    /// Seed of the true homes alone: the manual pre-calibration, shared by
    /// repeated runs of one series (paper III-B).
    pub home_seed: Option<u64>,
    /// Sensor kind.
    pub sensor: SensorKind,
    /// Spread of the true homes: uniform in ±this (deg).
    pub home_spread_deg: f64,
    /// Gear backlash of every rotation axis (deg).
    pub backlash_deg: f64,
    /// Rotation speed during S-7 (deg/s).
    pub rotation_speed_deg_s: f64,
    /// Rotation acceleration (deg/s²).
    pub rotation_accel_deg_s2: f64,
    /// Translation speed (mm/s).
    pub translation_speed_mm_s: f64,
    /// Translation acceleration (mm/s²).
    pub translation_accel_mm_s2: f64,
    /// Rotation encoder resolution (counts/deg).
    pub counts_per_deg: f64,
    /// Translation encoder resolution (counts/mm).
    pub counts_per_mm: f64,
    /// Rotation joint limit: |α| ≤ this (deg).
    pub alpha_limit_deg: f64,
    /// Encoder stream period (s).
    pub encoder_period_s: f64,
    /// Physics period (s).
    pub physics_period_s: f64,
    /// Sensor sample period (s); default per kind (4 / 32 / 128 ms).
    pub sensor_period_s: Option<f64>,
    /// Sensor latency (s).
    pub sensor_latency_s: f64,
    /// Jitter of the sensor's sample instants, uniform over this fraction
    /// of the period (host-stamped samples on the simulated bench). An
    /// emulated device samples on its own regular clock: 0.
    pub sensor_jitter: f64,
    /// Sensor noise σ (V, mT per axis, mm per axis); default per kind.
    pub sensor_noise: Option<f64>,
    /// A streaming sensor that delivers nothing for this long times out (s).
    pub sensor_timeout_s: f64,
    /// Target gap between target and sensor at home (mm); default per kind.
    pub gap_mm: Option<f64>,
    /// A fixed sensor pose (mm, base frame) for every tube; default: the
    /// planner places the sensor (S-1..S-3).
    pub sensor_pose_mm: Option<[f64; 3]>,
    /// EM reference frame offset along y (mm).
    pub em_reference_y_mm: f64,
    /// EM field distortion near metal: peak displacement (mm); 0 = none.
    pub em_distortion_mm: f64,
    /// Position of the metal part (mm, base frame).
    pub em_metal_mm: [f64; 3],
    /// Fault injection: the sensor stops delivering at this bench time (s
    /// after the start); `None` = never.
    pub sensor_dropout_at_s: Option<f64>,
    /// Seed of a true robot that differs from the robot file (κ ± 5 %,
    /// E ± 10 %, β offsets ± 2 mm, straight lengths ± 1 mm), so that
    /// Level-2 calibration is measured against truth; `None`: the robot is
    /// exactly the robot file. The world simulates whatever robot it is
    /// given; the bench crate draws this one.
    pub true_robot_seed: Option<u64>,
    /// Clearance the planner keeps between tube ends (mm); default 0, or
    /// 7 mm with `true_robot_seed` (two tubes' offset and length errors).
    pub tube_margin_mm: Option<f64>,
}

impl Default for BenchConfig {
    /// The reference bench: its motion from [`MotionDefaults::REFERENCE`];
    /// the simulated truths here (a simulated recording takes them too).
    fn default() -> Self {
        let m = MotionDefaults::REFERENCE;
        Self {
            seed: 1,
            home_seed: None,
            sensor: SensorKind::Inductive,
            home_spread_deg: 5.0,
            backlash_deg: 0.5,
            rotation_speed_deg_s: m.rotation_speed_deg_s,
            rotation_accel_deg_s2: m.rotation_accel_deg_s2,
            translation_speed_mm_s: m.translation_speed_mm_s,
            translation_accel_mm_s2: m.translation_accel_mm_s2,
            counts_per_deg: m.counts_per_deg,
            counts_per_mm: m.counts_per_mm,
            alpha_limit_deg: 180.0,
            encoder_period_s: m.encoder_period_s,
            physics_period_s: 0.001,
            sensor_period_s: None,
            sensor_latency_s: 0.01,
            sensor_jitter: 0.1,
            sensor_noise: None,
            sensor_timeout_s: ctcr_devices::SENSOR_STREAM_TIMEOUT_S,
            gap_mm: None,
            sensor_pose_mm: None,
            em_reference_y_mm: -30.0,
            em_distortion_mm: 0.0,
            em_metal_mm: [0.0, -60.0, 150.0],
            sensor_dropout_at_s: None,
            true_robot_seed: None,
            tube_margin_mm: None,
        }
    }
}

impl BenchConfig {
    /// Parses `bench.toml` text (missing keys take the paper's defaults).
    pub fn from_toml_str(text: &str) -> Result<Self, SimError> {
        let c: Self = toml::from_str(text)
            .map_err(|e| SimError::Setting(format!("bench file: {}", e.message())))?;
        c.validate()?;
        Ok(c)
    }

    /// Checks that every setting is usable.
    pub fn validate(&self) -> Result<(), SimError> {
        let positive = [
            ("rotation_speed_deg_s", self.rotation_speed_deg_s),
            ("rotation_accel_deg_s2", self.rotation_accel_deg_s2),
            ("translation_speed_mm_s", self.translation_speed_mm_s),
            ("translation_accel_mm_s2", self.translation_accel_mm_s2),
            ("counts_per_deg", self.counts_per_deg),
            ("counts_per_mm", self.counts_per_mm),
            ("alpha_limit_deg", self.alpha_limit_deg),
            ("encoder_period_s", self.encoder_period_s),
            ("physics_period_s", self.physics_period_s),
            ("sensor_timeout_s", self.sensor_timeout_s),
            ("sensor_period_s", self.sensor_period()),
        ];
        for (k, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(SimError::Setting(format!(
                    "bench: {k} must be a positive number"
                )));
            }
        }
        let non_negative = [
            ("home_spread_deg", self.home_spread_deg),
            ("backlash_deg", self.backlash_deg),
            ("sensor_latency_s", self.sensor_latency_s),
            ("sensor_jitter", self.sensor_jitter),
            ("sensor_noise", self.noise_sigma()),
            ("em_distortion_mm", self.em_distortion_mm),
            ("tube_margin_mm", self.tube_margin()),
        ];
        for (k, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(SimError::Setting(format!("bench: {k} must be ≥ 0")));
            }
        }
        if self.physics_period_s > 0.001 + 1e-12 || self.physics_period_s < MIN_PERIOD_S {
            return Err(SimError::Setting(
                "bench: physics_period_s must lie between 10 µs and 1 ms".into(),
            ));
        }
        if self.encoder_period_s < MIN_PERIOD_S || self.sensor_period() < MIN_PERIOD_S {
            return Err(SimError::Setting(
                "bench: encoder and sensor periods must be at least 10 µs".into(),
            ));
        }
        if self.rotation_speed_deg_s < 0.1 || self.translation_speed_mm_s < 0.1 {
            return Err(SimError::Setting(
                "bench: speeds must be at least 0.1 deg/s and 0.1 mm/s".into(),
            ));
        }
        Ok(())
    }

    /// Sensor period (s).
    pub fn sensor_period(&self) -> f64 {
        crate::readout::period_s_or_default(self.sensor, self.sensor_period_s)
    }

    /// Sensor noise σ.
    pub fn noise_sigma(&self) -> f64 {
        crate::readout::noise_or_default(self.sensor, self.sensor_noise)
    }

    /// Clearance the planner keeps between tube ends (mm): `tube_margin_mm`,
    /// or 7 mm when a true robot with unknown offsets is simulated.
    pub fn tube_margin(&self) -> f64 {
        self.tube_margin_mm
            .unwrap_or(if self.true_robot_seed.is_some() {
                7.0
            } else {
                0.0
            })
    }

    /// Gap at home the planner aims for (mm), defaulting per sensor
    /// ([`SensorDefaults::planned_gap_mm`]).
    pub fn gap(&self) -> f64 {
        self.gap_mm
            .unwrap_or(SensorDefaults::for_kind(self.sensor).planned_gap_mm)
    }
}
