//! Accuracy against ground truth, honesty of the reported uncertainty and
//! efficiency against the Cramér–Rao bound, over 200 simulated runs per sensor.

mod common;

use common::*;
use ctcr_calib::{SensorKind, Settings};
use ctcr_sim::{SimError, TipSource};

struct Outcome {
    /// |α_c − truth| per run (deg).
    abs_err: Vec<f64>,
    /// RMS of error / reported std err.
    rms_z: f64,
    /// RMS error / RMS Cramér–Rao bound of α_c.
    efficiency: f64,
}

fn sweep(kind: SensorKind, seeds: u64) -> Outcome {
    let (mut z2, mut e2, mut b2) = (0.0, 0.0, 0.0);
    let mut abs_err = Vec::new();
    for seed in 0..seeds {
        let cfg = acceptance_config(kind, seed);
        let rec = record(&cfg, &mut circle(&cfg));
        let cal = run(&rec, kind).unwrap_or_else(|e| panic!("{kind} seed {seed}: {e}"));
        let err = cal.alpha_c_deg - rec.truth.alpha_true_deg;
        abs_err.push(err.abs());
        e2 += err * err;
        z2 += (err / cal.alpha_c_std_err_deg).powi(2);
        b2 += home_bound_var_rad2(&cal, &rec, kind)
            .to_degrees()
            .to_degrees();
    }
    let n = seeds as f64;
    Outcome {
        abs_err,
        rms_z: (z2 / n).sqrt(),
        efficiency: (e2 / n).sqrt() / (b2 / n).sqrt(),
    }
}

fn share_within(errs: &[f64], tol: f64) -> f64 {
    errs.iter().filter(|&&e| e <= tol).count() as f64 / errs.len() as f64
}

fn check(kind: SensorKind, tol_deg: f64) {
    let o = sweep(kind, 200);
    let share = share_within(&o.abs_err, tol_deg);
    assert!(
        share >= 0.99,
        "{kind}: only {:.1} % within {tol_deg}°",
        100.0 * share
    );
    assert!(
        (0.7..=1.4).contains(&o.rms_z),
        "{kind}: RMS(error/std err) = {:.3}",
        o.rms_z
    );
    assert!(
        o.efficiency <= 1.2,
        "{kind}: RMS error is {:.3}× the Cramér–Rao bound",
        o.efficiency
    );
}

#[test]
fn inductive_home_within_a_hundredth_of_a_degree_honestly_and_efficiently() {
    check(SensorKind::Inductive, 0.01);
}

#[test]
fn hall_home_within_two_hundredths_of_a_degree_honestly_and_efficiently() {
    check(SensorKind::Hall, 0.02);
}

#[test]
fn em_home_within_five_hundredths_of_a_degree_honestly_and_efficiently() {
    check(SensorKind::Em, 0.05);
}

/// A tip path that is not the paper's circle: an ellipse tilted out of the
/// x-y plane with a second harmonic, still mirror-symmetric about the y-z
/// plane as every CTCR is. The circle model is then only approximate.
struct DistortedPath {
    radius_m: f64,
}

impl TipSource for DistortedPath {
    fn tip_m(&mut self, phi: f64) -> Result<[f64; 3], SimError> {
        let r = self.radius_m;
        Ok([
            1.15 * r * phi.sin(),
            // Lowest point still −r at home, so the gap is the configured one.
            -r * phi.cos() - 0.08 * r * ((2.0 * phi).cos() - 1.0),
            0.2 * r * phi.cos(),
        ])
    }
}

#[test]
fn a_mirror_symmetric_non_circular_tip_path_is_calibrated_without_bias() {
    for kind in SensorKind::ALL {
        let (mut e2, mut n) = (0.0, 0.0);
        for seed in 0..40 {
            let cfg = acceptance_config(kind, 1000 + seed);
            let rec = record(
                &cfg,
                &mut DistortedPath {
                    radius_m: cfg.radius_mm * 1e-3,
                },
            );
            let cal = run(&rec, kind).unwrap_or_else(|e| panic!("{kind} seed {seed}: {e}"));
            e2 += (cal.alpha_c_deg - rec.truth.alpha_true_deg).powi(2);
            n += 1.0;
        }
        let rms = (e2 / n).sqrt();
        let limit = match kind {
            SensorKind::Inductive => 0.005,
            SensorKind::Hall => 0.01,
            SensorKind::Em => 0.03,
        };
        assert!(
            rms < limit,
            "{kind}: RMS error {rms:.5}° on a distorted path"
        );
    }
}

