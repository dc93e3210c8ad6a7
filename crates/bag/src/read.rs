//! Reading a bag: the container's channels and messages, and the streams the
//! calibration needs.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use ctcr_calib::io::Loaded;
use ctcr_calib::TimeSeries;
use ctcr_sensors::SensorKind;
use mcap::records::Record;

use crate::cdr::{self, Value};
use crate::msg::{normalize, Schema};
use crate::{log_time_seconds, stamp_seconds, BagError};

/// The magic bytes at both ends of an MCAP file.
const MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// Where a sample's time comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stamp {
    /// The message's `header.stamp` (when it was measured).
    Header,
    /// The bag's log time (when the recorder received it).
    Log,
}

impl std::fmt::Display for Stamp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Stamp::Header => "header.stamp",
            Stamp::Log => "log time",
        })
    }
}

/// One topic of a bag, as `ctcr inspect` lists it.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicInfo {
    /// Topic name.
    pub topic: String,
    /// Message type (schema name, e.g. `sensor_msgs/msg/JointState`).
    pub message_type: String,
    /// Message encoding (`cdr` for ROS 2).
    pub message_encoding: String,
    /// Number of messages.
    pub count: usize,
    /// Log time of the first and last message (s), when there is one.
    pub span_s: Option<(f64, f64)>,
    /// For `sensor_msgs/msg/JointState`: every joint name, in first-seen order.
    pub joint_names: Vec<String>,
}

impl TopicInfo {
    /// Mean message rate (Hz) over the span; `None` for fewer than two
    /// messages or a zero span.
    pub fn mean_rate_hz(&self) -> Option<f64> {
        let (a, b) = self.span_s?;
        (self.count >= 2 && b > a).then(|| (self.count - 1) as f64 / (b - a))
    }
}

/// What to read as the signal stream.
#[derive(Debug, Clone)]
pub struct SignalRequest<'a> {
    /// The topic.
    pub topic: &'a str,
    /// Sensor kind: chooses the message types that fit and the unit.
    pub sensor: SensorKind,
    /// Field path to read instead of the type's default (`data`,
    /// `magnetic_field`, `point`…): a number, or a struct with x, y, z.
    pub field: Option<&'a str>,
    /// Time source; `None`: `header.stamp` where the type has one, else log time.
    pub stamp: Option<Stamp>,
    /// Hall: background field (mT) subtracted from x, y, z before the magnitude.
    pub hall_background_mt: [f64; 3],
}

/// A stream read from a topic.
#[derive(Debug, Clone)]
pub struct Stream {
    /// The series with the reader's repairs (joint: deg; signal: V, mT, mm).
    pub loaded: Loaded,
    /// Where its times came from.
    pub stamp: Stamp,
    /// The topic's message type.
    pub message_type: String,
    /// Whether every sample's time equals its message's log time (always
    /// with [`Stamp::Log`]; with [`Stamp::Header`] when the recorder logged
    /// each message at its stamp): the stream is then on the log clock too.
    pub on_log_clock: bool,
}

#[derive(Debug, Clone)]
struct Channel {
    topic: String,
    message_encoding: String,
    schema_id: u16,
}

#[derive(Debug, Clone)]
struct SchemaRecord {
    name: String,
    encoding: String,
    data: Vec<u8>,
}

#[derive(Debug, Clone, Default)]
struct Counts {
    count: usize,
    first_ns: u64,
    last_ns: u64,
}

/// An MCAP file in memory, its container checked once on opening.
pub struct Bag {
    path: PathBuf,
    bytes: Vec<u8>,
    channels: BTreeMap<u16, Channel>,
    schemas: BTreeMap<u16, SchemaRecord>,
    counts: BTreeMap<u16, Counts>,
}

/// A topic ready to decode.
struct Topic {
    ids: Vec<u16>,
    message_type: String,
    schema: Schema,
}

