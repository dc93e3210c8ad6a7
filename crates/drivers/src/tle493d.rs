//! Infineon TLE493D-W2B6 3D Hall sensor on I²C, on Linux through
//! i2c-dev (`driver = "tle493d"`).
//!
//! Register map and bit positions from the Infineon TLE493D-W2B6 user
//! manual, as implemented by Infineon's XENSIV TLx493D library:
//!
//! | reg | bits |
//! |---|---|
//! | 0x00-0x03 | Bx, By, Bz, Temp bits 11..4 |
//! | 0x04 | Bx bits 3..0 (7:4), By bits 3..0 (3:0) |
//! | 0x05 | Temp bits 3..2 (7:6), ID (5:4), Bz bits 3..0 (3:0) |
//! | 0x06 diag | P (7), FF (6), CF (5), T (4), PD3 (3), PD0 (2), FRM (1:0) |
//! | 0x07-0x0F | wake-up thresholds; WA 0x0D.7, TST 0x0E.7:6, PH 0x0F.7:6 |
//! | 0x10 CONFIG | DT (7), AM (6), TRIG (5:4), X2 (3), TL_mag (2:1), CP (0) |
//! | 0x11 MOD1 | FP (7), IICadr (6:5), PR (4), CA (3), INT (2), MODE (1:0) |
//! | 0x13 MOD2 | PRD (7:5) |
//!
//! * Fields are 12-bit two's complement, 7.7 LSB/mT (15.4 LSB/mT with X2).
//!   Temperature: 10 bits, implicit two low zero bits; T = (t12 − 1180) ·
//!   0.24 K + 25 °C.
//! * Parities (all odd: the covered bits plus the parity bit hold an odd
//!   number of ones): P over registers 0x00-0x05; FP over MOD1 bits 6..0
//!   and PRD; CP over 0x07-0x0F (without WA, TST, PH) and CONFIG bits 7..1.
//!   FF and CF read 1 when the device found the fuse and configuration
//!   parities correct.
//! * A frame is valid when P is right, T = 0, FF = CF = 1, and (fast mode,
//!   or PD3 = PD0 = 1: the conversion completed).
//! * FRM counts conversions modulo 4.
//!
//! Operation. MOD1 is written with PR = 1 (one-byte read protocol: a plain
//! read returns the registers from 0x00 on), INT = 1 (no interrupt pulses),
//! CA = 0 and the IICadr matching the configured address; then all 23
//! registers are read back and CONFIG is written with its CP.
//! * `mode = "master-controlled"` (default): TRIG = 10, a conversion starts
//!   when a read has passed register 0x05. Each poll therefore reads the
//!   conversion triggered by the previous poll, and the sample is stamped
//!   at the end of that previous read; FRM must advance on every poll, or
//!   the frame is stale (the trigger was lost) and is skipped.
//! * `mode = "fast"`: the sensor converts continuously (several kHz); the
//!   sample is stamped at the read's midpoint. FRM wraps many times between
//!   polls, so a frame counts as stale only when FRM and every data
//!   register are unchanged.

use ctcr_devices::{DeviceError, SensorSample};
use ctcr_sensors::{SensorDefaults, SensorKind};
use embedded_hal::i2c::{ErrorKind, I2c};
use linux_embedded_hal::I2cdev;
use serde::{Deserialize, Serialize};

use crate::polled::{unix_clock, HostClock, Poll, PollTiming, PolledDevice, PolledSensor};

/// The `driver` value in `bench.toml`.
pub const DRIVER: &str = "tle493d";

/// Register addresses.
pub mod reg {
    /// Bx bits 11..4.
    pub const BX: u8 = 0x00;
    /// By bits 11..4.
    pub const BY: u8 = 0x01;
    /// Bz bits 11..4.
    pub const BZ: u8 = 0x02;
    /// Temperature bits 11..4.
    pub const TEMP: u8 = 0x03;
    /// Bx and By bits 3..0.
    pub const BX2: u8 = 0x04;
    /// Temperature bits 3..2, ID, Bz bits 3..0.
    pub const TEMP2: u8 = 0x05;
    /// Diagnosis: P, FF, CF, T, PD3, PD0, FRM.
    pub const DIAG: u8 = 0x06;
    /// First wake-up threshold register (XL).
    pub const WAKE_FIRST: u8 = 0x07;
    /// Configuration: DT, AM, TRIG, X2, TL_mag, CP.
    pub const CONFIG: u8 = 0x10;
    /// Mode 1: FP, IICadr, PR, CA, INT, MODE.
    pub const MOD1: u8 = 0x11;
    /// Mode 2: PRD.
    pub const MOD2: u8 = 0x13;
    /// Registers 0x00-0x16.
    pub const COUNT: usize = 23;
}

