//! An NDI Aurora on a pseudo-terminal: the NDI Combined API (serial framing,
//! setup commands, `BX` and `TX` tracking replies) served from a
//! [`TrackerPlant`], so the real driver can be run without the tracker.
//!
//! Emulated port handles ([`AuroraTools::default`]):
//!
//! | handle | serial     | tracks                         | at power-up              |
//! |--------|------------|--------------------------------|--------------------------|
//! | `0x0A` | `TIPCOIL1` | the plant's tool (tip coil)    | occupied, uninitialised  |
//! | `0x0B` | `REFTOOL1` | the plant's reference          | appears after the first `PINIT`, as a split 5-DOF port's second handle does |
//! | `0x0C` | —          | nothing: a stale handle        | must be freed (`PHSR:01`) |
//!
//! Serial numbers are 8 characters, the width of the `PHINF` field.
//!
//! A pty carries no serial break, so the reset a break would cause is also
//! reachable as the `RESET:` command (answered `RESETBE6F`, the break's
//! reply); `INIT:` answers `OKAY`. `COMM:` is accepted and recorded, and the
//! baud rate of a pty does not matter. Requests with a wrong CRC get
//! `ERROR04`, unknown commands `ERROR01`, tracking commands outside tracking
//! mode `ERROR0C`.
//!
//! Faults ([`Faults`]): `corrupt_crc_every` corrupts every n-th `BX` reply
//! (alternately the body CRC and the header CRC), `tool_missing_after_s`
//! reports the tip coil missing from that long after `TSTART` on,
//! `sensor_stops_after_s` stops answering `BX`/`TX` from that long after
//! `TSTART` on (other commands are still answered), `reply_delay_s` delays
//! every reply.

use crate::plant::{Faults, TrackerFrame, TrackerPlant};
use ctcr_drivers::aurora::protocol::crc16;
use serialport::{SerialPort, TTYPort};
use std::io::{Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Longest request line accepted before `ERROR02` (command too long).
const MAX_REQUEST: usize = 1024;
/// Commands kept in the [`ServerLog`].
const LOG_LIMIT: usize = 1000;
/// Port status of an occupied, initialised, enabled handle.
const STATUS_ENABLED: u32 = 0x31;

/// What an emulated port handle tracks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrackedBody {
    /// The plant's tool (tip coil): [`TrackerFrame::tool_mm`].
    Tip,
    /// The plant's reference tool: [`TrackerFrame::reference_mm`].
    Reference,
}

/// One emulated tool on a port handle.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EmulatedTool {
    /// Port handle (1..=0xFF).
    pub handle: u8,
    /// Serial number reported by `PHINF` (at most 8 ASCII characters).
    pub serial_number: String,
    /// What it tracks.
    pub body: TrackedBody,
    /// Listed only after the first `PINIT` (a handle that appears during
    /// initialisation, which drivers must handle by repeating `PHSR:02`).
    pub appears_after_first_pinit: bool,
}

/// The emulated port handles.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AuroraTools {
    /// Tools, listed in handle order.
    pub tools: Vec<EmulatedTool>,
    /// Handles left allocated from an earlier session, which `PHSR:01`
    /// lists until `PHF` frees them.
    pub stale_handles: Vec<u8>,
}

impl Default for AuroraTools {
    /// Tip coil on 0x0A (`TIPCOIL1`), reference on 0x0B (`REFTOOL1`,
    /// appearing after the first `PINIT`), a stale handle 0x0C.
    fn default() -> Self {
        Self {
            tools: vec![
                EmulatedTool {
                    handle: 0x0A,
                    serial_number: "TIPCOIL1".into(),
                    body: TrackedBody::Tip,
                    appears_after_first_pinit: false,
                },
                EmulatedTool {
                    handle: 0x0B,
                    serial_number: "REFTOOL1".into(),
                    body: TrackedBody::Reference,
                    appears_after_first_pinit: true,
                },
            ],
            stale_handles: vec![0x0C],
        }
    }
}

