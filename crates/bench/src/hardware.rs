//! A bench of real drivers (or of the same drivers talking to the protocol
//! emulators), built from `bench.toml`, and the workflow run on it.

use std::io::{BufRead, BufReader, Write};
use std::net::TcpStream;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use ctcr_devices::{Actuators, DeviceError, Sensor, WallClock};
use ctcr_drivers::aurora::{Aurora, AuroraConfig};
use ctcr_drivers::galil::{Galil, GalilConfig};
use ctcr_drivers::mcp3008::{self, Mcp3008Config};
use ctcr_drivers::serial_lines::{SerialLines, SerialLinesConfig};
use ctcr_drivers::tle493d::{self, Tle493dConfig};
use ctcr_workflow::session::SessionResult;
use ctcr_workflow::{run, Bench, Operator, RunSpec, Step, TubePlan, WorkflowError};
use serde::de::DeserializeOwned;

use crate::session::{joint_ranges, limits, max_rounds, motion};
use crate::{ActuatorsChoice, BenchError, BenchFile, OperatorChoice, SensorChoice, Session};

/// The connected devices of a real bench.
pub struct Devices {
    /// The actuation unit's driver.
    pub actuators: Box<dyn Actuators + Send>,
    /// The sensor's driver.
    pub sensor: Box<dyn Sensor + Send>,
}

impl Devices {
    /// The devices as the workflow's bench, on wall-clock time.
    pub fn bench<'a>(
        &'a mut self,
        clock: &'a WallClock,
        operator: &'a mut dyn Operator,
    ) -> Bench<'a> {
        Bench {
            actuators: self.actuators.as_mut(),
            sensor: self.sensor.as_mut(),
            clock,
            operator,
        }
    }
}

/// What `ctcr devices check` reports of each device.
#[derive(Debug, Clone)]
pub enum Identity {
    /// The motion controller.
    Galil(ctcr_drivers::galil::GalilIdentity),
    /// The tracker.
    NdiAurora(ctcr_drivers::aurora::AuroraIdentity),
    /// A serial-line sensor.
    SerialLines(ctcr_drivers::serial_lines::SerialLinesIdentity),
    /// An MCP3008 or TLE493D polled on its bus: what it delivered.
    BusSensor {
        /// Samples delivered in the measuring window.
        samples: usize,
        /// Their rate (Hz).
        rate_hz: f64,
    },
}

/// A device table as its driver's settings; errors name the table.
pub(crate) fn table_into<T: DeserializeOwned>(
    t: &toml::Table,
    name: &str,
) -> Result<T, BenchError> {
    toml::Value::Table(t.clone())
        .try_into()
        .map_err(|e: toml::de::Error| BenchError::Config(format!("[{name}]: {}", e.message())))
}

impl BenchFile {
    /// Checks every device table against its driver's settings without
    /// connecting (`ctcr plan`, and before a run asks for confirmation).
    pub fn check(&self) -> Result<(), BenchError> {
        match &self.actuators {
            ActuatorsChoice::Sim => {}
            ActuatorsChoice::Galil(t) => {
                table_into::<GalilConfig>(t, "actuators")?
                    .validate()
                    .map_err(|e| BenchError::Config(format!("[actuators]: {e}")))?;
            }
        }
        match &self.sensor {
            SensorChoice::Sim => {}
            SensorChoice::Aurora(t) => {
                let c: AuroraConfig = table_into(t, "sensor")?;
                if let Some(p) = c.problem() {
                    return Err(BenchError::Config(format!("[sensor]: {p}")));
                }
            }
            SensorChoice::SerialLines(t) => {
                table_into::<SerialLinesConfig>(t, "sensor")?;
            }
            SensorChoice::Mcp3008(t) => {
                table_into::<Mcp3008Config>(t, "sensor")?;
            }
            SensorChoice::Tle493d(t) => {
                table_into::<Tle493dConfig>(t, "sensor")?;
            }
        }
        Ok(())
    }
}

/// Connects every device of a real bench for `robot`: the controller gets
/// its software limits from the robot's joint ranges before anything moves.
pub fn connect(bench: &BenchFile, robot: &ctcr_model::Robot) -> Result<Devices, BenchError> {
    bench.check()?;
    let ranges = joint_ranges(robot, &bench.sim);
    let actuators: Box<dyn Actuators + Send> = match &bench.actuators {
        ActuatorsChoice::Galil(t) => {
            let cfg: GalilConfig = table_into(t, "actuators")?;
            if cfg.tubes() != robot.len() {
                return Err(BenchError::Config(format!(
                    "[actuators] names {} rotation axes for a robot of {} tubes",
                    cfg.tubes(),
                    robot.len()
                )));
            }
            Box::new(Galil::connect(&cfg, &ranges)?)
        }
        ActuatorsChoice::Sim => {
            return Err(BenchError::Config(
                "the simulated actuators run only on the simulated bench".into(),
            ))
        }
    };
    let sensor = connect_sensor(bench)?;
    Ok(Devices { actuators, sensor })
}

fn connect_sensor(bench: &BenchFile) -> Result<Box<dyn Sensor + Send>, BenchError> {
    Ok(match &bench.sensor {
        SensorChoice::Aurora(t) => Box::new(Aurora::open(table_into(t, "sensor")?)?),
        SensorChoice::SerialLines(t) => Box::new(SerialLines::open(&table_into(t, "sensor")?)?),
        SensorChoice::Mcp3008(t) => Box::new(mcp3008::open(&table_into(t, "sensor")?)?),
        SensorChoice::Tle493d(t) => Box::new(tle493d::open(&table_into(t, "sensor")?)?),
        SensorChoice::Sim => {
            return Err(BenchError::Config(
                "the simulated sensor runs only on the simulated bench".into(),
            ))
        }
    })
}

