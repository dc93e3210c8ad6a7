//! NDI Aurora electromagnetic tracker over its serial port (NDI Combined API).
//!
//! Start-up, as the NDI Combined API prescribes: a serial break at 9600 8N1
//! (answered `RESETBE6F`; a pseudo-terminal passes no break, so without a
//! reply within 0.5 s the driver goes on), `INIT:`, `COMM:` to the configured
//! baud rate, then the port handles: free those `PHSR:01` lists (`PHF`),
//! initialise those `PHSR:02` lists (`PINIT`, repeated because initialising
//! a port can reveal new handles), enable those `PHSR:03` lists for dynamic
//! tracking (`PENA:hhD`), and read each enabled handle's tool information
//! (`PHINF:hh0001`) to find the tool and reference by serial number.
//!
//! Streaming: `TSTART:`, then a background thread polls `BX:0801` (binary
//! transforms, tools out of volume included and flagged) every
//! `poll_period_s`. Every reply's CRCs are checked; a corrupt reply is
//! dropped and counted, and the reader resynchronises on the next reply's
//! start bytes. A frame number seen before is dropped. A tool (or reference)
//! that is missing, disabled or out of volume is a gap, never a sample.
//! `TSTOP:` ends it.
//!
//! Each sample is the tool's origin in the reference tool's frame (the
//! inverse of the reference pose applied to the tool position), mapped into
//! the robot base frame by `reference_to_base`, as `x_mm, y_mm, z_mm`; it is
//! stamped on the host clock by a running fit of arrival time against the
//! frame number counted at the nominal 40 Hz.

pub mod protocol;

mod link;

use crate::aurora::link::{BxRead, Link};
use crate::aurora::protocol::{BxReply, BxTransform, HandleStatus, PhinfBasic};
use ctcr_devices::{ClockSync, CounterUnwrap, DeviceError, Sensor, SensorSample};
use ctcr_sensors::SensorKind;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The `driver` value of an Aurora `[sensor]` table.
pub const DRIVER_NAME: &str = "ndi-aurora";

/// The command polled while streaming: binary transforms and status
/// (0x0001), tools out of volume reported too (0x0800).
pub const BX_COMMAND: &str = "BX:0801";

/// How long the serial break is held.
const BREAK_HOLD: Duration = Duration::from_millis(250);
/// How long to wait for `RESETBE6F` after the break.
const RESET_WAIT: Duration = Duration::from_millis(500);
/// Pause after `COMM`'s `OKAY` before the host changes its baud rate: the
/// tracker switches only after sending the reply.
const COMM_SWITCH_DELAY: Duration = Duration::from_millis(200);
/// Rounds of `PHSR:02` / `PINIT` before giving up on handles that keep
/// appearing.
const MAX_PINIT_ROUNDS: usize = 8;
/// How long `identify` tracks to measure the frame rate.
const RATE_MEASUREMENT: Duration = Duration::from_millis(600);

pub use ctcr_devices::{unix_clock, HostClock};

/// Which port handle a tool is.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(untagged)]
pub enum ToolSelector {
    /// The n-th enabled port handle (1-based) in the order `PHSR:04` lists
    /// them after start-up (TOML integer).
    Index(u32),
    /// The tool's serial number as `PHINF` reports it (TOML string;
    /// matched ignoring case and surrounding spaces).
    SerialNumber(String),
}

impl<'de> Deserialize<'de> for ToolSelector {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = ToolSelector;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a port-handle index (integer from 1) or a tool serial number (string)")
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<ToolSelector, E> {
                u32::try_from(v)
                    .ok()
                    .filter(|&i| i >= 1)
                    .map(ToolSelector::Index)
                    .ok_or_else(|| {
                        E::custom(format!(
                            "port-handle index {v} must be from 1 to {}",
                            u32::MAX
                        ))
                    })
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<ToolSelector, E> {
                match u64::try_from(v) {
                    Ok(u) => self.visit_u64(u),
                    Err(_) => Err(E::custom(format!("port-handle index {v} must be from 1"))),
                }
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<ToolSelector, E> {
                if v.trim().is_empty() {
                    return Err(E::custom("tool serial number is empty"));
                }
                Ok(ToolSelector::SerialNumber(v.trim().to_string()))
            }
        }
        d.deserialize_any(V)
    }
}

impl std::fmt::Display for ToolSelector {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            ToolSelector::Index(i) => write!(f, "port handle #{i}"),
            ToolSelector::SerialNumber(s) => write!(f, "serial number '{s}'"),
        }
    }
}

/// The reference tool's pose in the robot base frame: a base-frame point is
/// `rotation · p_reference + translation_mm`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceToBase {
    /// Rotation matrix, rows `[[r11,r12,r13],[r21,r22,r23],[r31,r32,r33]]`
    /// (`rotation`); identity by default.
    #[serde(default = "identity3")]
    pub rotation: [[f64; 3]; 3],
    /// Translation (mm) (`translation_mm`); zero by default.
    #[serde(default)]
    pub translation_mm: [f64; 3],
}