#[test]
fn latency_and_backlash_shift_the_passes_oppositely_and_cancel_in_the_mean() {
    let kind = SensorKind::Inductive;
    let mut cfg = acceptance_config(kind, 5);
    cfg.latency_s = 0.03;
    cfg.backlash_deg = 1.0;
    let rec = record(&cfg, &mut circle(&cfg));
    let cal = run(&rec, kind).unwrap();
    // Each pass lags by backlash/2 + speed·latency = 0.5° + 0.501°.
    let expect = 0.5 + 16.7 * 0.03;
    assert!(
        (cal.half_hysteresis_deg - expect).abs() < 0.01,
        "{}",
        cal.half_hysteresis_deg
    );
    assert!((cal.alpha_c_deg - rec.truth.alpha_true_deg).abs() < 0.005);
}

#[test]
fn a_known_signal_delay_can_be_corrected_on_the_sensor_clock() {
    let kind = SensorKind::Hall;
    let mut cfg = acceptance_config(kind, 9);
    cfg.latency_s = 0.03;
    cfg.backlash_deg = 0.0;
    let rec = record(&cfg, &mut circle(&cfg));
    let (j, s) = streams(&rec, kind);
    let mut settings = Settings::new(kind);
    settings.signal_delay_s = 0.03;
    let cal = ctcr_calib::calibrate(&j, &s, &settings).unwrap();
    // With the latency removed the two passes agree.
    assert!(
        cal.half_hysteresis_deg.abs() < 0.01,
        "{}",
        cal.half_hysteresis_deg
    );
}

#[test]
fn a_slow_em_tracker_with_about_eighty_samples_in_the_whole_recording_still_calibrates() {
    // ±30° at 16.7°/s with 1 s rests: ≈ 10.4 s at 128 ms ≈ 81 samples.
    let kind = SensorKind::Em;
    let mut z2 = 0.0;
    for seed in 0..20 {
        let mut cfg = acceptance_config(kind, 500 + seed);
        cfg.half_range_deg = Some(30.0);
        let rec = record(&cfg, &mut circle(&cfg));
        assert!(
            (70..=95).contains(&rec.signal.len()),
            "{} samples",
            rec.signal.len()
        );
        let cal = run(&rec, kind).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        z2 += ((cal.alpha_c_deg - rec.truth.alpha_true_deg) / cal.alpha_c_std_err_deg).powi(2);
    }
    let z = (z2 / 20.0).sqrt();
    assert!((0.5..=1.6).contains(&z), "RMS(error/std err) = {z:.2}");
}

#[test]
fn a_dipole_field_unlike_the_fit_model_still_gives_the_home_and_an_uncertainty_that_is_not_optimistic(
) {
    // The fit assumes the ring magnet's on-axis field; this Hall sensor sees
    // a point dipole, so the residuals carry a symmetric misfit. At 4.5 mm
    // the dipole's field (≈ 83 mT) stays inside the TLE493D's ±160 mT; at
    // the default 3 mm (≈ 280 mT) one axis saturates at the extremum, which
    // S-9 refuses (tests/saturation.rs).
    let kind = SensorKind::Hall;
    let (mut e2, mut z2) = (0.0, 0.0);
    for seed in 0..40 {
        let mut cfg = acceptance_config(kind, 2000 + seed);
        cfg.hall_dipole = true;
        cfg.gap_mm = 4.5;
        let rec = record(&cfg, &mut circle(&cfg));
        let cal = run(&rec, kind).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        let e = cal.alpha_c_deg - rec.truth.alpha_true_deg;
        e2 += e * e;
        z2 += (e / cal.alpha_c_std_err_deg).powi(2);
    }
    let (rms, z) = ((e2 / 40.0).sqrt(), (z2 / 40.0).sqrt());
    assert!(rms < 0.005, "RMS error {rms:.5}°");
    assert!(
        z <= 1.4,
        "the reported uncertainty must not be optimistic: RMS z = {z:.2}"
    );
}

#[test]
fn em_homes_reach_the_cramer_rao_bound_on_paper_like_recordings() {
    // 128 ms tracker, ±30° sweeps (≈ 27 samples per pass), latency and
    // backlash varying with the seed: both passes fitted as one, with the
    // tip path shared and its cos 2φ term only where significant, come
    // within 10 % of the per-pass circle model's bound, and say so
    // honestly in their standard errors.
    let kind = SensorKind::Em;
    let (mut r2, mut z2, mut n) = (0.0, 0.0, 0.0);
    for seed in 0..150 {
        let mut cfg = acceptance_config(kind, 7000 + seed);
        cfg.half_range_deg = Some(30.0);
        let rec = record(&cfg, &mut circle(&cfg));
        let cal = run(&rec, kind).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        let e = cal.alpha_c_deg - rec.truth.alpha_true_deg;
        r2 += (e / em_home_bound_deg(&cal, &rec, cfg.radius_mm)).powi(2);
        z2 += (e / cal.alpha_c_std_err_deg).powi(2);
        n += 1.0;
    }
    let (ratio, z) = ((r2 / n).sqrt(), (z2 / n).sqrt());
    assert!(ratio <= 1.1, "RMS(error / bound) {ratio:.3}");
    assert!((0.8..=1.25).contains(&z), "RMS(error / std err) {z:.3}");
}
