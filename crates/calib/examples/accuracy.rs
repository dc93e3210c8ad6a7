//! Accuracy sweep over seeds on simulated recordings (development aid).
use ctcr_calib::{calibrate, io, Settings, SensorKind};
use ctcr_sim::{simulate, CircleTip, RecordingConfig};
use std::path::Path;

fn main() {
    let n: u64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(50);
    for kind in SensorKind::ALL {
        let (mut se, mut sz, mut worst, mut fails) = (0.0, 0.0, 0.0f64, 0);
        let mut errs = vec![];
        for seed in 0..n {
            let mut cfg = RecordingConfig::for_sensor(kind, seed);
            cfg.latency_s = 0.03 * ((seed % 7) as f64 / 6.0);
            cfg.backlash_deg = (seed % 5) as f64 / 4.0;
            let rec = simulate(&cfg, &mut CircleTip { radius_m: cfg.radius_mm * 1e-3, center_m: [0.0; 3] }).unwrap();
            let j = io::read_joint_bytes(Path::new("j"), rec.joint_csv().as_bytes()).unwrap().series;
            let s = io::read_signal_bytes(Path::new("s"), rec.signal_csv().as_bytes(), kind).unwrap().series;
            match calibrate(&j, &s, &Settings::new(kind)) {
                Ok(c) => {
                    let e = c.alpha_c_deg - rec.truth.alpha_true_deg;
                    se += e * e;
                    sz += (e / c.alpha_c_std_err_deg).powi(2);
                    worst = worst.max(e.abs());
                    errs.push(e.abs());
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
            "{kind}: rms err {:.5}°, p99 {:.5}°, worst {:.5}°, rms z {:.3}, fails {fails}",
            (se / m).sqrt(),
            errs.get(((errs.len() as f64) * 0.99) as usize).copied().unwrap_or(f64::NAN),
            worst,
            (sz / m).sqrt()
        );
    }
}
