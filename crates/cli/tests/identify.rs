//! `ctcr identify`: Level-2 calibration end to end on tracked poses of a
//! seeded true robot (60 designed configurations fitted, 20 held out,
//! 0.04 mm tracker noise), the output files' contract, `fk` honouring the
//! identified offsets, and one `error:` line with exit 2 for unusable input.

use std::path::Path;
use std::process::Output;

use ctcr_level2::{
    design, effective_offsets_mm, perturbed_robot, simulate_poses, write_poses, DesignOptions,
    ParamSet, Perturbation,
};
use ctcr_model::{FkSolver, Joints, Robot};

mod common;
use common::{ctcr, ok, read_json, sole_error_line};

const ROBOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../model/src/paper-3tube.toml");
const NOISE_MM: f64 = 0.04;

/// Writes poses.csv of 80 designed configurations tracked on the true
/// robot of `seed`; returns the truth.
fn write_tracked_poses(path: &Path, seed: u64) -> Robot {
    let nominal = Robot::paper();
    let truth = perturbed_robot(&nominal, &Perturbation::default(), seed);
    let set = ParamSet::parse("offsets,curvatures,stiffness", &nominal).unwrap();
    let d = design(&nominal, &set, 80, &DesignOptions::default()).unwrap();
    let poses = simulate_poses(&truth, &d.configs, NOISE_MM, seed + 1).unwrap();
    write_poses(std::fs::File::create(path).unwrap(), &poses).unwrap();
    truth
}

/// The usage-error contract: exit 2 and standard error one `error:` line.
fn one_error_line(out: &Output) -> String {
    sole_error_line(out, 2)
}

