//! The NDI Combined API wire format as the Aurora speaks it over serial:
//! CRC-16, command and reply framing, the `ERRORxx` codes, the `PHSR` and
//! `PHINF` text replies and the binary `BX` reply.
//!
//! Everything here is pure (bytes in, values out) so that the framing can be
//! tested without a port, and so that fakes and emulators can build replies
//! with the same CRC.

/// The Aurora's nominal frame rate (Hz). Frame numbers are used as device
/// ticks at this rate; the clock fit's rate absorbs any difference.
pub const NOMINAL_FRAME_HZ: f64 = 40.0;

/// First two bytes of every binary reply (`0xA5C4` little-endian).
pub const BX_START: [u8; 2] = [0xC4, 0xA5];

/// `BX` reply option `0x0001`: transforms and status.
pub const BX_TRANSFORMS: u16 = 0x0001;
/// `BX` reply option `0x0800`: also report tools that would normally be
/// reported missing (out of volume), flagged in the port status.
pub const BX_NOT_NORMALLY_REPORTED: u16 = 0x0800;

/// Port status bit: a tool is plugged into the port.
pub const PORT_OCCUPIED: u32 = 0x0001;
/// Port status bit: the port handle is initialised (`PINIT`).
pub const PORT_INITIALIZED: u32 = 0x0010;
/// Port status bit: the port handle is enabled for tracking (`PENA`).
pub const PORT_ENABLED: u32 = 0x0020;
/// Port status bit: the tool is out of the characterised volume.
pub const PORT_OUT_OF_VOLUME: u32 = 0x0040;
/// Port status bit: the tool is partially out of the volume.
pub const PORT_PARTIALLY_IN_VOLUME: u32 = 0x0080;

/// CRC-16/ARC (polynomial x¹⁶+x¹⁵+x²+1, reflected as 0xA001, initial value
/// 0, no final xor), the checksum of every NDI command and reply.
///
/// ```
/// use ctcr_drivers::aurora::protocol::crc16;
/// assert_eq!(crc16(b"RESET"), 0xBE6F);
/// ```
pub fn crc16(data: &[u8]) -> u16 {
    let mut crc: u16 = 0;
    for &b in data {
        crc ^= u16::from(b);
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xA001
            } else {
                crc >> 1
            };
        }
    }
    crc
}

/// Frames a command for the wire: `CMD:args` followed by the CRC of those
/// characters as 4 upper-case hex digits and a carriage return.
pub fn frame_command(command: &str) -> Vec<u8> {
    frame_text(command)
}

/// Frames a text reply the way the tracker sends it: payload, its CRC as 4
/// upper-case hex digits, carriage return (for fakes and emulators).
pub fn frame_text(payload: &str) -> Vec<u8> {
    let mut out = Vec::with_capacity(payload.len() + 5);
    out.extend_from_slice(payload.as_bytes());
    out.extend_from_slice(format!("{:04X}", crc16(payload.as_bytes())).as_bytes());
    out.push(b'\r');
    out
}

/// Frames a binary reply: start bytes, body length (u16 LE), the CRC of
/// those four bytes (u16 LE), the body and the body's CRC (u16 LE).
pub fn frame_binary(body: &[u8]) -> Vec<u8> {
    let len = u16::try_from(body.len()).unwrap_or(u16::MAX);
    let mut out = Vec::with_capacity(body.len() + 8);
    out.extend_from_slice(&BX_START);
    out.extend_from_slice(&len.to_le_bytes());
    let header_crc = crc16(&out);
    out.extend_from_slice(&header_crc.to_le_bytes());
    out.extend_from_slice(&body[..usize::from(len)]);
    out.extend_from_slice(&crc16(&body[..usize::from(len)]).to_le_bytes());
    out
}