impl AuroraTools {
    fn problem(&self) -> Option<String> {
        let mut handles: Vec<u8> = self.tools.iter().map(|t| t.handle).collect();
        handles.extend(&self.stale_handles);
        if handles.contains(&0) {
            return Some("port handle 0 is not a valid handle".into());
        }
        let n = handles.len();
        handles.sort_unstable();
        handles.dedup();
        if handles.len() != n {
            return Some("port handles must be distinct".into());
        }
        self.tools
            .iter()
            .find(|t| {
                t.serial_number.len() > 8
                    || !t.serial_number.bytes().all(|b| (b' '..=b'~').contains(&b))
            })
            .map(|t| {
                format!(
                    "serial number {:?} is not at most 8 printable ASCII characters",
                    t.serial_number
                )
            })
    }
}

/// Errors of the emulator itself.
#[derive(Debug, thiserror::Error)]
pub enum AuroraServerError {
    /// No pseudo-terminal could be opened.
    #[error("Aurora emulator: cannot open a pseudo-terminal pair: {0} (is /dev/ptmx available?)")]
    Pty(String),
    /// The tools setting is not usable.
    #[error("Aurora emulator: bad tools setting: {0}")]
    Tools(String),
    /// `spawn` was called twice.
    #[error("Aurora emulator: already serving")]
    AlreadyServing,
    /// The serving thread could not be started.
    #[error("Aurora emulator: cannot start the serving thread: {0}")]
    Spawn(String),
}

/// What the emulator has seen, for tests and `ctcr emulate`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ServerLog {
    /// Commands other than `BX`/`TX`, without their CRC (the latest 1000).
    pub commands: Vec<String>,
    /// `BX` and `TX` replies sent.
    pub tracking_replies: u64,
    /// `BX` replies sent with a deliberately corrupted CRC.
    pub corrupted_replies: u64,
    /// `BX`/`TX` requests left unanswered (`sensor_stops_after_s`).
    pub unanswered: u64,
    /// Requests whose CRC was wrong (answered `ERROR04`).
    pub bad_crc_requests: u64,
}

/// The emulated tracker on a pty.
pub struct AuroraServer {
    master: Option<TTYPort>,
    /// Kept open so the pty never hangs up between driver sessions.
    slave: TTYPort,
    path: String,
    plant: Arc<Mutex<dyn TrackerPlant>>,
    faults: Faults,
    tools: AuroraTools,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    log: Arc<Mutex<ServerLog>>,
}

impl std::fmt::Debug for AuroraServer {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.debug_struct("AuroraServer")
            .field("path", &self.path)
            .field("faults", &self.faults)
            .field("tools", &self.tools)
            .field("serving", &self.thread.is_some())
            .finish_non_exhaustive()
    }
}

impl AuroraServer {
    /// Opens a pty pair; the driver opens [`Self::device_path`]. Serving
    /// starts with [`Self::spawn`].
    pub fn open_pty(
        plant: Arc<Mutex<dyn TrackerPlant>>,
        faults: Faults,
    ) -> Result<AuroraServer, AuroraServerError> {
        let (master, slave, path) =
            crate::pty::open_pair(Duration::from_millis(20)).map_err(AuroraServerError::Pty)?;
        Ok(AuroraServer {
            master: Some(master),
            slave,
            path,
            plant,
            faults,
            tools: AuroraTools::default(),
            stop: Arc::new(AtomicBool::new(false)),
            thread: None,
            log: Arc::new(Mutex::new(ServerLog::default())),
        })
    }

    /// Replaces the emulated port handles (before [`Self::spawn`]).
    pub fn with_tools(mut self, tools: AuroraTools) -> Result<Self, AuroraServerError> {
        if let Some(p) = tools.problem() {
            return Err(AuroraServerError::Tools(p));
        }
        if self.thread.is_some() {
            return Err(AuroraServerError::AlreadyServing);
        }
        self.tools = tools;
        Ok(self)
    }

    /// The serial device the driver opens (the pty's slave side).
    pub fn device_path(&self) -> &str {
        &self.path
    }

    /// The baud rate the host side of the pty is set to now (the driver
    /// switches it after `COMM`).
    pub fn host_baud(&self) -> Option<u32> {
        self.slave.baud_rate().ok()
    }

