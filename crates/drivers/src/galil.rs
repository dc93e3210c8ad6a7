//! Galil DMC-40x0 motion controller over TCP (port 23), behind
//! [`ctcr_devices::Actuators`].
//!
//! Each tube has a rotation axis and a translation axis (letters `A`..`H`,
//! innermost tube first). The driver speaks a small subset of the Galil
//! command language: `EO`, `SH`, `MO`, `SP`, `AC`, `DC`, `PA`, `PR`, `BG`,
//! `ST`, `AB`, `TP`, `TS`, `SC`, `DP`, `BL`, `FL`, `TC`, `QR` and `MG` of
//! `_BGx`, `_TPx`, `_TDx`, `_BN`, `_TIME` and plain numbers. It never
//! redefines positions (`DP`): the encoder readings are the calibration's
//! joint readings.
//!
//! # Wire protocol (Galil command reference)
//!
//! A command is ASCII terminated by a carriage return. The controller answers
//! `:` when it accepts a command, `value\r\n:` (often with a leading space)
//! for a query, and `?` when it rejects one; `TC1` then tells why as
//! `n text`. `QR` answers with the binary data record (little-endian; header
//! byte 0 with its high bit set, byte 1 the axis mask, bytes 2-3 the record
//! length, the servo sample number at byte 4, one 36-byte block per axis from
//! byte 82, the layout of gclib's `GDataRecord4000`) followed by `:`.
//!
//! # Client discipline
//!
//! One command is in flight at a time (a mutex around the connection, shared
//! with the background poll thread). Every reply is awaited for at most
//! [`GalilConfig::timeout_s`]. On a timeout the driver drains what is
//! pending and probes with `MG 1`; if the probe fails, or the connection was
//! closed, it reconnects once (re-sending `EO 0` and the software limits) and
//! retries the command. A second failure is a [`DeviceError::Timeout`] or
//! [`DeviceError::Disconnected`]. `BG` is never retried: whether a lost `BG`
//! was executed cannot be known, so that is reported instead.
//!
//! # Host time
//!
//! Samples are stamped on a host clock, a `Fn() -> f64` in seconds
//! ([`HostClock`]), Unix epoch time by default ([`unix_clock`]); tests and
//! replays inject their own with [`Galil::connect_with_clock`].

use std::io::{ErrorKind, Read, Write};
use std::net::{IpAddr, Shutdown, SocketAddr, TcpStream, ToSocketAddrs};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use ctcr_devices::{
    Actuators, ClockSync, CounterUnwrap, DeviceError, EncoderSample, JointRanges, MotionDefaults,
    Move,
};
use serde::{Deserialize, Serialize};

/// The controller's command port (Galil Ethernet handles listen on TCP 23).
pub const DEFAULT_PORT: u16 = 23;

/// Length of one servo tick, the unit of the data record's sample number
/// (the controller's default `TM 1000`, i.e. 1 ms).
pub const SERVO_TICK_S: f64 = 1e-3;

/// Byte offset of the first axis block in the 4000-series data record.
pub const RECORD_AXES_OFFSET: usize = 82;

/// Size of one axis block of the data record (bytes).
pub const RECORD_AXIS_BLOCK_BYTES: usize = 36;

/// Galil rounds accelerations and decelerations to multiples of this
/// (counts/s²); smaller values are not accepted.
pub const ACCEL_QUANTUM_COUNTS_S2: i64 = 1024;

/// The largest `AC`/`DC` value of the DMC-40x0 (counts/s²).
const MAX_ACCEL_COUNTS_S2: i64 = 1_073_740_800;

/// A text reply longer than this without a terminator is not the protocol.
const MAX_TEXT_REPLY_BYTES: usize = 4096;

/// A data record longer than this is not a 4000-series record (8 axes:
/// 370 bytes).
const MAX_RECORD_BYTES: usize = 1024;

/// Quiet time that ends a drain of late replies.
const DRAIN_QUIET: Duration = Duration::from_millis(30);

/// Shortest polling period: the servo does not update faster (1 ms).
const MIN_POLL_PERIOD_S: f64 = 1e-3;

/// Round trips measured by [`Galil::identify`] per command.
const IDENTIFY_ROUND_TRIPS: usize = 10;

const AXIS_LETTERS: &[u8; 8] = b"ABCDEFGH";

pub use ctcr_devices::{unix_clock, HostClock};

fn default_rotation_axes() -> String {
    "ACE".to_string()
}
fn default_translation_axes() -> String {
    "BDF".to_string()
}
fn default_counts_per_deg() -> f64 {
    MotionDefaults::REFERENCE.counts_per_deg
}
fn default_counts_per_mm() -> f64 {
    MotionDefaults::REFERENCE.counts_per_mm
}
fn default_timeout_s() -> f64 {
    1.0
}
fn default_accel_deg_s2() -> f64 {
    MotionDefaults::REFERENCE.rotation_accel_deg_s2
}
fn default_translation_accel_mm_s2() -> f64 {
    MotionDefaults::REFERENCE.translation_accel_mm_s2
}

/// The `[actuators]` table of `bench.toml` for a Galil controller.
///
/// ```toml
/// [actuators]
/// driver = "galil"
/// address = "192.168.0.40"      # host[:port], port 23 by default
/// rotation_axes = "ACE"         # innermost tube first
/// translation_axes = "BDF"
/// counts_per_deg = 150
/// counts_per_mm = 8960
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GalilConfig {
    /// `driver`: must be `"galil"`.
    pub driver: String,
    /// `address`: `host[:port]` of the controller; the port defaults to 23.
    pub address: String,
    /// `rotation_axes`: one axis letter (`A`..`H`) per tube, innermost
    /// first (default `"ACE"`).
    #[serde(default = "default_rotation_axes")]
    pub rotation_axes: String,
    /// `translation_axes`: one axis letter per tube, innermost first
    /// (default `"BDF"`).
    #[serde(default = "default_translation_axes")]
    pub translation_axes: String,
    /// `counts_per_deg`: encoder counts per degree of rotation (default 150).
    #[serde(default = "default_counts_per_deg")]
    pub counts_per_deg: f64,
    /// `counts_per_mm`: encoder counts per millimetre of translation
    /// (default 8960).
    #[serde(default = "default_counts_per_mm")]
    pub counts_per_mm: f64,
    /// `translation_zero_mm`: β at zero counts, so that
    /// β = counts / counts_per_mm + translation_zero_mm (default 0).
    #[serde(default)]
    pub translation_zero_mm: f64,
    /// `timeout_s`: how long one command may wait for its reply (default 1).
    #[serde(default = "default_timeout_s")]
    pub timeout_s: f64,
    /// `accel_deg_s2`: acceleration and deceleration of the leading rotation
    /// axis (default 200 deg/s²).
    #[serde(default = "default_accel_deg_s2")]
    pub accel_deg_s2: f64,
    /// `translation_accel_mm_s2`: acceleration and deceleration of the
    /// leading translation axis (default 100 mm/s²).
    #[serde(default = "default_translation_accel_mm_s2")]
    pub translation_accel_mm_s2: f64,
}

