//! Writing ctcr's streams as a ROS 2 bag (MCAP, CDR, ros2msg schemas).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};

use ctcr_calib::io::{self, Layout};
use ctcr_sensors::SensorKind;

use crate::cdr::{self, Endian, Value};
use crate::msg::Schema;
use crate::{split_seconds, BagError};

const TIME: &str = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";
const HEADER: &str = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n";
const SEP: &str =
    "================================================================================\n";

/// The ros2msg schemas the writer knows, by type name, as rosbag2 stores
/// them (the type's text, then each type it uses after a `=` line).
pub const SCHEMAS: &[(&str, &str)] = &[
    ("std_msgs/msg/Float64", "float64 data\n"),
    ("std_msgs/msg/Float32", "float32 data\n"),
    (
        "sensor_msgs/msg/JointState",
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
    ),
    (
        "sensor_msgs/msg/MagneticField",
        "std_msgs/Header header\ngeometry_msgs/Vector3 magnetic_field\nfloat64[9] magnetic_field_covariance\n",
    ),
    (
        "geometry_msgs/msg/PointStamped",
        "std_msgs/Header header\ngeometry_msgs/Point point\n",
    ),
    (
        "geometry_msgs/msg/PoseStamped",
        "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
    ),
    (
        "geometry_msgs/msg/TransformStamped",
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n",
    ),
];

/// The full ros2msg schema of a type in [`SCHEMAS`], as a bag stores it:
/// its own fields, then the definitions of every type it uses.
pub fn schema_text(message_type: &str) -> Option<String> {
    let own = SCHEMAS.iter().find(|(n, _)| *n == message_type)?.1;
    let deps: &[&str] = match message_type {
        "sensor_msgs/msg/MagneticField" => &["MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"],
        "geometry_msgs/msg/PointStamped" => &["MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n"],
        "geometry_msgs/msg/PoseStamped" => &[
            "MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
            "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n",
            "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
        ],
        "geometry_msgs/msg/TransformStamped" => &[
            "MSG: geometry_msgs/Transform\ngeometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
            "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n",
            "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
        ],
        _ => &[],
    };
    let header = own.contains("std_msgs/Header");
    let mut text = own.to_string();
    for d in deps
        .iter()
        .copied()
        .chain(header.then_some(HEADER))
        .chain(header.then_some(TIME))
    {
        text.push_str(SEP);
        text.push_str(d);
    }
    Some(text)
}

/// Chunk compression of a written bag.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Compression {
    /// Uncompressed chunks.
    None,
    /// zstd (rosbag2's default for MCAP).
    #[default]
    Zstd,
    /// lz4.
    Lz4,
}

/// How a bag is written.
#[derive(Debug, Clone, Copy)]
pub struct WriteOptions {
    /// Chunk compression.
    pub compression: Compression,
    /// Whether to write the summary section (channel and schema copies,
    /// statistics, chunk indexes); without it readers scan the data.
    pub summary: bool,
    /// Byte order of the CDR messages.
    pub endian: Endian,
}

impl Default for WriteOptions {
    fn default() -> Self {
        Self {
            compression: Compression::Zstd,
            summary: true,
            endian: Endian::Little,
        }
    }
}

/// A bag being written.
pub struct BagWriter<W: Write + Seek> {
    path: PathBuf,
    inner: mcap::Writer<W>,
    endian: Endian,
    schemas: BTreeMap<String, (u16, Schema)>,
    channels: BTreeMap<String, (u16, String, u32)>,
}

/// A message's `header` at `time_s`.
fn header(time_s: f64, frame_id: &str, what: &str) -> Result<Value, BagError> {
    let (sec, nanosec) = split_seconds(time_s).ok_or_else(|| BagError::BadTime {
        what: what.into(),
        time_s,
    })?;
    Ok(Value::Struct(vec![
        (
            "stamp".into(),
            Value::Struct(vec![
                ("sec".into(), Value::Int(sec.into())),
                ("nanosec".into(), Value::UInt(nanosec.into())),
            ]),
        ),
        ("frame_id".into(), Value::String(frame_id.into())),
    ]))
}

fn xyz(v: [f64; 3]) -> Value {
    Value::Struct(vec![
        ("x".into(), Value::Float(v[0])),
        ("y".into(), Value::Float(v[1])),
        ("z".into(), Value::Float(v[2])),
    ])
}

fn floats(v: &[f64]) -> Value {
    Value::Array(v.iter().map(|&x| Value::Float(x)).collect())
}