    /// A copy of what the emulator has seen so far.
    pub fn log(&self) -> ServerLog {
        lock(&self.log).clone()
    }

    /// Starts serving on a background thread.
    pub fn spawn(&mut self) -> Result<(), AuroraServerError> {
        let master = self
            .master
            .take()
            .ok_or(AuroraServerError::AlreadyServing)?;
        let mut emu = Emulator::new(
            self.plant.clone(),
            self.faults.clone(),
            self.tools.clone(),
            self.log.clone(),
            self.stop.clone(),
        );
        let thread = std::thread::Builder::new()
            .name("aurora-emulator".into())
            .spawn(move || emu.serve(master))
            .map_err(|e| AuroraServerError::Spawn(e.to_string()))?;
        self.thread = Some(thread);
        Ok(())
    }

    /// Stops serving and joins the thread.
    pub fn shutdown(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for AuroraServer {
    fn drop(&mut self) {
        self.shutdown();
    }
}

fn lock<T: ?Sized>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum PortState {
    /// Allocated earlier; `PHF` frees it.
    Stale,
    /// Tool detected, not initialised.
    Occupied,
    Initialized,
    Enabled,
}

#[derive(Debug, Clone)]
struct Handle {
    handle: u8,
    tool: Option<usize>,
    state: PortState,
}

impl Handle {
    /// The 3-hex-digit status of `PHSR` and the port status of `PHINF`.
    fn status(&self) -> u32 {
        match self.state {
            PortState::Stale => 0x000,
            PortState::Occupied => 0x001,
            PortState::Initialized => 0x011,
            PortState::Enabled => STATUS_ENABLED,
        }
    }
}

/// One entry of a tracking reply.
enum Report {
    Valid {
        quat: [f64; 4],
        pos_mm: [f64; 3],
        frame: u32,
    },
    Missing {
        frame: u32,
    },
}

impl Report {
    /// The frame number it was measured in, valid or not.
    fn frame(&self) -> u32 {
        match self {
            Report::Valid { frame, .. } | Report::Missing { frame } => *frame,
        }
    }
}

struct Emulator {
    plant: Arc<Mutex<dyn TrackerPlant>>,
    faults: Faults,
    tools: AuroraTools,
    log: Arc<Mutex<ServerLog>>,
    stop: Arc<AtomicBool>,
    initialized: bool,
    tracking_since: Option<Instant>,
    handles: Vec<Handle>,
    late_revealed: bool,
    bx_replies: u64,
    corruptions: u64,
}

impl Emulator {
    fn new(
        plant: Arc<Mutex<dyn TrackerPlant>>,
        faults: Faults,
        tools: AuroraTools,
        log: Arc<Mutex<ServerLog>>,
        stop: Arc<AtomicBool>,
    ) -> Self {
        let mut e = Emulator {
            plant,
            faults,
            tools,
            log,
            stop,
            initialized: false,
            tracking_since: None,
            handles: Vec::new(),
            late_revealed: false,
            bx_replies: 0,
            corruptions: 0,
        };
        e.power_up();
        e
    }

    /// Handles as after power-up: stale handles allocated, tools detected
    /// except those that appear during initialisation.
    fn power_up(&mut self) {
        self.initialized = false;
        if self.tracking_since.take().is_some() {
            lock(&self.plant).stop_tracking();
        }
        self.late_revealed = false;
        self.handles = self
            .tools
            .stale_handles
            .iter()
            .map(|&h| Handle {
                handle: h,
                tool: None,
                state: PortState::Stale,
            })
            .collect();
        for (i, t) in self.tools.tools.iter().enumerate() {
            if !t.appears_after_first_pinit {
                self.handles.push(Handle {
                    handle: t.handle,
                    tool: Some(i),
                    state: PortState::Occupied,
                });
            }
        }
        self.handles.sort_by_key(|h| h.handle);
    }

    fn serve(&mut self, mut port: TTYPort) {
        let mut line = Vec::new();
        let mut buf = [0u8; 512];
        while !self.stop.load(Ordering::Relaxed) {
            let n = match port.read(&mut buf) {
                Ok(n) => n,
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => continue,
                Err(_) => {
                    // Nobody on the other side yet (or a transient error).
                    std::thread::sleep(Duration::from_millis(20));
                    continue;
                }
            };
            for &b in &buf[..n] {
                match b {
                    b'\r' => {
                        let request = std::mem::take(&mut line);
                        if let Some(reply) = self.handle(&request) {
                            self.delay();
                            let _ = port.write_all(&reply);
                            let _ = port.flush();
                        }
                    }
                    // Stray line feeds between commands.
                    b'\n' if line.is_empty() => {}
                    _ if line.len() >= MAX_REQUEST => {
                        line.clear();
                        self.delay();
                        let _ = port.write_all(&text("ERROR02"));
                    }
                    _ => line.push(b),
                }
            }
        }
        if self.tracking_since.take().is_some() {
            lock(&self.plant).stop_tracking();
        }
    }

    fn delay(&self) {
        let until =
            Instant::now() + Duration::from_secs_f64(self.faults.reply_delay_s.clamp(0.0, 60.0));
        while Instant::now() < until && !self.stop.load(Ordering::Relaxed) {
            std::thread::sleep((until - Instant::now()).min(Duration::from_millis(10)));
        }
    }

    fn tracking_for_s(&self) -> Option<f64> {
        self.tracking_since.map(|t| t.elapsed().as_secs_f64())
    }

    /// The reply to one request line (without its CR); `None` = no reply.
    fn handle(&mut self, request: &[u8]) -> Option<Vec<u8>> {
        let Ok(request) = std::str::from_utf8(request) else {
            return Some(text("ERROR01"));
        };
        let name_end = request.find([':', ' ']).unwrap_or(request.len());
        let name = &request[..name_end];
        let args = if request[name_end..].starts_with(':') {
            // "CMD:args" + CRC of everything before the CRC.
            let body = &request[name_end + 1..];
            if body.len() < 4 {
                lock(&self.log).bad_crc_requests += 1;
                return Some(text("ERROR04"));
            }
            let (args, crc) = body.split_at(body.len() - 4);
            let signed = &request[..request.len() - 4];
            if u16::from_str_radix(crc, 16).ok() != Some(crc16(signed.as_bytes())) {
                lock(&self.log).bad_crc_requests += 1;
                return Some(text("ERROR04"));
            }
            args
        } else {
            // "CMD args": the NDI form without a CRC.
            request[name_end..].trim_start()
        };
        if name.is_empty()
            || !name
                .bytes()
                .all(|b| b.is_ascii_uppercase() || b.is_ascii_digit())
        {
            return Some(text("ERROR01"));
        }
        if name != "BX" && name != "TX" {
            let mut log = lock(&self.log);
            if log.commands.len() >= LOG_LIMIT {
                log.commands.remove(0);
            }
            log.commands.push(format!("{name}:{args}"));
        }
        let tracking = self.tracking_since.is_some();
        let reply = match name {
            "INIT" => {
                if tracking {
                    lock(&self.plant).stop_tracking();
                    self.tracking_since = None;
                }
                self.initialized = true;
                text("OKAY")
            }
            "RESET" => {
                self.power_up();
                text("RESET")
            }
            "COMM" => comm(args),
            "VER" => match args.parse::<u8>() {
                Ok(_) => text(
                    "NDI Aurora emulator (ctcr)\nControl Firmware\nFreeze Tag: ctcr\nCharacterization: synthetic",
                ),
                Err(_) => text("ERROR07"),
            },
            "APIREV" => text("D.001.006"),
            "BEEP" => match args.parse::<u8>() {
                Ok(1..=9) => text("1"),
                _ => text("ERROR23"),
            },
            "PHSR" => self.phsr(args),
            "PHF" | "PINIT" | "PENA" if tracking => text("ERROR0C"),
            "PHF" => self.with_handle(args, 2, |e, i, _| {
                e.handles.remove(i);
                text("OKAY")
            }),
            "PINIT" => self.with_handle(args, 2, |e, i, _| {
                if e.handles[i].tool.is_none() {
                    return text("ERROR0D");
                }
                if e.handles[i].state == PortState::Occupied {
                    e.handles[i].state = PortState::Initialized;
                }
                e.reveal_late_handles();
                text("OKAY")
            }),
            "PENA" => self.with_handle(args, 3, |e, i, rest| {
                if !matches!(rest, "S" | "D" | "B") {
                    return text("ERROR09");
                }
                match e.handles[i].state {
                    PortState::Initialized | PortState::Enabled => {
                        e.handles[i].state = PortState::Enabled;
                        text("OKAY")
                    }
                    _ => text("ERROR0E"),
                }
            }),
            "PHINF" => self.phinf(args),
            "TSTART" => {
                if !self.initialized {
                    text("ERROR10")
                } else {
                    if !tracking {
                        lock(&self.plant).start_tracking();
                        self.tracking_since = Some(Instant::now());
                    }
                    text("OKAY")
                }
            }
            "TSTOP" => {
                if tracking {
                    lock(&self.plant).stop_tracking();
                    self.tracking_since = None;
                }
                text("OKAY")
            }
            "BX" | "TX" => return self.tracking_reply(name == "BX", args),
            _ => text("ERROR01"),
        };
        Some(reply)
    }

    fn reveal_late_handles(&mut self) {
        if self.late_revealed {
            return;
        }
        self.late_revealed = true;
        for (i, t) in self.tools.tools.iter().enumerate() {
            if t.appears_after_first_pinit {
                self.handles.push(Handle {
                    handle: t.handle,
                    tool: Some(i),
                    state: PortState::Occupied,
                });
            }
        }
        self.handles.sort_by_key(|h| h.handle);
    }

    /// Runs `f` on the handle named by the first two hex digits of `args`
    /// (with the rest of `args`); `ERROR2B` when there is no such handle.
    fn with_handle(
        &mut self,
        args: &str,
        min_len: usize,
        f: impl FnOnce(&mut Self, usize, &str) -> Vec<u8>,
    ) -> Vec<u8> {
        if args.len() < min_len || !args.is_ascii() {
            return text("ERROR07");
        }
        let Ok(h) = u8::from_str_radix(&args[..2], 16) else {
            return text("ERROR07");
        };
        match self.handles.iter().position(|x| x.handle == h) {
            Some(i) => f(self, i, &args[2..]),
            None => text("ERROR2B"),
        }
    }

    fn phsr(&self, args: &str) -> Vec<u8> {
        let option = if args.is_empty() {
            Ok(0)
        } else {
            args.parse::<u8>()
        };
        let pick: fn(&Handle) -> bool = match option {
            Ok(0) => |_| true,
            Ok(1) => |h| h.state == PortState::Stale,
            Ok(2) => |h| h.state == PortState::Occupied,
            Ok(3) => |h| h.state == PortState::Initialized,
            Ok(4) => |h| h.state == PortState::Enabled,
            _ => return text("ERROR07"),
        };
        let listed: Vec<&Handle> = self.handles.iter().filter(|h| pick(h)).collect();
        let mut s = format!("{:02X}", listed.len());
        for h in listed {
            s.push_str(&format!("{:02X}{:03X}", h.handle, h.status()));
        }
        text(&s)
    }

    fn phinf(&mut self, args: &str) -> Vec<u8> {
        let mode = match args.get(2..) {
            None | Some("") => 0x0001,
            Some(m) => match u16::from_str_radix(m, 16) {
                // Reply options 0x0001..0x0040 are answered.
                Ok(m) if m != 0 && m & !0x007F == 0 => m,
                _ => return text("ERROR07"),
            },
        };
        self.with_handle(args, 2, |e, i, _| {
            let h = &e.handles[i];
            let Some(tool) = h.tool.map(|t| &e.tools.tools[t]) else {
                return text("UNOCCUPIED");
            };
            let mut s = String::new();
            if mode & 0x0001 != 0 {
                // Tool type (8), manufacturer (12), revision (3), serial (8), port status (2 hex).
                let kind = match tool.body {
                    TrackedBody::Tip => "0A000000",
                    TrackedBody::Reference => "01000000",
                };
                s.push_str(&format!(
                    "{kind}{:<12}{:03}{:<8}{:02X}",
                    "NDI",
                    1,
                    tool.serial_number,
                    h.status() & 0xFF
                ));
            }
            if mode & 0x0002 != 0 {
                s.push_str("00000000");
            }
            if mode & 0x0004 != 0 {
                s.push_str(&format!("{:<20}", "610029"));
            }
            if mode & 0x0008 != 0 {
                s.push_str("00");
            }
            if mode & 0x0010 != 0 {
                s.push_str("00");
            }
            if mode & 0x0020 != 0 {
                s.push_str(&format!("{:014}", h.handle));
            }
            if mode & 0x0040 != 0 {
                s.push_str("00");
            }
            text(&s)
        })
    }

    /// `BX` (binary) or `TX` (text) with reply option 0x0001, optionally
    /// with 0x0800 (tools out of volume, which this emulator never has).
    fn tracking_reply(&mut self, binary: bool, args: &str) -> Option<Vec<u8>> {
        let Some(elapsed_s) = self.tracking_for_s() else {
            return Some(text("ERROR0C"));
        };
        let mode = if args.is_empty() {
            Ok(0x0001)
        } else {
            u16::from_str_radix(args, 16)
        };
        match mode {
            Ok(m) if m & !0x0801 == 0 && m & 0x0001 != 0 => {}
            Ok(_) => return Some(text("ERROR23")),
            Err(_) => return Some(text("ERROR07")),
        }
        if self
            .faults
            .sensor_stops_after_s
            .is_some_and(|t| elapsed_s >= t)
        {
            lock(&self.log).unanswered += 1;
            return None;
        }
        let frame = lock(&self.plant).latest_frame();
        let tool_missing = self
            .faults
            .tool_missing_after_s
            .is_some_and(|t| elapsed_s >= t);
        let reports: Vec<(u8, Report)> = self
            .handles
            .iter()
            .filter(|h| h.state == PortState::Enabled)
            .filter_map(|h| {
                let tool = &self.tools.tools[h.tool?];
                Some((h.handle, report(tool.body, frame.as_ref(), tool_missing)))
            })
            .collect();
        let mut log = lock(&self.log);
        log.tracking_replies += 1;
        if !binary {
            return Some(tx_reply(&reports));
        }
        self.bx_replies += 1;
        let mut reply = bx_reply(&reports);
        if self
            .faults
            .corrupt_crc_every
            .is_some_and(|n| self.bx_replies.checked_rem(n as u64) == Some(0))
        {
            self.corruptions += 1;
            log.corrupted_replies += 1;
            let at = if self.corruptions % 2 == 1 {
                reply.len() - 1
            } else {
                4
            };
            reply[at] ^= 0xA5;
        }
        Some(reply)
    }
}

/// The `COMM` arguments: baud code 0-7, data bits 0/1, parity 0-2, stop
/// bits 0/1, handshake 0/1.
fn comm(args: &str) -> Vec<u8> {
    let d: Vec<u32> = args.chars().filter_map(|c| c.to_digit(10)).collect();
    if args.len() != 5 || d.len() != 5 {
        return text("ERROR07");
    }
    if d[0] > 7 || d[1] > 1 || d[2] > 2 || d[3] > 1 || d[4] > 1 {
        return text("ERROR23");
    }
    text("OKAY")
}

fn report(body: TrackedBody, frame: Option<&TrackerFrame>, tool_missing: bool) -> Report {
    let Some(f) = frame else {
        return Report::Missing { frame: 0 };
    };
    match body {
        TrackedBody::Tip => match f.tool_mm {
            Some(p) if !tool_missing => Report::Valid {
                quat: f.tool_quat,
                pos_mm: p,
                frame: f.frame,
            },
            _ => Report::Missing { frame: f.frame },
        },
        TrackedBody::Reference => Report::Valid {
            quat: f.reference_quat,
            pos_mm: f.reference_mm,
            frame: f.frame,
        },
    }
}

/// RMS error reported with every valid transform (mm).
const RMS_ERROR_MM: f64 = 0.05;

/// Binary reply: `C4 A5`, u16 LE body length, u16 LE CRC of those four
/// bytes, body, u16 LE CRC of the body.
fn bx_reply(reports: &[(u8, Report)]) -> Vec<u8> {
    let mut body = vec![reports.len() as u8];
    for (handle, r) in reports {
        body.push(*handle);
        match r {
            Report::Valid { quat, pos_mm, .. } => {
                body.push(0x01);
                for v in quat.iter().chain(pos_mm).chain(&[RMS_ERROR_MM]) {
                    body.extend((*v as f32).to_le_bytes());
                }
            }
            Report::Missing { .. } => body.push(0x02),
        }
        body.extend(STATUS_ENABLED.to_le_bytes());
        body.extend(r.frame().to_le_bytes());
    }
    body.extend(0u16.to_le_bytes());
    let mut out = vec![0xC4, 0xA5];
    out.extend((body.len() as u16).to_le_bytes());
    let header_crc = crc16(&out);
    out.extend(header_crc.to_le_bytes());
    out.extend(&body);
    out.extend(crc16(&body).to_le_bytes());
    out
}

/// A signed fixed-point field: sign and `digits` digits of `v · scale`.
fn signed(v: f64, scale: f64, digits: usize) -> String {
    let max = 10f64.powi(digits as i32) - 1.0;
    let n = (v * scale).round().clamp(-max, max);
    let sign = if n < 0.0 { '-' } else { '+' };
    format!("{sign}{:0digits$}", n.abs() as u64)
}

/// Text reply: handle count (2 hex); per handle: handle (2 hex), then
/// q0 qx qy qz as sign + 5 digits ×10⁻⁴, x y z as sign + 6 digits ×10⁻² mm,
/// error as sign + 5 digits ×10⁻⁴ (or `MISSING`), port status (8 hex),
/// frame (8 hex), LF; finally the system status (4 hex).
fn tx_reply(reports: &[(u8, Report)]) -> Vec<u8> {
    let mut s = format!("{:02X}", reports.len());
    for (handle, r) in reports {
        s.push_str(&format!("{handle:02X}"));
        match r {
            Report::Valid { quat, pos_mm, .. } => {
                for q in quat {
                    s.push_str(&signed(*q, 1e4, 5));
                }
                for p in pos_mm {
                    s.push_str(&signed(*p, 1e2, 6));
                }
                s.push_str(&signed(RMS_ERROR_MM, 1e4, 5));
            }
            Report::Missing { .. } => s.push_str("MISSING"),
        }
        s.push_str(&format!("{STATUS_ENABLED:08X}{:08X}\n", r.frame()));
    }
    s.push_str("0000");
    text(&s)
}

/// A text reply: payload, its CRC in 4 upper-case hex digits, CR.
fn text(payload: &str) -> Vec<u8> {
    let mut v = payload.as_bytes().to_vec();
    v.extend(format!("{:04X}\r", crc16(payload.as_bytes())).bytes());
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tx_fields_have_the_widths_ndicapi_reads() {
        // ndicapi reads 51 characters of transform: 4×6 + 3×7 + 6.
        let r = [(
            0x0A,
            Report::Valid {
                quat: [1.0, 0.0, -0.5, 0.25],
                pos_mm: [12.34, -5.0, 250.0],
                frame: 0x1234,
            },
        )];
        let reply = tx_reply(&r);
        let s = std::str::from_utf8(&reply).unwrap();
        let body = &s[4..4 + 51];
        assert_eq!(body, "+10000+00000-05000+02500+001234-000500+025000+00500");
        assert_eq!(&s[55..71], "0000003100001234");
        assert_eq!(signed(-0.00004, 1e4, 5), "+00000");
        assert_eq!(signed(1e9, 1e2, 6), "+999999");
    }

    #[test]
    fn comm_arguments_are_checked() {
        assert_eq!(comm("50000"), text("OKAY"));
        assert_eq!(comm("90000"), text("ERROR23"));
        assert_eq!(comm("5000"), text("ERROR07"));
    }
}
