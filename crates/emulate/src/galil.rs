//! A Galil DMC-40x0 motion controller on loopback TCP: the command subset
//! ctcr's driver uses, with the controller's semantics, over an
//! [`AxisPlant`] that does the physics.
//!
//! # Protocol (Galil command reference)
//!
//! Commands are ASCII, upper case, terminated by a carriage return (a line
//! feed is accepted too); several may share a line separated by `;`. Each
//! command gets its own reply: `:` when accepted, `value\r\n:` for a query,
//! `?` when rejected, after which `TC1` tells the reason as `n text`.
//! Values go by position (`PA 1000,,500` sets A and C) or by name
//! (`PAA=1000`); axis lists are letters (`BGACE`, `SH`: all axes).
//!
//! Implemented: `EO`, `SH`, `MO`, `SP`, `AC`, `DC`, `PA`, `PR`, `BG`, `ST`,
//! `AB`, `TP`, `TS`, `SC`, `DP`, `BL`, `FL`, `TC`, `QR`, and `MG` of
//! numbers, `"text"`, `_BGx`, `_TPx`, `_TDx`, `_BN` and `_TIME`. Anything
//! else is `?` with code 1. Error codes: 1 unrecognized command, 6 number
//! out of range (also an axis the plant does not have), 7 not valid while
//! running, 20 begin with motor off, 22 begin blocked by a limit (a target
//! beyond `BL`/`FL`).
//!
//! `QR` sends the binary data record of gclib's `GDataRecord4000` layout,
//! sized for the plant's axes: header (byte 0 with its high bit set, byte 1
//! the axis mask, bytes 2-3 the length, little-endian), the servo sample
//! number at byte 4, and 36-byte axis blocks from byte 82; then `:`.
//!
//! Like the controller's Ethernet handles, the emulator never echoes (`EO`
//! is accepted and checked; echo applies to the serial port). The
//! controller's state (servo, speeds, limits, the last error) survives a
//! client's disconnect, so a reconnecting driver finds it as it left it.
//! One client is served at a time; the next is accepted when it leaves.
//!
//! Faults from [`Faults`]: `drop_connection_after_bg` (the n-th `BG` is
//! executed and answered, then the connection is closed),
//! `reject_command_after_bg` (the n-th command after the first `BG` is
//! answered `?`, code 1, without being executed) and `reply_delay_s`.

use std::fs::{File, OpenOptions};
use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::plant::{AxisMove, AxisPlant, Faults};

/// Why the server could not start.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    /// Emulators listen on loopback only unless told otherwise.
    #[error("refusing to listen on {0}: the Galil emulator listens on loopback (127.0.0.1 or ::1) only; set allow_non_loopback to serve a network")]
    NonLoopback(SocketAddr),
    /// The plant's axis count is not a DMC-40x0's.
    #[error("the plant has {0} axes, but a DMC-40x0 has 1 to 8")]
    Axes(usize),
    /// A socket or log file operation failed.
    #[error("Galil emulator cannot {what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
}

/// Less common settings of [`GalilServer::bind_with`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServerOptions {
    /// Listen on a non-loopback address too (off by default: an emulator
    /// should not be reachable from the network by accident).
    pub allow_non_loopback: bool,
    /// The serial number `MG _BN` reports.
    pub serial_number: u32,
}

impl Default for ServerOptions {
    fn default() -> Self {
        Self {
            allow_non_loopback: false,
            serial_number: 40_123,
        }
    }
}

/// Galil's defaults after power-up: `SP 25000`, `AC`/`DC 256000`.
const DEFAULT_SPEED: i64 = 25_000;
const DEFAULT_ACCEL: i64 = 256_000;
const MAX_SPEED: i64 = 22_000_000;
const ACCEL_QUANTUM: i64 = 1024;
const MAX_ACCEL: i64 = 1_073_740_800;
/// Positions, limits and relative moves are 32-bit counts.
const COUNTS_MIN: i64 = i32::MIN as i64;
const COUNTS_MAX: i64 = i32::MAX as i64;
const MAX_LINE_BYTES: usize = 4096;
const AXES_OFFSET: usize = 82;
const AXIS_BLOCK: usize = 36;
const LETTERS: &[u8; 8] = b"ABCDEFGH";
/// How often blocked waits look at the shutdown flag.
const POLL: Duration = Duration::from_millis(10);

