//! Byte-level protocol facts of the Galil driver, checked against a tiny
//! scripted TCP fake (not the emulator): each test scripts what the
//! "controller" answers to each command line and asserts what the driver
//! sent and made of the answers. Everything runs on 127.0.0.1 with short
//! timeouts.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use ctcr_devices::testing::assert_refused;
use ctcr_devices::{Actuators, DeviceError, JointRanges, Move};
use ctcr_drivers::galil::{parse_data_record, Galil, GalilConfig, HostClock};

/// What the fake does with one command line.
enum Act {
    /// Send these bytes at once.
    Reply(Vec<u8>),
    /// Send these bytes one at a time (separate TCP segments).
    Trickle(Vec<u8>),
    /// Send nothing (the driver must time out).
    Silent,
    /// Close the connection.
    Close,
}

fn text(s: &str) -> Act {
    Act::Reply(s.as_bytes().to_vec())
}

type Log = Arc<Mutex<Vec<(usize, String)>>>;

/// A scripted controller: serves one connection at a time, numbering them
/// from 0, and logs every command line as (connection, command).
struct Fake {
    addr: SocketAddr,
    log: Log,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Fake {
    fn start(handler: impl FnMut(usize, &str) -> Act + Send + 'static) -> Fake {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        listener.set_nonblocking(true).unwrap();
        let addr = listener.local_addr().unwrap();
        let log: Log = Arc::default();
        let stop = Arc::new(AtomicBool::new(false));
        let (log2, stop2) = (Arc::clone(&log), Arc::clone(&stop));
        let thread = std::thread::spawn(move || {
            let mut handler = handler;
            let mut conn = 0;
            while !stop2.load(Ordering::SeqCst) {
                match listener.accept() {
                    Ok((s, _)) => {
                        serve(s, conn, &mut handler, &log2, &stop2);
                        conn += 1;
                    }
                    Err(_) => std::thread::sleep(Duration::from_millis(2)),
                }
            }
        });
        Fake {
            addr,
            log,
            stop,
            thread: Some(thread),
        }
    }

    fn log(&self) -> Vec<(usize, String)> {
        self.log.lock().unwrap().clone()
    }

    fn commands(&self) -> Vec<String> {
        self.log().into_iter().map(|(_, c)| c).collect()
    }

    fn config(&self) -> GalilConfig {
        GalilConfig {
            timeout_s: 0.2,
            ..GalilConfig::new(self.addr.to_string())
        }
    }

    fn stop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            t.join().unwrap();
        }
    }
}

impl Drop for Fake {
    fn drop(&mut self) {
        self.stop();
    }
}

fn serve(
    mut s: TcpStream,
    conn: usize,
    handler: &mut impl FnMut(usize, &str) -> Act,
    log: &Log,
    stop: &AtomicBool,
) {
    s.set_nonblocking(false).unwrap();
    s.set_read_timeout(Some(Duration::from_millis(10))).unwrap();
    let mut line = Vec::new();
    let mut buf = [0u8; 256];
    while !stop.load(Ordering::SeqCst) {
        let n = match s.read(&mut buf) {
            Ok(0) => return,
            Ok(n) => n,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                continue
            }
            Err(_) => return,
        };
        for &b in &buf[..n] {
            if b != b'\r' {
                line.push(b);
                continue;
            }
            let cmd = String::from_utf8_lossy(&line).into_owned();
            line.clear();
            log.lock().unwrap().push((conn, cmd.clone()));
            match handler(conn, &cmd) {
                Act::Reply(bytes) => {
                    if s.write_all(&bytes).is_err() {
                        return;
                    }
                }
                Act::Trickle(bytes) => {
                    for b in bytes {
                        if s.write_all(&[b]).is_err() {
                            return;
                        }
                        std::thread::sleep(Duration::from_millis(1));
                    }
                }
                Act::Silent => {}
                Act::Close => return,
            }
        }
    }
}

