//! One sensor sample from a target position: ideal physics, then noise and
//! the device's quantisation and range. Shared by the recording simulator
//! and the simulated bench.

use ctcr_sensors::physics::{EmPhysics, HallPhysics, InductivePhysics};
use ctcr_sensors::SensorKind;
use rand_chacha::ChaCha8Rng;

use crate::noise::{gaussian, quantize};

/// The reference bench's sample period of a sensor kind (s): MCP3008 4 ms,
/// TLE493D 32 ms, Aurora 128 ms (paper III-D).
pub fn default_period_s(kind: SensorKind) -> f64 {
    match kind {
        SensorKind::Inductive => 0.004,
        SensorKind::Hall => 0.032,
        SensorKind::Em => 0.128,
    }
}

/// Default noise σ of a sensor kind in its unit: 2 mV, 0.05 mT per axis,
/// 0.04 mm per axis.
pub fn default_noise(kind: SensorKind) -> f64 {
    match kind {
        SensorKind::Inductive => 0.002,
        SensorKind::Hall => 0.05,
        SensorKind::Em => 0.04,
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
                let v = ind.volts(p) + sigma * gaussian(rng);
                let code = (v / 3.3 * 1024.0).round().clamp(0.0, 1023.0);
                vec![code * 3.3 / 1024.0]
            }
            Physics::Hall(hall) => {
                // TLE493D: 7.7 LSB/mT, ±160 mT.
                let b = hall.field_t(p);
                b.iter()
                    .map(|&c| {
                        quantize(c * 1e3 + sigma * gaussian(rng), 1.0 / 7.7).clamp(-160.0, 160.0)
                    })
                    .collect()
            }
            Physics::Em(em) => em
                .position_m(p)
                .iter()
                .map(|&c| quantize(c * 1e3 + sigma * gaussian(rng), 0.01))
                .collect(),
        }
    }
}
