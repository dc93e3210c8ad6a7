//! Recordings that allow no calibration give a typed error, never a panic.

mod common;

use common::*;
use ctcr_calib::{calibrate, CalibError, SensorKind, Settings, TimeSeries};

fn series(t: &[f64], v: &[f64]) -> TimeSeries {
    TimeSeries {
        time_s: t.to_vec(),
        value: v.to_vec(),
    }
}

fn good(kind: SensorKind) -> (TimeSeries, TimeSeries) {
    let cfg = acceptance_config(kind, 3);
    streams(&record(&cfg, &mut circle(&cfg)), kind)
}

#[test]
fn constant_signal_is_reported_as_no_calibration() {
    let (j, s) = good(SensorKind::Inductive);
    let flat = series(&s.time_s, &vec![1.25; s.len()]);
    let e = calibrate(&j, &flat, &Settings::new(SensorKind::Inductive)).unwrap_err();
    assert!(matches!(e, CalibError::ConstantSignal), "{e}");
    assert!(!e.is_input_error());
}

#[test]
fn streams_on_different_clocks_are_unusable_input() {
    let (j, s) = good(SensorKind::Em);
    let shifted = series(
        &s.time_s.iter().map(|t| t + 1e4).collect::<Vec<_>>(),
        &s.value,
    );
    let e = calibrate(&j, &shifted, &Settings::new(SensorKind::Em)).unwrap_err();
    assert!(matches!(e, CalibError::NoOverlap { .. }), "{e}");
    assert!(e.is_input_error());
}

#[test]
fn a_recording_with_only_one_pass_is_refused() {
    let (j, s) = good(SensorKind::Hall);
    // Cut both streams where the far end is reached.
    let far = j.value.iter().cloned().fold(f64::MIN, f64::max);
    let t_cut = j.time_s[j.value.iter().position(|&a| a >= far - 1e-9).unwrap()] + 0.5;
    let keep = |x: &TimeSeries| {
        let n = x.time_s.partition_point(|&t| t <= t_cut);
        series(&x.time_s[..n], &x.value[..n])
    };
    let e = calibrate(&keep(&j), &keep(&s), &Settings::new(SensorKind::Hall)).unwrap_err();
    assert!(matches!(e, CalibError::OnePass), "{e}");
}

#[test]
fn a_joint_that_never_moves_is_refused() {
    let (j, s) = good(SensorKind::Inductive);
    let still = series(&j.time_s, &vec![0.0; j.len()]);
    let e = calibrate(&still, &s, &Settings::new(SensorKind::Inductive)).unwrap_err();
    assert!(matches!(e, CalibError::NoMotion { .. }), "{e}");
}

#[test]
fn a_sweep_that_misses_the_home_has_no_extremum() {
    // Home 40° beyond a ±30° sweep: the EM signal is monotonic in each pass.
    let kind = SensorKind::Em;
    let mut cfg = acceptance_config(kind, 4);
    cfg.true_home_deg = Some(70.0);
    cfg.half_range_deg = Some(30.0);
    let (j, s) = streams(&record(&cfg, &mut circle(&cfg)), kind);
    let e = calibrate(&j, &s, &Settings::new(kind)).unwrap_err();
    assert!(!e.is_input_error(), "{e}");
}

#[test]
fn pure_noise_gives_an_error_not_a_home() {
    let (j, s) = good(SensorKind::Hall);
    let mut x = 12345u64;
    let noise: Vec<f64> = (0..s.len())
        .map(|_| {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (x >> 11) as f64 / (1u64 << 53) as f64
        })
        .collect();
    let r = calibrate(
        &j,
        &series(&s.time_s, &noise),
        &Settings::new(SensorKind::Hall),
    );
    assert!(
        r.is_err(),
        "a home from noise: {:?}",
        r.map(|c| c.alpha_c_deg)
    );
}

#[test]
fn too_few_samples_are_unusable_input() {
    let (j, _) = good(SensorKind::Inductive);
    let s = series(&[j.time_s[10], j.time_s[20]], &[1.0, 2.0]);
    let e = calibrate(&j, &s, &Settings::new(SensorKind::Inductive)).unwrap_err();
    assert!(e.is_input_error(), "{e}");
}

#[test]
fn shuffled_rows_and_duplicate_timestamps_are_repaired_with_warnings() {
    let kind = SensorKind::Inductive;
    let cfg = acceptance_config(kind, 8);
    let rec = record(&cfg, &mut circle(&cfg));
    let text = rec.signal_csv();
    let mut lines: Vec<&str> = text.lines().collect();
    let body = &mut lines[1..];
    body.swap(100, 200);
    body.swap(1000, 1500);
    let dup = body[300].to_string();
    let mut out = lines.join("\n");
    out.push('\n');
    out.push_str(&dup);
    out.push('\n');
    let loaded =
        ctcr_calib::io::read_signal_bytes(std::path::Path::new("s.csv"), out.as_bytes(), kind)
            .unwrap();
    assert_eq!(loaded.warnings.len(), 2, "{:?}", loaded.warnings);
    let (j, clean) = streams(&rec, kind);
    assert_eq!(loaded.series, clean);
    let cal = calibrate(&j, &loaded.series, &Settings::new(kind)).unwrap();
    assert!((cal.alpha_c_deg - rec.truth.alpha_true_deg).abs() < 0.01);
}
