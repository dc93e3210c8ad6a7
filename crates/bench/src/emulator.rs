//! `ctcr emulate`: the simulated bench's world, in real time, served over
//! the real protocols (Galil over loopback TCP, the Aurora and a
//! serial-line sensor over pseudo-terminals), plus a fixture channel that
//! moves the simulated sensor as the operator would (S-1..S-3).
//!
//! The emulators read the same `bench.toml` as `ctcr run` (axes, encoder
//! resolutions, reference pose, the simulated world's settings) and write
//! the bench file that points `ctcr run` at them.

use std::io::{BufRead, BufReader, Write};
use std::net::{SocketAddr, TcpListener};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use ctcr_devices::SensorPose;
use ctcr_drivers::aurora::AuroraConfig;
use ctcr_drivers::galil::GalilConfig;
use ctcr_emulate::aurora::AuroraServer;
use ctcr_emulate::galil::GalilServer;
use ctcr_emulate::plant::Faults;
use ctcr_emulate::serial_lines::LinesServer;
use ctcr_model::Robot;
use ctcr_sensors::SensorKind;
use ctcr_sim::bench::World;
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion};

use crate::hardware::table_into;
use crate::realtime::{
    AxisMap, GalilPlant, LineWorld, RealTimeWorld, TrackerGeometry, TrackerWorld,
};
use crate::{ActuatorsChoice, BenchError, BenchFile, Session};

/// A device `ctcr emulate` can serve.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Emulated {
    /// The Galil DMC-4080 on loopback TCP.
    Galil,
    /// The NDI Aurora on a pty.
    Aurora,
    /// A serial-line sensor (inductive or Hall) on a pty.
    SerialLines,
}

impl std::str::FromStr for Emulated {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "galil" => Ok(Self::Galil),
            "aurora" | "ndi-aurora" => Ok(Self::Aurora),
            "serial-lines" => Ok(Self::SerialLines),
            other => Err(format!(
                "'{other}' is not an emulated device; use galil, aurora or serial-lines"
            )),
        }
    }
}

/// How to emulate.
#[derive(Debug, Clone, Default)]
pub struct EmulateOptions {
    /// The devices to serve (with a sensor, also the fixture channel).
    pub devices: Vec<Emulated>,
    /// Galil listen address; default the bench file's loopback
    /// `[actuators] address`, else 127.0.0.1 on a free port.
    pub galil_listen: Option<SocketAddr>,
    /// Fixture listen address; default the bench file's `[operator]
    /// address`, else 127.0.0.1 on a free port.
    pub fixture_listen: Option<SocketAddr>,
    /// Faults to inject.
    pub faults: Faults,
    /// Append every Galil command received to this file.
    pub galil_log: Option<PathBuf>,
}

/// Running emulators.
pub struct Emulators {
    world: Arc<RealTimeWorld>,
    galil: Option<GalilServer>,
    aurora: Option<AuroraServer>,
    lines: Option<LinesServer>,
    fixture: Option<FixtureServer>,
    links: Vec<PathBuf>,
    bench_toml: String,
}

fn loopback(addr: &str) -> Option<SocketAddr> {
    let with_port = if addr.contains(':') {
        addr.to_string()
    } else {
        format!("{addr}:23")
    };
    with_port
        .parse::<SocketAddr>()
        .ok()
        .filter(|a| a.ip().is_loopback())
}

fn any_port() -> SocketAddr {
    SocketAddr::from(([127, 0, 0, 1], 0))
}

/// A symlink at `at` to the pty `target`, so that a bench file can name a
/// fixed port; an existing file that is not such a link is left alone.
fn link_pty(at: &Path, target: &str) -> Result<(), BenchError> {
    if let Ok(meta) = std::fs::symlink_metadata(at) {
        if !meta.file_type().is_symlink() {
            return Err(BenchError::Config(format!(
                "{} exists and is not a link to an emulator's pty; name another port in the bench file",
                at.display()
            )));
        }
        std::fs::remove_file(at)
            .map_err(|e| BenchError::Config(format!("cannot replace {}: {e}", at.display())))?;
    }
    std::os::unix::fs::symlink(target, at)
        .map_err(|e| BenchError::Config(format!("cannot link {}: {e}", at.display())))
}

