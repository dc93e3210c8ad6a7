//! What one session runs: robot, bench, plan, folder; and what a bench file
//! says about planning and motion on any bench.

use std::path::{Path, PathBuf};

use ctcr_devices::JointRanges;
use ctcr_model::Robot;
use ctcr_sensors::RingMagnet;
use ctcr_sim::bench::BenchConfig;
use ctcr_workflow::session::SessionInfo;
use ctcr_workflow::{plan, JointLimits, MotionSettings, Plan, PlanSettings, MAX_ROUNDS};

use crate::{BenchError, BenchFile};

/// One session to run.
#[derive(Debug, Clone)]
pub struct Session {
    /// The robot.
    pub robot: Robot,
    /// The robot file's text (recorded in `session.toml`).
    pub robot_toml: String,
    /// The bench.
    pub bench: BenchFile,
    /// The bench file's text, if the bench came from a file.
    pub bench_toml: Option<String>,
    /// The plan to execute; `None`: the planner's for this robot and bench.
    pub plan: Option<Plan>,
    /// The session folder.
    pub dir: PathBuf,
    /// Continue the interrupted session in `dir`.
    pub resume: bool,
    /// The command that started it (recorded in `session.toml`).
    pub command_line: Option<String>,
}

impl Session {
    /// A new session of `robot` on `bench` into `dir`, planned by the planner.
    pub fn new(robot: &Robot, robot_toml: &str, bench: BenchFile, dir: &Path) -> Self {
        Self {
            robot: robot.clone(),
            robot_toml: robot_toml.to_string(),
            bench,
            bench_toml: None,
            plan: None,
            dir: dir.to_path_buf(),
            resume: false,
            command_line: None,
        }
    }

    /// A session on the simulated bench with settings `cfg`.
    pub fn simulated(robot: &Robot, robot_toml: &str, cfg: &BenchConfig, dir: &Path) -> Self {
        let bench = BenchFile {
            sim: cfg.clone(),
            ..BenchFile::default()
        };
        Self::new(robot, robot_toml, bench, dir)
    }

    /// The plan: the given one, or the planner's.
    pub fn plan(&self) -> Result<Plan, BenchError> {
        match &self.plan {
            Some(p) => Ok(p.clone()),
            None => Ok(plan(&self.robot, &plan_settings(&self.bench)?)?),
        }
    }

    /// `session.toml` for this session with the executed plan.
    pub(crate) fn info(&self, plan: &Plan) -> SessionInfo {
        SessionInfo {
            software_version: env!("CARGO_PKG_VERSION").to_string(),
            sensor: plan.sensor,
            signal_delay_s: 0.0,
            magnet_mm: RingMagnet::PAPER_MM,
            robot_toml: self.robot_toml.clone(),
            bench_toml: self.bench_toml.clone(),
            plan: plan.clone(),
            command_line: self.command_line.clone(),
            simulation: None,
        }
    }
}

/// Planner settings for a bench: the sensor kind of its driver, the gap,
/// home uncertainty and joint limit of its top-level keys.
pub fn plan_settings(bench: &BenchFile) -> Result<PlanSettings, BenchError> {
    let cfg = &bench.sim;
    let sensor = bench.sensor_kind()?;
    let gap_cfg = BenchConfig {
        sensor,
        ..cfg.clone()
    };
    Ok(PlanSettings {
        sensor,
        gap_mm: gap_cfg.gap(),
        home_uncertainty_deg: cfg.home_spread_deg,
        limits: limits(cfg),
        em_reference_mm: [0.0, cfg.em_reference_y_mm, 0.0],
        retract_end_mm: 5.0,
        fixed_sensor_pose_mm: cfg.sensor_pose_mm,
    })
}

/// Joint limits of a bench (its `alpha_limit_deg`).
pub fn limits(cfg: &BenchConfig) -> JointLimits {
    JointLimits {
        alpha_limit_deg: cfg.alpha_limit_deg,
    }
}

/// The range every joint may be commanded to: ±`alpha_limit_deg` in
/// rotation; in translation from fully retracted (the tube's end at the
/// base plate, β = −L) to fully out (β = 0), as joint readings (the
/// tube's `beta_offset_m` added).
pub fn joint_ranges(robot: &Robot, cfg: &BenchConfig) -> JointRanges {
    let a = cfg.alpha_limit_deg;
    JointRanges {
        alpha_deg: vec![[-a, a]; robot.len()],
        beta_mm: robot
            .tubes
            .iter()
            .map(|t| {
                let off = t.beta_offset_m * 1e3;
                [-t.length_m() * 1e3 + off, off]
            })
            .collect(),
    }
}

/// Motion settings: the simulated bench's speeds and periods, overridden by
/// `[workflow]`.
pub fn motion(bench: &BenchFile) -> MotionSettings {
    let cfg = &bench.sim;
    let w = &bench.workflow;
    let d = MotionSettings::default();
    MotionSettings {
        rotation_speed_deg_s: w.rotation_speed_deg_s.unwrap_or(cfg.rotation_speed_deg_s),
        translation_speed_mm_s: cfg.translation_speed_mm_s,
        encoder_period_s: w.encoder_period_s.unwrap_or(cfg.encoder_period_s),
        rest_s: w.rest_s.unwrap_or(d.rest_s),
        positioning_speed_deg_s: w
            .positioning_speed_deg_s
            .unwrap_or(d.positioning_speed_deg_s),
        ..d
    }
}

/// Most rounds: `[workflow] max_rounds`, default [`MAX_ROUNDS`].
pub fn max_rounds(bench: &BenchFile) -> usize {
    bench.workflow.max_rounds.unwrap_or(MAX_ROUNDS)
}
