//! What one session runs: robot, bench, plan, folder; and what a bench file
//! says about planning and motion on any bench.

use std::path::{Path, PathBuf};

use ctcr_devices::{JointRanges, SensorPose};
use ctcr_model::{Joints, Robot};
use ctcr_sensors::{RingMagnet, SensorKind};
use ctcr_sim::bench::BenchConfig;
use std::sync::atomic::AtomicBool;

use ctcr_workflow::layout::SessionLayout;
use ctcr_workflow::level2::{record_poses, PoseRun};
use ctcr_workflow::session::{SessionInfo, SessionResult};
use ctcr_workflow::{plan, JointLimits, MotionSettings, Plan, PlanSettings, TubePlan, MAX_ROUNDS};
use ctcr_workflow::{Bench, Step, WorkflowError};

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
    /// Level 2 after the rotational homes: the configurations to record
    /// the tracked tip at (`ctcr run --level2 N`).
    pub level2: Option<Level2Request>,
}

/// Level-2 poses to record once the rotational homes are found.
#[derive(Debug, Clone, PartialEq)]
pub struct Level2Request {
    /// Designed configurations: rotations relative to the homes (rad),
    /// translations as joint readings (m).
    pub configs: Vec<Joints>,
    /// Rest after reaching each configuration before sampling (s).
    pub settle_s: f64,
    /// Tracker samples averaged per configuration and approach side (each
    /// configuration is sampled approached from below and from above).
    pub samples_per_pose: usize,
}