fn isometry(r: &ctcr_drivers::aurora::ReferenceToBase) -> Isometry3<f64> {
    let m = Matrix3::from_fn(|i, j| r.rotation[i][j]);
    let rot = Rotation3::from_matrix(&m);
    Isometry3::from_parts(
        Translation3::new(
            r.translation_mm[0],
            r.translation_mm[1],
            r.translation_mm[2],
        ),
        UnitQuaternion::from_rotation_matrix(&rot),
    )
}

impl Emulators {
    /// Starts the world and the servers for `robot` on `bench` (the text
    /// `bench_text` is the template of [`Emulators::bench_toml`]).
    pub fn start(
        robot: &Robot,
        bench: &BenchFile,
        bench_text: &str,
        opts: &EmulateOptions,
    ) -> Result<Self, BenchError> {
        let wants = |d| opts.devices.contains(&d);
        if opts.devices.is_empty() {
            return Err(BenchError::Config(
                "name what to emulate: galil, aurora and/or serial-lines".into(),
            ));
        }
        if wants(Emulated::Aurora) && wants(Emulated::SerialLines) {
            return Err(BenchError::Config(
                "emulate one sensor at a time: aurora or serial-lines".into(),
            ));
        }
        let mut table: toml::Table = bench_text.parse().map_err(|e: toml::de::Error| {
            BenchError::Config(crate::config::toml_error(bench_text, &e))
        })?;
        let kind = if wants(Emulated::Aurora) {
            SensorKind::Em
        } else if wants(Emulated::SerialLines) {
            match bench.sensor_kind()? {
                SensorKind::Em => {
                    return Err(BenchError::Config(
                        "serial-lines emulates an inductive or Hall sensor; set [sensor] kind"
                            .into(),
                    ))
                }
                k => k,
            }
        } else {
            bench.sim.sensor
        };
        let mut cfg = bench.sim.clone();
        cfg.sensor = kind;
        // A device samples on its own regular clock; the host's stamps
        // come from the drivers' clock fits.
        cfg.sensor_jitter = 0.0;
        if kind == SensorKind::Em {
            cfg.sensor_period_s = Some(TrackerWorld::frame_period_s(cfg.sensor_period()));
        }
        let session = Session::new(
            robot,
            "",
            BenchFile {
                sim: cfg.clone(),
                ..BenchFile::default()
            },
            Path::new("."),
        );
        let plan = session.plan()?;
        let truth = crate::session::true_robot(robot, &cfg);
        // The fixture lines the sensor up with the actual tip as the
        // simulated operator does: a PLACE at a tube's planned pose goes
        // to that tube's aligned pose.
        let aligned: Vec<([f64; 3], SensorPose)> = plan
            .tubes
            .iter()
            .map(|tp| {
                let pose = crate::session::aligned_sensor_pose(robot, &truth, kind, tp);
                (tp.sensor_pose.position_mm, pose)
            })
            .collect();
        let world = RealTimeWorld::new(World::build(
            truth,
            cfg,
            &plan.retract_beta_mm,
            plan.first_sensor_pose(),
        )?);
        let mut me = Self {
            world: world.clone(),
            galil: None,
            aurora: None,
            lines: None,
            fixture: None,
            links: Vec::new(),
            bench_toml: String::new(),
        };
        let err = |e: &dyn std::fmt::Display| BenchError::Config(e.to_string());
        if wants(Emulated::Galil) {
            let given = match &bench.actuators {
                ActuatorsChoice::Galil(t) => Some(t.clone()),
                ActuatorsChoice::Sim => None,
            };
            let gcfg: GalilConfig = match &given {
                Some(t) => table_into(t, "actuators")?,
                None => GalilConfig::new("127.0.0.1"),
            };
            let map = AxisMap {
                rotation_axes: gcfg.rotation_axes.clone(),
                translation_axes: gcfg.translation_axes.clone(),
                counts_per_deg: gcfg.counts_per_deg,
                counts_per_mm: gcfg.counts_per_mm,
                translation_zero_mm: gcfg.translation_zero_mm,
            };
            let plant = GalilPlant::new(world.clone(), map)
                .map_err(|e| BenchError::Config(format!("[actuators]: {e}")))?;
            let listen = opts
                .galil_listen
                .or_else(|| given.as_ref().and(loopback(&gcfg.address)))
                .unwrap_or_else(any_port);
            let mut server = GalilServer::bind(
                listen,
                Arc::new(Mutex::new(plant)),
                opts.faults.clone(),
                opts.galil_log.clone(),
            )
            .map_err(|e| err(&e))?;
            server.spawn().map_err(|e| err(&e))?;
            let mut t = given.unwrap_or_default();
            t.insert("driver".into(), "galil".into());
            t.insert("address".into(), server.local_addr().to_string().into());
            table.insert("actuators".into(), t.into());
            me.galil = Some(server);
        }
        let sensor_table = table.get("sensor").and_then(|v| v.as_table()).cloned();
        let wanted_port = sensor_table
            .as_ref()
            .and_then(|t| t.get("port"))
            .and_then(|v| v.as_str())
            .map(PathBuf::from);
        if wants(Emulated::Aurora) {
            let given = sensor_table
                .clone()
                .filter(|t| t.get("driver").and_then(|d| d.as_str()) == Some("ndi-aurora"));
            let reference = match &given {
                Some(t) => isometry(&table_into::<AuroraConfig>(t, "sensor")?.reference_to_base),
                None => Isometry3::identity(),
            };
            let tracker =
                TrackerWorld::new(world.clone(), TrackerGeometry::beside_the_robot(reference))
                    .map_err(|e| err(&e))?;
            let mut server =
                AuroraServer::open_pty(Arc::new(Mutex::new(tracker)), opts.faults.clone())
                    .map_err(|e| err(&e))?;
            server.spawn().map_err(|e| err(&e))?;
            let port = me.serve_pty_at(wanted_port.as_deref(), server.device_path())?;
            let mut t = given.unwrap_or_else(|| {
                let mut t = toml::Table::new();
                t.insert("tool".into(), "TIPCOIL1".into());
                t.insert("reference".into(), "REFTOOL1".into());
                t
            });
            t.insert("driver".into(), "ndi-aurora".into());
            t.insert("port".into(), port.into());
            table.insert("sensor".into(), t.into());
            me.aurora = Some(server);
        }
        if wants(Emulated::SerialLines) {
            let lines = LineWorld::new(world.clone()).map_err(|e| err(&e))?;
            let mut server =
                LinesServer::open_pty(Arc::new(Mutex::new(lines)), opts.faults.clone())
                    .map_err(|e| err(&e))?;
            server.spawn().map_err(|e| err(&e))?;
            let port = me.serve_pty_at(wanted_port.as_deref(), server.device_path())?;
            let mut t = sensor_table.clone().unwrap_or_default();
            t.insert("driver".into(), "serial-lines".into());
            t.insert("kind".into(), kind.to_string().into());
            t.insert("port".into(), port.into());
            table.insert("sensor".into(), t.into());
            me.lines = Some(server);
        }
        if wants(Emulated::Aurora) || wants(Emulated::SerialLines) {
            let listen = opts
                .fixture_listen
                .or_else(|| {
                    let op = table.get("operator")?.as_table()?;
                    loopback(op.get("address")?.as_str()?)
                })
                .unwrap_or_else(any_port);
            let fixture = FixtureServer::start(listen, world.clone(), aligned)?;
            let mut t = toml::Table::new();
            t.insert("driver".into(), "emulator".into());
            t.insert("address".into(), fixture.addr.to_string().into());
            table.insert("operator".into(), t.into());
            me.fixture = Some(fixture);
        }
        // A top-level `sensor = "kind"` (the simulated sensor) was replaced
        // by the [sensor] table above when a sensor is emulated.
        me.bench_toml = toml::to_string(&table).map_err(|e| err(&e))?;
        Ok(me)
    }