// Stop codes (as `SC` reports them).
const SC_RUNNING: u8 = 0;
const SC_DONE: u8 = 1;
const SC_STOP_COMMAND: u8 = 4;
const SC_ABORT_COMMAND: u8 = 7;

// Error codes (as `TC` reports them).
const E_UNRECOGNIZED: u8 = 1;
const E_RANGE: u8 = 6;
const E_RUNNING: u8 = 7;
const E_MOTOR_OFF: u8 = 20;
const E_LIMIT: u8 = 22;

fn error_text(code: u8) -> &'static str {
    match code {
        0 => "No error",
        E_UNRECOGNIZED => "Unrecognized command",
        E_RANGE => "Number out of range",
        E_RUNNING => "Command not valid while running",
        E_MOTOR_OFF => "Begin not valid with motor off",
        E_LIMIT => "Begin not possible due to Limit Switch",
        _ => "Unknown error",
    }
}

fn lock<T: ?Sized>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // The state behind these locks stays consistent between commands.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// One axis' controller state.
#[derive(Debug, Clone)]
struct Axis {
    speed: i64,
    accel: i64,
    decel: i64,
    /// Absolute target of `PA` (None: none given yet).
    absolute: Option<i64>,
    /// Distance of `PR`, which wins over `PA` when it came last.
    relative: Option<i64>,
    servo_on: bool,
    reverse_limit: i64,
    forward_limit: i64,
    stop_code: u8,
    /// Reference (commanded) position of the last `BG`.
    reference: Option<i64>,
    /// (position, servo tick) at the previous `QR`, for its velocity field.
    last_record: Option<(i64, u64)>,
}

impl Default for Axis {
    fn default() -> Self {
        Self {
            speed: DEFAULT_SPEED,
            accel: DEFAULT_ACCEL,
            decel: DEFAULT_ACCEL,
            absolute: None,
            relative: None,
            // Motors are off at power-up until `SH`.
            servo_on: false,
            reverse_limit: i32::MIN as i64,
            forward_limit: i32::MAX as i64,
            stop_code: SC_DONE,
            reference: None,
            last_record: None,
        }
    }
}

/// A reply to one command.
#[derive(Debug, Clone, PartialEq)]
enum Reply {
    Accepted,
    Value(String),
    Record(Vec<u8>),
    Rejected,
}

impl Reply {
    fn bytes(&self) -> Vec<u8> {
        match self {
            Reply::Accepted => b":".to_vec(),
            Reply::Value(v) => format!("{v}\r\n:").into_bytes(),
            Reply::Record(r) => {
                let mut b = r.clone();
                b.push(b':');
                b
            }
            Reply::Rejected => b"?".to_vec(),
        }
    }
}

/// The controller: axis states over the plant, and the fault counters.
struct Controller {
    plant: Arc<Mutex<dyn AxisPlant>>,
    axes: Vec<Axis>,
    error: u8,
    serial_number: u32,
    faults: Faults,
    bg_count: usize,
    after_first_bg: usize,
}

/// What the session does after a reply.
enum After {
    Continue,
    Close,
}

fn format_number(v: f64) -> String {
    // MG's default format: four decimals, a space where the sign would be.
    if v < 0.0 {
        format!("{v:.4}")
    } else {
        format!(" {v:.4}")
    }
}

fn parse_value(s: &str) -> Result<f64, u8> {
    s.trim()
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .ok_or(E_UNRECOGNIZED)
}