fn identity3() -> [[f64; 3]; 3] {
    [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
}

impl Default for ReferenceToBase {
    fn default() -> Self {
        Self {
            rotation: identity3(),
            translation_mm: [0.0; 3],
        }
    }
}

impl ReferenceToBase {
    /// Maps a point in the reference frame (mm) into the base frame (mm).
    pub fn apply(&self, p_mm: [f64; 3]) -> [f64; 3] {
        let r = &self.rotation;
        let t = &self.translation_mm;
        [
            r[0][0] * p_mm[0] + r[0][1] * p_mm[1] + r[0][2] * p_mm[2] + t[0],
            r[1][0] * p_mm[0] + r[1][1] * p_mm[1] + r[1][2] * p_mm[2] + t[1],
            r[2][0] * p_mm[0] + r[2][1] * p_mm[1] + r[2][2] * p_mm[2] + t[2],
        ]
    }

    /// Why this is not a proper rotation plus finite translation, if it is not.
    pub fn problem(&self) -> Option<String> {
        let r = &self.rotation;
        if r.iter()
            .flatten()
            .chain(&self.translation_mm)
            .any(|v| !v.is_finite())
        {
            return Some("reference_to_base has a non-finite entry".into());
        }
        // Rows must be orthonormal (to 1e-3, so 4-digit decimals pass).
        for i in 0..3 {
            for j in 0..3 {
                let dot: f64 = (0..3).map(|k| r[i][k] * r[j][k]).sum();
                let want = if i == j { 1.0 } else { 0.0 };
                if (dot - want).abs() > 1e-3 {
                    return Some(format!(
                        "reference_to_base.rotation is not a rotation: rows {} and {} have dot product {dot:.5} (want {want})",
                        i + 1,
                        j + 1
                    ));
                }
            }
        }
        let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
            - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
            + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
        if det < 0.0 {
            return Some("reference_to_base.rotation is a reflection (determinant -1): swap the sign of one row".into());
        }
        None
    }
}

/// The rotation matrix (tool to field generator) of a quaternion
/// (q0, qx, qy, qz), normalised; `None` when it is zero or not finite.
pub fn quat_to_matrix(q: [f64; 4]) -> Option<[[f64; 3]; 3]> {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if !n.is_finite() || n < 1e-6 {
        return None;
    }
    let [w, x, y, z] = q.map(|v| v / n);
    Some([
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ])
}

/// A field-generator point (mm) in the frame of a reference tool whose pose
/// in the field generator's frame is `reference`: `Rᵀ (p − t)`.
pub fn in_reference_frame(p_mm: [f64; 3], reference: &BxTransform) -> Option<[f64; 3]> {
    let r = quat_to_matrix(reference.quat)?;
    let d = [
        p_mm[0] - reference.translation_mm[0],
        p_mm[1] - reference.translation_mm[1],
        p_mm[2] - reference.translation_mm[2],
    ];
    Some([
        r[0][0] * d[0] + r[1][0] * d[1] + r[2][0] * d[2],
        r[0][1] * d[0] + r[1][1] * d[1] + r[2][1] * d[2],
        r[0][2] * d[0] + r[1][2] * d[1] + r[2][2] * d[2],
    ])
}

fn default_driver() -> String {
    DRIVER_NAME.into()
}
fn default_baud() -> u32 {
    115_200
}
fn default_timeout_s() -> f64 {
    1.0
}
fn default_poll_period_s() -> f64 {
    0.02
}
fn default_command_timeout_s() -> f64 {
    5.0
}

/// The `[sensor]` table of `bench.toml` for an NDI Aurora.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AuroraConfig {
    /// `driver`: must be `"ndi-aurora"`.
    #[serde(default = "default_driver")]
    pub driver: String,
    /// `port`: the serial device, e.g. `"/dev/ttyUSB0"`.
    pub port: String,
    /// `baud`: rate after `COMM` (9600, 14400, 19200, 38400, 57600, 115200,
    /// 921600 or 1228739); default 115200. The start-up is always at 9600.
    #[serde(default = "default_baud")]
    pub baud: u32,
    /// `tool`: the tracked tip coil (index or serial number).
    pub tool: ToolSelector,
    /// `reference`: optional reference tool; without it positions are in the
    /// field generator's frame (then mapped by `reference_to_base`).
    #[serde(default)]
    pub reference: Option<ToolSelector>,
    /// `reference_to_base`: the reference frame's pose in the robot base frame.
    #[serde(default)]
    pub reference_to_base: ReferenceToBase,
    /// `timeout_s`: no valid sample for this long is a [`DeviceError::Timeout`]
    /// (s); default 1.0.
    #[serde(default = "default_timeout_s")]
    pub timeout_s: f64,
    /// `poll_period_s`: `BX` polling period (s); default 0.02.
    #[serde(default = "default_poll_period_s")]
    pub poll_period_s: f64,
    /// `command_timeout_s`: reply timeout of setup commands (s); default 5.0
    /// (`INIT` and `PINIT` take a while on the real tracker).
    #[serde(default = "default_command_timeout_s")]
    pub command_timeout_s: f64,
}

