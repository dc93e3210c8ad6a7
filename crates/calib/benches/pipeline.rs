//! In-library processing (sync + segmentation + identification) of one
//! recording. Target: ≤ 1 ms median for a 2k-signal / 5k-joint
//! recording of every sensor, and for every variant of
//! `examples/variants.rs`: group `variants_2k/` times each variant at that
//! size (the recordings of the cli crate's `process/` group), `variants/`
//! at its own sampling (up to 8,000 samples).
//!
//! `cargo bench -p ctcr-calib --bench pipeline` runs all; a filter picks a
//! part (`-- 'variants/hall'`).
#[path = "../tests/common/mod.rs"]
mod common;
#[path = "../tests/common/variants.rs"]
mod variants;

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use ctcr_calib::{calibrate, SensorKind, Settings, TimeSeries};
use ctcr_sim::RecordingConfig;

fn streams(cfg: &RecordingConfig) -> (TimeSeries, TimeSeries) {
    let rec = common::record(cfg, &mut common::circle(cfg));
    common::streams(&rec, cfg.sensor)
}

/// `kind`'s default recording (0.5 s rests) resampled to about 2,000 signal
/// and 4,000 joint samples.
fn two_k(kind: SensorKind) -> (TimeSeries, TimeSeries) {
    let mut cfg = RecordingConfig::for_sensor(kind, 42);
    cfg.rest_s = 0.5;
    streams(&common::two_k(cfg))
}

fn bench(c: &mut Criterion) {
    for kind in SensorKind::ALL {
        let (j, s) = two_k(kind);
        assert!((1900..2100).contains(&s.len()) && (3900..4100).contains(&j.len()));
        let settings = Settings::new(kind);
        c.bench_function(&format!("calibrate {kind} 2k signal / 4k joint"), |b| {
            b.iter(|| calibrate(black_box(&j), black_box(&s), &settings).unwrap())
        });
    }
    for kind in [SensorKind::Hall, SensorKind::Em] {
        let (j, s) = streams(&RecordingConfig::for_sensor(kind, 42));
        let settings = Settings::new(kind);
        c.bench_function(&format!("calibrate {kind} default recording"), |b| {
            b.iter(|| calibrate(black_box(&j), black_box(&s), &settings).unwrap())
        });
    }
    // Every variant resampled to about 2,000 signal and 4,000 joint
    // samples, seed 42 and 0.5 s rests unless the variant sets them, as the
    // cli crate's `process/` group makes them; one that the calibration
    // refuses (an inductive sensor out of reach) is left out.
    for kind in SensorKind::ALL {
        for (name, tweak) in variants::variants() {
            let mut cfg = RecordingConfig::for_sensor(kind, 42);
            cfg.rest_s = 0.5;
            tweak(&mut cfg);
            let (j, s) = streams(&common::two_k(cfg));
            let settings = Settings::new(kind);
            if calibrate(&j, &s, &settings).is_err() {
                continue;
            }
            c.bench_function(&format!("variants_2k/{kind}/{name}"), |b| {
                b.iter(|| calibrate(black_box(&j), black_box(&s), &settings).unwrap())
            });
        }
    }
    // Every variant at its own (default) sampling, one seed each; one that
    // the calibration refuses (an inductive sensor out of reach) is left out.
    for kind in SensorKind::ALL {
        for (name, tweak) in variants::variants() {
            let mut cfg = RecordingConfig::for_sensor(kind, 900);
            tweak(&mut cfg);
            let (j, s) = streams(&cfg);
            let settings = Settings::new(kind);
            if calibrate(&j, &s, &settings).is_err() {
                continue;
            }
            c.bench_function(&format!("variants/{kind}/{name}"), |b| {
                b.iter(|| calibrate(black_box(&j), black_box(&s), &settings).unwrap())
            });
        }
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