impl GalilConfig {
    /// A configuration for the controller at `address` with every other key
    /// at its default.
    pub fn new(address: impl Into<String>) -> Self {
        Self {
            driver: "galil".to_string(),
            address: address.into(),
            rotation_axes: default_rotation_axes(),
            translation_axes: default_translation_axes(),
            counts_per_deg: default_counts_per_deg(),
            counts_per_mm: default_counts_per_mm(),
            translation_zero_mm: 0.0,
            timeout_s: default_timeout_s(),
            accel_deg_s2: default_accel_deg_s2(),
            translation_accel_mm_s2: default_translation_accel_mm_s2(),
        }
    }

    /// Checks every key: the driver name, axis letters `A`..`H`, distinct,
    /// as many rotation as translation axes, positive finite numbers.
    pub fn validate(&self) -> Result<(), DeviceError> {
        self.axes().map(|_| ())
    }

    /// Number of tubes (one rotation and one translation axis each).
    pub fn tubes(&self) -> usize {
        self.rotation_axes.trim().len()
    }

    /// The axis indices (0 = `A`) of the rotation and translation axes.
    fn axes(&self) -> Result<(Vec<usize>, Vec<usize>), DeviceError> {
        let bad = |detail: String| config_error(detail);
        if self.driver != "galil" {
            return Err(bad(format!(
                "driver = \"{}\" is not \"galil\"; use driver = \"galil\" for a Galil controller",
                self.driver
            )));
        }
        let letters = |key: &str, s: &str| -> Result<Vec<usize>, DeviceError> {
            s.trim()
                .chars()
                .map(|c| {
                    let u = c.to_ascii_uppercase();
                    AXIS_LETTERS
                        .iter()
                        .position(|&l| l as char == u)
                        .ok_or_else(|| {
                            bad(format!("{key} = \"{s}\": '{c}' is not an axis letter A..H"))
                        })
                })
                .collect()
        };
        let rotation = letters("rotation_axes", &self.rotation_axes)?;
        let translation = letters("translation_axes", &self.translation_axes)?;
        if rotation.is_empty() {
            return Err(bad(
                "rotation_axes is empty: give one axis letter per tube".into()
            ));
        }
        if rotation.len() != translation.len() {
            return Err(bad(format!(
                "rotation_axes = \"{}\" and translation_axes = \"{}\" name different numbers of tubes",
                self.rotation_axes, self.translation_axes
            )));
        }
        let mut seen = [false; 8];
        for &a in rotation.iter().chain(&translation) {
            if std::mem::replace(&mut seen[a], true) {
                return Err(bad(format!(
                    "axis {} is used twice in rotation_axes/translation_axes",
                    AXIS_LETTERS[a] as char
                )));
            }
        }
        for (key, v) in [
            ("counts_per_deg", self.counts_per_deg),
            ("counts_per_mm", self.counts_per_mm),
            ("timeout_s", self.timeout_s),
            ("accel_deg_s2", self.accel_deg_s2),
            ("translation_accel_mm_s2", self.translation_accel_mm_s2),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(format!("{key} = {v} must be a positive number")));
            }
        }
        if self.timeout_s > 600.0 {
            return Err(bad(format!(
                "timeout_s = {} is longer than 600 s; a command should answer within a second",
                self.timeout_s
            )));
        }
        if !self.translation_zero_mm.is_finite() {
            return Err(bad("translation_zero_mm must be a finite number".into()));
        }
        Ok((rotation, translation))
    }

    /// Resolves `address` (`host`, `host:port`, `ip`, `[ipv6]:port`).
    fn socket_addrs(&self) -> Result<Vec<SocketAddr>, DeviceError> {
        let a = self.address.trim();
        if a.is_empty() {
            return Err(config_error(
                "address is empty: give the controller's host[:port]".into(),
            ));
        }
        let unbracketed = a.trim_start_matches('[').trim_end_matches(']');
        let target = if let Ok(sa) = a.parse::<SocketAddr>() {
            return Ok(vec![sa]);
        } else if let Ok(ip) = unbracketed.parse::<IpAddr>() {
            return Ok(vec![SocketAddr::new(ip, DEFAULT_PORT)]);
        } else if a.matches(':').count() == 1 {
            a.to_string()
        } else {
            format!("{a}:{DEFAULT_PORT}")
        };
        let addrs: Vec<SocketAddr> = target
            .to_socket_addrs()
            .map_err(|e| {
                config_error(format!(
                    "address = \"{a}\" cannot be resolved ({e}); give host[:port]"
                ))
            })?
            .collect();
        if addrs.is_empty() {
            return Err(config_error(format!(
                "address = \"{a}\" resolves to no address"
            )));
        }
        Ok(addrs)
    }
}

fn config_error(detail: String) -> DeviceError {
    DeviceError::Other {
        device: "Galil [actuators] configuration".to_string(),
        detail,
    }
}

/// One axis block of the data record (gclib's `GDataRecord4000` axis
/// fields; positions in counts).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AxisRecord {
    /// Axis status word (bit 15: move in progress; bit 0: motor off).
    pub status: u16,
    /// Switches (limit and home inputs).
    pub switches: u8,
    /// Stop code (as `SC`).
    pub stop_code: u8,
    /// Reference (commanded) position.
    pub reference_position: i32,
    /// Motor (encoder) position, as `TP` reports it.
    pub motor_position: i32,
    /// Position error.
    pub position_error: i32,
    /// Auxiliary encoder position.
    pub aux_position: i32,
    /// Velocity (counts/s).
    pub velocity: i32,
    /// Torque (DAC units).
    pub torque: i32,
    /// Analog input.
    pub analog: u16,
    /// Hall inputs.
    pub halls: u8,
    /// User variable.
    pub user_variable: i32,
}

/// A parsed `QR` data record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DataRecord {
    /// Servo sample number (wraps at 65,536).
    pub sample_number: u16,
    /// Axis mask of the header (bit 0 = `A`).
    pub axis_mask: u8,
    /// The axis blocks present, indexed by axis (0 = `A`).
    pub axes: [Option<AxisRecord>; 8],
}

/// Parses a 4000-series data record (as `QR` sends it, without the
/// trailing `:`). The header's length must equal the record's size; axis
/// blocks follow at byte 82 in axis order, one per bit of the axis mask.
pub fn parse_data_record(bytes: &[u8]) -> Result<DataRecord, String> {
    if bytes.len() < 6 {
        return Err(format!(
            "data record of {} bytes is shorter than its 6-byte header",
            bytes.len()
        ));
    }
    if bytes[0] & 0x80 == 0 {
        return Err(format!(
            "data record header byte 0x{:02x} lacks its high bit",
            bytes[0]
        ));
    }
    let length = u16::from_le_bytes([bytes[2], bytes[3]]) as usize;
    if length != bytes.len() {
        return Err(format!(
            "data record header says {length} bytes but {} arrived",
            bytes.len()
        ));
    }
    let axis_mask = bytes[1];
    let sample_number = u16::from_le_bytes([bytes[4], bytes[5]]);
    let mut axes = [None; 8];
    let mut block = 0usize;
    for (axis, slot) in axes.iter_mut().enumerate() {
        if axis_mask & (1 << axis) == 0 {
            continue;
        }
        let at = RECORD_AXES_OFFSET + block * RECORD_AXIS_BLOCK_BYTES;
        let b = bytes.get(at..at + RECORD_AXIS_BLOCK_BYTES).ok_or_else(|| {
            format!(
                "data record of {length} bytes is too short for axis {} (mask 0x{axis_mask:02x} needs {} bytes)",
                AXIS_LETTERS[axis] as char,
                RECORD_AXES_OFFSET + RECORD_AXIS_BLOCK_BYTES * axis_mask.count_ones() as usize
            )
        })?;
        let i32_at = |o: usize| i32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]]);
        *slot = Some(AxisRecord {
            status: u16::from_le_bytes([b[0], b[1]]),
            switches: b[2],
            stop_code: b[3],
            reference_position: i32_at(4),
            motor_position: i32_at(8),
            position_error: i32_at(12),
            aux_position: i32_at(16),
            velocity: i32_at(20),
            torque: i32_at(24),
            analog: u16::from_le_bytes([b[28], b[29]]),
            halls: b[30],
            user_variable: i32_at(32),
        });
        block += 1;
    }
    Ok(DataRecord {
        sample_number,
        axis_mask,
        axes,
    })
}