impl AuroraConfig {
    /// A configuration with the defaults for `port` and `tool`.
    pub fn new(port: impl Into<String>, tool: ToolSelector) -> Self {
        Self {
            driver: default_driver(),
            port: port.into(),
            baud: default_baud(),
            tool,
            reference: None,
            reference_to_base: ReferenceToBase::default(),
            timeout_s: default_timeout_s(),
            poll_period_s: default_poll_period_s(),
            command_timeout_s: default_command_timeout_s(),
        }
    }

    /// Why this configuration cannot be used, if it cannot.
    pub fn problem(&self) -> Option<String> {
        if self.driver != DRIVER_NAME {
            return Some(format!(
                "sensor driver is '{}', expected '{DRIVER_NAME}'",
                self.driver
            ));
        }
        if self.port.trim().is_empty() {
            return Some(
                "sensor port is empty: set port = \"/dev/ttyUSB0\" (or the tracker's port)".into(),
            );
        }
        if comm_code(self.baud).is_none() {
            return Some(format!(
                "baud {} is not an Aurora rate: use 9600, 14400, 19200, 38400, 57600, 115200, 921600 or 1228739",
                self.baud
            ));
        }
        for (what, sel) in [
            ("tool", Some(&self.tool)),
            ("reference", self.reference.as_ref()),
        ] {
            match sel {
                Some(ToolSelector::Index(0)) => {
                    return Some(format!("{what} index 0: port-handle indices start at 1"))
                }
                Some(ToolSelector::SerialNumber(s)) if s.trim().is_empty() => {
                    return Some(format!("{what} serial number is empty"))
                }
                _ => {}
            }
        }
        if self.reference.as_ref() == Some(&self.tool) {
            return Some(format!("tool and reference are both {}", self.tool));
        }
        if let Some(p) = self.reference_to_base.problem() {
            return Some(p);
        }
        let range = |name: &str, v: f64, lo: f64, hi: f64| {
            (!(v.is_finite() && v >= lo && v <= hi))
                .then(|| format!("{name} = {v} is outside [{lo}, {hi}] s"))
        };
        range("timeout_s", self.timeout_s, 0.05, 600.0)
            .or_else(|| range("poll_period_s", self.poll_period_s, 0.001, 1.0))
            .or_else(|| range("command_timeout_s", self.command_timeout_s, 0.05, 600.0))
            .or_else(|| {
                (self.poll_period_s >= self.timeout_s).then(|| {
                    format!(
                        "poll_period_s = {} must be shorter than timeout_s = {}",
                        self.poll_period_s, self.timeout_s
                    )
                })
            })
    }
}

/// The `COMM` baud-rate code of a rate.
fn comm_code(baud: u32) -> Option<u8> {
    Some(match baud {
        9600 => 0,
        14_400 => 1,
        19_200 => 2,
        38_400 => 3,
        57_600 => 4,
        115_200 => 5,
        921_600 => 6,
        1_228_739 => 7,
        _ => return None,
    })
}

/// What a port handle is used for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum HandleRole {
    /// The tracked tool (tip coil).
    Tool,
    /// The reference tool.
    Reference,
    /// Enabled but not used.
    Unused,
}

/// One enabled port handle and its tool.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PortHandleInfo {
    /// Port handle (e.g. 0x0A).
    pub handle: u8,
    /// Tool type (8 characters of `PHINF`).
    pub tool_type: String,
    /// Manufacturer ID.
    pub manufacturer: String,
    /// Tool revision.
    pub revision: String,
    /// Serial number.
    pub serial_number: String,
    /// Port status bits from `PHINF` (0x01 occupied, 0x10 initialised, 0x20 enabled).
    pub port_status: u8,
    /// What this driver uses it for.
    pub role: HandleRole,
}

/// What `ctcr devices check` shows about the tracker.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AuroraIdentity {
    /// Serial port.
    pub port: String,
    /// Baud rate after `COMM`.
    pub baud: u32,
    /// Whether the tracker answered the serial break with `RESETBE6F`.
    pub reset_reply: bool,
    /// `VER:4` reply (firmware description, lines joined by `\n`).
    pub version: String,
    /// `APIREV:` reply; `None` when the firmware does not know the command.
    pub api_revision: Option<String>,
    /// Enabled port handles, in `PHSR:04` order.
    pub handles: Vec<PortHandleInfo>,
    /// The tool's port handle.
    pub tool_handle: u8,
    /// The reference's port handle, if one is configured.
    pub reference_handle: Option<u8>,
    /// Measured frame rate (Hz); `None` if too few frames were seen.
    pub frame_rate_hz: Option<f64>,
}

