//! Drivers for the reference bench's hardware behind the `ctcr-devices`
//! traits: the Galil DMC-40x0 motion controller over TCP ([`galil`]), the
//! NDI Aurora tracker over serial ([`aurora`]), microcontrollers streaming
//! text lines ([`serial_lines`]), and Linux-native MCP3008 ([`mcp3008`]) and
//! TLE493D ([`tle493d`]) readers.
//!
//! Every stream is stamped on the host clock through
//! [`ctcr_devices::ClockSync`] from the device's own counter.

pub mod aurora;
pub mod galil;
pub mod mcp3008;
pub mod polled;
pub mod serial_lines;
mod stream;
#[cfg(feature = "testing")]
pub mod testing;
pub mod tle493d;