impl BagWriter<BufWriter<File>> {
    /// Creates the file `path`.
    pub fn create(path: &Path, options: WriteOptions) -> Result<Self, BagError> {
        let f = File::create(path).map_err(|source| BagError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::new(path, BufWriter::new(f), options)
    }
}

impl<W: Write + Seek> BagWriter<W> {
    /// A bag written to `out` (`path` names it in errors).
    pub fn new(path: &Path, out: W, options: WriteOptions) -> Result<Self, BagError> {
        let compression = match options.compression {
            Compression::None => None,
            Compression::Zstd => Some(mcap::Compression::Zstd),
            Compression::Lz4 => Some(mcap::Compression::Lz4),
        };
        let mut opts = mcap::WriteOptions::new()
            .compression(compression)
            .profile("ros2")
            .library(concat!("ctcr ", env!("CARGO_PKG_VERSION")));
        if !options.summary {
            opts = opts.emit_summary_records(false).emit_summary_offsets(false);
        }
        let inner = opts.create(out).map_err(|e| BagError::Write {
            path: path.to_path_buf(),
            detail: e.to_string(),
        })?;
        Ok(Self {
            path: path.to_path_buf(),
            inner,
            endian: options.endian,
            schemas: BTreeMap::new(),
            channels: BTreeMap::new(),
        })
    }

    fn failed(&self, e: impl std::fmt::Display) -> BagError {
        BagError::Write {
            path: self.path.clone(),
            detail: e.to_string(),
        }
    }

    /// Declares `topic` of a known `message_type` (see [`SCHEMAS`]) with
    /// channel metadata; writing to a topic declares it too.
    pub fn channel(
        &mut self,
        topic: &str,
        message_type: &str,
        metadata: &BTreeMap<String, String>,
    ) -> Result<(), BagError> {
        if self.channels.contains_key(topic) {
            return Ok(());
        }
        if !self.schemas.contains_key(message_type) {
            let text = schema_text(message_type)
                .ok_or_else(|| self.failed(format!("no schema for {message_type}")))?;
            let schema = Schema::parse(message_type, &text)?;
            let id = self
                .inner
                .add_schema(message_type, "ros2msg", text.as_bytes())
                .map_err(|e| self.failed(e))?;
            self.schemas.insert(message_type.into(), (id, schema));
        }
        let schema_id = self.schemas[message_type].0;
        let id = self
            .inner
            .add_channel(schema_id, topic, "cdr", metadata)
            .map_err(|e| self.failed(e))?;
        self.channels
            .insert(topic.into(), (id, message_type.into(), 0));
        Ok(())
    }

    /// Writes one message (`value` of `message_type`) logged at `time_s`.
    pub fn write(
        &mut self,
        topic: &str,
        message_type: &str,
        time_s: f64,
        value: &Value,
    ) -> Result<(), BagError> {
        self.channel(topic, message_type, &BTreeMap::new())?;
        let (id, ty, seq) = self.channels[topic].clone();
        if ty != message_type {
            return Err(self.failed(format!("topic {topic} is {ty}, not {message_type}")));
        }
        let data = cdr::encode(&self.schemas[message_type].1, value, self.endian)
            .map_err(|e| self.failed(e))?;
        let (sec, nsec) = split_seconds(time_s).ok_or_else(|| BagError::BadTime {
            what: topic.into(),
            time_s,
        })?;
        let log_time = sec as u64 * 1_000_000_000 + nsec as u64;
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: seq,
            log_time,
            publish_time: log_time,
        };
        self.inner
            .write_to_known_channel(&header, &data)
            .map_err(|e| self.failed(e))?;
        if let Some(c) = self.channels.get_mut(topic) {
            c.2 += 1;
        }
        Ok(())
    }

    /// A `sensor_msgs/msg/JointState` of one joint at `alpha_deg`.
    pub fn joint_state(
        &mut self,
        topic: &str,
        joint: &str,
        time_s: f64,
        alpha_deg: f64,
    ) -> Result<(), BagError> {
        let v = Value::Struct(vec![
            ("header".into(), header(time_s, "", topic)?),
            (
                "name".into(),
                Value::Array(vec![Value::String(joint.into())]),
            ),
            ("position".into(), floats(&[alpha_deg.to_radians()])),
            ("velocity".into(), floats(&[])),
            ("effort".into(), floats(&[])),
        ]);
        self.write(topic, "sensor_msgs/msg/JointState", time_s, &v)
    }

    /// A `std_msgs/msg/Float64`.
    pub fn float64(&mut self, topic: &str, time_s: f64, value: f64) -> Result<(), BagError> {
        let v = Value::Struct(vec![("data".into(), Value::Float(value))]);
        self.write(topic, "std_msgs/msg/Float64", time_s, &v)
    }

