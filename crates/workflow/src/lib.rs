//! The automated calibration workflow of the paper's Fig. 4 over the device
//! traits only: S-4 take the current zero as the preliminary home, S-5
//! retract every tube, then per tube S-6 extend it (calibrated inner tubes
//! at their home, flush with it; outer tubes retracted), S-7 sweep from
//! α_start to α_end and back while recording both streams, S-8..S-10 through
//! `ctcr-calib`, S-11 move it to α_c, S-12 the next tube.
//!
//! Raw streams are written to the session folder before they are processed,
//! and processing reads them back from disk, so `ctcr calibrate --session`
//! reproduces the result exactly and a failed fit loses nothing.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use ctcr_calib::CalibError;
use ctcr_devices::{Actuators, Clock, DeviceError, Move, Sensor};
use ctcr_model::{ModelError, Robot};
use ctcr_sensors::SensorKind;
use serde::{Deserialize, Serialize};

pub mod layout;
pub mod level2;
pub mod plan;
mod recorder;
mod runner;
pub use runner::APPROACH_OVERSHOOT_DEG;
pub mod session;

pub use plan::{plan, JointLimits, Plan, PlanSettings, TubePlan};
pub use session::{reprocess, SessionInfo, SessionResult, TubeResult};

/// Errors of the workflow.
#[derive(Debug, thiserror::Error)]
pub enum WorkflowError {
    /// The planner cannot make a plan for this robot, sensor and limits,
    /// or a plan given to run does not fit them.
    #[error("plan: {0}")]
    Plan(String),
    /// The planner's settings cannot be derived from the bench.
    #[error("plan: {0}")]
    PlanSettings(#[source] Box<dyn std::error::Error + Send + Sync>),
    /// The plan was made for another kind of sensor than the bench has.
    #[error("plan: the plan is for a {planned} sensor, the bench has a {bench} sensor")]
    SensorMismatch {
        /// The plan's sensor.
        planned: SensorKind,
        /// The bench's sensor.
        bench: SensorKind,
    },
    /// A run of zero rounds.
    #[error("plan: at least one round is needed")]
    NoRounds,
    /// A tube number the robot does not have (1-based).
    #[error("plan: the robot has no tube {tube}")]
    NoSuchTube {
        /// The tube asked for.
        tube: usize,
    },
    /// A calibrated home outside the planned sweep: the tube is not moved
    /// there (S-11).
    #[error("plan: tube {tube}: the calibrated home {home_deg:.3}° lies outside the planned sweep; not moving there")]
    HomeOutsideSweep {
        /// The tube.
        tube: usize,
        /// The calibrated home (deg).
        home_deg: f64,
    },
    /// A sweep's rotation command outside the planned sweep, refused.
    #[error("plan: tube {tube}: refusing a rotation outside the planned sweep")]
    RotationOutsideSweep {
        /// The tube.
        tube: usize,
    },
    /// An alignment sweep (S-3) without room inside the planned sweep.
    #[error("plan: tube {tube}: an alignment sweep needs more than ±1° inside the planned sweep")]
    AlignSweepTooSmall {
        /// The tube.
        tube: usize,
    },
    /// Level 2 given homes for another number of tubes than the robot has.
    #[error("plan: Level 2 needs a home for each of the {tubes} tubes, got {homes}")]
    Level2Homes {
        /// The robot's tubes.
        tubes: usize,
        /// Homes given.
        homes: usize,
    },
    /// Level 2 after a rotational session without a home for this tube.
    #[error("plan: Level 2 needs every rotational home; tube {tube} has none")]
    Level2MissingHome {
        /// The tube without a home.
        tube: usize,
    },
    /// Level 2 without a tracker sample per pose or with a negative or
    /// non-finite settling time.
    #[error("plan: Level 2 needs at least one tracker sample per pose and a settling time ≥ 0 s")]
    Level2Sampling,
    /// A Level-2 pose without one rotation and one translation per tube.
    #[error("plan: Level-2 pose {pose}: it has not one rotation and one translation per tube")]
    Level2PoseShape {
        /// The pose (1-based).
        pose: usize,
    },
    /// Level 2 on a bench whose sensor does not track the tip in 3D.
    #[error("plan: Level 2 needs the tip tracked in 3D by an EM tracker; the bench has a {sensor} sensor")]
    Level2NeedsTracker {
        /// The bench's sensor.
        sensor: SensorKind,
    },
    /// A tracker without the x_mm, y_mm and z_mm columns Level 2 reads.
    #[error("plan: Level 2 needs x_mm, y_mm and z_mm from the tracker; it gives {}", columns.join(", "))]
    Level2TrackerColumns {
        /// The columns it gives.
        columns: Vec<String>,
    },
    /// A resumed Level 2 whose recorded poses are not the first of this
    /// design (the CLI adds the flags that ask for a design).
    #[error("plan: cannot resume Level 2: pose {pose} in {} is not this design's; move the folder's level2/ aside, or ask for the same number of poses and parameters", path.display())]
    Level2OtherDesign {
        /// The first pose that differs (1-based).
        pose: usize,
        /// The `poses.csv` it is in.
        path: PathBuf,
    },
    /// A pose the plan needs violates the robot's joint constraints.
    #[error("plan: {pose} is infeasible: {source}")]
    InfeasiblePose {
        /// Which pose, e.g. `tube 2: the S-6 pose`.
        pose: String,
        /// The violated constraint.
        #[source]
        source: ModelError,
    },
    /// The simulated world cannot be built at the plan's poses.
    #[error("plan: {0}")]
    World(#[source] Box<dyn std::error::Error + Send + Sync>),
    #[error(transparent)]
    Device(#[from] DeviceError),
    #[error("model: {0}")]
    Model(#[from] ModelError),
    #[error("tube {tube}: {source}")]
    Calibration { tube: usize, source: CalibError },
    /// A session file or folder cannot be written.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A session file cannot be encoded (TOML or JSON).
    #[error("cannot write {path}: {source}")]
    Encode {
        /// The file.
        path: PathBuf,
        /// The encoder's error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A session file cannot be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A folder without `session.toml`, or one that cannot be read (the
    /// CLI and the Python package add which command writes sessions).
    #[error("session {path}: {source}")]
    NotASession {
        /// Its `session.toml`.
        path: PathBuf,
        /// Why it cannot be read.
        #[source]
        source: std::io::Error,
    },
    /// `session.toml` is not a session description.
    #[error("session {path}: {}", source.message())]
    SessionToml {
        /// The file.
        path: PathBuf,
        /// The parser's error (its message, without the file excerpt).
        #[source]
        source: toml::de::Error,
    },
    /// `result.json` is not a session result.
    #[error("session {path}: {source}")]
    SessionJson {
        /// The file.
        path: PathBuf,
        /// The parser's error.
        #[source]
        source: serde_json::Error,
    },
    /// A session folder without any tube's recordings.
    #[error("session {path}: no tubeN recordings in it")]
    NoRecordings {
        /// The folder.
        path: PathBuf,
    },
    #[error("stopped by the user (Ctrl-C or SIGTERM); motion halted, the recorded data is in the session folder")]
    Interrupted,
    /// A session that cannot be resumed as asked; nothing moved.
    #[error("cannot resume {path}: {problem}")]
    Resume {
        /// The session folder.
        path: PathBuf,
        /// Why not.
        #[source]
        problem: ResumeError,
    },
    /// Level 2 failed after the rotational homes were found and written.
    #[error("Level 2: {0}")]
    Level2(Box<WorkflowError>),
}

impl WorkflowError {
    /// What a front end (the CLI, the Python package) adds to this error's
    /// message: [`NOT_A_SESSION_HINT`] when the folder given holds no
    /// readable `session.toml` (also when that stopped a resume), else
    /// nothing. The library's own messages name no command.
    pub fn not_a_session_hint(&self) -> &'static str {
        match self {
            WorkflowError::NotASession { .. } => NOT_A_SESSION_HINT,
            WorkflowError::Resume {
                problem: ResumeError::Unreadable(e),
                ..
            } => e.not_a_session_hint(),
            _ => "",
        }
    }
}

/// What [`WorkflowError::not_a_session_hint`] gives for a folder that is
/// not a session: which command writes session folders.
pub const NOT_A_SESSION_HINT: &str = " (is this a session folder written by `ctcr run`?)";

/// Why a session cannot be resumed.
#[derive(Debug, thiserror::Error)]
pub enum ResumeError {
    /// Its `session.toml` cannot be read.
    #[error(transparent)]
    Unreadable(Box<WorkflowError>),
    /// It was recorded with another robot, bench or settings.
    #[error("{why}; resume with the same robot, bench and settings, or start a new session")]
    Mismatch {
        /// What differs.
        why: String,
    },
    /// Every tube's final round is complete.
    #[error("the session is complete; nothing to resume")]
    Complete,
}

/// Timing of the S-7 motion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MotionSettings {
    /// Rotation speed during S-7 (deg/s).
    pub rotation_speed_deg_s: f64,
    /// Speed of positioning moves (deg/s).
    pub positioning_speed_deg_s: f64,
    /// Translation speed (mm/s).
    pub translation_speed_mm_s: f64,
    /// Rest before, between and after the passes (s).
    pub rest_s: f64,
    /// Encoder stream period (s).
    pub encoder_period_s: f64,
    /// Polling interval while waiting (s).
    pub poll_s: f64,
}

impl Default for MotionSettings {
    /// The reference bench's ([`ctcr_devices::MotionDefaults`]).
    fn default() -> Self {
        let m = ctcr_devices::MotionDefaults::REFERENCE;
        Self {
            rotation_speed_deg_s: m.rotation_speed_deg_s,
            positioning_speed_deg_s: 30.0,
            translation_speed_mm_s: m.translation_speed_mm_s,
            rest_s: m.rest_s,
            encoder_period_s: m.encoder_period_s,
            poll_s: 0.02,
        }
    }
}

/// What the operator (or the simulated bench) does between steps.
pub trait Operator {
    /// S-1..S-3: put the sensor at `pose` before tube `tube` is calibrated.
    fn place_sensor(&mut self, tube: usize, pose: &plan::TubePlan) -> Result<(), WorkflowError>;
}

/// How the other tubes were brought to their homes before a recording:
/// backlash leaves each b/2 behind its last direction of motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Approach {
    /// Round 1: inner tubes at their round-1 homes, outer tubes at zero.
    Preliminary,
    /// Later rounds, others approached from below.
    FromBelow,
    /// Later rounds, others approached from above.
    FromAbove,
}

/// Rounds at most unless the bench says otherwise (see [`run`]).
pub const MAX_ROUNDS: usize = 5;

/// Rounds end when no home changes by more than this many standard
/// deviations of the difference between consecutive rounds.
pub const CONVERGED_SIGMA: f64 = 3.0;

/// A step as it starts, for live progress lines.
#[derive(Debug, Clone, PartialEq)]
pub enum Step {
    /// S-4/S-5.
    Retract,
    /// S-1..S-3 for a tube.
    PlaceSensor { tube: usize },
    /// S-6.
    Extend {
        round: usize,
        tube: usize,
        approach: Approach,
    },
    /// S-7, pass 1 or 2.
    Sweep {
        round: usize,
        tube: usize,
        pass: usize,
        approach: Approach,
    },
    /// S-8..S-10.
    Process {
        round: usize,
        tube: usize,
        approach: Approach,
    },
    /// S-11 with the result.
    Home {
        round: usize,
        tube: usize,
        alpha_c_deg: f64,
        std_err_deg: f64,
    },
    /// A round ended; `largest_change_sigma` is the largest change of a home
    /// since the previous round, in its standard errors.
    RoundDone {
        round: usize,
        largest_change_sigma: f64,
        converged: bool,
    },
    /// Level 2: moving to configuration `pose` of `poses` and recording
    /// the tip there.
    Level2Pose { pose: usize, poses: usize },
}

/// The devices of a bench.
pub struct Bench<'a> {
    /// The actuation unit.
    pub actuators: &'a mut dyn Actuators,
    /// The calibration sensor.
    pub sensor: &'a mut dyn Sensor,
    /// The bench clock.
    pub clock: &'a dyn Clock,
    /// The operator.
    pub operator: &'a mut dyn Operator,
}

/// What to run: the robot, the plan, the limits and motion settings, and
/// where and how to record the session.
pub struct RunSpec<'a> {
    /// The robot.
    pub robot: &'a Robot,
    /// The plan (checked against the limits before anything moves).
    pub plan: &'a Plan,
    /// Joint limits.
    pub limits: &'a JointLimits,
    /// Motion settings.
    pub motion: &'a MotionSettings,
    /// Most rounds (1 = the paper's single pass).
    pub max_rounds: usize,
    /// Session folder.
    pub dir: &'a Path,
    /// What `session.toml` records.
    pub info: &'a SessionInfo,
    /// Continue the interrupted session in `dir` (its `session.toml` must
    /// match `info`) instead of starting a new one.
    pub resume: bool,
}

