//! What the data cannot determine is named and held at nominal, and
//! unusable poses are refused (or dropped) with a clear reason.

use ctcr_level2::{
    identify, perturbed_robot, simulate_poses, IdentifyOptions, Level2Error, ParamSet,
    Perturbation, Pose,
};
use ctcr_model::{FkSolver, Joints, Robot};

fn truth() -> Robot {
    perturbed_robot(&Robot::paper(), &Perturbation::default(), 5)
}

/// Ten recordings of one configuration give three independent tip
/// coordinates: at most three of the six default parameters can be
/// determined. The rest must be held at nominal (not fitted to noise),
/// each named with the reason.
#[test]
fn a_single_repeated_configuration_determines_at_most_three_parameters() {
    let nominal = Robot::paper();
    let set = ParamSet::parse("offsets,curvatures", &nominal).unwrap();
    let q = Joints::from_deg_mm(&[10.0, 70.0, -40.0], &[-330.0, -210.0, -90.0]);
    let poses = simulate_poses(&truth(), &vec![q; 10], 0.04, 9).unwrap();
    let id = identify(&nominal, &set, &poses, &IdentifyOptions::default()).unwrap();
    let held: Vec<_> = id.params.iter().filter(|p| p.held).collect();
    assert!(held.len() >= 3, "{:?}", id.params);
    for p in &held {
        assert_eq!(p.value, p.nominal, "{}", p.name);
        assert_eq!(p.std_err, 0.0);
        let why = p.held_reason.as_deref().unwrap();
        assert!(
            why.contains("cannot separate") || why.contains("barely"),
            "{why}"
        );
    }
    // The scaled Jacobian has rank 3: three singular values are ~0.
    let s = &id.singular_values;
    assert!(s[2] > 1e-3 * s[0] && s[3] < 1e-6 * s[0], "{s:?}");
    // The fitted parameters still explain the tip.
    assert!(id.tip_rms_after_mm() < 0.2 * id.tip_rms_before_mm());
}

fn pose(alpha: [f64; 3], beta: [f64; 3]) -> Pose {
    let q = Joints::from_deg_mm(&alpha, &beta);
    let tip = FkSolver::default().solve(&truth(), &q).unwrap().tip_m * 1e3;
    Pose {
        alpha_deg: alpha.to_vec(),
        beta_mm: beta.to_vec(),
        tip_mm: tip,
        quat: None,
    }
}

#[test]
fn unusable_poses_are_refused_with_the_pose_named() {
    let nominal = Robot::paper();
    let set = ParamSet::parse("offsets,curvatures", &nominal).unwrap();
    let o = IdentifyOptions::default();
    let good: Vec<Pose> = (0..8)
        .map(|k| {
            pose(
                [10.0 * k as f64, 40.0, -30.0],
                [-330.0, -210.0, -90.0 - k as f64],
            )
        })
        .collect();
    // Fewer poses than parameters.
    match identify(&nominal, &set, &good[..5], &o) {
        Err(Level2Error::TooFewPoses {
            poses: 5,
            params: 6,
        }) => {}
        other => panic!("{other:?}"),
    }
    // A pose outside the joint limits: tube 3's proximal end past the plate.
    let mut bad = good.clone();
    bad[3].beta_mm[2] = 2.0;
    let e = identify(&nominal, &set, &bad, &o).unwrap_err().to_string();
    assert!(
        e.starts_with("pose 4:") && e.contains("joint limits"),
        "{e}"
    );
    // NaN in the tip.
    let mut bad = good.clone();
    bad[6].tip_mm.y = f64::NAN;
    let e = identify(&nominal, &set, &bad, &o).unwrap_err().to_string();
    assert!(e.starts_with("pose 7:") && e.contains("finite"), "{e}");
}

/// A configuration the model cannot solve is dropped with a reason, and
/// the rest are used. With Newton allowed no iterations only configurations
/// whose torsion-free start is already the solution (every tube at the same
/// α) converge.
#[test]
fn a_configuration_that_does_not_converge_is_dropped() {
    let nominal = Robot::paper();
    let set = ParamSet::parse("tube1.beta_offset_mm,tube1.kappa_per_m", &nominal).unwrap();
    let mut poses: Vec<Pose> = (0..6)
        .map(|k| {
            let a = 15.0 * k as f64;
            pose([a, a, a], [-330.0 - 5.0 * k as f64, -210.0, -90.0])
        })
        .collect();
    poses.insert(2, pose([0.0, 90.0, -45.0], [-330.0, -210.0, -90.0]));
    let o = IdentifyOptions {
        solver: FkSolver {
            max_iterations: 0,
            ..FkSolver::default()
        },
        ..IdentifyOptions::default()
    };
    let id = identify(&nominal, &set, &poses, &o).unwrap();
    assert_eq!(id.dropped.len(), 1);
    assert_eq!(id.dropped[0].pose, 3);
    assert!(id.dropped[0].reason.contains("does not converge"));
    assert_eq!(id.used_poses, vec![1, 2, 4, 5, 6, 7]);
}
