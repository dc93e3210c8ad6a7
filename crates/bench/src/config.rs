//! `bench.toml`: which implementation drives each device.
//!
//! ```toml
//! # The simulated world's settings stay top-level keys (seed, backlash_deg,
//! # sensor = "hall", …); a file with nothing else is the simulated bench.
//! alpha_limit_deg = 180
//!
//! [actuators]          # driver = "sim" | "galil"
//! driver = "galil"
//! address = "192.168.0.40"
//!
//! [sensor]             # driver = "sim" | "ndi-aurora" | "serial-lines" | "mcp3008" | "tle493d"
//! driver = "ndi-aurora"
//! port = "/dev/ttyUSB0"
//! tool = 1
//!
//! [workflow]           # on any bench
//! rotation_speed_deg_s = 16.7
//! max_rounds = 5
//!
//! [operator]           # driver = "terminal" (default on hardware) | "emulator"
//! ```
//!
//! Each device table is kept as TOML until the bench is built, so that a
//! `bench.toml` for hardware parses (and `ctcr plan` works) on a machine
//! without the hardware; its keys are checked by the driver's own config
//! type when the bench is built (and by [`BenchFile::check`]).

use ctcr_sensors::SensorKind;
use ctcr_sim::bench::BenchConfig;
use serde::{Deserialize, Serialize};

use crate::BenchError;

/// The device tables of `bench.toml` that select implementations.
const DEVICE_TABLES: [&str; 4] = ["actuators", "sensor", "workflow", "operator"];

/// Which implementation drives the actuation unit.
#[derive(Debug, Clone, PartialEq)]
pub enum ActuatorsChoice {
    /// The simulated bench's actuators.
    Sim,
    /// A Galil DMC-40x0 over TCP; the `[actuators]` table.
    Galil(toml::Table),
}

/// Which implementation is the calibration sensor.
#[derive(Debug, Clone, PartialEq)]
pub enum SensorChoice {
    /// The simulated bench's sensor.
    Sim,
    /// An NDI Aurora over serial (EM).
    Aurora(toml::Table),
    /// A microcontroller streaming text lines (inductive or Hall).
    SerialLines(toml::Table),
    /// An MCP3008 ADC on spidev (inductive).
    Mcp3008(toml::Table),
    /// A TLE493D on I²C (Hall).
    Tle493d(toml::Table),
}

/// Who performs S-1..S-3 (placing the sensor) between tubes.
#[derive(Debug, Clone, PartialEq)]
pub enum OperatorChoice {
    /// The simulated bench places its own sensor.
    Sim,
    /// A person at the terminal, prompted (the default on hardware).
    Terminal,
    /// The protocol emulator's fixture channel moves its simulated sensor
    /// (`address` = host:port of `ctcr emulate --fixture`).
    Emulator {
        /// Loopback address of the emulator's fixture channel.
        address: String,
    },
}

/// The `[workflow]` table: settings of the calibration motion on any bench.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorkflowTable {
    /// Rotation speed during S-7 (deg/s); default the paper's 16.7.
    pub rotation_speed_deg_s: Option<f64>,
    /// Most calibration rounds (1 = the paper's single pass); default 5.
    pub max_rounds: Option<usize>,
    /// Encoder stream period (s); default 2 ms.
    pub encoder_period_s: Option<f64>,
    /// Rest before, between and after the passes (s); default 1.
    pub rest_s: Option<f64>,
    /// Speed of positioning moves (deg/s); default 30.
    pub positioning_speed_deg_s: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct OperatorTable {
    driver: String,
    address: Option<String>,
}

/// A parsed `bench.toml`.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchFile {
    /// The simulated world's settings (top-level keys): the whole bench on
    /// the simulated bench, the world served by `ctcr emulate`, and the
    /// joint limit (`alpha_limit_deg`) on any bench.
    pub sim: BenchConfig,
    /// The actuation unit's implementation.
    pub actuators: ActuatorsChoice,
    /// The sensor's implementation.
    pub sensor: SensorChoice,
    /// `[workflow]`.
    pub workflow: WorkflowTable,
    /// `[operator]`.
    pub operator: OperatorChoice,
}

impl Default for BenchFile {
    fn default() -> Self {
        Self {
            sim: BenchConfig::default(),
            actuators: ActuatorsChoice::Sim,
            sensor: SensorChoice::Sim,
            workflow: WorkflowTable::default(),
            operator: OperatorChoice::Sim,
        }
    }
}

/// "line L, column C: message" for a TOML error in `text`.
pub fn toml_error(text: &str, e: &toml::de::Error) -> String {
    match e.span() {
        Some(span) => {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let column = before.len() - before.rfind('\n').map(|k| k + 1).unwrap_or(0) + 1;
            format!("line {line}, column {column}: {}", e.message())
        }
        None => e.message().to_string(),
    }
}

fn driver_of(table: &toml::Table, name: &str) -> Result<String, BenchError> {
    match table.get("driver") {
        Some(toml::Value::String(s)) => Ok(s.clone()),
        Some(_) => Err(BenchError::Config(format!(
            "[{name}] driver must be a string"
        ))),
        None => Err(BenchError::Config(format!(
            "[{name}] needs a driver key (e.g. driver = \"sim\")"
        ))),
    }
}

