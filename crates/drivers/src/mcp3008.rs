//! Microchip MCP3008 (8-channel 10-bit SAR ADC, SPI) reading the inductive
//! sensor's voltage, on Linux through spidev (`driver = "mcp3008"`).
//!
//! Framing (MCP3004/3008 datasheet, "SPI communication using 8-bit
//! segments", SPI mode 0,0): the host clocks out three bytes
//! `[0x01, 0x80 | ch << 4, 0x00]` — the start bit, then SGL/DIFF = 1
//! (single-ended) and the channel D2..D0, then don't-cares. The reply's
//! second byte carries the null bit (bit 2, always 0) and B9..B8 (bits
//! 1..0); the third byte B7..B0. So `code = ((rx[1] & 3) << 8) | rx[2]`
//! and `volts = code · Vref / 1024`.
//!
//! The null bit is checked: a MISO line that floats high (no chip, wrong
//! chip select) reads all ones and is reported instead of becoming code
//! 1023. A line stuck low is indistinguishable from 0 V.

use ctcr_devices::{DeviceError, SensorSample};
use ctcr_sensors::{SensorDefaults, SensorKind};
use embedded_hal::spi::SpiDevice;
use linux_embedded_hal::spidev::{SpiModeFlags, SpidevOptions};
use linux_embedded_hal::SpidevDevice;
use serde::{Deserialize, Serialize};

use crate::polled::{unix_clock, HostClock, Poll, PollTiming, PolledDevice, PolledSensor};

/// The `driver` value in `bench.toml`.
pub const DRIVER: &str = "mcp3008";

/// Full-scale code count of the 10-bit converter: volts = code · Vref / 1024.
pub const CODES: f64 = ctcr_sensors::MCP3008_CODES;

/// The null bit in the second reply byte (must read 0).
const NULL_BIT: u8 = 0x04;

/// `[sensor]` table of `bench.toml` for `driver = "mcp3008"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mcp3008Config {
    /// Must be `"mcp3008"`.
    pub driver: String,
    /// spidev node of the chip select the MCP3008 is on (`spi`).
    #[serde(default = "default_spi")]
    pub spi: String,
    /// Single-ended input 0-7 the sensor is wired to (`channel`).
    #[serde(default)]
    pub channel: u8,
    /// Reference voltage on VREF (V) (`vref_v`).
    #[serde(default = "default_vref_v")]
    pub vref_v: f64,
    /// SPI clock (Hz) (`spi_hz`); the MCP3008 allows 1.35 MHz at 2.7 V,
    /// 3.6 MHz at 5 V.
    #[serde(default = "default_spi_hz")]
    pub spi_hz: u32,
    /// Poll period (s) (`period_s`).
    #[serde(default = "default_period_s")]
    pub period_s: f64,
    /// No valid sample for this long ends the stream (s) (`timeout_s`).
    #[serde(default = "default_timeout_s")]
    pub timeout_s: f64,
}

fn default_spi() -> String {
    "/dev/spidev0.0".to_string()
}
fn default_vref_v() -> f64 {
    ctcr_sensors::MCP3008_FULL_SCALE_V
}
fn default_spi_hz() -> u32 {
    1_000_000
}
fn default_period_s() -> f64 {
    SensorDefaults::for_kind(SensorKind::Inductive).period_s
}
fn default_timeout_s() -> f64 {
    ctcr_devices::SENSOR_STREAM_TIMEOUT_S
}

impl Default for Mcp3008Config {
    fn default() -> Self {
        Self {
            driver: DRIVER.to_string(),
            spi: default_spi(),
            channel: 0,
            vref_v: default_vref_v(),
            spi_hz: default_spi_hz(),
            period_s: default_period_s(),
            timeout_s: default_timeout_s(),
        }
    }
}

/// What can go wrong talking to an MCP3008.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Mcp3008Error {
    /// Only inputs 0-7 exist.
    #[error("channel {0} does not exist: the MCP3008 has channels 0-7")]
    Channel(u8),
    /// Vref must be a positive voltage.
    #[error("vref_v = {0} is not a positive voltage: set the voltage on the VREF pin")]
    Vref(f64),
    /// The reply's null bit was 1.
    #[error("reply {0:02x?} has the null bit set: MISO floats high (no MCP3008 on this chip select, or MISO not wired)")]
    NullBit([u8; 3]),
    /// The SPI transfer failed.
    #[error("SPI transfer failed: {0}")]
    Bus(String),
}

/// The three bytes that request a single-ended conversion of `channel`.
pub fn command(channel: u8) -> Result<[u8; 3], Mcp3008Error> {
    if channel > 7 {
        return Err(Mcp3008Error::Channel(channel));
    }
    Ok([0x01, 0x80 | (channel << 4), 0x00])
}

/// The 10-bit code in a reply, after checking its null bit.
pub fn decode(rx: [u8; 3]) -> Result<u16, Mcp3008Error> {
    if rx[1] & NULL_BIT != 0 {
        return Err(Mcp3008Error::NullBit(rx));
    }
    Ok((u16::from(rx[1] & 0x03) << 8) | u16::from(rx[2]))
}

/// The input voltage of a code: `code · vref_v / 1024`.
pub fn code_to_volts(code: u16, vref_v: f64) -> f64 {
    f64::from(code) * vref_v / CODES
}

