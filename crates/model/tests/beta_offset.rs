//! `beta_offset_mm`: a translation joint's reading minus the tube's true β.
//! The model must subtract it before solving, check the constraints on the
//! true translations, and keep files without the key unchanged.

use ctcr_model::{FkSolver, Joints, Robot, PAPER_ROBOT_TOML};

fn with_offsets(offsets_mm: &[f64]) -> Robot {
    let mut r = Robot::paper();
    for (t, d) in r.tubes.iter_mut().zip(offsets_mm) {
        t.beta_offset_m = d * 1e-3;
    }
    r
}

/// FK of a reading on the offset robot equals FK of (reading − offset) on
/// the robot without offsets: the offset is a pure shift of the joint zero.
#[test]
fn fk_subtracts_the_offset_from_the_reading() {
    let offsets = [1.5, -0.7, 0.4];
    let shifted = with_offsets(&offsets);
    let plain = Robot::paper();
    let alpha = [30.0, -50.0, 110.0];
    let reading = [-300.0, -200.0, -100.0];
    let true_beta: Vec<f64> = reading.iter().zip(&offsets).map(|(r, d)| r - d).collect();
    let s = FkSolver::default();
    let a = s
        .solve(&shifted, &Joints::from_deg_mm(&alpha, &reading))
        .unwrap();
    let b = s
        .solve(&plain, &Joints::from_deg_mm(&alpha, &true_beta))
        .unwrap();
    assert!(
        (a.tip_m - b.tip_m).norm() < 1e-12,
        "{} vs {}",
        a.tip_m,
        b.tip_m
    );
    // A 1.5 mm offset of the innermost tube moves the tip by millimetres.
    let c = s
        .solve(&plain, &Joints::from_deg_mm(&alpha, &reading))
        .unwrap();
    assert!((a.tip_m - c.tip_m).norm() > 1e-3);
}

/// The constraints hold on the true translations: a reading of 0 with a
/// negative offset puts the proximal end past the base plate.
#[test]
fn constraints_apply_to_true_translations() {
    let r = with_offsets(&[0.0, 0.0, -0.5]);
    let q = Joints::from_deg_mm(&[0.0; 3], &[-300.0, -150.0, 0.0]);
    let e = r.check_joints(&q).unwrap_err().to_string();
    assert!(e.contains("β_3") && e.contains("beta_offset_mm"), "{e}");
    assert!(Robot::paper().check_joints(&q).is_ok());
    // feasible_from_unit returns readings whose true values are feasible.
    let q = Joints::feasible_from_unit(&r, &[0.5; 6]);
    assert!(r.check_joints(&q).is_ok());
}

/// Absent key: offset 0 (old files unchanged); the writer round-trips.
#[test]
fn toml_without_the_key_means_zero_and_round_trips() {
    let r = Robot::from_toml_str(PAPER_ROBOT_TOML).unwrap();
    assert!(r.tubes.iter().all(|t| t.beta_offset_m == 0.0));
    assert!(!r.to_toml_string().contains("beta_offset_mm"));
    assert_eq!(Robot::from_toml_str(&r.to_toml_string()).unwrap(), r);
    let mut o = with_offsets(&[1.25, -0.5, 0.0]);
    o.tubes[0].kappa_per_m = 9.612345678901234;
    let text = o.to_toml_string();
    assert!(text.contains("beta_offset_mm = 1.25"), "{text}");
    assert_eq!(Robot::from_toml_str(&text).unwrap(), o);
}
