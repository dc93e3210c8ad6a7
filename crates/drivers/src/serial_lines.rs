//! Sensors behind a microcontroller that streams ASCII lines over a serial
//! port (`driver = "serial-lines"`): an MCP3008 read by an Arduino, the
//! TLE493D 2GO kit's virtual COM port, anything that can print.
//!
//! # The protocol
//!
//! * The byte stream is split at `\n`; one `\r` just before it is removed
//!   (`\r\n` and `\n` both end a line). A line may hold at most
//!   [`MAX_LINE_BYTES`] bytes.
//! * Spaces and tabs around the line and around each field are ignored.
//! * An empty line is ignored; a line whose first character is `#` is a
//!   comment (banners, firmware messages) and is ignored too.
//! * Every other line is a data line `t_us,v1[,v2…]`: `t_us` is the
//!   microcontroller's microsecond counter as a decimal unsigned integer
//!   (a `u64`, or a `u32` that wraps at 2³²), the values are decimal
//!   numbers (`-1.5`, `512`, `1e-3`). At least as many values as the
//!   sensor has columns must follow; extra trailing values (the 2GO kit's
//!   temperature) are ignored. Each value is multiplied by `scale`.
//! * A line that breaks these rules — not ASCII, unparsable, too few
//!   values, non-finite, too long, or a `t_us` that is inconsistent with
//!   the previous lines — is dropped and counted, never guessed at.
//!
//! # Time
//!
//! The reader stamps each line with its arrival on the host clock and maps
//! `t_us · 1e-6` to host time with [`ClockSync`] (after [`CounterUnwrap`]
//! for the 2³² wrap), so samples keep the microcontroller's regular spacing
//! instead of the USB transport's jitter. `t_us` must advance line by line,
//! and by no more than the host time that passed plus 1 s; a line that
//! breaks this is dropped, unless the next line continues from it, which
//! means the microcontroller restarted: the fit then starts over.
//!
//! # Failures
//!
//! * No data line for `timeout_s` while started: [`DeviceError::Timeout`]
//!   ([`DeviceError::Protocol`] if garbage arrived meanwhile).
//! * More than half of the lines over a full second dropped:
//!   [`DeviceError::Protocol`] (wrong baud rate? wrong device?).
//! * End of file, hang-up or a read error: [`DeviceError::Disconnected`].

use crate::stream::{lock, Shared, Worker};
use std::collections::HashSet;
use std::io::Read;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

use ctcr_devices::{ClockSync, CounterUnwrap, DeviceError, Sensor, SensorSample};
use ctcr_sensors::SensorKind;
use serde::{Deserialize, Serialize};
use serialport::{SerialPort, TTYPort};

use crate::polled::{unix_clock, HostClock, QualityWindow, MAX_BUFFERED_SAMPLES};

/// The `driver` value in `bench.toml`.
pub const DRIVER: &str = "serial-lines";

/// Longest line accepted (bytes, without the terminator).
pub const MAX_LINE_BYTES: usize = 512;

/// How long [`SerialLines::identify`] listens (s).
pub const IDENTIFY_LISTEN_S: f64 = 1.0;

/// How far `t_us` may run ahead of the host time that passed (s): beyond
/// that a line is a corrupted counter, not transport buffering.
const JUMP_TOLERANCE_S: f64 = 1.0;

/// The counter width `t_us` wraps at when the firmware uses a `u32`.
const WRAP: u64 = 1 << 32;

/// Multiplier applied to the values of a line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Scale {
    /// One factor for every value (e.g. `3.3 / 1024` for ADC codes).
    All(f64),
    /// One factor per column.
    PerColumn(Vec<f64>),
}

impl Default for Scale {
    fn default() -> Self {
        Scale::All(1.0)
    }
}

