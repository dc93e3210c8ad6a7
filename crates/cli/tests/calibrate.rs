//! `ctcr calibrate` and `ctcr simulate-recording` as a user runs them.

use std::path::{Path, PathBuf};
use std::process::Output;

mod common;
use common::{calibrate_csv, ctcr, one_error_line, read_json, simulate_recording};

/// A simulated recording in `dir`; its true home (deg).
fn simulate(dir: &Path, sensor: &str, seed: &str) -> f64 {
    simulate_recording(dir, sensor, seed, &[])
}

/// `ctcr calibrate` of `signal` against the recording's joint.csv in `dir`.
fn calibrate(dir: &Path, sensor: &str, signal: &Path, extra: &[&str]) -> Output {
    calibrate_csv(sensor, signal, &dir.join("joint.csv"), extra)
}

#[test]
fn every_sensor_round_trips_through_the_cli_with_the_json_contract() {
    let tmp = tempfile::tempdir().unwrap();
    for sensor in ["inductive", "hall", "em"] {
        let dir = tmp.path().join(sensor);
        let truth = simulate(&dir, sensor, "21");
        let json = dir.join("result.json");
        let plot = dir.join("fit.svg");
        let out = calibrate(
            &dir,
            sensor,
            &dir.join("signal.csv"),
            &[
                "--json",
                json.to_str().unwrap(),
                "--plot",
                plot.to_str().unwrap(),
            ],
        );
        assert!(
            out.status.success(),
            "{sensor}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(String::from_utf8_lossy(&out.stdout).contains("alpha_c"));
        let v: serde_json::Value = read_json(&json);
        for key in [
            "alpha_c_deg",
            "alpha_cl_deg",
            "alpha_cr_deg",
            "alpha_c_std_err_deg",
        ] {
            assert!(v[key].is_f64(), "{sensor}: {key} missing");
        }
        let home = v["alpha_c_deg"].as_f64().unwrap();
        let tol = if sensor == "em" { 0.05 } else { 0.02 };
        assert!((home - truth).abs() < tol, "{sensor}: {home} vs {truth}");
        // α_c is the mean of the two pass extrema.
        let mean =
            0.5 * (v["alpha_cl_deg"].as_f64().unwrap() + v["alpha_cr_deg"].as_f64().unwrap());
        assert!((home - mean).abs() < 1e-12);
        // segments_s: four increasing times in the input (epoch) clock.
        let seg: Vec<f64> = v["segments_s"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        assert_eq!(seg.len(), 4);
        assert!(
            seg.windows(2).all(|w| w[0] < w[1]) && seg[0] > 1.6e9,
            "{seg:?}"
        );
        // The segmentation's 15 coefficients of eq. 4 stay a list, in the
        // documented order (t_C first).
        let coeffs = v["segmentation"]["params"].as_array().unwrap();
        assert_eq!(coeffs.len(), 15);
        assert!(coeffs.iter().all(|c| c.is_f64()));
        for pass in v["passes"].as_array().unwrap() {
            assert!(pass["fit"]["residual_rms"].is_f64());
            assert!(pass["fit"]["iterations"].is_u64());
            assert!(pass["fit"]["termination"].is_string());
        }
        let svg = std::fs::read_to_string(&plot).unwrap();
        assert!(
            svg.starts_with("<svg") && svg.contains("polyline"),
            "{sensor}: not an SVG plot"
        );
    }
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

#[test]
fn unusable_files_exit_2_with_one_error_line() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    simulate(dir, "inductive", "2");
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        (
            "semicolon.csv",
            b"time_s;value\n0;1\n1;2\n".to_vec(),
            "semicolon",
        ),
        (
            "garbage.csv",
            vec![0x89, 0x50, 0x4e, 0x47, 0x00, 0xff, 0x13, 0x37],
            "not a readable text CSV",
        ),
        (
            "missing.csv",
            b"time_s,volts\n0,1\n".to_vec(),
            "no column 'value'",
        ),
        (
            "nan.csv",
            b"time_s,value\n0,1\n0.1,nan\n0.2,1\n".to_vec(),
            "line 3",
        ),
        ("empty.csv", b"".to_vec(), "empty"),
    ];
    for (name, bytes, needle) in cases {
        let p = write(dir, name, &bytes);
        let out = calibrate(dir, "inductive", &p, &[]);
        one_error_line(&out, 2, needle);
    }
    let out = calibrate(dir, "inductive", &dir.join("does-not-exist.csv"), &[]);
    one_error_line(&out, 2, "cannot read");
}

#[test]
fn data_that_allows_no_calibration_exits_1() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    simulate(dir, "inductive", "2");
    let text = std::fs::read_to_string(dir.join("signal.csv")).unwrap();
    let flat: String = text
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if i == 0 {
                l.to_string()
            } else {
                format!("{},1.5", l.split(',').next().unwrap())
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    let p = write(dir, "flat.csv", flat.as_bytes());
    one_error_line(&calibrate(dir, "inductive", &p, &[]), 1, "constant");
}

#[test]
fn a_truncated_last_line_is_repaired_with_a_warning() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    simulate(dir, "hall", "5");
    let mut text = std::fs::read_to_string(dir.join("signal.csv")).unwrap();
    text.push_str("1700000099.1,0.1");
    let p = write(dir, "truncated.csv", text.as_bytes());
    let out = calibrate(dir, "hall", &p, &[]);
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("warning: "));
}

