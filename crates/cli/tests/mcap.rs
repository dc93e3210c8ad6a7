//! `ctcr inspect` and `ctcr calibrate --mcap` on ROS 2 bags written here,
//! and `ctcr run --mcap`'s session.mcap read back: the same pipeline as
//! CSV (same homes, `--json`, `--plot`, `--report`), and each bad input of
//! the issue one `error:` line naming the topic, exit 2.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Output;

use ctcr_bag::cdr::{encode, Endian, Value};
use ctcr_bag::msg::Schema;
use ctcr_bag::{BagWriter, WriteOptions};
use ctcr_calib::SensorKind;

mod common;
use common::{calibrate_csv, ctcr, ok, read_json, simulate_recording, sole_error_line};

fn json(out: &Output) -> serde_json::Value {
    serde_json::from_str(&ok(out)).expect("standard output is the JSON alone")
}

/// Exit 2 and exactly one stderr line, `error: …`, containing every `want`.
fn refused(out: &Output, want: &[&str]) {
    let line = sole_error_line(out, 2);
    for w in want {
        assert!(line.contains(w), "'{w}' not in: {line}");
    }
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A simulated recording (CSV) and the same recording as a bag.
fn simulate(dir: &Path, sensor: &str, seed: &str) -> std::path::PathBuf {
    simulate_recording(dir, sensor, seed, &[]);
    let bag = dir.join("rec.mcap");
    let mut w = BagWriter::create(&bag, WriteOptions::default()).unwrap();
    let kind: SensorKind = sensor.parse().unwrap();
    w.recording("/rec", "tube1", dir, kind, &BTreeMap::new())
        .unwrap();
    w.finish().unwrap().into_inner().unwrap();
    bag
}

/// `ctcr calibrate --mcap` on [`simulate`]'s bag, then `extra`.
fn calibrate_bag(sensor: &str, bag: &Path, extra: &[&str]) -> Output {
    calibrate_with(
        bag,
        sensor,
        ["/rec/joint_states", "tube1", "/rec/signal"],
        extra,
    )
}

/// `ctcr calibrate --mcap file` of `sensor` from the joint topic, joint
/// name and signal topic in `streams`, then `extra`.
fn calibrate_with(file: &Path, sensor: &str, streams: [&str; 3], extra: &[&str]) -> Output {
    let [joint_topic, joint, signal] = streams;
    let mut args = vec![
        "calibrate",
        "--sensor",
        sensor,
        "--mcap",
        s(file),
        "--joint-topic",
        joint_topic,
        "--joint-name",
        joint,
        "--signal-topic",
        signal,
    ];
    args.extend_from_slice(extra);
    ctcr(&args)
}

/// The bag's home is the CSV's: they differ only by the bag's stamps in
/// whole nanoseconds and SI units, ≪ the standard error.
fn assert_same_home(from_bag: &serde_json::Value, from_csv: &serde_json::Value, what: &str) {
    let a = from_bag["alpha_c_deg"].as_f64().unwrap();
    let b = from_csv["alpha_c_deg"].as_f64().unwrap();
    let sigma = from_csv["alpha_c_std_err_deg"].as_f64().unwrap();
    assert!((a - b).abs() < 1e-3 * sigma, "{what}: bag {a}, csv {b}");
}

fn truth(dir: &Path) -> f64 {
    let t: serde_json::Value = read_json(&dir.join("truth.json"));
    t["alpha_true_deg"].as_f64().unwrap()
}

/// Per sensor kind (Float64, MagneticField, PointStamped): the home from
/// the bag is the simulated truth and the CSV's home. The bag holds stamps
/// in whole nanoseconds and SI units, so the two inputs differ by that
/// rounding alone (≪ the standard error); the library tests show exact
/// equality for data that is the same to the bit.
#[test]
fn calibrate_from_a_bag_matches_the_csv_and_the_truth_for_every_sensor() {
    let tmp = tempfile::tempdir().unwrap();
    for (sensor, seed) in [("inductive", "3"), ("hall", "4"), ("em", "5")] {
        let dir = tmp.path().join(sensor);
        let bag = simulate(&dir, sensor, seed);
        let from_bag = json(&calibrate_bag(sensor, &bag, &["--json", "-"]));
        let from_csv = json(&calibrate_csv(
            sensor,
            &dir.join("signal.csv"),
            &dir.join("joint.csv"),
            &["--json", "-"],
        ));
        assert_same_home(&from_bag, &from_csv, sensor);
        let a = from_bag["alpha_c_deg"].as_f64().unwrap();
        assert!((a - truth(&dir)).abs() < 0.05, "{sensor}: {a} vs truth");
        for key in ["alpha_cl_deg", "alpha_cr_deg", "segments_s", "passes"] {
            assert!(from_bag.get(key).is_some(), "{sensor}: no {key}");
        }
        assert_eq!(from_bag["warnings"], from_csv["warnings"], "{sensor}");
    }
}

/// `--plot` and `--report` from a bag write the same outputs as from CSV;
/// `--stamp log` reads the log times (here equal to the stamps).
#[test]
fn plot_report_and_log_stamps_work_from_a_bag() {
    let tmp = tempfile::tempdir().unwrap();
    let bag = simulate(tmp.path(), "hall", "6");
    let plot = tmp.path().join("fit.svg");
    let report = tmp.path().join("r.html");
    let out = calibrate_bag(
        "hall",
        &bag,
        &["--plot", s(&plot), "--report", s(&report), "--stamp", "log"],
    );
    let text = ok(&out);
    assert!(text.contains("hall recording"), "{text}");
    assert!(std::fs::read_to_string(&plot).unwrap().starts_with("<svg"));
    let html = std::fs::read_to_string(&report).unwrap();
    assert!(html.contains("rec.mcap"), "the report lists the bag");
}

/// `ctcr inspect`: topics, types, counts, span, rate and joint names, also
/// as JSON.
#[test]
fn inspect_lists_topics_types_counts_and_joint_names() {
    let tmp = tempfile::tempdir().unwrap();
    let bag = simulate(tmp.path(), "em", "2");
    let joints = std::fs::read_to_string(tmp.path().join("joint.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    let text = ok(&ctcr(&["inspect", s(&bag)]));
    assert!(text.contains("/rec/joint_states"), "{text}");
    assert!(text.contains("geometry_msgs/msg/PointStamped"), "{text}");
    assert!(text.contains("joints: tube1"), "{text}");
    assert!(text.contains(&joints.to_string()), "{text}");
    let j = json(&ctcr(&["inspect", s(&bag), "--json", "-"]));
    let topics = j["topics"].as_array().unwrap();
    assert_eq!(topics.len(), 2);
    let js = topics
        .iter()
        .find(|t| t["topic"] == "/rec/joint_states")
        .unwrap();
    assert_eq!(js["messages"].as_u64().unwrap() as usize, joints);
    assert_eq!(js["joint_names"][0], "tube1");
    let span = js["end_s"].as_f64().unwrap() - js["start_s"].as_f64().unwrap();
    let rate = js["mean_rate_hz"].as_f64().unwrap();
    assert!((rate - (joints - 1) as f64 / span).abs() < 1e-6);
}

/// A bag with a usable JointState (`/js`, joint `j1`) beside a Float64
/// topic without messages (`/quiet`), a JSON-encoded topic (`/json`) and a
/// big-endian Float64 (`/value`), lz4-compressed, written with the `mcap`
/// crate directly.
fn awkward(path: &Path) {
    let file = std::fs::File::create(path).unwrap();
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Lz4))
        .create(std::io::BufWriter::new(file))
        .unwrap();
    let none = BTreeMap::new();
    let js_text = ctcr_bag::schema_text("sensor_msgs/msg/JointState").unwrap();
    let js_schema = Schema::parse("sensor_msgs/msg/JointState", &js_text).unwrap();
    let jid = w
        .add_schema("sensor_msgs/msg/JointState", "ros2msg", js_text.as_bytes())
        .unwrap();
    let js = w.add_channel(jid, "/js", "cdr", &none).unwrap();
    let fid = w
        .add_schema("std_msgs/msg/Float64", "ros2msg", b"float64 data\n")
        .unwrap();
    let value = w.add_channel(fid, "/value", "cdr", &none).unwrap();
    w.add_channel(fid, "/quiet", "cdr", &none).unwrap();
    let json = w.add_channel(0, "/json", "json", &none).unwrap();
    let schema = Schema::parse("std_msgs/msg/Float64", "float64 data\n").unwrap();
    for k in 0..3u64 {
        let header = |channel_id| mcap::records::MessageHeader {
            channel_id,
            sequence: k as u32,
            log_time: (k + 1) * 1_000_000_000,
            publish_time: 0,
        };
        let stamp = Value::Struct(vec![
            ("sec".into(), Value::Int(k as i64 + 1)),
            ("nanosec".into(), Value::UInt(0)),
        ]);
        let state = Value::Struct(vec![
            (
                "header".into(),
                Value::Struct(vec![
                    ("stamp".into(), stamp),
                    ("frame_id".into(), Value::String(String::new())),
                ]),
            ),
            (
                "name".into(),
                Value::Array(vec![Value::String("j1".into())]),
            ),
            (
                "position".into(),
                Value::Array(vec![Value::Float(0.1 * k as f64)]),
            ),
            ("velocity".into(), Value::Array(vec![])),
            ("effort".into(), Value::Array(vec![])),
        ]);
        let data = encode(&js_schema, &state, Endian::Little).unwrap();
        w.write_to_known_channel(&header(js), &data).unwrap();
        let v = Value::Struct(vec![("data".into(), Value::Float(k as f64))]);
        let data = encode(&schema, &v, Endian::Big).unwrap();
        w.write_to_known_channel(&header(value), &data).unwrap();
        w.write_to_known_channel(&header(json), b"{}").unwrap();
    }
    w.finish().unwrap();
}

fn calibrate(file: &Path, sensor: &str, joint_topic: &str, joint: &str, signal: &str) -> Output {
    calibrate_with(file, sensor, [joint_topic, joint, signal], &[])
}

/// Each bad input of the issue: one `error:` line naming the topic and
/// what was found, exit 2.
#[test]
fn bad_bag_inputs_exit_2_with_one_line_naming_the_topic() {
    let tmp = tempfile::tempdir().unwrap();
    let bag = simulate(tmp.path(), "inductive", "1");
    // A topic not in the file: the topics that are.
    refused(
        &calibrate(&bag, "inductive", "/joints", "tube1", "/rec/signal"),
        &["/joints", "/rec/joint_states"],
    );
    // A joint name not in the JointState: the names that are.
    refused(
        &calibrate(
            &bag,
            "inductive",
            "/rec/joint_states",
            "tube7",
            "/rec/signal",
        ),
        &["tube7", "/rec/joint_states", "tube1"],
    );
    // A type that does not fit the sensor, or the joint stream.
    refused(
        &calibrate(&bag, "hall", "/rec/joint_states", "tube1", "/rec/signal"),
        &[
            "/rec/signal",
            "std_msgs/msg/Float64",
            "sensor_msgs/msg/MagneticField",
        ],
    );
    refused(
        &calibrate(&bag, "inductive", "/rec/signal", "tube1", "/rec/signal"),
        &["/rec/signal", "std_msgs/msg/Float64", "JointState"],
    );
    // A truncated file.
    let bytes = std::fs::read(&bag).unwrap();
    let cut = tmp.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    refused(
        &calibrate(
            &cut,
            "inductive",
            "/rec/joint_states",
            "tube1",
            "/rec/signal",
        ),
        &["cut.mcap", "truncated"],
    );
    refused(&ctcr(&["inspect", s(&cut)]), &["truncated"]);
    // Not a bag at all.
    refused(
        &ctcr(&["inspect", s(&tmp.path().join("signal.csv"))]),
        &["not an MCAP file"],
    );

    let odd = tmp.path().join("odd.mcap");
    awkward(&odd);
    // An empty topic.
    refused(
        &calibrate(&odd, "inductive", "/js", "j1", "/quiet"),
        &["/quiet", "std_msgs/msg/Float64", "no messages"],
    );
    // An unknown encoding.
    refused(
        &calibrate(&odd, "inductive", "/js", "j1", "/json"),
        &["/json", "'json'", "cdr"],
    );
    // The big-endian Float64 is read (a calibration of three samples then
    // fails for want of data, exit 2, after reading both streams).
    refused(
        &calibrate(&odd, "inductive", "/js", "j1", "/value"),
        &["samples"],
    );
    let text = ok(&ctcr(&["inspect", s(&odd)]));
    assert!(
        text.contains("/quiet") && text.contains("encoding json"),
        "{text}"
    );
    assert!(text.contains("joints: j1"), "{text}");
}

/// `ctcr run --mcap`: session.mcap beside the CSVs holds every recording,
/// and a recording calibrated from it gives the home of its CSV files;
/// `--overwrite` counts it as a session file.
#[test]
fn run_writes_a_session_mcap_that_reads_back() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("s");
    let run = |flag: &str| {
        ok(&ctcr(&[
            "run",
            "--sensor",
            "hall",
            "--out",
            s(&dir),
            flag,
            "--no-report",
            "--quiet",
        ]))
    };
    run("--mcap");
    let bag = dir.join("session.mcap");
    let j = json(&ctcr(&["inspect", s(&bag), "--json", "-"]));
    let topics: Vec<&str> = j["topics"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["topic"].as_str().unwrap())
        .collect();
    assert!(topics.contains(&"/tube1/round1/joint_states"), "{topics:?}");
    assert!(
        topics.contains(&"/tube3/round2/from_above/signal"),
        "{topics:?}"
    );
    let field = j["topics"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["topic"] == "/tube2/round1/signal")
        .unwrap();
    assert_eq!(field["message_type"], "sensor_msgs/msg/MagneticField");
    let rec = dir.join("tube2").join("round1");
    let from_bag = json(&calibrate_with(
        &bag,
        "hall",
        [
            "/tube2/round1/joint_states",
            "tube2",
            "/tube2/round1/signal",
        ],
        &["--json", "-"],
    ));
    let from_csv = json(&calibrate_csv(
        "hall",
        &rec.join("signal.csv"),
        &rec.join("joint.csv"),
        &["--json", "-"],
    ));
    assert_same_home(&from_bag, &from_csv, "tube 2");
    // Header stamps are the log times: no clock warning, like the CSV.
    assert_eq!(from_bag["warnings"], from_csv["warnings"]);
    // --overwrite replaces a session holding a session.mcap.
    run("--overwrite");
    assert!(
        !bag.exists(),
        "--overwrite without --mcap leaves no stale bag"
    );
}

