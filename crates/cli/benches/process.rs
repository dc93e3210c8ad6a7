//! The whole `ctcr calibrate` process on an inductive recording (≈2,000
//! signal and 4,000 joint samples), start to exit. Target: ≤ 30 ms.

use std::process::Command;

use criterion::{criterion_group, criterion_main, Criterion};

fn bench(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let exe = env!("CARGO_BIN_EXE_ctcr");
    let out = dir.path().to_str().unwrap();
    let ok = Command::new(exe)
        .args([
            "simulate-recording",
            "--sensor",
            "inductive",
            "--out",
            out,
            "--seed",
            "42",
            "--sensor-period-s",
            "0.008",
        ])
        .status()
        .unwrap()
        .success();
    assert!(ok);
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
    c.bench_function("ctcr calibrate process (inductive)", |b| {
        b.iter(|| {
            let st = Command::new(exe)
                .args(["calibrate", "--sensor", "inductive"])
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

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = bench
}
criterion_main!(benches);