/// Bits of the diagnosis register 0x06.
pub mod diag {
    /// Bus parity.
    pub const P: u8 = 0x80;
    /// Fuse parity flag (1: fuse parity correct).
    pub const FF: u8 = 0x40;
    /// Configuration parity flag (1: configuration parity correct).
    pub const CF: u8 = 0x20;
    /// Test-mode flag (must be 0).
    pub const T: u8 = 0x10;
    /// Temperature conversion completed.
    pub const PD3: u8 = 0x08;
    /// Bx conversion completed.
    pub const PD0: u8 = 0x04;
    /// Frame counter.
    pub const FRM: u8 = 0x03;
}

/// Full-range sensitivity (LSB per mT).
pub const LSB_PER_MT: f64 = ctcr_sensors::TLE493D_LSB_PER_MT;

/// Valid 7-bit addresses and their IICadr code in MOD1.
pub const ADDRESSES: [(u8, u8); 4] = [(0x35, 0b00), (0x22, 0b01), (0x78, 0b10), (0x44, 0b11)];

/// Operating mode (MOD1 MODE bits).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// MODE = 01: one conversion per trigger (reads).
    #[default]
    MasterControlled,
    /// MODE = 11: continuous conversions.
    Fast,
}

impl Mode {
    fn bits(self) -> u8 {
        match self {
            Mode::MasterControlled => 0b01,
            Mode::Fast => 0b11,
        }
    }
}

/// `[sensor]` table of `bench.toml` for `driver = "tle493d"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tle493dConfig {
    /// Must be `"tle493d"`.
    pub driver: String,
    /// i2c-dev node of the bus (`i2c`).
    #[serde(default = "default_i2c")]
    pub i2c: String,
    /// 7-bit address: 0x35 (A0), 0x22 (A1), 0x78 (A2) or 0x44 (A3)
    /// (`address`).
    #[serde(default = "default_address")]
    pub address: u8,
    /// Poll period (s) (`period_s`).
    #[serde(default = "default_period_s")]
    pub period_s: f64,
    /// `"master-controlled"` or `"fast"` (`mode`).
    #[serde(default)]
    pub mode: Mode,
    /// X2: double sensitivity, half the range (`x2`).
    #[serde(default)]
    pub x2: bool,
    /// No valid sample for this long ends the stream (s) (`timeout_s`).
    #[serde(default = "default_timeout_s")]
    pub timeout_s: f64,
}

fn default_i2c() -> String {
    "/dev/i2c-1".to_string()
}
fn default_address() -> u8 {
    0x35
}
fn default_period_s() -> f64 {
    SensorDefaults::for_kind(SensorKind::Hall).period_s
}
fn default_timeout_s() -> f64 {
    ctcr_devices::SENSOR_STREAM_TIMEOUT_S
}

impl Default for Tle493dConfig {
    fn default() -> Self {
        Self {
            driver: DRIVER.to_string(),
            i2c: default_i2c(),
            address: default_address(),
            period_s: default_period_s(),
            mode: Mode::default(),
            x2: false,
            timeout_s: default_timeout_s(),
        }
    }
}

/// The bit that makes `ones` plus itself odd (the sensor's parity rule).
pub fn odd_parity_bit(ones: u32) -> u8 {
    u8::from(ones & 1 == 0)
}

/// The bus parity bit P the sensor should send with data registers
/// 0x00-0x05.
pub fn bus_parity_bit(data: &[u8; 6]) -> u8 {
    odd_parity_bit(data.iter().map(|b| b.count_ones()).sum())
}

/// The fuse parity bit FP for MOD1 (its FP bit ignored) and MOD2's PRD.
pub fn fuse_parity_bit(mod1: u8, mod2: u8) -> u8 {
    odd_parity_bit((mod1 & 0x7F).count_ones() + (mod2 & 0xE0).count_ones())
}

/// The configuration parity bit CP for registers 0x07-0x0F (`wake`) and
/// CONFIG (its CP bit ignored): WA (0x0D.7), TST (0x0E.7:6) and PH
/// (0x0F.7:6) are not covered.
pub fn config_parity_bit(wake: &[u8; 9], config: u8) -> u8 {
    let masks = [0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0x7F, 0x3F, 0x3F];
    let ones: u32 = wake
        .iter()
        .zip(masks)
        .map(|(b, m)| (b & m).count_ones())
        .sum();
    odd_parity_bit(ones + (config & 0xFE).count_ones())
}

