//! The pseudo-terminal pair the serial emulators serve on.

use serialport::{SerialPort, TTYPort};
use std::time::Duration;

/// Opens a pty pair: the master the emulator serves on, its reads giving up
/// after `read_timeout`; the slave, kept open so the pty stays up while no
/// driver has it; and the slave's path for the driver. The error is the
/// reason, for each server's own `Pty` error.
pub(crate) fn open_pair(read_timeout: Duration) -> Result<(TTYPort, TTYPort, String), String> {
    let (mut master, slave) = TTYPort::pair().map_err(|e| e.to_string())?;
    let path = slave
        .name()
        .ok_or_else(|| "the pty's slave side has no path".to_string())?;
    master
        .set_timeout(read_timeout)
        .map_err(|e| e.to_string())?;
    Ok((master, slave, path))
}