/// A 0-or-1 argument (`EO`, `AB`); anything else is out of range.
fn parse_switch(s: &str) -> Result<(), u8> {
    let v = parse_value(s)?;
    if v != 0.0 && v != 1.0 {
        return Err(E_RANGE);
    }
    Ok(())
}

/// An interrogation's reply, one value per named axis: ` v1, v2, …`.
fn per_axis<T: std::fmt::Display>(values: impl Iterator<Item = T>) -> Reply {
    let v: Vec<String> = values.map(|v| v.to_string()).collect();
    Reply::Value(format!(" {}", v.join(", ")))
}

impl Controller {
    fn n(&self) -> usize {
        self.axes.len()
    }

    /// Executes one command (without its terminator) with the faults.
    fn handle(&mut self, cmd: &str) -> (Reply, After) {
        let is_bg = cmd.starts_with("BG");
        let mut after = After::Continue;
        if self.bg_count > 0 {
            self.after_first_bg += 1;
            if self.faults.reject_command_after_bg == Some(self.after_first_bg) {
                self.error = E_UNRECOGNIZED;
                return (Reply::Rejected, after);
            }
        }
        if is_bg {
            self.bg_count += 1;
            if self.faults.drop_connection_after_bg == Some(self.bg_count) {
                after = After::Close;
            }
        }
        let reply = match self.execute(cmd) {
            Ok(r) => r,
            Err(code) => {
                self.error = code;
                Reply::Rejected
            }
        };
        (reply, after)
    }

    fn execute(&mut self, cmd: &str) -> Result<Reply, u8> {
        let b = cmd.as_bytes();
        // Commands are two upper-case letters; lower case is unrecognized.
        if b.len() < 2 || !b[0].is_ascii_uppercase() || !b[1].is_ascii_uppercase() {
            return Err(E_UNRECOGNIZED);
        }
        let (name, args) = (&cmd[..2], cmd[2..].trim());
        match name {
            "EO" => {
                parse_switch(args)?;
                Ok(Reply::Accepted)
            }
            "SH" => {
                for a in self.axis_list(args)? {
                    self.axes[a].servo_on = true;
                }
                Ok(Reply::Accepted)
            }
            "MO" => {
                let axes = self.axis_list(args)?;
                let mut plant = lock(&self.plant);
                if axes.iter().any(|&a| plant.is_moving(a)) {
                    return Err(E_RUNNING);
                }
                drop(plant);
                for a in axes {
                    self.axes[a].servo_on = false;
                }
                Ok(Reply::Accepted)
            }
            "SP" => self.set(args, 0, MAX_SPEED, |ax, v| ax.speed = v),
            "AC" => self.set(args, ACCEL_QUANTUM, MAX_ACCEL, |ax, v| {
                ax.accel = quantize(v)
            }),
            "DC" => self.set(args, ACCEL_QUANTUM, MAX_ACCEL, |ax, v| {
                ax.decel = quantize(v)
            }),
            "PA" => self.set(args, COUNTS_MIN, COUNTS_MAX, |ax, v| {
                ax.absolute = Some(v);
                ax.relative = None;
            }),
            "PR" => self.set(args, COUNTS_MIN, COUNTS_MAX, |ax, v| {
                ax.relative = Some(v);
            }),
            "BL" => self.set(args, COUNTS_MIN, COUNTS_MAX, |ax, v| ax.reverse_limit = v),
            "FL" => self.set(args, COUNTS_MIN, COUNTS_MAX, |ax, v| ax.forward_limit = v),
            "DP" => {
                let values = self.values(args, COUNTS_MIN, COUNTS_MAX)?;
                let mut plant = lock(&self.plant);
                if values.iter().any(|&(a, _)| plant.is_moving(a)) {
                    return Err(E_RUNNING);
                }
                for (a, v) in values {
                    plant.define_position(a, v);
                    self.axes[a].reference = Some(v);
                }
                Ok(Reply::Accepted)
            }
            "BG" => self.begin(args),
            "ST" => {
                let axes = self.axis_list(args)?;
                self.stop(&axes, SC_STOP_COMMAND);
                Ok(Reply::Accepted)
            }
            "AB" => {
                if !args.is_empty() {
                    parse_switch(args)?;
                }
                let all: Vec<usize> = (0..self.n()).collect();
                self.stop(&all, SC_ABORT_COMMAND);
                Ok(Reply::Accepted)
            }
            "TP" => {
                let axes = self.axis_list(args)?;
                let mut plant = lock(&self.plant);
                Ok(per_axis(axes.iter().map(|&a| plant.position_counts(a))))
            }
            "TS" => {
                let axes = self.axis_list(args)?;
                Ok(per_axis(axes.iter().map(|&a| self.status_byte(a))))
            }
            "SC" => {
                let axes = self.axis_list(args)?;
                Ok(per_axis(axes.iter().map(|&a| self.stop_code(a))))
            }
            "TC" => match args {
                "" | "0" => Ok(Reply::Value(format!(" {}", self.error))),
                "1" => Ok(Reply::Value(format!(
                    "{} {}",
                    self.error,
                    error_text(self.error)
                ))),
                _ => Err(E_RANGE),
            },
            "QR" => {
                let axes = self.axis_list(args)?;
                Ok(Reply::Record(self.record(&axes)))
            }
            "MG" => self.message(args).map(Reply::Value),
            _ => Err(E_UNRECOGNIZED),
        }
    }

