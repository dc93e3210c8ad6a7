//! The Aurora driver against a tiny scripted fake tracker on a
//! pseudo-terminal: framing, start-up, BX parsing, corrupt-reply handling,
//! gaps and the frame mapping, each checked against the NDI Combined API
//! facts named in the test.

use ctcr_devices::{DeviceError, Sensor, SensorSample};
use ctcr_drivers::aurora::protocol::{self, crc16, HandleStatus};
use ctcr_drivers::aurora::{Aurora, AuroraConfig, HostClock, ReferenceToBase, ToolSelector};
use ctcr_drivers::testing::aurora_startup;
use serialport::{SerialPort, TTYPort};
use std::io::{Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

// ---------------------------------------------------------------- the fake

/// `TTYPort::pair` is not documented as thread-safe.
static PTY_LOCK: Mutex<()> = Mutex::new(());

type Responder = Box<dyn FnMut(&str) -> Vec<u8> + Send>;

/// A scripted tracker: reads CR-terminated commands from the master side of
/// a pty, checks each command's CRC, logs it and writes the responder's bytes.
struct Fake {
    path: String,
    slave: TTYPort,
    log: Arc<Mutex<Vec<String>>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Fake {
    fn spawn(respond: impl FnMut(&str) -> Vec<u8> + Send + 'static) -> Fake {
        Self::spawn_with_unsolicited(respond, None)
    }

    /// `unsolicited` is written every 30 ms until the first byte arrives
    /// (a tracker answering the serial break the pty cannot carry).
    fn spawn_with_unsolicited(
        respond: impl FnMut(&str) -> Vec<u8> + Send + 'static,
        unsolicited: Option<Vec<u8>>,
    ) -> Fake {
        let (mut master, slave) = {
            let _g = PTY_LOCK.lock().unwrap_or_else(|p| p.into_inner());
            TTYPort::pair().expect("pty pair")
        };
        let path = slave.name().expect("slave path");
        master.set_timeout(Duration::from_millis(30)).unwrap();
        let log = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (log2, stop2) = (log.clone(), stop.clone());
        let mut respond: Responder = Box::new(respond);
        let thread = std::thread::spawn(move || {
            let mut line = Vec::new();
            let mut heard = false;
            let mut buf = [0u8; 256];
            while !stop2.load(Ordering::Relaxed) {
                let n = match master.read(&mut buf) {
                    Ok(n) => n,
                    Err(_) => {
                        if let (false, Some(u)) = (heard, &unsolicited) {
                            let _ = master.write_all(u);
                        }
                        continue;
                    }
                };
                heard |= n > 0;
                for &b in &buf[..n] {
                    if b != b'\r' {
                        line.push(b);
                        continue;
                    }
                    let text = String::from_utf8_lossy(&line).to_string();
                    line.clear();
                    // NDI framing: "CMD:args" + CRC16 of those characters in 4 hex digits.
                    let (cmd, crc) = text.split_at(text.len().saturating_sub(4));
                    let ok = u16::from_str_radix(crc, 16).ok() == Some(crc16(cmd.as_bytes()));
                    let cmd = if ok {
                        cmd.to_string()
                    } else {
                        format!("BADCRC {text}")
                    };
                    log2.lock().unwrap().push(cmd.clone());
                    let reply = if ok {
                        respond(&cmd)
                    } else {
                        text_reply("ERROR04")
                    };
                    let _ = master.write_all(&reply);
                }
            }
        });
        Fake {
            path,
            slave,
            log,
            stop,
            thread: Some(thread),
        }
    }

    fn log(&self) -> Vec<String> {
        self.log.lock().unwrap().clone()
    }
}

impl Drop for Fake {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn text_reply(payload: &str) -> Vec<u8> {
    let mut v = payload.as_bytes().to_vec();
    v.extend(format!("{:04X}\r", crc16(payload.as_bytes())).bytes());
    v
}

/// A binary reply built by hand: C4 A5, u16 LE body length, u16 LE CRC of
/// those four bytes, body, u16 LE CRC of the body.
fn bx_frame(body: &[u8]) -> Vec<u8> {
    let mut f = vec![0xC4, 0xA5];
    f.extend((body.len() as u16).to_le_bytes());
    let h = crc16(&f);
    f.extend(h.to_le_bytes());
    f.extend(body);
    f.extend(crc16(body).to_le_bytes());
    f
}

#[derive(Clone, Copy)]
enum Entry {
    Valid {
        handle: u8,
        quat: [f32; 4],
        pos: [f32; 3],
        port: u32,
        frame: u32,
    },
    Missing {
        handle: u8,
        frame: u32,
    },
    Disabled {
        handle: u8,
    },
}

/// Port status of an occupied, initialised and enabled handle.
const PORT_OK: u32 = 0x31;

impl Entry {
    /// A handle seen in the volume with port status [`PORT_OK`].
    fn seen(handle: u8, quat: [f32; 4], pos: [f32; 3], frame: u32) -> Entry {
        Entry::Valid {
            handle,
            quat,
            pos,
            port: PORT_OK,
            frame,
        }
    }
}

/// A BX body by hand: u8 count; per handle u8 handle, u8 status (1 valid,
/// 2 missing, 4 disabled), 8 f32 if valid, u32 port status and u32 frame
/// unless disabled; u16 system status.
fn bx_body(entries: &[Entry]) -> Vec<u8> {
    let mut b = vec![entries.len() as u8];
    for e in entries {
        match *e {
            Entry::Valid {
                handle,
                quat,
                pos,
                port,
                frame,
            } => {
                b.extend([handle, 0x01]);
                for v in quat.iter().chain(&pos).chain(&[0.07f32]) {
                    b.extend(v.to_le_bytes());
                }
                b.extend(port.to_le_bytes());
                b.extend(frame.to_le_bytes());
            }
            Entry::Missing { handle, frame } => {
                b.extend([handle, 0x02]);
                b.extend(0x31u32.to_le_bytes());
                b.extend(frame.to_le_bytes());
            }
            Entry::Disabled { handle } => b.extend([handle, 0x04]),
        }
    }
    b.extend(0u16.to_le_bytes());
    b
}

const IDENTITY_Q: [f32; 4] = [1.0, 0.0, 0.0, 0.0];
/// 90° about z: (cos 45°, 0, 0, sin 45°).
const ROT_Z90_Q: [f32; 4] = [
    std::f32::consts::FRAC_1_SQRT_2,
    0.0,
    0.0,
    std::f32::consts::FRAC_1_SQRT_2,
];

/// The setup replies of a tracker with a tip coil on handle 0x0A (serial
/// TIPCOIL1) and a reference on 0x0B (REFTOOL1), where 0x0B appears only
/// after the first PINIT (as a split 5-DOF port's second handle does); BX
/// replies come from `bx(poll_index)` (0-based).
fn tracker(
    mut bx: impl FnMut(usize) -> Vec<u8> + Send + 'static,
) -> impl FnMut(&str) -> Vec<u8> + Send + 'static {
    let mut phsr02 = 0;
    let mut polls = 0;
    move |cmd: &str| match cmd {
        "INIT:" | "TSTART:" | "TSTOP:" | "PINIT:0A" | "PINIT:0B" | "PENA:0AD" | "PENA:0BD" => {
            text_reply("OKAY")
        }
        "COMM:50000" => text_reply("OKAY"),
        "VER:4" => text_reply("Fake Aurora\nFirmware 1.0"),
        "APIREV:" => text_reply("D.001.006"),
        "PHSR:01" => text_reply("00"),
        "PHSR:02" => {
            phsr02 += 1;
            match phsr02 {
                1 => text_reply("010A001"),
                2 => text_reply("010B001"),
                _ => text_reply("00"),
            }
        }
        "PHSR:03" => text_reply("020A0110B011"),
        "PHSR:04" => text_reply("020A0310B031"),
        "PHINF:0A0001" => text_reply("02000000NDI         001TIPCOIL131"),
        "PHINF:0B0001" => text_reply("01000000NDI         001REFTOOL131"),
        "BX:0801" => {
            polls += 1;
            bx(polls - 1)
        }
        _ => text_reply("ERROR01"),
    }
}

/// [`tracker`], but `command` is answered with `reply`.
fn tracker_except(
    bx: impl FnMut(usize) -> Vec<u8> + Send + 'static,
    command: &'static str,
    reply: Vec<u8>,
) -> impl FnMut(&str) -> Vec<u8> + Send + 'static {
    let mut inner = tracker(bx);
    move |cmd: &str| {
        if cmd == command {
            reply.clone()
        } else {
            inner(cmd)
        }
    }
}

fn test_clock() -> HostClock {
    let t0 = Instant::now();
    Arc::new(move || 1000.0 + t0.elapsed().as_secs_f64())
}

/// Drains a started stream every `poll` until it fails (within 3 s):
/// the samples delivered before the failure, and the failure.
fn drain_until_error(a: &mut Aurora, poll: Duration) -> (usize, DeviceError) {
    let t0 = Instant::now();
    let mut samples = 0;
    loop {
        match a.drain() {
            Ok(s) => samples += s.len(),
            Err(e) => return (samples, e),
        }
        assert!(t0.elapsed() < Duration::from_secs(3), "no error");
        std::thread::sleep(poll);
    }
}

/// The error opening a tracker whose answer to `command` is `reply`.
fn setup_error(command: &'static str, reply: Vec<u8>) -> DeviceError {
    let fake = Fake::spawn(tracker_except(|_| Vec::new(), command, reply));
    open(&fake).unwrap_err()
}

/// The driver opened on `fake` with the default test configuration.
fn open(fake: &Fake) -> Result<Aurora, DeviceError> {
    Aurora::open_with_clock(config(fake), test_clock())
}

fn config(fake: &Fake) -> AuroraConfig {
    let mut cfg = AuroraConfig::new(
        fake.path.clone(),
        ToolSelector::SerialNumber("tipcoil1".into()),
    );
    cfg.reference = Some(ToolSelector::Index(2));
    cfg.command_timeout_s = 1.0;
    cfg.timeout_s = 0.5;
    cfg.poll_period_s = 0.01;
    cfg
}

/// Drains until `n` samples arrived or `within` passed.
fn collect(a: &mut Aurora, n: usize, within: Duration) -> Vec<SensorSample> {
    let t0 = Instant::now();
    let mut out = Vec::new();
    while out.len() < n && t0.elapsed() < within {
        out.extend(a.drain().expect("drain"));
        std::thread::sleep(Duration::from_millis(10));
    }
    out
}

/// Starts the stream, collects at least `n` samples (or what comes within
/// `within`) and stops it.
fn stream(a: &mut Aurora, n: usize, within: Duration) -> Vec<SensorSample> {
    a.start().unwrap();
    let s = collect(a, n, within);
    a.stop().unwrap();
    s
}

fn assert_close(got: &[f64], want: [f64; 3], tol: f64) {
    for k in 0..3 {
        assert!(
            (got[k] - want[k]).abs() < tol,
            "component {k}: got {got:?}, want {want:?}"
        );
    }
}

// ------------------------------------------------------------------ tests

#[test]
fn crc16_arc_known_answers_reset_and_check_value() {
    // The tracker's break reply is "RESETBE6F"; CRC-16/ARC's check value
    // for "123456789" is 0xBB3D.
    assert_eq!(crc16(b"RESET"), 0xBE6F);
    assert_eq!(crc16(b"123456789"), 0xBB3D);
}

#[test]
fn commands_are_framed_as_cmd_crc_hex_cr() {
    // ndicapi's probe writes exactly "INIT:E3A5\r" and expects "OKAYA896\r".
    assert_eq!(protocol::frame_command("INIT:"), b"INIT:E3A5\r".to_vec());
    assert_eq!(protocol::check_text_reply(b"OKAYA896"), Ok("OKAY"));
    assert!(protocol::check_text_reply(b"OKAYA897").is_err());
    assert!(protocol::check_text_reply(b"OK").is_err());
    // Upper-case hex, always 4 digits.
    let f = protocol::frame_command("PHSR:02");
    let tail = std::str::from_utf8(&f[7..11]).unwrap();
    assert!(tail
        .chars()
        .all(|c| c.is_ascii_digit() || ('A'..='F').contains(&c)));
    assert_eq!(*f.last().unwrap(), b'\r');
}

#[test]
fn bx_body_parses_valid_missing_and_disabled_handles_from_hand_built_bytes() {
    let body = bx_body(&[
        Entry::seen(0x0A, [0.5, 0.5, -0.5, 0.5], [1.5, -2.25, 300.0], 77),
        Entry::Missing {
            handle: 0x0B,
            frame: 78,
        },
        Entry::Disabled { handle: 0x0C },
    ]);
    let r = protocol::parse_bx_body(&body).unwrap();
    assert_eq!(r.handles.len(), 3);
    let a = r.handles[0];
    assert_eq!(
        (a.handle, a.status, a.frame, a.port_status),
        (0x0A, HandleStatus::Valid, Some(77), 0x31)
    );
    let t = a.transform.unwrap();
    assert_eq!(t.quat, [0.5, 0.5, -0.5, 0.5]);
    assert_eq!(t.translation_mm, [1.5, -2.25, 300.0]);
    assert!((t.rms_error_mm - 0.07).abs() < 1e-6);
    let b = r.handles[1];
    assert_eq!(
        (b.status, b.transform, b.frame),
        (HandleStatus::Missing, None, Some(78))
    );
    let c = r.handles[2];
    assert_eq!(
        (c.status, c.transform, c.frame),
        (HandleStatus::Disabled, None, None)
    );
    // Truncated, unknown status byte, or trailing bytes: errors, not values.
    assert!(protocol::parse_bx_body(&body[..body.len() - 3]).is_err());
    let mut bad = body.clone();
    bad[2] = 0x03;
    assert!(protocol::parse_bx_body(&bad).is_err());
    let mut long = body.clone();
    long.push(0);
    assert!(protocol::parse_bx_body(&long).is_err());
}

#[test]
fn out_of_volume_flag_makes_a_valid_transform_unusable() {
    // BX option 0x0800 reports out-of-volume tools with port status bit 0x40.
    let body = bx_body(&[Entry::Valid {
        handle: 0x0A,
        quat: IDENTITY_Q,
        pos: [1.0, 2.0, 3.0],
        port: PORT_OK | protocol::PORT_OUT_OF_VOLUME,
        frame: 1,
    }]);
    let r = protocol::parse_bx_body(&body).unwrap();
    assert!(r.handles[0].transform.is_some());
    assert!(r.handles[0].usable_transform().is_none());
}

#[test]
fn startup_without_reset_reply_falls_back_to_init_and_sets_up_handles() {
    // BX replies list no handles here: identify() measures no frame rate.
    let fake = Fake::spawn(tracker(|_| bx_frame(&[0, 0, 0])));
    let t0 = Instant::now();
    let mut a = open(&fake).expect("open");
    // It waited for a reset reply that a pty cannot deliver.
    assert!(t0.elapsed() >= Duration::from_millis(500));
    // Nothing to free: PHSR:01 lists no handles.
    let want = aurora_startup(&[]);
    assert_eq!(
        fake.log(),
        want,
        "every command framed with a valid CRC, in order"
    );
    // COMM:50000 = 115200 8N1 without handshake; the host followed.
    assert_eq!(fake.slave.baud_rate().unwrap(), 115_200);
    // identify() tracks briefly to measure the frame rate.
    let id = a.identify().expect("identify");
    assert!(!id.reset_reply);
    assert_eq!(id.version, "Fake Aurora\nFirmware 1.0");
    assert_eq!(id.api_revision.as_deref(), Some("D.001.006"));
    assert_eq!(
        id.tool_handle, 0x0A,
        "tool chosen by serial, case-insensitively"
    );
    assert_eq!(
        id.reference_handle,
        Some(0x0B),
        "reference chosen as the 2nd enabled handle"
    );
    let serials: Vec<_> = id
        .handles
        .iter()
        .map(|h| h.serial_number.as_str())
        .collect();
    assert_eq!(serials, ["TIPCOIL1", "REFTOOL1"]);
    assert_eq!(id.handles[0].port_status, 0x31);
    assert_eq!(id.frame_rate_hz, None);
}

#[test]
fn reset_reply_to_the_break_is_recognised() {
    // A real tracker answers the break with "RESETBE6F\r".
    let fake = Fake::spawn_with_unsolicited(
        tracker(|_| bx_frame(&[0, 0, 0])),
        Some(b"RESETBE6F\r".to_vec()),
    );
    let mut a = open(&fake).expect("open");
    assert!(a.identify().unwrap().reset_reply);
    assert_eq!(fake.log()[0], "INIT:", "INIT still follows the reset");
}

#[test]
fn stream_maps_the_tool_through_the_reference_inverse_and_reference_to_base() {
    // Reference: 90° about z at (10, 20, 30) mm; tool at (10, 25, 33) in the
    // field generator's frame. Tool in the reference frame: Rzᵀ·(0, 5, 3) =
    // (5, 0, 3). reference_to_base: 90° about x, then +(100, 200, 300):
    // Rx·(5, 0, 3) = (5, −3, 0) → (105, 197, 300).
    let fake = Fake::spawn(tracker(|k| {
        bx_frame(&bx_body(&[
            Entry::seen(0x0A, IDENTITY_Q, [10.0, 25.0, 33.0], 100 + k as u32),
            Entry::seen(0x0B, ROT_Z90_Q, [10.0, 20.0, 30.0], 100 + k as u32),
        ]))
    }));
    let mut cfg = config(&fake);
    cfg.reference_to_base = ReferenceToBase {
        rotation: [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]],
        translation_mm: [100.0, 200.0, 300.0],
    };
    let mut a = Aurora::open_with_clock(cfg, test_clock()).expect("open");
    assert_eq!(a.columns(), ["x_mm", "y_mm", "z_mm"]);
    let s = stream(&mut a, 5, Duration::from_secs(3));
    assert!(s.len() >= 5, "got {} samples", s.len());
    for x in &s {
        assert_close(&x.values, [105.0, 197.0, 300.0], 1e-4);
    }
    // Host stamps increase with the frame number.
    assert!(s.windows(2).all(|w| w[1].time_s > w[0].time_s));
    assert!(s[0].time_s > 1000.0);
}

