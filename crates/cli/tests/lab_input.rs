//! `ctcr calibrate` on the files a lab has: other column names and time
//! units, tabs, no header row, JSON to standard output, failures that still
//! write their JSON, PNG figures and `--quiet`.

use std::path::{Path, PathBuf};
use std::process::Output;

mod common;
use common::{calibrate_csv, ctcr, ok, one_error_line, read_json, rewrite, simulate_recording};

/// A simulated `sensor` recording in `dir`: its signal.csv and joint.csv.
fn simulate(dir: &Path, sensor: &str) -> (PathBuf, PathBuf) {
    simulate_recording(dir, sensor, "8", &[]);
    (dir.join("signal.csv"), dir.join("joint.csv"))
}

/// `ctcr calibrate` with the JSON result on standard output.
fn calibrate(sensor: &str, signal: &Path, joint: &Path, extra: &[&str]) -> Output {
    calibrate_csv(sensor, signal, joint, &[&["--json", "-"], extra].concat())
}

/// The JSON a successful `--json -` printed.
fn result(out: &Output) -> serde_json::Value {
    ok(out);
    serde_json::from_slice(&out.stdout).expect("standard output is the JSON alone")
}

#[test]
fn other_names_units_separators_and_no_header_give_the_same_home() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let (signal, joint) = simulate(d, "inductive");
    let reference = result(&calibrate("inductive", &signal, &joint, &[]));
    let home = reference["alpha_c_deg"].as_f64().unwrap();
    let same = |v: serde_json::Value, tol: f64, what: &str| {
        let h = v["alpha_c_deg"].as_f64().unwrap();
        assert!((h - home).abs() <= tol, "{what}: {h} vs {home}");
    };
    // Renamed columns, mapped with --time-column, --alpha-column, --value-columns.
    let rename = |from: &Path, name: &str, header: &str| {
        rewrite(from, d.join(name), |i, l| {
            Some(if i == 0 {
                header.to_string()
            } else {
                l.to_string()
            })
        })
    };
    let s2 = rename(&signal, "s2.csv", "t,volts");
    let j2 = rename(&joint, "j2.csv", "t,angle");
    let flags = [
        "--time-column",
        "t",
        "--alpha-column",
        "angle",
        "--value-columns",
        "volts",
    ];
    same(
        result(&calibrate("inductive", &s2, &j2, &flags)),
        0.0,
        "renamed",
    );
    // Without the mapping the missing column is named, with the flag to use.
    let out = calibrate("inductive", &s2, &j2, &[]);
    one_error_line(&out, 2, "--time-column");
    // Milliseconds.
    let to_ms = |from: &Path, name: &str| {
        rewrite(from, d.join(name), |i, l| {
            Some(if i == 0 {
                l.replace("time_s", "time_ms")
            } else {
                let (t, rest) = l.split_once(',').unwrap();
                format!("{},{rest}", t.parse::<f64>().unwrap() * 1e3)
            })
        })
    };
    let (s3, j3) = (to_ms(&signal, "s3.csv"), to_ms(&joint, "j3.csv"));
    let ms = ["--time-column", "time_ms", "--time-unit", "ms"];
    same(
        result(&calibrate("inductive", &s3, &j3, &ms)),
        1e-6,
        "milliseconds",
    );
    // Read as seconds, the passes crawl: the warning names --time-unit.
    let out = calibrate("inductive", &s3, &j3, &["--time-column", "time_ms"]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("--time-unit"));
    // Tab-separated.
    let tabs =
        |from: &Path, name: &str| rewrite(from, d.join(name), |_, l| Some(l.replace(',', "\t")));
    let (s4, j4) = (tabs(&signal, "s4.tsv"), tabs(&joint, "j4.tsv"));
    same(result(&calibrate("inductive", &s4, &j4, &[])), 0.0, "tabs");
    // No header row: names with --columns and --joint-columns.
    let bare = |from: &Path, name: &str| {
        rewrite(from, d.join(name), |i, l| (i > 0).then(|| l.to_string()))
    };
    let (s5, j5) = (bare(&signal, "s5.csv"), bare(&joint, "j5.csv"));
    let names = [
        "--columns",
        "time_s,value",
        "--joint-columns",
        "time_s,alpha_deg",
    ];
    same(
        result(&calibrate("inductive", &s5, &j5, &names)),
        0.0,
        "no header",
    );
    one_error_line(
        &calibrate("inductive", &s5, &joint, &[]),
        2,
        "no header row",
    );
}