/// `[sensor]` table of `bench.toml` for `driver = "serial-lines"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SerialLinesConfig {
    /// Must be `"serial-lines"`.
    pub driver: String,
    /// Serial device, e.g. `/dev/ttyACM0` (`port`).
    pub port: String,
    /// Baud rate (`baud`, default 115200; USB CDC ports ignore it).
    #[serde(default = "default_baud")]
    pub baud: u32,
    /// `"inductive"` or `"hall"` (`kind`).
    pub kind: SensorKind,
    /// Multiplier per value: a number for all, or a list per column
    /// (`scale`, default 1).
    #[serde(default)]
    pub scale: Scale,
    /// Names written to `signal.csv` after `time_s` (`columns`; default
    /// `value` for inductive, `bx_mT,by_mT,bz_mT` for hall).
    #[serde(default)]
    pub columns: Option<Vec<String>>,
    /// No data line for this long while started is an error (s)
    /// (`timeout_s`, default 0.5).
    #[serde(default = "default_timeout_s")]
    pub timeout_s: f64,
}

fn default_baud() -> u32 {
    115_200
}
fn default_timeout_s() -> f64 {
    ctcr_devices::SENSOR_STREAM_TIMEOUT_S
}

impl SerialLinesConfig {
    /// A configuration with the defaults for `kind` on `port`.
    pub fn new(port: &str, kind: SensorKind) -> Self {
        Self {
            driver: DRIVER.to_string(),
            port: port.to_string(),
            baud: default_baud(),
            kind,
            scale: Scale::default(),
            columns: None,
            timeout_s: default_timeout_s(),
        }
    }
}

/// One parsed line.
#[derive(Debug, Clone, PartialEq)]
pub enum Line<'a> {
    /// Empty (or only spaces).
    Blank,
    /// `# …`: the text after `#`, trimmed.
    Comment(&'a str),
    /// `t_us,v1[,v2…]`.
    Data {
        /// The device's microsecond counter.
        t_us: u64,
        /// The values as written (unscaled).
        values: Vec<f64>,
    },
}

/// Why a line was dropped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LineError {
    /// Not ASCII text.
    #[error("line is not ASCII text")]
    NotText,
    /// Longer than [`MAX_LINE_BYTES`].
    #[error("line longer than {MAX_LINE_BYTES} bytes without a newline")]
    TooLong,
    /// `t_us` is not a decimal unsigned integer.
    #[error("t_us '{0}' is not an unsigned integer")]
    BadTime(String),
    /// A value is not a finite number.
    #[error("value {index} '{text}' is not a finite number")]
    BadValue {
        /// 1-based position after `t_us`.
        index: usize,
        /// The field as written.
        text: String,
    },
    /// Fewer values than columns.
    #[error("{found} value(s) where {needed} are needed")]
    TooFewValues {
        /// Values on the line.
        found: usize,
        /// Columns of the sensor.
        needed: usize,
    },
    /// `t_us` disagrees with the previous lines.
    #[error("{0}")]
    BadClock(String),
}

/// Parses one line (terminator already removed).
pub fn parse_line(line: &str) -> Result<Line<'_>, LineError> {
    if !line.is_ascii() {
        return Err(LineError::NotText);
    }
    let line = line.strip_suffix('\r').unwrap_or(line).trim();
    if line.is_empty() {
        return Ok(Line::Blank);
    }
    if let Some(comment) = line.strip_prefix('#') {
        return Ok(Line::Comment(comment.trim()));
    }
    let mut fields = line.split(',').map(str::trim);
    let t = fields.next().unwrap_or_default();
    if t.is_empty() || !t.bytes().all(|b| b.is_ascii_digit()) {
        return Err(LineError::BadTime(t.to_string()));
    }
    let t_us = t
        .parse::<u64>()
        .map_err(|_| LineError::BadTime(t.to_string()))?;
    let values = fields
        .enumerate()
        .map(|(i, f)| match f.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(LineError::BadValue {
                index: i + 1,
                text: f.to_string(),
            }),
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Line::Data { t_us, values })
}

/// Splits a byte stream into lines of at most [`MAX_LINE_BYTES`].
#[derive(Debug, Default)]
struct Splitter {
    buf: Vec<u8>,
    /// Skip up to the next `\n` (a fragment, or the rest of a long line).
    skipping: bool,
}

impl Splitter {
    fn push(&mut self, bytes: &[u8], out: &mut Vec<Result<Vec<u8>, LineError>>) {
        for &b in bytes {
            if b == b'\n' {
                if !self.skipping {
                    out.push(Ok(std::mem::take(&mut self.buf)));
                }
                self.buf.clear();
                self.skipping = false;
            } else if !self.skipping {
                if self.buf.len() >= MAX_LINE_BYTES {
                    out.push(Err(LineError::TooLong));
                    self.buf.clear();
                    self.skipping = true;
                } else {
                    self.buf.push(b);
                }
            }
        }
    }
}