/// A well-behaved controller's answers to the driver's set-up and queries:
/// all positions 0, nothing moving, serial number 1234.
fn basic(cmd: &str) -> Act {
    match cmd {
        "MG _BN" => text(" 1234.0000\r\n:"),
        "MG 1" => text(" 1.0000\r\n:"),
        "TP" => text(" 0, 0, 0, 0, 0, 0, 0, 0\r\n:"),
        "TC1" => text("1 Unrecognized command\r\n:"),
        c if c.starts_with("MG _BG") => text(" 0.0000\r\n:"),
        c if ["EO", "SH", "BL", "FL", "SP", "AC", "DC", "PA", "BG", "ST"]
            .iter()
            .any(|p| c.starts_with(p)) =>
        {
            text(":")
        }
        _ => text("?"),
    }
}

fn ranges() -> JointRanges {
    JointRanges {
        alpha_deg: vec![[-180.0, 180.0]; 3],
        beta_mm: vec![[-50.0, 0.0]; 3],
    }
}

/// A 4000-series data record: header (MSB set, axis mask, length), sample
/// number at byte 4, 36-byte axis blocks from byte 82 with the motor
/// position at block offset 8.
fn record(sample: u16, motor_positions: &[i32]) -> Vec<u8> {
    let len = 82 + 36 * motor_positions.len();
    let mut r = vec![0u8; len];
    r[0] = 0x87;
    r[1] = ((1u16 << motor_positions.len()) - 1) as u8;
    r[2..4].copy_from_slice(&(len as u16).to_le_bytes());
    r[4..6].copy_from_slice(&sample.to_le_bytes());
    for (k, p) in motor_positions.iter().enumerate() {
        let b = 82 + 36 * k;
        r[b..b + 2].copy_from_slice(&0x8001u16.to_le_bytes());
        r[b + 3] = 4;
        r[b + 4..b + 8].copy_from_slice(&(p + 7).to_le_bytes());
        r[b + 8..b + 12].copy_from_slice(&p.to_le_bytes());
        r[b + 12..b + 16].copy_from_slice(&(-7i32).to_le_bytes());
        r[b + 20..b + 24].copy_from_slice(&(-250i32).to_le_bytes());
        r[b + 32..b + 36].copy_from_slice(&(0x0102_0304i32).to_le_bytes());
    }
    r
}

/// The reply to `QR`: a [`record`] and the `:` that ends it.
fn qr_reply(sample: u16, motor_positions: &[i32]) -> Act {
    let mut r = record(sample, motor_positions);
    r.push(b':');
    Act::Reply(r)
}

/// A host clock that advances 1.5 ms per call: the poll thread's stamps
/// become exact functions of how often it asked.
fn stepping_clock() -> (HostClock, Arc<AtomicU64>) {
    let calls = Arc::new(AtomicU64::new(0));
    let c = Arc::clone(&calls);
    let clock: HostClock =
        Arc::new(move || 1.7e9 + c.fetch_add(1, Ordering::SeqCst) as f64 * 0.0015);
    (clock, calls)
}

/// Streams `g`'s data records every `period_s` until `n` samples came
/// (or 5 s passed), then stops the stream.
fn stream(g: &mut Galil, period_s: f64, n: usize) -> Vec<ctcr_devices::EncoderSample> {
    g.start_stream(period_s).unwrap();
    let mut samples = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(5);
    while samples.len() < n && Instant::now() < deadline {
        samples.extend(g.drain_stream().unwrap());
        std::thread::sleep(Duration::from_millis(5));
    }
    g.stop_stream().unwrap();
    samples
}

fn index_of(cmds: &[String], pred: impl Fn(&str) -> bool) -> Option<usize> {
    cmds.iter().position(|c| pred(c))
}