    /// A `sensor_msgs/msg/MagneticField` of `b_mt` (written in tesla).
    pub fn magnetic_field(
        &mut self,
        topic: &str,
        time_s: f64,
        frame: &str,
        b_mt: [f64; 3],
    ) -> Result<(), BagError> {
        let v = Value::Struct(vec![
            ("header".into(), header(time_s, frame, topic)?),
            ("magnetic_field".into(), xyz(b_mt.map(|b| b * 1e-3))),
            ("magnetic_field_covariance".into(), floats(&[0.0; 9])),
        ]);
        self.write(topic, "sensor_msgs/msg/MagneticField", time_s, &v)
    }

    /// A `geometry_msgs/msg/PointStamped` of `p_mm` (written in metres).
    pub fn point(
        &mut self,
        topic: &str,
        time_s: f64,
        frame: &str,
        p_mm: [f64; 3],
    ) -> Result<(), BagError> {
        let v = Value::Struct(vec![
            ("header".into(), header(time_s, frame, topic)?),
            ("point".into(), xyz(p_mm.map(|p| p * 1e-3))),
        ]);
        self.write(topic, "geometry_msgs/msg/PointStamped", time_s, &v)
    }

    /// Writes one recording folder's `joint.csv` and `signal.csv` as
    /// `{prefix}/joint_states` (JointState of `joint`) and `{prefix}/signal`:
    /// `value` → Float64, `bx_mT,by_mT,bz_mT` → MagneticField, `b_mT` →
    /// Float64 in tesla, `x_mm,y_mm,z_mm` → PointStamped (sensor frame
    /// `frame`). Both channels carry `metadata`. Returns the two topics.
    pub fn recording(
        &mut self,
        prefix: &str,
        joint: &str,
        dir: &Path,
        sensor: SensorKind,
        metadata: &BTreeMap<String, String>,
    ) -> Result<(String, String), BagError> {
        let joint_topic = format!("{prefix}/joint_states");
        let signal_topic = format!("{prefix}/signal");
        let calib = |e: ctcr_calib::CalibError| self.failed(e);
        let joint_series = io::read_joint(&dir.join("joint.csv"))
            .map_err(calib)?
            .series;
        let signal_path = dir.join("signal.csv");
        let text = std::fs::read_to_string(&signal_path).map_err(|source| BagError::Io {
            path: signal_path.clone(),
            source,
        })?;
        let header: Vec<String> = text
            .lines()
            .map(str::trim)
            .find(|l| !l.is_empty() && !l.starts_with('#'))
            .unwrap_or("")
            .split([',', '\t'])
            .map(|c| c.trim().to_string())
            .collect();
        let has = |names: &[&str]| names.iter().all(|n| header.iter().any(|h| h == n));
        let (columns, kind): (&[&str], &str) = match sensor {
            SensorKind::Hall if has(&["bx_mT", "by_mT", "bz_mT"]) => {
                (&["bx_mT", "by_mT", "bz_mT"], "field")
            }
            SensorKind::Hall => (&["b_mT"], "magnitude"),
            SensorKind::Em => (&["x_mm", "y_mm", "z_mm"], "point"),
            SensorKind::Inductive => (&["value"], "value"),
        };
        // Each column read with the calibration's reader (checks and repairs alike).
        let mut series = Vec::new();
        for c in columns {
            let layout = Layout {
                value_columns: Some(vec![c.to_string()]),
                ..Layout::default()
            };
            let l = io::read_signal_as(&signal_path, SensorKind::Inductive, [0.0; 3], &layout)
                .map_err(|e| self.failed(e))?;
            series.push(l.series);
        }
        self.channel(&joint_topic, "sensor_msgs/msg/JointState", metadata)?;
        let signal_type = match kind {
            "field" => "sensor_msgs/msg/MagneticField",
            "point" => "geometry_msgs/msg/PointStamped",
            _ => "std_msgs/msg/Float64",
        };
        self.channel(&signal_topic, signal_type, metadata)?;
        for (t, a) in joint_series.time_s.iter().zip(&joint_series.value) {
            self.joint_state(&joint_topic, joint, *t, *a)?;
        }
        let frame = format!("{}_sensor", sensor.as_str());
        for (i, &t) in series[0].time_s.iter().enumerate() {
            match kind {
                "field" => {
                    let b = [series[0].value[i], series[1].value[i], series[2].value[i]];
                    self.magnetic_field(&signal_topic, t, &frame, b)?
                }
                "point" => {
                    let p = [series[0].value[i], series[1].value[i], series[2].value[i]];
                    self.point(&signal_topic, t, &frame, p)?
                }
                "magnitude" => self.float64(&signal_topic, t, series[0].value[i] * 1e-3)?,
                _ => self.float64(&signal_topic, t, series[0].value[i])?,
            }
        }
        Ok((joint_topic, signal_topic))
    }

    /// Writes the summary and footer; returns the output.
    pub fn finish(mut self) -> Result<W, BagError> {
        self.inner.finish().map_err(|e| self.failed(e))?;
        Ok(self.inner.into_inner())
    }
}
