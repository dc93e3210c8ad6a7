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

/// `calibrate` of `(j, s)` with `kind`'s settings, timed as one benchmark.
fn bench_calibrate(
    c: &mut Criterion,
    name: &str,
    kind: SensorKind,
    (j, s): &(TimeSeries, TimeSeries),
) {
    let settings = Settings::new(kind);
    c.bench_function(name, |b| {
        b.iter(|| calibrate(black_box(j), black_box(s), &settings).unwrap())
    });
}

/// Whether the calibration accepts `(j, s)` (an inductive sensor out of
/// reach is refused: such a variant is left out).
fn accepted(kind: SensorKind, (j, s): &(TimeSeries, TimeSeries)) -> bool {
    calibrate(j, s, &Settings::new(kind)).is_ok()
}

fn bench(c: &mut Criterion) {
    for kind in SensorKind::ALL {
        // The default recording (0.5 s rests), resampled.
        let streams_2k = streams(&common::speed_recording(kind, |_| {}));
        let (j, s) = &streams_2k;
        assert!((1900..2100).contains(&s.len()) && (3900..4100).contains(&j.len()));
        bench_calibrate(
            c,
            &format!("calibrate {kind} 2k signal / 4k joint"),
            kind,
            &streams_2k,
        );
    }
    for kind in [SensorKind::Hall, SensorKind::Em] {
        let default = streams(&RecordingConfig::for_sensor(kind, 42));
        bench_calibrate(
            c,
            &format!("calibrate {kind} default recording"),
            kind,
            &default,
        );
    }
    // Every variant resampled to about 2,000 signal and 4,000 joint
    // samples, seed 42 and 0.5 s rests unless the variant sets them, as the
    // cli crate's `process/` group makes them; one that the calibration
    // refuses (an inductive sensor out of reach) is left out.
    for kind in SensorKind::ALL {
        for (name, tweak) in variants::variants() {
            let recording = streams(&common::speed_recording(kind, tweak));
            if accepted(kind, &recording) {
                bench_calibrate(c, &format!("variants_2k/{kind}/{name}"), kind, &recording);
            }
        }
    }
    // Every variant at its own (default) sampling, one seed each; one that
    // the calibration refuses (an inductive sensor out of reach) is left out.
    for kind in SensorKind::ALL {
        for (name, tweak) in variants::variants() {
            let mut cfg = RecordingConfig::for_sensor(kind, 900);
            tweak(&mut cfg);
            let recording = streams(&cfg);
            if accepted(kind, &recording) {
                bench_calibrate(c, &format!("variants/{kind}/{name}"), kind, &recording);
            }
        }
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
