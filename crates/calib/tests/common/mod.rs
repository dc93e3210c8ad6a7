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

/// `cfg` resampled to about 2,000 signal and 4,000 joint samples over its
/// recording's span (the speed benchmarks' size); the joint stream keeps
/// its rate where `cfg` sets one other than the sensor's default.
pub fn two_k(mut cfg: RecordingConfig) -> RecordingConfig {
    let joint = record(&cfg, &mut circle(&cfg)).joint;
    let span_s = joint[joint.len() - 1].0 - joint[0].0;
    cfg.sensor_period_s = Some(span_s / 2000.0);
    if cfg.joint_period_s == RecordingConfig::for_sensor(cfg.sensor, cfg.seed).joint_period_s {
        cfg.joint_period_s = span_s / 4000.0;
    }
    cfg
}

/// The speed benchmarks' recording of `kind` with `tweak` applied: seed
/// 42, 0.5 s rests unless the tweak sets them, resampled by [`two_k`].
pub fn speed_recording(
    kind: SensorKind,
    tweak: impl FnOnce(&mut RecordingConfig),
) -> RecordingConfig {
    let mut cfg = RecordingConfig::for_sensor(kind, 42);
    cfg.rest_s = 0.5;
    tweak(&mut cfg);
    two_k(cfg)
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

/// The Cramér–Rao variance (rad²) of `c`'s home ½(α0_1 + α0_2): ¼(b₁² + b₂²),
/// b_k the bound on α0 of pass k at its fitted parameters with offset and
/// gain as nuisance parameters, the white noise being `rec`'s sensor noise
/// plus quantisation (step²/12).
pub fn home_bound_var_rad2(c: &Calibration, rec: &Recording, kind: SensorKind) -> f64 {
    let q = ctcr_sensors::SensorDefaults::for_kind(kind).quantum;
    let sigma = (rec.truth.noise_sigma.powi(2) + q * q / 12.0).sqrt();
    let model = Settings::new(kind).model();
    let b: f64 = c
        .passes
        .iter()
        .map(|p| {
            let a: Vec<f64> = p.alpha_deg.iter().map(|x| x.to_radians()).collect();
            ctcr_calib::crb::alpha0_bound(model.as_ref(), &p.p, &a, sigma, &[1, 2]).powi(2)
        })
        .sum();
    0.25 * b
}

/// The Cramér–Rao bound (deg) on an EM home ½(α0_1 + α0_2): ½√(b₁² + b₂²),
/// b_k the bound on α0 of pass k for every sample of its motion under the
/// per-pass circle model y = c − r cos(α − α0) (offset, radius, home), at
/// the true radius, with the tracker's noise and 0.01 mm quantisation.
pub fn em_home_bound_deg(c: &Calibration, rec: &Recording, radius_mm: f64) -> f64 {
    let sigma =
        (rec.truth.noise_sigma.powi(2) + ctcr_sensors::AURORA_STEP_MM.powi(2) / 12.0).sqrt();
    let m = c.motion;
    let windows = [
        (m.pass1_start_s, m.pass1_end_s),
        (m.pass2_start_s, m.pass2_end_s),
    ];
    let b: f64 = c
        .passes
        .iter()
        .zip(windows)
        .map(|(p, (t0, t1))| {
            let a: Vec<f64> = c
                .synced
                .time_s
                .iter()
                .zip(&c.synced.alpha_deg)
                .filter(|(t, _)| **t >= t0 && **t <= t1)
                .map(|(_, x)| x.to_radians())
                .collect();
            let circle = [p.p[0], p.p[1], -radius_mm, 0.0];
            ctcr_calib::crb::alpha0_bound(&ctcr_sensors::EmModel, &circle, &a, sigma, &[1, 2])
                .powi(2)
        })
        .sum();
    0.5 * b.sqrt().to_degrees()
}