/// Counters of the stream, for diagnostics.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct AuroraStats {
    /// `BX` commands sent.
    pub polls: u64,
    /// Replies with good CRCs that parsed.
    pub replies: u64,
    /// Replies dropped because a CRC did not match.
    pub corrupt_replies: u64,
    /// Replies with good CRCs that were no valid `BX` body.
    pub malformed_replies: u64,
    /// Polls without a reply in time.
    pub reply_timeouts: u64,
    /// Bytes skipped while resynchronising on a reply's start.
    pub garbage_bytes: u64,
    /// Replies whose frame number had been seen already.
    pub duplicate_frames: u64,
    /// Samples delivered.
    pub samples: u64,
    /// Frames without a sample because the tool was missing (or not listed).
    pub gaps_missing: u64,
    /// Frames without a sample because the tool was out of volume.
    pub gaps_out_of_volume: u64,
    /// Frames without a sample because the tool's handle was disabled.
    pub gaps_disabled: u64,
    /// Frames without a sample because the reference was not usable.
    pub gaps_reference: u64,
    /// The latest reason a frame or reply gave no sample.
    pub last_problem: Option<String>,
}

#[derive(Default)]
struct Shared {
    samples: Vec<SensorSample>,
    stats: AuroraStats,
    error: Option<DeviceError>,
    started_s: f64,
    last_valid_s: Option<f64>,
    /// (arrival s, unwrapped frame) of the first and latest new frame.
    first_frame: Option<(f64, u64)>,
    last_frame: Option<(f64, u64)>,
}

fn lock(m: &Mutex<Shared>) -> MutexGuard<'_, Shared> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

struct Poller {
    stop: Arc<AtomicBool>,
    thread: JoinHandle<Link>,
}

/// An NDI Aurora tracking one tool, optionally relative to a reference tool.
pub struct Aurora {
    cfg: AuroraConfig,
    clock: HostClock,
    device: String,
    /// `None` while the poll thread owns the port.
    link: Option<Link>,
    poller: Option<Poller>,
    tracking: bool,
    shared: Arc<Mutex<Shared>>,
    identity: AuroraIdentity,
}

impl std::fmt::Debug for Aurora {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.debug_struct("Aurora")
            .field("device", &self.device)
            .field("tracking", &self.tracking)
            .field("identity", &self.identity)
            .finish_non_exhaustive()
    }
}

impl Aurora {
    /// Opens and sets up the tracker, stamping samples with Unix epoch time.
    pub fn open(cfg: AuroraConfig) -> Result<Aurora, DeviceError> {
        Self::open_with_clock(cfg, unix_clock())
    }

    /// Opens and sets up the tracker, stamping samples with `clock`.
    pub fn open_with_clock(cfg: AuroraConfig, clock: HostClock) -> Result<Aurora, DeviceError> {
        let device = format!("NDI Aurora on {}", cfg.port);
        if let Some(detail) = cfg.problem() {
            return Err(DeviceError::Other { device, detail });
        }
        let port = serialport::new(&cfg.port, 9600)
            .data_bits(serialport::DataBits::Eight)
            .parity(serialport::Parity::None)
            .stop_bits(serialport::StopBits::One)
            .flow_control(serialport::FlowControl::None)
            .timeout(Duration::from_millis(20))
            .open()
            .map_err(|e| DeviceError::Disconnected {
                device: device.clone(),
                detail: format!(
                    "cannot open the serial port: {e} (check the port name and that you may use it, e.g. membership of the dialout group)"
                ),
            })?;
        let mut link = Link::new(
            port,
            device.clone(),
            Duration::from_secs_f64(cfg.command_timeout_s),
        );
        let reset_reply = reset(&mut link);
        let reset_reply = init(&mut link)? || reset_reply;
        switch_baud(&mut link, cfg.baud)?;
        let version = link.command("VER:4")?;
        let api_revision = match link.command("APIREV:") {
            Ok(r) => Some(r),
            // Older firmware does not know APIREV.
            Err(DeviceError::Refused { .. }) => None,
            Err(e) => return Err(e),
        };
        let enabled = setup_handles(&mut link)?;
        let mut handles = Vec::with_capacity(enabled.len());
        for h in &enabled {
            let cmd = format!("PHINF:{h:02X}0001");
            let reply = link.command(&cmd)?;
            let info =
                protocol::parse_phinf_basic(&reply).map_err(|detail| DeviceError::Protocol {
                    device: device.clone(),
                    command: cmd.clone(),
                    detail,
                })?;
            handles.push(handle_info(*h, info));
        }
        let tool_handle = select(&device, "tool", &cfg.tool, &handles)?;
        let reference_handle = match &cfg.reference {
            Some(sel) => {
                let h = select(&device, "reference", sel, &handles)?;
                if h == tool_handle {
                    return Err(DeviceError::Other {
                        device,
                        detail: format!(
                            "tool ({}) and reference ({sel}) are the same port handle 0x{h:02X}",
                            cfg.tool
                        ),
                    });
                }
                Some(h)
            }
            None => None,
        };
        for info in handles.iter_mut() {
            info.role = if info.handle == tool_handle {
                HandleRole::Tool
            } else if Some(info.handle) == reference_handle {
                HandleRole::Reference
            } else {
                HandleRole::Unused
            };
        }
        let identity = AuroraIdentity {
            port: cfg.port.clone(),
            baud: cfg.baud,
            reset_reply,
            version,
            api_revision,
            handles,
            tool_handle,
            reference_handle,
            frame_rate_hz: None,
        };
        Ok(Aurora {
            cfg,
            clock,
            device,
            link: Some(link),
            poller: None,
            tracking: false,
            shared: Arc::new(Mutex::new(Shared::default())),
            identity,
        })
    }