#[test]
fn connect_sets_echo_off_and_bl_fl_limits_from_the_ranges_before_servo_and_first_bg() {
    // Galil: BL/FL are the reverse/forward software limits in counts; a
    // driver must program them before anything can move.
    let fake = Fake::start(|_, c| basic(c));
    let cfg = GalilConfig {
        translation_zero_mm: -10.0,
        ..fake.config()
    };
    let mut g = Galil::connect(&cfg, &ranges()).unwrap();
    assert_eq!(g.serial_number(), "1234");
    g.start_move(&Move {
        alpha_deg: vec![Some(10.0)],
        rotation_speed_deg_s: 10.0,
        ..Move::default()
    })
    .unwrap();
    let cmds = fake.commands();
    assert_eq!(cmds[0], "EO 0", "echo off comes first: {cmds:?}");
    // Rotation ±180° · 150 counts/deg; translation (β - β0) · 8960 with
    // β0 = -10 mm: -50 mm → -358400, 0 mm → 89600. Axes A..F by position.
    let bl = "BL -27000,-358400,-27000,-358400,-27000,-358400";
    let fl = "FL 27000,89600,27000,89600,27000,89600";
    let i_bl = index_of(&cmds, |c| c == bl).unwrap_or_else(|| panic!("{bl} in {cmds:?}"));
    let i_fl = index_of(&cmds, |c| c == fl).unwrap_or_else(|| panic!("{fl} in {cmds:?}"));
    let i_sh = index_of(&cmds, |c| c == "SHABCDEF").expect("SH of the used axes");
    let i_bg = index_of(&cmds, |c| c.starts_with("BG")).expect("a BG");
    assert!(i_bl < i_sh && i_fl < i_sh && i_sh < i_bg, "{cmds:?}");
    assert!(
        !cmds.iter().any(|c| c.starts_with("DP")),
        "ctcr never sends DP"
    );
}

#[test]
fn query_values_before_the_colon_parse_with_or_without_a_leading_space() {
    // Galil replies `value\r\n:`, often with a space where the sign goes.
    let fake = Fake::start(|_, c| match c {
        "TP" => text("1500, 17920,-750, 8960,0,-8960\r\n:"),
        "MG _BN" => text("777\r\n:"),
        _ => basic(c),
    });
    let cfg = GalilConfig {
        translation_zero_mm: -10.0,
        ..fake.config()
    };
    let mut g = Galil::connect(&cfg, &ranges()).unwrap();
    assert_eq!(g.serial_number(), "777");
    let s = g.read().unwrap();
    // A, C, E rotation at 150 counts/deg; B, D, F at 8960 counts/mm + β0.
    assert_eq!(s.alpha_deg, vec![10.0, -5.0, 0.0]);
    assert_eq!(s.beta_mm, vec![-8.0, -9.0, -11.0]);
}

#[test]
fn a_reply_split_over_many_tcp_segments_is_read_to_its_terminator() {
    let fake = Fake::start(|_, c| match c {
        "TP" => Act::Trickle(b" 150, 0, 300, 0, 0, 0\r\n:".to_vec()),
        _ => basic(c),
    });
    let cfg = GalilConfig {
        timeout_s: 1.0,
        ..fake.config()
    };
    let mut g = Galil::connect(&cfg, &ranges()).unwrap();
    assert_eq!(g.read().unwrap().alpha_deg, vec![1.0, 2.0, 0.0]);
}

#[test]
fn a_rejected_command_is_followed_by_tc1_whose_text_is_the_refusal_reason() {
    // Galil: `?` rejects; `TC1` answers `n text`.
    let fake = Fake::start(|_, c| match c {
        c if c.starts_with("SP") => text("?"),
        "TC1" => text("6 Number out of range\r\n:"),
        _ => basic(c),
    });
    let mut g = Galil::connect(&fake.config(), &ranges()).unwrap();
    let e = g
        .start_move(&Move {
            alpha_deg: vec![Some(1.0)],
            rotation_speed_deg_s: 5.0,
            ..Move::default()
        })
        .unwrap_err();
    assert_refused(&e, "SP 750", "6 Number out of range");
    let cmds = fake.commands();
    let i_sp = index_of(&cmds, |c| c.starts_with("SP")).unwrap();
    assert_eq!(cmds[i_sp + 1], "TC1");
    assert!(!cmds
        .iter()
        .any(|c| c.starts_with("BG") || c.starts_with("PA")));
}