    fn axis_index(&self, c: char) -> Result<usize, u8> {
        let a = LETTERS
            .iter()
            .position(|&l| l as char == c)
            .ok_or(E_UNRECOGNIZED)?;
        if a >= self.n() {
            return Err(E_RANGE);
        }
        Ok(a)
    }

    /// `ACE` → [0, 2, 4]; empty → every axis.
    fn axis_list(&self, args: &str) -> Result<Vec<usize>, u8> {
        if args.is_empty() {
            return Ok((0..self.n()).collect());
        }
        let mut axes = Vec::new();
        for c in args.chars().filter(|c| !c.is_whitespace()) {
            let a = self.axis_index(c)?;
            if !axes.contains(&a) {
                axes.push(a);
            }
        }
        Ok(axes)
    }

    /// `1000,,500` or `A=1000` → (axis, value) pairs, checked against
    /// `[min, max]`.
    fn values(&self, args: &str, min: i64, max: i64) -> Result<Vec<(usize, i64)>, u8> {
        let mut out = Vec::new();
        let check = |v: f64| -> Result<i64, u8> {
            let v = v.round();
            if v < min as f64 || v > max as f64 {
                return Err(E_RANGE);
            }
            Ok(v as i64)
        };
        if let Some((axis, value)) = args.split_once('=') {
            let axis = axis.trim();
            let mut chars = axis.chars();
            let (Some(c), None) = (chars.next(), chars.next()) else {
                return Err(E_UNRECOGNIZED);
            };
            out.push((self.axis_index(c)?, check(parse_value(value)?)?));
        } else {
            if args.is_empty() {
                return Err(E_UNRECOGNIZED);
            }
            for (i, field) in args.split(',').enumerate() {
                if field.trim().is_empty() {
                    continue;
                }
                if i >= self.n() {
                    return Err(E_RANGE);
                }
                out.push((i, check(parse_value(field)?)?));
            }
        }
        Ok(out)
    }

    fn set(
        &mut self,
        args: &str,
        min: i64,
        max: i64,
        apply: impl Fn(&mut Axis, i64),
    ) -> Result<Reply, u8> {
        for (a, v) in self.values(args, min, max)? {
            apply(&mut self.axes[a], v);
        }
        Ok(Reply::Accepted)
    }

