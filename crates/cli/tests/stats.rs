//! `ctcr stats` on a hand-made series and `ctcr repro` on a small experiment.

use std::process::Output;

mod common;
use common::{ctcr, ok, one_error_line, read_json};

#[test]
fn stats_reproduces_sigma_interval_and_p_values_computed_by_hand() {
    let tmp = tempfile::tempdir().unwrap();
    let csv = tmp.path().join("series.csv");
    // Series a: 0..9 (σ² = 55/6); series b: a·√4.026, so F = 1/4.026 and
    // the two-sided p is 0.05 (F_0.975(9,9) = 4.026).
    let mut text = String::from("series,tube,alpha_c_deg\n");
    let k = 4.026f64.sqrt();
    for i in 0..10 {
        text.push_str(&format!("a,1,{}\n", i as f64));
        text.push_str(&format!("b,1,{}\n", i as f64 * k));
    }
    std::fs::write(&csv, text).unwrap();
    let json = tmp.path().join("out.json");
    let plot = tmp.path().join("fig.svg");
    let out = ctcr(&[
        "stats",
        csv.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
        "--plot",
        plot.to_str().unwrap(),
    ]);
    ok(&out);
    let v: serde_json::Value = read_json(&json);
    let a = &v["series"][0];
    let sigma = (55.0f64 / 6.0).sqrt();
    assert!((a["sigma_deg"].as_f64().unwrap() - sigma).abs() < 1e-12);
    // χ²_0.975(9) = 19.0228, χ²_0.025(9) = 2.7004.
    assert!((a["ci_low_deg"].as_f64().unwrap() - sigma * (9.0f64 / 19.0228).sqrt()).abs() < 1e-4);
    assert!((a["ci_high_deg"].as_f64().unwrap() - sigma * (9.0f64 / 2.7004).sqrt()).abs() < 1e-4);
    let p = v["p_values"][0]["p"][0][1].as_f64().unwrap();
    assert!((p - 0.05).abs() < 5e-4, "p = {p}");
    assert!(plot.exists() && tmp.path().join("fig-pvalues.svg").exists());
}

#[test]
fn bad_series_files_exit_2_with_one_error_line() {
    let tmp = tempfile::tempdir().unwrap();
    for (name, text, needle) in [
        (
            "missing.csv",
            "series,alpha_c_deg\na,1\n",
            "no column 'tube'",
        ),
        (
            "semicolon.csv",
            "series;tube;alpha_c_deg\na;1;0,5\na;1;0,7\n",
            "semicolon",
        ),
        (
            "nan.csv",
            "series,tube,alpha_c_deg\na,1,0.5\na,1,NaN\n",
            "not a finite number",
        ),
        ("empty.csv", "series,tube,alpha_c_deg\n", "no calibrations"),
    ] {
        let p = tmp.path().join(name);
        std::fs::write(&p, text).unwrap();
        let out = ctcr(&["stats", p.to_str().unwrap()]);
        assert_eq!(out.status.code(), Some(2), "{name}");
        let err = String::from_utf8_lossy(&out.stderr);
        let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
        assert_eq!(lines.len(), 1, "{err}");
        assert!(lines[0].contains(needle), "{name}: {}", lines[0]);
    }
}

/// `ctcr repro` of `runs` calibrations per sensor of `sensors` into `out`.
fn repro(runs: &str, sensors: &str, out: &std::path::Path) -> Output {
    ctcr(&[
        "repro",
        "--runs",
        runs,
        "--sensors",
        sensors,
        "--out",
        out.to_str().unwrap(),
    ])
}