#[test]
fn a_timeout_drains_probes_with_mg_1_and_then_reconnects_and_retries_once() {
    // Connection 0 stops answering at TP (and the probe); connection 1 is
    // healthy. The driver must probe, reconnect, restore EO 0 and the
    // limits, and retry TP there.
    let fake = Fake::start(|conn, c| match (conn, c) {
        (0, "TP") | (0, "MG 1") => Act::Silent,
        (_, "TP") => text(" 300, 0, 0, 0, 0, 0\r\n:"),
        _ => basic(c),
    });
    let mut g = Galil::connect(&fake.config(), &ranges()).unwrap();
    let t0 = Instant::now();
    let s = g.read().unwrap();
    assert!(t0.elapsed() < Duration::from_secs(2));
    assert_eq!(s.alpha_deg[0], 2.0);
    assert_eq!(g.reconnects(), 1);
    let log = fake.log();
    let i = log
        .iter()
        .position(|e| e == &(0, "TP".to_string()))
        .unwrap();
    assert_eq!(log[i + 1], (0, "MG 1".to_string()), "{log:?}");
    let after: Vec<&str> = log[i + 2..].iter().map(|e| e.1.as_str()).collect();
    assert!(log[i + 2..].iter().all(|e| e.0 == 1), "{log:?}");
    assert_eq!(after[0], "EO 0");
    assert!(
        after[1].starts_with("BL ") && after[2].starts_with("FL "),
        "{after:?}"
    );
    assert_eq!(after[3], "TP");
}

#[test]
fn a_timeout_with_a_live_probe_retries_on_the_same_connection() {
    let tp_seen = Arc::new(AtomicUsize::new(0));
    let seen = Arc::clone(&tp_seen);
    let fake = Fake::start(move |_, c| match c {
        "TP" if seen.fetch_add(1, Ordering::SeqCst) == 0 => Act::Silent,
        _ => basic(c),
    });
    let mut g = Galil::connect(&fake.config(), &ranges()).unwrap();
    g.read().unwrap();
    assert_eq!(g.reconnects(), 0);
    let log = fake.log();
    let tail: Vec<(usize, &str)> = log[log.len() - 3..]
        .iter()
        .map(|(n, c)| (*n, c.as_str()))
        .collect();
    assert_eq!(tail, vec![(0, "TP"), (0, "MG 1"), (0, "TP")]);
}

#[test]
fn a_second_timeout_after_the_reconnect_is_a_timeout_error() {
    let fake = Fake::start(|_, c| match c {
        "TP" | "MG 1" => Act::Silent,
        _ => basic(c),
    });
    let mut g = Galil::connect(&fake.config(), &ranges()).unwrap();
    let t0 = Instant::now();
    let e = g.read().unwrap_err();
    assert!(matches!(e, DeviceError::Timeout { .. }), "{e:?}");
    assert!(e.to_string().contains("'TP'"), "{e}");
    // TP + probe + retry at 0.2 s each, plus short drains.
    assert!(t0.elapsed() < Duration::from_secs(3));
}

#[test]
fn a_closed_connection_is_reconnected_once_and_the_command_retried() {
    let fake = Fake::start(|conn, c| match (conn, c) {
        (0, "TP") => Act::Close,
        _ => basic(c),
    });
    let mut g = Galil::connect(&fake.config(), &ranges()).unwrap();
    g.read().unwrap();
    assert_eq!(g.reconnects(), 1);
    assert!(fake.log().contains(&(1, "TP".to_string())));
}

#[test]
fn a_controller_that_is_gone_is_disconnected() {
    let mut fake = Fake::start(|_, c| basic(c));
    let mut g = Galil::connect(&fake.config(), &ranges()).unwrap();
    fake.stop();
    drop(fake);
    let e = g.read().unwrap_err();
    assert!(matches!(e, DeviceError::Disconnected { .. }), "{e:?}");
}

#[test]
fn garbage_is_a_protocol_error_and_the_next_command_works() {
    let tp_seen = Arc::new(AtomicUsize::new(0));
    let seen = Arc::clone(&tp_seen);
    let fake = Fake::start(move |_, c| match c {
        "TP" => match seen.fetch_add(1, Ordering::SeqCst) {
            0 => Act::Reply(vec![0xff, 0xfe, 0x00, b'x']),
            1 => text("abc, def\r\n:"),
            _ => basic(c),
        },
        _ => basic(c),
    });
    let mut g = Galil::connect(&fake.config(), &ranges()).unwrap();
    for _ in 0..2 {
        let e = g.read().unwrap_err();
        assert!(matches!(e, DeviceError::Protocol { .. }), "{e:?}");
    }
    assert_eq!(g.read().unwrap().alpha_deg, vec![0.0; 3]);
}