#[test]
fn without_reference_positions_are_field_generator_coordinates_mapped_to_base() {
    // Rx(90°)·(10, 25, 33) + (100, 200, 300) = (110, 167, 325).
    let fake = Fake::spawn(tracker(|k| {
        bx_frame(&bx_body(&[Entry::seen(
            0x0A,
            ROT_Z90_Q,
            [10.0, 25.0, 33.0],
            k as u32,
        )]))
    }));
    let mut cfg = config(&fake);
    cfg.reference = None;
    cfg.reference_to_base.rotation = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]];
    cfg.reference_to_base.translation_mm = [100.0, 200.0, 300.0];
    let mut a = Aurora::open_with_clock(cfg, test_clock()).expect("open");
    let s = stream(&mut a, 3, Duration::from_secs(3));
    assert!(s.len() >= 3);
    for x in &s {
        assert_close(&x.values, [110.0, 167.0, 325.0], 1e-4);
    }
}

fn good_reply(frame: u32) -> Vec<u8> {
    bx_frame(&bx_body(&[
        Entry::seen(0x0A, IDENTITY_Q, [1.0, 2.0, 3.0], frame),
        Entry::seen(0x0B, IDENTITY_Q, [0.0, 0.0, 0.0], frame),
    ]))
}

#[test]
fn corrupt_crc_replies_are_dropped_counted_and_the_next_reply_parsed() {
    // Every reply's CRCs are checked: poll 2's body CRC and poll 4's header
    // CRC are wrong; poll 6's reply is preceded by line noise. Frame k = poll k.
    let fake = Fake::spawn(tracker(|k| {
        let mut f = good_reply(k as u32);
        let n = f.len();
        match k {
            2 => f[n - 1] ^= 0xFF,
            4 => f[4] ^= 0x55,
            6 => f
                .splice(0..0, [0x00, 0x13, b'E', b'R', 0xC4, 0x00, 0x7F])
                .for_each(drop),
            _ => {}
        }
        f
    }));
    let mut a = open(&fake).expect("open");
    let s = stream(&mut a, 10, Duration::from_secs(4));
    let st = a.stats();
    assert!(s.len() >= 10);
    assert_eq!(st.corrupt_replies, 2, "{st:?}");
    assert!(st.garbage_bytes >= 7, "{st:?}");
    // Nothing corrupt was parsed into a sample.
    for x in &s {
        assert_close(&x.values, [1.0, 2.0, 3.0], 1e-6);
    }
    // Samples of polls 0, 1, 3, 5, 6, ... : 10 samples need 12 polls.
    assert!(st.replies >= 10 && st.samples as usize >= s.len());
    assert!(s.windows(2).all(|w| w[1].time_s > w[0].time_s));
}

