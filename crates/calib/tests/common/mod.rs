//! Shared helpers: simulate a recording and push it through the CSV path.
#![allow(dead_code)]

use std::path::Path;

use ctcr_calib::{calibrate, io, CalibError, Calibration, SensorKind, Settings, TimeSeries};
use ctcr_sim::{simulate, CircleTip, Recording, RecordingConfig, TipSource};

/// Recording config of the acceptance criteria: latency up to 30 ms,
/// backlash up to 1°, home offset within ±5° (the simulator's default).
pub fn acceptance_config(kind: SensorKind, seed: u64) -> RecordingConfig {
    let mut cfg = RecordingConfig::for_sensor(kind, seed);
    cfg.latency_s = 0.03 * ((seed % 7) as f64 / 6.0);
    cfg.backlash_deg = (seed % 5) as f64 / 4.0;
    cfg
}

pub fn circle(cfg: &RecordingConfig) -> CircleTip {
    CircleTip {
        radius_m: cfg.radius_mm * 1e-3,
        center_m: [0.0; 3],
    }
}

pub fn record(cfg: &RecordingConfig, tip: &mut dyn TipSource) -> Recording {
    simulate(cfg, tip).expect("simulation")
}

pub fn streams(rec: &Recording, kind: SensorKind) -> (TimeSeries, TimeSeries) {
    let j = io::read_joint_bytes(Path::new("joint.csv"), rec.joint_csv().as_bytes())
        .expect("joint csv")
        .series;
    let s = io::read_signal_bytes(Path::new("signal.csv"), rec.signal_csv().as_bytes(), kind)
        .expect("signal csv")
        .series;
    (j, s)
}

pub fn run(rec: &Recording, kind: SensorKind) -> Result<Calibration, CalibError> {
    let (j, s) = streams(rec, kind);
    calibrate(&j, &s, &Settings::new(kind))
}