/// Sign-extends a 12-bit two's complement value.
pub fn sign_extend_12(raw: u16) -> i16 {
    ((raw << 4) as i16) >> 4
}

/// The IICadr code of a 7-bit address, `None` if the sensor cannot have it.
pub fn iicadr_code(address: u8) -> Option<u8> {
    ADDRESSES
        .iter()
        .find(|(a, _)| *a == address)
        .map(|(_, code)| *code)
}

/// MOD1 for `mode` at `address` with PR = 1, CA = 0, INT = 1 and its FP
/// for MOD2 = `mod2`.
pub fn mod1_value(address: u8, mode: Mode, mod2: u8) -> Option<u8> {
    let without_fp = (iicadr_code(address)? << 5) | 0x10 | 0x04 | mode.bits();
    Some(without_fp | (fuse_parity_bit(without_fp, mod2) << 7))
}

/// CONFIG for `mode` (TRIG = 10 in master-controlled mode, 00 in fast
/// mode), temperature on, X2 as given, with its CP over `wake`.
pub fn config_value(mode: Mode, x2: bool, wake: &[u8; 9]) -> u8 {
    let trig = match mode {
        Mode::MasterControlled => 0b10 << 4,
        Mode::Fast => 0,
    };
    let without_cp = trig | if x2 { 0x08 } else { 0 };
    without_cp | config_parity_bit(wake, without_cp)
}

/// One read of registers 0x00-0x06, decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Frame {
    /// Bx, By, Bz in LSB (12-bit two's complement).
    pub b_lsb: [i16; 3],
    /// Temperature in 12-bit LSB (two low bits implicit zeros).
    pub temp_lsb: i16,
    /// The diagnosis register.
    pub diag: u8,
    /// Registers 0x00-0x06 as read.
    pub raw: [u8; 7],
}

impl Frame {
    /// Assembles the fields from registers 0x00-0x06.
    pub fn decode(raw: [u8; 7]) -> Self {
        let hi = |r: u8| u16::from(r) << 4;
        let bx = sign_extend_12(hi(raw[0]) | u16::from(raw[4] >> 4));
        let by = sign_extend_12(hi(raw[1]) | u16::from(raw[4] & 0x0F));
        let bz = sign_extend_12(hi(raw[2]) | u16::from(raw[5] & 0x0F));
        let temp = sign_extend_12(hi(raw[3]) | (u16::from(raw[5] >> 6) << 2));
        Self {
            b_lsb: [bx, by, bz],
            temp_lsb: temp,
            diag: raw[6],
            raw,
        }
    }

    /// The field (mT) at full range, or with X2.
    pub fn field_mt(&self, x2: bool) -> [f64; 3] {
        let lsb_per_mt = if x2 { 2.0 * LSB_PER_MT } else { LSB_PER_MT };
        self.b_lsb.map(|b| f64::from(b) / lsb_per_mt)
    }

    /// The die temperature (°C).
    pub fn temperature_c(&self) -> f64 {
        (f64::from(self.temp_lsb) - 1180.0) * 0.24 + 25.0
    }

    /// The frame counter FRM (0-3).
    pub fn frame_counter(&self) -> u8 {
        self.diag & diag::FRM
    }

    /// Whether P matches the data registers.
    pub fn bus_parity_ok(&self) -> bool {
        let mut data = [0u8; 6];
        data.copy_from_slice(&self.raw[..6]);
        u8::from(self.diag & diag::P != 0) == bus_parity_bit(&data)
    }

    /// The first reason this frame is not a valid measurement in `mode`
    /// (staleness aside: that needs the previous frame).
    pub fn problem(&self, mode: Mode) -> Option<FrameProblem> {
        if !self.bus_parity_ok() {
            return Some(FrameProblem::BusParity);
        }
        if self.diag & diag::T != 0 {
            return Some(FrameProblem::TestMode);
        }
        if self.diag & diag::FF == 0 {
            return Some(FrameProblem::FuseParity);
        }
        if self.diag & diag::CF == 0 {
            return Some(FrameProblem::ConfigParity);
        }
        if mode != Mode::Fast && self.diag & (diag::PD3 | diag::PD0) != diag::PD3 | diag::PD0 {
            return Some(FrameProblem::Incomplete);
        }
        None
    }
}