/// What [`Galil::identify`] found, for `ctcr devices check`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GalilIdentity {
    /// The configured address.
    pub address: String,
    /// Serial number (`MG _BN`).
    pub serial_number: String,
    /// Firmware revision: `None`, because the revision query is outside the
    /// command subset ctcr sends.
    pub firmware: Option<String>,
    /// Axes the controller reports positions for (`TP`).
    pub controller_axes: usize,
    /// Rotation axis letters, innermost tube first.
    pub rotation_axes: String,
    /// Translation axis letters, innermost tube first.
    pub translation_axes: String,
    /// Current rotation readings (deg), innermost tube first.
    pub alpha_deg: Vec<f64>,
    /// Current translation readings (mm).
    pub beta_mm: Vec<f64>,
    /// Median `TP` round trip (s).
    pub tp_round_trip_s: f64,
    /// Whether the controller answers `QR` with a data record.
    pub qr_works: bool,
    /// Median `QR` round trip (s), when `QR` works.
    pub qr_round_trip_s: Option<f64>,
    /// Why `QR` is not usable, when it is not.
    pub qr_problem: Option<String>,
    /// Polling rate the stream can reach: one poll per round trip of the
    /// command it uses (Hz).
    pub max_poll_rate_hz: f64,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panic while holding the lock cannot leave the connection in a state
    // worse than a protocol error, which the next command detects.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// Why one exchange failed.
#[derive(Debug)]
enum Failure {
    Timeout,
    Closed(String),
    Garbage(String),
}

/// A terminated reply.
enum Raw {
    /// `value:` (the value may be empty: plain `:`).
    Value(String),
    /// A binary data record (without the `:`).
    Record(Vec<u8>),
    /// `?`.
    Rejected,
}

#[derive(Clone, Copy, PartialEq)]
enum Expect {
    Text,
    Record,
}

/// The TCP connection with the one-command-in-flight protocol.
struct Link {
    device: String,
    addrs: Vec<SocketAddr>,
    timeout: Duration,
    stream: Option<TcpStream>,
    pending: Vec<u8>,
    /// Re-sent after a reconnect: echo off and the software limits.
    restore: Vec<String>,
    reconnects: usize,
}

fn is_timeout(e: &std::io::Error) -> bool {
    matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut)
}

fn is_text_byte(b: u8) -> bool {
    (0x20..0x7f).contains(&b) || matches!(b, b'\r' | b'\n' | b'\t')
}

fn preview(bytes: &[u8]) -> String {
    let shown: Vec<String> = bytes.iter().take(16).map(|b| format!("{b:02x}")).collect();
    let more = if bytes.len() > 16 { " …" } else { "" };
    format!("bytes {}{more}", shown.join(" "))
}

impl Link {
    fn open(
        device: String,
        addrs: Vec<SocketAddr>,
        timeout: Duration,
    ) -> Result<Self, DeviceError> {
        let mut link = Link {
            device,
            addrs,
            timeout,
            stream: None,
            pending: Vec::new(),
            restore: Vec::new(),
            reconnects: 0,
        };
        link.connect()?;
        Ok(link)
    }

    fn connect(&mut self) -> Result<(), DeviceError> {
        self.close();
        let mut last: Option<(SocketAddr, std::io::Error)> = None;
        for addr in &self.addrs {
            match TcpStream::connect_timeout(addr, self.timeout) {
                Ok(s) => {
                    // Commands are tiny: send each at once, not after Nagle's delay.
                    let _ = s.set_nodelay(true);
                    if let Err(e) = s.set_write_timeout(Some(self.timeout)) {
                        last = Some((*addr, e));
                        continue;
                    }
                    self.stream = Some(s);
                    return Ok(());
                }
                Err(e) => last = Some((*addr, e)),
            }
        }
        Err(match last {
            Some((addr, e)) if is_timeout(&e) => DeviceError::Timeout {
                device: self.device.clone(),
                what: format!("TCP connection to {addr}"),
                waited_s: self.timeout.as_secs_f64(),
            },
            Some((addr, e)) => DeviceError::Disconnected {
                device: self.device.clone(),
                detail: format!("cannot connect to {addr}: {e}"),
            },
            None => DeviceError::Disconnected {
                device: self.device.clone(),
                detail: "no address to connect to".into(),
            },
        })
    }

    fn close(&mut self) {
        if let Some(s) = self.stream.take() {
            let _ = s.shutdown(Shutdown::Both);
        }
        self.pending.clear();
    }

    /// Throws away bytes that arrived unasked (a late reply after a
    /// timeout), so they are not taken for the next command's reply.
    fn discard_stale(&mut self) -> Result<(), Failure> {
        self.pending.clear();
        let stream = self
            .stream
            .as_mut()
            .ok_or_else(|| Failure::Closed("not connected".into()))?;
        stream
            .set_nonblocking(true)
            .map_err(|e| Failure::Closed(e.to_string()))?;
        let mut buf = [0u8; 512];
        let mut result = Ok(());
        // Bounded: a controller flooding unsolicited bytes is caught by the
        // reply parser instead.
        for _ in 0..64 {
            match stream.read(&mut buf) {
                Ok(0) => {
                    result = Err(Failure::Closed(
                        "the controller closed the connection".into(),
                    ));
                    break;
                }
                Ok(_) => continue,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(e) if is_timeout(&e) => break,
                Err(e) => {
                    result = Err(Failure::Closed(e.to_string()));
                    break;
                }
            }
        }
        if stream.set_nonblocking(false).is_err() && result.is_ok() {
            result = Err(Failure::Closed("cannot restore blocking mode".into()));
        }
        result
    }

    /// Reads what is pending until nothing arrives for a short while.
    fn drain(&mut self) {
        self.pending.clear();
        let Some(stream) = self.stream.as_mut() else {
            return;
        };
        let end = Instant::now() + self.timeout.max(Duration::from_millis(200));
        let mut buf = [0u8; 1024];
        let _ = stream.set_read_timeout(Some(DRAIN_QUIET));
        while Instant::now() < end {
            match stream.read(&mut buf) {
                Ok(0) => {
                    self.close();
                    return;
                }
                Ok(_) => continue,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(e) if is_timeout(&e) => return,
                Err(_) => {
                    self.close();
                    return;
                }
            }
        }
    }

