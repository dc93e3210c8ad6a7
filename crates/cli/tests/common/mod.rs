//! What the CLI test files share: running the binary and the CLI's output
//! contracts (success with the standard error shown on failure; a failure
//! as one `error: …` line and an exit code).

// Each test file is its own crate and uses only some of these.
#![allow(dead_code)]

use std::path::Path;
use std::process::{Command, Output};

/// The small `ctcr sensitivity` study the tests run: 2 configurations, 64
/// samples, 10 resamples (seconds, not the paper's minutes).
pub const SMALL_SENSITIVITY: [&str; 7] = [
    "sensitivity",
    "--configs",
    "2",
    "--samples",
    "64",
    "--resamples",
    "10",
];

/// Rewrites a CSV file line by line into `dst` (`f` gets each line's index
/// and text; `None` drops the line).
pub fn rewrite(
    src: &Path,
    dst: std::path::PathBuf,
    f: impl Fn(usize, &str) -> Option<String>,
) -> std::path::PathBuf {
    let text = std::fs::read_to_string(src).unwrap();
    let lines: Vec<String> = text
        .lines()
        .enumerate()
        .filter_map(|(i, l)| f(i, l))
        .collect();
    std::fs::write(&dst, lines.join("\n") + "\n").unwrap();
    dst
}

/// Runs the `ctcr` binary built for these tests with `args`, to completion.
pub fn ctcr(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ctcr"))
        .args(args)
        .output()
        .expect("run ctcr")
}

/// Asserts that `out` is a success (showing its standard error if not) and
/// returns its standard output.
pub fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// [`ctcr`] that must succeed: its standard output.
pub fn ctcr_ok(args: &[&str]) -> String {
    ok(&ctcr(args))
}

/// The JSON file at `path`.
pub fn read_json(path: &Path) -> serde_json::Value {
    let text =
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{} is not JSON: {e}", path.display()))
}

/// The failure contract where other lines (warnings) may come first: exit
/// `code`, exactly one `error: …` line on standard error and no panic.
/// Returns that line.
pub fn error_line(out: &Output, code: i32) -> String {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(code), "stderr: {err}");
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(!err.contains("panicked"), "{err}");
    lines[0].to_string()
}

/// [`error_line`] that mentions `needle`.
pub fn one_error_line(out: &Output, code: i32, needle: &str) {
    let line = error_line(out, code);
    assert!(line.contains(needle), "expected '{needle}' in: {line}");
}

/// The strict failure contract: exit `code` and standard error is one
/// `error: …` line and nothing else. Returns that line.
pub fn sole_error_line(out: &Output, code: i32) -> String {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(code), "{err}");
    assert_eq!(err.lines().count(), 1, "one line: {err}");
    assert!(err.starts_with("error: "), "{err}");
    err.trim_end().to_string()
}

/// `ctcr simulate-recording` of `sensor` into `dir` with `seed`, then
/// `extra`; it must succeed. Returns the true home (deg) from its
/// `truth.json`.
pub fn simulate_recording(dir: &Path, sensor: &str, seed: &str, extra: &[&str]) -> f64 {
    let mut args = vec![
        "simulate-recording",
        "--sensor",
        sensor,
        "--out",
        dir.to_str().unwrap(),
        "--seed",
        seed,
    ];
    args.extend_from_slice(extra);
    ok(&ctcr(&args));
    read_json(&dir.join("truth.json"))["alpha_true_deg"]
        .as_f64()
        .unwrap()
}

/// `ctcr calibrate` of `sensor` from the `signal` and `joint` files, then
/// `extra`.
pub fn calibrate_csv(sensor: &str, signal: &Path, joint: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "calibrate",
        "--sensor",
        sensor,
        "--signal",
        signal.to_str().unwrap(),
        "--joint",
        joint.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    ctcr(&args)
}