    /// Version, handles and their tools, and the measured frame rate: while
    /// streaming from the stream's frames, otherwise by tracking for 0.6 s.
    pub fn identify(&mut self) -> Result<AuroraIdentity, DeviceError> {
        let mut id = self.identity.clone();
        id.frame_rate_hz = if self.poller.is_some() {
            let sh = lock(&self.shared);
            match (sh.first_frame, sh.last_frame) {
                (Some((t0, f0)), Some((t1, f1))) if t1 - t0 > 0.1 && f1 > f0 => {
                    Some((f1 - f0) as f64 / (t1 - t0))
                }
                _ => None,
            }
        } else {
            self.measure_frame_rate()?
        };
        Ok(id)
    }

    /// The stream's counters (corrupt replies, gaps, duplicates, ...).
    pub fn stats(&self) -> AuroraStats {
        lock(&self.shared).stats.clone()
    }

    /// The configuration the tracker was opened with.
    pub fn config(&self) -> &AuroraConfig {
        &self.cfg
    }

    fn link(&mut self) -> Result<&mut Link, DeviceError> {
        let device = self.device.clone();
        self.link.as_mut().ok_or(DeviceError::Other {
            device,
            detail: "the serial port was lost with a failed poll thread: open the tracker again"
                .into(),
        })
    }

    fn measure_frame_rate(&mut self) -> Result<Option<f64>, DeviceError> {
        let link = self.link()?;
        link.command_okay("TSTART:")?;
        let never = AtomicBool::new(false);
        let t0 = Instant::now();
        let mut points: Vec<(f64, f64)> = Vec::new();
        let mut failure = None;
        while t0.elapsed() < RATE_MEASUREMENT {
            if let Err(e) = link.send(BX_COMMAND) {
                failure = Some(e);
                break;
            }
            let deadline = Instant::now() + link.command_timeout;
            match link.read_bx(BX_COMMAND, deadline, &never) {
                BxRead::Reply(r) => {
                    if let Some(f) = r.handles.iter().find_map(|h| h.frame) {
                        points.push((t0.elapsed().as_secs_f64(), f64::from(f)));
                    }
                }
                BxRead::Failed(e) => {
                    failure = Some(e);
                    break;
                }
                _ => {}
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let stopped = link.command_okay("TSTOP:");
        if let Some(e) = failure {
            return Err(e);
        }
        stopped?;
        Ok(slope(&points))
    }
}

/// Least-squares slope of y against x; `None` without spread.
fn slope(points: &[(f64, f64)]) -> Option<f64> {
    let n = points.len() as f64;
    if points.len() < 2 {
        return None;
    }
    let mx = points.iter().map(|p| p.0).sum::<f64>() / n;
    let my = points.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let spread = points.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max)
        - points.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
    (sxx > 1e-6 && spread > 0.0).then(|| sxy / sxx)
}

fn handle_info(handle: u8, info: PhinfBasic) -> PortHandleInfo {
    PortHandleInfo {
        handle,
        tool_type: info.tool_type,
        manufacturer: info.manufacturer,
        revision: info.revision,
        serial_number: info.serial_number,
        port_status: info.port_status,
        role: HandleRole::Unused,
    }
}

fn select(
    device: &str,
    what: &str,
    sel: &ToolSelector,
    handles: &[PortHandleInfo],
) -> Result<u8, DeviceError> {
    let found = match sel {
        ToolSelector::Index(i) => usize::try_from(*i)
            .ok()
            .and_then(|i| i.checked_sub(1))
            .and_then(|i| handles.get(i)),
        ToolSelector::SerialNumber(s) => handles
            .iter()
            .find(|h| h.serial_number.trim().eq_ignore_ascii_case(s.trim())),
    };
    found.map(|h| h.handle).ok_or_else(|| {
        let listed: Vec<String> = handles
            .iter()
            .enumerate()
            .map(|(i, h)| format!("#{} = 0x{:02X} (serial {})", i + 1, h.handle, h.serial_number))
            .collect();
        DeviceError::Other {
            device: device.into(),
            detail: if handles.is_empty() {
                format!("no tool found for the {what} ({sel}): no port handle is enabled; plug the tools into the system control unit and retry")
            } else {
                format!(
                    "no {what} with {sel}: enabled handles are {}; fix `{what}` in bench.toml",
                    listed.join(", ")
                )
            },
        }
    })
}

/// Sends the serial break and waits briefly for `RESETBE6F`; a pty passes no
/// break, so silence is no error.
fn reset(link: &mut Link) -> bool {
    link.flush_input();
    // A port without break support still reaches INIT below.
    if link.port().set_break().is_ok() {
        std::thread::sleep(BREAK_HOLD);
        let _ = link.port().clear_break();
    }
    let deadline = Instant::now() + RESET_WAIT;
    while let Ok(line) = link.read_line("serial break", deadline) {
        if line == b"RESETBE6F" {
            return true;
        }
    }
    false
}

/// `INIT:`; a late `RESETBE6F` means the tracker was still resetting and may
/// have missed the command, so it is sent once more. Returns whether a reset
/// reply was seen.
fn init(link: &mut Link) -> Result<bool, DeviceError> {
    let mut reset_seen = false;
    let mut sends = 0;
    'send: loop {
        link.send("INIT:")?;
        sends += 1;
        let deadline = Instant::now() + link.command_timeout;
        loop {
            let line = link.read_line("INIT:", deadline)?;
            if line == b"RESETBE6F" {
                reset_seen = true;
                if sends < 2 {
                    continue 'send;
                }
                continue;
            }
            let reply = link.check_reply("INIT:", &line)?;
            if reply != "OKAY" {
                return Err(DeviceError::Protocol {
                    device: link.device.clone(),
                    command: "INIT:".into(),
                    detail: format!(
                        "expected OKAY, got {:?}",
                        protocol::printable(reply.as_bytes())
                    ),
                });
            }
            return Ok(reset_seen);
        }
    }
}