/// Maps `t_us` to host time, rejecting inconsistent counters.
#[derive(Debug)]
struct Timebase {
    unwrap: CounterUnwrap,
    last: Option<(u64, f64)>,
    pending: Option<(u64, f64)>,
    sync: ClockSync,
    restarts: u64,
}

impl Timebase {
    fn new() -> Self {
        Self {
            unwrap: CounterUnwrap::new(WRAP),
            last: None,
            pending: None,
            sync: ClockSync::new(),
            restarts: 0,
        }
    }

    fn begin(&mut self, raw: u64, arrival_s: f64) -> f64 {
        self.unwrap = CounterUnwrap::new(WRAP);
        self.sync.reset();
        self.pending = None;
        let count = self.unwrap.unwrap(raw);
        self.last = Some((count, arrival_s));
        self.sync.map(count as f64 * 1e-6, arrival_s)
    }

    /// The host time of a line with counter `t_us` that arrived at
    /// `arrival_s`.
    fn stamp(&mut self, t_us: u64, arrival_s: f64) -> Result<f64, String> {
        let raw = t_us % WRAP;
        let Some((last_count, last_arrival)) = self.last else {
            return Ok(self.begin(raw, arrival_s));
        };
        let mut trial = self.unwrap;
        let count = trial.unwrap(raw);
        let host_dt = (arrival_s - last_arrival).max(0.0);
        if count > last_count {
            let dev_dt = (count - last_count) as f64 * 1e-6;
            if dev_dt <= host_dt + JUMP_TOLERANCE_S {
                self.unwrap = trial;
                self.last = Some((count, arrival_s));
                self.pending = None;
                return Ok(self.sync.map(count as f64 * 1e-6, arrival_s));
            }
        }
        // Inconsistent with the stream so far: a corrupted counter, unless
        // the next line carries on from it (the device restarted).
        if let Some((p_raw, p_arrival)) = self.pending {
            let d = raw.wrapping_sub(p_raw) % WRAP;
            if d > 0 && d as f64 * 1e-6 <= (arrival_s - p_arrival).max(0.0) + JUMP_TOLERANCE_S {
                self.restarts += 1;
                return Ok(self.begin(raw, arrival_s));
            }
        }
        self.pending = Some((raw, arrival_s));
        Err(if count > last_count {
            format!(
                "t_us jumped ahead by {:.3} s while {host_dt:.3} s passed",
                (count - last_count) as f64 * 1e-6
            )
        } else if count == last_count {
            format!("t_us {t_us} repeats the previous line's")
        } else {
            format!("t_us {t_us} went backwards")
        })
    }
}

/// Counters of the stream since the last [`Sensor::start`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SerialLinesStats {
    /// Complete lines received (data, comments, blank and dropped).
    pub lines: u64,
    /// Samples buffered.
    pub samples: u64,
    /// Lines dropped as malformed or inconsistent.
    pub dropped: u64,
    /// Comment lines.
    pub comments: u64,
    /// Times the microcontroller's counter restarted.
    pub restarts: u64,
    /// Why the newest dropped line was dropped.
    pub last_error: Option<String>,
    /// The newest comment line.
    pub last_comment: Option<String>,
}

/// What [`SerialLines::identify`] heard.
#[derive(Debug, Clone, PartialEq)]
pub struct SerialLinesIdentity {
    /// The first complete line (at most 120 characters).
    pub first_line: Option<String>,
    /// The first comment line (a firmware banner), without `#`.
    pub banner: Option<String>,
    /// Data lines heard.
    pub data_lines: usize,
    /// Lines that were not valid data, comments or blank.
    pub garbage_lines: usize,
    /// Data lines per second, from the device's `t_us` (0 with fewer
    /// than two lines).
    pub lines_per_s: f64,
    /// Values on the first data line.
    pub values_per_line: usize,
}

type State = Shared<SerialLinesStats>;

