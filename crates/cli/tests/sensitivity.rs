//! `ctcr sensitivity` on a small study: files, keys and the flags' effect.

use std::process::Command;

mod common;
use common::{read_json, SMALL_SENSITIVITY};

#[test]
fn a_small_study_writes_json_csv_and_the_figure() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("s");
    let o = Command::new(env!("CARGO_BIN_EXE_ctcr"))
        .args(SMALL_SENSITIVITY)
        .args(["--outputs", "position", "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = read_json(&out.join("sensitivity.json"));
    assert_eq!(v["parameters"].as_array().unwrap().len(), 6);
    let c = &v["configurations"][0];
    assert_eq!(c["position"]["st"].as_array().unwrap().len(), 6);
    assert!(
        c["orientation"].is_null(),
        "--outputs position leaves orientation out"
    );
    assert_eq!(c["tip_mm"].as_array().unwrap().len(), 3);
    let csv = std::fs::read_to_string(out.join("sensitivity.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 2 * 6);
    assert!(out.join("fig3-sensitivity.svg").exists());
    let bad = Command::new(env!("CARGO_BIN_EXE_ctcr"))
        .args(["sensitivity", "--samples", "1"])
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
}