/// `COMM:` to `baud`, 8N1, no handshake; the host follows after the
/// tracker has answered and switched.
fn switch_baud(link: &mut Link, baud: u32) -> Result<(), DeviceError> {
    let code = comm_code(baud).unwrap_or(0);
    link.command_okay(&format!("COMM:{code}0000"))?;
    std::thread::sleep(COMM_SWITCH_DELAY);
    let device = link.device.clone();
    link.port()
        .set_baud_rate(baud)
        .map_err(|e| DeviceError::Other {
            device,
            detail: format!(
                "the host serial port cannot switch to {baud} baud: {e}; set a lower `baud`"
            ),
        })?;
    link.flush_input();
    Ok(())
}

fn phsr(link: &mut Link, option: u8) -> Result<Vec<u8>, DeviceError> {
    let cmd = format!("PHSR:{option:02}");
    let reply = link.command(&cmd)?;
    protocol::parse_phsr(&reply)
        .map(|v| v.into_iter().map(|e| e.handle).collect())
        .map_err(|detail| DeviceError::Protocol {
            device: link.device.clone(),
            command: cmd,
            detail,
        })
}

/// Frees, initialises and enables the port handles; returns the enabled
/// handles in `PHSR:04` order.
fn setup_handles(link: &mut Link) -> Result<Vec<u8>, DeviceError> {
    for h in phsr(link, 1)? {
        link.command_okay(&format!("PHF:{h:02X}"))?;
    }
    let mut rounds = 0;
    loop {
        let pending = phsr(link, 2)?;
        if pending.is_empty() {
            break;
        }
        rounds += 1;
        if rounds > MAX_PINIT_ROUNDS {
            return Err(DeviceError::Other {
                device: link.device.clone(),
                detail: format!(
                    "port handles still need initialising after {MAX_PINIT_ROUNDS} rounds of PINIT: {}; check the tools' connections",
                    pending.iter().map(|h| format!("0x{h:02X}")).collect::<Vec<_>>().join(", ")
                ),
            });
        }
        for h in pending {
            link.command_okay(&format!("PINIT:{h:02X}"))?;
        }
    }
    for h in phsr(link, 3)? {
        link.command_okay(&format!("PENA:{h:02X}D"))?;
    }
    phsr(link, 4)
}

/// What the poll thread needs besides the port.
struct PollContext {
    shared: Arc<Mutex<Shared>>,
    stop: Arc<AtomicBool>,
    clock: HostClock,
    tool: u8,
    reference: Option<u8>,
    to_base: ReferenceToBase,
    period: Duration,
    reply_timeout: Duration,
}

/// Why a frame gave no sample.
enum Gap {
    Missing(String),
    OutOfVolume(String),
    Disabled(String),
    Reference(String),
}

