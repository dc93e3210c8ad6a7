//! S-9's saturation: constant runs at the sensor's limits are removed on a
//! flank (with a warning that counts them) and refuse the pass at the
//! extremum, with advice; the other S-9/S-10 plausibility warnings.

mod common;

use common::*;
use ctcr_calib::{
    calibrate_loaded, io, CalibError, CalibFailure, Calibration, Place, SensorKind, Settings,
};
use ctcr_sim::{Recording, RecordingConfig};
use std::path::Path;

fn loaded(rec: &Recording, kind: SensorKind) -> (io::Loaded, io::Loaded) {
    let j = io::read_joint_bytes(Path::new("joint.csv"), rec.joint_csv().as_bytes()).unwrap();
    let s =
        io::read_signal_bytes(Path::new("signal.csv"), rec.signal_csv().as_bytes(), kind).unwrap();
    (j, s)
}

fn cal(cfg: &RecordingConfig) -> (Result<Calibration, CalibFailure>, Recording) {
    let rec = record(cfg, &mut circle(cfg));
    let (j, s) = loaded(&rec, cfg.sensor);
    (calibrate_loaded(&j, &s, &Settings::new(cfg.sensor)), rec)
}

#[test]
fn recordings_inside_the_sensor_range_show_no_saturation_and_no_warning() {
    for kind in SensorKind::ALL {
        for seed in 0..8 {
            let cfg = acceptance_config(kind, 300 + seed);
            let c = cal(&cfg)
                .0
                .unwrap_or_else(|f| panic!("{kind} seed {seed}: {}", f.error));
            assert!(
                c.saturation.is_empty(),
                "{kind} seed {seed}: {:?}",
                c.saturation
            );
            assert!(
                c.warnings.is_empty(),
                "{kind} seed {seed}: {:?}",
                c.warnings
            );
            assert!(c.rest_noise.is_some_and(|n| n > 0.0), "{kind}: rest noise");
        }
    }
}

#[test]
fn an_extremum_clipped_by_the_readout_refuses_the_pass_with_advice() {
    // The inductive minimum (≈ 0.55 V at the home) clipped at 0.7 V.
    for seed in 0..4 {
        let mut cfg = acceptance_config(SensorKind::Inductive, 10 + seed);
        cfg.clip = Some([0.7, 3.3]);
        let f = cal(&cfg).0.expect_err("a clipped extremum must be refused");
        match &f.error {
            CalibError::SaturatedExtremum {
                pass,
                samples,
                level,
                advice,
                ..
            } => {
                assert_eq!(*pass, 1);
                assert!(*samples > 100, "{samples}");
                assert_eq!(*level, 0.7);
                assert!(advice.contains("farther"), "{advice}");
            }
            e => panic!("seed {seed}: {e}"),
        }
        assert!(!f.error.is_input_error(), "data was read: exit 1");
        // The diagnostics keep what was found.
        let d = &f.diagnostics;
        assert_eq!(d.saturation.len(), 1);
        assert_eq!(d.saturation[0].place, Place::Extremum);
        assert!(d.segments_s.is_some() && d.motion.is_some());
    }
}

#[test]
fn a_hall_axis_at_full_scale_at_the_home_is_refused_with_the_distance_to_move() {
    // At a 1.5 mm gap the field at the home (≈ 199 mT along y) exceeds the
    // TLE493D's ±160 mT: by sits at 160 while the magnitude still varies.
    for seed in 0..3 {
        let mut cfg = acceptance_config(SensorKind::Hall, 20 + seed);
        cfg.gap_mm = 1.5;
        let f = cal(&cfg).0.expect_err("a saturated axis must be refused");
        let msg = f.error.to_string();
        assert!(
            matches!(f.error, CalibError::SaturatedExtremum { .. }),
            "{msg}"
        );
        // About 0.5..1.5 mm farther keeps 199 mT below 160 mT (B(2.3 mm) ≈ 140 mT).
        let mm: f64 = msg
            .split("move the sensor about ")
            .nth(1)
            .and_then(|r| r.split(" mm").next())
            .and_then(|x| x.parse().ok())
            .unwrap_or_else(|| panic!("no distance in: {msg}"));
        assert!((0.3..=2.0).contains(&mm), "{mm} mm: {msg}");
    }
}

#[test]
fn the_same_hall_recording_farther_away_calibrates() {
    let mut cfg = acceptance_config(SensorKind::Hall, 20);
    cfg.gap_mm = 2.5;
    let (c, rec) = cal(&cfg);
    let c = c.unwrap_or_else(|f| panic!("{}", f.error));
    assert!(c.saturation.is_empty());
    assert!((c.alpha_c_deg - rec.truth.alpha_true_deg).abs() < 0.02);
}