/// A `&'static str` for a configured column name; each distinct name is
/// allocated once per process (the `Sensor` trait hands out `'static`
/// names).
fn intern(name: &str) -> &'static str {
    static NAMES: OnceLock<Mutex<HashSet<&'static str>>> = OnceLock::new();
    let mut names = NAMES
        .get_or_init(|| Mutex::new(HashSet::new()))
        .lock()
        .unwrap_or_else(|p| p.into_inner());
    if let Some(n) = names.get(name) {
        return n;
    }
    let leaked: &'static str = Box::leak(name.to_string().into_boxed_str());
    names.insert(leaked);
    leaked
}

/// A serial-line sensor (see the module docs for the protocol).
pub struct SerialLines {
    name: String,
    kind: SensorKind,
    columns: Vec<&'static str>,
    scale: Vec<f64>,
    timeout_s: f64,
    clock: HostClock,
    port: Option<TTYPort>,
    state: Arc<Mutex<State>>,
    reader: Option<Worker<TTYPort>>,
}

impl SerialLines {
    /// Opens the port of `cfg`; samples are stamped on the Unix-epoch clock.
    pub fn open(cfg: &SerialLinesConfig) -> Result<Self, DeviceError> {
        Self::open_with_clock(cfg, unix_clock())
    }

    /// [`SerialLines::open`] with an injected host clock.
    pub fn open_with_clock(cfg: &SerialLinesConfig, clock: HostClock) -> Result<Self, DeviceError> {
        let name = format!("serial-lines sensor on {}", cfg.port);
        let bad = |detail: String| DeviceError::Other {
            device: name.clone(),
            detail,
        };
        if cfg.driver != DRIVER {
            return Err(bad(format!(
                "driver = \"{}\" is not \"{DRIVER}\"",
                cfg.driver
            )));
        }
        if cfg.kind == SensorKind::Em {
            return Err(bad(
                "kind = \"em\" is not a serial-lines sensor: use inductive or hall (the Aurora has driver = \"ndi-aurora\")"
                    .to_string(),
            ));
        }
        let columns: Vec<&'static str> = match (&cfg.columns, cfg.kind) {
            (Some(cols), _) => {
                let mut seen = HashSet::new();
                for c in cols {
                    let ok = !c.is_empty()
                        && c != "time_s"
                        && c.chars()
                            .all(|ch| ch.is_ascii_alphanumeric() || ch == '_' || ch == '.');
                    if !ok || !seen.insert(c.as_str()) {
                        return Err(bad(format!(
                            "column name '{c}' is empty, repeated, 'time_s' or has characters other than letters, digits, '_' and '.'"
                        )));
                    }
                }
                if cols.is_empty() {
                    return Err(bad("columns = [] names no value".to_string()));
                }
                cols.iter().map(|c| intern(c)).collect()
            }
            (None, SensorKind::Inductive) => vec!["value"],
            (None, _) => vec!["bx_mT", "by_mT", "bz_mT"],
        };
        let scale = match &cfg.scale {
            Scale::All(s) => vec![*s; columns.len()],
            Scale::PerColumn(v) if v.len() == columns.len() => v.clone(),
            Scale::PerColumn(v) => {
                return Err(bad(format!(
                    "scale lists {} factors for {} columns",
                    v.len(),
                    columns.len()
                )))
            }
        };
        if scale.iter().any(|s| !s.is_finite()) {
            return Err(bad("scale factors must be finite numbers".to_string()));
        }
        if !(cfg.timeout_s.is_finite() && cfg.timeout_s > 0.0 && cfg.timeout_s <= 60.0) {
            return Err(bad(format!(
                "timeout_s = {} is outside (0, 60] s",
                cfg.timeout_s
            )));
        }
        let port = serialport::new(&cfg.port, cfg.baud)
            .timeout(Duration::from_millis(20))
            .open_native()
            .map_err(|e| {
                bad(format!(
                    "cannot open {} at {} baud: {e} (check the port name, that the device is plugged in and that you may access it)",
                    cfg.port, cfg.baud
                ))
            })?;
        Ok(Self {
            name,
            kind: cfg.kind,
            columns,
            scale,
            timeout_s: cfg.timeout_s,
            clock,
            port: Some(port),
            state: Arc::new(Mutex::new(State::default())),
            reader: None,
        })
    }

    /// Counters of the current (or last) stream.
    pub fn stats(&self) -> SerialLinesStats {
        lock(&self.state).stats.clone()
    }

    /// Whether the reader thread is running.
    pub fn is_running(&self) -> bool {
        self.reader.is_some()
    }

    fn port_gone(&self) -> DeviceError {
        DeviceError::Other {
            device: self.name.clone(),
            detail: "the port was lost with a failed reader thread: open the sensor again"
                .to_string(),
        }
    }

    fn disconnected(&self, e: &std::io::Error) -> DeviceError {
        disconnected(&self.name, e)
    }

    /// Listens for [`IDENTIFY_LISTEN_S`] (for `ctcr devices check`): the
    /// line rate, the first line and the values per line. The stream must
    /// be stopped.
    pub fn identify(&mut self) -> Result<SerialLinesIdentity, DeviceError> {
        if self.reader.is_some() {
            return Err(DeviceError::Other {
                device: self.name.clone(),
                detail: "identify() while streaming: stop() first".to_string(),
            });
        }
        let name = self.name.clone();
        let port = self.port.as_mut().ok_or_else(|| DeviceError::Other {
            device: name.clone(),
            detail: "the port is closed: open the sensor again".to_string(),
        })?;
        let at_boundary = discard_pending(port).map_err(|e| disconnected(&name, &e))?;
        let mut splitter = Splitter {
            skipping: !at_boundary,
            ..Splitter::default()
        };
        let mut id = SerialLinesIdentity {
            first_line: None,
            banner: None,
            data_lines: 0,
            garbage_lines: 0,
            lines_per_s: 0.0,
            values_per_line: 0,
        };
        let mut first_t: Option<u64> = None;
        let mut span_us: u64 = 0;
        let mut prev_t: Option<u64> = None;
        let start = Instant::now();
        let listen = Duration::from_secs_f64(IDENTIFY_LISTEN_S);
        let mut buf = [0u8; 1024];
        let mut lines = Vec::new();
        while start.elapsed() < listen {
            match port.read(&mut buf) {
                Ok(0) => {
                    return Err(DeviceError::Disconnected {
                        device: name,
                        detail: "end of file on the port".to_string(),
                    })
                }
                Ok(n) => splitter.push(&buf[..n], &mut lines),
                Err(e) if is_timeout(&e) => {}
                Err(e) => return Err(disconnected(&name, &e)),
            }
            for item in lines.drain(..) {
                let Ok(bytes) = item else {
                    id.garbage_lines += 1;
                    continue;
                };
                let text = String::from_utf8_lossy(&bytes).into_owned();
                if id.first_line.is_none() {
                    id.first_line = Some(text.trim_end_matches('\r').chars().take(120).collect());
                }
                match parse_line(&text) {
                    Ok(Line::Blank) => {}
                    Ok(Line::Comment(c)) => {
                        if id.banner.is_none() {
                            id.banner = Some(c.to_string());
                        }
                    }
                    Ok(Line::Data { t_us, values }) => {
                        if id.data_lines == 0 {
                            id.values_per_line = values.len();
                            first_t = Some(t_us);
                        }
                        if let Some(p) = prev_t {
                            span_us += t_us.wrapping_sub(p) % WRAP;
                        }
                        prev_t = Some(t_us);
                        id.data_lines += 1;
                    }
                    Err(_) => id.garbage_lines += 1,
                }
            }
        }
        if first_t.is_some() && id.data_lines >= 2 && span_us > 0 {
            id.lines_per_s = (id.data_lines - 1) as f64 / (span_us as f64 * 1e-6);
        }
        if id.data_lines == 0 {
            return Err(if id.garbage_lines > 0 {
                DeviceError::Protocol {
                    device: name,
                    command: "identify".to_string(),
                    detail: format!(
                        "{} garbage line(s) and no data line in {IDENTIFY_LISTEN_S} s",
                        id.garbage_lines
                    ),
                }
            } else {
                DeviceError::Timeout {
                    device: name,
                    what: match &id.banner {
                        Some(b) => format!("data line (the device said '# {b}')"),
                        None => "data line".to_string(),
                    },
                    waited_s: IDENTIFY_LISTEN_S,
                }
            });
        }
        Ok(id)
    }
}