impl Level2Request {
    /// Half a second of rest and 8 samples per side (one second of an
    /// Aurora at its 128 ms period on the reference bench).
    pub fn new(configs: Vec<Joints>) -> Self {
        Self {
            configs,
            settle_s: 0.5,
            samples_per_pose: 8,
        }
    }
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
            level2: None,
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
        tube_margin_mm: cfg.tube_margin(),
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

/// The robot the simulated world simulates: the robot file itself, or,
/// with `true_robot_seed`, that robot with seeded manufacturing and
/// assembly errors (the κ ± 5 %, E ± 10 %, β offsets ± 2 mm,
/// straight lengths ± 1 mm), unknown to the workflow.
pub fn true_robot(robot: &Robot, cfg: &BenchConfig) -> Robot {
    match cfg.true_robot_seed {
        Some(seed) => {
            ctcr_level2::perturbed_robot(robot, &ctcr_level2::Perturbation::default(), seed)
        }
        None => robot.clone(),
    }
}

/// Where an operator who lines the sensor up with the actual tip (S-1..S-3
/// by eye) puts it for tube `tp`: the planned pose moved by the true tip
/// minus the planned one, both with every tube at its home and the S-6
/// translations. An EM reference stays where it is (the tracker sees the
/// tip anywhere in its volume); a true robot equal to the planned one
/// leaves the pose exactly as planned.
pub fn aligned_sensor_pose(
    planned: &Robot,
    truth: &Robot,
    kind: SensorKind,
    tp: &TubePlan,
) -> SensorPose {
    if kind == SensorKind::Em || planned == truth {
        return tp.sensor_pose;
    }
    let q = Joints::from_deg_mm(&vec![0.0; truth.len()], &tp.beta_mm);
    // The tolerance the worlds simulate the truth with.
    match ctcr_level2::model_solver().solve(truth, &q) {
        Ok(s) => {
            let tip = [s.tip_m.x * 1e3, s.tip_m.y * 1e3, s.tip_m.z * 1e3];
            let mut p = tp.sensor_pose.position_mm;
            for k in 0..3 {
                p[k] += tip[k] - tp.tip_home_mm[k];
            }
            SensorPose { position_mm: p }
        }
        // No equilibrium of the true robot there: the world reports it as
        // soon as the tube is extended; place as planned.
        Err(_) => tp.sensor_pose,
    }
}

/// How Level 2 is designed for a bench: rotations within the limit less
/// the homes' uncertainty, the ±3° approach and 1° to spare (the designed
/// rotations are commanded relative to the homes), and each translation
/// feasible with half the planner's tube margin of error (at least the
/// design's default 3.5 mm).
pub fn level2_design_options(bench: &BenchFile) -> ctcr_level2::DesignOptions {
    let cfg = &bench.sim;
    let d = ctcr_level2::DesignOptions::default();
    ctcr_level2::DesignOptions {
        alpha_limit_deg: cfg.alpha_limit_deg
            - cfg.home_spread_deg
            - ctcr_workflow::APPROACH_OVERSHOOT_DEG
            - 1.0,
        margin_mm: d.margin_mm.max(cfg.tube_margin() / 2.0),
        ..d
    }
}

/// How `result.json`'s note on a Level 2 that failed or stopped begins.
const LEVEL2_UNFINISHED: &str = "Level 2 did not finish";

/// Level 2 after a complete rotational session on `bench`: records the
/// poses of `session.level2` (if any) into `DIR/level2/`, with the homes
/// of `result`, and adds the configurations it had to skip to the
/// session's notes (`result.json` is written again). The simulated bench
/// also writes the true robot there (`true_robot.toml`, what the
/// simulation knows and a real bench does not). A failure is marked as
/// Level 2's ([`WorkflowError::Level2`]) and noted in `result.json`.
pub(crate) fn level2_phase(
    session: &Session,
    result: &mut SessionResult,
    plan: &Plan,
    bench: &mut Bench<'_>,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&Step),
    truth: Option<&Robot>,
) -> Result<(), WorkflowError> {
    let outcome = (|| -> Result<(), WorkflowError> {
        let Some(req) = &session.level2 else {
            return Ok(());
        };
        let n = session.robot.len();
        let homes: Vec<f64> = (1..=n)
            .map(|tube| {
                result
                    .tubes
                    .iter()
                    .find(|t| t.tube == tube)
                    .map(|t| t.alpha_c_deg)
                    .ok_or(WorkflowError::Level2MissingHome { tube })
            })
            .collect::<Result<_, _>>()?;
        let layout = SessionLayout::new(&session.dir, n);
        if let Some(t) = truth {
            let dir = layout.level2_dir();
            std::fs::create_dir_all(&dir).map_err(|e| WorkflowError::Io {
                path: dir.clone(),
                source: e,
            })?;
            let path = dir.join(TRUE_ROBOT_FILE);
            std::fs::write(&path, t.to_toml_string())
                .map_err(|e| WorkflowError::Io { path, source: e })?;
        }
        // The simulated tracker reports the tip relative to its reference
        // origin (the plan's EM sensor pose); the Aurora driver maps it into
        // the base frame itself (`reference_to_base`).
        let reference_mm = match session.bench.sensor {
            crate::SensorChoice::Sim => plan.first_sensor_pose().position_mm,
            _ => [0.0; 3],
        };
        let run = PoseRun {
            robot: &session.robot,
            configs: &req.configs,
            homes_deg: &homes,
            limits: &limits(&session.bench.sim),
            motion: &motion(&session.bench),
            reference_mm,
            settle_s: req.settle_s,
            samples_per_pose: req.samples_per_pose,
            margin_mm: level2_design_options(&session.bench).margin_mm,
            resume: session.resume,
            dir: &session.dir,
        };
        let record = record_poses(&run, bench, stop, progress)?;
        // A resumed Level 2 that finished is no longer unfinished.
        let before = result.notes.len();
        result.notes.retain(|n| !n.starts_with(LEVEL2_UNFINISHED));
        if !record.skipped.is_empty() || result.notes.len() != before {
            result.notes.extend(record.skipped);
            ctcr_workflow::session::write_result(&session.dir, result)?;
        }
        Ok(())
    })();
    outcome.map_err(|e| {
        // On disk too: the rounds are complete, Level 2 is not.
        result.notes.push(format!(
            "{LEVEL2_UNFINISHED}: {e}; the poses recorded are in level2/poses.csv"
        ));
        let _ = ctcr_workflow::session::write_result(&session.dir, result);
        WorkflowError::Level2(Box::new(e))
    })
}

/// The session's rotational part when only Level 2 is left: `--resume`
/// with Level 2 asked of a session whose rounds are complete (its
/// `session.toml` must match, as for any resume). `None`: run the rounds.
pub(crate) fn completed_rounds(
    session: &Session,
    info: &SessionInfo,
) -> Result<Option<SessionResult>, WorkflowError> {
    if !(session.resume && session.level2.is_some()) {
        return Ok(None);
    }
    let Ok(result) = ctcr_workflow::session::read_result(&session.dir) else {
        return Ok(None);
    };
    if !result.complete {
        return Ok(None);
    }
    let recorded = ctcr_workflow::session::read_info(&session.dir)?;
    if let Some(why) = recorded.resume_mismatch(info) {
        return Err(WorkflowError::Resume {
            path: session.dir.clone(),
            problem: ctcr_workflow::ResumeError::Mismatch { why },
        });
    }
    Ok(Some(result))
}

/// `DIR/level2/true_robot.toml` on the simulated bench.
pub const TRUE_ROBOT_FILE: &str = "true_robot.toml";
