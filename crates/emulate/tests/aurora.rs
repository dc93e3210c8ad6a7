//! The Aurora driver against the Aurora emulator, with a fake tracker plant
//! whose tool moves on a circle in the reference tool's frame: start-up,
//! stamps, base-frame positions, each fault, and the raw protocol answers.

use ctcr_devices::{DeviceError, Sensor, SensorSample};
use ctcr_drivers::aurora::protocol::{self, crc16};
use ctcr_drivers::aurora::{Aurora, AuroraConfig, HostClock, ReferenceToBase, ToolSelector};
use ctcr_drivers::testing::aurora_startup;
use ctcr_emulate::aurora::AuroraServer;
use ctcr_emulate::plant::{Faults, TrackerFrame, TrackerPlant};
use serialport::SerialPort;
use std::f64::consts::PI;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Circle in the reference frame: centre (mm), radius (mm), angular speed
/// (rad/s; one turn in 4 s, so a run of under 4 s has no angle ambiguity).
const CENTER_MM: [f64; 3] = [5.0, -10.0, 120.0];
const RADIUS_MM: f64 = 30.0;
const OMEGA: f64 = 2.0 * PI / 4.0;
/// Reference pose in the field generator's frame: 90° about z at (50, −20, −150).
const REF_MM: [f64; 3] = [50.0, -20.0, -150.0];
const S45: f64 = std::f64::consts::FRAC_1_SQRT_2;
const REF_QUAT: [f64; 4] = [S45, 0.0, 0.0, S45];
/// reference_to_base: a cyclic axis permutation (det +1) and a shift.
const TO_BASE_R: [[f64; 3]; 3] = [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
const TO_BASE_T: [f64; 3] = [10.0, 20.0, 30.0];

/// A tracker frame source: frames at 40 Hz from `TSTART`, the tool on the
/// circle at each frame's time.
#[derive(Default)]
struct CirclePlant {
    tracking_since: Option<Instant>,
    last_start: Option<Instant>,
    starts: usize,
    stops: usize,
}

fn circle_in_reference(t_s: f64) -> [f64; 3] {
    let a = OMEGA * t_s;
    [
        CENTER_MM[0] + RADIUS_MM * a.cos(),
        CENTER_MM[1] + RADIUS_MM * a.sin(),
        CENTER_MM[2],
    ]
}

impl TrackerPlant for CirclePlant {
    fn start_tracking(&mut self) {
        let now = Instant::now();
        self.tracking_since = Some(now);
        self.last_start = Some(now);
        self.starts += 1;
    }
    fn stop_tracking(&mut self) {
        self.tracking_since = None;
        self.stops += 1;
    }
    fn latest_frame(&mut self) -> Option<TrackerFrame> {
        let t0 = self.tracking_since?;
        let frame = (t0.elapsed().as_secs_f64() * 40.0).floor() as u32;
        let p = circle_in_reference(f64::from(frame) / 40.0);
        // Field generator coordinates: Rz(90°)·p + REF_MM.
        let fg = [REF_MM[0] - p[1], REF_MM[1] + p[0], REF_MM[2] + p[2]];
        Some(TrackerFrame {
            frame,
            tool_mm: Some(fg),
            tool_quat: [1.0, 0.0, 0.0, 0.0],
            reference_mm: REF_MM,
            reference_quat: REF_QUAT,
        })
    }
}

struct Rig {
    server: AuroraServer,
    plant: Arc<Mutex<CirclePlant>>,
    epoch: Instant,
}

fn rig(faults: Faults) -> Rig {
    let plant = Arc::new(Mutex::new(CirclePlant::default()));
    let mut server = AuroraServer::open_pty(plant.clone(), faults).expect("pty");
    server.spawn().expect("spawn");
    Rig {
        server,
        plant,
        epoch: Instant::now(),
    }
}

impl Rig {
    fn clock(&self) -> HostClock {
        let e = self.epoch;
        Arc::new(move || e.elapsed().as_secs_f64())
    }

    fn config(&self) -> AuroraConfig {
        let mut cfg = AuroraConfig::new(
            self.server.device_path(),
            ToolSelector::SerialNumber("TIPCOIL1".into()),
        );
        cfg.reference = Some(ToolSelector::SerialNumber("REFTOOL1".into()));
        cfg.reference_to_base = ReferenceToBase {
            rotation: TO_BASE_R,
            translation_mm: TO_BASE_T,
        };
        cfg.timeout_s = 0.4;
        cfg.command_timeout_s = 1.0;
        cfg
    }

    fn open(&self) -> Aurora {
        Aurora::open_with_clock(self.config(), self.clock()).expect("open the emulated Aurora")
    }

    /// When the plant's current tracking run began, on the host clock.
    fn tracking_start_s(&self) -> f64 {
        let p = self.plant.lock().unwrap();
        p.last_start
            .expect("tracking started")
            .duration_since(self.epoch)
            .as_secs_f64()
    }
}

/// Back from base to reference coordinates: TO_BASE_Rᵀ·(p − TO_BASE_T).
fn base_to_reference(p: &[f64]) -> [f64; 3] {
    let d = [
        p[0] - TO_BASE_T[0],
        p[1] - TO_BASE_T[1],
        p[2] - TO_BASE_T[2],
    ];
    let r = TO_BASE_R;
    [
        r[0][0] * d[0] + r[1][0] * d[1] + r[2][0] * d[2],
        r[0][1] * d[0] + r[1][1] * d[1] + r[2][1] * d[2],
        r[0][2] * d[0] + r[1][2] * d[1] + r[2][2] * d[2],
    ]
}

fn run_for(a: &mut Aurora, d: Duration) -> Vec<SensorSample> {
    let t0 = Instant::now();
    let mut out = Vec::new();
    while t0.elapsed() < d {
        out.extend(a.drain().expect("drain"));
        std::thread::sleep(Duration::from_millis(20));
    }
    out
}

/// Waits for drain to fail; the samples before it and the error.
fn until_error(a: &mut Aurora, within: Duration) -> (Vec<SensorSample>, DeviceError) {
    let t0 = Instant::now();
    let mut out = Vec::new();
    loop {
        match a.drain() {
            Ok(s) => out.extend(s),
            Err(e) => return (out, e),
        }
        assert!(t0.elapsed() < within, "no error within {within:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn assert_on_the_circle(samples: &[SensorSample]) {
    for s in samples {
        let p = base_to_reference(&s.values);
        let r = ((p[0] - CENTER_MM[0]).powi(2) + (p[1] - CENTER_MM[1]).powi(2)).sqrt();
        // f32 on the wire: ~1e-5 relative of ~200 mm.
        assert!((r - RADIUS_MM).abs() < 1e-2, "radius {r} at {:?}", s.values);
        assert!(
            (p[2] - CENTER_MM[2]).abs() < 1e-2,
            "height {} at {:?}",
            p[2],
            s.values
        );
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn startup_sequence_completes_and_identify_reports_handles_and_frame_rate() {
    let rig = rig(Faults::default());
    let mut a = rig.open();
    let log = rig.server.log();
    // The emulator lists handle 0C to free (PHSR:01 → "010C000").
    let want = aurora_startup(&["PHF:0C"]);
    assert_eq!(log.commands, want);
    assert_eq!(log.bad_crc_requests, 0);
    assert_eq!(
        rig.server.host_baud(),
        Some(115_200),
        "host followed COMM:50000"
    );
    let id = a.identify().unwrap();
    assert_eq!((id.tool_handle, id.reference_handle), (0x0A, Some(0x0B)));
    assert!(id.version.starts_with("NDI Aurora emulator"));
    let rate = id.frame_rate_hz.expect("frame rate");
    assert!(
        (36.0..44.0).contains(&rate),
        "frame rate {rate} Hz, nominal 40"
    );
    // identify() tracked briefly and stopped again.
    assert_eq!(
        rig.server.log().commands.last().map(String::as_str),
        Some("TSTOP:")
    );
}

#[test]
fn samples_arrive_at_the_frame_rate_with_monotonic_stamps_and_base_frame_positions() {
    let rig = rig(Faults::default());
    let mut a = rig.open();
    a.start().unwrap();
    let s = run_for(&mut a, Duration::from_millis(1500));
    a.stop().unwrap();
    let start_s = rig.tracking_start_s();
    // ~60 frames in 1.5 s at 40 Hz; allow for a loaded machine.
    assert!(s.len() >= 40 && s.len() <= 62, "{} samples", s.len());
    assert!(
        s.windows(2).all(|w| w[1].time_s > w[0].time_s),
        "stamps not increasing"
    );
    let dt = median(s.windows(2).map(|w| w[1].time_s - w[0].time_s).collect());
    assert!(
        (dt - 0.025).abs() < 0.004,
        "median spacing {dt} s, frame period 0.025 s"
    );
    assert_on_the_circle(&s);
    // Each stamp is its frame's time plus the transport and polling delay.
    let lags: Vec<f64> = s
        .iter()
        .map(|x| {
            let p = base_to_reference(&x.values);
            let angle = (p[1] - CENTER_MM[1])
                .atan2(p[0] - CENTER_MM[0])
                .rem_euclid(2.0 * PI);
            x.time_s - (start_s + angle / OMEGA)
        })
        .collect();
    let m = median(lags.clone());
    assert!((0.0..0.08).contains(&m), "median stamp lag {m} s");
    assert!(
        lags.iter().all(|l| (-0.03..0.4).contains(l)),
        "lags {lags:?}"
    );
    assert_eq!(a.stats().corrupt_replies, 0);
}

#[test]
fn corrupt_crcs_are_dropped_and_counted_and_the_stream_goes_on() {
    let rig = rig(Faults {
        corrupt_crc_every: Some(4),
        ..Faults::default()
    });
    let mut a = rig.open();
    a.start().unwrap();
    let s = run_for(&mut a, Duration::from_millis(1200));
    a.stop().unwrap();
    let st = a.stats();
    let sent = rig.server.log().corrupted_replies;
    assert!(sent >= 6, "{sent} corrupted replies sent");
    // Body and header CRCs alternate; every one is caught, none parsed.
    assert_eq!(st.corrupt_replies, sent, "{st:?}");
    assert!(s.len() >= 25, "{} samples", s.len());
    assert_on_the_circle(&s);
}

#[test]
fn a_missing_tool_is_a_gap_and_then_a_timeout() {
    let rig = rig(Faults {
        tool_missing_after_s: Some(0.5),
        ..Faults::default()
    });
    let mut a = rig.open();
    a.start().unwrap();
    let (s, err) = until_error(&mut a, Duration::from_secs(4));
    let start_s = rig.tracking_start_s();
    let st = a.stats();
    a.stop().unwrap();
    assert!(
        s.len() >= 10,
        "{} samples before the tool went missing",
        s.len()
    );
    assert_on_the_circle(&s);
    assert!(
        s.iter().all(|x| x.time_s < start_s + 0.5 + 0.2),
        "a sample after the tool went missing"
    );
    assert!(st.gaps_missing >= 5, "{st:?}");
    let msg = err.to_string();
    assert!(matches!(err, DeviceError::Timeout { .. }), "{msg}");
    assert!(msg.contains("TIPCOIL1") && msg.contains("missing"), "{msg}");
}

#[test]
fn a_sensor_that_stops_answering_is_a_timeout_and_stop_still_sends_tstop() {
    let rig = rig(Faults {
        sensor_stops_after_s: Some(0.4),
        ..Faults::default()
    });
    let mut a = rig.open();
    a.start().unwrap();
    let t0 = Instant::now();
    let (s, err) = until_error(&mut a, Duration::from_secs(4));
    assert!(!s.is_empty());
    assert!(
        t0.elapsed() >= Duration::from_millis(700),
        "timeout_s 0.4 after 0.4 s of data"
    );
    assert!(matches!(err, DeviceError::Timeout { .. }), "{err}");
    assert!(rig.server.log().unanswered >= 1);
    a.stop().unwrap();
    assert_eq!(
        rig.server.log().commands.last().map(String::as_str),
        Some("TSTOP:")
    );
    assert_eq!(rig.plant.lock().unwrap().stops, 1);
}

#[test]
fn delayed_replies_still_stream_and_stop_sends_tstop() {
    let rig = rig(Faults {
        reply_delay_s: 0.03,
        ..Faults::default()
    });
    let mut a = rig.open();
    a.start().unwrap();
    let s = run_for(&mut a, Duration::from_millis(1000));
    a.stop().unwrap();
    // One reply per ≥ 50 ms round trip: ≈ 20 polls/s, every one a new frame.
    assert!(s.len() >= 10, "{} samples", s.len());
    assert_on_the_circle(&s);
    let p = rig.plant.lock().unwrap();
    assert_eq!((p.starts, p.stops), (1, 1));
    assert!(p.tracking_since.is_none());
}

// -------------------------------------------------- the raw protocol answers

fn raw_port(rig: &Rig) -> Box<dyn SerialPort> {
    serialport::new(rig.server.device_path(), 9600)
        .timeout(Duration::from_millis(500))
        .open()
        .expect("open pty")
}

/// Writes bytes and reads one reply: text up to CR, or a binary frame.
fn exchange(port: &mut dyn SerialPort, bytes: &[u8]) -> Vec<u8> {
    port.write_all(bytes).unwrap();
    let mut out = Vec::new();
    let mut b = [0u8; 1];
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(2) {
        if port.read(&mut b).map(|n| n == 1).unwrap_or(false) {
            out.push(b[0]);
            if out.starts_with(&protocol::BX_START) {
                if out.len() >= 4
                    && out.len() == 8 + usize::from(u16::from_le_bytes([out[2], out[3]]))
                {
                    return out;
                }
            } else if b[0] == b'\r' {
                return out;
            }
        }
    }
    panic!("no complete reply to {bytes:?}: got {out:?}");
}

fn cmd(port: &mut dyn SerialPort, c: &str) -> String {
    let reply = exchange(port, &protocol::frame_command(c));
    let line = &reply[..reply.len() - 1];
    protocol::check_text_reply(line)
        .expect("reply CRC")
        .to_string()
}

#[test]
fn raw_protocol_errors_crc_checks_and_tx_text_replies() {
    let rig = rig(Faults::default());
    let mut port = raw_port(&rig);
    let p = port.as_mut();
    // A request with a wrong CRC: ERROR04; an unknown command: ERROR01.
    assert_eq!(exchange(p, b"INIT:0000\r"), protocol::frame_text("ERROR04"));
    assert_eq!(cmd(p, "FOO:"), "ERROR01");
    // Tracking commands before INIT/TSTART are refused.
    assert_eq!(cmd(p, "TSTART:"), "ERROR10");
    assert_eq!(cmd(p, "INIT:"), "OKAY");
    assert_eq!(cmd(p, "BX:0801"), "ERROR0C");
    // The break's reply, reachable as a command on a pty.
    assert_eq!(cmd(p, "RESET:"), "RESET");
    assert_eq!(cmd(p, "INIT:"), "OKAY");
    assert_eq!(cmd(p, "BEEP:2"), "1");
    assert_eq!(cmd(p, "PHSR:01"), "010C000");
    assert_eq!(cmd(p, "PHSR:02"), "010A001");
    assert_eq!(cmd(p, "PHINF:0C0001"), "UNOCCUPIED");
    assert_eq!(cmd(p, "PENA:0AD"), "ERROR0E", "not initialised yet");
    assert_eq!(cmd(p, "PINIT:0A"), "OKAY");
    assert_eq!(cmd(p, "PHSR:02"), "010B001", "the reference appeared");
    assert_eq!(cmd(p, "PINIT:0B"), "OKAY");
    assert_eq!(cmd(p, "PENA:0AX"), "ERROR09");
    assert_eq!(cmd(p, "PENA:0AD"), "OKAY");
    assert_eq!(cmd(p, "PENA:0BD"), "OKAY");
    assert_eq!(cmd(p, "PENA:0DD"), "ERROR2B");
    assert_eq!(cmd(p, "PHINF:0A0001"), "0A000000NDI         001TIPCOIL131");
    assert_eq!(cmd(p, "TSTART:"), "OKAY");
    std::thread::sleep(Duration::from_millis(60));
    // TX: "02", then per handle hh + 51 transform characters + 8 + 8 hex + LF.
    let tx = cmd(p, "TX:0801");
    let lines: Vec<&str> = tx.split('\n').collect();
    assert_eq!(lines.len(), 3, "{tx:?}");
    assert_eq!(&lines[0][..4], "020A");
    assert_eq!(lines[0].len(), 4 + 51 + 16);
    assert_eq!(lines[1].len(), 2 + 51 + 16);
    assert_eq!(lines[2], "0000");
    let num = |s: &str| s.parse::<i64>().unwrap();
    let q0 = num(&lines[0][4..10]) as f64 / 1e4;
    let x = num(&lines[0][28..35]) as f64 / 1e2;
    assert_eq!(q0, 1.0);
    // Tool x in the field generator's frame: REF_x − p_y, p_y ∈ CENTER_y ± R.
    assert!(
        (x - (REF_MM[0] - CENTER_MM[1])).abs() <= RADIUS_MM + 0.01,
        "x {x}"
    );
    // BX: a binary frame whose CRCs hold.
    let bx = exchange(p, &protocol::frame_command("BX:0801"));
    assert_eq!(crc16(&bx[..6]), 0, "header CRC");
    let n = bx.len();
    let body = &bx[6..n - 2];
    assert_eq!(crc16(body), u16::from_le_bytes([bx[n - 2], bx[n - 1]]));
    let r = protocol::parse_bx_body(body).unwrap();
    assert_eq!(r.handles.len(), 2);
    assert_eq!(cmd(p, "PINIT:0A"), "ERROR0C", "no setup while tracking");
    assert_eq!(cmd(p, "TSTOP:"), "OKAY");
}