#[test]
fn repeated_frame_numbers_are_dropped() {
    // The tracker answers BX with its latest frame: polling faster than
    // 40 Hz sees each frame several times; only the first counts.
    let fake = Fake::spawn(tracker(|k| good_reply((k / 3) as u32)));
    let mut a = open(&fake).expect("open");
    let s = stream(&mut a, 4, Duration::from_secs(3));
    let st = a.stats();
    assert!(s.len() >= 4);
    assert!(st.duplicate_frames >= 2 * (st.samples - 1), "{st:?}");
    assert!(st.samples <= st.replies.div_ceil(3), "{st:?}");
}

#[test]
fn missing_out_of_volume_or_reference_disabled_frames_are_gaps_not_samples() {
    // Frame k: k%4 = 0 valid; 1 tool missing (status 2); 2 tool valid but
    // flagged out of volume (port status 0x40); 3 reference disabled.
    let fake = Fake::spawn(tracker(|k| {
        let frame = k as u32;
        let tool_ok = Entry::seen(0x0A, IDENTITY_Q, [4.0, 5.0, 6.0], frame);
        let reference = Entry::seen(0x0B, IDENTITY_Q, [1.0, 1.0, 1.0], frame);
        let entries = match k % 4 {
            0 => [tool_ok, reference],
            1 => [
                Entry::Missing {
                    handle: 0x0A,
                    frame,
                },
                reference,
            ],
            2 => [
                Entry::Valid {
                    handle: 0x0A,
                    quat: IDENTITY_Q,
                    pos: [999.0, 999.0, 999.0],
                    port: PORT_OK | 0x40,
                    frame,
                },
                reference,
            ],
            _ => [tool_ok, Entry::Disabled { handle: 0x0B }],
        };
        bx_frame(&bx_body(&entries))
    }));
    let mut a = open(&fake).expect("open");
    let s = stream(&mut a, 4, Duration::from_secs(3));
    let st = a.stats();
    assert!(s.len() >= 4);
    for x in &s {
        assert_close(&x.values, [3.0, 4.0, 5.0], 1e-6);
    }
    assert!(
        st.gaps_missing >= 3 && st.gaps_out_of_volume >= 3 && st.gaps_reference >= 2,
        "{st:?}"
    );
    // One sample per four frames.
    let frames = st.samples + st.gaps_missing + st.gaps_out_of_volume + st.gaps_reference;
    assert!(st.samples <= frames.div_ceil(4), "{st:?}");
}

