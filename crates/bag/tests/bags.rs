//! Bags written here with the `mcap` crate (through `BagWriter` and
//! directly), read back with `Bag`: the container in every compression
//! with and without a summary, CDR in both byte orders, every message type
//! of the issue, the simulator's recordings calibrated against their known
//! truth and against the same data as CSV, and each bad input named.

use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::Path;

use ctcr_bag::cdr::{Endian, Value};
use ctcr_bag::{
    log_time_seconds, split_seconds, stamp_seconds, Bag, BagError, BagWriter, Compression,
    SignalRequest, Stamp, WriteOptions,
};
use ctcr_calib::{calibrate_loaded, io, SensorKind, Settings};
use ctcr_sim::{simulate, CircleTip, RecordingConfig};

fn p() -> &'static Path {
    Path::new("test.mcap")
}

/// A time as a bag holds it (whole nanoseconds) and reads it back.
fn as_stamped(t: f64) -> f64 {
    let (s, n) = split_seconds(t).unwrap();
    stamp_seconds(s.into(), n.into())
}

fn writer(options: WriteOptions) -> BagWriter<Cursor<Vec<u8>>> {
    BagWriter::new(p(), Cursor::new(Vec::new()), options).unwrap()
}

fn finish(w: BagWriter<Cursor<Vec<u8>>>) -> Vec<u8> {
    w.finish().unwrap().into_inner()
}

fn signal<'a>(topic: &'a str, sensor: SensorKind) -> SignalRequest<'a> {
    SignalRequest {
        topic,
        sensor,
        field: None,
        stamp: None,
        hall_background_mt: [0.0; 3],
    }
}

fn recording(kind: SensorKind, seed: u64) -> ctcr_sim::Recording {
    let cfg = RecordingConfig::for_sensor(kind, seed);
    let mut tip = CircleTip {
        radius_m: cfg.radius_mm * 1e-3,
        center_m: [0.0; 3],
    };
    simulate(&cfg, &mut tip).unwrap()
}

/// The simulator's recording as a bag of the sensor's ROS 2 types.
fn bag_of(rec: &ctcr_sim::Recording, kind: SensorKind, options: WriteOptions) -> Vec<u8> {
    let mut w = writer(options);
    for &(t, a) in &rec.joint {
        w.joint_state("/joint_states", "tube1", t, a).unwrap();
    }
    for (t, v) in &rec.signal {
        match kind {
            SensorKind::Inductive => w.float64("/inductive", *t, v[0]).unwrap(),
            SensorKind::Hall => w
                .magnetic_field("/hall", *t, "s", [v[0], v[1], v[2]])
                .unwrap(),
            SensorKind::Em => w.point("/em", *t, "s", [v[0], v[1], v[2]]).unwrap(),
        }
    }
    finish(w)
}

fn topic_of(kind: SensorKind) -> &'static str {
    match kind {
        SensorKind::Inductive => "/inductive",
        SensorKind::Hall => "/hall",
        SensorKind::Em => "/em",
    }
}

/// The container round trip: every compression, with and without the
/// summary section, gives back every sample (time to the nanosecond, the
/// joint in degrees through radians, the signal as written).
#[test]
fn every_compression_with_and_without_summary_reads_back() {
    let rec = recording(SensorKind::Inductive, 3);
    for compression in [Compression::None, Compression::Zstd, Compression::Lz4] {
        for summary in [true, false] {
            let options = WriteOptions {
                compression,
                summary,
                endian: Endian::Little,
            };
            let bytes = bag_of(&rec, SensorKind::Inductive, options);
            let bag = Bag::from_bytes(p(), bytes).unwrap();
            let joint = bag.joint("/joint_states", "tube1", None).unwrap();
            assert_eq!(joint.stamp, Stamp::Header);
            assert_eq!(joint.loaded.series.len(), rec.joint.len());
            for (k, &(t, a)) in rec.joint.iter().enumerate() {
                assert!((joint.loaded.series.time_s[k] - t).abs() <= 1e-9 * t.abs().max(1.0));
                assert!(
                    (joint.loaded.series.value[k] - a).abs() < 1e-12,
                    "{compression:?}"
                );
            }
            let s = bag
                .signal(&signal("/inductive", SensorKind::Inductive))
                .unwrap();
            // Float64 has no header: its times are the log times.
            assert_eq!(s.stamp, Stamp::Log);
            let values: Vec<f64> = rec.signal.iter().map(|r| r.1[0]).collect();
            assert_eq!(s.loaded.series.value, values);
            let topics = bag.topics().unwrap();
            assert_eq!(topics.len(), 2);
            let j = topics.iter().find(|t| t.topic == "/joint_states").unwrap();
            assert_eq!(j.message_type, "sensor_msgs/msg/JointState");
            assert_eq!(j.count, rec.joint.len());
            assert_eq!(j.joint_names, vec!["tube1".to_string()]);
            let (a, b) = j.span_s.unwrap();
            let want = (rec.joint.len() - 1) as f64 / (b - a);
            assert!((j.mean_rate_hz().unwrap() - want).abs() < 1e-9);
        }
    }
}