    fn begin(&mut self, args: &str) -> Result<Reply, u8> {
        let axes = self.axis_list(args)?;
        let plant = Arc::clone(&self.plant);
        let mut plant = lock(&plant);
        let mut moves = Vec::with_capacity(axes.len());
        // Every named axis must be able to begin, or none does.
        for &a in &axes {
            if plant.is_moving(a) {
                return Err(E_RUNNING);
            }
            let ax = &self.axes[a];
            if !ax.servo_on {
                return Err(E_MOTOR_OFF);
            }
            let here = plant.position_counts(a);
            let target = match (ax.relative, ax.absolute) {
                (Some(d), _) => ax.reference.unwrap_or(here) + d,
                (None, Some(t)) => t,
                (None, None) => here,
            };
            if target > ax.forward_limit || target < ax.reverse_limit {
                return Err(E_LIMIT);
            }
            moves.push((a, target));
        }
        for (a, target) in moves {
            let ax = &mut self.axes[a];
            ax.reference = Some(target);
            ax.stop_code = SC_RUNNING;
            // At zero speed the profile would never progress: no motion.
            if ax.speed > 0 {
                plant.start_move(
                    a,
                    AxisMove {
                        target_counts: target,
                        speed_counts_s: ax.speed as f64,
                        accel_counts_s2: ax.accel as f64,
                        decel_counts_s2: ax.decel as f64,
                    },
                );
            }
        }
        Ok(Reply::Accepted)
    }

    fn stop(&mut self, axes: &[usize], code: u8) {
        let mut plant = lock(&self.plant);
        for &a in axes {
            if plant.is_moving(a) {
                plant.stop(a);
                self.axes[a].stop_code = code;
                // The commanded position becomes wherever it comes to rest.
                self.axes[a].reference = None;
            }
        }
    }

    fn stop_code(&mut self, a: usize) -> u8 {
        if lock(&self.plant).is_moving(a) {
            return SC_RUNNING;
        }
        match self.axes[a].stop_code {
            SC_RUNNING => SC_DONE,
            c => c,
        }
    }

    /// `TS`: bit 7 moving, bit 5 motor off, bits 3 and 2 set while the
    /// forward and reverse limit switches are inactive (the emulator has
    /// none).
    fn status_byte(&mut self, a: usize) -> u8 {
        let moving = lock(&self.plant).is_moving(a);
        (if moving { 0x80 } else { 0 }) | (if self.axes[a].servo_on { 0 } else { 0x20 }) | 0x0c
    }

    fn record(&mut self, axes: &[usize]) -> Vec<u8> {
        let mut sorted = axes.to_vec();
        sorted.sort_unstable();
        let length = AXES_OFFSET + AXIS_BLOCK * sorted.len();
        let mut r = vec![0u8; length];
        let mut plant = lock(&self.plant);
        let (ticks, positions) = plant.snapshot(&sorted);
        r[0] = 0x80;
        r[1] = sorted.iter().fold(0u8, |m, &a| m | (1 << a));
        r[2..4].copy_from_slice(&(length as u16).to_le_bytes());
        r[4..6].copy_from_slice(&((ticks % 65_536) as u16).to_le_bytes());
        for (k, &a) in sorted.iter().enumerate() {
            let position = positions[k];
            let moving = plant.is_moving(a);
            let ax = &mut self.axes[a];
            let velocity = match ax.last_record {
                Some((p, t)) if ticks > t => (position - p) as f64 / ((ticks - t) as f64 * 1e-3),
                _ => 0.0,
            };
            ax.last_record = Some((position, ticks));
            let status: u16 =
                (if moving { 0x8000 } else { 0 }) | (if ax.servo_on { 0 } else { 0x0001 });
            let stop_code = if moving {
                SC_RUNNING
            } else if ax.stop_code == SC_RUNNING {
                SC_DONE
            } else {
                ax.stop_code
            };
            let reference = if moving {
                position
            } else {
                ax.reference.unwrap_or(position)
            };
            let clamp = |v: i64| v.clamp(COUNTS_MIN, COUNTS_MAX) as i32;
            let b = &mut r[AXES_OFFSET + k * AXIS_BLOCK..AXES_OFFSET + (k + 1) * AXIS_BLOCK];
            b[0..2].copy_from_slice(&status.to_le_bytes());
            b[2] = 0x0c;
            b[3] = stop_code;
            b[4..8].copy_from_slice(&clamp(reference).to_le_bytes());
            b[8..12].copy_from_slice(&clamp(position).to_le_bytes());
            b[12..16].copy_from_slice(&clamp(reference - position).to_le_bytes());
            b[16..20].copy_from_slice(&clamp(position).to_le_bytes());
            b[20..24].copy_from_slice(&clamp(velocity.round() as i64).to_le_bytes());
            // Torque, analog input, halls, reserved and user variable stay 0.
        }
        r
    }