impl BenchFile {
    /// Parses `bench.toml` text.
    pub fn from_toml_str(text: &str) -> Result<Self, BenchError> {
        let mut table: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| BenchError::Config(toml_error(text, &e)))?;
        let mut take = |k: &str| -> Result<Option<toml::Table>, BenchError> {
            match table.get(k) {
                Some(toml::Value::Table(_)) => match table.remove(k) {
                    Some(toml::Value::Table(t)) => Ok(Some(t)),
                    _ => Ok(None),
                },
                // `sensor = "hall"` is the simulated sensor's kind.
                Some(_) if k == "sensor" => Ok(None),
                Some(_) => Err(BenchError::Config(format!("{k} must be a table ([{k}])"))),
                None => Ok(None),
            }
        };
        let [actuators, sensor, workflow, operator] = DEVICE_TABLES.map(&mut take);
        let (actuators, mut sensor, workflow, operator) =
            (actuators?, sensor?, workflow?, operator?);
        // A `[sensor] driver = "sim"` table may carry the simulated kind.
        let mut sim_kind = None;
        if let Some(t) = sensor.as_mut() {
            if driver_of(t, "sensor")? == "sim" {
                sim_kind = t.remove("kind");
                t.remove("driver");
                if let Some(k) = t.keys().next() {
                    return Err(BenchError::Config(format!(
                        "[sensor] with driver = \"sim\" takes only kind, not {k}"
                    )));
                }
            }
        }
        if let Some(k) = sim_kind {
            table.insert("sensor".into(), k);
        }
        let sim: BenchConfig = toml::Value::Table(table)
            .try_into()
            .map_err(|e: toml::de::Error| BenchError::Config(e.message().to_string()))?;
        sim.validate()
            .map_err(|e| BenchError::Config(e.to_string()))?;
        let actuators = match actuators {
            None => ActuatorsChoice::Sim,
            Some(t) => match driver_of(&t, "actuators")?.as_str() {
                "sim" if t.len() == 1 => ActuatorsChoice::Sim,
                "sim" => {
                    return Err(BenchError::Config(
                        "[actuators] with driver = \"sim\" takes no other keys (the simulated actuators are set by the top-level keys)".into(),
                    ))
                }
                "galil" => ActuatorsChoice::Galil(t),
                other => {
                    return Err(BenchError::Config(format!(
                        "[actuators] driver = \"{other}\" is unknown; use \"sim\" or \"galil\""
                    )))
                }
            },
        };
        let sensor = match sensor {
            None => SensorChoice::Sim,
            Some(t) => match driver_of(&t, "sensor").unwrap_or_default().as_str() {
                "" | "sim" => SensorChoice::Sim,
                "ndi-aurora" => SensorChoice::Aurora(t),
                "serial-lines" => SensorChoice::SerialLines(t),
                "mcp3008" => SensorChoice::Mcp3008(t),
                "tle493d" => SensorChoice::Tle493d(t),
                other => return Err(BenchError::Config(format!(
                    "[sensor] driver = \"{other}\" is unknown; use \"sim\", \"ndi-aurora\", \"serial-lines\", \"mcp3008\" or \"tle493d\""
                ))),
            },
        };
        let workflow: WorkflowTable = match workflow {
            None => WorkflowTable::default(),
            Some(t) => toml::Value::Table(t)
                .try_into()
                .map_err(|e: toml::de::Error| {
                    BenchError::Config(format!("[workflow]: {}", e.message()))
                })?,
        };
        for (key, v) in [
            ("rotation_speed_deg_s", workflow.rotation_speed_deg_s),
            ("positioning_speed_deg_s", workflow.positioning_speed_deg_s),
        ] {
            if let Some(v) = v {
                if !(v.is_finite() && (0.1..=360.0).contains(&v)) {
                    return Err(BenchError::Config(format!(
                        "[workflow] {key} must lie between 0.1 and 360"
                    )));
                }
            }
        }
        if let Some(r) = workflow.max_rounds {
            if !(1..=20).contains(&r) {
                return Err(BenchError::Config(
                    "[workflow] max_rounds must lie between 1 and 20".into(),
                ));
            }
        }
        if let Some(p) = workflow.encoder_period_s {
            if !(p.is_finite() && (1e-4..=0.1).contains(&p)) {
                return Err(BenchError::Config(
                    "[workflow] encoder_period_s must lie between 0.1 ms and 100 ms".into(),
                ));
            }
        }
        if let Some(r) = workflow.rest_s {
            if !(r.is_finite() && (0.05..=30.0).contains(&r)) {
                return Err(BenchError::Config(
                    "[workflow] rest_s must lie between 0.05 and 30 s".into(),
                ));
            }
        }
        let simulated = actuators == ActuatorsChoice::Sim && sensor == SensorChoice::Sim;
        let operator = match operator {
            None if simulated => OperatorChoice::Sim,
            None => OperatorChoice::Terminal,
            Some(t) => {
                let o: OperatorTable =
                    toml::Value::Table(t)
                        .try_into()
                        .map_err(|e: toml::de::Error| {
                            BenchError::Config(format!("[operator]: {}", e.message()))
                        })?;
                match (o.driver.as_str(), o.address) {
                    ("sim", None) if simulated => OperatorChoice::Sim,
                    ("terminal", None) => OperatorChoice::Terminal,
                    ("emulator", Some(address)) => OperatorChoice::Emulator { address },
                    ("emulator", None) => return Err(BenchError::EmulatorAddressMissing),
                    (d, _) => {
                        return Err(BenchError::Config(format!(
                            "[operator] driver = \"{d}\" does not fit this bench; use \"terminal\" or \"emulator\" (\"sim\" on the simulated bench)"
                        )))
                    }
                }
            }
        };
        let file = Self {
            sim,
            actuators,
            sensor,
            workflow,
            operator,
        };
        if !file.is_simulated()
            && (file.actuators == ActuatorsChoice::Sim) != (file.sensor == SensorChoice::Sim)
        {
            return Err(BenchError::Config(
                "a real sensor needs real actuators and vice versa: the simulated world cannot move a real robot (set both [actuators] and [sensor] drivers)".into(),
            ));
        }
        Ok(file)
    }

    /// Whether every device is simulated (the simulated bench).
    pub fn is_simulated(&self) -> bool {
        self.actuators == ActuatorsChoice::Sim && self.sensor == SensorChoice::Sim
    }

    /// The sensor kind: the driver's on a real bench, the simulated world's
    /// otherwise.
    pub fn sensor_kind(&self) -> Result<SensorKind, BenchError> {
        match &self.sensor {
            SensorChoice::Sim => Ok(self.sim.sensor),
            SensorChoice::Aurora(_) => Ok(SensorKind::Em),
            SensorChoice::Mcp3008(_) => Ok(SensorKind::Inductive),
            SensorChoice::Tle493d(_) => Ok(SensorKind::Hall),
            SensorChoice::SerialLines(t) => match t.get("kind") {
                Some(toml::Value::String(k)) => k.parse().map_err(|_| {
                    BenchError::Config(format!(
                        "[sensor] kind = \"{k}\" is unknown; use \"inductive\" or \"hall\""
                    ))
                }),
                _ => Err(BenchError::Config(
                    "[sensor] driver = \"serial-lines\" needs kind = \"inductive\" or \"hall\""
                        .into(),
                )),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_without_driver_keys_is_the_simulated_bench_as_before() {
        let b =
            BenchFile::from_toml_str("seed = 7\nsensor = \"hall\"\nbacklash_deg = 0.2\n").unwrap();
        assert!(b.is_simulated());
        assert_eq!(b.sim.seed, 7);
        assert_eq!(b.sensor_kind().unwrap(), SensorKind::Hall);
        assert_eq!(b.operator, OperatorChoice::Sim);
        assert_eq!(BenchFile::from_toml_str("").unwrap(), BenchFile::default());
    }

    #[test]
    fn device_tables_choose_drivers_and_the_workflow_table_is_read() {
        let text = r#"
            alpha_limit_deg = 170
            [actuators]
            driver = "galil"
            address = "127.0.0.1:1234"
            [sensor]
            driver = "ndi-aurora"
            port = "/dev/ttyUSB0"
            tool = 1
            [workflow]
            rotation_speed_deg_s = 10.0
            max_rounds = 1
        "#;
        let b = BenchFile::from_toml_str(text).unwrap();
        assert!(matches!(b.actuators, ActuatorsChoice::Galil(_)));
        assert!(matches!(b.sensor, SensorChoice::Aurora(_)));
        assert_eq!(b.sensor_kind().unwrap(), SensorKind::Em);
        assert_eq!(b.workflow.rotation_speed_deg_s, Some(10.0));
        assert_eq!(b.workflow.max_rounds, Some(1));
        assert_eq!(b.operator, OperatorChoice::Terminal);
        assert_eq!(b.sim.alpha_limit_deg, 170.0);
    }

    #[test]
    fn bad_files_say_where_and_what() {
        let e = BenchFile::from_toml_str("seed = 1\nbacklash_deg = = 2\n").unwrap_err();
        assert!(e.to_string().contains("line 2"), "{e}");
        for (text, needle) in [
            ("[actuators]\ndriver = \"dmc\"\n", "unknown"),
            (
                "[sensor]\ndriver = \"serial-lines\"\n[actuators]\ndriver=\"galil\"\n",
                "kind",
            ),
            ("[workflow]\nmax_rounds = 0\n", "max_rounds"),
            ("[workflow]\nspeed = 3\n", "speed"),
            ("[actuators]\ndriver = \"galil\"\n", "real sensor"),
            ("wobble = 1\n", "wobble"),
        ] {
            let b = BenchFile::from_toml_str(text);
            let msg = match b {
                Err(e) => e.to_string(),
                Ok(b) => b.sensor_kind().unwrap_err().to_string(),
            };
            assert!(msg.contains(needle), "{text:?}: {msg}");
        }
    }
}
