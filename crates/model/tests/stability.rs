//! Snapping: a two-tube design beyond the stability limit jumps between
//! solution branches in a full relative rotation; the paper robot in its
//! calibration poses does not.

use ctcr_model::{follow_path, FkSolver, Joints, Robot, Tube};

fn two_tube(outer_curved_m: f64) -> Robot {
    // Strongly curved sections of similar stiffness; tube 1's curved part is
    // 120 mm, tube 2's `outer_curved_m`, overlapping from the base plate.
    let tube = |od: f64, id: f64, curved: f64| Tube {
        od_m: od,
        id_m: id,
        straight_m: 0.05,
        curved_m: curved,
        kappa_per_m: 15.0,
        youngs_pa: 50e9,
        poisson: 0.3,
        beta_offset_m: 0.0,
    };
    Robot {
        name: "snapper".into(),
        tubes: vec![
            tube(1.0e-3, 0.7e-3, 0.12),
            tube(1.3e-3, 1.05e-3, outer_curved_m),
        ],
    }
}

/// λ = L √(K1κ1K2κ2/(K1+K2) · (1/k1 + 1/k2)) over the curved overlap.
fn stability_number(r: &Robot, overlap_m: f64) -> f64 {
    let (a, b) = (r.tubes[0], r.tubes[1]);
    let (k1, k2) = (a.bending_stiffness(), b.bending_stiffness());
    overlap_m
        * (k1 * a.kappa_per_m * k2 * b.kappa_per_m / (k1 + k2)
            * (1.0 / a.torsional_stiffness() + 1.0 / b.torsional_stiffness()))
        .sqrt()
}

fn rotation_sweep(alpha2_deg: impl Iterator<Item = f64>, beta: &[f64]) -> Vec<Joints> {
    alpha2_deg
        .map(|a| Joints {
            alpha_rad: vec![0.0, a.to_radians()],
            beta_m: beta.to_vec(),
        })
        .collect()
}

#[test]
fn a_design_beyond_the_stability_limit_snaps_in_a_full_rotation() {
    let robot = two_tube(0.12);
    assert!(stability_number(&robot, 0.12) > std::f64::consts::FRAC_PI_2);
    let path = rotation_sweep((0..=360).map(|k| k as f64), &[-0.05, -0.05]);
    let report = follow_path(&FkSolver::default(), &robot, &path).unwrap();
    assert!(!report.jumps.is_empty(), "no snap found");
    let j = report.jumps[0];
    assert!(
        j.tip_jump_m > 5e-3,
        "a snap is a large jump: {} m",
        j.tip_jump_m
    );
    // The smallest singular value of the shooting Jacobian falls toward 0
    // as the old branch approaches its fold.
    let start = report.points[0].min_singular_value;
    assert!(
        j.min_singular_value_before < 0.2 * start,
        "indicator {} did not drop from {start}",
        j.min_singular_value_before
    );
}

#[test]
fn the_same_design_is_stable_when_its_overlap_is_short() {
    // Tube 2 curved over only 40 mm: the overlap is short.
    let robot = two_tube(0.04);
    let beta = [-0.05, -0.05];
    assert!(stability_number(&robot, 0.04) < std::f64::consts::FRAC_PI_2);
    let path = rotation_sweep((0..=360).map(|k| k as f64), &beta);
    let report = follow_path(&FkSolver::default(), &robot, &path).unwrap();
    assert!(report.jumps.is_empty(), "{:?}", report.jumps);
}

#[test]
fn the_paper_robot_does_not_snap_in_its_calibration_sweeps() {
    // S-6: the tube under calibration extended as far as possible, inner
    // tubes flush with it, outer ones retracted; S-7: α_i over ±90°.
    let robot = Robot::paper();
    let l: Vec<f64> = robot.tubes.iter().map(|t| t.length_m()).collect();
    let poses = [
        vec![0.02 - l[0], -l[1] + 0.005, -l[2] + 0.005],
        vec![0.06 - l[0], 0.06 - l[1], -l[2] + 0.005],
        vec![0.175 - l[0], 0.175 - l[1], 0.175 - l[2]],
    ];
    for (tube, beta) in poses.iter().enumerate() {
        let path: Vec<Joints> = (-90..=90)
            .map(|k| {
                let mut alpha = vec![0.0; 3];
                alpha[tube] = (k as f64).to_radians();
                Joints {
                    alpha_rad: alpha,
                    beta_m: beta.clone(),
                }
            })
            .collect();
        let report = follow_path(&FkSolver::default(), &robot, &path).unwrap();
        assert!(
            report.jumps.is_empty(),
            "tube {}: {:?}",
            tube + 1,
            report.jumps
        );
        assert!(report.points.iter().all(|p| p.min_singular_value > 0.1));
    }
}