#[test]
fn no_valid_sample_for_timeout_s_is_a_timeout_naming_the_tool() {
    let fake = Fake::spawn(tracker(|k| {
        bx_frame(&bx_body(&[
            Entry::Missing {
                handle: 0x0A,
                frame: k as u32,
            },
            Entry::Missing {
                handle: 0x0B,
                frame: k as u32,
            },
        ]))
    }));
    let mut cfg = config(&fake);
    cfg.timeout_s = 0.3;
    let mut a = Aurora::open_with_clock(cfg, test_clock()).expect("open");
    a.start().unwrap();
    let t0 = Instant::now();
    let (samples, err) = drain_until_error(&mut a, Duration::from_millis(20));
    assert_eq!(samples, 0, "a missing tool gave a sample");
    assert!(t0.elapsed() >= Duration::from_millis(250));
    let msg = err.to_string();
    assert!(matches!(err, DeviceError::Timeout { .. }), "{msg}");
    assert!(msg.contains("TIPCOIL1") && msg.contains("missing"), "{msg}");
    a.stop().unwrap();
}

#[test]
fn error_reply_to_pinit_is_refused_with_its_ndi_meaning() {
    let err = setup_error("PINIT:0B", text_reply("ERROR13"));
    match &err {
        DeviceError::Refused {
            command, reason, ..
        } => {
            assert_eq!(command, "PINIT:0B");
            assert!(
                reason.contains("ERROR13") && reason.contains("unable to initialize"),
                "{reason}"
            );
        }
        other => panic!("expected Refused, got {other}"),
    }
}