    /// Reads at least one more byte into `pending` before `deadline`.
    fn fill(&mut self, deadline: Instant) -> Result<(), Failure> {
        let Link {
            stream, pending, ..
        } = self;
        let stream = stream
            .as_mut()
            .ok_or_else(|| Failure::Closed("not connected".into()))?;
        let mut buf = [0u8; 1024];
        loop {
            let now = Instant::now();
            if now >= deadline {
                return Err(Failure::Timeout);
            }
            let wait = (deadline - now).max(Duration::from_millis(1));
            stream
                .set_read_timeout(Some(wait))
                .map_err(|e| Failure::Closed(e.to_string()))?;
            match stream.read(&mut buf) {
                Ok(0) => {
                    return Err(Failure::Closed(
                        "the controller closed the connection".into(),
                    ))
                }
                Ok(n) => {
                    pending.extend_from_slice(&buf[..n]);
                    return Ok(());
                }
                Err(e) if is_timeout(&e) || e.kind() == ErrorKind::Interrupted => continue,
                Err(e) => return Err(Failure::Closed(e.to_string())),
            }
        }
    }

    fn read_text(&mut self, deadline: Instant) -> Result<Raw, Failure> {
        let mut scanned = 0;
        loop {
            if let Some(off) = self.pending[scanned..]
                .iter()
                .position(|&b| b == b':' || b == b'?' || !is_text_byte(b))
            {
                let pos = scanned + off;
                let b = self.pending[pos];
                if !is_text_byte(b) {
                    return Err(Failure::Garbage(format!(
                        "non-text reply ({})",
                        preview(&self.pending)
                    )));
                }
                let reply: Vec<u8> = self.pending.drain(..=pos).collect();
                let text = String::from_utf8_lossy(&reply[..pos]).trim().to_string();
                return if b == b'?' {
                    if text.is_empty() {
                        Ok(Raw::Rejected)
                    } else {
                        Err(Failure::Garbage(format!("'{text}' before '?'")))
                    }
                } else {
                    Ok(Raw::Value(text))
                };
            }
            scanned = self.pending.len();
            if scanned > MAX_TEXT_REPLY_BYTES {
                return Err(Failure::Garbage(format!(
                    "no ':' or '?' after {scanned} bytes"
                )));
            }
            self.fill(deadline)?;
        }
    }

    fn read_record(&mut self, deadline: Instant) -> Result<Raw, Failure> {
        while self.pending.is_empty() {
            self.fill(deadline)?;
        }
        match self.pending[0] {
            b'?' => {
                self.pending.drain(..1);
                return Ok(Raw::Rejected);
            }
            b if b & 0x80 == 0 => {
                return Err(Failure::Garbage(format!(
                    "expected a binary data record (first byte with its high bit set), got {}",
                    preview(&self.pending)
                )))
            }
            _ => {}
        }
        while self.pending.len() < 4 {
            self.fill(deadline)?;
        }
        let length = u16::from_le_bytes([self.pending[2], self.pending[3]]) as usize;
        if !(6..=MAX_RECORD_BYTES).contains(&length) {
            return Err(Failure::Garbage(format!(
                "data record header gives an impossible length of {length} bytes"
            )));
        }
        while self.pending.len() < length + 1 {
            self.fill(deadline)?;
        }
        if self.pending[length] != b':' {
            return Err(Failure::Garbage(format!(
                "data record of {length} bytes is followed by 0x{:02x}, not ':'",
                self.pending[length]
            )));
        }
        let record: Vec<u8> = self.pending.drain(..length).collect();
        self.pending.drain(..1);
        Ok(Raw::Record(record))
    }

    /// Sends one command and reads its reply, without recovery.
    fn exchange(&mut self, cmd: &str, expect: Expect) -> Result<Raw, Failure> {
        self.discard_stale()?;
        let stream = self
            .stream
            .as_mut()
            .ok_or_else(|| Failure::Closed("not connected".into()))?;
        let mut line = Vec::with_capacity(cmd.len() + 1);
        line.extend_from_slice(cmd.as_bytes());
        line.push(b'\r');
        if let Err(e) = stream.write_all(&line) {
            return Err(if is_timeout(&e) {
                Failure::Timeout
            } else {
                Failure::Closed(e.to_string())
            });
        }
        let deadline = Instant::now() + self.timeout;
        match expect {
            Expect::Text => self.read_text(deadline),
            Expect::Record => self.read_record(deadline),
        }
    }

    /// `MG 1` answers `1.0000`: the controller is alive and in step.
    fn probe(&mut self) -> bool {
        matches!(self.exchange("MG 1", Expect::Text),
            Ok(Raw::Value(v)) if parse_number(&v).is_some_and(|x| (x - 1.0).abs() < 1e-9))
    }

    fn reconnect(&mut self) -> Result<(), DeviceError> {
        self.connect()?;
        self.reconnects += 1;
        for cmd in self.restore.clone() {
            match self.exchange(&cmd, Expect::Text) {
                Ok(Raw::Value(_)) => {}
                Ok(_) => {
                    self.close();
                    return Err(DeviceError::Refused {
                        device: self.device.clone(),
                        command: cmd,
                        reason: "rejected while restoring the connection after a reconnect".into(),
                    });
                }
                Err(f) => {
                    self.close();
                    return Err(self.failure_error(&cmd, f));
                }
            }
        }
        Ok(())
    }

    fn failure_error(&self, cmd: &str, f: Failure) -> DeviceError {
        match f {
            Failure::Timeout => DeviceError::Timeout {
                device: self.device.clone(),
                what: format!("reply to '{cmd}'"),
                waited_s: self.timeout.as_secs_f64(),
            },
            Failure::Closed(detail) => DeviceError::Disconnected {
                device: self.device.clone(),
                detail: format!("{detail} (during '{cmd}')"),
            },
            Failure::Garbage(detail) => DeviceError::Protocol {
                device: self.device.clone(),
                command: cmd.to_string(),
                detail,
            },
        }
    }

    /// The error of `cmd` whose first try failed with `first` and which is
    /// not tried again: a timeout's reply goes unanswered for
    /// `timeout_why`, a lost connection's detail ends in `closed_why`.
    fn unrecovered(
        &self,
        cmd: &str,
        first: Failure,
        timeout_why: &str,
        closed_why: &str,
    ) -> DeviceError {
        match first {
            Failure::Timeout => DeviceError::Timeout {
                device: self.device.clone(),
                what: format!("reply to '{cmd}' ({timeout_why})"),
                waited_s: self.timeout.as_secs_f64(),
            },
            Failure::Closed(d) | Failure::Garbage(d) => DeviceError::Disconnected {
                device: self.device.clone(),
                detail: format!("{d} during '{cmd}'{closed_why}"),
            },
        }
    }

    /// One command with the recovery discipline (see the module docs).
    fn transact(&mut self, cmd: &str, expect: Expect) -> Result<Raw, DeviceError> {
        let first = match self.exchange(cmd, expect) {
            Ok(r) => return Ok(r),
            Err(Failure::Garbage(detail)) => {
                // Whatever else is in flight belongs to the garbage.
                self.drain();
                return Err(self.failure_error(cmd, Failure::Garbage(detail)));
            }
            Err(f) => f,
        };
        let alive = matches!(first, Failure::Timeout) && {
            self.drain();
            let ok = self.probe();
            if ok {
                // A late reply that read as the probe's leaves the probe's
                // own reply in flight: let it arrive and drop it.
                self.drain();
            }
            ok
        };
        if !alive {
            if let Err(e) = self.reconnect() {
                return Err(self.unrecovered(
                    cmd,
                    first,
                    &format!("nor to the 'MG 1' probe; reconnecting failed: {e}"),
                    &format!("; reconnecting failed: {e}"),
                ));
            }
        }
        if cmd.starts_with("BG") {
            // A lost BG may or may not have started the motion.
            return Err(self.unrecovered(
                cmd,
                first,
                "the controller answers again, but whether the move began is unknown: check is_moving",
                " (reconnected, but whether the move began is unknown: check is_moving)",
            ));
        }
        match self.exchange(cmd, expect) {
            Ok(r) => Ok(r),
            Err(f) => {
                // Start the next command on a fresh connection, so that a
                // reply still in flight cannot be taken for its own.
                self.close();
                Err(self.failure_error(cmd, f))
            }
        }
    }

