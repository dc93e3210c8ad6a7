//! `ctcr run` with no arguments, `ctcr plan`, and `ctcr calibrate --session`.

use std::process::Command;

mod common;
use common::{ok, read_json};

#[test]
fn run_with_no_arguments_calibrates_the_paper_robot_and_reprocesses_identically() {
    let tmp = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_ctcr"))
        .arg("run")
        .current_dir(tmp.path())
        .output()
        .unwrap();
    ok(&out);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("S-7") && stdout.contains("true home"),
        "{stdout}"
    );
    let sessions: Vec<_> = std::fs::read_dir(tmp.path().join("sessions"))
        .unwrap()
        .collect();
    assert_eq!(sessions.len(), 1);
    let dir = sessions[0].as_ref().unwrap().path();
    let result: serde_json::Value = read_json(&dir.join("result.json"));
    assert_eq!(result["sensor"], "inductive");
    assert!(result["seed"].is_u64());
    let tubes = result["tubes"].as_array().unwrap();
    assert_eq!(tubes.len(), 3);
    for t in tubes {
        for k in [
            "tube",
            "alpha_c_deg",
            "alpha_c_std_err_deg",
            "true_home_deg",
            "error_deg",
        ] {
            assert!(!t[k].is_null(), "{k} missing");
        }
        // Inductive: a few thousandths of a degree at most.
        assert!(t["error_deg"].as_f64().unwrap().abs() < 0.01);
    }
    let json = tmp.path().join("again.json");
    let re = Command::new(env!("CARGO_BIN_EXE_ctcr"))
        .args([
            "calibrate",
            "--session",
            dir.to_str().unwrap(),
            "--json",
            json.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    ok(&re);
    let again: serde_json::Value = read_json(&json);
    for (a, b) in tubes.iter().zip(again["tubes"].as_array().unwrap()) {
        assert_eq!(
            a["alpha_c_deg"], b["alpha_c_deg"],
            "reprocessing must reproduce the homes exactly"
        );
    }
}

#[test]
fn plan_prints_poses_and_sweeps_for_every_sensor() {
    for sensor in ["inductive", "hall", "em"] {
        let out = Command::new(env!("CARGO_BIN_EXE_ctcr"))
            .args(["plan", "--sensor", sensor, "--json"])
            .output()
            .unwrap();
        assert!(out.status.success());
        let p: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(p["tubes"].as_array().unwrap().len(), 3);
    }
}

#[test]
fn a_missing_session_or_bad_bench_file_exits_2() {
    let tmp = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_ctcr"))
        .args([
            "calibrate",
            "--session",
            tmp.path().join("nope").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let bench = tmp.path().join("bench.toml");
    std::fs::write(&bench, "backlash_deg = -1\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_ctcr"))
        .args(["run", "--bench", bench.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("backlash_deg"));
}

#[test]
fn settings_that_would_never_finish_are_refused_at_once() {
    let tmp = tempfile::tempdir().unwrap();
    let bench = tmp.path().join("bench.toml");
    std::fs::write(&bench, "physics_period_s = 1e-9\n").unwrap();
    let run = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_ctcr"))
            .args(args)
            .current_dir(tmp.path())
            .output()
            .unwrap()
    };
    let recording = |setting: &'static str, value: &'static str| {
        vec![
            "simulate-recording",
            "--sensor",
            "em",
            "--out",
            "x",
            setting,
            value,
        ]
    };
    let cases: Vec<Vec<&str>> = vec![
        vec!["run", "--bench", bench.to_str().unwrap()],
        recording("--sensor-period-s", "1e-9"),
        recording("--half-range-deg", "1e9"),
        vec![
            "fk",
            "--alpha-deg",
            "0,0,0",
            "--beta-mm",
            "-300,-200,-100",
            "--backbone",
            "b.csv",
            "--backbone-step-mm",
            "1e-9",
        ],
    ];
    for args in cases {
        let out = run(&args);
        assert_eq!(
            out.status.code(),
            Some(2),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}
