//! The workflow S-1..S-12 on the simulated bench, against ground truth.

use std::sync::atomic::AtomicBool;

use ctcr_bench::simulated::{plan_settings, run_simulated};
use ctcr_bench::{BenchFile, Session};
use ctcr_devices::DeviceError;
use ctcr_model::{Robot, PAPER_ROBOT_TOML};
use ctcr_sensors::SensorKind;
use ctcr_sim::bench::BenchConfig;
use ctcr_workflow::{plan, reprocess, SessionResult, WorkflowError};
use rayon::prelude::*;

fn run(cfg: &BenchConfig, dir: &std::path::Path) -> Result<SessionResult, WorkflowError> {
    let session = Session::simulated(&Robot::paper(), PAPER_ROBOT_TOML, cfg, dir);
    run_simulated(&session, &AtomicBool::new(false), &mut |_| {})
}

fn bench(cfg: &BenchConfig) -> BenchFile {
    BenchFile {
        sim: cfg.clone(),
        ..BenchFile::default()
    }
}

fn config(sensor: SensorKind, seed: u64) -> BenchConfig {
    BenchConfig {
        sensor,
        seed,
        ..BenchConfig::default()
    }
}

/// Over 20 seeds: every run calibrates all three tubes, and the reported
/// uncertainty is honest per tube: RMS(error / std err) in [0.6, 1.6].
fn twenty_seeds(sensor: SensorKind) -> Vec<Vec<(f64, f64)>> {
    let tmp = tempfile::tempdir().unwrap();
    (0..20u64)
        .into_par_iter()
        .map(|seed| {
            let r = run(&config(sensor, seed), &tmp.path().join(format!("s{seed}")))
                .unwrap_or_else(|e| panic!("{sensor} seed {seed}: {e}"));
            assert_eq!(r.tubes.len(), 3);
            r.tubes
                .iter()
                .map(|t| (t.error_deg.unwrap(), t.alpha_c_std_err_deg))
                .collect()
        })
        .collect()
}

fn check_honest(sensor: SensorKind) {
    let runs = twenty_seeds(sensor);
    for tube in 0..3 {
        let z = (runs
            .iter()
            .map(|r| (r[tube].0 / r[tube].1).powi(2))
            .sum::<f64>()
            / runs.len() as f64)
            .sqrt();
        assert!(
            (0.6..=1.6).contains(&z),
            "{sensor} tube {}: RMS(error/std err) = {z:.2}",
            tube + 1
        );
    }
}

#[test]
fn inductive_runs_are_accurate_and_honest_over_twenty_seeds() {
    check_honest(SensorKind::Inductive);
}

#[test]
fn hall_runs_are_accurate_and_honest_over_twenty_seeds() {
    check_honest(SensorKind::Hall);
}

#[test]
fn em_runs_are_accurate_and_honest_over_twenty_seeds() {
    check_honest(SensorKind::Em);
}

#[test]
fn a_session_folder_holds_the_raw_data_and_reprocesses_identically() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("session");
    let r = run(&config(SensorKind::Em, 7), &dir).unwrap();
    for t in 1..=3 {
        for f in [
            "joint.csv",
            "signal.csv",
            "from-above/joint.csv",
            "round1/signal.csv",
        ] {
            assert!(dir.join(format!("tube{t}/{f}")).exists(), "tube{t}/{f}");
        }
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("result.json")).unwrap()).unwrap();
    assert_eq!(json["sensor"], "em");
    assert_eq!(json["seed"], 7);
    for (k, t) in json["tubes"].as_array().unwrap().iter().enumerate() {
        assert_eq!(t["tube"], k + 1);
        let e = t["alpha_c_deg"].as_f64().unwrap() - t["true_home_deg"].as_f64().unwrap();
        assert!((e - t["error_deg"].as_f64().unwrap()).abs() < 1e-12);
        assert!(t["alpha_c_std_err_deg"].as_f64().unwrap() > 0.0);
    }
    let again = reprocess(&dir).unwrap();
    assert_eq!(
        again
            .tubes
            .iter()
            .map(|t| t.alpha_c_deg)
            .collect::<Vec<_>>(),
        r.tubes.iter().map(|t| t.alpha_c_deg).collect::<Vec<_>>()
    );
}