    fn refused(&mut self, cmd: &str) -> DeviceError {
        let reason = match self.transact("TC1", Expect::Text) {
            Ok(Raw::Value(s)) if !s.is_empty() => s,
            Ok(Raw::Value(_)) => "rejected ('TC1' gave no reason)".to_string(),
            Ok(_) => "rejected ('TC1' was rejected too)".to_string(),
            Err(e) => format!("rejected ('TC1' failed: {e})"),
        };
        DeviceError::Refused {
            device: self.device.clone(),
            command: cmd.to_string(),
            reason,
        }
    }

    /// A command answered with `:` or `value:`; `?` becomes `Refused` with
    /// the `TC1` reason.
    fn command(&mut self, cmd: &str) -> Result<String, DeviceError> {
        match self.transact(cmd, Expect::Text)? {
            Raw::Value(v) => Ok(v),
            Raw::Rejected => Err(self.refused(cmd)),
            Raw::Record(_) => Err(self.failure_error(
                cmd,
                Failure::Garbage("binary record where text was expected".into()),
            )),
        }
    }

    /// `QR`: the data record bytes.
    fn record(&mut self, cmd: &str) -> Result<Vec<u8>, DeviceError> {
        match self.transact(cmd, Expect::Record)? {
            Raw::Record(r) => Ok(r),
            Raw::Rejected => Err(self.refused(cmd)),
            Raw::Value(_) => Err(self.failure_error(
                cmd,
                Failure::Garbage("text where a data record was expected".into()),
            )),
        }
    }
}

/// A Galil number: `1.0000`, ` 1000`, `-12.5`.
fn parse_number(s: &str) -> Option<f64> {
    s.trim().parse::<f64>().ok().filter(|x| x.is_finite())
}

/// `TP`'s comma-separated positions, one per controller axis.
fn parse_positions(s: &str) -> Result<Vec<i64>, String> {
    s.split(',')
        .map(|f| {
            parse_number(f)
                .filter(|x| x.abs() < 1e15)
                .map(|x| x.round() as i64)
                .ok_or_else(|| format!("'{}' in '{s}' is not a position", f.trim()))
        })
        .collect()
}

/// `v0,,v2` for values of axes 0 and 2: the positional axis syntax.
fn positional(values: &[(usize, i64)]) -> String {
    let last = values.iter().map(|v| v.0).max().unwrap_or(0);
    let mut fields = vec![String::new(); last + 1];
    for &(axis, v) in values {
        fields[axis] = v.to_string();
    }
    fields.join(",")
}

fn letters(axes: &[usize]) -> String {
    axes.iter().map(|&a| AXIS_LETTERS[a] as char).collect()
}

/// Conversions between counts and joint readings.
#[derive(Debug, Clone)]
struct Scale {
    rotation: Vec<usize>,
    translation: Vec<usize>,
    counts_per_deg: f64,
    counts_per_mm: f64,
    zero_mm: f64,
}

impl Scale {
    fn alpha_counts(&self, deg: f64) -> i64 {
        (deg * self.counts_per_deg).round() as i64
    }
    fn beta_counts(&self, mm: f64) -> i64 {
        ((mm - self.zero_mm) * self.counts_per_mm).round() as i64
    }
    /// Encoder sample from the counts of each axis (`None`: not reported).
    fn sample(
        &self,
        time_s: f64,
        counts: impl Fn(usize) -> Option<i64>,
    ) -> Result<EncoderSample, usize> {
        let get = |a: usize| counts(a).ok_or(a);
        Ok(EncoderSample {
            time_s,
            alpha_deg: self
                .rotation
                .iter()
                .map(|&a| get(a).map(|c| c as f64 / self.counts_per_deg))
                .collect::<Result<_, _>>()?,
            beta_mm: self
                .translation
                .iter()
                .map(|&a| get(a).map(|c| c as f64 / self.counts_per_mm + self.zero_mm))
                .collect::<Result<_, _>>()?,
        })
    }
}

#[derive(Default)]
struct StreamBuf {
    samples: Vec<EncoderSample>,
    error: Option<DeviceError>,
}

struct StreamThread {
    stop_tx: mpsc::Sender<()>,
    handle: JoinHandle<()>,
}

/// The Galil controller as the bench's actuation unit.
///
/// Dropping it stops and joins the poll thread (motion is left as it is;
/// call [`Actuators::stop`] first to stop it).
pub struct Galil {
    device: String,
    cfg: GalilConfig,
    scale: Scale,
    ranges: JointRanges,
    link: Arc<Mutex<Link>>,
    clock: HostClock,
    serial_number: String,
    stream: Option<StreamThread>,
    stream_buf: Arc<Mutex<StreamBuf>>,
}

impl std::fmt::Debug for Galil {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Galil")
            .field("address", &self.cfg.address)
            .field("serial_number", &self.serial_number)
            .field("rotation_axes", &self.cfg.rotation_axes)
            .field("translation_axes", &self.cfg.translation_axes)
            .field("streaming", &self.stream.is_some())
            .finish()
    }
}

impl Galil {
    /// Connects to the controller of `cfg`, stamping samples with Unix epoch
    /// time; see [`Galil::connect_with_clock`].
    pub fn connect(cfg: &GalilConfig, ranges: &JointRanges) -> Result<Galil, DeviceError> {
        Self::connect_with_clock(cfg, ranges, unix_clock())
    }

