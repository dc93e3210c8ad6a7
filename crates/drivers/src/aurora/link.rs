//! One command in flight over the serial port: write a framed command, read
//! its CRC-checked reply with a deadline. Binary replies are found by their
//! start bytes, so stray or corrupt bytes are skipped, never parsed.

use super::protocol::{self, printable, BxReply, BX_START};
use ctcr_devices::DeviceError;
use serialport::{ClearBuffer, SerialPort};
use std::io::{ErrorKind, Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How long one port read waits, so loops can check deadlines and the
/// shutdown flag in between.
const READ_SLICE: Duration = Duration::from_millis(20);
/// Longest text reply accepted (a PHSR of 255 handles is 1277 characters).
const MAX_TEXT_REPLY: usize = 4096;
/// Silence after which the rest of a corrupt reply is not awaited.
const QUIET_LINE: Duration = Duration::from_millis(60);
/// How long a stop request waits for a reply already arriving.
const STOP_GRACE: Duration = Duration::from_millis(100);

/// The reply read for one `BX` command.
#[derive(Debug)]
pub(crate) enum BxRead {
    /// A CRC-checked, parsed reply.
    Reply(BxReply),
    /// A reply whose header or body CRC did not match: dropped.
    Corrupt(String),
    /// A reply with a good CRC that is not a valid `BX` body.
    Malformed(String),
    /// No reply before the deadline.
    NoReply,
    /// The caller asked to stop while waiting.
    Stopped,
    /// The tracker refused the command, or the port failed.
    Failed(DeviceError),
}

enum Scan {
    Frame(Vec<u8>),
    Text(Vec<u8>),
    BadHeader,
    BadBody,
    NeedMore,
}

/// A serial port speaking the NDI framing.
pub(crate) struct Link {
    port: Box<dyn SerialPort>,
    rx: Vec<u8>,
    /// For error messages: "NDI Aurora on /dev/ttyUSB0".
    pub device: String,
    /// Reply timeout of setup commands.
    pub command_timeout: Duration,
    /// Bytes skipped while looking for a reply's start.
    pub garbage_bytes: u64,
}

impl Link {
    pub fn new(port: Box<dyn SerialPort>, device: String, command_timeout: Duration) -> Self {
        Self {
            port,
            rx: Vec::new(),
            device,
            command_timeout,
            garbage_bytes: 0,
        }
    }

    pub fn port(&mut self) -> &mut dyn SerialPort {
        self.port.as_mut()
    }

    /// Drops anything received so far: leftovers of an earlier, failed
    /// exchange would otherwise be taken for the next reply.
    pub fn flush_input(&mut self) {
        self.rx.clear();
        let _ = self.port.clear(ClearBuffer::Input);
    }

    fn disconnected(&self, what: &str, e: impl std::fmt::Display) -> DeviceError {
        DeviceError::Disconnected {
            device: self.device.clone(),
            detail: format!("{what}: {e}"),
        }
    }

    /// Writes a framed command after flushing the input.
    pub fn send(&mut self, command: &str) -> Result<(), DeviceError> {
        self.flush_input();
        let frame = protocol::frame_command(command);
        match self.port.write_all(&frame).and_then(|()| self.port.flush()) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == ErrorKind::TimedOut => Err(DeviceError::Timeout {
                device: self.device.clone(),
                what: format!("room in the output buffer for '{command}'"),
                waited_s: self.port.timeout().as_secs_f64(),
            }),
            Err(e) => Err(self.disconnected(&format!("writing '{command}' failed"), e)),
        }
    }

    /// Reads whatever arrives within one read slice into the buffer.
    fn fill(&mut self) -> Result<usize, DeviceError> {
        let mut buf = [0u8; 512];
        match self.port.read(&mut buf) {
            Ok(n) => {
                self.rx.extend_from_slice(&buf[..n]);
                Ok(n)
            }
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::TimedOut | ErrorKind::WouldBlock | ErrorKind::Interrupted
                ) =>
            {
                Ok(0)
            }
            Err(e) => Err(self.disconnected("reading the serial port failed", e)),
        }
    }

    /// Reads one text line (up to the carriage return, exclusive) by `deadline`.
    pub fn read_line(&mut self, command: &str, deadline: Instant) -> Result<Vec<u8>, DeviceError> {
        loop {
            if self.skip_stale_binary() {
                continue;
            }
            if self.rx.starts_with(&BX_START) {
                // A late binary reply still arriving: read on.
            } else if let Some(cr) = self.rx.iter().position(|&b| b == b'\r') {
                let line: Vec<u8> = self.rx.drain(..=cr).take(cr).collect();
                return Ok(line);
            }
            if self.rx.len() > MAX_TEXT_REPLY {
                let head = printable(&self.rx);
                self.rx.clear();
                return Err(DeviceError::Protocol {
                    device: self.device.clone(),
                    command: command.into(),
                    detail: format!(
                        "reply of over {MAX_TEXT_REPLY} bytes without a carriage return ({head})"
                    ),
                });
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(DeviceError::Timeout {
                    device: self.device.clone(),
                    what: format!("reply to '{command}'"),
                    waited_s: self.command_timeout.as_secs_f64(),
                });
            }
            self.port
                .set_timeout(READ_SLICE.min(deadline - now).max(Duration::from_millis(1)))
                .map_err(|e| self.disconnected("setting the read timeout failed", e))?;
            self.fill()?;
        }
    }

    /// Drops a binary reply at the head of the buffer (a late answer to an
    /// earlier `BX`: no text reply starts with `C4 A5`). Returns whether
    /// bytes were dropped.
    fn skip_stale_binary(&mut self) -> bool {
        if !self.rx.starts_with(&BX_START) || self.rx.len() < 6 {
            return false;
        }
        let header_crc = u16::from_le_bytes([self.rx[4], self.rx[5]]);
        let skip = if protocol::crc16(&self.rx[..4]) == header_crc {
            let total = 8 + usize::from(u16::from_le_bytes([self.rx[2], self.rx[3]]));
            if self.rx.len() < total {
                return false;
            }
            total
        } else {
            1
        };
        self.garbage_bytes += skip as u64;
        self.rx.drain(..skip);
        true
    }

    /// Checks a reply line's CRC and maps `ERRORxx` to a refusal.
    pub fn check_reply(&self, command: &str, line: &[u8]) -> Result<String, DeviceError> {
        let payload = protocol::check_text_reply(line).map_err(|detail| DeviceError::Protocol {
            device: self.device.clone(),
            command: command.into(),
            detail,
        })?;
        match protocol::error_code(payload) {
            None => Ok(payload.to_string()),
            Some(Ok(code)) => Err(DeviceError::Refused {
                device: self.device.clone(),
                command: command.into(),
                reason: format!("ERROR{code:02X}: {}", protocol::error_meaning(code)),
            }),
            Some(Err(detail)) => Err(DeviceError::Protocol {
                device: self.device.clone(),
                command: command.into(),
                detail,
            }),
        }
    }

    /// Sends a setup command and returns its reply payload (CRC checked,
    /// `ERRORxx` turned into [`DeviceError::Refused`]).
    pub fn command(&mut self, command: &str) -> Result<String, DeviceError> {
        self.send(command)?;
        let deadline = Instant::now() + self.command_timeout;
        let line = self.read_line(command, deadline)?;
        self.check_reply(command, &line)
    }

    /// Sends a command that must answer `OKAY`.
    pub fn command_okay(&mut self, command: &str) -> Result<(), DeviceError> {
        let reply = self.command(command)?;
        if reply == "OKAY" {
            Ok(())
        } else {
            Err(DeviceError::Protocol {
                device: self.device.clone(),
                command: command.into(),
                detail: format!("expected OKAY, got {:?}", printable(reply.as_bytes())),
            })
        }
    }

    /// Finds the next reply in the buffer: a binary frame (`C4 A5`) or an
    /// `ERROR` text line; bytes before it are skipped as garbage.
    fn scan(&mut self) -> Scan {
        loop {
            if let Some(found) = self.scan_once() {
                return found;
            }
        }
    }

    /// One step of [`Self::scan`]; `None` when a false start was skipped.
    fn scan_once(&mut self) -> Option<Scan> {
        let start = candidate(&self.rx);
        if start > 0 {
            self.garbage_bytes += start as u64;
            self.rx.drain(..start);
        }
        if self.rx.is_empty() {
            return Some(Scan::NeedMore);
        }
        if self.rx[0] == BX_START[0] {
            if self.rx.len() < 6 {
                return Some(Scan::NeedMore);
            }
            let header_crc = u16::from_le_bytes([self.rx[4], self.rx[5]]);
            if protocol::crc16(&self.rx[..4]) != header_crc {
                // The length cannot be trusted: skip the start byte and look
                // for the next reply boundary.
                self.rx.drain(..1);
                return Some(Scan::BadHeader);
            }
            let len = usize::from(u16::from_le_bytes([self.rx[2], self.rx[3]]));
            let total = 6 + len + 2;
            if self.rx.len() < total {
                return Some(Scan::NeedMore);
            }
            let frame: Vec<u8> = self.rx.drain(..total).collect();
            let body = &frame[6..6 + len];
            let crc = u16::from_le_bytes([frame[6 + len], frame[7 + len]]);
            if protocol::crc16(body) != crc {
                return Some(Scan::BadBody);
            }
            return Some(Scan::Frame(body.to_vec()));
        }
        // An "ERROR" line (the only text a BX may answer).
        let window = self.rx.len().min(16);
        match self.rx[..window].iter().position(|&b| b == b'\r') {
            Some(cr) => Some(Scan::Text(self.rx.drain(..=cr).take(cr).collect())),
            None if self.rx.len() >= 16 => {
                // "ERRORxxCCCC" is 11 bytes: this is no error reply.
                self.garbage_bytes += 1;
                self.rx.drain(..1);
                None
            }
            None => Some(Scan::NeedMore),
        }
    }

    /// Reads the reply to a `BX` command by `deadline`, giving up early when
    /// `stop` is set.
    pub fn read_bx(&mut self, command: &str, deadline: Instant, stop: &AtomicBool) -> BxRead {
        let mut corrupt: Option<&'static str> = None;
        let mut stopping_since: Option<Instant> = None;
        let mut last_byte_at = Instant::now();
        loop {
            match self.scan() {
                Scan::Frame(body) => {
                    return match protocol::parse_bx_body(&body) {
                        Ok(r) => BxRead::Reply(r),
                        Err(e) => BxRead::Malformed(e),
                    }
                }
                Scan::Text(line) => {
                    return match self.check_reply(command, &line) {
                        Err(e @ DeviceError::Refused { .. }) => BxRead::Failed(e),
                        Err(DeviceError::Protocol { detail, .. }) => BxRead::Corrupt(detail),
                        Err(e) => BxRead::Failed(e),
                        Ok(text) => BxRead::Malformed(format!(
                            "text reply {:?} to a binary command",
                            printable(text.as_bytes())
                        )),
                    }
                }
                Scan::BadHeader => {
                    corrupt = Some("binary reply header CRC mismatch");
                    continue;
                }
                Scan::BadBody => return BxRead::Corrupt("binary reply body CRC mismatch".into()),
                Scan::NeedMore => {
                    // After a bad header the rest of that reply is garbage;
                    // once it is consumed, or the line has gone quiet, there
                    // is nothing more to wait for.
                    if let Some(why) = corrupt {
                        if self.rx.is_empty() || last_byte_at.elapsed() > QUIET_LINE {
                            return BxRead::Corrupt(why.into());
                        }
                    }
                }
            }
            let now = Instant::now();
            if stop.load(Ordering::Relaxed) {
                // The reply to the command sent is on its way: finish it so
                // that it does not precede the next command's reply, but do
                // not wait long.
                let since = *stopping_since.get_or_insert(now);
                if now - since > STOP_GRACE {
                    return BxRead::Stopped;
                }
            }
            if now >= deadline {
                return match corrupt {
                    Some(why) => BxRead::Corrupt(why.into()),
                    None => BxRead::NoReply,
                };
            }
            if let Err(e) = self
                .port
                .set_timeout(READ_SLICE.min(deadline - now).max(Duration::from_millis(1)))
            {
                return BxRead::Failed(self.disconnected("setting the read timeout failed", e));
            }
            match self.fill() {
                Ok(0) => {}
                Ok(_) => last_byte_at = Instant::now(),
                Err(e) => return BxRead::Failed(e),
            }
        }
    }
}

/// Index of the first byte that may start a reply (`C4 A5` or `ERROR`, or
/// a prefix of either at the end of the buffer); the buffer's length if none.
fn candidate(rx: &[u8]) -> usize {
    (0..rx.len())
        .find(|&i| {
            let rest = &rx[i..];
            let bin = rest.len().min(2);
            let txt = rest.len().min(5);
            rest[..bin] == BX_START[..bin] || rest[..txt] == b"ERROR"[..txt]
        })
        .unwrap_or(rx.len())
}

#[cfg(test)]
mod tests {
    use super::candidate;

    #[test]
    fn reply_boundaries_are_start_bytes_or_error_text() {
        assert_eq!(candidate(b"xx\xC4\xA5"), 2);
        assert_eq!(candidate(b"xx\xC4"), 2);
        assert_eq!(candidate(b"xxERR"), 2);
        assert_eq!(candidate(b"xxERX\xC4\x00"), 7);
        assert_eq!(candidate(b"\xC4\x00"), 2);
    }
}
