//! Mangled recordings never panic: every input gives Ok or a typed error,
//! and every Ok is a usable home.

mod common;

use common::*;
use ctcr_calib::{calibrate, io, SensorKind, Settings};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;

fn mangle(rng: &mut ChaCha8Rng, text: &str) -> Vec<u8> {
    let mut b = text.as_bytes().to_vec();
    match rng.gen_range(0..5) {
        0 => b.truncate(rng.gen_range(0..b.len())),
        1 => {
            for _ in 0..rng.gen_range(1..20) {
                let i = rng.gen_range(0..b.len());
                b[i] = rng.gen();
            }
        }
        2 => {
            // Delete a block of lines.
            let lines: Vec<&str> = text.lines().collect();
            let a = rng.gen_range(0..lines.len());
            let z = (a + rng.gen_range(1..400)).min(lines.len());
            b = [&lines[..a], &lines[z..]].concat().join("\n").into_bytes();
        }
        3 => {
            // Repeat a block of lines (duplicate timestamps, out of order).
            let lines: Vec<&str> = text.lines().collect();
            let a = rng.gen_range(1..lines.len());
            let z = (a + rng.gen_range(1..200)).min(lines.len());
            let mut v: Vec<&str> = lines.clone();
            v.extend_from_slice(&lines[a..z]);
            b = v.join("\n").into_bytes();
        }
        _ => b = (0..rng.gen_range(0..2000)).map(|_| rng.gen()).collect(),
    }
    b
}

#[test]
fn mangled_recordings_give_ok_or_a_typed_error_never_a_panic() {
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let mut oks = 0;
    for kind in SensorKind::ALL {
        let cfg = acceptance_config(kind, 1);
        let rec = record(&cfg, &mut circle(&cfg));
        let (joint_text, signal_text) = (rec.joint_csv(), rec.signal_csv());
        for _ in 0..150 {
            let (j, s) = if rng.gen_bool(0.5) {
                (
                    mangle(&mut rng, &joint_text),
                    signal_text.clone().into_bytes(),
                )
            } else {
                (
                    joint_text.clone().into_bytes(),
                    mangle(&mut rng, &signal_text),
                )
            };
            let joint = io::read_joint_bytes(Path::new("joint.csv"), &j);
            let signal = io::read_signal_bytes(Path::new("signal.csv"), &s, kind);
            if let (Ok(j), Ok(s)) = (joint, signal) {
                // Whatever the data, a result or an error, never a panic.
                if let Ok(c) = calibrate(&j.series, &s.series, &Settings::new(kind)) {
                    // An Ok is a home the robot can be sent to: a finite
                    // joint reading inside the swept range, with a finite,
                    // positive uncertainty.
                    let (lo, hi) = j
                        .series
                        .value
                        .iter()
                        .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
                    assert!(
                        c.alpha_c_deg.is_finite() && (lo..=hi).contains(&c.alpha_c_deg),
                        "{kind}: home {} outside the sweep {lo}..{hi}",
                        c.alpha_c_deg
                    );
                    assert!(
                        c.alpha_c_std_err_deg.is_finite() && c.alpha_c_std_err_deg > 0.0,
                        "{kind}: std err {}",
                        c.alpha_c_std_err_deg
                    );
                    oks += 1;
                }
            }
        }
    }
    // Many mangled recordings still calibrate: the assertions above ran.
    assert!(oks > 50, "only {oks} recordings calibrated");
}

/// The same reading, bit for bit, or the same error.
fn assert_same_reading(
    file: Result<io::Loaded, ctcr_calib::CalibError>,
    bytes: Result<io::Loaded, ctcr_calib::CalibError>,
    what: &str,
) {
    match (file, bytes) {
        (Ok(a), Ok(b)) => {
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&a.series.time_s), bits(&b.series.time_s), "{what}");
            assert_eq!(bits(&a.series.value), bits(&b.series.value), "{what}");
            assert_eq!(a.columns.len(), b.columns.len(), "{what}");
            for (x, y) in a.columns.iter().zip(&b.columns) {
                assert_eq!(bits(x), bits(y), "{what}");
            }
            assert_eq!(a.warnings, b.warnings, "{what}");
        }
        (Err(a), Err(b)) => assert_eq!(a.to_string(), b.to_string(), "{what}"),
        (a, b) => panic!(
            "{what}: from the file {:?}, from memory {:?}",
            a.err(),
            b.err()
        ),
    }
}

/// A mangled recording read from its file (in blocks) is read as from
/// its bytes in memory: the same series, raw columns and warnings bit for
/// bit, or the same error in the same words.
#[test]
fn mangled_files_read_as_their_bytes_do() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let dir = tempfile::tempdir().unwrap();
    let (joint_path, signal_path) = (dir.path().join("joint.csv"), dir.path().join("signal.csv"));
    for kind in SensorKind::ALL {
        let cfg = acceptance_config(kind, 1);
        let rec = record(&cfg, &mut circle(&cfg));
        let (joint_text, signal_text) = (rec.joint_csv(), rec.signal_csv());
        for k in 0..100 {
            // The first of each kind unmangled: the blocks' common case.
            let (j, s) = if k == 0 {
                (
                    joint_text.clone().into_bytes(),
                    signal_text.clone().into_bytes(),
                )
            } else {
                (
                    mangle(&mut rng, &joint_text),
                    mangle(&mut rng, &signal_text),
                )
            };
            std::fs::write(&joint_path, &j).unwrap();
            std::fs::write(&signal_path, &s).unwrap();
            assert_same_reading(
                io::read_joint(&joint_path),
                io::read_joint_bytes(&joint_path, &j),
                &format!("{kind} joint {k}"),
            );
            assert_same_reading(
                io::read_signal(&signal_path, kind),
                io::read_signal_bytes(&signal_path, &s, kind),
                &format!("{kind} signal {k}"),
            );
        }
    }
}