#[test]
fn an_out_of_range_target_is_refused_with_nothing_sent() {
    // The controller never sees a target outside the joint ranges.
    let fake = Fake::start(|_, c| basic(c));
    let mut g = Galil::connect(&fake.config(), &ranges()).unwrap();
    let before = fake.commands().len();
    for m in [
        Move {
            alpha_deg: vec![Some(10.0), Some(180.5)],
            rotation_speed_deg_s: 10.0,
            ..Move::default()
        },
        Move {
            beta_mm: vec![None, None, Some(0.5)],
            translation_speed_mm_s: 1.0,
            ..Move::default()
        },
        Move {
            alpha_deg: vec![Some(f64::NAN)],
            rotation_speed_deg_s: 10.0,
            ..Move::default()
        },
    ] {
        let e = g.start_move(&m).unwrap_err();
        assert!(matches!(e, DeviceError::Limit(_)), "{e:?}");
    }
    std::thread::sleep(Duration::from_millis(30));
    assert_eq!(fake.commands().len(), before, "{:?}", fake.commands());
}

#[test]
fn a_coordinated_move_scales_speed_and_acceleration_by_distance_so_axes_arrive_together() {
    // From all-zero positions: A (tube 1 α) 10° = 1500 counts at ≤ 10°/s;
    // C (tube 2 α) 5° = 750 counts; B (tube 1 β) -2 mm = 17920 counts at
    // ≤ 1 mm/s = 8960 counts/s. B needs 2 s, A 1 s, C 0.5 s: B leads at
    // 8960 counts/s and the others get speeds that take 2 s too.
    let fake = Fake::start(|_, c| basic(c));
    let mut g = Galil::connect(&fake.config(), &ranges()).unwrap();
    let before = fake.commands().len();
    g.start_move(&Move {
        alpha_deg: vec![Some(10.0), Some(5.0), None],
        beta_mm: vec![Some(-2.0), None, None],
        rotation_speed_deg_s: 10.0,
        translation_speed_mm_s: 1.0,
    })
    .unwrap();
    let cmds = fake.commands()[before..].to_vec();
    // Acceleration: A's 200°/s² = 30000 counts/s² leads (20 /s² of its
    // distance vs 40 for C and 50 for B); each axis gets 20 × its distance,
    // rounded to 1024 counts/s² steps: 29696, 358400, 15360.
    assert_eq!(
        cmds,
        vec![
            "TP",
            "SP 750,8960,375",
            "AC 29696,358400,15360",
            "DC 29696,358400,15360",
            "PA 1500,-17920,750",
            "BGABC",
        ]
    );
    for (d, sp) in [(1500.0, 750.0), (17920.0, 8960.0), (750.0, 375.0)] {
        assert_eq!(d / sp, 2.0, "every axis cruises for the same time");
    }
}

#[test]
fn is_moving_asks_mg_bg_of_each_used_axis() {
    let moving = Arc::new(AtomicBool::new(true));
    let m = Arc::clone(&moving);
    let fake = Fake::start(move |_, c| match c {
        "MG _BGE" if m.load(Ordering::SeqCst) => text(" 1.0000\r\n:"),
        _ => basic(c),
    });
    let mut g = Galil::connect(&fake.config(), &ranges()).unwrap();
    assert!(g.is_moving().unwrap());
    moving.store(false, Ordering::SeqCst);
    let before = fake.commands().len();
    assert!(!g.is_moving().unwrap());
    let asked: Vec<String> = fake.commands()[before..].to_vec();
    assert_eq!(
        asked,
        ["MG _BGA", "MG _BGB", "MG _BGC", "MG _BGD", "MG _BGE", "MG _BGF"]
    );
}