fn is_timeout(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        std::io::ErrorKind::TimedOut
            | std::io::ErrorKind::WouldBlock
            | std::io::ErrorKind::Interrupted
    )
}

fn disconnected(name: &str, e: &std::io::Error) -> DeviceError {
    DeviceError::Disconnected {
        device: name.to_string(),
        detail: if e.kind() == std::io::ErrorKind::BrokenPipe {
            "the port hung up (device unplugged or reset)".to_string()
        } else {
            format!("read failed: {e}")
        },
    }
}

/// How long [`discard_pending`] keeps reading: lines the device sent while
/// nobody read sit in the kernel's tty buffers (the line discipline's and
/// the driver's flip buffers, up to tens of kB, seconds of data) and reach
/// the line discipline in bursts; read for long enough that they are gone.
const SETTLE: Duration = Duration::from_millis(60);

/// Reads and drops whatever is waiting on the port, and keeps doing so for
/// [`SETTLE`]; true when that ended at a line boundary (or nothing was
/// waiting), so the next byte starts a line. Stale lines left in the
/// buffers would otherwise arrive at once with old counters and put
/// samples taken before the stream started into it.
fn discard_pending(port: &mut TTYPort) -> std::io::Result<bool> {
    let mut at_boundary = true;
    let mut buf = [0u8; 4096];
    let settle_until = Instant::now() + SETTLE;
    // Bounded: a device streaming faster than this loop drains is cut off
    // after 1 MiB, mid-line at worst (then the fragment is skipped).
    for _ in 0..256 {
        let waiting = port.bytes_to_read().map_err(std::io::Error::from)? as usize;
        if waiting == 0 {
            if Instant::now() >= settle_until {
                break;
            }
            std::thread::sleep(Duration::from_millis(2));
            continue;
        }
        let n = waiting.min(buf.len());
        match port.read(&mut buf[..n]) {
            Ok(0) => {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::UnexpectedEof,
                    "end of file",
                ))
            }
            Ok(n) => at_boundary = buf[n - 1] == b'\n',
            Err(e) if is_timeout(&e) => break,
            Err(e) => return Err(e),
        }
    }
    Ok(at_boundary)
}