/// Connects to each device in turn and identifies it (`ctcr devices
/// check`): one entry per device, its identity or what is wrong.
pub fn identify(
    bench: &BenchFile,
    robot: &ctcr_model::Robot,
) -> Vec<(&'static str, Result<Identity, BenchError>)> {
    let ranges = joint_ranges(robot, &bench.sim);
    let mut out = Vec::new();
    if let ActuatorsChoice::Galil(t) = &bench.actuators {
        let id = table_into::<GalilConfig>(t, "actuators").and_then(|cfg| {
            let mut g = Galil::connect(&cfg, &ranges)?;
            Ok(Identity::Galil(g.identify()?))
        });
        out.push(("actuators", id));
    }
    let sensor = match &bench.sensor {
        SensorChoice::Aurora(t) => Some(table_into::<AuroraConfig>(t, "sensor").and_then(|c| {
            let mut a = Aurora::open(c)?;
            Ok(Identity::NdiAurora(a.identify()?))
        })),
        SensorChoice::SerialLines(t) => {
            Some(table_into::<SerialLinesConfig>(t, "sensor").and_then(|c| {
                let mut s = SerialLines::open(&c)?;
                Ok(Identity::SerialLines(s.identify()?))
            }))
        }
        SensorChoice::Mcp3008(_) | SensorChoice::Tle493d(_) => {
            Some(connect_sensor(bench).and_then(|mut s| {
                // A bus sensor has no identity to ask for: it shows itself
                // by delivering samples at its rate.
                const WINDOW_S: f64 = 0.5;
                s.start()?;
                std::thread::sleep(Duration::from_secs_f64(WINDOW_S));
                let samples = s.drain()?.len();
                s.stop()?;
                Ok(Identity::BusSensor {
                    samples,
                    rate_hz: samples as f64 / WINDOW_S,
                })
            }))
        }
        SensorChoice::Sim => None,
    };
    if let Some(s) = sensor {
        out.push(("sensor", s));
    }
    out
}

/// The emulator's fixture channel as the operator: it moves the simulated
/// sensor where the plan says (S-1..S-3 without a person).
pub struct FixtureOperator {
    address: String,
}

impl FixtureOperator {
    /// The fixture channel at `address` (host:port, loopback).
    pub fn new(address: &str) -> Self {
        Self {
            address: address.to_string(),
        }
    }

    /// Sends one line and returns the reply line.
    pub fn request(&self, line: &str) -> Result<String, DeviceError> {
        let dev = || "emulator fixture".to_string();
        let addr = self.address.parse().map_err(|e| DeviceError::Other {
            device: dev(),
            detail: format!("address {}: {e}", self.address),
        })?;
        let mut s = TcpStream::connect_timeout(&addr, Duration::from_secs(2)).map_err(|e| {
            DeviceError::Disconnected {
                device: dev(),
                detail: format!("{}: {e}", self.address),
            }
        })?;
        s.set_read_timeout(Some(Duration::from_secs(2))).ok();
        let io = |e: std::io::Error| DeviceError::Disconnected {
            device: dev(),
            detail: e.to_string(),
        };
        s.write_all(format!("{line}\n").as_bytes()).map_err(io)?;
        let mut reply = String::new();
        BufReader::new(s).read_line(&mut reply).map_err(io)?;
        Ok(reply.trim().to_string())
    }
}

impl Operator for FixtureOperator {
    fn place_sensor(&mut self, _tube: usize, tp: &TubePlan) -> Result<(), WorkflowError> {
        let [x, y, z] = tp.sensor_pose.position_mm;
        let reply = self.request(&format!("PLACE {x} {y} {z}"))?;
        if reply != "OK" {
            return Err(WorkflowError::Device(DeviceError::Protocol {
                device: "emulator fixture".into(),
                command: "PLACE".into(),
                detail: reply,
            }));
        }
        Ok(())
    }
}

/// The operator a real bench uses: the emulator's fixture channel when
/// the bench names it, else `person`.
pub fn operator_for<'a>(
    bench: &BenchFile,
    person: &'a mut dyn Operator,
    fixture: &'a mut Option<FixtureOperator>,
) -> &'a mut dyn Operator {
    if let OperatorChoice::Emulator { address } = &bench.operator {
        *fixture = Some(FixtureOperator::new(address));
    }
    match fixture.as_mut() {
        Some(f) => f,
        None => person,
    }
}

/// Runs the whole workflow on connected devices with wall-clock time.
/// `operator` is asked to place the sensor before each tube, unless the
/// bench names the emulator's fixture channel as its operator.
pub fn run_on_devices(
    session: &Session,
    devices: &mut Devices,
    operator: &mut dyn Operator,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&Step),
) -> Result<SessionResult, WorkflowError> {
    let the_plan = crate::simulated::plan_of(session)?;
    let info = session.info(&the_plan);
    let mut fixture = None;
    let operator = operator_for(&session.bench, operator, &mut fixture);
    let clock = WallClock;
    let mut bench = devices.bench(&clock, operator);
    let spec = RunSpec {
        robot: &session.robot,
        plan: &the_plan,
        limits: &limits(&session.bench.sim),
        motion: &motion(&session.bench),
        max_rounds: max_rounds(&session.bench),
        dir: &session.dir,
        info: &info,
        resume: session.resume,
    };
    let mut result = match crate::session::completed_rounds(session, &info)? {
        Some(done) => done,
        None => run(&spec, &mut bench, stop, progress)?,
    };
    crate::session::level2_phase(
        session,
        &mut result,
        &the_plan,
        &mut bench,
        stop,
        progress,
        None,
    )?;
    Ok(result)
}