    fn serve_pty_at(&mut self, wanted: Option<&Path>, pty: &str) -> Result<String, BenchError> {
        match wanted {
            // A port under /dev is a real device's name: serve the pty's own.
            Some(p) if !p.starts_with("/dev") => {
                link_pty(p, pty)?;
                self.links.push(p.to_path_buf());
                Ok(p.display().to_string())
            }
            _ => Ok(pty.to_string()),
        }
    }

    /// The bench file that points `ctcr run` at these emulators.
    pub fn bench_toml(&self) -> &str {
        &self.bench_toml
    }

    /// The true home of each tube (deg, joint reading).
    pub fn true_home_deg(&self) -> Vec<f64> {
        self.world.peek(|w| w.true_home_deg().to_vec())
    }

    /// The seed of the world.
    pub fn seed(&self) -> u64 {
        self.world.peek(|w| w.config().seed)
    }

    /// Every command the Galil emulator received.
    pub fn galil_commands(&self) -> Vec<String> {
        self.galil
            .as_ref()
            .map(|g| g.commands())
            .unwrap_or_default()
    }

    /// Where each server listens, for the operator: (device, address).
    pub fn endpoints(&self) -> Vec<(&'static str, String)> {
        let mut v = Vec::new();
        if let Some(g) = &self.galil {
            v.push(("galil", g.local_addr().to_string()));
        }
        if let Some(a) = &self.aurora {
            v.push(("aurora", a.device_path().to_string()));
        }
        if let Some(l) = &self.lines {
            v.push(("serial-lines", l.device_path().to_string()));
        }
        if let Some(f) = &self.fixture {
            v.push(("fixture", f.addr.to_string()));
        }
        v
    }