impl Sensor for SerialLines {
    fn kind(&self) -> SensorKind {
        self.kind
    }

    fn columns(&self) -> Vec<&'static str> {
        self.columns.clone()
    }

    /// Discards what the device sent before, clears samples and stats of a
    /// previous stream and starts the reader thread. Starting a running
    /// stream does nothing.
    fn start(&mut self) -> Result<(), DeviceError> {
        if self.reader.is_some() {
            return Ok(());
        }
        let mut port = self.port.take().ok_or_else(|| self.port_gone())?;
        let at_boundary = match discard_pending(&mut port) {
            Ok(b) => b,
            Err(e) => {
                let err = self.disconnected(&e);
                self.port = Some(port);
                return Err(err);
            }
        };
        *lock(&self.state) = State::default();
        let mut ctx = ReaderContext {
            name: self.name.clone(),
            columns: self.columns.len(),
            scale: self.scale.clone(),
            timeout: Duration::from_secs_f64(self.timeout_s),
            clock: self.clock.clone(),
            state: self.state.clone(),
            stop: Arc::default(),
            at_boundary,
        };
        let reader = Worker::start(&self.name, "ctcr-serial-lines", "reader", move |stop| {
            ctx.stop = stop;
            read_loop(port, ctx)
        })?;
        self.reader = Some(reader);
        Ok(())
    }

    /// Samples since the last call. Once the stream has failed, the
    /// samples read before the failure come first; after them every call
    /// returns the error until the stream is restarted.
    fn drain(&mut self) -> Result<Vec<SensorSample>, DeviceError> {
        lock(&self.state).drain()
    }

    /// Stops and joins the reader thread; samples not yet drained stay
    /// available to [`Sensor::drain`].
    fn stop(&mut self) -> Result<(), DeviceError> {
        if crate::stream::stop_into(&mut self.reader, &mut self.port) {
            Ok(())
        } else {
            Err(self.port_gone())
        }
    }
}