    /// Connects (TCP, within `timeout_s`), turns echo off (`EO 0`), reads the
    /// serial number (`MG _BN`), programs the software limits `BL`/`FL` of
    /// every used axis from `ranges` and only then turns the servos on
    /// (`SH`), so that no motion can happen without the limits.
    ///
    /// `clock` is the host clock samples are stamped with (seconds).
    pub fn connect_with_clock(
        cfg: &GalilConfig,
        ranges: &JointRanges,
        clock: HostClock,
    ) -> Result<Galil, DeviceError> {
        let (rotation, translation) = cfg.axes()?;
        let tubes = rotation.len();
        check_ranges(ranges, tubes)?;
        let addrs = cfg.socket_addrs()?;
        let device = format!("Galil controller at {}", cfg.address.trim());
        let scale = Scale {
            rotation: rotation.clone(),
            translation: translation.clone(),
            counts_per_deg: cfg.counts_per_deg,
            counts_per_mm: cfg.counts_per_mm,
            zero_mm: cfg.translation_zero_mm,
        };
        let mut bl = Vec::new();
        let mut fl = Vec::new();
        for i in 0..tubes {
            let [lo, hi] = ranges.alpha_deg[i];
            bl.push((rotation[i], scale.alpha_counts(lo)));
            fl.push((rotation[i], scale.alpha_counts(hi)));
            let [lo, hi] = ranges.beta_mm[i];
            bl.push((translation[i], scale.beta_counts(lo)));
            fl.push((translation[i], scale.beta_counts(hi)));
        }
        let limits = [
            format!("BL {}", positional(&bl)),
            format!("FL {}", positional(&fl)),
        ];
        let mut link = Link::open(
            device.clone(),
            addrs,
            Duration::from_secs_f64(cfg.timeout_s),
        )?;
        // Echo off first: an echoed command would read as part of a reply.
        link.command("EO 0")?;
        let bn = link.command("MG _BN")?;
        let serial_number = match parse_number(&bn) {
            Some(x) if x.fract() == 0.0 => format!("{}", x as i64),
            Some(x) => format!("{x}"),
            None => {
                return Err(DeviceError::Protocol {
                    device,
                    command: "MG _BN".into(),
                    detail: format!("'{bn}' is not a serial number"),
                })
            }
        };
        for cmd in &limits {
            link.command(cmd)?;
        }
        let mut used: Vec<usize> = rotation.iter().chain(&translation).copied().collect();
        used.sort_unstable();
        link.command(&format!("SH{}", letters(&used)))?;
        link.restore = std::iter::once("EO 0".to_string())
            .chain(limits.iter().cloned())
            .collect();
        Ok(Galil {
            device,
            cfg: cfg.clone(),
            scale,
            ranges: ranges.clone(),
            link: Arc::new(Mutex::new(link)),
            clock,
            serial_number,
            stream: None,
            stream_buf: Arc::new(Mutex::new(StreamBuf::default())),
        })
    }

    /// The controller's serial number (`MG _BN`).
    pub fn serial_number(&self) -> &str {
        &self.serial_number
    }

    /// How many times the connection was re-established after a timeout or
    /// a dropped connection.
    pub fn reconnects(&self) -> usize {
        lock(&self.link).reconnects
    }

    /// Sends one raw command (from the subset in the module docs) and
    /// returns its reply's value (empty for a plain `:`), with the same
    /// timeout, recovery and `TC1` handling as every other command.
    fn command(&mut self, cmd: &str) -> Result<String, DeviceError> {
        lock(&self.link).command(cmd)
    }

    /// Identifies the controller for `ctcr devices check`: serial number,
    /// axes, current positions, the round trip of `TP` and `QR` (median of
    /// 10 each) and whether `QR` works. Run it while not streaming, or the
    /// round trips include waits for the poll thread.
    pub fn identify(&mut self) -> Result<GalilIdentity, DeviceError> {
        let mut tp_trips = Vec::with_capacity(IDENTIFY_ROUND_TRIPS);
        let mut positions = Vec::new();
        for _ in 0..IDENTIFY_ROUND_TRIPS {
            let t0 = Instant::now();
            let reply = self.command("TP")?;
            tp_trips.push(t0.elapsed().as_secs_f64());
            positions = self.positions_from(&reply, "TP")?;
        }
        let now = (self.clock)();
        let sample = self
            .scale
            .sample(now, |a| positions.get(a).copied())
            .map_err(|a| self.missing_axis("TP", a))?;
        let mut qr_trips = Vec::new();
        let mut qr_problem = None;
        for _ in 0..IDENTIFY_ROUND_TRIPS {
            let t0 = Instant::now();
            match lock(&self.link).record("QR") {
                Ok(bytes) => {
                    qr_trips.push(t0.elapsed().as_secs_f64());
                    if let Err(e) = parse_data_record(&bytes) {
                        qr_problem = Some(e);
                        break;
                    }
                }
                Err(DeviceError::Refused { reason, .. }) => {
                    qr_problem = Some(format!("QR refused: {reason}"));
                    break;
                }
                Err(e @ DeviceError::Protocol { .. }) => {
                    qr_problem = Some(e.to_string());
                    break;
                }
                Err(e) => return Err(e),
            }
        }
        let qr_works = qr_problem.is_none();
        let tp_round_trip_s = median(&mut tp_trips);
        let qr_round_trip_s = qr_works.then(|| median(&mut qr_trips));
        let used = qr_round_trip_s.unwrap_or(tp_round_trip_s);
        Ok(GalilIdentity {
            address: self.cfg.address.clone(),
            serial_number: self.serial_number.clone(),
            firmware: None,
            controller_axes: positions.len(),
            rotation_axes: letters(&self.scale.rotation),
            translation_axes: letters(&self.scale.translation),
            alpha_deg: sample.alpha_deg,
            beta_mm: sample.beta_mm,
            tp_round_trip_s,
            qr_works,
            qr_round_trip_s,
            qr_problem,
            max_poll_rate_hz: (1.0 / used.max(1e-6)).min(1.0 / SERVO_TICK_S),
        })
    }

    fn missing_axis(&self, cmd: &str, axis: usize) -> DeviceError {
        DeviceError::Protocol {
            device: self.device.clone(),
            command: cmd.into(),
            detail: format!(
                "no position for axis {} (does this controller have that many axes?)",
                AXIS_LETTERS[axis] as char
            ),
        }
    }

    fn positions_from(&self, reply: &str, cmd: &str) -> Result<Vec<i64>, DeviceError> {
        parse_positions(reply).map_err(|detail| DeviceError::Protocol {
            device: self.device.clone(),
            command: cmd.into(),
            detail,
        })
    }

    fn stop_stream_thread(&mut self) -> Result<(), DeviceError> {
        if let Some(t) = self.stream.take() {
            drop(t.stop_tx);
            if t.handle.join().is_err() {
                return Err(DeviceError::Other {
                    device: self.device.clone(),
                    detail: "the encoder poll thread panicked".into(),
                });
            }
        }
        Ok(())
    }
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn check_ranges(ranges: &JointRanges, tubes: usize) -> Result<(), DeviceError> {
    let bad = |detail: String| DeviceError::Limit(detail);
    if ranges.alpha_deg.len() != tubes || ranges.beta_mm.len() != tubes {
        return Err(bad(format!(
            "the joint ranges give {} rotation and {} translation ranges for {tubes} tubes",
            ranges.alpha_deg.len(),
            ranges.beta_mm.len()
        )));
    }
    for (what, rs) in [
        ("rotation", &ranges.alpha_deg),
        ("translation", &ranges.beta_mm),
    ] {
        for (i, r) in rs.iter().enumerate() {
            if !(r[0].is_finite() && r[1].is_finite() && r[0] <= r[1]) {
                return Err(bad(format!(
                    "tube {} {what} range [{}, {}] is not an interval",
                    i + 1,
                    r[0],
                    r[1]
                )));
            }
            if r[0].abs() > 1e6 || r[1].abs() > 1e6 {
                return Err(bad(format!(
                    "tube {} {what} range [{}, {}] is beyond ±1e6",
                    i + 1,
                    r[0],
                    r[1]
                )));
            }
        }
    }
    Ok(())
}

/// Rounds an acceleration to the controller's 1024 counts/s² steps.
fn accel_counts(counts_s2: f64) -> i64 {
    let steps = (counts_s2 / ACCEL_QUANTUM_COUNTS_S2 as f64)
        .round()
        .max(1.0);
    ((steps as i64) * ACCEL_QUANTUM_COUNTS_S2).min(MAX_ACCEL_COUNTS_S2)
}

impl Drop for Galil {
    fn drop(&mut self) {
        let _ = self.stop_stream_thread();
    }
}

impl Actuators for Galil {
    fn tubes(&self) -> usize {
        self.scale.rotation.len()
    }