/// Sends one move after checking it against the rotation limit, and waits
/// for it, calling `on_poll` at every poll (to drain streams); `stop` (set
/// by Ctrl-C or SIGTERM) stops the motion at the next poll.
pub fn execute_move(
    bench: &mut Bench<'_>,
    m: &Move,
    limits: &JointLimits,
    poll_s: f64,
    stop: &AtomicBool,
    on_poll: &mut dyn FnMut(&mut Bench<'_>) -> Result<(), WorkflowError>,
) -> Result<(), WorkflowError> {
    let limit = limits.alpha_limit_deg;
    if let Some(a) = m
        .alpha_deg
        .iter()
        .flatten()
        .find(|a| !a.is_finite() || a.abs() > limit)
    {
        return Err(WorkflowError::Device(DeviceError::Limit(format!(
            "refusing to command α = {a:.3}° beyond ±{limit}°"
        ))));
    }
    // A stop asked before the move (e.g. Ctrl-C at a prompt) sends none.
    check_stop(bench, stop)?;
    bench.actuators.start_move(m)?;
    while bench.actuators.is_moving()? {
        check_stop(bench, stop)?;
        bench.clock.sleep_s(poll_s);
        on_poll(bench)?;
    }
    Ok(())
}

/// Waits `duration_s` of bench time at rest in steps of `poll_s`, calling
/// `on_poll` after each (to drain streams); `stop` ends it at the next
/// step.
pub(crate) fn rest(
    bench: &mut Bench<'_>,
    duration_s: f64,
    poll_s: f64,
    stop: &AtomicBool,
    on_poll: &mut dyn FnMut(&mut Bench<'_>) -> Result<(), WorkflowError>,
) -> Result<(), WorkflowError> {
    let steps = (duration_s / poll_s).ceil() as usize;
    for _ in 0..steps {
        check_stop(bench, stop)?;
        bench.clock.sleep_s(poll_s);
        on_poll(bench)?;
    }
    Ok(())
}

/// Stops the motion and reports [`WorkflowError::Interrupted`] once `stop`
/// is set.
pub fn check_stop(bench: &mut Bench<'_>, stop: &AtomicBool) -> Result<(), WorkflowError> {
    if stop.load(std::sync::atomic::Ordering::SeqCst) {
        bench.actuators.stop()?;
        return Err(WorkflowError::Interrupted);
    }
    Ok(())
}

/// Runs S-4..S-12 for every tube and writes the session folder.
///
/// `result.json` is rewritten atomically after every tube and round and
/// always lists every tube with a complete calibration. On any failure the
/// motion is stopped, everything recorded so far is on disk, and
/// `result.json` records the error. `stop` (set by Ctrl-C or SIGTERM)
/// halts the motion at the next poll. With `spec.resume`, the rounds and
/// tubes already complete on disk are kept and the run carries on from
/// the first incomplete step.
pub fn run(
    spec: &RunSpec<'_>,
    bench: &mut Bench<'_>,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&Step),
) -> Result<SessionResult, WorkflowError> {
    runner::Runner::new(spec, bench, stop, progress)?.run()
}
