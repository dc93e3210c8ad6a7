//! `ctcr fk`: the JSON contract, backbone output, batch mode and bad input.

use std::path::Path;
use std::process::Output;

mod common;
use common::{ctcr, error_line, ok, one_error_line};

/// `ctcr fk` of the one-tube robot file `robot` at α = 0°, β = −1 mm.
fn fk_one_tube(robot: &Path) -> Output {
    ctcr(&[
        "fk",
        "--robot",
        robot.to_str().unwrap(),
        "--alpha-deg",
        "0",
        "--beta-mm",
        "-1",
    ])
}

/// `ctcr fk` of the paper robot at α = 10, 20, 30°, β = −250, −150,
/// −50 mm, then `extra`.
fn fk_at_a_pose(extra: &[&str]) -> Output {
    let mut args = vec![
        "fk",
        "--alpha-deg",
        "10,20,30",
        "--beta-mm",
        "-250,-150,-50",
    ];
    args.extend_from_slice(extra);
    ctcr(&args)
}

const ROBOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../model/src/paper-3tube.toml");

#[test]
fn json_output_follows_the_contract_and_matches_the_library() {
    let out = ctcr(&[
        "fk",
        "--robot",
        ROBOT,
        "--alpha-deg",
        "30,-40,10",
        "--beta-mm",
        "-300,-200,-100",
        "--json",
    ]);
    ok(&out);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["converged"], true);
    let numbers = |key: &str| -> Vec<f64> {
        v[key]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let (tip, tangent) = (numbers("tip_mm"), numbers("tangent"));
    assert_eq!(v["uz0_per_m"].as_array().unwrap().len(), 3);
    assert!(v["iterations"].is_u64());
    let robot = ctcr_model::Robot::paper();
    let q = ctcr_model::Joints::from_deg_mm(&[30.0, -40.0, 10.0], &[-300.0, -200.0, -100.0]);
    let sol = ctcr_model::FkSolver::default().solve(&robot, &q).unwrap();
    for k in 0..3 {
        assert!((tip[k] - sol.tip_m[k] * 1e3).abs() < 1e-9);
        assert!((tangent[k] - sol.tangent()[k]).abs() < 1e-12);
    }
    let norm: f64 = tangent.iter().map(|t| t * t).sum::<f64>().sqrt();
    assert!((norm - 1.0).abs() < 1e-12);
}

#[test]
fn backbone_runs_from_the_base_plate_to_the_tip() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bb.csv");
    let out = fk_at_a_pose(&["--backbone", path.to_str().unwrap(), "--json"]);
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("s_mm,x_mm,y_mm,z_mm"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows[0], vec![0.0, 0.0, 0.0, 0.0]);
    assert!(rows
        .windows(2)
        .all(|w| w[1][0] > w[0][0] && w[1][0] - w[0][0] <= 1.0 + 1e-9));
    let last = rows.last().unwrap();
    // Tube 1 ends at β_1 + L_1 = −250 + 505 mm.
    assert!((last[0] - 255.0).abs() < 1e-9);
    for k in 0..3 {
        assert!((last[k + 1] - v["tip_mm"][k].as_f64().unwrap()).abs() < 1e-6);
    }
}

#[test]
fn batch_mode_solves_every_feasible_row_and_reports_the_others() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("configs.csv");
    let output = dir.path().join("out.csv");
    std::fs::write(
        &input,
        "alpha1_deg,alpha2_deg,alpha3_deg,beta1_mm,beta2_mm,beta3_mm,label\n\
         30,-40,10,-300,-200,-100,a\n\
         0,0,0,-300,-100,-200,b\n\
         1,2,NaN,-300,-200,-100,c\n\
         10,20,30,-250,-150,-50,d\n",
    )
    .unwrap();
    let out = ctcr(&[
        "fk",
        "--configs",
        input.to_str().unwrap(),
        "--out",
        output.to_str().unwrap(),
    ]);
    ok(&out);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("row 2") && err.contains("row 3"), "{err}");
    let mut r = csv::Reader::from_path(&output).unwrap();
    let h = r.headers().unwrap().clone();
    // The input's columns as they were, then the solution's.
    assert_eq!(
        h.iter().collect::<Vec<_>>().join(","),
        "alpha1_deg,alpha2_deg,alpha3_deg,beta1_mm,beta2_mm,beta3_mm,label,\
         tip_x_mm,tip_y_mm,tip_z_mm,tangent_x,tangent_y,tangent_z,converged,error"
    );
    let rows: Vec<csv::StringRecord> = r.records().map(|x| x.unwrap()).collect();
    let conv: Vec<&str> = rows
        .iter()
        .map(|x| &x[h.iter().position(|c| c == "converged").unwrap()])
        .collect();
    assert_eq!(conv, vec!["true", "false", "false", "true"]);
    let tip_x: f64 = rows[0][h.iter().position(|c| c == "tip_x_mm").unwrap()]
        .parse()
        .unwrap();
    assert!((tip_x - (-1.857726)).abs() < 1e-5);
}

