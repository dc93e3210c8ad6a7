//! The bench files shipped in `benches/` stay valid: each parses, its
//! device tables pass their drivers' checks, and it plans the paper robot.

use ctcr_bench::{BenchFile, Session};
use ctcr_model::{Robot, PAPER_ROBOT_TOML};

#[test]
fn every_shipped_bench_file_parses_checks_and_plans() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../benches");
    let mut seen = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "toml") {
            continue;
        }
        let text = std::fs::read_to_string(&path).unwrap();
        let bench =
            BenchFile::from_toml_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        bench
            .check()
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(
            !bench.is_simulated(),
            "{}: names real drivers",
            path.display()
        );
        let plan = Session::new(&Robot::paper(), PAPER_ROBOT_TOML, bench, &dir)
            .plan()
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(plan.tubes.len(), 3);
        seen += 1;
    }
    assert!(seen >= 4, "the examples are there ({seen})");
}