#[test]
fn repro_writes_the_experiment_and_automated_beats_manual() {
    let tmp = tempfile::tempdir().unwrap();
    let out_dir = tmp.path().join("repro");
    ok(&repro("3", "em", &out_dir));
    let v: serde_json::Value = read_json(&out_dir.join("repro.json"));
    let series = v["series"].as_array().unwrap();
    assert_eq!(series.len(), 6, "em and manual for 3 tubes");
    for tube in 1..=3 {
        let get = |name: &str| {
            series
                .iter()
                .find(|s| s["series"] == name && s["tube"] == tube)
                .unwrap()
        };
        let (em, manual) = (get("em"), get("manual"));
        assert_eq!(em["values_deg"].as_array().unwrap().len(), 3);
        assert!(em["rms_error_deg"].as_f64().unwrap() < 0.2);
        assert!(em["sigma_deg"].as_f64().unwrap() < manual["sigma_deg"].as_f64().unwrap());
        assert!(em["ci_low_deg"].as_f64().unwrap() < em["sigma_deg"].as_f64().unwrap());
    }
    let csv = std::fs::read_to_string(out_dir.join("repro.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 2 * 3 * 3);
    for f in [
        "fig8-sigma.svg",
        "fig9-pvalues.svg",
        "sessions/em-run01/result.json",
    ] {
        assert!(out_dir.join(f).exists(), "{f}");
    }
}

fn stats_of(dir: &std::path::Path, name: &str, text: &str, extra: &[&str]) -> Output {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    let mut args = vec!["stats", p.to_str().unwrap()];
    args.extend_from_slice(extra);
    ctcr(&args)
}

#[test]
fn a_series_with_one_calibration_or_no_spread_is_reported_and_the_rest_summarised() {
    // b has N = 1 (no σ), c has no spread (σ = 0, no F-test); a and d are
    // summarised and F-tested against each other.
    let tmp = tempfile::tempdir().unwrap();
    let json = tmp.path().join("out.json");
    let out = stats_of(
        tmp.path(),
        "mixed.csv",
        "series,tube,alpha_c_deg\na,1,0\na,1,1\na,1,2\nb,1,0.5\nc,1,0.3\nc,1,0.3\nd,1,1\nd,1,3\n",
        &["--json", json.to_str().unwrap()],
    );
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(out.status.success(), "{stderr}");
    assert!(
        stdout.contains("note: series 'b', tube 1 (N = 1"),
        "{stdout}"
    );
    assert!(stdout.contains("note: series 'c'"), "{stdout}");
    let v: serde_json::Value = read_json(&json);
    let names: Vec<&str> = v["series"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["series"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["a", "c", "d"]);
    assert_eq!(v["notes"].as_array().unwrap().len(), 2);
    assert_eq!(v["p_values"][0]["series"], serde_json::json!(["a", "d"]));
}

#[test]
fn series_that_all_hold_one_calibration_exit_1_after_reporting_them() {
    let tmp = tempfile::tempdir().unwrap();
    let out = stats_of(
        tmp.path(),
        "ones.csv",
        "series,tube,alpha_c_deg\na,1,0.5\nb,1,0.1\n",
        &[],
    );
    one_error_line(&out, 1, "N ≥ 2");
    assert!(String::from_utf8_lossy(&out.stdout).contains("note: series 'a'"));
}

#[test]
fn tab_separated_series_are_read_and_json_goes_to_standard_output() {
    let tmp = tempfile::tempdir().unwrap();
    let out = stats_of(
        tmp.path(),
        "tabs.tsv",
        "series\ttube\talpha_c_deg\na\t1\t1\na\t1\t2\na\t1\t3\n",
        &["--json", "-"],
    );
    ok(&out);
    // Standard output is the JSON alone; the table went to stderr.
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!((v["series"][0]["sigma_deg"].as_f64().unwrap() - 1.0).abs() < 1e-12);
    assert!(String::from_utf8_lossy(&out.stderr).contains("sigma (deg)"));
}

#[test]
fn repro_refuses_the_same_sensor_twice_with_one_line_and_exit_2() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("repro");
    let out = repro("2", "hall,hall", &dir);
    one_error_line(&out, 2, "hall twice");
    // Refused before anything was written.
    assert!(!dir.exists());
}

#[test]
fn stats_figures_can_be_png_and_other_extensions_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let text = "series,tube,alpha_c_deg\na,1,1\na,1,2\na,1,4\nb,1,1\nb,1,1.5\nb,1,1.7\n";
    let png = tmp.path().join("fig.png");
    let out = stats_of(
        tmp.path(),
        "s.csv",
        text,
        &["--plot", png.to_str().unwrap()],
    );
    ok(&out);
    for p in [png, tmp.path().join("fig-pvalues.png")] {
        let bytes = std::fs::read(&p).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", p.display());
    }
    let out = stats_of(tmp.path(), "s.csv", text, &["--plot", "fig.jpg"]);
    assert_eq!(out.status.code(), Some(2));
}