    fn message(&mut self, args: &str) -> Result<String, u8> {
        if args.is_empty() {
            return Err(E_UNRECOGNIZED);
        }
        let mut parts = Vec::new();
        for op in split_operands(args)? {
            let op = op.trim();
            if let Some(text) = op.strip_prefix('"').and_then(|o| o.strip_suffix('"')) {
                parts.push(text.to_string());
            } else if let Some(var) = op.strip_prefix('_') {
                parts.push(format_number(self.variable(var)?));
            } else {
                parts.push(format_number(parse_value(op)?));
            }
        }
        Ok(parts.join(" "))
    }

    fn variable(&mut self, var: &str) -> Result<f64, u8> {
        match var {
            "BN" => return Ok(self.serial_number as f64),
            "TIME" => return Ok(lock(&self.plant).servo_ticks() as f64),
            _ => {}
        }
        if var.len() != 3 {
            return Err(E_UNRECOGNIZED);
        }
        let axis = self.axis_index(var[2..].chars().next().ok_or(E_UNRECOGNIZED)?)?;
        let mut plant = lock(&self.plant);
        match &var[..2] {
            "BG" => Ok(if plant.is_moving(axis) { 1.0 } else { 0.0 }),
            // The emulated axes have no dual encoder: TD reads the main one.
            "TP" | "TD" => Ok(plant.position_counts(axis) as f64),
            _ => Err(E_UNRECOGNIZED),
        }
    }
}

/// Splits MG operands at commas outside quotes.
fn split_operands(args: &str) -> Result<Vec<&str>, u8> {
    let mut out = Vec::new();
    let mut start = 0;
    let mut quoted = false;
    for (i, c) in args.char_indices() {
        match c {
            '"' => quoted = !quoted,
            ',' if !quoted => {
                out.push(&args[start..i]);
                start = i + 1;
            }
            _ => {}
        }
    }
    if quoted {
        return Err(E_UNRECOGNIZED);
    }
    out.push(&args[start..]);
    Ok(out)
}

/// Galil keeps accelerations in steps of 1024 counts/s².
fn quantize(v: i64) -> i64 {
    (((v as f64) / ACCEL_QUANTUM as f64).round() as i64 * ACCEL_QUANTUM)
        .clamp(ACCEL_QUANTUM, MAX_ACCEL)
}

/// State shared between the server handle and its thread.
struct Shared {
    shutdown: AtomicBool,
    commands: Mutex<Vec<String>>,
    log: Option<Mutex<File>>,
    controller: Mutex<Controller>,
    reply_delay: Duration,
    connections: AtomicUsize,
}

impl Shared {
    fn record(&self, cmd: &str) {
        lock(&self.commands).push(cmd.to_string());
        if let Some(f) = &self.log {
            let mut f = lock(f);
            // The log is a test aid: a full disk must not stop the emulator.
            let _ = writeln!(f, "{cmd}");
            let _ = f.flush();
        }
    }

    /// Sleeps `d`, waking early at shutdown; false when shutting down.
    fn sleep(&self, d: Duration) -> bool {
        let end = Instant::now() + d;
        loop {
            if self.shutdown.load(Ordering::SeqCst) {
                return false;
            }
            let now = Instant::now();
            if now >= end {
                return true;
            }
            std::thread::sleep((end - now).min(POLL));
        }
    }