/// A joint stamped by its header beside a Float64 (log time only), where
/// the header stamps are not the log times: the two clocks may differ, and
/// the result's warnings say so.
#[test]
fn streams_on_different_clocks_are_warned_about() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("clocks.mcap");
    let mut w = BagWriter::create(&path, WriteOptions::default()).unwrap();
    let schema_text = ctcr_bag::schema_text("sensor_msgs/msg/JointState").unwrap();
    assert!(schema_text.contains("MSG: builtin_interfaces/Time"));
    for k in 0..20 {
        let t = 10.0 + k as f64 * 0.1;
        let stamp = Value::Struct(vec![
            ("sec".into(), Value::Int(t.floor() as i64)),
            (
                "nanosec".into(),
                Value::UInt(((t - t.floor()) * 1e9).round() as u64),
            ),
        ]);
        let state = Value::Struct(vec![
            (
                "header".into(),
                Value::Struct(vec![
                    ("stamp".into(), stamp),
                    ("frame_id".into(), Value::String(String::new())),
                ]),
            ),
            ("name".into(), Value::Array(vec![Value::String("j".into())])),
            (
                "position".into(),
                Value::Array(vec![Value::Float(0.01 * k as f64)]),
            ),
            ("velocity".into(), Value::Array(vec![])),
            ("effort".into(), Value::Array(vec![])),
        ]);
        // Received 0.25 s after it was stamped.
        w.write("/js", "sensor_msgs/msg/JointState", t + 0.25, &state)
            .unwrap();
        w.float64("/v", t, (k as f64 * 0.3).sin()).unwrap();
    }
    w.finish().unwrap().into_inner().unwrap();
    let out = ctcr(&[
        "calibrate",
        "--sensor",
        "inductive",
        "--mcap",
        s(&path),
        "--joint-topic",
        "/js",
        "--joint-name",
        "j",
        "--signal-topic",
        "/v",
        "--json",
        "-",
    ]);
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let warnings = j["warnings"].to_string();
    assert!(
        warnings.contains("/js is stamped by header.stamp") && warnings.contains("log time"),
        "{warnings}"
    );
}

/// The bag library's errors name no flag; the CLI adds the one that helps:
/// `ctcr inspect` for a missing topic, `--joint-name` for a missing joint,
/// `--signal-field` for a signal topic of another type, `--stamp log` for
/// header stamps a topic does not have.
#[test]
fn the_cli_adds_the_flag_that_helps_to_bag_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let bag = simulate(tmp.path(), "inductive", "6");
    let run = |joint_topic: &str, joint: &str, signal_topic: &str| {
        calibrate(&bag, "hall", joint_topic, joint, signal_topic)
    };
    refused(
        &run("/nowhere", "tube1", "/rec/signal"),
        &["/nowhere", "see `ctcr inspect"],
    );
    refused(
        &run("/rec/joint_states", "tube9", "/rec/signal"),
        &["tube9", "give one of them with --joint-name"],
    );
    refused(
        &run("/rec/joint_states", "tube1", "/rec/signal"),
        &["sensor_msgs/msg/MagneticField", "--signal-field"],
    );
    refused(
        &calibrate_bag("inductive", &bag, &["--stamp", "header"]),
        &[
            "/rec/signal",
            "no header.stamp; use the bag's log time (--stamp log)",
        ],
    );
}
