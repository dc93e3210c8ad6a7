//! Capability interfaces between the calibration workflow and the bench, in
//! the manner of ros2_control and the PLUS toolkit: an actuation unit, a
//! sensor streaming timestamped samples, and an injected clock. Real drivers
//! (Galil, NDI Aurora, TLE493D, MCP3008) and the simulated bench implement
//! the same traits, so the workflow never knows which it drives.
//!
//! Units at this boundary: degrees, millimetres, seconds, the sensor's unit.

use ctcr_sensors::SensorKind;
use serde::{Deserialize, Serialize};

pub mod clock_sync;
pub use clock_sync::{ClockSync, CounterUnwrap};
#[cfg(feature = "testing")]
pub mod testing;

/// Where the calibration sensor sits (mm, robot base frame, its axes along
/// the base frame's): chosen by the planner (S-1..S-3) or fixed by the bench.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SensorPose {
    /// Inductive: face centre; Hall: sensing element; EM: reference origin.
    pub position_mm: [f64; 3],
}

/// What a device can report as failure.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum DeviceError {
    /// No answer or no data within the allowed time.
    #[error("{device} timed out: no {what} for {waited_s:.3} s (check the cable/connection and that it is powered)")]
    Timeout {
        device: String,
        what: String,
        waited_s: f64,
    },
    /// The device refused a command (e.g. out of range, motor off).
    #[error("{device} refused '{command}': {reason}")]
    Refused {
        device: String,
        command: String,
        reason: String,
    },
    /// A command outside the configured joint limits was not sent.
    #[error("joint limit: {0}")]
    Limit(String),
    /// Motion was stopped by the user or a safety stop.
    #[error("motion stopped: {0}")]
    Stopped(String),
    /// The device answered something that is not its protocol.
    #[error("{device} answered garbage to '{command}': {detail} (check the baud rate, the port and that this is the right device)")]
    Protocol {
        device: String,
        command: String,
        detail: String,
    },
    /// The connection is gone.
    #[error("{device} disconnected: {detail} (check the cable and the power)")]
    Disconnected { device: String, detail: String },
    /// Any other device failure.
    #[error("{device}: {detail}")]
    Other { device: String, detail: String },
}

/// The range each joint may be commanded to, per tube (innermost first):
/// a real driver programs them as the controller's software limits and
/// refuses any target outside them before it is sent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointRanges {
    /// `[min, max]` rotation reading per tube (deg).
    pub alpha_deg: Vec<[f64; 2]>,
    /// `[min, max]` translation reading per tube (mm).
    pub beta_mm: Vec<[f64; 2]>,
}

impl JointRanges {
    /// The first target of `m` outside the ranges, described for an error.
    pub fn violation(&self, m: &Move) -> Option<String> {
        let check = |what: &str, unit: &str, targets: &[Option<f64>], ranges: &[[f64; 2]]| {
            targets.iter().enumerate().find_map(|(i, t)| {
                let t = (*t)?;
                let r = ranges.get(i)?;
                (!t.is_finite() || t < r[0] || t > r[1]).then(|| {
                    format!(
                        "tube {} {what} target {t:.4} {unit} is outside [{}, {}] {unit}",
                        i + 1,
                        r[0],
                        r[1]
                    )
                })
            })
        };
        check("rotation", "deg", &m.alpha_deg, &self.alpha_deg)
            .or_else(|| check("translation", "mm", &m.beta_mm, &self.beta_mm))
    }
}

/// A coordinated move of several joints: every axis that moves follows one
/// common trapezoidal profile and arrives at the same time. Because the
/// translation constraints are linear, a coordinated move between two
/// feasible configurations stays feasible all the way.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Move {
    /// Target rotation per tube (deg, joint reading); `None` leaves it.
    pub alpha_deg: Vec<Option<f64>>,
    /// Target translation per tube (mm); `None` leaves it.
    pub beta_mm: Vec<Option<f64>>,
    /// Speed of the fastest axis: deg/s for rotations.
    pub rotation_speed_deg_s: f64,
    /// mm/s for translations.
    pub translation_speed_mm_s: f64,
}

/// How long a sensor stream (serial lines, SPI or I²C polling, the
/// simulated sensor) may deliver nothing before it counts as lost, unless a
/// bench says otherwise (s). Long against every sensor's period (4 to 128
/// ms), short against a sweep. The tracker, which answers commands rather
/// than streaming, has its own.
pub const SENSOR_STREAM_TIMEOUT_S: f64 = 0.5;

