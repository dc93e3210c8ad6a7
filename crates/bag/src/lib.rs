//! ROS 2 recordings (MCAP bags) for ctcr.
//!
//! [`Bag`] reads an MCAP file with the `mcap` crate (chunks compressed with
//! zstd or lz4 or not at all, with or without a summary section), decodes
//! each message as CDR with the `ros2msg` schema stored in the file
//! ([`msg`], [`cdr`]), and turns a joint topic and a signal topic into the
//! calibration's loaded series ([`ctcr_calib::io::Loaded`]) with the same
//! checks as the CSV reader. [`BagWriter`] writes ctcr's streams as a bag
//! that Foxglove and `ros2 bag` open.
//!
//! Messages read:
//!
//! | stream | type | value |
//! |---|---|---|
//! | joint | `sensor_msgs/msg/JointState` | the named joint's `position`, rad → deg |
//! | inductive | `std_msgs/msg/Float64`, `Float32` | `data` |
//! | Hall | `sensor_msgs/msg/MagneticField` | `magnetic_field` x, y, z, T → mT (magnitude) |
//! | EM | `geometry_msgs/msg/PointStamped`, `PoseStamped`, `TransformStamped` | the position, m → mm (y is used) |

pub mod cdr;
pub mod msg;
mod read;
mod write;

use std::path::PathBuf;

pub use read::{Bag, SignalRequest, Stamp, Stream, TopicInfo};
pub use write::{schema_text, BagWriter, Compression, WriteOptions, SCHEMAS};

/// Everything that can be wrong with a bag or a topic in it. Every variant
/// is unusable input (the CLI's exit 2).
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    /// The file cannot be read or written.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not an MCAP file.
    #[error("{path} is not an MCAP file ({detail}); ctcr reads ROS 2 bags stored as MCAP (ros2 bag record -s mcap)")]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// What was found.
        detail: String,
    },
    /// The file ends before its closing magic or in the middle of a record.
    #[error("{path} is truncated ({detail}): the recording was cut; repair it with `mcap recover` (or `ros2 bag reindex`) and try again")]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Where it ends.
        detail: String,
    },
    /// The container is corrupt in another way.
    #[error("{path}: {detail}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What the MCAP reader said.
        detail: String,
    },
    /// No channel of that topic.
    #[error("topic {topic} is not in {path} (found: {found})")]
    NoTopic {
        /// The file.
        path: PathBuf,
        /// The topic asked for.
        topic: String,
        /// Topics in the file.
        found: String,
    },
    /// A topic without messages.
    #[error("topic {topic} ({message_type}) in {path} has no messages")]
    EmptyTopic {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// Its type.
        message_type: String,
    },
    /// The joint name is in no message of the topic.
    #[error("joint '{joint}' is not in topic {topic} (its JointState names: {found})")]
    NoJoint {
        /// The topic.
        topic: String,
        /// The name asked for.
        joint: String,
        /// Names found.
        found: String,
    },
    /// The topic's type is not one this stream can be read from.
    #[error("topic {topic} is {found}, which is no {what}: {expected}")]
    WrongType {
        /// The topic.
        topic: String,
        /// Its type.
        found: String,
        /// The stream asked for ("joint stream", "hall signal").
        what: String,
        /// What would fit.
        expected: String,
    },
    /// Message or schema encoding other than CDR with ros2msg.
    #[error("topic {topic} is encoded as {found}; ctcr decodes ROS 2 messages (message encoding cdr, schema encoding ros2msg)")]
    Encoding {
        /// The topic.
        topic: String,
        /// What it uses.
        found: String,
    },
    /// A ros2msg schema that does not parse.
    #[error("the schema of {message_type} cannot be read: {detail}")]
    Schema {
        /// Type name.
        message_type: String,
        /// What is wrong.
        detail: String,
    },
    /// A message that does not decode with its schema.
    #[error("topic {topic} message {index} does not decode as {message_type}: {source}")]
    Decode {
        /// The topic.
        topic: String,
        /// 0-based index of the message in the topic.
        index: usize,
        /// Its type.
        message_type: String,
        /// Why.
        source: Box<cdr::CdrError>,
    },
    /// A field path that is not in the message, or not of a usable kind.
    #[error("topic {topic} ({message_type}) has no {what} field '{field}' (its fields: {found})")]
    NoField {
        /// The topic.
        topic: String,
        /// Its type.
        message_type: String,
        /// The path asked for.
        field: String,
        /// "numeric" or "x, y, z".
        what: String,
        /// Fields found.
        found: String,
    },
    /// Header stamps asked for on a type without a header.
    #[error("topic {topic} ({message_type}) has no header.stamp; use the bag's log time")]
    NoHeader {
        /// The topic.
        topic: String,
        /// Its type.
        message_type: String,
    },
    /// Header stamps left at zero.
    #[error("topic {topic}: header.stamp is zero in {zero} of {total} messages (the publisher does not stamp them); use the bag's log time")]
    ZeroStamps {
        /// The topic.
        topic: String,
        /// Messages stamped zero.
        zero: usize,
        /// Messages read.
        total: usize,
    },
    /// A NaN or infinite value (the calibration's own check).
    #[error(
        "topic {topic} message {index}: NaN or infinite value; remove or re-record the sample"
    )]
    NotFinite {
        /// The topic.
        topic: String,
        /// 0-based index of the message in the topic.
        index: usize,
    },
    /// A stamp that MCAP cannot hold.
    #[error("{what}: time {time_s} s cannot be written (MCAP log times are nanoseconds since the epoch, 0 or later)")]
    BadTime {
        /// Which stream.
        what: String,
        /// The time.
        time_s: f64,
    },
    /// The MCAP writer failed.
    #[error("cannot write {path}: {detail}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        detail: String,
    },
}

/// Seconds of a ROS time (`builtin_interfaces/Time`: whole seconds and
/// nanoseconds), as every stamp is converted.
pub fn stamp_seconds(sec: i64, nanosec: u64) -> f64 {
    sec as f64 + nanosec as f64 * 1e-9
}

/// Seconds of an MCAP log time (nanoseconds since the epoch).
pub fn log_time_seconds(ns: u64) -> f64 {
    stamp_seconds((ns / 1_000_000_000) as i64, ns % 1_000_000_000)
}

/// A time in seconds as whole seconds and nanoseconds (rounded to the
/// nearest nanosecond); `None` below 0 or past the 32-bit seconds of a ROS
/// stamp.
pub fn split_seconds(time_s: f64) -> Option<(i32, u32)> {
    if !(time_s.is_finite() && time_s >= 0.0 && time_s < i32::MAX as f64) {
        return None;
    }
    // The fraction is exact (t − ⌊t⌋ loses no bits); t·1e9 would round.
    let whole = time_s.floor();
    let nanos = ((time_s - whole) * 1e9).round() as u32;
    let (sec, nanos) = if nanos >= 1_000_000_000 {
        (whole as i64 + 1, 0)
    } else {
        (whole as i64, nanos)
    };
    Some((i32::try_from(sec).ok()?, nanos))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stamps_convert_both_ways_to_the_nanosecond() {
        assert_eq!(stamp_seconds(2, 500_000_000), 2.5);
        assert_eq!(log_time_seconds(2_500_000_000), 2.5);
        assert_eq!(
            split_seconds(1.7e9 + 0.25),
            Some((1_700_000_000, 250_000_000))
        );
        let (s, n) = split_seconds(12.345_678_901).unwrap();
        assert_eq!((s, n), (12, 345_678_901));
        assert_eq!(split_seconds(-1.0), None);
        assert_eq!(split_seconds(f64::NAN), None);
    }
}
