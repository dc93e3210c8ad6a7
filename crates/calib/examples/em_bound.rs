//! EM homes against the Cramér–Rao bound on recordings like the paper's:
//! 128 ms tracker period, ±30° sweeps (≈ 30–40 samples per pass), latency
//! 0–30 ms, backlash, 0.04 mm noise per axis, on a circle and on a tip path
//! slightly out of plane and not quite circular.
//! `cargo run --release -p ctcr-calib --example em_bound -- 300`
//!
//! The bound per run is `common::em_home_bound_deg`: the per-pass circle
//! model's (offset, radius, home) bound for every sample of each pass.
#[path = "../tests/common/mod.rs"]
mod common;
use ctcr_calib::{calibrate, SensorKind, Settings};
use ctcr_sim::{SimError, TipSource};

/// A tip path tilted out of the x-y plane with a small second harmonic,
/// mirror-symmetric about the y-z plane.
struct SlightlyOff {
    radius_m: f64,
}

impl TipSource for SlightlyOff {
    fn tip_m(&mut self, phi: f64) -> Result<[f64; 3], SimError> {
        let r = self.radius_m;
        Ok([
            1.05 * r * phi.sin(),
            -r * phi.cos() - 0.02 * r * ((2.0 * phi).cos() - 1.0),
            0.1 * r * phi.cos(),
        ])
    }
}

fn main() {
    let n: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(100);
    let kind = SensorKind::Em;
    for (path, speed_deg_s) in [
        ("circle", 16.7),
        ("slightly off", 16.7),
        ("circle", 12.0),
        ("slightly off", 12.0),
    ] {
        let (mut e2, mut z2, mut r2, mut b2, mut count, mut fails) = (0.0, 0.0, 0.0, 0.0, 0.0, 0);
        let mut samples = 0usize;
        for seed in 0..n {
            let mut cfg = common::acceptance_config(kind, 7000 + seed);
            cfg.half_range_deg = Some(30.0);
            cfg.speed_deg_s = speed_deg_s;
            let rec = match path {
                "circle" => common::record(&cfg, &mut common::circle(&cfg)),
                _ => common::record(
                    &cfg,
                    &mut SlightlyOff {
                        radius_m: cfg.radius_mm * 1e-3,
                    },
                ),
            };
            let (j, s) = common::streams(&rec, kind);
            let Ok(c) = calibrate(&j, &s, &Settings::new(kind)) else {
                fails += 1;
                continue;
            };
            let e = c.alpha_c_deg - rec.truth.alpha_true_deg;
            let bound = common::em_home_bound_deg(&c, &rec, cfg.radius_mm);
            samples += c.passes.iter().map(|p| p.alpha_deg.len()).sum::<usize>();
            e2 += e * e;
            z2 += (e / c.alpha_c_std_err_deg).powi(2);
            r2 += (e / bound).powi(2);
            b2 += bound * bound;
            count += 1.0;
        }
        println!(
            "{path}, {speed_deg_s} °/s: rms err {:.4}°, rms bound {:.4}°, RMS(err/bound) {:.3}, RMS(err/std err) {:.3}, {:.1} samples fitted per pass, fails {fails}",
            (e2 / count).sqrt(),
            (b2 / count).sqrt(),
            (r2 / count).sqrt(),
            (z2 / count).sqrt(),
            samples as f64 / (2.0 * count),
        );
    }
}
