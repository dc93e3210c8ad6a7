//! Protocol emulators for CI: the simulated bench's world served over the
//! real wire protocols, on loopback TCP and pseudo-terminals only.

pub mod aurora;
pub mod galil;
pub mod plant;
mod pty;
pub mod serial_lines;