/// Checks a text reply line (without its carriage return): the last four
/// characters must be the CRC of the rest, in hex. Returns the payload.
pub fn check_text_reply(line: &[u8]) -> Result<&str, String> {
    if line.len() < 4 {
        return Err(format!(
            "reply {:?} is shorter than its 4-digit CRC",
            printable(line)
        ));
    }
    let (payload, crc_hex) = line.split_at(line.len() - 4);
    let crc_text = std::str::from_utf8(crc_hex)
        .ok()
        .and_then(|s| u16::from_str_radix(s, 16).ok())
        .ok_or_else(|| {
            format!(
                "reply {:?} does not end in a 4-digit hex CRC",
                printable(line)
            )
        })?;
    let computed = crc16(payload);
    if computed != crc_text {
        return Err(format!(
            "reply {:?} has CRC {crc_text:04X} but its payload's CRC is {computed:04X}",
            printable(line)
        ));
    }
    let text = std::str::from_utf8(payload)
        .map_err(|_| format!("reply {:?} is not ASCII text", printable(line)))?;
    if !text
        .bytes()
        .all(|b| b == b'\n' || (b' '..=b'~').contains(&b))
    {
        return Err(format!("reply {:?} is not ASCII text", printable(line)));
    }
    Ok(text)
}

/// The error code of an `ERRORxx` reply payload, if it is one.
pub fn error_code(payload: &str) -> Option<Result<u8, String>> {
    let rest = payload.strip_prefix("ERROR")?;
    Some(
        rest.get(..2)
            .and_then(|h| u8::from_str_radix(h, 16).ok())
            .filter(|_| rest.len() == 2)
            .ok_or_else(|| format!("malformed error reply {payload:?}")),
    )
}

/// What an NDI error code means (NDI Combined API error table).
pub fn error_meaning(code: u8) -> &'static str {
    match code {
        0x01 => "invalid command",
        0x02 => "command too long",
        0x03 => "command too short",
        0x04 => "invalid CRC calculated for command",
        0x05 => "time-out on command execution",
        0x06 => "unable to set up new communication parameters",
        0x07 => "incorrect number of command parameters",
        0x08 => "invalid port handle selected",
        0x09 => "invalid tracking priority selected (must be S, D or B)",
        0x0A => "invalid LED selected",
        0x0B => "invalid LED state selected",
        0x0C => "command is invalid while in the current mode (setup vs tracking)",
        0x0D => "no tool assigned to the selected port handle",
        0x0E => "selected port handle not initialized",
        0x0F => "selected port handle not enabled",
        0x10 => "system not initialized (send INIT first)",
        0x11 => "unable to stop tracking",
        0x12 => "unable to start tracking",
        0x13 => "unable to initialize the tool in the port (check the tool and its cable)",
        0x14 => "invalid field generator characterization parameters",
        0x15 => "unable to initialize the system",
        0x19 => "unable to read the firmware version",
        0x1A => "internal system error",
        0x23 => "command parameter out of range",
        0x28 => "too many tools enabled",
        0x2A => "no memory available (heap full)",
        0x2B => "requested port handle has not been allocated",
        0x2C => "requested port handle has become unoccupied (tool unplugged?)",
        0x2D => "all port handles have been allocated",
        0x2F => "invalid port description",
        0x30 => "requested port is already assigned a port handle",
        0x32 => "invalid operation for the device on this port handle",
        0x33 => "feature not available",
        0x42 => "device not present",
        _ => "unrecognised NDI error code",
    }
}

/// One entry of a `PHSR` reply: a port handle and its 3-hex-digit status.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PhsrEntry {
    /// The port handle (e.g. 0x0A).
    pub handle: u8,
    /// Port handle status bits (occupied, initialised, enabled, ...).
    pub status: u16,
}

/// Parses a `PHSR` reply: 2 hex digits of handle count, then per handle 2 hex
/// digits of handle and 3 of status.
pub fn parse_phsr(payload: &str) -> Result<Vec<PhsrEntry>, String> {
    let bad = || format!("PHSR reply {payload:?} is not 'nn' + nn×'hhsss' in hex");
    let n = payload
        .get(..2)
        .and_then(|h| usize::from_str_radix(h, 16).ok())
        .ok_or_else(bad)?;
    if payload.len() != 2 + 5 * n {
        return Err(bad());
    }
    (0..n)
        .map(|i| {
            let at = 2 + 5 * i;
            let handle = payload
                .get(at..at + 2)
                .and_then(|h| u8::from_str_radix(h, 16).ok())
                .ok_or_else(bad)?;
            let status = payload
                .get(at + 2..at + 5)
                .and_then(|h| u16::from_str_radix(h, 16).ok())
                .ok_or_else(bad)?;
            Ok(PhsrEntry { handle, status })
        })
        .collect()
}