#[test]
fn bad_flags_exit_2() {
    let out = ctcr(&[
        "calibrate",
        "--sensor",
        "sonar",
        "--signal",
        "a",
        "--joint",
        "b",
    ]);
    assert_eq!(out.status.code(), Some(2));
}

/// clap reads `nan` and `inf` as numbers: a delay that is not finite is
/// refused by name before any file is read (the library's own check names
/// the quantity, not the flag), and `--json` still records the failure.
#[test]
fn a_signal_delay_that_is_not_finite_is_refused_by_its_flag() {
    let dir = tempfile::tempdir().unwrap();
    simulate_recording(dir.path(), "inductive", "3", &[]);
    let (signal, joint) = (dir.path().join("signal.csv"), dir.path().join("joint.csv"));
    let json = dir.path().join("failed.json");
    for delay in [
        "--signal-delay-s=nan",
        "--signal-delay-s=inf",
        "--signal-delay-s=-inf",
    ] {
        let out = calibrate_csv(
            "inductive",
            &signal,
            &joint,
            &[delay, "--json", json.to_str().unwrap()],
        );
        let needle = "--signal-delay-s must be a finite number of seconds";
        one_error_line(&out, 2, needle);
        let written = read_json(&json);
        assert_eq!(written["exit_status"], 2, "{delay}: {written}");
        assert!(
            written["error"].as_str().unwrap().contains(needle),
            "{delay}: {written}"
        );
        std::fs::remove_file(&json).unwrap();
    }
}

/// `build.rs` links `ctcr` position-dependent on Linux with glibc (no
/// relocations for the loader to apply at each start): its ELF header says
/// ET_EXEC (2), not ET_DYN (3), unless the build asked for `CTCR_PIE` or
/// is static.
#[cfg(all(
    target_os = "linux",
    target_env = "gnu",
    not(target_feature = "crt-static")
))]
#[test]
fn the_binary_is_linked_position_dependent() {
    use std::io::Read;
    let mut bytes = [0u8; 18];
    std::fs::File::open(env!("CARGO_BIN_EXE_ctcr"))
        .and_then(|mut f| f.read_exact(&mut bytes))
        .unwrap();
    assert_eq!(&bytes[..4], b"\x7fELF");
    // EI_DATA: 1 little-endian, 2 big-endian.
    let e_type = match bytes[5] {
        1 => u16::from_le_bytes([bytes[16], bytes[17]]),
        _ => u16::from_be_bytes([bytes[16], bytes[17]]),
    };
    let expected = if option_env!("CTCR_PIE").is_some() {
        3
    } else {
        2
    };
    assert_eq!(e_type, expected, "ELF type of the ctcr binary");
}
