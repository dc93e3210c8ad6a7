//! Accuracy, honesty and efficiency over seeds on simulated recordings.
//! `cargo run --release -p ctcr-calib --example accuracy -- 200`
#[path = "../tests/common/mod.rs"]
mod common;
use ctcr_calib::{calibrate, SensorKind, Settings};

fn main() {
    let n: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(50);
    for kind in SensorKind::ALL {
        let (mut se, mut sz, mut sb, mut fails) = (0.0, 0.0, 0.0, 0);
        let mut errs = vec![];
        for seed in 0..n {
            let cfg = common::acceptance_config(kind, seed);
            let rec = common::record(&cfg, &mut common::circle(&cfg));
            let (j, s) = common::streams(&rec, kind);
            let settings = Settings::new(kind);
            match calibrate(&j, &s, &settings) {
                Ok(c) => {
                    let e = c.alpha_c_deg - rec.truth.alpha_true_deg;
                    se += e * e;
                    sz += (e / c.alpha_c_std_err_deg).powi(2);
                    errs.push(e.abs());
                    sb += common::home_bound_var_rad2(&c, &rec, kind);
                }
                Err(e) => {
                    fails += 1;
                    eprintln!("{kind} seed {seed}: {e}");
                }
            }
        }
        errs.sort_by(|a, b| a.total_cmp(b));
        let m = errs.len().max(1) as f64;
        println!(
            "{kind}: rms err {:.5}°, p99 {:.5}°, worst {:.5}°, rms z {:.3}, CRB {:.5}° (rms/CRB {:.3}), fails {fails}",
            (se / m).sqrt(),
            errs.get(((errs.len() as f64) * 0.99) as usize).copied().unwrap_or(f64::NAN),
            errs.last().copied().unwrap_or(f64::NAN),
            (sz / m).sqrt(),
            (sb / m).sqrt().to_degrees(),
            (se / m).sqrt() / (sb / m).sqrt().to_degrees(),
        );
    }
}
