//! Robustness to recordings unlike our defaults (dev aid).
#[path = "../tests/common/mod.rs"]
mod common;
use ctcr_calib::{calibrate, SensorKind, Settings};
use ctcr_sim::RecordingConfig;

fn main() {
    type Tweak = fn(&mut RecordingConfig);
    let variants: Vec<(&str, Tweak)> = vec![
        ("rest 0.2 s", |c| c.rest_s = 0.2),
        ("rest 3 s", |c| c.rest_s = 3.0),
        ("no rest", |c| c.rest_s = 0.0),
        ("speed 8", |c| c.speed_deg_s = 8.0),
        ("speed 40", |c| c.speed_deg_s = 40.0),
        ("sweep 30", |c| c.half_range_deg = Some(30.0)),
        ("sweep 120", |c| c.half_range_deg = Some(120.0)),
        ("joint 10 ms", |c| c.joint_period_s = 0.010),
        ("noise x5", |c| c.noise = Some(5.0 * c.noise_sigma())),
        ("radius 8", |c| c.radius_mm = 8.0),
        ("radius 40", |c| c.radius_mm = 40.0),
        ("gap x2", |c| c.gap_mm = 2.0 * c.gap()),
        ("latency 100 ms", |c| c.latency_s = 0.1),
        ("backlash 2", |c| c.backlash_deg = 2.0),
        ("hall dipole", |c| c.hall_dipole = true),
        ("dipole gap 6", |c| {
            c.hall_dipole = true;
            c.gap_mm = 6.0;
        }),
    ];
    for (name, tweak) in &variants {
        let mut line = format!("{name:<16}");
        for kind in SensorKind::ALL {
            let (mut fails, mut z2, mut e2, mut n) = (0, 0.0, 0.0, 0.0f64);
            let mut first_err = String::new();
            for seed in 0..20 {
                let mut cfg = RecordingConfig::for_sensor(kind, 900 + seed);
                tweak(&mut cfg);
                let rec = common::record(&cfg, &mut common::circle(&cfg));
                let (j, s) = common::streams(&rec, kind);
                match calibrate(&j, &s, &Settings::new(kind)) {
                    Ok(c) => {
                        let e = c.alpha_c_deg - rec.truth.alpha_true_deg;
                        e2 += e * e;
                        z2 += (e / c.alpha_c_std_err_deg).powi(2);
                        n += 1.0;
                    }
                    Err(e) => {
                        fails += 1;
                        if first_err.is_empty() {
                            first_err = e.to_string();
                        }
                    }
                }
            }
            line.push_str(&format!(
                " | {kind}: rms {:.4}° z {:.2} fails {fails}",
                (e2 / n.max(1.0)).sqrt(),
                (z2 / n.max(1.0)).sqrt()
            ));
            if fails > 0 {
                line.push_str(&format!(" [{}]", &first_err[..first_err.len().min(90)]));
            }
        }
        println!("{line}");
    }
}