impl Bag {
    /// Reads and checks the MCAP file at `path`.
    pub fn open(path: &Path) -> Result<Self, BagError> {
        let bytes = std::fs::read(path).map_err(|source| BagError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_bytes(path, bytes)
    }

    /// [`Bag::open`] on bytes already in memory (`path` names them in errors).
    pub fn from_bytes(path: &Path, bytes: Vec<u8>) -> Result<Self, BagError> {
        let path = path.to_path_buf();
        if !bytes.starts_with(MAGIC) {
            let detail = if bytes.is_empty() {
                "it is empty".to_string()
            } else {
                "it does not start with the MCAP magic bytes".to_string()
            };
            return Err(BagError::NotMcap { path, detail });
        }
        if bytes.len() < 2 * MAGIC.len() || !bytes.ends_with(MAGIC) {
            return Err(BagError::Truncated {
                path,
                detail: format!(
                    "{} bytes, without the closing magic bytes and footer",
                    bytes.len()
                ),
            });
        }
        let mut bag = Self {
            path,
            bytes,
            channels: BTreeMap::new(),
            schemas: BTreeMap::new(),
            counts: BTreeMap::new(),
        };
        bag.scan()?;
        Ok(bag)
    }

    fn container_error(&self, e: mcap::McapError) -> BagError {
        let detail = e.to_string();
        match e {
            mcap::McapError::UnexpectedEof | mcap::McapError::BadFooter => BagError::Truncated {
                path: self.path.clone(),
                detail,
            },
            _ => BagError::Corrupt {
                path: self.path.clone(),
                detail,
            },
        }
    }

    /// One pass over every record: channels, schemas, message counts and
    /// log-time spans; any container fault shows here.
    fn scan(&mut self) -> Result<(), BagError> {
        let reader =
            mcap::read::ChunkFlattener::new(&self.bytes).map_err(|e| self.container_error(e))?;
        let mut channels = BTreeMap::new();
        let mut schemas = BTreeMap::new();
        let mut counts: BTreeMap<u16, Counts> = BTreeMap::new();
        for record in reader {
            match record.map_err(|e| self.container_error(e))? {
                Record::Schema { header, data } => {
                    schemas.insert(
                        header.id,
                        SchemaRecord {
                            name: header.name,
                            encoding: header.encoding,
                            data: data.into_owned(),
                        },
                    );
                }
                Record::Channel(c) => {
                    channels.insert(
                        c.id,
                        Channel {
                            topic: c.topic,
                            message_encoding: c.message_encoding,
                            schema_id: c.schema_id,
                        },
                    );
                }
                Record::Message { header, .. } => {
                    let c = counts.entry(header.channel_id).or_default();
                    if c.count == 0 {
                        c.first_ns = header.log_time;
                        c.last_ns = header.log_time;
                    }
                    c.count += 1;
                    c.first_ns = c.first_ns.min(header.log_time);
                    c.last_ns = c.last_ns.max(header.log_time);
                }
                _ => {}
            }
        }
        if let Some(id) = counts.keys().find(|id| !channels.contains_key(id)) {
            return Err(BagError::Corrupt {
                path: self.path.clone(),
                detail: format!("messages on channel {id}, which has no channel record"),
            });
        }
        self.channels = channels;
        self.schemas = schemas;
        self.counts = counts;
        Ok(())
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn type_name(&self, c: &Channel) -> String {
        self.schemas
            .get(&c.schema_id)
            .map_or_else(|| "(no schema)".to_string(), |s| s.name.clone())
    }

    /// Every topic, sorted by name, with counts and spans; JointState
    /// topics are decoded for their joint names.
    pub fn topics(&self) -> Result<Vec<TopicInfo>, BagError> {
        let mut by_topic: BTreeMap<&str, TopicInfo> = BTreeMap::new();
        for (id, c) in &self.channels {
            let counts = self.counts.get(id).cloned().unwrap_or_default();
            let t = by_topic.entry(&c.topic).or_insert_with(|| TopicInfo {
                topic: c.topic.clone(),
                message_type: self.type_name(c),
                message_encoding: c.message_encoding.clone(),
                count: 0,
                span_s: None,
                joint_names: Vec::new(),
            });
            if counts.count > 0 {
                let (a, b) = (
                    log_time_seconds(counts.first_ns),
                    log_time_seconds(counts.last_ns),
                );
                t.span_s = Some(t.span_s.map_or((a, b), |(x, y)| (x.min(a), y.max(b))));
            }
            t.count += counts.count;
        }
        for t in by_topic.values_mut() {
            if normalize(&t.message_type) != "sensor_msgs/JointState" || t.count == 0 {
                continue;
            }
            // Best effort: a JointState that does not decode is still listed.
            let Ok(topic) = self.topic(&t.topic) else {
                continue;
            };
            let _ = self.each(&topic, &t.topic, |_, _, v| {
                for n in v.get("name").and_then(Value::as_array).unwrap_or(&[]) {
                    if let Some(n) = n.as_str() {
                        if !t.joint_names.iter().any(|k| k == n) {
                            t.joint_names.push(n.to_string());
                        }
                    }
                }
                Ok(())
            });
        }
        Ok(by_topic.into_values().collect())
    }

    /// The channels of `topic`, checked to be CDR with a ros2msg schema of
    /// one type and to hold messages.
    fn topic(&self, topic: &str) -> Result<Topic, BagError> {
        let ids: Vec<u16> = self
            .channels
            .iter()
            .filter(|(_, c)| c.topic == topic)
            .map(|(id, _)| *id)
            .collect();
        let Some(first) = ids.first().map(|id| &self.channels[id]) else {
            let mut found: Vec<&str> = self.channels.values().map(|c| c.topic.as_str()).collect();
            found.sort();
            found.dedup();
            return Err(BagError::NoTopic {
                path: self.path.clone(),
                topic: topic.to_string(),
                found: match found.len() {
                    0 => "no topics".into(),
                    n if n > 12 => format!("{}, … ({} more)", found[..12].join(", "), n - 12),
                    _ => found.join(", "),
                },
            });
        };
        let message_type = self.type_name(first);
        if first.message_encoding != "cdr" {
            return Err(BagError::Encoding {
                topic: topic.into(),
                found: format!("'{}' ({message_type})", first.message_encoding),
            });
        }
        let Some(schema) = self.schemas.get(&first.schema_id) else {
            return Err(BagError::Encoding {
                topic: topic.into(),
                found: "cdr without a schema".into(),
            });
        };
        if schema.encoding != "ros2msg" {
            return Err(BagError::Encoding {
                topic: topic.into(),
                found: format!("cdr with a '{}' schema ({message_type})", schema.encoding),
            });
        }
        for id in &ids[1..] {
            let other = self.type_name(&self.channels[id]);
            if other != message_type {
                return Err(BagError::WrongType {
                    topic: topic.into(),
                    found: format!("both {message_type} and {other}"),
                    what: "stream of one type".into(),
                    expected: "record one message type per topic".into(),
                });
            }
        }
        let text = String::from_utf8_lossy(&schema.data);
        let parsed = Schema::parse(&message_type, &text)?;
        let count: usize = ids
            .iter()
            .filter_map(|id| self.counts.get(id))
            .map(|c| c.count)
            .sum();
        if count == 0 {
            return Err(BagError::EmptyTopic {
                path: self.path.clone(),
                topic: topic.into(),
                message_type,
            });
        }
        Ok(Topic {
            ids,
            message_type,
            schema: parsed,
        })
    }

    /// Calls `f(index, log_time_ns, message)` for every message of the
    /// topic, decoded, in file order.
    fn each(
        &self,
        topic: &Topic,
        name: &str,
        mut f: impl FnMut(usize, u64, &Value) -> Result<(), BagError>,
    ) -> Result<(), BagError> {
        let reader =
            mcap::read::ChunkFlattener::new(&self.bytes).map_err(|e| self.container_error(e))?;
        let mut index = 0;
        for record in reader {
            if let Record::Message { header, data } = record.map_err(|e| self.container_error(e))? {
                if !topic.ids.contains(&header.channel_id) {
                    continue;
                }
                let v = cdr::decode(&topic.schema, &data).map_err(|source| BagError::Decode {
                    topic: name.into(),
                    index,
                    message_type: topic.message_type.clone(),
                    source: Box::new(source),
                })?;
                f(index, header.log_time, &v)?;
                index += 1;
            }
        }
        Ok(())
    }

    /// The time source for a topic: as asked, or header where there is one.
    fn stamp_of(&self, topic: &Topic, name: &str, asked: Option<Stamp>) -> Result<Stamp, BagError> {
        let has_header = topic.schema.fields(&topic.schema.root).iter().any(|f| {
            f.name == "header"
                && topic
                    .schema
                    .fields(match &f.ty {
                        crate::msg::FieldType::Nested(n) => n,
                        _ => "",
                    })
                    .iter()
                    .any(|g| g.name == "stamp")
        });
        match asked {
            Some(Stamp::Header) if !has_header => Err(BagError::NoHeader {
                topic: name.into(),
                message_type: topic.message_type.clone(),
            }),
            Some(s) => Ok(s),
            None if has_header => Ok(Stamp::Header),
            None => Ok(Stamp::Log),
        }
    }

    /// The joint stream: joint `joint`'s position (rad → deg) from a
    /// `sensor_msgs/msg/JointState` topic. Messages that do not name the
    /// joint (another group's state on the same topic) are skipped with a
    /// warning.
    pub fn joint(
        &self,
        topic: &str,
        joint: &str,
        stamp: Option<Stamp>,
    ) -> Result<Stream, BagError> {
        let t = self.topic(topic)?;
        if normalize(&t.message_type) != "sensor_msgs/JointState" {
            return Err(BagError::WrongType {
                topic: topic.into(),
                found: t.message_type,
                what: "joint stream".into(),
                expected: "the joint stream is a sensor_msgs/msg/JointState topic".into(),
            });
        }
        let stamp = self.stamp_of(&t, topic, stamp)?;
        let mut rows = Vec::new();
        let mut at = Vec::new();
        let mut names: Vec<String> = Vec::new();
        let mut skipped = 0usize;
        let mut no_position = 0usize;
        let mut on_log_clock = true;
        self.each(&t, topic, |index, log_ns, v| {
            let list = v.get("name").and_then(Value::as_array).unwrap_or(&[]);
            let Some(k) = list.iter().position(|n| n.as_str() == Some(joint)) else {
                for n in list.iter().filter_map(Value::as_str) {
                    if !names.iter().any(|m| m == n) {
                        names.push(n.to_string());
                    }
                }
                skipped += 1;
                return Ok(());
            };
            let position = v.get("position").and_then(Value::as_array).unwrap_or(&[]);
            let Some(rad) = position.get(k).and_then(Value::as_f64) else {
                no_position += 1;
                return Ok(());
            };
            let t = time_of(v, log_ns, stamp);
            on_log_clock &= t == log_time_seconds(log_ns);
            rows.push((t, rad.to_degrees()));
            at.push(index);
            Ok(())
        })?;
        if rows.is_empty() {
            if no_position > 0 {
                return Err(BagError::WrongType {
                    topic: topic.into(),
                    found: format!("JointState without positions for '{joint}'"),
                    what: "joint stream".into(),
                    expected: "the joint stream needs the joint's position (rad)".into(),
                });
            }
            return Err(BagError::NoJoint {
                topic: topic.into(),
                joint: joint.into(),
                found: if names.is_empty() {
                    "none".into()
                } else {
                    names.join(", ")
                },
            });
        }
        let mut warnings = Vec::new();
        if skipped + no_position > 0 {
            warnings.push(format!(
                "{topic}: skipped {} JointState messages without a position of '{joint}'",
                skipped + no_position
            ));
        }
        let loaded = self.checked(topic, stamp, rows, Vec::new(), &at, warnings)?;
        Ok(Stream {
            loaded,
            stamp,
            message_type: t.message_type,
            on_log_clock,
        })
    }

    /// The signal stream of a sensor kind from `req.topic`.
    pub fn signal(&self, req: &SignalRequest<'_>) -> Result<Stream, BagError> {
        let topic = req.topic;
        let t = self.topic(topic)?;
        let ty = normalize(&t.message_type);
        let default = match (req.sensor, ty.as_str()) {
            (SensorKind::Inductive, "std_msgs/Float64" | "std_msgs/Float32") => Some("data"),
            (SensorKind::Hall, "sensor_msgs/MagneticField") => Some("magnetic_field"),
            (SensorKind::Em, "geometry_msgs/PointStamped") => Some("point"),
            (SensorKind::Em, "geometry_msgs/PoseStamped") => Some("pose.position"),
            (SensorKind::Em, "geometry_msgs/TransformStamped") => Some("transform.translation"),
            _ => None,
        };
        let Some(field) = req.field.or(default) else {
            return Err(BagError::WrongType {
                topic: topic.into(),
                found: t.message_type,
                what: format!("{} signal", req.sensor),
                expected: match req.sensor {
                    SensorKind::Inductive =>
                        "an inductive signal is std_msgs/msg/Float64 or std_msgs/msg/Float32",
                    SensorKind::Hall => "a Hall signal is sensor_msgs/msg/MagneticField",
                    SensorKind::Em =>
                        "an EM signal is geometry_msgs/msg/PointStamped, PoseStamped or TransformStamped",
                }
                .to_string(),
            });
        };
        let stamp = self.stamp_of(&t, topic, req.stamp)?;
        // Inductive: the value as recorded; Hall: T → mT; EM: m → mm.
        let scale = match req.sensor {
            SensorKind::Inductive => 1.0,
            SensorKind::Hall | SensorKind::Em => 1e3,
        };
        let mut rows = Vec::new();
        let mut at = Vec::new();
        let mut raw: [Vec<f64>; 3] = Default::default();
        let mut vector = None;
        let mut on_log_clock = true;
        self.each(&t, topic, |index, log_ns, v| {
            let value = v.get(field);
            let xyz = value.and_then(|f| {
                let c = |n: &str| f.get(n).and_then(Value::as_f64);
                Some([c("x")?, c("y")?, c("z")?])
            });
            let scalar = value.and_then(Value::as_f64);
            let is_vector = match (scalar, xyz) {
                (Some(_), _) => false,
                (None, Some(_)) if req.sensor != SensorKind::Inductive => true,
                _ => {
                    return Err(BagError::NoField {
                        topic: topic.into(),
                        message_type: t.message_type.clone(),
                        field: field.into(),
                        what: if req.sensor == SensorKind::Inductive {
                            "numeric".into()
                        } else {
                            "numeric or x, y, z".into()
                        },
                        found: v.field_names().join(", "),
                    })
                }
            };
            if *vector.get_or_insert(is_vector) != is_vector {
                return Err(BagError::NoField {
                    topic: topic.into(),
                    message_type: t.message_type.clone(),
                    field: field.into(),
                    what: "consistently shaped".into(),
                    found: v.field_names().join(", "),
                });
            }
            let time = time_of(v, log_ns, stamp);
            on_log_clock &= time == log_time_seconds(log_ns);
            let y = match (scalar, xyz) {
                (Some(s), _) => s * scale,
                (None, Some(p)) => {
                    let p = p.map(|c| c * scale);
                    if req.sensor == SensorKind::Hall {
                        let [gx, gy, gz] = req.hall_background_mt;
                        for (k, c) in p.iter().enumerate() {
                            raw[k].push(*c);
                        }
                        ((p[0] - gx).powi(2) + (p[1] - gy).powi(2) + (p[2] - gz).powi(2)).sqrt()
                    } else {
                        p[1]
                    }
                }
                (None, None) => unreachable!("refused above"),
            };
            rows.push((time, y));
            at.push(index);
            Ok(())
        })?;
        let raw: Vec<Vec<f64>> = raw.into_iter().filter(|c| !c.is_empty()).collect();
        let loaded = self.checked(topic, stamp, rows, raw, &at, Vec::new())?;
        Ok(Stream {
            loaded,
            stamp,
            message_type: t.message_type,
            on_log_clock,
        })
    }

    /// The calibration's checks (NaN, order, duplicates) on a topic's rows,
    /// after refusing unset header stamps (zero: a publisher that never
    /// filled them in).
    fn checked(
        &self,
        topic: &str,
        stamp: Stamp,
        rows: Vec<(f64, f64)>,
        raw: Vec<Vec<f64>>,
        at: &[usize],
        mut warnings: Vec<String>,
    ) -> Result<Loaded, BagError> {
        let zero = rows.iter().filter(|r| r.0 == 0.0).count();
        // Two samples at exactly 0 s cannot both be real (a simulation may start at 0).
        if stamp == Stamp::Header && zero > 1 {
            return Err(BagError::ZeroStamps {
                topic: topic.into(),
                zero,
                total: rows.len(),
            });
        }
        let name = format!("{} topic {topic}", self.path.display());
        let (series, kept, mut repaired) =
            TimeSeries::checked(&name, rows).map_err(|i| BagError::NotFinite {
                topic: topic.into(),
                index: at[i],
            })?;
        let columns = raw
            .iter()
            .map(|c| kept.iter().map(|&k| c[k]).collect())
            .collect();
        warnings.append(&mut repaired);
        Ok(Loaded {
            series,
            warnings,
            columns,
        })
    }
}

/// A message's time in seconds from the chosen source.
fn time_of(v: &Value, log_ns: u64, stamp: Stamp) -> f64 {
    match stamp {
        Stamp::Log => log_time_seconds(log_ns),
        Stamp::Header => {
            let part = |n: &str| v.get(&format!("header.stamp.{n}"));
            let sec = part("sec").and_then(|s| match *s {
                Value::Int(i) => Some(i),
                Value::UInt(u) => i64::try_from(u).ok(),
                _ => None,
            });
            let nsec = part("nanosec").and_then(|s| match *s {
                Value::UInt(u) => Some(u),
                Value::Int(i) => u64::try_from(i).ok(),
                _ => None,
            });
            match (sec, nsec) {
                (Some(s), Some(n)) => stamp_seconds(s, n),
                // A header without the ROS 2 stamp layout: NaN, refused by the check.
                _ => f64::NAN,
            }
        }
    }
}
