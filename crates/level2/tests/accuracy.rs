//! Level-2 calibration against a known truth: a seeded true robot (κ ±5 %,
//! E ±10 %, β offsets ±2 mm, straight lengths ±1 mm) tracked with 0.04 mm
//! noise at 60 designed configurations of the paper robot. Identification
//! must recover κ to 1 % and the (effective) offsets to 0.1 mm, and bring
//! the tip error on configurations not used in the fit from millimetres
//! down to at most 3× the tracker noise.

use ctcr_level2::{
    design, effective_offsets_mm, identify, perturbed_robot, rms, simulate_poses, tip_errors_mm,
    DesignOptions, IdentifyOptions, ParamKind, ParamSet, Perturbation, Registration,
};
use ctcr_model::{FkSolver, Joints, Robot};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const NOISE_MM: f64 = 0.04;

/// Random feasible configurations (with the design's margin), for scoring.
fn holdout_configs(robot: &Robot, count: usize, seed: u64) -> Vec<Joints> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    while out.len() < count {
        let u: Vec<f64> = (0..2 * robot.len()).map(|_| rng.gen()).collect();
        let q = Joints::feasible_from_unit(robot, &u);
        // Keep clear of the constraints by the same 3.5 mm as the design.
        let ok = [-3.5e-3, 3.5e-3].iter().all(|d| {
            (0..robot.len()).all(|i| {
                let mut qq = q.clone();
                qq.beta_m[i] += d;
                robot.check_joints(&qq).is_ok()
            })
        });
        if ok {
            out.push(q);
        }
    }
    out
}

struct Case {
    truth: Robot,
    fit: ctcr_level2::Identification,
    holdout_before_mm: f64,
    holdout_after_mm: f64,
}

fn run_case(seed: u64, params: &str, glitch: bool) -> Case {
    let nominal = Robot::paper();
    let truth = perturbed_robot(&nominal, &Perturbation::default(), seed);
    let set = ParamSet::parse(params, &nominal).unwrap();
    let d = design(&nominal, &set, 60, &DesignOptions::default()).unwrap();
    let mut poses = simulate_poses(&truth, &d.configs, NOISE_MM, seed + 100).unwrap();
    if glitch {
        // A tracker glitch: one sample 15 mm off.
        poses[7].tip_mm += Vector3::new(15.0, -9.0, 4.0);
    }
    let fit = identify(&nominal, &set, &poses, &IdentifyOptions::default()).unwrap();
    let held = simulate_poses(
        &truth,
        &holdout_configs(&nominal, 40, seed + 200),
        NOISE_MM,
        seed + 300,
    )
    .unwrap();
    let s = FkSolver::default();
    let score = |r: &Robot, reg: &Registration| {
        let e: Vec<f64> = tip_errors_mm(&s, r, reg, &held)
            .into_iter()
            .map(|e| e.expect("converges"))
            .collect();
        rms(&e)
    };
    Case {
        holdout_before_mm: score(&nominal, &Registration::default()),
        holdout_after_mm: score(&fit.robot, &fit.registration),
        truth,
        fit,
    }
}