fn poll_loop(mut link: Link, ctx: PollContext) -> Link {
    let mut sync = ClockSync::new();
    let mut frames = CounterUnwrap::new(1 << 32);
    let mut last_frame: Option<u64> = None;
    while !ctx.stop.load(Ordering::Relaxed) {
        let t0 = Instant::now();
        lock(&ctx.shared).stats.polls += 1;
        let read = match link.send(BX_COMMAND) {
            Ok(()) => link.read_bx(BX_COMMAND, t0 + ctx.reply_timeout, &ctx.stop),
            Err(e) => BxRead::Failed(e),
        };
        let arrival_s = (ctx.clock)();
        let mut sh = lock(&ctx.shared);
        sh.stats.garbage_bytes = link.garbage_bytes;
        match read {
            BxRead::Reply(reply) => {
                sh.stats.replies += 1;
                let outcome = frame_outcome(&reply, &ctx);
                let frame = reply.handle(ctx.tool).and_then(|h| h.frame);
                match frame.map(|f| frames.unwrap(u64::from(f))) {
                    Some(f) if last_frame.is_some_and(|l| f <= l) => {
                        sh.stats.duplicate_frames += 1;
                    }
                    frame => {
                        if let Some(f) = frame {
                            last_frame = Some(f);
                            sh.first_frame.get_or_insert((arrival_s, f));
                            sh.last_frame = Some((arrival_s, f));
                        }
                        // Every new frame refines the clock fit, gap or not.
                        let time_s = frame
                            .map(|f| sync.map(f as f64 / protocol::NOMINAL_FRAME_HZ, arrival_s));
                        match (outcome, time_s) {
                            (Ok(p), Some(time_s)) => {
                                sh.stats.samples += 1;
                                sh.last_valid_s = Some(arrival_s);
                                sh.samples.push(SensorSample {
                                    time_s,
                                    values: p.to_vec(),
                                });
                            }
                            (Ok(_), None) => {
                                sh.stats.gaps_missing += 1;
                                sh.stats.last_problem = Some(format!(
                                    "tool handle 0x{:02X} has no frame number",
                                    ctx.tool
                                ));
                            }
                            (Err(gap), _) => {
                                let why = match gap {
                                    Gap::Missing(w) => {
                                        sh.stats.gaps_missing += 1;
                                        w
                                    }
                                    Gap::OutOfVolume(w) => {
                                        sh.stats.gaps_out_of_volume += 1;
                                        w
                                    }
                                    Gap::Disabled(w) => {
                                        sh.stats.gaps_disabled += 1;
                                        w
                                    }
                                    Gap::Reference(w) => {
                                        sh.stats.gaps_reference += 1;
                                        w
                                    }
                                };
                                sh.stats.last_problem = Some(why);
                            }
                        }
                    }
                }
            }
            BxRead::Corrupt(why) => {
                sh.stats.corrupt_replies += 1;
                sh.stats.last_problem =
                    Some(format!("dropped a corrupt reply to {BX_COMMAND}: {why}"));
            }
            BxRead::Malformed(why) => {
                sh.stats.malformed_replies += 1;
                sh.stats.last_problem =
                    Some(format!("dropped a malformed reply to {BX_COMMAND}: {why}"));
            }
            BxRead::NoReply => {
                sh.stats.reply_timeouts += 1;
                sh.stats.last_problem = Some(format!(
                    "no reply to {BX_COMMAND} within {:.3} s",
                    ctx.reply_timeout.as_secs_f64()
                ));
            }
            BxRead::Stopped => break,
            BxRead::Failed(e) => {
                sh.error = Some(e);
                break;
            }
        }
        drop(sh);
        // Sleep out the period in slices so a stop request is seen quickly.
        while !ctx.stop.load(Ordering::Relaxed) {
            let left = ctx.period.saturating_sub(t0.elapsed());
            if left.is_zero() {
                break;
            }
            std::thread::sleep(left.min(Duration::from_millis(10)));
        }
    }
    link
}

/// The base-frame tool position of one reply, or why there is none.
fn frame_outcome(reply: &BxReply, ctx: &PollContext) -> Result<[f64; 3], Gap> {
    let tool = usable(reply, ctx.tool, "tool")?;
    let p = match ctx.reference {
        None => tool.translation_mm,
        Some(r) => {
            let reference = usable(reply, r, "reference").map_err(|g| match g {
                Gap::Missing(w) | Gap::OutOfVolume(w) | Gap::Disabled(w) | Gap::Reference(w) => {
                    Gap::Reference(w)
                }
            })?;
            in_reference_frame(tool.translation_mm, &reference).ok_or_else(|| {
                Gap::Reference(format!(
                    "reference handle 0x{r:02X} reported an invalid quaternion {:?}",
                    reference.quat
                ))
            })?
        }
    };
    let base = ctx.to_base.apply(p);
    if base.iter().all(|v| v.is_finite()) {
        Ok(base)
    } else {
        Err(Gap::Missing(format!(
            "tool handle 0x{:02X} reported a non-finite position",
            ctx.tool
        )))
    }
}