/// The reference bench's motion, as the paper runs it: the one definition
/// the Galil driver's, the simulated bench's, a simulated recording's and
/// the workflow's defaults take.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionDefaults {
    /// Rotation speed during S-7 (deg/s).
    pub rotation_speed_deg_s: f64,
    /// Rotation acceleration (deg/s²).
    pub rotation_accel_deg_s2: f64,
    /// Translation speed (mm/s).
    pub translation_speed_mm_s: f64,
    /// Translation acceleration (mm/s²).
    pub translation_accel_mm_s2: f64,
    /// Rest before, between and after the passes (s).
    pub rest_s: f64,
    /// Rotation encoder resolution (counts/deg).
    pub counts_per_deg: f64,
    /// Translation encoder resolution (counts/mm).
    pub counts_per_mm: f64,
    /// Encoder stream period (s).
    pub encoder_period_s: f64,
}

impl MotionDefaults {
    /// The reference bench's.
    pub const REFERENCE: Self = Self {
        rotation_speed_deg_s: 16.7,
        rotation_accel_deg_s2: 200.0,
        translation_speed_mm_s: 20.0,
        translation_accel_mm_s2: 100.0,
        rest_s: 1.0,
        counts_per_deg: 150.0,
        counts_per_mm: 8960.0,
        encoder_period_s: 0.002,
    };
}

/// One encoder reading of all axes.
#[derive(Debug, Clone, PartialEq)]
pub struct EncoderSample {
    /// Timestamp on the bench clock (s).
    pub time_s: f64,
    /// Rotation readings (deg), innermost tube first.
    pub alpha_deg: Vec<f64>,
    /// Translation readings (mm).
    pub beta_mm: Vec<f64>,
}

/// One sensor sample.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorSample {
    /// Timestamp on the bench clock (s).
    pub time_s: f64,
    /// Values in the order of [`Sensor::columns`].
    pub values: Vec<f64>,
}

/// The robot's actuation unit: a rotation and a translation axis per tube,
/// with encoders.
pub trait Actuators {
    /// Number of tubes.
    fn tubes(&self) -> usize;
    /// Starts a coordinated move (returns at once).
    fn start_move(&mut self, m: &Move) -> Result<(), DeviceError>;
    /// Whether any axis is still moving.
    fn is_moving(&mut self) -> Result<bool, DeviceError>;
    /// Stops every axis (decelerating).
    fn stop(&mut self) -> Result<(), DeviceError>;
    /// The current encoder reading.
    fn read(&mut self) -> Result<EncoderSample, DeviceError>;
    /// Starts streaming encoder samples every `period_s`.
    fn start_stream(&mut self, period_s: f64) -> Result<(), DeviceError>;
    /// Samples streamed since the last call.
    fn drain_stream(&mut self) -> Result<Vec<EncoderSample>, DeviceError>;
    /// Stops streaming.
    fn stop_stream(&mut self) -> Result<(), DeviceError>;
}

/// A calibration sensor streaming timestamped samples at its own rate.
pub trait Sensor {
    /// Which principle (chooses the fit model).
    fn kind(&self) -> SensorKind;
    /// Column names of `signal.csv` after `time_s` (e.g. `value`, or
    /// `bx_mT,by_mT,bz_mT`, or `x_mm,y_mm,z_mm`).
    fn columns(&self) -> Vec<&'static str>;
    /// Starts the stream.
    fn start(&mut self) -> Result<(), DeviceError>;
    /// Samples since the last call; a stream that stopped delivering for
    /// longer than the device's timeout is an error.
    fn drain(&mut self) -> Result<Vec<SensorSample>, DeviceError>;
    /// Stops the stream.
    fn stop(&mut self) -> Result<(), DeviceError>;
}

/// Time on the bench: wall time on hardware, simulated time on the
/// simulated bench (where sleeping advances the simulation instantly).
pub trait Clock {
    /// Seconds on the bench clock.
    fn now_s(&self) -> f64;
    /// Waits `dt_s` of bench time.
    fn sleep_s(&self, dt_s: f64);
}

/// A host clock for drivers' stream threads (Unix epoch seconds by
/// default; tests inject their own).
pub type HostClock = std::sync::Arc<dyn Fn() -> f64 + Send + Sync>;

/// The host clock of [`WallClock`], for drivers' threads.
pub fn unix_clock() -> HostClock {
    std::sync::Arc::new(|| WallClock.now_s())
}

/// Wall-clock time for real hardware: Unix epoch seconds.
#[derive(Debug, Default, Clone, Copy)]
pub struct WallClock;

impl Clock for WallClock {
    fn now_s(&self) -> f64 {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs_f64())
            .unwrap_or(0.0)
    }
    fn sleep_s(&self, dt_s: f64) {
        if dt_s > 0.0 {
            std::thread::sleep(std::time::Duration::from_secs_f64(dt_s));
        }
    }
}
