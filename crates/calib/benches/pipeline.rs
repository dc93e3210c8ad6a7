//! Processing one inductive recording (≈2,000 signal and 4,000 joint
//! samples): sync + segmentation + identification. Target: ≤ 5 ms median.
#[path = "../tests/common/mod.rs"]
mod common;

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use ctcr_calib::{calibrate, SensorKind, Settings};
use ctcr_sim::RecordingConfig;

fn recording(
    kind: SensorKind,
    sensor_period_s: f64,
    joint_period_s: f64,
) -> (ctcr_calib::TimeSeries, ctcr_calib::TimeSeries) {
    let mut cfg = RecordingConfig::for_sensor(kind, 42);
    cfg.rest_s = 0.5;
    cfg.sensor_period_s = Some(sensor_period_s);
    cfg.joint_period_s = joint_period_s;
    let rec = common::record(&cfg, &mut common::circle(&cfg));
    let (j, s) = common::streams(&rec, kind);
    (j, s)
}

fn bench(c: &mut Criterion) {
    let (j, s) = recording(SensorKind::Inductive, 0.008, 0.004);
    assert!((1900..2100).contains(&s.len()) && (3900..4100).contains(&j.len()));
    let settings = Settings::new(SensorKind::Inductive);
    c.bench_function("calibrate inductive 2k signal / 4k joint", |b| {
        b.iter(|| calibrate(black_box(&j), black_box(&s), &settings).unwrap())
    });
    for kind in [SensorKind::Hall, SensorKind::Em] {
        let cfg = RecordingConfig::for_sensor(kind, 42);
        let (j, s) = recording(kind, cfg.sensor_period(), 0.002);
        let settings = Settings::new(kind);
        c.bench_function(&format!("calibrate {kind} default recording"), |b| {
            b.iter(|| calibrate(black_box(&j), black_box(&s), &settings).unwrap())
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
