//! Data safety of sessions on the simulated bench: an interrupted run keeps
//! every complete tube, on disk and in `result.json`, and a resumed run
//! finishes with the homes an uninterrupted run finds.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};

use ctcr_bench::simulated::run_simulated;
use ctcr_bench::Session;
use ctcr_model::{Robot, PAPER_ROBOT_TOML};
use ctcr_sensors::SensorKind;
use ctcr_sim::bench::BenchConfig;
use ctcr_workflow::session::read_result;
use ctcr_workflow::{reprocess, Approach, ResumeError, SessionResult, Step, WorkflowError};

fn session(dir: &Path, seed: u64) -> Session {
    let cfg = BenchConfig {
        sensor: SensorKind::Hall,
        seed,
        ..BenchConfig::default()
    };
    Session::simulated(&Robot::paper(), PAPER_ROBOT_TOML, &cfg, dir)
}

/// Runs, setting the stop flag (as Ctrl-C does) when `at` first matches.
fn run_until(s: &Session, at: &dyn Fn(&Step) -> bool) -> Result<SessionResult, WorkflowError> {
    let stop = AtomicBool::new(false);
    run_simulated(s, &stop, &mut |step| {
        if at(step) {
            stop.store(true, Ordering::SeqCst);
        }
    })
}

/// Every tube listed in `result.json` is backed by complete recordings
/// and reprocessing the folder gives the same homes.
fn check_listed_tubes_are_complete(dir: &Path) -> SessionResult {
    let r = read_result(dir).unwrap();
    let again = reprocess(dir).unwrap();
    assert_eq!(
        r.tubes
            .iter()
            .map(|t| (t.tube, t.round, t.alpha_c_deg))
            .collect::<Vec<_>>(),
        again
            .tubes
            .iter()
            .map(|t| (t.tube, t.round, t.alpha_c_deg))
            .collect::<Vec<_>>(),
        "reprocessing reproduces what result.json lists"
    );
    for t in &r.tubes {
        for rec in &t.recordings {
            let d = dir.join(format!("tube{}", t.tube)).join(&rec.folder);
            assert!(d.join("complete.json").is_file(), "{}", d.display());
        }
    }
    r
}

/// Where a test sets the stop flag.
type StopAt = Box<dyn Fn(&Step) -> bool>;

#[test]
fn interrupted_runs_keep_every_complete_tube_and_resume_to_the_same_homes() {
    let tmp = tempfile::tempdir().unwrap();
    let full = run_until(&session(&tmp.path().join("full"), 11), &|_| false).unwrap();
    assert!(full.complete && full.tubes.len() == 3);
    // Stop points in each phase: during S-5, mid-sweep in round 1, between
    // tubes, mid-sweep of a later round's second recording, at a round end.
    let stops: Vec<(&str, StopAt, usize)> = vec![
        ("retract", Box::new(|s| matches!(s, Step::Retract)), 0),
        (
            "round 1 tube 2 sweep",
            Box::new(|s| {
                matches!(
                    s,
                    Step::Sweep {
                        round: 1,
                        tube: 2,
                        pass: 2,
                        ..
                    }
                )
            }),
            1,
        ),
        (
            "after round 1 tube 3",
            Box::new(|s| {
                matches!(
                    s,
                    Step::Home {
                        round: 1,
                        tube: 3,
                        ..
                    }
                )
            }),
            3,
        ),
        (
            "round 2 tube 1 from above",
            Box::new(|s| {
                matches!(
                    s,
                    Step::Sweep {
                        round: 2,
                        tube: 1,
                        pass: 1,
                        approach: Approach::FromAbove
                    }
                )
            }),
            3,
        ),
    ];
    for (k, (name, at, listed)) in stops.into_iter().enumerate() {
        let dir = tmp.path().join(format!("cut{k}"));
        let s = session(&dir, 11);
        let e = run_until(&s, &*at).unwrap_err();
        assert!(matches!(e, WorkflowError::Interrupted), "{name}: {e}");
        let r = if listed == 0 {
            read_result(&dir).unwrap()
        } else {
            check_listed_tubes_are_complete(&dir)
        };
        assert_eq!(r.tubes.len(), listed, "{name}: tubes kept");
        assert!(!r.complete && r.error.is_some(), "{name}");
        if name == "round 2 tube 1 from above" {
            assert_eq!(r.tubes[0].round, 1);
            assert_eq!(
                r.tubes[0].cut_round,
                Some(2),
                "{name}: the cut round is named"
            );
        }
        // Resume: the homes agree with the uninterrupted run's within
        // their uncertainty.
        let resumed = run_until(&Session { resume: true, ..s }, &|_| false)
            .unwrap_or_else(|e| panic!("{name}: resume failed: {e}"));
        assert!(resumed.complete, "{name}");
        for (a, b) in resumed.tubes.iter().zip(&full.tubes) {
            let sd = (a.alpha_c_std_err_deg.powi(2) + b.alpha_c_std_err_deg.powi(2)).sqrt();
            assert!(
                (a.alpha_c_deg - b.alpha_c_deg).abs() < 4.0 * sd,
                "{name}: tube {}: resumed {} vs uninterrupted {} (sd {sd})",
                a.tube,
                a.alpha_c_deg,
                b.alpha_c_deg
            );
        }
        check_listed_tubes_are_complete(&dir);
        if name == "round 1 tube 2 sweep" {
            // The cut recording was set aside, not overwritten.
            assert!(dir.join("tube2/round1/joint.interrupted-1.csv").is_file());
            assert!(dir.join("tube2/round1/signal.interrupted-1.csv").is_file());
        }
    }
}

