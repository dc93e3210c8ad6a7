//! Per sensor, the default recording and every variant of `variants.rs`
//! (seed 900): its size and the fits' effort, for speed work (dev aid).
//!
//! `effort [REPS] [SENSOR] [VARIANT]`; with `CTCR_EFFORT_2K=1` the
//! recordings are the speed benchmarks' instead (seed 42, resampled to
//! about 2k signal samples, as `benches/pipeline.rs`'s `variants_2k/`).
//! Instruction counts of the calibration alone: `valgrind
//! --tool=callgrind --toggle-collect='ctcr_calib::calibrate'
//! target/release/examples/effort 1 hall`.
#[path = "../tests/common/mod.rs"]
mod common;
#[path = "../tests/common/variants.rs"]
mod variants;
use ctcr_calib::{calibrate, SensorKind, Settings};
use ctcr_sim::RecordingConfig;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let reps: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(1).max(1);
    let only = args.get(2);
    let variant = args.get(3);
    let two_k = std::env::var_os("CTCR_EFFORT_2K").is_some();
    let mut cases: Vec<(&str, variants::Tweak)> = vec![("default", |_| {})];
    cases.extend(variants::variants());
    for kind in SensorKind::ALL {
        if only.is_some_and(|o| *o != kind.to_string()) {
            continue;
        }
        for (name, tweak) in &cases {
            if variant.is_some_and(|v| v != name) {
                continue;
            }
            let cfg = if two_k {
                common::speed_recording(kind, tweak)
            } else {
                let mut cfg = RecordingConfig::for_sensor(kind, 900);
                tweak(&mut cfg);
                cfg
            };
            let rec = common::record(&cfg, &mut common::circle(&cfg));
            let (j, s) = common::streams(&rec, kind);
            let t0 = std::time::Instant::now();
            let mut out = calibrate(&j, &s, &Settings::new(kind));
            for _ in 1..reps {
                out = calibrate(&j, &s, &Settings::new(kind));
            }
            let ms = t0.elapsed().as_secs_f64() / reps as f64 * 1e3;
            let size = format!(
                "{kind:<9} {name:<15} signal {:5} joint {:5} {ms:7.3} ms",
                s.len(),
                j.len()
            );
            match out {
                Ok(c) => println!(
                    "{size} | S-9 {:3} evaluations on {:4} points | S-10 pass 1 {:3}, pass 2 {:3} | error {:+.5}° | home {:.9}° ± {:.7}°",
                    c.segmentation.fit.evaluations,
                    c.segmentation.fit.samples,
                    c.passes[0].fit.evaluations,
                    c.passes[1].fit.evaluations,
                    c.alpha_c_deg - rec.truth.alpha_true_deg,
                    c.alpha_c_deg,
                    c.alpha_c_std_err_deg
                ),
                Err(e) => println!("{size} | refused: {e}"),
            }
        }
    }
}