#[test]
fn a_sensor_that_stops_delivering_mid_sweep_ends_the_run_with_its_data_on_disk() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("session");
    let mut cfg = config(SensorKind::Inductive, 3);
    // The first S-7 starts after the retraction and S-6 moves (~25 s).
    cfg.sensor_dropout_at_s = Some(32.0);
    let e = run(&cfg, &dir).unwrap_err();
    assert!(
        matches!(e, WorkflowError::Device(DeviceError::Timeout { .. })),
        "{e}"
    );
    let joint = std::fs::read_to_string(dir.join("tube1/round1/joint.csv")).unwrap();
    let signal = std::fs::read_to_string(dir.join("tube1/round1/signal.csv")).unwrap();
    assert!(
        joint.lines().count() > 100 && signal.lines().count() > 100,
        "recorded data kept"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("result.json")).unwrap()).unwrap();
    assert!(json["error"].as_str().unwrap().contains("timed out"));
}

#[test]
fn a_plan_that_leaves_the_joint_limits_is_refused_before_anything_moves() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("session");
    let cfg = config(SensorKind::Hall, 1);
    let robot = Robot::paper();
    let mut p = plan(&robot, &plan_settings(&bench(&cfg)).unwrap()).unwrap();
    p.tubes[1].alpha_end_deg = cfg.alpha_limit_deg + 10.0;
    let session = Session {
        plan: Some(p),
        ..Session::simulated(&robot, PAPER_ROBOT_TOML, &cfg, &dir)
    };
    let e = run_simulated(&session, &AtomicBool::new(false), &mut |_| {}).unwrap_err();
    assert!(e.to_string().contains("rotation limit"), "{e}");
    assert!(!dir.join("tube1").exists(), "nothing was recorded");
}

#[test]
fn the_planned_sweeps_stay_within_the_limits_and_clear_of_snapping() {
    for sensor in SensorKind::ALL {
        let mut cfg = config(sensor, 1);
        cfg.alpha_limit_deg = 50.0;
        let p = plan(&Robot::paper(), &plan_settings(&bench(&cfg)).unwrap()).unwrap();
        for t in &p.tubes {
            assert!(
                t.alpha_start_deg >= -45.0 && t.alpha_end_deg <= 45.0,
                "{sensor}: {t:?}"
            );
            assert!(t.min_singular_value > 0.05);
            assert!(
                t.tip_radius_mm >= 3.0,
                "{sensor} tube {}: radius {}",
                t.tube,
                t.tip_radius_mm
            );
        }
    }
}

#[test]
fn a_sensor_pose_fixed_in_the_bench_file_is_used_and_a_bad_one_is_flagged() {
    let robot = Robot::paper();
    let auto = plan(
        &robot,
        &plan_settings(&bench(&config(SensorKind::Hall, 1))).unwrap(),
    )
    .unwrap();
    // Put the sensor where the planner would for tube 1: fine for tube 1 only.
    let pose = auto.tubes[0].sensor_pose.position_mm;
    let cfg = BenchConfig {
        sensor_pose_mm: Some(pose),
        ..config(SensorKind::Hall, 1)
    };
    let fixed = plan(&robot, &plan_settings(&bench(&cfg)).unwrap()).unwrap();
    assert!(fixed.common_sensor_pose);
    assert!(fixed
        .tubes
        .iter()
        .all(|t| t.sensor_pose.position_mm == pose));
    assert!(
        fixed
            .notes
            .iter()
            .any(|n| n.contains("tube 2") && n.contains("fixed pose")),
        "{:?}",
        fixed.notes
    );
    assert!(
        !fixed.notes.iter().any(|n| n.contains("tube 1:")),
        "{:?}",
        fixed.notes
    );
}

#[test]
fn a_session_that_ended_early_reprocesses_what_it_recorded() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("session");
    let mut cfg = config(SensorKind::Em, 5);
    // The sensor dies during round 1, after tube 1's recording.
    cfg.sensor_dropout_at_s = Some(70.0);
    let e = run(&cfg, &dir).unwrap_err();
    assert!(e.to_string().contains("timed out"), "{e}");
    // The tube whose recording was cut short is the last one started.
    let cut = (1..=3)
        .rev()
        .find(|t| dir.join(format!("tube{t}/round1/joint.csv")).exists())
        .unwrap();
    assert!(cut >= 2, "the dropout must come after tube 1's recording");
    let r = reprocess(&dir).unwrap();
    assert_eq!(
        r.tubes.len(),
        cut - 1,
        "every tube before the cut one is calibrated"
    );
    for t in &r.tubes {
        assert_eq!(t.recordings[0].folder, "round1");
        assert!(t.error_deg.unwrap().abs() < 0.5);
    }
    assert!(
        r.error
            .as_deref()
            .unwrap_or("")
            .contains(&format!("tube {cut}")),
        "{:?}",
        r.error
    );
}