#[test]
fn a_failed_calibration_still_writes_its_json_with_the_error_and_diagnostics() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let (signal, joint) = simulate(d, "inductive");
    // A constant signal: read fine, no calibration possible.
    let flat = rewrite(&signal, d.join("flat.csv"), |i, l| {
        Some(if i == 0 {
            l.to_string()
        } else {
            format!("{},1.5", l.split(',').next().unwrap())
        })
    });
    let json = d.join("fail.json");
    let out = ctcr(&[
        "calibrate",
        "--sensor",
        "inductive",
        "--signal",
        flat.to_str().unwrap(),
        "--joint",
        joint.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    one_error_line(&out, 1, "constant");
    let v: serde_json::Value = read_json(&json);
    assert!(v["error"].as_str().unwrap().contains("constant"));
    assert_eq!(v["exit_status"], 1);
    // What was found before the stop: the synchronised samples and motion.
    assert!(v["diagnostics"]["synced_samples"].as_u64().unwrap() > 1000);
    assert!(v["diagnostics"]["motion"]["pass1_start_s"].is_f64());
    // Unusable input writes the error too (no diagnostics: nothing ran).
    let out = calibrate("inductive", &d.join("nope.csv"), &joint, &[]);
    assert_eq!(out.status.code(), Some(2));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["error"].as_str().unwrap().contains("cannot read"));
    assert!(v["diagnostics"].is_null());
}

#[test]
fn plots_are_svg_or_png_with_text_and_other_extensions_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let (signal, joint) = simulate(d, "hall");
    let png = d.join("fit.png");
    result(&calibrate(
        "hall",
        &signal,
        &joint,
        &["--plot", png.to_str().unwrap()],
    ));
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    // 1500×500 as drawn (IHDR width and height).
    let w = u32::from_be_bytes(bytes[16..20].try_into().unwrap());
    let h = u32::from_be_bytes(bytes[20..24].try_into().unwrap());
    assert_eq!((w, h), (1500, 500));
    for bad in ["fit.pdf", "fit"] {
        let p = d.join(bad);
        one_error_line(
            &calibrate("hall", &signal, &joint, &["--plot", p.to_str().unwrap()]),
            2,
            ".svg or .png",
        );
        assert!(!p.exists());
    }
}

#[test]
fn quiet_leaves_only_errors_and_the_outputs_asked_for() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let (signal, joint) = simulate(d, "hall");
    // A truncated last line: a repair whose warning --quiet suppresses.
    let mut text = std::fs::read_to_string(signal).unwrap();
    text.push_str("1700000099.1,0.1");
    let cut = d.join("cut.csv");
    std::fs::write(&cut, text).unwrap();
    let args = |extra: &[&str]| calibrate_csv("hall", &cut, &joint, extra);
    let loud = args(&[]);
    assert!(String::from_utf8_lossy(&loud.stderr).contains("warning: "));
    assert!(!loud.stdout.is_empty());
    let quiet = args(&["--quiet"]);
    assert!(quiet.status.success());
    assert!(quiet.stdout.is_empty() && quiet.stderr.is_empty());
    let json = args(&["--quiet", "--json", "-"]);
    let v: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    assert!(v["warnings"][0].as_str().unwrap().contains("truncated"));
    assert!(json.stderr.is_empty());
    // Errors still show.
    let bad = ctcr(&[
        "calibrate",
        "--quiet",
        "--sensor",
        "hall",
        "--signal",
        "nope.csv",
        "--joint",
        "nope.csv",
    ]);
    one_error_line(&bad, 2, "cannot read");
}

#[test]
fn a_recording_folder_cannot_be_standard_output() {
    let out = ctcr(&["simulate-recording", "--sensor", "em", "--out", "-"]);
    one_error_line(&out, 2, "three files");
}

#[test]
fn a_hall_background_is_three_values_and_a_zero_one_changes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let (signal, joint) = simulate(d, "hall");
    let hall = |background: &[&str]| calibrate("hall", &signal, &joint, background);
    let plain = result(&hall(&[]));
    let zero = result(&hall(&["--hall-background-mt", "0,0,0"]));
    assert_eq!(plain["alpha_c_deg"], zero["alpha_c_deg"]);
    // A background along z shifts the magnitude, so the fit differs.
    let shifted = result(&hall(&["--hall-background-mt", "0,0,-0.5"]));
    assert_ne!(plain["alpha_c_deg"], shifted["alpha_c_deg"]);
    one_error_line(&hall(&["--hall-background-mt", "0,0"]), 2, "three values");
}

#[test]
fn session_reprocessing_writes_json_to_standard_output_and_its_failures_too() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("session");
    let run = ctcr(&["run", "--out", dir.to_str().unwrap(), "--quiet"]);
    ok(&run);
    let out = ctcr(&[
        "calibrate",
        "--session",
        dir.to_str().unwrap(),
        "--json",
        "-",
    ]);
    let v = result(&out);
    assert_eq!(v["tubes"].as_array().unwrap().len(), 3);
    // The summary went to stderr.
    assert!(String::from_utf8_lossy(&out.stderr).contains("tube 1: alpha_c"));
    let missing = tmp.path().join("nothing-here");
    let out = ctcr(&[
        "calibrate",
        "--session",
        missing.to_str().unwrap(),
        "--json",
        "-",
    ]);
    one_error_line(&out, 2, "session");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["exit_status"], 2);
}