#[test]
fn error_reply_to_bx_while_streaming_ends_the_stream_with_refused() {
    // ERROR0C: command invalid in the current mode (e.g. the tracker lost TSTART).
    let fake = Fake::spawn(tracker(|k| {
        if k < 3 {
            good_reply(k as u32)
        } else {
            text_reply("ERROR0C")
        }
    }));
    let mut a = open(&fake).expect("open");
    a.start().unwrap();
    let (samples, err) = drain_until_error(&mut a, Duration::from_millis(10));
    assert_eq!(samples, 3, "samples before the failure are delivered");
    assert!(err.to_string().contains("current mode"), "{err}");
    assert!(matches!(err, DeviceError::Refused { .. }));
    a.stop().unwrap();
}

#[test]
fn garbage_or_silence_in_setup_are_protocol_and_timeout_errors() {
    // A reply whose CRC does not match is garbage, not a version string.
    let err = setup_error("VER:4", b"Fake Aurora0000\r".to_vec());
    assert!(
        matches!(err, DeviceError::Protocol { ref command, .. } if command == "VER:4"),
        "{err}"
    );
    // No answer at all: a timeout, bounded by command_timeout_s.
    let fake = Fake::spawn(|_| Vec::new());
    let mut cfg = config(&fake);
    cfg.command_timeout_s = 0.2;
    let t0 = Instant::now();
    let err = Aurora::open_with_clock(cfg, test_clock()).unwrap_err();
    assert!(matches!(err, DeviceError::Timeout { .. }), "{err}");
    assert!(t0.elapsed() < Duration::from_secs(3));
}