#[test]
fn bad_fk_input_exits_2_with_one_error_line() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "[[tube]]\nod_mm = 1.0\nid_mm = 1.2\nstraight_mm = 1\ncurved_mm = 1\nkappa_per_m = 1\nyoungs_gpa = 50\npoisson = 0.3\n").unwrap();
    for out in [
        fk_one_tube(&bad),
        ctcr(&["fk", "--alpha-deg", "0,0", "--beta-mm", "-1,-1"]),
        ctcr(&["fk", "--alpha-deg", "0,0,0", "--beta-mm", "-300,-350,-100"]),
    ] {
        error_line(&out, 2);
    }
}

#[test]
fn a_batch_in_which_no_row_solves_exits_1_and_one_without_rows_exits_2() {
    let dir = tempfile::tempdir().unwrap();
    let header = "alpha1_deg,alpha2_deg,alpha3_deg,beta1_mm,beta2_mm,beta3_mm\n";
    let run = |name: &str, body: &str, out: &str| {
        let input = dir.path().join(name);
        std::fs::write(&input, format!("{header}{body}")).unwrap();
        ctcr(&["fk", "--configs", input.to_str().unwrap(), "--out", out])
    };
    let out_csv = dir.path().join("out.csv");
    // Every row read, none solvable (β order violated, a NaN): exit 1, and
    // the output still says why for each row.
    let out = run(
        "none.csv",
        "0,0,0,-300,-100,-200\n1,2,NaN,-300,-200,-100\n",
        out_csv.to_str().unwrap(),
    );
    one_error_line(&out, 1, "no configuration");
    let text = std::fs::read_to_string(&out_csv).unwrap();
    assert_eq!(
        text.lines().filter(|l| l.contains(",false,")).count(),
        2,
        "{text}"
    );
    // A header alone is unusable input.
    let out = run("empty.csv", "", out_csv.to_str().unwrap());
    assert_eq!(out.status.code(), Some(2));
    // One solvable row among them: success, written to standard output.
    let out = run(
        "one.csv",
        "0,0,0,-300,-100,-200\n30,-40,10,-300,-200,-100\n",
        "-",
    );
    ok(&out);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.starts_with("alpha1_deg,") && stdout.lines().count() == 3,
        "{stdout}"
    );
}

#[test]
fn robot_file_syntax_errors_give_the_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        "name = \"x\"\n[[tube]]\nod_mm = 1.0\nid_mm = \"thin\"\n",
    )
    .unwrap();
    let out = fk_one_tube(&bad);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("line 4, column 9"), "{err}");
}

#[test]
fn quiet_prints_nothing_but_json_asked_for_still_comes() {
    let out = fk_at_a_pose(&["--quiet"]);
    assert!(out.status.success());
    assert!(out.stdout.is_empty() && out.stderr.is_empty());
    let out = fk_at_a_pose(&["--quiet", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["converged"], true);
}

#[test]
fn the_tip_tolerance_chooses_the_steps_and_must_be_a_positive_length() {
    let tip = |tol: &str| {
        let out = fk_at_a_pose(&["--tolerance-mm", tol, "--json"]);
        ok(&out);
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        (0..3)
            .map(|k| v["tip_mm"][k].as_f64().unwrap())
            .collect::<Vec<_>>()
    };
    // A looser tolerance moves the tip, but within that tolerance.
    let (fine, coarse) = (tip("1e-7"), tip("1e-2"));
    let moved: f64 = (0..3)
        .map(|k| (fine[k] - coarse[k]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(moved < 1e-2, "{moved} mm");
    for bad in ["0", "-1", "nan"] {
        let out = ctcr(&[
            "fk",
            "--alpha-deg",
            "0,0,0",
            "--beta-mm",
            "-250,-150,-50",
            &format!("--tolerance-mm={bad}"),
        ]);
        assert_eq!(out.status.code(), Some(2), "{bad}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.lines().count() == 1 && err.contains("--tolerance-mm"),
            "{err}"
        );
    }
}
