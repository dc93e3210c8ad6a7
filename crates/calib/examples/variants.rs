//! Robustness to recordings unlike our defaults (dev aid).
#[path = "../tests/common/mod.rs"]
mod common;
#[path = "../tests/common/variants.rs"]
mod variants;
use ctcr_calib::{calibrate, SensorKind, Settings};
use ctcr_sim::RecordingConfig;

fn main() {
    let variants = variants::variants();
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