/// Why a frame was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameProblem {
    /// P does not match registers 0x00-0x05.
    #[error("bus parity P wrong (frame corrupted on the bus)")]
    BusParity,
    /// T = 1.
    #[error("test-mode flag T set (sensor not in normal operation)")]
    TestMode,
    /// FF = 0.
    #[error("fuse parity flag FF = 0 (MOD1/MOD2 parity wrong; power-cycle the sensor)")]
    FuseParity,
    /// CF = 0.
    #[error("configuration parity flag CF = 0 (CONFIG parity wrong)")]
    ConfigParity,
    /// PD3 or PD0 = 0 outside fast mode.
    #[error("conversion not completed (PD3/PD0 = 0)")]
    Incomplete,
    /// FRM did not advance.
    #[error("stale frame (frame counter FRM did not advance)")]
    Stale,
}

/// A TLE493D-W2B6 on any `embedded-hal` 1.0 I²C bus.
pub struct Tle493d<I2C> {
    i2c: I2C,
    address: u8,
    mode: Mode,
    x2: bool,
    label: String,
    last: Option<Frame>,
    /// End of the previous read (host s): when master-controlled mode
    /// triggered the conversion the next read returns.
    prev_read_end_s: Option<f64>,
}

impl<I2C: I2c> Tle493d<I2C> {
    /// A sensor at `address` (0x35, 0x22, 0x78 or 0x44), not yet
    /// configured; `label` names the bus in errors.
    pub fn new(i2c: I2C, address: u8, mode: Mode, x2: bool, label: &str) -> Result<Self, String> {
        if iicadr_code(address).is_none() {
            return Err(format!(
                "address 0x{address:02x} is not a TLE493D-W2B6 address: use 0x35 (A0), 0x22 (A1), 0x78 (A2) or 0x44 (A3)"
            ));
        }
        Ok(Self {
            i2c,
            address,
            mode,
            x2,
            label: label.to_string(),
            last: None,
            prev_read_end_s: None,
        })
    }

    fn describe_self(&self) -> String {
        format!("TLE493D at 0x{:02x} on {}", self.address, self.label)
    }

    fn bus_error(&self, what: &str, e: impl embedded_hal::i2c::Error) -> DeviceError {
        let device = self.describe_self();
        match e.kind() {
            ErrorKind::NoAcknowledge(_) => DeviceError::Disconnected {
                device,
                detail: format!(
                    "no acknowledge while {what} (check wiring, power and the address)"
                ),
            },
            kind => DeviceError::Other {
                device,
                detail: format!("I2C error while {what}: {kind:?}"),
            },
        }
    }

    /// Writes MOD1 and CONFIG for the configured mode and checks that the
    /// sensor accepted them (FF = CF = 1).
    pub fn configure(&mut self) -> Result<(), DeviceError> {
        // FP covers MOD2's PRD; its reset value is 0.
        let mut mod1 = mod1_value(self.address, self.mode, 0).unwrap_or_default();
        self.i2c
            .write(self.address, &[reg::MOD1, mod1])
            .map_err(|e| self.bus_error("writing MOD1", e))?;
        let mut regs = [0u8; reg::COUNT];
        self.i2c
            .read(self.address, &mut regs)
            .map_err(|e| self.bus_error("reading the registers", e))?;
        let mod2 = regs[reg::MOD2 as usize];
        let fixed = mod1_value(self.address, self.mode, mod2).unwrap_or_default();
        if fixed != mod1 {
            // PRD was not at its reset value: FP must cover it.
            mod1 = fixed;
            self.i2c
                .write(self.address, &[reg::MOD1, mod1])
                .map_err(|e| self.bus_error("writing MOD1", e))?;
        }
        let mut wake = [0u8; 9];
        let first = reg::WAKE_FIRST as usize;
        wake.copy_from_slice(&regs[first..first + 9]);
        let config = config_value(self.mode, self.x2, &wake);
        self.i2c
            .write(self.address, &[reg::CONFIG, config])
            .map_err(|e| self.bus_error("writing CONFIG", e))?;
        Ok(())
    }

    /// Reads registers 0x00-0x06.
    pub fn read_frame(&mut self) -> Result<Frame, DeviceError> {
        let mut raw = [0u8; 7];
        self.i2c
            .read(self.address, &mut raw)
            .map_err(|e| self.bus_error("reading a frame", e))?;
        Ok(Frame::decode(raw))
    }