#[test]
fn a_resume_with_other_settings_or_of_a_finished_session_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("s");
    let s = session(&dir, 3);
    run_until(&s, &|s| {
        matches!(
            s,
            Step::Home {
                round: 1,
                tube: 1,
                ..
            }
        )
    })
    .unwrap_err();
    let other = Session {
        resume: true,
        ..session(&dir, 4)
    };
    let e = run_until(&other, &|_| false).unwrap_err();
    assert!(e.to_string().contains("simulation seed differs"), "{e}");
    run_until(
        &Session {
            resume: true,
            ..s.clone()
        },
        &|_| false,
    )
    .unwrap();
    let e = run_until(&Session { resume: true, ..s }, &|_| false).unwrap_err();
    assert!(e.to_string().contains("nothing to resume"), "{e}");
}

#[test]
fn result_json_is_current_after_every_tube() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("s");
    let seen = std::cell::RefCell::new(Vec::new());
    let stop = AtomicBool::new(false);
    run_simulated(&session(&dir, 5), &stop, &mut |step| {
        // At each tube's start the file lists the tubes finished before it.
        if let Step::Extend { round: 1, tube, .. } = step {
            if *tube > 1 {
                let r = read_result(&dir).unwrap();
                seen.borrow_mut().push((*tube, r.tubes.len()));
            }
        }
    })
    .unwrap();
    assert_eq!(*seen.borrow(), vec![(2, 1), (3, 2)]);
}

/// The refusals before anything moves say what failed as their own
/// variants: zero rounds; resuming a session that is already complete
/// (the library names no CLI command; the CLI adds that hint).
#[test]
fn zero_rounds_and_resuming_a_complete_session_are_typed_refusals() {
    let tmp = tempfile::tempdir().unwrap();
    let mut none = session(&tmp.path().join("none"), 12);
    none.bench.workflow.max_rounds = Some(0);
    let e = run_until(&none, &|_| false).unwrap_err();
    assert!(matches!(e, WorkflowError::NoRounds), "{e}");

    let s = session(&tmp.path().join("s"), 12);
    run_until(&s, &|_| false).unwrap();
    let e = run_until(&Session { resume: true, ..s }, &|_| false).unwrap_err();
    assert!(
        matches!(
            e,
            WorkflowError::Resume {
                problem: ResumeError::Complete,
                ..
            }
        ),
        "{e}"
    );
    assert!(!e.to_string().contains("ctcr "), "{e}");
}