fn check_accuracy(c: &Case) {
    let nominal = Robot::paper();
    let eff = effective_offsets_mm(&nominal, &c.truth);
    for p in &c.fit.params {
        eprintln!(
            "{:24} {:>10.5} ± {:.5} (nominal {:.5}) held {}",
            p.name, p.value, p.std_err, p.nominal, p.held
        );
    }
    eprintln!(
        "fit rms {:.4} -> {:.4} mm; holdout {:.4} -> {:.4} mm; σ̂ {:.4} mm; sv {:?}",
        c.fit.tip_rms_before_mm(),
        c.fit.tip_rms_after_mm(),
        c.holdout_before_mm,
        c.holdout_after_mm,
        c.fit.noise_sigma_mm,
        c.fit.singular_values
    );
    for p in &c.fit.params {
        assert!(!p.held, "{} held: {:?}", p.name, p.held_reason);
        match p.kind {
            ParamKind::Kappa(i) => {
                let t = c.truth.tubes[i].kappa_per_m;
                assert!(
                    (p.value / t - 1.0).abs() < 0.01,
                    "{}: {} vs true {t}",
                    p.name,
                    p.value
                );
            }
            ParamKind::BetaOffset(i) => assert!(
                (p.value - eff[i]).abs() < 0.1,
                "{}: {} vs true (effective) {}",
                p.name,
                p.value,
                eff[i]
            ),
            _ => {}
        }
    }
    // The truth is measurably off the nominal robot before (about 1 mm RMS
    // for these draws, more for others); within 3× the tracker noise after,
    // on configurations the fit never saw.
    assert!(c.holdout_before_mm > 0.5, "{}", c.holdout_before_mm);
    assert!(
        c.holdout_after_mm <= 3.0 * NOISE_MM,
        "{}",
        c.holdout_after_mm
    );
}

/// With the stiffness ratios also identified, the model error from E ±10 %
/// is removed as well, and the targets are met.
#[test]
fn sixty_designed_poses_recover_the_true_robot() {
    let c = run_case(11, "offsets,curvatures,stiffness", false);
    check_accuracy(&c);
}

/// A tracker glitch (one pose 18 mm off) is down-weighted by the robust
/// loss and named as an outlier; the estimates still meet the targets.
#[test]
fn a_tracker_glitch_does_not_pull_the_fit() {
    let c = run_case(12, "offsets,curvatures,stiffness", true);
    assert_eq!(c.fit.outliers, vec![8]);
    check_accuracy(&c);
}

/// A tracker whose frame is off the base frame (1-2 mm, up to 1°): with
/// `registration` among the parameters the six registration components are
/// recovered with the robot's, each within 4 of its standard errors, and
/// the offsets still to 0.1 mm.
#[test]
fn the_tracker_registration_is_identified_with_the_robot() {
    let nominal = Robot::paper();
    let pert = Perturbation {
        youngs_rel: 0.0,
        ..Perturbation::default()
    };
    let truth = perturbed_robot(&nominal, &pert, 21);
    let set = ParamSet::parse("offsets,curvatures,registration", &nominal).unwrap();
    let d = design(&nominal, &set, 60, &DesignOptions::default()).unwrap();
    let reg_true = [1.0, -2.0, 0.5, 0.3, -0.2, 1.0];
    let (_, reg) = ParamSet::parse("registration", &nominal)
        .unwrap()
        .apply(&nominal, &reg_true);
    let mut poses = simulate_poses(&truth, &d.configs, NOISE_MM, 77).unwrap();
    // simulate_poses records in the base frame; move the tips to the tracker's.
    for p in &mut poses {
        p.tip_mm = reg.apply(&p.tip_mm);
    }
    let fit = identify(&nominal, &set, &poses, &IdentifyOptions::default()).unwrap();
    let eff = effective_offsets_mm(&nominal, &truth);
    for p in &fit.params {
        eprintln!(
            "{:24} {:>10.5} ± {:.5} held {}",
            p.name, p.value, p.std_err, p.held
        );
        assert!(!p.held, "{}: {:?}", p.name, p.held_reason);
        let want = match p.kind {
            ParamKind::RegistrationTranslation(k) => reg_true[k],
            ParamKind::RegistrationRotation(k) => reg_true[3 + k],
            ParamKind::BetaOffset(i) => {
                assert!((p.value - eff[i]).abs() < 0.1, "{}", p.name);
                eff[i]
            }
            ParamKind::Kappa(i) => truth.tubes[i].kappa_per_m,
            _ => unreachable!(),
        };
        assert!(
            (p.value - want).abs() < 4.0 * p.std_err,
            "{}: {} vs {want} (σ {})",
            p.name,
            p.value,
            p.std_err
        );
    }
    assert!(fit.tip_rms_after_mm() < 3.0 * NOISE_MM);
}