    /// Refuses targets outside the joint ranges before sending anything,
    /// then reads the positions (`TP`) and sends per-axis `SP`, `AC`, `DC`
    /// proportional to each axis' distance (so every axis arrives together,
    /// the leading one at the move's speed and the configured acceleration),
    /// the targets (`PA`) and one `BG` naming the moving axes.
    fn start_move(&mut self, m: &Move) -> Result<(), DeviceError> {
        let tubes = self.tubes();
        if m.alpha_deg.len() > tubes || m.beta_mm.len() > tubes {
            return Err(DeviceError::Limit(format!(
                "the move names {} rotation and {} translation targets for {tubes} tubes",
                m.alpha_deg.len(),
                m.beta_mm.len()
            )));
        }
        if let Some(v) = self.ranges.violation(m) {
            return Err(DeviceError::Limit(v));
        }
        // (axis, target counts, max speed counts/s, max accel counts/s²)
        let mut targets: Vec<(usize, i64, f64, f64)> = Vec::new();
        let rotates = m.alpha_deg.iter().any(Option::is_some);
        let translates = m.beta_mm.iter().any(Option::is_some);
        for (speed, needed, name) in [
            (m.rotation_speed_deg_s, rotates, "rotation_speed_deg_s"),
            (
                m.translation_speed_mm_s,
                translates,
                "translation_speed_mm_s",
            ),
        ] {
            if needed && !(speed.is_finite() && speed > 0.0) {
                return Err(DeviceError::Limit(format!(
                    "{name} = {speed} must be a positive speed"
                )));
            }
        }
        for (i, t) in m.alpha_deg.iter().enumerate() {
            if let Some(deg) = t {
                targets.push((
                    self.scale.rotation[i],
                    self.scale.alpha_counts(*deg),
                    m.rotation_speed_deg_s * self.cfg.counts_per_deg,
                    self.cfg.accel_deg_s2 * self.cfg.counts_per_deg,
                ));
            }
        }
        for (i, t) in m.beta_mm.iter().enumerate() {
            if let Some(mm) = t {
                targets.push((
                    self.scale.translation[i],
                    self.scale.beta_counts(*mm),
                    m.translation_speed_mm_s * self.cfg.counts_per_mm,
                    self.cfg.translation_accel_mm_s2 * self.cfg.counts_per_mm,
                ));
            }
        }
        if targets.is_empty() {
            return Ok(());
        }
        let mut link = lock(&self.link);
        let reply = link.command("TP")?;
        let now = parse_positions(&reply).map_err(|detail| DeviceError::Protocol {
            device: self.device.clone(),
            command: "TP".into(),
            detail,
        })?;
        let mut moving = Vec::new();
        for &(axis, target, v, a) in &targets {
            let current = *now.get(axis).ok_or_else(|| self.missing_axis("TP", axis))?;
            let distance = (target - current).abs() as f64;
            if distance > 0.0 {
                moving.push((axis, target, distance, v, a));
            }
        }
        if moving.is_empty() {
            return Ok(());
        }
        moving.sort_by_key(|t| t.0);
        // One profile in "fraction of the move" units: the axis with the
        // least speed (accel) per distance leads; the others scale by
        // their distance and arrive with it.
        let speed_frac = moving
            .iter()
            .map(|t| t.3 / t.2)
            .fold(f64::INFINITY, f64::min);
        let accel_frac = moving
            .iter()
            .map(|t| t.4 / t.2)
            .fold(f64::INFINITY, f64::min);
        let sp: Vec<(usize, i64)> = moving
            .iter()
            .map(|t| (t.0, ((speed_frac * t.2).round() as i64).max(1)))
            .collect();
        let ac: Vec<(usize, i64)> = moving
            .iter()
            .map(|t| (t.0, accel_counts(accel_frac * t.2)))
            .collect();
        let pa: Vec<(usize, i64)> = moving.iter().map(|t| (t.0, t.1)).collect();
        let axes: Vec<usize> = moving.iter().map(|t| t.0).collect();
        link.command(&format!("SP {}", positional(&sp)))?;
        link.command(&format!("AC {}", positional(&ac)))?;
        link.command(&format!("DC {}", positional(&ac)))?;
        link.command(&format!("PA {}", positional(&pa)))?;
        link.command(&format!("BG{}", letters(&axes)))?;
        Ok(())
    }

    /// `MG _BGx` for every used axis: 1 while it profiles a move.
    fn is_moving(&mut self) -> Result<bool, DeviceError> {
        let mut axes: Vec<usize> = self
            .scale
            .rotation
            .iter()
            .chain(&self.scale.translation)
            .copied()
            .collect();
        axes.sort_unstable();
        let mut link = lock(&self.link);
        for a in axes {
            let cmd = format!("MG _BG{}", AXIS_LETTERS[a] as char);
            let reply = link.command(&cmd)?;
            let v = parse_number(&reply).ok_or_else(|| DeviceError::Protocol {
                device: self.device.clone(),
                command: cmd.clone(),
                detail: format!("'{reply}' is not 0 or 1"),
            })?;
            if v != 0.0 {
                return Ok(true);
            }
        }
        Ok(false)
    }

    /// `ST`: every axis decelerates to a stop. Waits at most for the poll
    /// thread's command in flight.
    fn stop(&mut self) -> Result<(), DeviceError> {
        lock(&self.link).command("ST").map(|_| ())
    }

    /// `TP`, stamped at the midpoint of the round trip on the host clock.
    fn read(&mut self) -> Result<EncoderSample, DeviceError> {
        let t0 = (self.clock)();
        let reply = self.command("TP")?;
        let t1 = (self.clock)();
        let positions = self.positions_from(&reply, "TP")?;
        self.scale
            .sample(0.5 * (t0 + t1), |a| positions.get(a).copied())
            .map_err(|a| self.missing_axis("TP", a))
    }

    /// Starts (or restarts) the poll thread: `QR` every `period_s` (at least
    /// 1 ms, the servo tick), stamped through a clock fit of the sample
    /// number against arrival time; `TP` stamped at the round trip's
    /// midpoint when the controller rejects `QR`.
    fn start_stream(&mut self, period_s: f64) -> Result<(), DeviceError> {
        if !(period_s.is_finite() && period_s > 0.0) {
            return Err(DeviceError::Other {
                device: self.device.clone(),
                detail: format!("stream period {period_s} s must be positive"),
            });
        }
        self.stop_stream_thread()?;
        *lock(&self.stream_buf) = StreamBuf::default();
        let (stop_tx, stop_rx) = mpsc::channel();
        let poller = Poller {
            link: Arc::clone(&self.link),
            scale: self.scale.clone(),
            clock: Arc::clone(&self.clock),
            device: self.device.clone(),
            use_qr: true,
            first: true,
            unwrap: CounterUnwrap::new(1 << 16),
            sync: ClockSync::new(),
            last_count: None,
            reconnects_at_start: lock(&self.link).reconnects,
        };
        let buf = Arc::clone(&self.stream_buf);
        let period = Duration::from_secs_f64(period_s.max(MIN_POLL_PERIOD_S));
        let handle = std::thread::Builder::new()
            .name("galil-poll".into())
            .spawn(move || poller.run(period, &buf, &stop_rx))
            .map_err(|e| DeviceError::Other {
                device: self.device.clone(),
                detail: format!("cannot start the encoder poll thread: {e}"),
            })?;
        self.stream = Some(StreamThread { stop_tx, handle });
        Ok(())
    }

