//! `ctcr simulate-recording`: a synthetic recording with ground truth.

use std::path::PathBuf;

use ctcr_calib::SensorKind;
use ctcr_sim::{simulate, CircleTip, RecordingConfig};

use crate::Failure;

#[derive(clap::Args)]
pub struct Args {
    /// Sensor kind: inductive, hall or em.
    #[arg(long)]
    sensor: SensorKind,
    /// Output folder for signal.csv, joint.csv and truth.json (three files:
    /// not `-`).
    #[arg(long)]
    out: PathBuf,
    /// Seed of the random true home, noise and timing.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// True home (joint reading, deg); default: uniform in ±5°.
    #[arg(long, allow_negative_numbers = true)]
    home_deg: Option<f64>,
    /// Gear backlash (deg).
    #[arg(long)]
    backlash_deg: Option<f64>,
    /// Sensor latency (s).
    #[arg(long)]
    latency_s: Option<f64>,
    /// Tip circle radius (mm).
    #[arg(long)]
    radius_mm: Option<f64>,
    /// Target–sensor gap at home (mm).
    #[arg(long)]
    gap_mm: Option<f64>,
    /// Sweep half-range (deg).
    #[arg(long)]
    half_range_deg: Option<f64>,
    /// Sensor noise σ in the sensor's unit (V, mT, mm).
    #[arg(long)]
    noise: Option<f64>,
    /// Sensor sample period (s).
    #[arg(long)]
    sensor_period_s: Option<f64>,
    /// Clip the recorded readout to "low,high" (sensor unit, every column),
    /// as an amplifier rail or a narrower ADC range would: a saturated sensor.
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    clip: Option<Vec<f64>>,
}

pub fn run(a: Args) -> Result<(), Failure> {
    if crate::failure::is_stdout(&a.out) {
        return Err(Failure::input(
            "--out names a folder for signal.csv, joint.csv and truth.json; standard output cannot hold three files",
        ));
    }
    let mut cfg = RecordingConfig::for_sensor(a.sensor, a.seed);
    cfg.true_home_deg = a.home_deg;
    if let Some(v) = a.backlash_deg {
        cfg.backlash_deg = v;
    }
    if let Some(v) = a.latency_s {
        cfg.latency_s = v;
    }
    if let Some(v) = a.radius_mm {
        cfg.radius_mm = v;
    }
    if let Some(v) = a.gap_mm {
        cfg.gap_mm = v;
    }
    cfg.half_range_deg = a.half_range_deg;
    cfg.noise = a.noise;
    cfg.sensor_period_s = a.sensor_period_s;
    cfg.clip = match a.clip.as_deref() {
        None => None,
        Some(&[lo, hi]) => Some([lo, hi]),
        Some(other) => {
            return Err(Failure::input(format!(
                "--clip takes two values, low,high (got {})",
                other.len()
            )))
        }
    };
    let mut tip = CircleTip {
        radius_m: cfg.radius_mm * 1e-3,
        center_m: [0.0; 3],
    };
    let rec = simulate(&cfg, &mut tip).map_err(Failure::input)?;
    rec.write(&a.out).map_err(Failure::input)?;
    crate::outln!(
        "wrote {} ({} signal, {} joint samples); true home {:.5} deg",
        a.out.display(),
        rec.signal.len(),
        rec.joint.len(),
        rec.truth.alpha_true_deg
    );
    Ok(())
}
