//! The Galil driver against the Galil emulator, over loopback TCP, with a
//! test plant whose axes follow ideal trapezoidal profiles on the wall
//! clock; plus the emulator's own protocol semantics seen from a raw
//! socket, and its fault injection as the driver experiences it.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use ctcr_devices::testing::assert_refused;
use ctcr_devices::{Actuators, DeviceError, JointRanges, Move};
use ctcr_drivers::galil::{parse_data_record, Galil, GalilConfig};
use ctcr_emulate::galil::{GalilServer, ServerError};
use ctcr_emulate::plant::{AxisMove, AxisPlant, Faults};

/// One axis' motion: at rest, a trapezoid (triangle when short), or the
/// deceleration after a stop.
#[derive(Debug, Clone, Copy)]
enum Profile {
    Rest(f64),
    Move {
        t0: Instant,
        p0: f64,
        dir: f64,
        dist: f64,
        v: f64,
        a: f64,
        d: f64,
    },
    Decel {
        t0: Instant,
        p0: f64,
        v0: f64,
        d: f64,
    },
}

impl Profile {
    /// (position, velocity, moving) at `now`.
    fn at(&self, now: Instant) -> (f64, f64, bool) {
        match *self {
            Profile::Rest(p) => (p, 0.0, false),
            Profile::Move {
                t0,
                p0,
                dir,
                dist,
                v,
                a,
                d,
            } => {
                let vp = v.min((2.0 * dist * a * d / (a + d)).sqrt());
                let (ta, td) = (vp / a, vp / d);
                let (sa, sd) = (vp * vp / (2.0 * a), vp * vp / (2.0 * d));
                let tc = if vp > 0.0 {
                    (dist - sa - sd).max(0.0) / vp
                } else {
                    0.0
                };
                let t = now.saturating_duration_since(t0).as_secs_f64();
                let (s, vel, moving) = if t < ta {
                    (0.5 * a * t * t, a * t, true)
                } else if t < ta + tc {
                    (sa + vp * (t - ta), vp, true)
                } else if t < ta + tc + td {
                    let u = t - ta - tc;
                    (sa + vp * tc + vp * u - 0.5 * d * u * u, vp - d * u, true)
                } else {
                    (dist, 0.0, false)
                };
                (p0 + dir * s, dir * vel, moving)
            }
            Profile::Decel { t0, p0, v0, d } => {
                let t = now.saturating_duration_since(t0).as_secs_f64();
                let t_stop = v0.abs() / d;
                let u = t.min(t_stop);
                (p0 + v0 * u - v0.signum() * 0.5 * d * u * u, 0.0, t < t_stop)
            }
        }
    }
}

/// Ideal axes on the wall clock; servo ticks start just below the u16 wrap
/// so every streaming test crosses it.
struct TrapezoidPlant {
    start: Instant,
    axes: Vec<Profile>,
}

impl TrapezoidPlant {
    fn new(axes: usize) -> Self {
        Self {
            start: Instant::now(),
            axes: vec![Profile::Rest(0.0); axes],
        }
    }
}

impl AxisPlant for TrapezoidPlant {
    fn axes(&self) -> usize {
        self.axes.len()
    }
    fn servo_ticks(&mut self) -> u64 {
        65_300 + self.start.elapsed().as_millis() as u64
    }
    fn position_counts(&mut self, axis: usize) -> i64 {
        self.axes[axis].at(Instant::now()).0.round() as i64
    }
    fn is_moving(&mut self, axis: usize) -> bool {
        self.axes[axis].at(Instant::now()).2
    }
    fn start_move(&mut self, axis: usize, m: AxisMove) {
        let now = Instant::now();
        let p0 = self.axes[axis].at(now).0;
        let delta = m.target_counts as f64 - p0;
        self.axes[axis] = Profile::Move {
            t0: now,
            p0,
            dir: delta.signum(),
            dist: delta.abs(),
            v: m.speed_counts_s,
            a: m.accel_counts_s2,
            d: m.decel_counts_s2,
        };
    }
    fn stop(&mut self, axis: usize) {
        let now = Instant::now();
        let (p0, v0, moving) = self.axes[axis].at(now);
        if moving {
            let d = match self.axes[axis] {
                Profile::Move { d, .. } | Profile::Decel { d, .. } => d,
                Profile::Rest(_) => 1.0,
            };
            self.axes[axis] = Profile::Decel { t0: now, p0, v0, d };
        }
    }
    fn define_position(&mut self, axis: usize, counts: i64) {
        self.axes[axis] = Profile::Rest(counts as f64);
    }
}