#[test]
fn identify_recovers_the_true_robot_and_writes_the_contract_files() {
    let dir = tempfile::tempdir().unwrap();
    let poses = dir.path().join("poses.csv");
    let truth = write_tracked_poses(&poses, 21);
    let out_dir = dir.path().join("out");
    let out = ctcr(&[
        "identify",
        "--robot",
        ROBOT,
        "--poses",
        poses.to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
        "--params",
        "offsets,curvatures,stiffness",
        "--holdout",
        "0.25",
        "--seed",
        "4",
    ]);
    ok(&out);

    let v: serde_json::Value = read_json(&out_dir.join("identify.json"));
    let params = v["params"].as_array().unwrap();
    assert_eq!(params.len(), 8);
    let nominal = Robot::paper();
    let eff = effective_offsets_mm(&nominal, &truth);
    for p in params {
        for key in ["name", "value", "std_err", "nominal", "held"] {
            assert!(!p[key].is_null(), "{key} missing in {p}");
        }
        let name = p["name"].as_str().unwrap();
        let value = p["value"].as_f64().unwrap();
        let tube: usize = name[4..5].parse().unwrap();
        if name.ends_with("kappa_per_m") {
            let t = truth.tubes[tube - 1].kappa_per_m;
            assert!((value / t - 1.0).abs() < 0.01, "{name}: {value} vs {t}");
        }
        if name.ends_with("beta_offset_mm") {
            let t = eff[tube - 1];
            assert!((value - t).abs() < 0.1, "{name}: {value} vs {t}");
        }
    }
    let corr = v["correlation"].as_array().unwrap();
    assert_eq!(corr.len(), 8);
    for (i, row) in corr.iter().enumerate() {
        let row = row.as_array().unwrap();
        assert_eq!(row.len(), 8);
        assert!((row[i].as_f64().unwrap() - 1.0).abs() < 1e-12);
        assert!(row.iter().all(|c| c.as_f64().unwrap().abs() <= 1.0 + 1e-9));
    }
    assert_eq!(v["singular_values"].as_array().unwrap().len(), 8);
    // 20 held-out poses: millimetres before, within 3× the tracker noise after.
    assert_eq!(v["holdout_poses"].as_array().unwrap().len(), 20);
    let before = v["holdout_tip_rms_before_mm"].as_f64().unwrap();
    let after = v["holdout_tip_rms_after_mm"].as_f64().unwrap();
    assert!(before > 0.5, "{before}");
    assert!(after <= 3.0 * NOISE_MM, "{after}");
    assert!(v["tip_rms_after_mm"].as_f64().unwrap() < v["tip_rms_before_mm"].as_f64().unwrap());

    // identified.toml is a robot file with the offsets; fk honours them:
    // its tip at a held-out configuration matches the true robot's.
    let identified = out_dir.join("identified.toml");
    let robot = Robot::from_file(&identified).unwrap();
    assert!(robot.tubes.iter().all(|t| t.beta_offset_m != 0.0));
    let (alpha, beta) = ([20.0, -35.0, 60.0], [-330.0, -210.0, -90.0]);
    let fk = ctcr(&[
        "fk",
        "--robot",
        identified.to_str().unwrap(),
        "--alpha-deg",
        "20,-35,60",
        "--beta-mm",
        "-330,-210,-90",
        "--json",
    ]);
    ok(&fk);
    let tip: Vec<f64> = serde_json::from_slice::<serde_json::Value>(&fk.stdout).unwrap()["tip_mm"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let t = FkSolver::default()
        .solve(&truth, &Joints::from_deg_mm(&alpha, &beta))
        .unwrap()
        .tip_m
        * 1e3;
    let d = ((tip[0] - t.x).powi(2) + (tip[1] - t.y).powi(2) + (tip[2] - t.z).powi(2)).sqrt();
    assert!(
        d < 3.0 * NOISE_MM,
        "fk of the identified robot is {d} mm off the truth"
    );

    let svg = std::fs::read_to_string(out_dir.join("tip_errors.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("before"));
}

#[test]
fn unusable_input_is_one_error_line_with_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("out");
    let head = "alpha1_deg,alpha2_deg,alpha3_deg,beta1_mm,beta2_mm,beta3_mm,x_mm,y_mm,z_mm\n";
    let good = "10,20,30,-330,-210,-90,1,-20,150\n";
    let run = |name: &str, body: &str, extra: &[&str]| {
        let p = dir.path().join(name);
        std::fs::write(&p, format!("{head}{body}")).unwrap();
        let mut args = vec![
            "identify",
            "--robot",
            ROBOT,
            "--poses",
            p.to_str().unwrap(),
            "--out",
            out_dir.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        one_error_line(&ctcr(&args))
    };
    // Fewer poses than the 6 default parameters.
    let e = run("few.csv", &good.repeat(3), &[]);
    assert!(
        e.contains("3 usable poses cannot determine 6 parameters"),
        "{e}"
    );
    // NaN, named by pose and column.
    let e = run(
        "nan.csv",
        &format!("{}10,20,30,-330,NaN,-90,1,2,3\n", good.repeat(8)),
        &[],
    );
    assert!(e.contains("pose 9") && e.contains("beta2_mm"), "{e}");
    // A pose outside the joint limits (tube 3 past the base plate).
    let e = run(
        "limit.csv",
        &format!("{}10,20,30,-330,-210,4,1,2,3\n", good.repeat(8)),
        &[],
    );
    assert!(e.contains("pose 9") && e.contains("joint limits"), "{e}");
    // No poses at all; missing columns; unknown parameter; bad hold-out.
    let e = run("empty.csv", "", &[]);
    assert!(e.contains("0 usable poses"), "{e}");
    std::fs::write(dir.path().join("short.csv"), "alpha1_deg,beta1_mm\n1,2\n").unwrap();
    let e = one_error_line(&ctcr(&[
        "identify",
        "--poses",
        dir.path().join("short.csv").to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
    ]));
    assert!(e.contains("alpha2_deg"), "{e}");
    let e = run("p.csv", &good.repeat(10), &["--params", "offsets,torsion"]);
    assert!(e.contains("torsion"), "{e}");
    let e = run("h.csv", &good.repeat(10), &["--holdout", "0.95"]);
    assert!(e.contains("--holdout"), "{e}");
}

/// `ctcr plan --level2 N`: N designed configurations as the joint columns
/// of poses.csv, each within the robot's joint constraints (with the
/// margin the design keeps for unknown offsets) and distinct.
#[test]
fn plan_level2_prints_feasible_designed_configurations() {
    let out = ctcr(&["plan", "--robot", ROBOT, "--level2", "9"]);
    ok(&out);
    let text = String::from_utf8(out.stdout).unwrap();
    let mut lines = text.lines().filter(|l| !l.starts_with('#'));
    assert_eq!(
        lines.next().unwrap(),
        "alpha1_deg,alpha2_deg,alpha3_deg,beta1_mm,beta2_mm,beta3_mm"
    );
    let robot = Robot::paper();
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 9);
    for r in &rows {
        let mut q = Joints::from_deg_mm(&r[..3], &r[3..]);
        assert!(robot.check_joints(&q).is_ok(), "{r:?}");
        for b in &mut q.beta_m {
            *b += 3e-3;
        }
        assert!(robot.check_joints(&q).is_ok(), "no margin: {r:?}");
    }
    for (i, a) in rows.iter().enumerate() {
        assert!(rows[i + 1..].iter().all(|b| a != b));
    }
    assert!(text.contains("predicted std err"));
    let bad = ctcr(&["plan", "--level2", "4", "--level2-params", "offsets,spin"]);
    assert!(one_error_line(&bad).contains("spin"));
}

/// Without hardware: `plan --level2` → `simulate-poses` (a seeded true
/// robot, written with `--truth`) → `identify` closes the loop; the
/// identified offsets approach the truth's and the tip error falls to the
/// tracker noise.
#[test]
fn plan_simulate_identify_closes_the_loop() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let plan = ctcr(&[
        "plan",
        "--level2",
        "40",
        "--level2-params",
        "offsets,curvatures,stiffness",
    ]);
    assert!(plan.status.success());
    std::fs::write(p("design.csv"), plan.stdout).unwrap();
    let sim = ctcr(&[
        "simulate-poses",
        "--configs",
        &p("design.csv"),
        "--out",
        &p("poses.csv"),
        "--seed",
        "8",
        "--truth",
        &p("truth.toml"),
    ]);
    ok(&sim);
    let truth = Robot::from_file(Path::new(&p("truth.toml"))).unwrap();
    let id = ctcr(&[
        "identify",
        "--poses",
        &p("poses.csv"),
        "--out",
        &p("id"),
        "--params",
        "offsets,curvatures,stiffness",
    ]);
    ok(&id);
    let v: serde_json::Value = read_json(p("id/identify.json").as_ref());
    assert!(v["tip_rms_before_mm"].as_f64().unwrap() > 0.3);
    assert!(v["tip_rms_after_mm"].as_f64().unwrap() < 3.0 * NOISE_MM);
    let eff = effective_offsets_mm(&Robot::paper(), &truth);
    for (k, e) in eff.iter().enumerate() {
        let got = v["params"][k]["value"].as_f64().unwrap();
        assert!((got - e).abs() < 0.2, "tube {}: {got} vs {e}", k + 1);
    }
}

/// `ctcr run --level2 N` on a simulated EM bench whose robot differs from
/// the robot file: after the rotational homes it records N designed poses
/// and identifies them into DIR/level2/ with the same files as `ctcr
/// identify`; the tip error on the held-out poses drops to less than a
/// third of the nominal model's (the default parameters leave the
/// stiffness errors to the curvatures), and the session report shows it.
#[test]
fn run_level2_records_designed_poses_and_identifies_them() {
    let dir = tempfile::tempdir().unwrap();
    let bench = dir.path().join("bench.toml");
    std::fs::write(&bench, "sensor = \"em\"\ntrue_robot_seed = 11\n").unwrap();
    let session = dir.path().join("session");
    let out = ctcr(&[
        "run",
        "--bench",
        bench.to_str().unwrap(),
        "--out",
        session.to_str().unwrap(),
        "--level2",
        "24",
        "--level2-holdout",
        "0.25",
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("Level 2  pose 24 of 24"), "{stdout}");
    let level2 = session.join("level2");
    let poses = std::fs::read_to_string(level2.join("poses.csv")).unwrap();
    let mut lines = poses.lines();
    assert_eq!(
        lines.next(),
        Some("alpha1_deg,alpha2_deg,alpha3_deg,beta1_mm,beta2_mm,beta3_mm,x_mm,y_mm,z_mm")
    );
    assert_eq!(lines.count(), 24);
    for f in [
        "tip_samples.csv",
        "identified.toml",
        "tip_errors.svg",
        "true_robot.toml",
    ] {
        assert!(level2.join(f).is_file(), "{f} missing");
    }
    let v: serde_json::Value = read_json(&level2.join("identify.json"));
    let names: Vec<&str> = v["params"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert_eq!(names[0], "tube1.beta_offset_mm");
    assert!(names.contains(&"tube3.kappa_per_m"), "{names:?}");
    assert_eq!(v["holdout_poses"].as_array().unwrap().len(), 6);
    let before = v["holdout_tip_rms_before_mm"].as_f64().unwrap();
    let after = v["holdout_tip_rms_after_mm"].as_f64().unwrap();
    assert!(
        before > 0.3 && after < before / 3.0,
        "{before} → {after} mm"
    );
    let report = std::fs::read_to_string(session.join("report.html")).unwrap();
    assert!(report.contains("Level 2: geometric calibration"));
    assert!(report.contains("tube1.beta_offset_mm"));
}

/// Level 2 measures with the EM tracker; asked of a bench without one it
/// is refused with one line before anything moves.
#[test]
fn run_level2_without_an_em_tracker_is_refused_before_motion() {
    let dir = tempfile::tempdir().unwrap();
    let session = dir.path().join("s");
    // Then fewer poses than parameters, which cannot be identified: refused
    // before the run, not after it.
    for (sensor, poses, needles) in [
        ("inductive", "10", &["EM tracker", "--sensor em"][..]),
        ("em", "5", &["6 parameters"][..]),
    ] {
        let out = ctcr(&[
            "run",
            "--sensor",
            sensor,
            "--out",
            session.to_str().unwrap(),
            "--level2",
            poses,
        ]);
        let err = one_error_line(&out);
        assert!(
            needles.iter().all(|n| err.contains(n)),
            "--sensor {sensor} --level2 {poses}: {err}"
        );
        assert!(
            !session.join("session.toml").exists(),
            "--sensor {sensor} --level2 {poses}"
        );
    }
}

/// `ctcr report` on a `ctcr identify` folder: one page with the estimates
/// and the tip-error figure inline.
#[test]
fn report_of_an_identify_folder() {
    let dir = tempfile::tempdir().unwrap();
    let poses = dir.path().join("poses.csv");
    write_tracked_poses(&poses, 5);
    let out_dir = dir.path().join("out");
    let out = ctcr(&[
        "identify",
        "--poses",
        poses.to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    ok(&out);
    let out = ctcr(&["report", out_dir.to_str().unwrap()]);
    ok(&out);
    assert!(String::from_utf8_lossy(&out.stdout).contains("Level-2 identification"));
    let html = std::fs::read_to_string(out_dir.join("report.html")).unwrap();
    assert!(html.contains("Tip error per pose"));
    assert!(html.contains("<svg"));
    assert!(html.contains("tube3.beta_offset_mm"));
}
