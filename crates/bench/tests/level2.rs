//! Level 2 on the simulated bench: after the rotational homes the robot is
//! driven through designed configurations, the EM tracker records the tip,
//! and identification on those poses recovers the simulated true robot.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};

use ctcr_bench::session::{Level2Request, TRUE_ROBOT_FILE};
use ctcr_bench::simulated::run_simulated;
use ctcr_bench::Session;
use ctcr_level2::{
    design, effective_offsets_mm, identify, read_poses, rms, tip_errors_mm, IdentifyOptions,
    ParamSet, Pose, Registration,
};
use ctcr_model::{Joints, Robot, PAPER_ROBOT_TOML};
use ctcr_sensors::SensorKind;
use ctcr_sim::bench::BenchConfig;
use ctcr_workflow::layout::SessionLayout;
use ctcr_workflow::{Step, WorkflowError};

const PARAMS: &str = "offsets,curvatures,stiffness";

/// The paper's EM bench (0.04 mm per axis, 0.5° backlash, 10 ms latency)
/// simulating a true robot drawn from `seed`.
fn em_bench(seed: u64) -> BenchConfig {
    BenchConfig {
        sensor: SensorKind::Em,
        seed,
        true_robot_seed: Some(seed),
        ..BenchConfig::default()
    }
}

/// `count` configurations designed on the nominal robot for `PARAMS`,
/// within the rotation range `ctcr run --level2` uses.
fn designed(count: usize) -> Vec<Joints> {
    let nominal = Robot::paper();
    let set = ParamSet::parse(PARAMS, &nominal).unwrap();
    let bench = ctcr_bench::BenchFile {
        sim: em_bench(1),
        ..ctcr_bench::BenchFile::default()
    };
    let options = ctcr_bench::session::level2_design_options(&bench);
    design(&nominal, &set, count, &options).unwrap().configs
}

fn session(cfg: &BenchConfig, dir: &Path, configs: Vec<Joints>) -> Session {
    let mut s = Session::simulated(&Robot::paper(), PAPER_ROBOT_TOML, cfg, dir);
    s.level2 = Some(Level2Request::new(configs));
    s
}

fn poses(dir: &Path) -> Vec<Pose> {
    let path = SessionLayout::new(dir, 3).level2_poses();
    read_poses(std::fs::File::open(path).unwrap(), 3).unwrap()
}

/// The targets on the paper robot with 60 designed configurations:
/// κ within 1 % and the β offsets (as the nominal geometry must carry
/// them) within 0.1 mm of the truth, and the tip error on held-out
/// configurations from the nominal model's millimetre down to ≤ 3× the
/// tracker noise. Two true robots.
#[test]
fn run_level2_recovers_the_true_robot_on_the_simulated_bench() {
    let configs = designed(60);
    let nominal = Robot::paper();
    let set = ParamSet::parse(PARAMS, &nominal).unwrap();
    for seed in [3u64, 8] {
        let tmp = tempfile::tempdir().unwrap();
        let cfg = em_bench(seed);
        let result = run_simulated(
            &session(&cfg, tmp.path(), configs.clone()),
            &AtomicBool::new(false),
            &mut |_| {},
        )
        .unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        assert!(result.complete, "seed {seed}: the rotational homes settle");
        let truth_text =
            std::fs::read_to_string(tmp.path().join("level2").join(TRUE_ROBOT_FILE)).unwrap();
        let truth = Robot::from_toml_str(&truth_text).unwrap();
        assert_ne!(
            truth, nominal,
            "the bench simulates a robot unlike the file"
        );
        let all = poses(tmp.path());
        assert_eq!(all.len(), 60);
        // Every fourth pose held out, scored only.
        let pick = |held_out: bool| -> Vec<Pose> {
            all.iter()
                .enumerate()
                .filter(|(k, _)| (k % 4 == 3) == held_out)
                .map(|(_, p)| p.clone())
                .collect()
        };
        let (held, fit) = (pick(true), pick(false));
        let id = identify(&nominal, &set, &fit, &IdentifyOptions::default()).unwrap();
        let offsets = effective_offsets_mm(&nominal, &truth);
        for (i, t) in truth.tubes.iter().enumerate() {
            let name = format!("tube{}.kappa_per_m", i + 1);
            let k = id.params.iter().find(|p| p.name == name).unwrap().value;
            let rel = (k - t.kappa_per_m).abs() / t.kappa_per_m;
            assert!(
                rel < 0.01,
                "seed {seed} {name}: {k} vs true {}",
                t.kappa_per_m
            );
            let name = format!("tube{}.beta_offset_mm", i + 1);
            let b = id.params.iter().find(|p| p.name == name).unwrap().value;
            assert!(
                (b - offsets[i]).abs() < 0.1,
                "seed {seed} {name}: {b} vs true {}",
                offsets[i]
            );
        }
        let solver = ctcr_level2::model_solver();
        let score = |r: &Robot, reg: &Registration| -> f64 {
            rms(&tip_errors_mm(&solver, r, reg, &held)
                .into_iter()
                .map(|e| e.expect("held-out pose converges"))
                .collect::<Vec<_>>())
        };
        let before = score(&nominal, &Registration::default());
        let after = score(&id.robot, &id.registration);
        assert!(
            before > 0.3,
            "seed {seed}: nominal model already fits ({before} mm)"
        );
        assert!(
            after <= 3.0 * 0.04,
            "seed {seed}: held-out tip RMS {after} mm after, {before} mm before"
        );
    }
}