fn usable(reply: &BxReply, handle: u8, what: &str) -> Result<BxTransform, Gap> {
    let Some(h) = reply.handle(handle) else {
        return Err(Gap::Missing(format!(
            "{what} handle 0x{handle:02X} is not in the {BX_COMMAND} reply (not enabled?)"
        )));
    };
    match h.status {
        HandleStatus::Disabled => Err(Gap::Disabled(format!(
            "{what} handle 0x{handle:02X} is disabled (tool unplugged?)"
        ))),
        HandleStatus::Missing => Err(Gap::Missing(format!(
            "{what} handle 0x{handle:02X} is missing (not seen in the field generator's volume)"
        ))),
        HandleStatus::Valid => match h.usable_transform() {
            Some(t)
                if t.translation_mm
                    .iter()
                    .chain(&t.quat)
                    .all(|v| v.is_finite()) =>
            {
                Ok(t)
            }
            Some(_) => Err(Gap::Missing(format!(
                "{what} handle 0x{handle:02X} reported a non-finite pose"
            ))),
            None => Err(Gap::OutOfVolume(format!(
                "{what} handle 0x{handle:02X} is out of the field generator's volume"
            ))),
        },
    }
}

impl Sensor for Aurora {
    fn kind(&self) -> SensorKind {
        SensorKind::Em
    }

    fn columns(&self) -> Vec<&'static str> {
        vec!["x_mm", "y_mm", "z_mm"]
    }

    fn start(&mut self) -> Result<(), DeviceError> {
        if self.poller.is_some() {
            return Ok(());
        }
        self.link()?.command_okay("TSTART:")?;
        self.tracking = true;
        {
            let mut sh = lock(&self.shared);
            *sh = Shared {
                started_s: (self.clock)(),
                ..Shared::default()
            };
        }
        let mut link = self.link.take().ok_or_else(|| DeviceError::Other {
            device: self.device.clone(),
            detail: "the serial port is gone: open the tracker again".into(),
        })?;
        link.garbage_bytes = 0;
        let stop = Arc::new(AtomicBool::new(false));
        let ctx = PollContext {
            shared: self.shared.clone(),
            stop: stop.clone(),
            clock: self.clock.clone(),
            tool: self.identity.tool_handle,
            reference: self.identity.reference_handle,
            to_base: self.cfg.reference_to_base.clone(),
            period: Duration::from_secs_f64(self.cfg.poll_period_s),
            reply_timeout: Duration::from_secs_f64(self.cfg.timeout_s),
        };
        let thread = std::thread::Builder::new()
            .name("aurora-poll".into())
            .spawn(move || poll_loop(link, ctx))
            .map_err(|e| DeviceError::Other {
                device: self.device.clone(),
                detail: format!("cannot start the poll thread: {e}"),
            })?;
        self.poller = Some(Poller { stop, thread });
        Ok(())
    }

    fn drain(&mut self) -> Result<Vec<SensorSample>, DeviceError> {
        let now_s = (self.clock)();
        let mut sh = lock(&self.shared);
        let samples = std::mem::take(&mut sh.samples);
        // Samples that arrived before a failure are still delivered; the
        // error follows on the next call.
        if !samples.is_empty() {
            return Ok(samples);
        }
        if let Some(e) = &sh.error {
            return Err(e.clone());
        }
        if self.poller.is_some() {
            let since = sh.last_valid_s.unwrap_or(sh.started_s);
            if now_s - since > self.cfg.timeout_s {
                let tool = self
                    .identity
                    .handles
                    .iter()
                    .find(|h| h.role == HandleRole::Tool)
                    .map(|h| format!("tool 0x{:02X} (serial {})", h.handle, h.serial_number))
                    .unwrap_or_else(|| format!("tool 0x{:02X}", self.identity.tool_handle));
                let why = sh
                    .stats
                    .last_problem
                    .clone()
                    .unwrap_or_else(|| "no frames yet".into());
                return Err(DeviceError::Timeout {
                    device: self.device.clone(),
                    what: format!("valid sample of {tool}; last: {why}"),
                    waited_s: now_s - since,
                });
            }
        }
        Ok(samples)
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        if let Some(p) = self.poller.take() {
            p.stop.store(true, Ordering::Relaxed);
            match p.thread.join() {
                Ok(link) => self.link = Some(link),
                Err(_) => {
                    return Err(DeviceError::Other {
                        device: self.device.clone(),
                        detail: "the poll thread failed; open the tracker again".into(),
                    })
                }
            }
        }
        if !self.tracking {
            return Ok(());
        }
        self.link()?.command_okay("TSTOP:")?;
        self.tracking = false;
        Ok(())
    }
}

impl Drop for Aurora {
    fn drop(&mut self) {
        if let Some(p) = self.poller.take() {
            p.stop.store(true, Ordering::Relaxed);
            if let Ok(link) = p.thread.join() {
                self.link = Some(link);
            }
        }
        if self.tracking {
            if let Some(link) = self.link.as_mut() {
                // Leave the tracker in setup mode; nobody is left to report to.
                link.command_timeout = link.command_timeout.min(Duration::from_millis(500));
                let _ = link.command_okay("TSTOP:");
            }
        }
    }
}