    fn serve(&self, mut stream: TcpStream) {
        let _ = stream.set_nodelay(true);
        if stream.set_read_timeout(Some(POLL)).is_err() {
            return;
        }
        let mut line = Vec::new();
        let mut buf = [0u8; 1024];
        loop {
            if self.shutdown.load(Ordering::SeqCst) {
                return;
            }
            let n = match stream.read(&mut buf) {
                Ok(0) => return,
                Ok(n) => n,
                Err(e)
                    if matches!(
                        e.kind(),
                        ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                    ) =>
                {
                    continue
                }
                Err(_) => return,
            };
            for &b in &buf[..n] {
                if b == b'\r' || b == b'\n' {
                    let text = String::from_utf8_lossy(&line).into_owned();
                    line.clear();
                    if !self.serve_line(&mut stream, &text) {
                        return;
                    }
                } else if line.len() < MAX_LINE_BYTES {
                    line.push(b);
                } else {
                    // An endless line is no command: reject it once.
                    line.clear();
                    lock(&self.controller).error = E_UNRECOGNIZED;
                    if stream.write_all(b"?").is_err() {
                        return;
                    }
                }
            }
        }
    }

    /// Executes a line's commands; false when the connection must close.
    fn serve_line(&self, stream: &mut TcpStream, text: &str) -> bool {
        for cmd in text.split(';') {
            let cmd = cmd.trim();
            if cmd.is_empty() {
                continue;
            }
            self.record(cmd);
            let (reply, after) = lock(&self.controller).handle(cmd);
            if !self.reply_delay.is_zero() && !self.sleep(self.reply_delay) {
                return false;
            }
            if stream.write_all(&reply.bytes()).is_err() {
                return false;
            }
            if let After::Close = after {
                let _ = stream.flush();
                let _ = stream.shutdown(std::net::Shutdown::Both);
                return false;
            }
        }
        true
    }

    fn accept_loop(&self, listener: TcpListener) {
        while !self.shutdown.load(Ordering::SeqCst) {
            match listener.accept() {
                Ok((stream, _)) => {
                    if stream.set_nonblocking(false).is_ok() {
                        self.connections.fetch_add(1, Ordering::SeqCst);
                        self.serve(stream);
                    }
                }
                Err(_) => std::thread::sleep(POLL / 2),
            }
        }
    }
}

/// The emulated controller's TCP server.
///
/// ```no_run
/// # use std::sync::{Arc, Mutex};
/// # use ctcr_emulate::{galil::GalilServer, plant::{AxisPlant, Faults}};
/// # fn plant() -> Arc<Mutex<dyn AxisPlant>> { unimplemented!() }
/// let mut server = GalilServer::bind("127.0.0.1:0".parse().unwrap(), plant(), Faults::default(), None)?;
/// server.spawn()?;
/// println!("Galil emulator on {}", server.local_addr());
/// server.shutdown();
/// # Ok::<(), ctcr_emulate::galil::ServerError>(())
/// ```
pub struct GalilServer {
    listener: Option<TcpListener>,
    local_addr: SocketAddr,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for GalilServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GalilServer")
            .field("local_addr", &self.local_addr)
            .field("running", &self.thread.is_some())
            .finish()
    }
}

impl GalilServer {
    /// Binds `addr` (loopback only; port 0 picks a free port) for a
    /// controller over `plant` with `faults`; with `log`, every received
    /// command is also appended to that file, one per line. Call
    /// [`GalilServer::spawn`] to serve.
    pub fn bind(
        addr: SocketAddr,
        plant: Arc<Mutex<dyn AxisPlant>>,
        faults: Faults,
        log: Option<PathBuf>,
    ) -> Result<GalilServer, ServerError> {
        Self::bind_with(addr, plant, faults, log, ServerOptions::default())
    }