#[test]
fn stop_sends_tstop_and_joins_the_poll_thread() {
    let fake = Fake::spawn(tracker(|k| good_reply(k as u32)));
    let mut a = open(&fake).expect("open");
    a.start().unwrap();
    assert!(!collect(&mut a, 2, Duration::from_secs(3)).is_empty());
    a.stop().unwrap();
    let log = fake.log();
    assert_eq!(log.last().map(String::as_str), Some("TSTOP:"));
    let n = log.len();
    std::thread::sleep(Duration::from_millis(100));
    assert_eq!(fake.log().len(), n, "no BX after stop: the thread is gone");
    // Dropping a streaming driver stops it too.
    a.start().unwrap();
    std::thread::sleep(Duration::from_millis(50));
    drop(a);
    assert_eq!(fake.log().last().map(String::as_str), Some("TSTOP:"));
}

#[test]
fn config_reads_the_bench_toml_sensor_table() {
    let cfg: AuroraConfig = toml::from_str(
        r#"
        driver = "ndi-aurora"
        port = "/dev/ttyUSB0"
        tool = 1
        reference = "REFTOOL1"
        reference_to_base = { rotation = [[0, -1, 0], [1, 0, 0], [0, 0, 1]], translation_mm = [1, 2, 3] }
        "#,
    )
    .unwrap();
    assert_eq!(cfg.tool, ToolSelector::Index(1));
    assert_eq!(
        cfg.reference,
        Some(ToolSelector::SerialNumber("REFTOOL1".into()))
    );
    assert_eq!(cfg.baud, 115_200);
    assert_eq!(cfg.timeout_s, 1.0);
    assert_eq!(cfg.poll_period_s, 0.02);
    assert_eq!(cfg.reference_to_base.translation_mm, [1.0, 2.0, 3.0]);
    assert_eq!(cfg.problem(), None);
    // Defaults: identity, no reference.
    let cfg: AuroraConfig = toml::from_str("port = \"/dev/ttyUSB1\"\ntool = \"TIPCOIL1\"").unwrap();
    assert_eq!(cfg.reference_to_base, ReferenceToBase::default());
    assert_eq!(
        cfg.reference_to_base.apply([1.0, 2.0, 3.0]),
        [1.0, 2.0, 3.0]
    );
    // Unknown keys and index 0 are refused.
    assert!(toml::from_str::<AuroraConfig>("port = \"p\"\ntool = 1\nbaudrate = 9600").is_err());
    assert!(toml::from_str::<AuroraConfig>("port = \"p\"\ntool = 0").is_err());
    // A reflection or an unsupported baud rate is a configuration problem.
    let mut bad = cfg.clone();
    bad.reference_to_base.rotation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]];
    assert!(bad.problem().unwrap().contains("reflection"));
    let mut bad = cfg;
    bad.baud = 12345;
    assert!(bad.problem().unwrap().contains("baud"));
}

#[test]
fn a_late_binary_reply_before_a_text_reply_is_skipped() {
    // A BX reply still in flight when streaming stops reaches the host before
    // TSTOP's "OKAY": no text reply starts with C4 A5, so it is skipped.
    let mut late_then_okay = good_reply(9);
    late_then_okay.extend(text_reply("OKAY"));
    let fake = Fake::spawn(tracker_except(
        |k| good_reply(k as u32),
        "TSTOP:",
        late_then_okay,
    ));
    let mut a = open(&fake).expect("open");
    a.start().unwrap();
    assert!(!collect(&mut a, 1, Duration::from_secs(3)).is_empty());
    a.stop()
        .expect("TSTOP's OKAY found behind the binary reply");
}