impl Drop for SerialLines {
    fn drop(&mut self) {
        let _ = self.stop();
    }
}

struct ReaderContext {
    name: String,
    columns: usize,
    scale: Vec<f64>,
    timeout: Duration,
    clock: HostClock,
    state: Arc<Mutex<State>>,
    stop: Arc<AtomicBool>,
    at_boundary: bool,
}

fn read_loop(mut port: TTYPort, ctx: ReaderContext) -> TTYPort {
    let started = Instant::now();
    let mut splitter = Splitter {
        skipping: !ctx.at_boundary,
        ..Splitter::default()
    };
    let mut timebase = Timebase::new();
    let mut window = QualityWindow::new(started);
    let mut last_data = started;
    let mut garbage_since_data: u64 = 0;
    let mut buf = [0u8; 2048];
    let mut lines = Vec::new();
    let fail = |state: &mut State, e: DeviceError| {
        state.error = Some(e);
    };
    while !ctx.stop.load(Ordering::SeqCst) {
        let read = port.read(&mut buf);
        let now = Instant::now();
        match read {
            Ok(0) => {
                fail(
                    &mut lock(&ctx.state),
                    DeviceError::Disconnected {
                        device: ctx.name.clone(),
                        detail: "end of file on the port".to_string(),
                    },
                );
                break;
            }
            Ok(n) => {
                let arrival_s = (ctx.clock)();
                splitter.push(&buf[..n], &mut lines);
                let mut state = lock(&ctx.state);
                for item in lines.drain(..) {
                    state.stats.lines += 1;
                    let outcome = item.and_then(|bytes| {
                        let text = std::str::from_utf8(&bytes).map_err(|_| LineError::NotText)?;
                        match parse_line(text)? {
                            Line::Blank => Ok(None),
                            Line::Comment(c) => {
                                state.stats.comments += 1;
                                state.stats.last_comment = Some(c.chars().take(120).collect());
                                Ok(None)
                            }
                            Line::Data { t_us, values } => {
                                if values.len() < ctx.columns {
                                    return Err(LineError::TooFewValues {
                                        found: values.len(),
                                        needed: ctx.columns,
                                    });
                                }
                                let time_s = timebase
                                    .stamp(t_us, arrival_s)
                                    .map_err(LineError::BadClock)?;
                                let values =
                                    values.iter().zip(&ctx.scale).map(|(v, s)| v * s).collect();
                                Ok(Some(SensorSample { time_s, values }))
                            }
                        }
                    });
                    match outcome {
                        Ok(None) => {}
                        Ok(Some(sample)) => {
                            if state.samples.len() >= MAX_BUFFERED_SAMPLES {
                                state.error = Some(DeviceError::Other {
                                    device: ctx.name.clone(),
                                    detail: format!(
                                        "{MAX_BUFFERED_SAMPLES} samples were not drained: call drain() more often"
                                    ),
                                });
                                return port;
                            }
                            state.samples.push(sample);
                            state.stats.samples += 1;
                            last_data = now;
                            garbage_since_data = 0;
                            window.push(now, true);
                        }
                        Err(e) => {
                            state.stats.dropped += 1;
                            state.stats.last_error = Some(e.to_string());
                            garbage_since_data += 1;
                            window.push(now, false);
                        }
                    }
                }
                state.stats.restarts = timebase.restarts;
                if let Some((bad, total)) = window.mostly_bad(now) {
                    let last = state.stats.last_error.clone().unwrap_or_default();
                    fail(
                        &mut state,
                        DeviceError::Protocol {
                            device: ctx.name.clone(),
                            command: "stream".to_string(),
                            detail: format!(
                                "{bad} of the last {total} lines within 1 s were dropped (last: {last})"
                            ),
                        },
                    );
                    break;
                }
            }
            Err(e) if is_timeout(&e) => {}
            Err(e) => {
                fail(&mut lock(&ctx.state), disconnected(&ctx.name, &e));
                break;
            }
        }
        let silent = now.duration_since(last_data);
        if silent > ctx.timeout {
            let mut state = lock(&ctx.state);
            let waited_s = silent.as_secs_f64();
            let err = if garbage_since_data > 0 {
                DeviceError::Protocol {
                    device: ctx.name.clone(),
                    command: "stream".to_string(),
                    detail: format!(
                        "no valid data line for {waited_s:.3} s, only {garbage_since_data} dropped line(s) (last: {})",
                        state.stats.last_error.clone().unwrap_or_default()
                    ),
                }
            } else {
                DeviceError::Timeout {
                    device: ctx.name.clone(),
                    what: match &state.stats.last_comment {
                        Some(c) => format!("data line (the device last said '# {c}')"),
                        None => "data line".to_string(),
                    },
                    waited_s,
                }
            };
            fail(&mut state, err);
            break;
        }
    }
    port
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_data_comments_blank_and_crlf() {
        assert_eq!(
            parse_line("123,1.5,-2,3e-1\r"),
            Ok(Line::Data {
                t_us: 123,
                values: vec![1.5, -2.0, 0.3]
            })
        );
        assert_eq!(parse_line("  # hello  "), Ok(Line::Comment("hello")));
        assert_eq!(parse_line(" \t\r"), Ok(Line::Blank));
        assert_eq!(
            parse_line(" 7 , 8 "),
            Ok(Line::Data {
                t_us: 7,
                values: vec![8.0]
            })
        );
    }

    #[test]
    fn rejects_signed_fractional_or_missing_time_and_bad_values() {
        assert!(matches!(parse_line("-5,1"), Err(LineError::BadTime(_))));
        assert!(matches!(parse_line("5.0,1"), Err(LineError::BadTime(_))));
        assert!(matches!(parse_line(",1"), Err(LineError::BadTime(_))));
        assert!(matches!(
            parse_line("99999999999999999999999,1"),
            Err(LineError::BadTime(_))
        ));
        assert!(matches!(
            parse_line("5,abc"),
            Err(LineError::BadValue { index: 1, .. })
        ));
        assert!(matches!(
            parse_line("5,1,NaN"),
            Err(LineError::BadValue { index: 2, .. })
        ));
        assert!(matches!(
            parse_line("5,1,,2"),
            Err(LineError::BadValue { .. })
        ));
        assert_eq!(parse_line("5,\u{e9}"), Err(LineError::NotText));
    }

    #[test]
    fn splitter_caps_line_length_and_resynchronises_at_the_next_newline() {
        let mut s = Splitter::default();
        let mut out = Vec::new();
        let long = vec![b'1'; MAX_LINE_BYTES + 10];
        s.push(&long, &mut out);
        s.push(b"\n1,2\n", &mut out);
        assert_eq!(out, vec![Err(LineError::TooLong), Ok(b"1,2".to_vec())]);
        // A fragment mode skips to the first newline.
        let mut s = Splitter {
            skipping: true,
            ..Splitter::default()
        };
        let mut out = Vec::new();
        s.push(b"567,3\n8,9\n", &mut out);
        assert_eq!(out, vec![Ok(b"8,9".to_vec())]);
    }

    #[test]
    fn timebase_unwraps_u32_and_drops_an_outlier_but_follows_a_restart() {
        let mut tb = Timebase::new();
        let base = WRAP - 2_000;
        let t0 = tb.stamp(base, 100.0).unwrap();
        assert_eq!(t0, 100.0);
        // Across the wrap: 4 ms later on the device.
        let t1 = tb.stamp((base + 4_000) % WRAP, 100.004).unwrap();
        assert!((t1 - 100.004).abs() < 1e-9, "{t1}");
        // A corrupted counter (backwards) is dropped...
        assert!(tb.stamp(10, 100.008).is_err());
        // ...and the stream carries on from the last good line.
        let t2 = tb.stamp((base + 12_000) % WRAP, 100.012).unwrap();
        assert!((t2 - 100.012).abs() < 1e-6, "{t2}");
        // A far forward jump is dropped too.
        assert!(tb
            .stamp((base + 12_000 + 50_000_000) % WRAP, 100.016)
            .is_err());
        // A restart: two consecutive lines from a new, small counter.
        assert!(tb.stamp(100, 100.020).is_err());
        let t3 = tb.stamp(4_100, 100.024).unwrap();
        assert_eq!(t3, 100.024);
        assert_eq!(tb.restarts, 1);
    }
}