/// An MCP3008 on any `embedded-hal` 1.0 SPI device, reading one channel.
pub struct Mcp3008<SPI> {
    spi: SPI,
    channel: u8,
    vref_v: f64,
    label: String,
}

impl<SPI: SpiDevice> Mcp3008<SPI> {
    /// Reads `channel` (0-7) against a reference of `vref_v`; `label`
    /// names the bus in errors (e.g. the spidev path).
    pub fn new(spi: SPI, channel: u8, vref_v: f64, label: &str) -> Result<Self, Mcp3008Error> {
        command(channel)?;
        if !(vref_v.is_finite() && vref_v > 0.0) {
            return Err(Mcp3008Error::Vref(vref_v));
        }
        Ok(Self {
            spi,
            channel,
            vref_v,
            label: label.to_string(),
        })
    }

    /// One conversion: the 10-bit code.
    pub fn read_code(&mut self) -> Result<u16, Mcp3008Error> {
        let mut buf = command(self.channel)?;
        self.spi
            .transfer_in_place(&mut buf)
            .map_err(|e| Mcp3008Error::Bus(format!("{e:?}")))?;
        decode(buf)
    }

    /// One conversion in volts.
    pub fn read_volts(&mut self) -> Result<f64, Mcp3008Error> {
        Ok(code_to_volts(self.read_code()?, self.vref_v))
    }

    /// The channel read.
    pub fn channel(&self) -> u8 {
        self.channel
    }

    /// Gives the SPI device back.
    pub fn into_inner(self) -> SPI {
        self.spi
    }
}

impl<SPI: SpiDevice + Send + 'static> PolledDevice for Mcp3008<SPI> {
    fn describe(&self) -> String {
        format!("MCP3008 on {} channel {}", self.label, self.channel)
    }

    /// Stamps the conversion at the transfer's midpoint: the chip samples
    /// the input during the second byte of a microsecond-long transfer.
    fn poll(&mut self, clock: &HostClock) -> Result<Poll, DeviceError> {
        let t0 = clock();
        let result = self.read_code();
        let t1 = clock();
        match result {
            Ok(code) => Ok(Poll::Sample(SensorSample {
                time_s: 0.5 * (t0 + t1),
                values: vec![code_to_volts(code, self.vref_v)],
            })),
            Err(e @ Mcp3008Error::NullBit(_)) => Ok(Poll::Skipped(e.to_string())),
            Err(e) => Err(DeviceError::Other {
                device: self.describe(),
                detail: e.to_string(),
            }),
        }
    }
}

/// The inductive sensor on an MCP3008 channel, polled from a thread.
pub type Mcp3008Sensor<SPI = SpidevDevice> = PolledSensor<Mcp3008<SPI>>;

/// Builds the polled sensor over an already opened SPI device (tests use
/// a fake one); column `value` in volts.
pub fn sensor_on<SPI: SpiDevice + Send + 'static>(
    spi: SPI,
    cfg: &Mcp3008Config,
    clock: HostClock,
) -> Result<Mcp3008Sensor<SPI>, DeviceError> {
    let device = describe_config(cfg);
    if cfg.driver != DRIVER {
        return Err(DeviceError::Other {
            device,
            detail: format!("driver = \"{}\" is not \"{DRIVER}\"", cfg.driver),
        });
    }
    let adc =
        Mcp3008::new(spi, cfg.channel, cfg.vref_v, &cfg.spi).map_err(|e| DeviceError::Other {
            device: device.clone(),
            detail: e.to_string(),
        })?;
    PolledSensor::new(
        adc,
        SensorKind::Inductive,
        vec!["value"],
        PollTiming {
            period_s: cfg.period_s,
            timeout_s: cfg.timeout_s,
        },
        clock,
    )
}

fn describe_config(cfg: &Mcp3008Config) -> String {
    format!("MCP3008 on {} channel {}", cfg.spi, cfg.channel)
}

/// Opens the spidev node in SPI mode 0 at `spi_hz` and builds the sensor,
/// stamped on the Unix-epoch clock.
pub fn open(cfg: &Mcp3008Config) -> Result<Mcp3008Sensor, DeviceError> {
    open_with_clock(cfg, unix_clock())
}

/// [`open`] with an injected host clock.
pub fn open_with_clock(
    cfg: &Mcp3008Config,
    clock: HostClock,
) -> Result<Mcp3008Sensor, DeviceError> {
    let device = describe_config(cfg);
    let mut spi = SpidevDevice::open(&cfg.spi).map_err(|e| DeviceError::Other {
        device: device.clone(),
        detail: format!(
            "cannot open {}: {} (enable SPI, check the path and that you may access it)",
            cfg.spi,
            e.inner()
        ),
    })?;
    let options = SpidevOptions::new()
        .bits_per_word(8)
        .max_speed_hz(cfg.spi_hz)
        .mode(SpiModeFlags::SPI_MODE_0)
        .build();
    spi.configure(&options).map_err(|e| DeviceError::Other {
        device: device.clone(),
        detail: format!(
            "cannot set SPI mode 0 at {} Hz on {}: {e}",
            cfg.spi_hz, cfg.spi
        ),
    })?;
    sensor_on(spi, cfg, clock)
}