    /// [`GalilServer::bind`] with [`ServerOptions`].
    pub fn bind_with(
        addr: SocketAddr,
        plant: Arc<Mutex<dyn AxisPlant>>,
        faults: Faults,
        log: Option<PathBuf>,
        options: ServerOptions,
    ) -> Result<GalilServer, ServerError> {
        if !addr.ip().is_loopback() && !options.allow_non_loopback {
            return Err(ServerError::NonLoopback(addr));
        }
        let axes = lock(&plant).axes();
        if !(1..=8).contains(&axes) {
            return Err(ServerError::Axes(axes));
        }
        if !(faults.reply_delay_s.is_finite() && faults.reply_delay_s >= 0.0) {
            return Err(ServerError::Io {
                what: format!("delay replies by {} s", faults.reply_delay_s),
                source: std::io::Error::new(ErrorKind::InvalidInput, "not a duration"),
            });
        }
        let log = match log {
            Some(path) => Some(Mutex::new(
                OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(&path)
                    .map_err(|source| ServerError::Io {
                        what: format!("open the command log {}", path.display()),
                        source,
                    })?,
            )),
            None => None,
        };
        let io = |what: &str| {
            let what = what.to_string();
            move |source| ServerError::Io { what, source }
        };
        let listener = TcpListener::bind(addr).map_err(io(&format!("listen on {addr}")))?;
        let local_addr = listener
            .local_addr()
            .map_err(io("read the bound address"))?;
        listener
            .set_nonblocking(true)
            .map_err(io("make the listener non-blocking"))?;
        let reply_delay = Duration::from_secs_f64(faults.reply_delay_s);
        let controller = Controller {
            plant,
            axes: vec![Axis::default(); axes],
            error: 0,
            serial_number: options.serial_number,
            faults,
            bg_count: 0,
            after_first_bg: 0,
        };
        Ok(GalilServer {
            listener: Some(listener),
            local_addr,
            shared: Arc::new(Shared {
                shutdown: AtomicBool::new(false),
                commands: Mutex::new(Vec::new()),
                log,
                controller: Mutex::new(controller),
                reply_delay,
                connections: AtomicUsize::new(0),
            }),
            thread: None,
        })
    }

    /// The address the server listens on.
    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }

    /// Starts the accept loop on a thread: one client at a time, then the
    /// next. Calling it again while running does nothing.
    pub fn spawn(&mut self) -> Result<(), ServerError> {
        let Some(listener) = self.listener.take() else {
            return Ok(());
        };
        let shared = Arc::clone(&self.shared);
        let handle = std::thread::Builder::new()
            .name("galil-emulator".into())
            .spawn(move || shared.accept_loop(listener))
            .map_err(|source| ServerError::Io {
                what: "start the server thread".into(),
                source,
            })?;
        self.thread = Some(handle);
        Ok(())
    }

    /// Stops serving (closing the client's connection) and joins the thread.
    pub fn shutdown(&mut self) {
        self.shared.shutdown.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        self.listener = None;
    }

    /// Every command received so far, in order (one per `;`-separated
    /// command, without terminators).
    pub fn commands(&self) -> Vec<String> {
        lock(&self.shared.commands).clone()
    }

    /// Connections accepted so far.
    pub fn connections(&self) -> usize {
        self.shared.connections.load(Ordering::SeqCst)
    }
}

impl Drop for GalilServer {
    fn drop(&mut self) {
        self.shutdown();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mg_operands_split_outside_quotes() {
        assert_eq!(
            split_operands("\"a,b\",_BN").unwrap(),
            vec!["\"a,b\"", "_BN"]
        );
        assert!(split_operands("\"open").is_err());
    }

    #[test]
    fn accelerations_round_to_1024_steps() {
        assert_eq!(quantize(1500), 1024);
        assert_eq!(quantize(1600), 2048);
        assert_eq!(quantize(256_000), 256_000);
    }

    #[test]
    fn numbers_print_in_mg_format() {
        assert_eq!(format_number(1.0), " 1.0000");
        assert_eq!(format_number(-2.5), "-2.5000");
    }
}
