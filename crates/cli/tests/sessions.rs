//! Session folders through the CLI: never overwritten or mixed silently,
//! resumed only when the settings match, and bench settings checked before
//! planning.

use std::process::Output;

mod common;
use common::{ctcr, read_json, sole_error_line};

/// Exit `code` and standard error one `error:` line mentioning `needle`.
fn one_error_line(o: &Output, code: i32, needle: &str) {
    let line = sole_error_line(o, code);
    assert!(line.contains(needle), "{line}");
}

#[test]
fn out_into_a_session_is_refused_unless_resume_or_overwrite() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("s");
    let d = dir.to_str().unwrap();
    assert!(ctcr(&["run", "--out", d]).status.success());
    let first = std::fs::read_to_string(dir.join("result.json")).unwrap();
    // Again into it: refused, nothing touched.
    one_error_line(&ctcr(&["run", "--out", d, "--seed", "2"]), 2, "--resume");
    assert_eq!(
        std::fs::read_to_string(dir.join("result.json")).unwrap(),
        first
    );
    // A finished session has nothing to resume.
    one_error_line(&ctcr(&["run", "--resume", d]), 2, "nothing to resume");
    // --overwrite replaces it whole: a stale round of the old run is gone.
    std::fs::create_dir_all(dir.join("tube1/round9")).unwrap();
    std::fs::write(dir.join("tube1/round9/joint.csv"), "time_s,alpha_deg\n").unwrap();
    let o = ctcr(&["run", "--out", d, "--seed", "2", "--overwrite"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        !dir.join("tube1/round9").exists(),
        "nothing of the old run is left"
    );
    let second: serde_json::Value = read_json(&dir.join("result.json"));
    assert_eq!(second["seed"], 2);
    // --overwrite only replaces session folders.
    std::fs::write(dir.join("notes.txt"), "mine").unwrap();
    one_error_line(&ctcr(&["run", "--out", d, "--overwrite"]), 2, "notes.txt");
    assert!(dir.join("notes.txt").exists());
}

#[test]
fn a_resume_with_another_seed_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("s");
    let d = dir.to_str().unwrap();
    assert!(ctcr(&["run", "--out", d, "--seed", "3"]).status.success());
    // Pretend the run was cut: its final copies and settled state gone.
    for t in 1..=3 {
        let td = dir.join(format!("tube{t}"));
        for f in ["joint.csv", "signal.csv", "complete.json"] {
            let _ = std::fs::remove_file(td.join(f));
        }
        let _ = std::fs::remove_dir_all(td.join("from-above"));
    }
    one_error_line(
        &ctcr(&["run", "--resume", d, "--seed", "4"]),
        2,
        "seed differs",
    );
    let o = ctcr(&["run", "--resume", d, "--seed", "3"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("(resumed)"));
}

#[test]
fn plan_says_what_to_change_when_the_gap_does_not_suit_the_sensor() {
    let tmp = tempfile::tempdir().unwrap();
    let bench = tmp.path().join("bench.toml");
    std::fs::write(&bench, "sensor = \"inductive\"\ngap_mm = 6.0\n").unwrap();
    let b = bench.to_str().unwrap();
    one_error_line(&ctcr(&["plan", "--bench", b]), 2, "gap_mm");
    one_error_line(&ctcr(&["run", "--bench", b]), 2, "between 0.3 and 2 mm");
    std::fs::write(&bench, "sensor = \"hall\"\ngap_mm = 1.0\n").unwrap();
    one_error_line(&ctcr(&["plan", "--bench", b]), 2, "saturates");
    std::fs::write(&bench, "sensor = \"hall\"\ngap_mm = 4.0\n").unwrap();
    assert!(ctcr(&["plan", "--bench", b]).status.success());
}

#[test]
fn bench_file_errors_give_line_and_column() {
    let tmp = tempfile::tempdir().unwrap();
    let bench = tmp.path().join("bench.toml");
    std::fs::write(&bench, "seed = 1\n[workflow]\nmax_rounds = = 3\n").unwrap();
    one_error_line(
        &ctcr(&["plan", "--bench", bench.to_str().unwrap()]),
        2,
        "line 3, column",
    );
}

/// An emulator operator without its address is a typed bench-file error;
/// the CLI adds where the address comes from.
#[test]
fn an_emulator_operator_without_an_address_says_where_it_comes_from() {
    let tmp = tempfile::tempdir().unwrap();
    let bench = tmp.path().join("bench.toml");
    std::fs::write(&bench, "[operator]\ndriver = \"emulator\"\n").unwrap();
    let o = ctcr(&["run", "--bench", bench.to_str().unwrap()]);
    one_error_line(
        &o,
        2,
        "needs address = \"127.0.0.1:PORT\" (printed by ctcr emulate)",
    );
}
