//! The simulated bench: a world of actuators, tubes and a sensor that
//! advances only when its [`SimClock`] sleeps, behind the device traits.
//!
//! Physics at `physics_period_s` (1 ms by default): every axis follows its
//! coordinated trapezoidal move; each tube's rotation passes through gear
//! backlash and is offset by its true home (the manual pre-calibration error,
//! unknown to the workflow); while the sensor streams, the tip comes from the
//! Cosserat model, warm-started from the previous physics step. Encoders read
//! the motors (before the backlash), quantised.
//!
//! `config.rs` holds the settings, `world.rs` the world, `devices.rs` the
//! device-trait implementations over it.

mod config;
mod devices;
mod world;

pub use config::BenchConfig;
pub use ctcr_devices::SensorPose;
pub use devices::{SimActuators, SimClock, SimSensor};
pub use world::{Axis, World, WorldRef};
