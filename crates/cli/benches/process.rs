//! The whole `ctcr calibrate` process, start to exit, on a recording of
//! about 2,000 signal and 4,000 joint samples per sensor. Target (issue
//! 11): ≤ 3 ms median.

use std::path::Path;
use std::process::Command;

use criterion::{criterion_group, criterion_main, Criterion};

/// `ctcr simulate-recording` of `sensor` into `out`, seed 42.
fn simulate(exe: &str, sensor: &str, out: &Path, sensor_period_s: Option<f64>) {
    let mut cmd = Command::new(exe);
    cmd.args([
        "simulate-recording",
        "--sensor",
        sensor,
        "--seed",
        "42",
        "--out",
    ])
    .arg(out);
    if let Some(p) = sensor_period_s {
        cmd.arg("--sensor-period-s").arg(p.to_string());
    }
    assert!(cmd.output().unwrap().status.success());
}

/// First and last time of a CSV file with a header.
fn time_span_s(path: &Path) -> f64 {
    let text = std::fs::read_to_string(path).unwrap();
    let times: Vec<f64> = text
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').next()?.parse().ok())
        .collect();
    times[times.len() - 1] - times[0]
}

fn bench(c: &mut Criterion) {
    let exe = env!("CARGO_BIN_EXE_ctcr");
    for sensor in ["inductive", "hall", "em"] {
        let dir = tempfile::tempdir().unwrap();
        // The sensor's default rate first, to find the period that gives
        // about 2,000 samples over the recording.
        simulate(exe, sensor, dir.path(), None);
        let period_s = time_span_s(&dir.path().join("signal.csv")) / 2000.0;
        simulate(exe, sensor, dir.path(), Some(period_s));
        // Thin the 2 ms joint stream to 4 ms: ≈4,000 samples as in the target.
        let joint = std::fs::read_to_string(dir.path().join("joint.csv")).unwrap();
        let thinned: String = joint
            .lines()
            .enumerate()
            .filter(|(i, _)| *i == 0 || i % 2 == 1)
            .map(|(_, l)| format!("{l}\n"))
            .collect();
        std::fs::write(dir.path().join("joint.csv"), thinned).unwrap();
        let signal = dir.path().join("signal.csv");
        let joint = dir.path().join("joint.csv");
        c.bench_function(&format!("ctcr calibrate process ({sensor})"), |b| {
            b.iter(|| {
                let st = Command::new(exe)
                    .args(["calibrate", "--sensor", sensor])
                    .arg("--signal")
                    .arg(&signal)
                    .arg("--joint")
                    .arg(&joint)
                    .output()
                    .unwrap();
                assert!(st.status.success());
            })
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = bench
}
criterion_main!(benches);