/// Big-endian CDR decodes to the same stream as little-endian.
#[test]
fn big_endian_messages_read_the_same() {
    let rec = recording(SensorKind::Hall, 5);
    let read = |endian| {
        let bytes = bag_of(
            &rec,
            SensorKind::Hall,
            WriteOptions {
                endian,
                ..WriteOptions::default()
            },
        );
        let bag = Bag::from_bytes(p(), bytes).unwrap();
        bag.signal(&signal("/hall", SensorKind::Hall))
            .unwrap()
            .loaded
    };
    let (le, be) = (read(Endian::Little), read(Endian::Big));
    assert_eq!(le.series, be.series);
    assert_eq!(le.columns, be.columns);
    assert_eq!(le.columns.len(), 3);
}

/// One bag per sensor kind from the recording simulator: the home found
/// from the bag is the simulated truth (within the calibration's accuracy
/// on this noise), and identical to the home from the same samples as CSV.
#[test]
fn simulated_recordings_calibrate_to_truth_and_equal_their_csv() {
    for (kind, seed) in [
        (SensorKind::Inductive, 1),
        (SensorKind::Hall, 4),
        (SensorKind::Em, 2),
    ] {
        let rec = recording(kind, seed);
        let bag = Bag::from_bytes(p(), bag_of(&rec, kind, WriteOptions::default())).unwrap();
        let joint = bag.joint("/joint_states", "tube1", None).unwrap().loaded;
        let sig = bag.signal(&signal(topic_of(kind), kind)).unwrap().loaded;
        let settings = Settings::new(kind);
        let from_bag = calibrate_loaded(&joint, &sig, &settings).unwrap();
        let err = from_bag.alpha_c_deg - rec.truth.alpha_true_deg;
        assert!(err.abs() < 0.05, "{kind}: error {err} deg");

        // The same data as CSV: the bag's nanosecond stamps, the joint
        // through radians, the signal in the bag's SI units back to the
        // CSV's (mT, mm).
        let joint_rows: Vec<(f64, f64)> = rec
            .joint
            .iter()
            .map(|&(t, a)| (as_stamped(t), a.to_radians().to_degrees()))
            .collect();
        let (to_si, from_si, columns): (f64, f64, &[&str]) = match kind {
            SensorKind::Inductive => (1.0, 1.0, &["value"]),
            SensorKind::Hall => (1e-3, 1e3, &["bx_mT", "by_mT", "bz_mT"]),
            SensorKind::Em => (1e-3, 1e3, &["x_mm", "y_mm", "z_mm"]),
        };
        let signal_rows: Vec<(f64, Vec<f64>)> = rec
            .signal
            .iter()
            .map(|(t, v)| {
                // Float64 carries no header: its time is the log time.
                let t = match kind {
                    SensorKind::Inductive => log_time_seconds({
                        let (s, n) = split_seconds(*t).unwrap();
                        s as u64 * 1_000_000_000 + n as u64
                    }),
                    _ => as_stamped(*t),
                };
                (t, v.iter().map(|x| x * to_si * from_si).collect())
            })
            .collect();
        let jcsv = io::joint_csv(&joint_rows);
        let scsv = io::signal_csv(columns, &signal_rows).unwrap();
        let jl = io::read_joint_bytes(Path::new("joint.csv"), jcsv.as_bytes()).unwrap();
        let sl = io::read_signal_bytes(Path::new("signal.csv"), scsv.as_bytes(), kind).unwrap();
        assert_eq!(jl.series, joint.series, "{kind}");
        assert_eq!(sl.series, sig.series, "{kind}");
        let from_csv = calibrate_loaded(&jl, &sl, &settings).unwrap();
        assert_eq!(from_csv.alpha_c_deg, from_bag.alpha_c_deg, "{kind}");
        assert_eq!(from_csv.alpha_c_std_err_deg, from_bag.alpha_c_std_err_deg);
    }
}