/// The basic tool information of a `PHINF:hh0001` reply (33 characters).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PhinfBasic {
    /// Tool type (8 characters).
    pub tool_type: String,
    /// Manufacturer ID (12 characters, trimmed).
    pub manufacturer: String,
    /// Tool revision (3 characters).
    pub revision: String,
    /// Serial number (8 characters, trimmed).
    pub serial_number: String,
    /// Port status (2 hex digits).
    pub port_status: u8,
}

/// Parses a `PHINF:hh0001` reply: tool type (8), manufacturer (12), revision
/// (3), serial number (8), port status (2 hex); `UNOCCUPIED` for an empty
/// port is an error.
pub fn parse_phinf_basic(payload: &str) -> Result<PhinfBasic, String> {
    if payload.starts_with("UNOCCUPIED") {
        return Err("the port handle is unoccupied (no tool plugged in)".into());
    }
    if payload.len() < 33 || !payload.is_ascii() {
        return Err(format!(
            "PHINF reply {payload:?} is shorter than the 33 characters of its basic information"
        ));
    }
    let port_status = u8::from_str_radix(&payload[31..33], 16)
        .map_err(|_| format!("PHINF reply {payload:?} has no hex port status"))?;
    Ok(PhinfBasic {
        tool_type: payload[0..8].to_string(),
        manufacturer: payload[8..20].trim().to_string(),
        revision: payload[20..23].to_string(),
        serial_number: payload[23..31].trim().to_string(),
        port_status,
    })
}

/// A handle's status byte in a `BX` reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum HandleStatus {
    /// `0x01`: a transform follows.
    Valid,
    /// `0x02`: the tool was not seen in this frame.
    Missing,
    /// `0x04`: the handle is not enabled; nothing follows.
    Disabled,
}

/// A tool's pose as the tracker reports it, in the field generator's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BxTransform {
    /// Rotation quaternion (q0, qx, qy, qz), tool frame to field generator.
    pub quat: [f64; 4],
    /// Origin of the tool in the field generator's frame (mm).
    pub translation_mm: [f64; 3],
    /// RMS error of the fit (mm).
    pub rms_error_mm: f64,
}

/// One handle's entry in a `BX` reply.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BxHandle {
    /// Port handle.
    pub handle: u8,
    /// Whether a transform was reported.
    pub status: HandleStatus,
    /// The pose, when `status` is valid.
    pub transform: Option<BxTransform>,
    /// 32-bit port status (see the `PORT_*` bits); 0 when disabled.
    pub port_status: u32,
    /// Frame number of this handle's data; `None` when disabled.
    pub frame: Option<u32>,
}

impl BxHandle {
    /// The transform if the tool was seen and is inside the volume: a tool
    /// reported "not normally reported" (out of volume) is not a measurement.
    pub fn usable_transform(&self) -> Option<BxTransform> {
        if self.port_status & PORT_OUT_OF_VOLUME != 0 {
            return None;
        }
        self.transform
    }
}

/// A parsed `BX` reply (option `0x0801`: transforms and status, tools out
/// of volume included).
#[derive(Debug, Clone, PartialEq)]
pub struct BxReply {
    /// One entry per enabled handle, in the tracker's order.
    pub handles: Vec<BxHandle>,
    /// System status bits.
    pub system_status: u16,
}

impl BxReply {
    /// The entry of `handle`, if the reply lists it.
    pub fn handle(&self, handle: u8) -> Option<&BxHandle> {
        self.handles.iter().find(|h| h.handle == handle)
    }
}