    /// Samples since the last call. When the poll thread failed (timeout,
    /// disconnect, garbage), the samples before the failure come first and
    /// the next call returns the error, once; the thread has stopped then.
    fn drain_stream(&mut self) -> Result<Vec<EncoderSample>, DeviceError> {
        let mut buf = lock(&self.stream_buf);
        if !buf.samples.is_empty() {
            return Ok(std::mem::take(&mut buf.samples));
        }
        match buf.error.take() {
            Some(e) => Err(e),
            None => Ok(Vec::new()),
        }
    }

    /// Stops and joins the poll thread; samples not yet drained stay
    /// available to [`Actuators::drain_stream`].
    fn stop_stream(&mut self) -> Result<(), DeviceError> {
        self.stop_stream_thread()
    }
}

/// The poll thread's state.
struct Poller {
    link: Arc<Mutex<Link>>,
    scale: Scale,
    clock: HostClock,
    device: String,
    use_qr: bool,
    first: bool,
    unwrap: CounterUnwrap,
    sync: ClockSync,
    last_count: Option<u64>,
    /// The link's reconnect count when the stream started.
    reconnects_at_start: usize,
}

impl Poller {
    fn run(mut self, period: Duration, buf: &Mutex<StreamBuf>, stop: &mpsc::Receiver<()>) {
        let start = Instant::now();
        let mut k: u32 = 0;
        loop {
            match self.poll() {
                Ok(Some(s)) => lock(buf).samples.push(s),
                Ok(None) => {}
                Err(e) => {
                    lock(buf).error = Some(e);
                    return;
                }
            }
            // Fixed-rate schedule; after a stall, resume at the next slot.
            k = k.saturating_add(1);
            let mut next = start + period * k;
            let now = Instant::now();
            if next < now {
                let slots = (now - start).as_secs_f64() / period.as_secs_f64();
                k = (slots.ceil() as u32).max(k);
                next = start + period * k;
            }
            match stop.recv_timeout(next.saturating_duration_since(Instant::now())) {
                Err(RecvTimeoutError::Timeout) => {}
                // A message or a dropped sender: stop.
                _ => return,
            }
        }
    }

    fn poll(&mut self) -> Result<Option<EncoderSample>, DeviceError> {
        // A reconnect while streaming (by this thread or a command) left a
        // gap of at least one timeout in the stream: the recording is cut,
        // never silently bridged.
        if lock(&self.link).reconnects != self.reconnects_at_start {
            return Err(DeviceError::Disconnected {
                device: self.device.clone(),
                detail: "the connection dropped during the encoder stream and was restored, leaving a gap in the recording".into(),
            });
        }
        let first = std::mem::replace(&mut self.first, false);
        if self.use_qr {
            let reply = lock(&self.link).record("QR");
            let arrival = (self.clock)();
            match reply {
                Ok(bytes) => return self.sample_from_record(&bytes, arrival),
                // Controllers (or firmware) without QR: poll TP instead.
                Err(DeviceError::Refused { .. }) if first => self.use_qr = false,
                Err(e) => return Err(e),
            }
        }
        let t0 = (self.clock)();
        let reply = lock(&self.link).command("TP")?;
        let t1 = (self.clock)();
        let positions = parse_positions(&reply).map_err(|detail| self.protocol("TP", detail))?;
        self.scale
            .sample(0.5 * (t0 + t1), |a| positions.get(a).copied())
            .map(Some)
            .map_err(|a| self.protocol("TP", no_axis(a)))
    }

    fn sample_from_record(
        &mut self,
        bytes: &[u8],
        arrival: f64,
    ) -> Result<Option<EncoderSample>, DeviceError> {
        let rec = parse_data_record(bytes).map_err(|d| self.protocol("QR", d))?;
        let count = self.unwrap.unwrap(rec.sample_number as u64);
        // Polled faster than the servo updates: the same sample again.
        if self.last_count.is_some_and(|last| count <= last) {
            return Ok(None);
        }
        let device_s = count as f64 * SERVO_TICK_S;
        let time_s = self.sync.host_time(device_s).unwrap_or(arrival);
        let mut sample = self
            .scale
            .sample(time_s, |a| rec.axes[a].map(|b| b.motor_position as i64))
            .map_err(|a| self.protocol("QR", no_axis(a)))?;
        self.last_count = Some(count);
        sample.time_s = self.sync.map(device_s, arrival);
        Ok(Some(sample))
    }

    fn protocol(&self, cmd: &str, detail: String) -> DeviceError {
        DeviceError::Protocol {
            device: self.device.clone(),
            command: cmd.into(),
            detail,
        }
    }
}

fn no_axis(a: usize) -> String {
    format!(
        "no position for axis {} (does this controller have that many axes?)",
        AXIS_LETTERS[a] as char
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn positional_syntax_leaves_unnamed_axes_empty() {
        // Galil positional syntax: `PA 1000,,500` sets A and C only.
        assert_eq!(positional(&[(0, 1000), (2, 500)]), "1000,,500");
        assert_eq!(positional(&[(1, -3)]), ",-3");
    }

    #[test]
    fn accelerations_are_whole_multiples_of_1024_and_at_least_1024() {
        assert_eq!(accel_counts(10.0), 1024);
        assert_eq!(accel_counts(30_000.0), 29 * 1024);
        assert_eq!(accel_counts(30_800.0), 30 * 1024);
        assert_eq!(accel_counts(1e12), MAX_ACCEL_COUNTS_S2);
    }

    #[test]
    fn config_rejects_bad_axes_and_numbers() {
        let ok = GalilConfig::new("127.0.0.1");
        assert!(ok.validate().is_ok());
        for (edit, needle) in [
            (
                Box::new(|c: &mut GalilConfig| c.rotation_axes = "AI".into())
                    as Box<dyn Fn(&mut GalilConfig)>,
                "not an axis letter",
            ),
            (
                Box::new(|c| c.translation_axes = "BD".into()),
                "different numbers",
            ),
            (
                Box::new(|c| c.translation_axes = "BDA".into()),
                "used twice",
            ),
            (Box::new(|c| c.counts_per_mm = 0.0), "counts_per_mm"),
            (Box::new(|c| c.timeout_s = f64::NAN), "timeout_s"),
            (Box::new(|c| c.driver = "sim".into()), "not \"galil\""),
        ] {
            let mut c = ok.clone();
            edit(&mut c);
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains(needle), "{e}");
        }
    }

    #[test]
    fn addresses_default_to_port_23() {
        let mut c = GalilConfig::new("127.0.0.1");
        assert_eq!(c.socket_addrs().unwrap()[0].port(), 23);
        c.address = "127.0.0.1:5000".into();
        assert_eq!(c.socket_addrs().unwrap()[0].port(), 5000);
        c.address = "[::1]".into();
        assert_eq!(c.socket_addrs().unwrap()[0].port(), 23);
        c.address = "localhost:7".into();
        assert_eq!(c.socket_addrs().unwrap()[0].port(), 7);
    }
}