/// An emulated 8-axis controller on a free loopback port.
fn server(faults: Faults) -> GalilServer {
    server_logging(8, faults, None)
}

/// An emulated controller of `axes` axes, logging its commands to `log`.
fn server_logging(axes: usize, faults: Faults, log: Option<std::path::PathBuf>) -> GalilServer {
    let plant: Arc<Mutex<dyn AxisPlant>> = Arc::new(Mutex::new(TrapezoidPlant::new(axes)));
    let mut s = GalilServer::bind("127.0.0.1:0".parse().unwrap(), plant, faults, log).unwrap();
    s.spawn().unwrap();
    s
}

/// An emulated 8-axis controller with `faults` and the driver connected to it.
fn connected(faults: Faults) -> (GalilServer, Galil) {
    let srv = server(faults);
    let g = Galil::connect(&config(srv.local_addr()), &ranges()).unwrap();
    (srv, g)
}

/// A rotation of tube 1 alone to `alpha_deg` at `speed_deg_s`.
fn tube1_to(alpha_deg: f64, speed_deg_s: f64) -> Move {
    Move {
        alpha_deg: vec![Some(alpha_deg)],
        rotation_speed_deg_s: speed_deg_s,
        ..Move::default()
    }
}

fn config(addr: SocketAddr) -> GalilConfig {
    GalilConfig {
        timeout_s: 0.5,
        accel_deg_s2: 1000.0,
        translation_accel_mm_s2: 200.0,
        ..GalilConfig::new(addr.to_string())
    }
}

fn ranges() -> JointRanges {
    JointRanges {
        alpha_deg: vec![[-180.0, 180.0]; 3],
        beta_mm: vec![[-40.0, 0.0]; 3],
    }
}