/// Parses the body of a binary `BX` reply (option 0x0001 or 0x0801), whose
/// CRC has already been checked: u8 handle count; per handle u8 handle, u8
/// status; if valid 8 × f32 (q0 qx qy qz tx ty tz error); then unless
/// disabled u32 port status and u32 frame number; finally u16 system status.
pub fn parse_bx_body(body: &[u8]) -> Result<BxReply, String> {
    let mut r = Reader { bytes: body, at: 0 };
    let count = r.u8().ok_or("empty BX body")?;
    let mut handles = Vec::with_capacity(usize::from(count));
    for i in 0..count {
        let short = || format!("BX body ends inside handle entry {} of {count}", i + 1);
        let handle = r.u8().ok_or_else(short)?;
        let status = match r.u8().ok_or_else(short)? {
            0x01 => HandleStatus::Valid,
            0x02 => HandleStatus::Missing,
            0x04 => HandleStatus::Disabled,
            other => {
                return Err(format!(
                    "BX handle 0x{handle:02X} has status 0x{other:02X} (expected 1, 2 or 4)"
                ))
            }
        };
        if status == HandleStatus::Disabled {
            handles.push(BxHandle {
                handle,
                status,
                transform: None,
                port_status: 0,
                frame: None,
            });
            continue;
        }
        let transform = if status == HandleStatus::Valid {
            let mut v = [0.0f64; 8];
            for x in v.iter_mut() {
                *x = f64::from(r.f32().ok_or_else(short)?);
            }
            Some(BxTransform {
                quat: [v[0], v[1], v[2], v[3]],
                translation_mm: [v[4], v[5], v[6]],
                rms_error_mm: v[7],
            })
        } else {
            None
        };
        let port_status = r.u32().ok_or_else(short)?;
        let frame = r.u32().ok_or_else(short)?;
        handles.push(BxHandle {
            handle,
            status,
            transform,
            port_status,
            frame: Some(frame),
        });
    }
    let system_status = r.u16().ok_or("BX body ends before the system status")?;
    if r.at != body.len() {
        return Err(format!(
            "BX body has {} bytes after the system status (unsupported reply option?)",
            body.len() - r.at
        ));
    }
    Ok(BxReply {
        handles,
        system_status,
    })
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> Option<[u8; N]> {
        let s = self.bytes.get(self.at..self.at + N)?;
        self.at += N;
        s.try_into().ok()
    }
    fn u8(&mut self) -> Option<u8> {
        self.take::<1>().map(|b| b[0])
    }
    fn u16(&mut self) -> Option<u16> {
        self.take().map(u16::from_le_bytes)
    }
    fn u32(&mut self) -> Option<u32> {
        self.take().map(u32::from_le_bytes)
    }
    fn f32(&mut self) -> Option<f32> {
        self.take().map(f32::from_le_bytes)
    }
}

/// Bytes shown in an error message: printable ASCII kept, the rest escaped,
/// at most 64 bytes.
pub(crate) fn printable(bytes: &[u8]) -> String {
    let mut s: String = bytes
        .iter()
        .take(64)
        .flat_map(|&b| std::ascii::escape_default(b))
        .map(char::from)
        .collect();
    if bytes.len() > 64 {
        s.push('…');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc16_arc_known_answers() {
        // NDI: the reset reply is "RESET" + "BE6F"; CRC-16/ARC check value.
        assert_eq!(crc16(b"RESET"), 0xBE6F);
        assert_eq!(crc16(b"123456789"), 0xBB3D);
        // ndicapi's probe sends "INIT:E3A5" and expects "OKAYA896".
        assert_eq!(crc16(b"INIT:"), 0xE3A5);
        assert_eq!(crc16(b"OKAY"), 0xA896);
    }

    #[test]
    fn binary_frame_crc_over_header_and_crc_is_the_body_crc() {
        // CRC-16/ARC of data followed by its own CRC (LE) is 0, so checking
        // the whole reply (as ndicapi does) and the body alone agree.
        let frame = frame_binary(&[1, 2, 3, 4, 5]);
        assert_eq!(crc16(&frame[..6]), 0);
        let n = frame.len();
        assert_eq!(
            crc16(&frame[..n - 2]),
            u16::from_le_bytes([frame[n - 2], frame[n - 1]])
        );
    }

    #[test]
    fn phsr_and_error_parsing() {
        let e = parse_phsr("020A0310B001").unwrap();
        assert_eq!(
            e,
            vec![
                PhsrEntry {
                    handle: 0x0A,
                    status: 0x031
                },
                PhsrEntry {
                    handle: 0x0B,
                    status: 0x001
                }
            ]
        );
        assert!(parse_phsr("020A031").is_err());
        assert_eq!(parse_phsr("00").unwrap(), vec![]);
        assert_eq!(error_code("ERROR0C"), Some(Ok(0x0C)));
        assert!(matches!(error_code("ERRORZZ"), Some(Err(_))));
        assert_eq!(error_code("OKAY"), None);
    }
}
