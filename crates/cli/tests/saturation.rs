//! S-9's saturation and the plausibility warnings through `ctcr calibrate`.

use std::path::Path;
use std::process::Output;

mod common;
use common::{calibrate_csv, error_line, ok, read_json, rewrite, simulate_recording};

fn simulate(dir: &Path, sensor: &str, extra: &[&str]) -> f64 {
    simulate_recording(dir, sensor, "4", extra)
}

fn calibrate(dir: &Path, sensor: &str) -> (Output, serde_json::Value) {
    let json = dir.join("result.json");
    let out = calibrate_csv(
        sensor,
        &dir.join("signal.csv"),
        &dir.join("joint.csv"),
        &["--json", json.to_str().unwrap()],
    );
    let v = read_json(&json);
    (out, v)
}

/// A `sensor` recording simulated with `extra`, calibrated: the one error
/// line of its exit status 1, and the JSON it wrote.
fn failed_calibration(sensor: &str, extra: &[&str]) -> (String, serde_json::Value) {
    let tmp = tempfile::tempdir().unwrap();
    simulate(tmp.path(), sensor, extra);
    let (out, v) = calibrate(tmp.path(), sensor);
    (error_line(&out, 1), v)
}

#[test]
fn a_clipped_extremum_exits_1_with_advice_and_the_json_says_where() {
    // The inductive minimum (≈ 0.55 V) clipped at 0.7 V by the readout.
    let (line, v) = failed_calibration("inductive", &["--clip", "0.7,3.3"]);
    assert!(
        line.contains("saturates at the extremum") && line.contains("0.7000 V"),
        "{line}"
    );
    assert!(line.contains("move the sensor farther"), "{line}");
    assert_eq!(v["exit_status"], 1);
    assert_eq!(v["diagnostics"]["saturation"][0]["place"], "extremum");
    assert_eq!(v["diagnostics"]["saturation"][0]["pass"], 1);
}

#[test]
fn a_hall_sensor_too_close_is_told_how_many_mm_to_move() {
    // 1.5 mm: ≈ 199 mT at the home, beyond the TLE493D's ±160 mT.
    let (line, _) = failed_calibration("hall", &["--gap-mm", "1.5"]);
    assert!(line.contains("mm farther from the target"), "{line}");
}

#[test]
fn clipped_flanks_are_removed_with_a_counted_warning_and_the_home_is_kept() {
    let tmp = tempfile::tempdir().unwrap();
    let truth = simulate(tmp.path(), "inductive", &["--clip", "0,2.0"]);
    let (out, v) = calibrate(tmp.path(), "inductive");
    ok(&out);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(stderr.matches("warning: pass").count(), 2, "{stderr}");
    let warnings = v["warnings"].as_array().unwrap();
    for (k, s) in v["saturation"].as_array().unwrap().iter().enumerate() {
        assert_eq!(s["place"], "flank");
        let n = s["samples"].as_u64().unwrap();
        assert!(n > 10);
        assert!(warnings[k]
            .as_str()
            .unwrap()
            .contains(&format!("removed {n} samples")));
    }
    assert!((v["alpha_c_deg"].as_f64().unwrap() - truth).abs() < 0.01);
}

#[test]
fn an_implausible_lag_is_warned_about() {
    let tmp = tempfile::tempdir().unwrap();
    // 0.2 s of sensor latency: 3.3° per direction.
    simulate(tmp.path(), "inductive", &["--latency-s", "0.2"]);
    let (out, v) = calibrate(tmp.path(), "inductive");
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("clock"));
    assert!(v["warnings"][0]
        .as_str()
        .unwrap()
        .contains("lag per direction"));
}

#[test]
fn a_sweep_in_radians_is_warned_about() {
    let tmp = tempfile::tempdir().unwrap();
    simulate(tmp.path(), "hall", &["--half-range-deg", "25"]);
    let joint = tmp.path().join("joint.csv");
    rewrite(&joint, joint.clone(), |i, l| {
        if i == 0 {
            return Some(l.to_string());
        }
        let (t, a) = l.split_once(',').unwrap();
        Some(format!("{t},{}", a.parse::<f64>().unwrap().to_radians()))
    });
    let (out, v) = calibrate(tmp.path(), "hall");
    assert!(String::from_utf8_lossy(&out.stderr).contains("radians"));
    assert!(v["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .any(|w| w.as_str().unwrap().contains("radians")));
}

#[test]
fn residuals_far_above_the_rest_noise_are_warned_about() {
    let tmp = tempfile::tempdir().unwrap();
    simulate(tmp.path(), "inductive", &[]);
    let (_, clean) = calibrate(tmp.path(), "inductive");
    assert!(clean["warnings"].as_array().unwrap().is_empty());
    // A vibration of ±20 mV (10 noise σ) inside the fitted pass windows only.
    let windows: Vec<[f64; 2]> = clean["passes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            [
                p["window_s"][0].as_f64().unwrap(),
                p["window_s"][1].as_f64().unwrap(),
            ]
        })
        .collect();
    let signal = tmp.path().join("signal.csv");
    rewrite(&signal, signal.clone(), |i, l| {
        if i == 0 {
            return Some(l.to_string());
        }
        let (t, v) = l.split_once(',').unwrap();
        let tv: f64 = t.parse().unwrap();
        let inside = windows.iter().any(|w| tv >= w[0] && tv <= w[1]);
        let d = if inside {
            if i % 2 == 0 {
                0.02
            } else {
                -0.02
            }
        } else {
            0.0
        };
        Some(format!("{t},{}", v.parse::<f64>().unwrap() + d))
    });
    let (out, v) = calibrate(tmp.path(), "inductive");
    assert!(out.status.success());
    let misfits = v["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|w| w.as_str().unwrap().contains("noise in the rests"))
        .count();
    assert_eq!(misfits, 2, "{}", v["warnings"]);
}