fn stamped(t: f64) -> Value {
    let (s, n) = split_seconds(t).unwrap();
    Value::Struct(vec![
        (
            "stamp".into(),
            Value::Struct(vec![
                ("sec".into(), Value::Int(s.into())),
                ("nanosec".into(), Value::UInt(n.into())),
            ]),
        ),
        ("frame_id".into(), Value::String("f".into())),
    ])
}

fn xyz(x: f64, y: f64, z: f64) -> Value {
    Value::Struct(vec![
        ("x".into(), Value::Float(x)),
        ("y".into(), Value::Float(y)),
        ("z".into(), Value::Float(z)),
    ])
}

/// PoseStamped and TransformStamped give the position in mm (y used),
/// Float32 the value; header stamps are the message times, `--stamp log`
/// the log times (here 10 s later, as a recorder that receives late).
#[test]
fn pose_transform_and_float32_with_either_stamp() {
    let mut w = writer(WriteOptions::default());
    let quat = Value::Struct(vec![
        ("x".into(), Value::Float(0.0)),
        ("y".into(), Value::Float(0.0)),
        ("z".into(), Value::Float(0.0)),
        ("w".into(), Value::Float(1.0)),
    ]);
    for k in 0..5 {
        let t = 100.0 + k as f64 * 0.5;
        let pose = Value::Struct(vec![
            ("header".into(), stamped(t)),
            (
                "pose".into(),
                Value::Struct(vec![
                    ("position".into(), xyz(0.001, 0.002 * k as f64, 0.003)),
                    ("orientation".into(), quat.clone()),
                ]),
            ),
        ]);
        w.write("/pose", "geometry_msgs/msg/PoseStamped", t + 10.0, &pose)
            .unwrap();
        let tf = Value::Struct(vec![
            ("header".into(), stamped(t)),
            ("child_frame_id".into(), Value::String("tip".into())),
            (
                "transform".into(),
                Value::Struct(vec![
                    ("translation".into(), xyz(0.0, -0.004 * k as f64, 0.0)),
                    ("rotation".into(), quat.clone()),
                ]),
            ),
        ]);
        w.write("/tf", "geometry_msgs/msg/TransformStamped", t, &tf)
            .unwrap();
        let f = Value::Struct(vec![("data".into(), Value::Float(0.25 * k as f64))]);
        w.write("/v32", "std_msgs/msg/Float32", t, &f).unwrap();
    }
    let bag = Bag::from_bytes(p(), finish(w)).unwrap();
    let pose = bag.signal(&signal("/pose", SensorKind::Em)).unwrap();
    assert_eq!(pose.stamp, Stamp::Header);
    assert_eq!(
        pose.loaded.series.time_s,
        vec![100.0, 100.5, 101.0, 101.5, 102.0]
    );
    for (k, y) in pose.loaded.series.value.iter().enumerate() {
        assert!((y - 2.0 * k as f64).abs() < 1e-12);
    }
    let log = bag
        .signal(&SignalRequest {
            stamp: Some(Stamp::Log),
            ..signal("/pose", SensorKind::Em)
        })
        .unwrap();
    assert_eq!(log.loaded.series.time_s[0], 110.0);
    let tf = bag.signal(&signal("/tf", SensorKind::Em)).unwrap();
    assert!((tf.loaded.series.value[4] + 16.0).abs() < 1e-12);
    let v = bag.signal(&signal("/v32", SensorKind::Inductive)).unwrap();
    assert_eq!(v.loaded.series.value, vec![0.0, 0.25, 0.5, 0.75, 1.0]);
    // A field named explicitly: the pose's z, as an EM value (m → mm).
    let z = bag
        .signal(&SignalRequest {
            field: Some("pose.position.z"),
            ..signal("/pose", SensorKind::Em)
        })
        .unwrap();
    assert!((z.loaded.series.value[0] - 3.0).abs() < 1e-12);
}