    /// Stops every server and removes the pty links.
    pub fn shutdown(&mut self) {
        if let Some(g) = self.galil.as_mut() {
            g.shutdown();
        }
        if let Some(a) = self.aurora.as_mut() {
            a.shutdown();
        }
        if let Some(l) = self.lines.as_mut() {
            let _ = l.shutdown();
        }
        if let Some(f) = self.fixture.as_mut() {
            f.shutdown();
        }
        for l in self.links.drain(..) {
            let _ = std::fs::remove_file(l);
        }
    }
}

impl Drop for Emulators {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// The fixture channel: a loopback line protocol through which the
/// emulated bench's operator places the simulated sensor.
///
/// Requests, one line each: `PLACE x y z` (mm, base frame) → `OK`;
/// `TRUTH` → `TRUTH h1 h2 …` (true homes, deg). Anything else → `ERR …`.
struct FixtureServer {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl FixtureServer {
    fn start(
        addr: SocketAddr,
        world: Arc<RealTimeWorld>,
        aligned: Vec<([f64; 3], SensorPose)>,
    ) -> Result<Self, BenchError> {
        if !addr.ip().is_loopback() {
            return Err(BenchError::Config(format!(
                "the fixture channel listens on loopback only, not {addr}"
            )));
        }
        let io = |e: std::io::Error| BenchError::Config(format!("fixture channel on {addr}: {e}"));
        let listener = TcpListener::bind(addr).map_err(io)?;
        listener.set_nonblocking(true).map_err(io)?;
        let addr = listener.local_addr().map_err(io)?;
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::spawn(move || {
            while !flag.load(Ordering::SeqCst) {
                match listener.accept() {
                    Ok((s, _)) => {
                        let _ = s.set_nonblocking(false);
                        let _ = s.set_read_timeout(Some(Duration::from_secs(2)));
                        serve_fixture(s, &world, &aligned);
                    }
                    Err(_) => std::thread::sleep(Duration::from_millis(10)),
                }
            }
        });
        Ok(Self {
            addr,
            stop,
            thread: Some(thread),
        })
    }

    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn serve_fixture(
    stream: std::net::TcpStream,
    world: &RealTimeWorld,
    aligned: &[([f64; 3], SensorPose)],
) {
    let Ok(mut out) = stream.try_clone() else {
        return;
    };
    let mut line = String::new();
    if BufReader::new(stream).read_line(&mut line).is_err() {
        return;
    }
    let words: Vec<&str> = line.split_whitespace().collect();
    let reply = match words.as_slice() {
        ["PLACE", x, y, z] => match (x.parse::<f64>(), y.parse::<f64>(), z.parse::<f64>()) {
            (Ok(x), Ok(y), Ok(z)) if x.is_finite() && y.is_finite() && z.is_finite() => {
                let asked = [x, y, z];
                let pose = aligned
                    .iter()
                    .find(|(planned, _)| {
                        planned
                            .iter()
                            .zip(&asked)
                            .all(|(a, b)| (a - b).abs() < 1e-6)
                    })
                    .map_or(SensorPose { position_mm: asked }, |(_, p)| *p);
                world.with(|w| w.place_sensor(pose));
                "OK".to_string()
            }
            _ => "ERR PLACE takes three finite numbers (mm)".to_string(),
        },
        ["TRUTH"] => {
            let h = world.peek(|w| w.true_home_deg().to_vec());
            let list: Vec<String> = h.iter().map(|v| v.to_string()).collect();
            format!("TRUTH {}", list.join(" "))
        }
        _ => "ERR unknown request; use PLACE x y z or TRUTH".to_string(),
    };
    let _ = out.write_all(format!("{reply}\n").as_bytes());
}