#[test]
fn flanks_clipped_at_the_rest_level_are_removed_and_counted_without_bias() {
    // The inductive signal clipped at 2.0 V: the rests and the flanks sit there.
    for seed in 0..4 {
        let mut cfg = acceptance_config(SensorKind::Inductive, 40 + seed);
        cfg.clip = Some([0.0, 2.0]);
        let (c, rec) = cal(&cfg);
        let c = c.unwrap_or_else(|f| panic!("seed {seed}: {}", f.error));
        assert_eq!(c.saturation.len(), 2, "{:?}", c.saturation);
        for (k, s) in c.saturation.iter().enumerate() {
            assert_eq!((s.pass, s.place, s.level), (k + 1, Place::Flank, 2.0));
            assert!(s.samples > 10, "{s:?}");
            assert!(
                c.warnings[k].contains(&format!("removed {} samples", s.samples)),
                "{:?}",
                c.warnings
            );
        }
        // No removed sample is used by the fit.
        for p in &c.passes {
            assert!(p.value.iter().all(|&v| v < 2.0));
        }
        assert!(
            (c.alpha_c_deg - rec.truth.alpha_true_deg).abs() < 0.01,
            "seed {seed}: {} vs {}",
            c.alpha_c_deg,
            rec.truth.alpha_true_deg
        );
    }
}

#[test]
fn a_noiseless_quantised_flat_top_is_not_mistaken_for_saturation() {
    // Without noise the ADC holds one code over the top of the inductive
    // dip: a flat run at the extremum that the refit finds natural.
    for seed in 0..4 {
        let mut cfg = acceptance_config(SensorKind::Inductive, 60 + seed);
        cfg.noise = Some(0.0);
        let (c, rec) = cal(&cfg);
        let c = c.unwrap_or_else(|f| panic!("seed {seed}: {}", f.error));
        assert!(c.saturation.iter().all(|s| s.place == Place::Flank));
        assert!((c.alpha_c_deg - rec.truth.alpha_true_deg).abs() < 0.01);
    }
}

#[test]
fn a_lag_over_two_degrees_is_flagged_as_a_possible_clock_offset() {
    // 0.2 s latency at 16.7 °/s: 3.3° per direction.
    let mut cfg = acceptance_config(SensorKind::Inductive, 70);
    cfg.latency_s = 0.2;
    let c = cal(&cfg).0.unwrap_or_else(|f| panic!("{}", f.error));
    assert!(c.half_hysteresis_deg.abs() > 2.0);
    assert!(
        c.warnings.iter().any(|w| w.contains("clock")),
        "{:?}",
        c.warnings
    );
}

#[test]
fn a_joint_sweep_in_radians_is_flagged() {
    // ±25°: 50° of sweep, 0.87 when written in radians.
    let mut cfg = acceptance_config(SensorKind::Hall, 71);
    cfg.half_range_deg = Some(25.0);
    let rec = record(&cfg, &mut circle(&cfg));
    let (mut j, s) = loaded(&rec, SensorKind::Hall);
    j.series.value.iter_mut().for_each(|a| *a = a.to_radians());
    let warnings = match calibrate_loaded(&j, &s, &Settings::new(SensorKind::Hall)) {
        Ok(c) => c.warnings,
        Err(f) => f.diagnostics.warnings,
    };
    assert!(
        warnings.iter().any(|w| w.contains("radians")),
        "{warnings:?}"
    );
}

#[test]
fn residuals_far_above_the_rest_noise_are_flagged_as_a_model_misfit() {
    // A vibration during the passes only: ±10 noise σ, alternating.
    let cfg = acceptance_config(SensorKind::Inductive, 72);
    let rec = record(&cfg, &mut circle(&cfg));
    let (j, mut s) = loaded(&rec, SensorKind::Inductive);
    let clean = calibrate_loaded(&j, &s, &Settings::new(SensorKind::Inductive)).unwrap();
    assert!(clean.warnings.is_empty(), "{:?}", clean.warnings);
    let m = clean.motion;
    let moving = |t: f64| {
        (m.pass1_start_s..=m.pass1_end_s).contains(&t)
            || (m.pass2_start_s..=m.pass2_end_s).contains(&t)
    };
    for (k, (t, v)) in s.series.time_s.iter().zip(&mut s.series.value).enumerate() {
        if moving(*t) {
            *v += if k % 2 == 0 { 0.02 } else { -0.02 };
        }
    }
    let c = calibrate_loaded(&j, &s, &Settings::new(SensorKind::Inductive))
        .unwrap_or_else(|f| panic!("{}", f.error));
    assert!(
        c.warnings
            .iter()
            .filter(|w| w.contains("noise in the rests"))
            .count()
            == 2,
        "{:?}",
        c.warnings
    );
}