    /// Checks `frame` against the previous accepted one and remembers it
    /// when valid.
    pub fn accept(&mut self, frame: Frame) -> Result<Frame, FrameProblem> {
        if let Some(p) = frame.problem(self.mode) {
            return Err(p);
        }
        if let Some(last) = self.last {
            let stale = match self.mode {
                Mode::MasterControlled => last.frame_counter() == frame.frame_counter(),
                Mode::Fast => last.raw == frame.raw,
            };
            if stale {
                return Err(FrameProblem::Stale);
            }
        }
        self.last = Some(frame);
        Ok(frame)
    }

    /// Gives the bus back.
    pub fn into_inner(self) -> I2C {
        self.i2c
    }
}

impl<I2C: I2c + Send + 'static> PolledDevice for Tle493d<I2C> {
    fn describe(&self) -> String {
        self.describe_self()
    }

    /// Configures the sensor, then reads once: that read must show the
    /// configuration accepted (FF = CF = 1), and in master-controlled
    /// mode it triggers the first conversion.
    fn prepare(&mut self, clock: &HostClock) -> Result<(), DeviceError> {
        self.configure()?;
        self.last = None;
        let frame = self.read_frame()?;
        self.prev_read_end_s = Some(clock());
        for (flag, what) in [
            (diag::FF, "fuse (MOD1)"),
            (diag::CF, "configuration (CONFIG)"),
        ] {
            if frame.diag & flag == 0 {
                return Err(DeviceError::Refused {
                    device: self.describe_self(),
                    command: "configure".to_string(),
                    reason: format!(
                        "the {what} parity was not accepted (diag 0x{:02x}); power-cycle the sensor and retry",
                        frame.diag
                    ),
                });
            }
        }
        // The priming frame is old data, but its counter is the reference
        // the first conversion must advance.
        if frame.problem(self.mode).is_none() {
            self.last = Some(frame);
        }
        Ok(())
    }

    fn poll(&mut self, clock: &HostClock) -> Result<Poll, DeviceError> {
        let t0 = clock();
        let frame = self.read_frame();
        let t1 = clock();
        let triggered_s = self.prev_read_end_s.replace(t1);
        let frame = frame?;
        match self.accept(frame) {
            Ok(frame) => {
                let time_s = match self.mode {
                    Mode::MasterControlled => triggered_s.unwrap_or(t0),
                    Mode::Fast => 0.5 * (t0 + t1),
                };
                Ok(Poll::Sample(SensorSample {
                    time_s,
                    values: frame.field_mt(self.x2).to_vec(),
                }))
            }
            Err(p) => Ok(Poll::Skipped(p.to_string())),
        }
    }
}

/// The Hall sensor polled from a thread.
pub type Tle493dSensor<I2C = I2cdev> = PolledSensor<Tle493d<I2C>>;

/// Builds the polled sensor over an already opened bus (tests use a mock);
/// columns `bx_mT,by_mT,bz_mT`.
pub fn sensor_on<I2C: I2c + Send + 'static>(
    i2c: I2C,
    cfg: &Tle493dConfig,
    clock: HostClock,
) -> Result<Tle493dSensor<I2C>, DeviceError> {
    let device = format!("TLE493D at 0x{:02x} on {}", cfg.address, cfg.i2c);
    if cfg.driver != DRIVER {
        return Err(DeviceError::Other {
            device,
            detail: format!("driver = \"{}\" is not \"{DRIVER}\"", cfg.driver),
        });
    }
    let sensor = Tle493d::new(i2c, cfg.address, cfg.mode, cfg.x2, &cfg.i2c)
        .map_err(|detail| DeviceError::Other { device, detail })?;
    PolledSensor::new(
        sensor,
        SensorKind::Hall,
        vec!["bx_mT", "by_mT", "bz_mT"],
        PollTiming {
            period_s: cfg.period_s,
            timeout_s: cfg.timeout_s,
        },
        clock,
    )
}

/// Opens the i2c-dev node and builds the sensor, stamped on the
/// Unix-epoch clock; the sensor is configured on `start()`.
pub fn open(cfg: &Tle493dConfig) -> Result<Tle493dSensor, DeviceError> {
    open_with_clock(cfg, unix_clock())
}

/// [`open`] with an injected host clock.
pub fn open_with_clock(
    cfg: &Tle493dConfig,
    clock: HostClock,
) -> Result<Tle493dSensor, DeviceError> {
    let bus = I2cdev::new(&cfg.i2c).map_err(|e| DeviceError::Other {
        device: format!("TLE493D at 0x{:02x} on {}", cfg.address, cfg.i2c),
        detail: format!(
            "cannot open {}: {e} (enable I2C, check the path and that you may access it)",
            cfg.i2c
        ),
    })?;
    sensor_on(bus, cfg, clock)
}