fn wait_until_still(g: &mut Galil, within: Duration) {
    let deadline = Instant::now() + within;
    while g.is_moving().unwrap() {
        assert!(Instant::now() < deadline, "still moving after {within:?}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn unix_now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

#[test]
fn a_coordinated_move_arrives_at_its_target_and_the_stream_follows_it() {
    let (mut srv, mut g) = connected(Faults::default());
    g.start_stream(0.005).unwrap();
    g.start_move(&Move {
        alpha_deg: vec![Some(30.0), Some(-15.0), None],
        beta_mm: vec![Some(-2.0), None, None],
        rotation_speed_deg_s: 120.0,
        translation_speed_mm_s: 10.0,
    })
    .unwrap();
    wait_until_still(&mut g, Duration::from_secs(5));
    let end = g.read().unwrap();
    assert_eq!(end.alpha_deg, vec![30.0, -15.0, 0.0]);
    assert_eq!(end.beta_mm, vec![-2.0, 0.0, 0.0]);
    std::thread::sleep(Duration::from_millis(30));
    g.stop_stream().unwrap();
    let samples = g.drain_stream().unwrap();
    assert!(samples.len() > 20, "{} samples", samples.len());
    for w in samples.windows(2) {
        assert!(w[1].time_s > w[0].time_s, "stamps increase");
        assert!(
            w[1].alpha_deg[0] >= w[0].alpha_deg[0],
            "tube 1 α rises to 30°"
        );
        assert!(
            w[1].alpha_deg[1] <= w[0].alpha_deg[1],
            "tube 2 α falls to -15°"
        );
        assert!(
            w[1].beta_mm[0] <= w[0].beta_mm[0],
            "tube 1 β falls to -2 mm"
        );
    }
    for s in &samples {
        // Proportional profiles: every axis is the same fraction of the way
        // (up to the accelerations' rounding to 1024 counts/s²).
        let (fa, fc, fb) = (
            s.alpha_deg[0] / 30.0,
            s.alpha_deg[1] / -15.0,
            s.beta_mm[0] / -2.0,
        );
        assert!((fa - fc).abs() < 0.05 && (fa - fb).abs() < 0.05, "{s:?}");
        assert!(
            (-1e-9..=1.0 + 1e-9).contains(&fa),
            "never past the target: {s:?}"
        );
    }
    let last = samples.last().unwrap();
    assert_eq!(last.alpha_deg, end.alpha_deg);
    // Stamped on the host's Unix clock through the sample-number fit.
    assert!((last.time_s - unix_now()).abs() < 0.5, "{}", last.time_s);
    srv.shutdown();
}

#[test]
fn st_stops_a_move_short_of_its_target_and_is_logged() {
    let (mut srv, mut g) = connected(Faults::default());
    g.start_stream(0.002).unwrap();
    g.start_move(&tube1_to(90.0, 20.0)).unwrap();
    std::thread::sleep(Duration::from_millis(200));
    assert!(g.is_moving().unwrap());
    g.stop().unwrap();
    wait_until_still(&mut g, Duration::from_secs(2));
    let alpha = g.read().unwrap().alpha_deg[0];
    assert!(alpha > 1.0 && alpha < 20.0, "stopped at {alpha}°");
    g.stop_stream().unwrap();
    assert!(
        srv.commands().iter().any(|c| c == "ST"),
        "{:?}",
        srv.commands()
    );
    srv.shutdown();
}

#[test]
fn no_target_beyond_the_software_limits_ever_reaches_the_controller() {
    let (mut srv, mut g) = connected(Faults::default());
    for bad in [200.0, -180.01] {
        let e = g
            .start_move(&Move {
                alpha_deg: vec![None, Some(bad)],
                rotation_speed_deg_s: 50.0,
                ..Move::default()
            })
            .unwrap_err();
        assert!(matches!(e, DeviceError::Limit(_)), "{e:?}");
    }
    g.start_move(&Move {
        alpha_deg: vec![None, Some(5.0)],
        rotation_speed_deg_s: 50.0,
        ..Move::default()
    })
    .unwrap();
    wait_until_still(&mut g, Duration::from_secs(2));
    let cmds = srv.commands();
    let pas: Vec<&String> = cmds.iter().filter(|c| c.starts_with("PA")).collect();
    assert_eq!(pas.len(), 1, "{cmds:?}");
    for pa in pas {
        for (axis, field) in pa[2..].trim().split(',').enumerate() {
            if let Ok(v) = field.parse::<i64>() {
                let limit = if axis % 2 == 0 { 27_000 } else { 358_400 };
                assert!(v.abs() <= limit, "{pa}");
            }
        }
    }
    srv.shutdown();
}

/// A raw client: sends `line` + CR and reads `replies` terminators.
fn ask(s: &mut TcpStream, line: &str, replies: usize) -> Vec<u8> {
    s.write_all(format!("{line}\r").as_bytes()).unwrap();
    let mut out = Vec::new();
    let mut seen = 0;
    let deadline = Instant::now() + Duration::from_secs(2);
    let mut b = [0u8; 1];
    while seen < replies {
        assert!(Instant::now() < deadline, "no reply to {line}: {out:?}");
        if s.read(&mut b).unwrap() == 0 {
            panic!("closed");
        }
        out.push(b[0]);
        if b[0] == b':' || b[0] == b'?' {
            seen += 1;
        }
    }
    out
}

fn ask_text(s: &mut TcpStream, line: &str, replies: usize) -> String {
    String::from_utf8(ask(s, line, replies)).unwrap()
}

#[test]
fn the_emulator_speaks_the_galil_subset_with_its_error_codes() {
    let mut srv = server(Faults::default());
    let mut s = TcpStream::connect(srv.local_addr()).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    // Motors are off at power-up: BG is error 20.
    assert_eq!(ask_text(&mut s, "PA 1000", 1), ":");
    assert_eq!(ask_text(&mut s, "BGA", 1), "?");
    assert_eq!(
        ask_text(&mut s, "TC1", 1),
        "20 Begin not valid with motor off\r\n:"
    );
    // A target beyond FL: begin blocked by the limit, error 22.
    assert_eq!(ask_text(&mut s, "SH A;FL 500", 2), "::");
    assert_eq!(ask_text(&mut s, "BG A", 1), "?");
    assert_eq!(
        ask_text(&mut s, "TC1", 1),
        "22 Begin not possible due to Limit Switch\r\n:"
    );
    // Named syntax, several commands on a line, error 7 while running.
    assert_eq!(
        ask_text(&mut s, "FLA=5000;SPA=2000;ACA=1500;BGA", 4),
        "::::"
    );
    assert_eq!(ask_text(&mut s, "BGA", 1), "?");
    assert_eq!(
        ask_text(&mut s, "TC1", 1),
        "7 Command not valid while running\r\n:"
    );
    assert_eq!(ask_text(&mut s, "MG _BGA", 1), " 1.0000\r\n:");
    assert_eq!(ask_text(&mut s, "SC A", 1), " 0\r\n:");
    let ts: u32 = ask_text(&mut s, "TS A", 1)
        .trim_end_matches(':')
        .trim()
        .parse()
        .unwrap();
    assert_eq!(ts & 0x80, 0x80, "TS bit 7 while moving");
    assert_eq!(ask_text(&mut s, "ST", 1), ":");
    let deadline = Instant::now() + Duration::from_secs(3);
    while ask_text(&mut s, "MG _BGA", 1) != " 0.0000\r\n:" {
        assert!(Instant::now() < deadline);
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_eq!(ask_text(&mut s, "SC A", 1), " 4\r\n:", "stopped by ST");
    // Lower case, unknown commands and variables are error 1; a number out
    // of range is error 6.
    assert_eq!(ask_text(&mut s, "bg", 1), "?");
    assert_eq!(ask_text(&mut s, "TC1", 1), "1 Unrecognized command\r\n:");
    assert_eq!(ask_text(&mut s, "XQ", 1), "?");
    assert_eq!(ask_text(&mut s, "MG _XYZ", 1), "?");
    assert_eq!(ask_text(&mut s, "AC 100", 1), "?");
    assert_eq!(ask_text(&mut s, "TC1", 1), "6 Number out of range\r\n:");
    assert_eq!(ask_text(&mut s, "MG 1", 1), " 1.0000\r\n:");
    assert_eq!(ask_text(&mut s, "MG _BN", 1), " 40123.0000\r\n:");
    // PR is relative to the last commanded position; TP, MG _TPx and
    // _TDx agree once it has arrived.
    assert_eq!(ask_text(&mut s, "DP 0;PR 300;SP 100000;BGA", 4), "::::");
    let deadline = Instant::now() + Duration::from_secs(3);
    while ask_text(&mut s, "MG _BGA", 1) != " 0.0000\r\n:" {
        assert!(Instant::now() < deadline);
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(ask_text(&mut s, "TP", 1).starts_with(" 300, 0, 0"));
    assert_eq!(
        ask_text(&mut s, "MG _TPA,_TDA", 1),
        " 300.0000  300.0000\r\n:"
    );
    // QR: the binary record for the plant's 8 axes, then ':'.
    s.write_all(b"QR\r").unwrap();
    let mut rec = vec![0u8; 82 + 8 * 36 + 1];
    s.read_exact(&mut rec).unwrap();
    assert_eq!(rec.pop(), Some(b':'));
    let d = parse_data_record(&rec).unwrap();
    assert_eq!(d.axis_mask, 0xff);
    assert_eq!(d.axes[0].unwrap().motor_position, 300);
    assert_eq!(rec.len(), 370, "the full 8-axis 4000 record");
    srv.shutdown();
}

#[test]
fn a_rejected_command_after_bg_is_refused_with_its_tc1_reason() {
    let (mut srv, mut g) = connected(Faults {
        reject_command_after_bg: Some(1),
        ..Faults::default()
    });
    g.start_move(&tube1_to(2.0, 50.0)).unwrap();
    let e = g.is_moving().unwrap_err();
    assert_refused(&e, "MG _BGA", "1 Unrecognized command");
    // Only that one command: the driver goes on.
    wait_until_still(&mut g, Duration::from_secs(2));
    assert_eq!(g.read().unwrap().alpha_deg[0], 2.0);
    srv.shutdown();
}

#[test]
fn a_connection_dropped_after_bg_is_reconnected_once_and_the_move_completes() {
    let (mut srv, mut g) = connected(Faults {
        drop_connection_after_bg: Some(1),
        ..Faults::default()
    });
    g.start_move(&tube1_to(3.0, 50.0)).unwrap();
    wait_until_still(&mut g, Duration::from_secs(3));
    assert_eq!(g.read().unwrap().alpha_deg[0], 3.0);
    assert_eq!(g.reconnects(), 1);
    assert_eq!(srv.connections(), 2);
    let cmds = srv.commands();
    assert_eq!(cmds.iter().filter(|c| *c == "EO 0").count(), 2, "{cmds:?}");
    srv.shutdown();
}

#[test]
fn a_connection_dropped_with_the_controller_gone_is_disconnected() {
    let (mut srv, mut g) = connected(Faults {
        drop_connection_after_bg: Some(1),
        ..Faults::default()
    });
    g.start_move(&tube1_to(3.0, 50.0)).unwrap();
    srv.shutdown();
    let e = g.is_moving().unwrap_err();
    assert!(matches!(e, DeviceError::Disconnected { .. }), "{e:?}");
}

#[test]
fn replies_slower_than_the_timeout_are_a_timeout_and_slow_but_timely_ones_work() {
    let mut slow = server(Faults {
        reply_delay_s: 0.3,
        ..Faults::default()
    });
    let cfg = GalilConfig {
        timeout_s: 0.1,
        ..config(slow.local_addr())
    };
    let t0 = Instant::now();
    let e = Galil::connect(&cfg, &ranges()).unwrap_err();
    assert!(matches!(e, DeviceError::Timeout { .. }), "{e:?}");
    assert!(t0.elapsed() < Duration::from_secs(3));
    slow.shutdown();

    let mut ok = server(Faults {
        reply_delay_s: 0.02,
        ..Faults::default()
    });
    let mut g = Galil::connect(&config(ok.local_addr()), &ranges()).unwrap();
    assert_eq!(g.read().unwrap().alpha_deg, vec![0.0; 3]);
    assert_eq!(g.reconnects(), 0);
    ok.shutdown();
}

#[test]
fn identify_against_the_emulator_finds_qr_working() {
    let (mut srv, mut g) = connected(Faults::default());
    let id = g.identify().unwrap();
    assert_eq!(id.serial_number, "40123");
    assert_eq!(id.controller_axes, 8);
    assert!(id.qr_works, "{:?}", id.qr_problem);
    srv.shutdown();
}

#[test]
fn the_command_log_file_gets_every_command_one_per_line() {
    let path = std::env::temp_dir().join(format!(
        "ctcr-galil-log-{}-{}.txt",
        std::process::id(),
        unix_now()
    ));
    let mut srv = server_logging(6, Faults::default(), Some(path.clone()));
    let mut g = Galil::connect(&config(srv.local_addr()), &ranges()).unwrap();
    g.stop().unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    let _ = std::fs::remove_file(&path);
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines, srv.commands());
    assert_eq!(lines.first(), Some(&"EO 0"));
    assert_eq!(lines.last(), Some(&"ST"));
    srv.shutdown();
}

#[test]
fn the_emulator_refuses_non_loopback_addresses() {
    let plant: Arc<Mutex<dyn AxisPlant>> = Arc::new(Mutex::new(TrapezoidPlant::new(4)));
    for addr in ["0.0.0.0:0", "10.1.2.3:23"] {
        let e = GalilServer::bind(
            addr.parse().unwrap(),
            Arc::clone(&plant),
            Faults::default(),
            None,
        )
        .unwrap_err();
        assert!(matches!(e, ServerError::NonLoopback(_)), "{e:?}");
    }
}