#[test]
fn data_record_is_parsed_per_the_4000_layout_and_its_header_length_is_trusted() {
    let r = record(0xfffe, &[1000, -2000, 3]);
    let d = parse_data_record(&r).unwrap();
    assert_eq!(d.sample_number, 0xfffe);
    assert_eq!(d.axis_mask, 0b111);
    let a = d.axes[0].unwrap();
    assert_eq!(a.status, 0x8001);
    assert_eq!(a.stop_code, 4);
    assert_eq!(a.reference_position, 1007);
    assert_eq!(a.motor_position, 1000);
    assert_eq!(a.position_error, -7);
    assert_eq!(a.velocity, -250);
    assert_eq!(a.user_variable, 0x0102_0304);
    assert_eq!(d.axes[1].unwrap().motor_position, -2000);
    assert_eq!(d.axes[2].unwrap().motor_position, 3);
    assert!(d.axes[3].is_none());
    // A header claiming four axes in a three-axis-long record.
    let mut short = r.clone();
    short[1] = 0b1111;
    assert!(parse_data_record(&short).unwrap_err().contains("too short"));
    // A length field that disagrees with the bytes.
    assert!(parse_data_record(&r[..r.len() - 1]).is_err());
    let mut no_msb = r.clone();
    no_msb[0] = 0x07;
    assert!(parse_data_record(&no_msb).is_err());
}

#[test]
fn stream_unwraps_the_u16_sample_number_drops_duplicates_and_stamps_on_the_clock_fit() {
    // Every record is sent twice (polled faster than the servo) and the
    // sample number advances 3 ticks per new record, wrapping past 65535.
    // The host clock advances 1.5 ms per call, i.e. 3 ms per new record:
    // the clock fit is exact and each stamp is its arrival time.
    let polls = Arc::new(AtomicUsize::new(0));
    let p = Arc::clone(&polls);
    let fake = Fake::start(move |_, c| match c {
        "QR" => {
            let k = p.fetch_add(1, Ordering::SeqCst) / 2;
            let sample = ((65_530 + 3 * k) % 65_536) as u16;
            let pos = 150 * k as i32;
            qr_reply(sample, &[pos, 0, 0, 0, 0, 0])
        }
        _ => basic(c),
    });
    let (clock, _) = stepping_clock();
    let mut g = Galil::connect_with_clock(&fake.config(), &ranges(), clock).unwrap();
    let samples = stream(&mut g, 0.001, 8);
    assert!(samples.len() >= 8, "{} samples", samples.len());
    for (j, s) in samples.iter().take(8).enumerate() {
        // k = j: α = 150 j counts / 150 = j degrees.
        assert_eq!(s.alpha_deg[0], j as f64, "sample {j}: duplicates dropped");
        let expected = samples[0].time_s + 0.003 * j as f64;
        assert!(
            (s.time_s - expected).abs() < 2e-6,
            "sample {j}: {} vs {expected}",
            s.time_s
        );
    }
    assert!(
        samples.windows(2).all(|w| w[1].time_s > w[0].time_s),
        "stamps increase through the wrap"
    );
}

#[test]
fn a_rejected_qr_falls_back_to_tp_stamped_at_the_round_trip_midpoint() {
    let fake = Fake::start(|_, c| match c {
        "QR" => text("?"),
        "TP" => text(" 150, 0, 0, 0, 0, 0\r\n:"),
        _ => basic(c),
    });
    let (clock, calls) = stepping_clock();
    let mut g = Galil::connect_with_clock(&fake.config(), &ranges(), clock).unwrap();
    let samples = stream(&mut g, 0.002, 3);
    assert!(samples.len() >= 3);
    // Clock calls: 1 after the rejected QR, then two per TP (before and
    // after): TP j is stamped at call 1 + 2j + 0.5.
    for (j, s) in samples.iter().take(3).enumerate() {
        let expected = 1.7e9 + (1.0 + 2.0 * j as f64 + 0.5) * 0.0015;
        assert!(
            (s.time_s - expected).abs() < 1e-6,
            "{} vs {expected}",
            s.time_s
        );
        assert_eq!(s.alpha_deg[0], 1.0);
    }
    assert!(calls.load(Ordering::SeqCst) >= 7);
    let cmds = fake.commands();
    assert_eq!(cmds.iter().filter(|c| *c == "QR").count(), 1, "{cmds:?}");
    assert_eq!(cmds[index_of(&cmds, |c| c == "QR").unwrap() + 1], "TC1");
}

