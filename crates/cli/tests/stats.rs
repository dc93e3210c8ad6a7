//! `ctcr stats` on a hand-made series and `ctcr repro` on a small experiment.

use std::process::{Command, Output};

fn ctcr(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ctcr"))
        .args(args)
        .output()
        .expect("run ctcr")
}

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
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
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
            "one.csv",
            "series,tube,alpha_c_deg\na,1,0.5\nb,1,0.1\nb,1,0.2\n",
            "at least 2 values",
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

#[test]
fn repro_writes_the_experiment_and_automated_beats_manual() {
    let tmp = tempfile::tempdir().unwrap();
    let out_dir = tmp.path().join("repro");
    let out = ctcr(&[
        "repro",
        "--runs",
        "3",
        "--sensors",
        "em",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("repro.json")).unwrap())
            .unwrap();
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