/// The tracker is what Level 2 measures with: a bench whose sensor is not
/// an EM tracker is refused before any Level-2 motion, and the rotational
/// homes it found stay on disk.
#[test]
fn level2_needs_an_em_tracker() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = BenchConfig {
        sensor: SensorKind::Inductive,
        ..BenchConfig::default()
    };
    let err = run_simulated(
        &session(&cfg, tmp.path(), designed(4)),
        &AtomicBool::new(false),
        &mut |_| {},
    )
    .unwrap_err();
    assert!(matches!(err, WorkflowError::Level2(_)), "{err}");
    assert!(err.to_string().contains("EM tracker"), "{err}");
    let result = ctcr_workflow::session::read_result(tmp.path()).unwrap();
    assert!(result.complete && result.tubes.len() == 3);
    assert!(!SessionLayout::new(tmp.path(), 3).level2_poses().exists());
}

/// Data safety: a run stopped during Level 2 keeps every pose recorded
/// before the stop in poses.csv (each row is flushed as it is taken), with
/// its raw tracker samples, from below and from above; resumed, it skips
/// the completed rounds and carries on after the last pose, leaving the
/// rows already recorded exactly as they were.
#[test]
fn a_stopped_level2_run_keeps_its_poses_and_resumes_after_them() {
    let tmp = tempfile::tempdir().unwrap();
    let stop = AtomicBool::new(false);
    let mut progress = |s: &Step| {
        if let Step::Level2Pose { pose: 4, .. } = s {
            stop.store(true, Ordering::SeqCst);
        }
    };
    let configs = designed(6);
    let err = run_simulated(
        &session(&em_bench(5), tmp.path(), configs.clone()),
        &stop,
        &mut progress,
    )
    .unwrap_err();
    match &err {
        WorkflowError::Level2(inner) => {
            assert!(matches!(**inner, WorkflowError::Interrupted), "{err}")
        }
        other => panic!("{other}"),
    }
    let layout = SessionLayout::new(tmp.path(), 3);
    assert_eq!(poses(tmp.path()).len(), 3);
    let noted = ctcr_workflow::session::read_result(tmp.path()).unwrap();
    assert!(noted.complete, "the rounds stay complete");
    assert!(
        noted
            .notes
            .iter()
            .any(|n| n.contains("Level 2 did not finish")),
        "{:?}",
        noted.notes
    );
    let before = std::fs::read_to_string(layout.level2_poses()).unwrap();
    let samples = std::fs::read_to_string(layout.level2_samples()).unwrap();
    let mut lines = samples.lines();
    assert_eq!(lines.next(), Some("pose,approach,time_s,x_mm,y_mm,z_mm"));
    let rows: Vec<&str> = lines.collect();
    // Three poses, each 8 samples from below and 8 from above.
    assert_eq!(rows.len(), 3 * 2 * 8);
    assert!(rows.iter().any(|r| r.starts_with("3,above,")));

    let mut resumed = session(&em_bench(5), tmp.path(), configs);
    resumed.resume = true;
    let mut steps = Vec::new();
    run_simulated(&resumed, &AtomicBool::new(false), &mut |s: &Step| {
        steps.push(s.clone())
    })
    .unwrap();
    assert!(
        !steps.iter().any(|s| matches!(s, Step::Sweep { .. })),
        "the completed rounds are not swept again"
    );
    let done = ctcr_workflow::session::read_result(tmp.path()).unwrap();
    assert!(!done.notes.iter().any(|n| n.contains("did not finish")));
    let after = std::fs::read_to_string(layout.level2_poses()).unwrap();
    assert!(
        after.starts_with(&before),
        "the recorded rows are kept as they were"
    );
    assert_eq!(poses(tmp.path()).len(), 6);
    let samples = std::fs::read_to_string(layout.level2_samples()).unwrap();
    assert_eq!(samples.lines().count(), 1 + 6 * 2 * 8);
    assert!(samples.lines().any(|r| r.starts_with("6,above,")));
}

/// The design leaves room for the homes' uncertainty; a configuration the
/// bench still cannot take with the homes actually found (here one at
/// 175°, which with the ±3° approach would pass the ±180° limit) is skipped
/// with a note in result.json rather than ending Level 2 or being sent.
#[test]
fn a_configuration_beyond_the_rotation_limit_is_skipped_with_a_note() {
    let tmp = tempfile::tempdir().unwrap();
    let mut configs = designed(4);
    let mut far = configs[1].clone();
    far.alpha_rad[0] = 175f64.to_radians();
    configs.insert(2, far);
    run_simulated(
        &session(&em_bench(2), tmp.path(), configs),
        &AtomicBool::new(false),
        &mut |_| {},
    )
    .unwrap();
    assert_eq!(poses(tmp.path()).len(), 4);
    let result = ctcr_workflow::session::read_result(tmp.path()).unwrap();
    assert!(
        result
            .notes
            .iter()
            .any(|n| n.contains("configuration 3 skipped") && n.contains("limit")),
        "{:?}",
        result.notes
    );
}