#[test]
fn a_failed_stream_returns_its_samples_then_its_error_once() {
    let polls = Arc::new(AtomicUsize::new(0));
    let p = Arc::clone(&polls);
    let fake = Fake::start(move |_, c| match c {
        "QR" => {
            let k = p.fetch_add(1, Ordering::SeqCst);
            if k < 3 {
                qr_reply(10 * k as u16, &[0; 6])
            } else {
                Act::Silent
            }
        }
        "MG 1" => Act::Silent,
        _ => basic(c),
    });
    let mut g = Galil::connect(&fake.config(), &ranges()).unwrap();
    g.start_stream(0.005).unwrap();
    let mut samples = 0;
    let deadline = Instant::now() + Duration::from_secs(5);
    let error = loop {
        assert!(Instant::now() < deadline, "the stream never failed");
        match g.drain_stream() {
            Ok(s) => samples += s.len(),
            Err(e) => break e,
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    assert_eq!(samples, 3);
    assert!(matches!(error, DeviceError::Timeout { .. }), "{error:?}");
    assert!(g.drain_stream().unwrap().is_empty(), "the error comes once");
    g.stop_stream().unwrap();
}

#[test]
fn stop_reaches_the_controller_while_the_poll_thread_runs() {
    let fake = Fake::start(|_, c| match c {
        "QR" => qr_reply(1, &[0; 6]),
        _ => basic(c),
    });
    let mut g = Galil::connect(&fake.config(), &ranges()).unwrap();
    g.start_stream(0.001).unwrap();
    std::thread::sleep(Duration::from_millis(30));
    let t0 = Instant::now();
    g.stop().unwrap();
    assert!(t0.elapsed() < Duration::from_millis(500));
    g.stop_stream().unwrap();
    let cmds = fake.commands();
    let i_st = index_of(&cmds, |c| c == "ST").expect("ST sent");
    assert!(
        cmds[..i_st].iter().filter(|c| *c == "QR").count() > 1,
        "{cmds:?}"
    );
}

#[test]
fn identify_reports_serial_positions_and_qr_round_trips() {
    let fake = Fake::start(|_, c| match c {
        "QR" => qr_reply(5, &[0; 4]),
        "TP" => text(" 1500, 8960, 0, 0\r\n:"),
        _ => basic(c),
    });
    let cfg = GalilConfig {
        rotation_axes: "AC".into(),
        translation_axes: "BD".into(),
        ..fake.config()
    };
    let ranges = JointRanges {
        alpha_deg: vec![[-180.0, 180.0]; 2],
        beta_mm: vec![[-50.0, 50.0]; 2],
    };
    let mut g = Galil::connect(&cfg, &ranges).unwrap();
    let id = g.identify().unwrap();
    assert_eq!(id.serial_number, "1234");
    assert_eq!(id.controller_axes, 4);
    assert_eq!(id.alpha_deg, vec![10.0, 0.0]);
    assert_eq!(id.beta_mm, vec![1.0, 0.0]);
    assert!(id.qr_works, "{:?}", id.qr_problem);
    assert!(id.qr_round_trip_s.unwrap() > 0.0 && id.tp_round_trip_s > 0.0);
    assert!(id.max_poll_rate_hz > 0.0 && id.max_poll_rate_hz <= 1000.0);
    assert_eq!(fake.commands().iter().filter(|c| *c == "QR").count(), 10);
}

#[test]
fn config_parses_from_the_actuators_table_with_defaults_and_rejects_unknown_keys() {
    let cfg: GalilConfig =
        toml::from_str("driver = \"galil\"\naddress = \"10.0.0.2\"\ncounts_per_deg = 150\n")
            .unwrap();
    assert_eq!(cfg, GalilConfig::new("10.0.0.2"));
    assert_eq!(cfg.rotation_axes, "ACE");
    assert_eq!(cfg.translation_axes, "BDF");
    assert_eq!(cfg.counts_per_mm, 8960.0);
    assert_eq!(cfg.timeout_s, 1.0);
    let e = toml::from_str::<GalilConfig>("driver = \"galil\"\naddress = \"x\"\nspeed = 3\n")
        .unwrap_err();
    assert!(e.to_string().contains("speed"), "{e}");
}