/// A bag with a JointState of two joints, a Float64, a channel without
/// messages, a JSON channel and a protobuf-schema channel.
fn awkward_bag() -> Vec<u8> {
    let mut w = mcap::WriteOptions::new()
        .create(Cursor::new(Vec::new()))
        .unwrap();
    let js = "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n\
              ===\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\
              ===\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";
    let schema = ctcr_bag::msg::Schema::parse("sensor_msgs/msg/JointState", js).unwrap();
    let sid = w
        .add_schema("sensor_msgs/msg/JointState", "ros2msg", js.as_bytes())
        .unwrap();
    let none = BTreeMap::new();
    let joints = w.add_channel(sid, "/joint_states", "cdr", &none).unwrap();
    let fsid = w
        .add_schema("std_msgs/msg/Float64", "ros2msg", b"float64 data\n")
        .unwrap();
    let float = w.add_channel(fsid, "/value", "cdr", &none).unwrap();
    w.add_channel(fsid, "/silent", "cdr", &none).unwrap();
    let json = w.add_channel(0, "/json", "json", &none).unwrap();
    let psid = w.add_schema("pkg.Msg", "protobuf", b"\x0a\x00").unwrap();
    let proto = w.add_channel(psid, "/proto", "protobuf", &none).unwrap();
    let fschema = ctcr_bag::msg::Schema::parse("std_msgs/msg/Float64", "float64 data\n").unwrap();
    for k in 0..4u64 {
        let t = 5.0 + k as f64;
        let msg = Value::Struct(vec![
            ("header".into(), stamped(t)),
            (
                "name".into(),
                Value::Array(vec![Value::String("a".into()), Value::String("b".into())]),
            ),
            (
                "position".into(),
                Value::Array(vec![Value::Float(0.1), Value::Float(0.2)]),
            ),
            ("velocity".into(), Value::Array(vec![])),
            ("effort".into(), Value::Array(vec![])),
        ]);
        let log_time = (5 + k) * 1_000_000_000;
        let header = |channel_id| mcap::records::MessageHeader {
            channel_id,
            sequence: k as u32,
            log_time,
            publish_time: log_time,
        };
        let data = ctcr_bag::cdr::encode(&schema, &msg, Endian::Little).unwrap();
        w.write_to_known_channel(&header(joints), &data).unwrap();
        let x = if k == 2 { f64::NAN } else { k as f64 };
        let fv = Value::Struct(vec![("data".into(), Value::Float(x))]);
        let data = ctcr_bag::cdr::encode(&fschema, &fv, Endian::Little).unwrap();
        w.write_to_known_channel(&header(float), &data).unwrap();
        w.write_to_known_channel(&header(json), b"{\"data\": 1}")
            .unwrap();
        w.write_to_known_channel(&header(proto), b"\x08\x01")
            .unwrap();
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

/// Each bad input of the issue is a typed error naming the topic and what
/// was found instead.
#[test]
fn bad_inputs_name_the_topic_and_what_was_found() {
    let bag = Bag::from_bytes(p(), awkward_bag()).unwrap();
    let e = bag.joint("/joints", "a", None).unwrap_err();
    assert!(matches!(e, BagError::NoTopic { .. }), "{e}");
    assert!(
        e.to_string().contains("/joints") && e.to_string().contains("/joint_states"),
        "{e}"
    );

    let e = bag.joint("/joint_states", "c", None).unwrap_err();
    assert!(matches!(e, BagError::NoJoint { .. }), "{e}");
    assert!(e.to_string().contains("a, b"), "{e}");
    let b = bag.joint("/joint_states", "b", None).unwrap();
    assert!((b.loaded.series.value[0] - 0.2f64.to_degrees()).abs() < 1e-12);

    let e = bag
        .signal(&signal("/joint_states", SensorKind::Hall))
        .unwrap_err();
    assert!(matches!(e, BagError::WrongType { .. }), "{e}");
    assert!(e.to_string().contains("sensor_msgs/msg/JointState"), "{e}");
    let e = bag.joint("/value", "a", None).unwrap_err();
    assert!(e.to_string().contains("std_msgs/msg/Float64"), "{e}");

    let e = bag
        .signal(&signal("/silent", SensorKind::Inductive))
        .unwrap_err();
    assert!(matches!(e, BagError::EmptyTopic { .. }), "{e}");

    let e = bag
        .signal(&signal("/json", SensorKind::Inductive))
        .unwrap_err();
    assert!(matches!(e, BagError::Encoding { .. }), "{e}");
    assert!(e.to_string().contains("'json'"), "{e}");
    let e = bag
        .signal(&signal("/proto", SensorKind::Inductive))
        .unwrap_err();
    assert!(e.to_string().contains("protobuf"), "{e}");

    // The calibration's own finiteness check, with the message named.
    let e = bag
        .signal(&signal("/value", SensorKind::Inductive))
        .unwrap_err();
    assert!(matches!(e, BagError::NotFinite { index: 2, .. }), "{e}");

    let e = bag
        .signal(&SignalRequest {
            stamp: Some(Stamp::Header),
            ..signal("/value", SensorKind::Inductive)
        })
        .unwrap_err();
    assert!(matches!(e, BagError::NoHeader { .. }), "{e}");

    let e = bag
        .signal(&SignalRequest {
            field: Some("velocity"),
            ..signal("/joint_states", SensorKind::Inductive)
        })
        .unwrap_err();
    assert!(matches!(e, BagError::NoField { .. }), "{e}");

    let topics = bag.topics().unwrap();
    let silent = topics.iter().find(|t| t.topic == "/silent").unwrap();
    assert_eq!((silent.count, silent.mean_rate_hz()), (0, None));
}

/// A file cut anywhere (a recorder killed mid-write) is refused as
/// truncated; other bytes are not MCAP.
#[test]
fn truncated_and_foreign_files_are_refused() {
    let rec = recording(SensorKind::Em, 7);
    for summary in [true, false] {
        let bytes = bag_of(
            &rec,
            SensorKind::Em,
            WriteOptions {
                summary,
                ..WriteOptions::default()
            },
        );
        for cut in [bytes.len() - 1, bytes.len() / 2, 40] {
            let e = Bag::from_bytes(p(), bytes[..cut].to_vec()).err().unwrap();
            assert!(matches!(e, BagError::Truncated { .. }), "cut at {cut}: {e}");
        }
        // Cut in the data and given a new end: the records themselves end early.
        let mut spliced = bytes[..bytes.len() / 2].to_vec();
        spliced.extend_from_slice(b"\x89MCAP0\r\n");
        let e = Bag::from_bytes(p(), spliced).err().unwrap();
        assert!(
            matches!(e, BagError::Truncated { .. } | BagError::Corrupt { .. }),
            "{e}"
        );
    }
    let e = Bag::from_bytes(p(), b"time_s,value\n0,1\n".to_vec())
        .err()
        .unwrap();
    assert!(matches!(e, BagError::NotMcap { .. }), "{e}");
}

/// Header stamps a publisher never filled in (all zero) are refused with
/// the way out, the log time (the CLI names its flag, `--stamp log`),
/// which then reads the log times.
#[test]
fn unset_header_stamps_are_refused_and_log_time_reads_them() {
    let mut w = writer(WriteOptions::default());
    for k in 0..4 {
        let state = Value::Struct(vec![
            ("header".into(), stamped(0.0)),
            ("name".into(), Value::Array(vec![Value::String("j".into())])),
            ("position".into(), Value::Array(vec![Value::Float(0.5)])),
            ("velocity".into(), Value::Array(vec![])),
            ("effort".into(), Value::Array(vec![])),
        ]);
        w.write("/js", "sensor_msgs/msg/JointState", 3.0 + k as f64, &state)
            .unwrap();
    }
    let bag = Bag::from_bytes(p(), finish(w)).unwrap();
    let e = bag.joint("/js", "j", None).unwrap_err();
    assert!(
        matches!(
            e,
            BagError::ZeroStamps {
                zero: 4,
                total: 4,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("use the bag's log time"), "{e}");
    assert!(!e.to_string().contains("--stamp"), "{e}");
    let log = bag.joint("/js", "j", Some(Stamp::Log)).unwrap();
    assert_eq!(log.loaded.series.time_s, vec![3.0, 4.0, 5.0, 6.0]);
    assert!((log.loaded.series.value[0] - 0.5f64.to_degrees()).abs() < 1e-12);
}
