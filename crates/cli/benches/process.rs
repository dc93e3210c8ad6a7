//! The whole `ctcr calibrate` process, start to exit, on a recording of
//! about 2,000 signal and at most 5,000 joint samples per sensor (the
//! target's size), and (group `process/`) on every sensor's recording of
//! every variant of the calib crate's `examples/variants.rs` at about
//! 2,000 signal and 4,000 joint samples. Target: ≤ 3 ms median.
//!
//! `cargo bench -p ctcr-cli --bench process` runs all; a filter picks a
//! part (`-- 'process/hall'`). Group `baseline/` times what any process
//! costs on the machine at hand, `/bin/true` and `ctcr --version`: on a
//! VM a process that does nothing can take a third of the target.
#[path = "../../calib/tests/common/mod.rs"]
mod common;
#[path = "../../calib/tests/common/variants.rs"]
mod variants;

use std::path::Path;
use std::process::Command;

use criterion::{criterion_group, criterion_main, Criterion};
use ctcr_calib::SensorKind;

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

/// `ctcr calibrate` of the recording in `dir`, timed as one benchmark.
fn bench_process(c: &mut Criterion, name: &str, exe: &str, sensor: &str, dir: &Path) {
    let (signal, joint) = (dir.join("signal.csv"), dir.join("joint.csv"));
    c.bench_function(name, |b| {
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

/// Every variant of every sensor (seed 42, 0.5 s rests unless the variant
/// sets them), resampled to about 2,000 signal and 4,000 joint samples as
/// the calib crate's pipeline bench does for its 2k recordings
/// (`common::two_k`). A variant that `ctcr calibrate` refuses (the
/// inductive sensor out of reach) is left out, and said so on stderr. With
/// `CTCR_KEEP_RECORDINGS=DIR` (an absolute path: cargo runs benches in the
/// crate's folder) each is also kept in `DIR/SENSOR-NAME` (spaces as `_`),
/// for `alternate.py --recordings DIR`.
fn bench_variants(c: &mut Criterion, exe: &str) {
    let keep = std::env::var_os("CTCR_KEEP_RECORDINGS");
    for kind in SensorKind::ALL {
        for (name, tweak) in variants::variants() {
            let cfg = common::speed_recording(kind, tweak);
            let scratch = tempfile::tempdir().unwrap();
            let dir = match &keep {
                Some(root) => Path::new(root).join(format!("{kind}-{}", name.replace(' ', "_"))),
                None => scratch.path().to_path_buf(),
            };
            common::record(&cfg, &mut common::circle(&cfg))
                .write(&dir)
                .unwrap();
            let sensor = kind.to_string();
            let refused = !Command::new(exe)
                .args(["calibrate", "--quiet", "--sensor", &sensor])
                .arg("--signal")
                .arg(dir.join("signal.csv"))
                .arg("--joint")
                .arg(dir.join("joint.csv"))
                .output()
                .unwrap()
                .status
                .success();
            if refused {
                eprintln!("process/{kind}/{name}: left out, `ctcr calibrate` refuses it");
            } else {
                bench_process(c, &format!("process/{kind}/{name}"), exe, &sensor, &dir);
            }
            if refused && keep.is_some() {
                std::fs::remove_dir_all(&dir).unwrap();
            }
        }
    }
}

/// What a process costs before it does anything: `/bin/true` (where
/// there is one) and `ctcr --version`, for reading the others against.
fn bench_baseline(c: &mut Criterion, exe: &str) {
    let mut run = |name: &str, program: &str, args: &[&str]| {
        c.bench_function(name, |b| {
            b.iter(|| {
                let st = Command::new(program).args(args).output().unwrap();
                assert!(st.status.success());
            })
        });
    };
    if Path::new("/bin/true").exists() {
        run("baseline/true", "/bin/true", &[]);
    }
    run("baseline/ctcr --version", exe, &["--version"]);
}

fn bench(c: &mut Criterion) {
    let exe = env!("CARGO_BIN_EXE_ctcr");
    bench_baseline(c, exe);
    for sensor in ["inductive", "hall", "em"] {
        let dir = tempfile::tempdir().unwrap();
        // The sensor's default rate first, to find the period that gives
        // about 2,000 samples over the recording.
        simulate(exe, sensor, dir.path(), None);
        let period_s = time_span_s(&dir.path().join("signal.csv")) / 2000.0;
        simulate(exe, sensor, dir.path(), Some(period_s));
        // Thin the 2 ms joint stream to every k-th sample, for the
        // smallest k that leaves at most the target's 5,000 (k = 2 for
        // inductive and Hall: about 4,400; k = 3 for EM's longer
        // recording: about 4,100, where k = 2 left 6,200).
        let joint = std::fs::read_to_string(dir.path().join("joint.csv")).unwrap();
        let samples = joint.lines().count() - 1;
        let k = samples.div_ceil(5000).max(1);
        let thinned: String = joint
            .lines()
            .enumerate()
            .filter(|(i, _)| *i == 0 || (i - 1) % k == 0)
            .map(|(_, l)| format!("{l}\n"))
            .collect();
        std::fs::write(dir.path().join("joint.csv"), thinned).unwrap();
        let name = format!("ctcr calibrate process ({sensor})");
        bench_process(c, &name, exe, sensor, dir.path());
    }
    bench_variants(c, exe);
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = bench
}
criterion_main!(benches);
