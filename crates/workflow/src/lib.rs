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

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use ctcr_calib::io::StreamWriter;
use ctcr_calib::{CalibError, Settings};
use ctcr_devices::{Actuators, Clock, DeviceError, Move, Sensor};
use ctcr_model::{ModelError, Robot};
use serde::{Deserialize, Serialize};

pub mod plan;
pub mod session;

pub use plan::{plan, JointLimits, Plan, PlanSettings, TubePlan};
pub use session::{reprocess, SessionInfo, SessionResult, TubeResult};

/// Errors of the workflow.
#[derive(Debug, thiserror::Error)]
pub enum WorkflowError {
    #[error("plan: {0}")]
    Plan(String),
    #[error(transparent)]
    Device(#[from] DeviceError),
    #[error("model: {0}")]
    Model(#[from] ModelError),
    #[error("tube {tube}: {source}")]
    Calibration { tube: usize, source: CalibError },
    #[error("cannot write {path}: {detail}")]
    Io { path: PathBuf, detail: String },
    #[error("session {path}: {detail}")]
    Session { path: PathBuf, detail: String },
    #[error(
        "stopped by the user (Ctrl-C); motion halted, the recorded data is in the session folder"
    )]
    Interrupted,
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
    fn default() -> Self {
        Self {
            rotation_speed_deg_s: 16.7,
            positioning_speed_deg_s: 30.0,
            translation_speed_mm_s: 20.0,
            rest_s: 1.0,
            encoder_period_s: 0.002,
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

impl Approach {
    /// Sub-folder of a round's folder holding the recording.
    pub fn folder(self) -> &'static str {
        match self {
            Approach::Preliminary | Approach::FromBelow => "",
            Approach::FromAbove => "from-above",
        }
    }
}

/// At most this many rounds (see [`run`]).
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
    /// Session folder.
    pub dir: &'a Path,
    /// What `session.toml` records.
    pub info: &'a SessionInfo,
}

/// Runs S-4..S-12 for every tube and writes the session folder.
///
/// On any failure the motion is stopped, everything recorded so far is on
/// disk, and `result.json` records the tubes done and the error. `stop`
/// (set by Ctrl-C) halts the motion at the next poll.
pub fn run(
    spec: &RunSpec<'_>,
    bench: &mut Bench<'_>,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&Step),
) -> Result<SessionResult, WorkflowError> {
    let (robot, the_plan, limits, motion, dir, info) = (
        spec.robot,
        spec.plan,
        spec.limits,
        spec.motion,
        spec.dir,
        spec.info,
    );
    the_plan.check(robot, limits)?;
    if bench.sensor.kind() != the_plan.sensor {
        return Err(WorkflowError::Plan(format!(
            "the plan is for a {} sensor, the bench has a {} sensor",
            the_plan.sensor,
            bench.sensor.kind()
        )));
    }
    session::write_info(dir, info)?;
    let mut result = SessionResult::new(the_plan.sensor);
    let outcome = run_tubes(
        robot,
        the_plan,
        limits,
        motion,
        bench,
        dir,
        stop,
        progress,
        &mut result,
    );
    if let Err(e) = &outcome {
        // Halt everything; the data is already on disk.
        let _ = bench.actuators.stop();
        let _ = bench.actuators.stop_stream();
        let _ = bench.sensor.stop();
        result.error = Some(e.to_string());
    }
    if let Some(sim) = &info.simulation {
        result.attach_truth(sim);
    }
    session::write_result(dir, &result)?;
    outcome.map(|_| result)
}

#[allow(clippy::too_many_arguments)]
fn run_tubes(
    robot: &Robot,
    the_plan: &Plan,
    limits: &JointLimits,
    motion: &MotionSettings,
    bench: &mut Bench<'_>,
    dir: &Path,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&Step),
    result: &mut SessionResult,
) -> Result<(), WorkflowError> {
    let n = robot.len();
    // S-4: the current zero is the preliminary home; S-5: retract all tubes.
    progress(&Step::Retract);
    let mut alpha_cmd = vec![0.0; n];
    move_and_wait(
        bench,
        motion,
        limits,
        &alpha_cmd,
        &the_plan.retract_beta_mm,
        stop,
    )?;
    let settings = Settings::new(the_plan.sensor);
    // Round 1 is the paper's procedure: each tube with the inner ones at their
    // new homes and the outer ones at the preliminary zero. The tubes couple
    // (the outer tubes' curved parts are always exposed), so later rounds
    // repeat it with every other tube at its latest home, approached from
    // below and from above so that their backlash offsets cancel in the
    // mean, until no home moves by more than CONVERGED_SIGMA from one round
    // to the next.
    let mut homes: Vec<Option<f64>> = vec![None; n];
    let mut previous: Vec<Option<TubeResult>> = vec![None; n];
    let mut earlier: Vec<Vec<session::RecordingResult>> = vec![Vec::new(); n];
    let last_round = if n > 1 { MAX_ROUNDS } else { 1 };
    for round in 1..=last_round {
        let approaches: &[Approach] = if round == 1 && n > 1 {
            &[Approach::Preliminary]
        } else if n > 1 {
            &[Approach::FromBelow, Approach::FromAbove]
        } else {
            &[Approach::FromBelow]
        };
        let mut this_round: Vec<TubeResult> = Vec::with_capacity(n);
        for tp in &the_plan.tubes {
            let i = tp.tube - 1;
            progress(&Step::PlaceSensor { tube: tp.tube });
            bench.operator.place_sensor(tp.tube, tp)?;
            let mut recs = Vec::new();
            for &approach in approaches {
                progress(&Step::Extend {
                    round,
                    tube: tp.tube,
                    approach,
                });
                // The other tubes to their homes (zero if not yet calibrated),
                // tube i to its sweep start, all tubes to the S-6 pose.
                let side = if approach == Approach::FromAbove {
                    1.0
                } else {
                    -1.0
                };
                let mut pre = alpha_cmd.clone();
                for k in (0..n).filter(|&k| k != i) {
                    alpha_cmd[k] = homes[k].unwrap_or(0.0);
                    pre[k] = alpha_cmd[k] + side * APPROACH_OVERSHOOT_DEG;
                }
                alpha_cmd[i] = tp.alpha_start_deg;
                pre[i] = tp.alpha_start_deg;
                move_and_wait(bench, motion, limits, &pre, &tp.beta_mm, stop)?;
                move_and_wait(bench, motion, limits, &alpha_cmd, &tp.beta_mm, stop)?;
                let rec_dir = session::round_dir(dir, tp.tube, round, n).join(approach.folder());
                record_sweep(
                    bench,
                    motion,
                    limits,
                    &mut alpha_cmd,
                    tp,
                    stop,
                    progress,
                    round,
                    approach,
                    &rec_dir,
                )?;
                progress(&Step::Process {
                    round,
                    tube: tp.tube,
                    approach,
                });
                let folder = rec_dir
                    .strip_prefix(dir.join(format!("tube{}", tp.tube)))
                    .unwrap_or(&rec_dir)
                    .display()
                    .to_string();
                recs.push(session::process_recording(
                    &rec_dir, tp.tube, &folder, &settings,
                )?);
            }
            let combined = session::combine(tp.tube, &recs, Vec::new());
            let (ac, se) = (combined.alpha_c_deg, combined.alpha_c_std_err_deg);
            // S-11: tube i to its home; S-12: next tube.
            if ac < tp.alpha_start_deg || ac > tp.alpha_end_deg {
                return Err(WorkflowError::Plan(format!(
                    "tube {}: the calibrated home {ac:.3}° lies outside the planned sweep; not moving there",
                    tp.tube
                )));
            }
            homes[i] = Some(ac);
            alpha_cmd[i] = ac;
            move_and_wait(bench, motion, limits, &alpha_cmd, &tp.beta_mm, stop)?;
            progress(&Step::Home {
                round,
                tube: tp.tube,
                alpha_c_deg: ac,
                std_err_deg: se,
            });
            this_round.push(combined);
        }
        // The change of each home since the previous round, in standard
        // deviations of the difference of two independent estimates.
        let change = this_round
            .iter()
            .zip(&previous)
            .map(|(t, p)| match p {
                Some(p) => {
                    let sd = (t.alpha_c_std_err_deg.powi(2) + p.alpha_c_std_err_deg.powi(2)).sqrt();
                    (t.alpha_c_deg - p.alpha_c_deg).abs() / sd.max(1e-12)
                }
                None => f64::INFINITY,
            })
            .fold(0.0, f64::max);
        // Round 1 has no predecessor (change = ∞).
        let converged = n == 1 || round == last_round || change <= CONVERGED_SIGMA;
        progress(&Step::RoundDone {
            round,
            largest_change_sigma: change,
            converged,
        });
        if converged {
            for mut t in this_round {
                let i = t.tube - 1;
                session::promote_round(dir, t.tube, round, n)?;
                for r in &mut t.recordings {
                    r.folder = r
                        .folder
                        .replace(&format!("round{round}"), "")
                        .trim_start_matches('/')
                        .to_string();
                }
                t.earlier_rounds = std::mem::take(&mut earlier[i]);
                result.tubes.push(t);
            }
            result.rounds = round;
            return Ok(());
        }
        for t in this_round {
            let i = t.tube - 1;
            earlier[i].extend(t.recordings.iter().cloned());
            previous[i] = Some(t);
        }
    }
    Ok(())
}

/// Other tubes overshoot their home by this much before settling on it, so
/// that their backlash is taken up from a known side.
const APPROACH_OVERSHOOT_DEG: f64 = 3.0;

/// S-7 for one tube: record both streams over rest / sweep / rest / sweep
/// back / rest, and write them to `tube_dir` (also when recording fails).
#[allow(clippy::too_many_arguments)]
fn record_sweep(
    bench: &mut Bench<'_>,
    motion: &MotionSettings,
    limits: &JointLimits,
    alpha_cmd: &mut [f64],
    tp: &plan::TubePlan,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&Step),
    round: usize,
    approach: Approach,
    tube_dir: &Path,
) -> Result<(), WorkflowError> {
    let i = tp.tube - 1;
    let columns = bench.sensor.columns();
    let mut rec = Recorder::create(i, &columns, tube_dir, bench.clock.now_s())?;
    bench.actuators.start_stream(motion.encoder_period_s)?;
    bench.sensor.start()?;
    let recorded = (|| -> Result<(), WorkflowError> {
        rest(bench, motion, stop, &mut rec)?;
        for (pass, target) in [(1, tp.alpha_end_deg), (2, tp.alpha_start_deg)] {
            progress(&Step::Sweep {
                round,
                tube: tp.tube,
                pass,
                approach,
            });
            alpha_cmd[i] = target;
            sweep(bench, motion, limits, alpha_cmd, tp, stop, &mut rec)?;
            rest(bench, motion, stop, &mut rec)?;
        }
        Ok(())
    })();
    let _ = bench.sensor.stop();
    let _ = bench.actuators.stop_stream();
    // What arrived between the last poll and the stop is kept too.
    let tail = rec.drain(bench);
    rec.finish()?;
    recorded.and(tail)
}

/// Both streams of one S-7 motion, streamed to `joint.csv` and
/// `signal.csv` as they arrive and flushed at least once a second of bench
/// time, so a crash or a power loss loses at most the last second.
struct Recorder {
    tube: usize,
    dir: PathBuf,
    joint: StreamWriter<BufWriter<File>>,
    signal: StreamWriter<BufWriter<File>>,
    last_flush_s: f64,
}

/// Raw streams reach the disk at least this often (bench seconds).
const FLUSH_PERIOD_S: f64 = 1.0;

impl Recorder {
    fn create(
        tube: usize,
        columns: &[&str],
        dir: &Path,
        now_s: f64,
    ) -> Result<Self, WorkflowError> {
        let io = |path: &Path, e: std::io::Error| WorkflowError::Io {
            path: path.to_path_buf(),
            detail: e.to_string(),
        };
        std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
        let open = |name: &str, cols: &[&str]| {
            let path = dir.join(name);
            let f = File::create(&path).map_err(|e| io(&path, e))?;
            StreamWriter::new(BufWriter::new(f), cols).map_err(|e| io(&path, e))
        };
        Ok(Self {
            tube,
            dir: dir.to_path_buf(),
            joint: open("joint.csv", &["alpha_deg"])?,
            signal: open("signal.csv", columns)?,
            last_flush_s: now_s,
        })
    }

    fn io(&self, e: std::io::Error) -> WorkflowError {
        WorkflowError::Io {
            path: self.dir.clone(),
            detail: e.to_string(),
        }
    }

    fn drain(&mut self, bench: &mut Bench<'_>) -> Result<(), WorkflowError> {
        // Write what each device delivered before reporting its failure.
        let joint = bench.actuators.drain_stream();
        let signal = bench.sensor.drain();
        for s in joint.as_deref().unwrap_or_default() {
            let alpha = s.alpha_deg.get(self.tube).copied().unwrap_or(f64::NAN);
            self.joint.row(s.time_s, &[alpha]).map_err(|e| self.io(e))?;
        }
        for s in signal.as_deref().unwrap_or_default() {
            self.signal
                .row(s.time_s, &s.values)
                .map_err(|e| self.io(e))?;
        }
        let now = bench.clock.now_s();
        if now - self.last_flush_s >= FLUSH_PERIOD_S {
            self.flush()?;
            self.last_flush_s = now;
        }
        joint?;
        signal?;
        Ok(())
    }

    fn flush(&mut self) -> Result<(), WorkflowError> {
        self.joint.flush().map_err(|e| self.io(e))?;
        self.signal.flush().map_err(|e| self.io(e))
    }

    /// Flushes and syncs both files to the disk.
    fn finish(self) -> Result<(), WorkflowError> {
        let dir = self.dir.clone();
        let io = |e: std::io::Error| WorkflowError::Io {
            path: dir.clone(),
            detail: e.to_string(),
        };
        for w in [self.joint, self.signal] {
            let f = w
                .into_inner()
                .map_err(io)?
                .into_inner()
                .map_err(|e| io(e.into_error()))?;
            f.sync_all().map_err(io)?;
        }
        Ok(())
    }
}

fn check_stop(bench: &mut Bench<'_>, stop: &AtomicBool) -> Result<(), WorkflowError> {
    if stop.load(Ordering::SeqCst) {
        bench.actuators.stop()?;
        return Err(WorkflowError::Interrupted);
    }
    Ok(())
}

fn rest(
    bench: &mut Bench<'_>,
    motion: &MotionSettings,
    stop: &AtomicBool,
    rec: &mut Recorder,
) -> Result<(), WorkflowError> {
    let steps = (motion.rest_s / motion.poll_s).ceil() as usize;
    for _ in 0..steps {
        check_stop(bench, stop)?;
        bench.clock.sleep_s(motion.poll_s);
        rec.drain(bench)?;
    }
    Ok(())
}

fn sweep(
    bench: &mut Bench<'_>,
    motion: &MotionSettings,
    limits: &JointLimits,
    alpha: &[f64],
    tp: &plan::TubePlan,
    stop: &AtomicBool,
    rec: &mut Recorder,
) -> Result<(), WorkflowError> {
    let i = tp.tube - 1;
    if alpha[i] < tp.alpha_start_deg - 1e-9 || alpha[i] > tp.alpha_end_deg + 1e-9 {
        return Err(WorkflowError::Plan(format!(
            "tube {}: refusing a rotation outside the planned sweep",
            tp.tube
        )));
    }
    let m = Move {
        alpha_deg: alpha.iter().map(|&a| Some(a)).collect(),
        beta_mm: vec![None; alpha.len()],
        rotation_speed_deg_s: motion.rotation_speed_deg_s,
        translation_speed_mm_s: motion.translation_speed_mm_s,
    };
    move_and_wait_inner(bench, motion, limits, &m, stop, Some(rec))
}

fn move_and_wait(
    bench: &mut Bench<'_>,
    motion: &MotionSettings,
    limits: &JointLimits,
    alpha: &[f64],
    beta: &[f64],
    stop: &AtomicBool,
) -> Result<(), WorkflowError> {
    let m = Move {
        alpha_deg: alpha.iter().map(|&a| Some(a)).collect(),
        beta_mm: beta.iter().map(|&b| Some(b)).collect(),
        rotation_speed_deg_s: motion.positioning_speed_deg_s,
        translation_speed_mm_s: motion.translation_speed_mm_s,
    };
    move_and_wait_inner(bench, motion, limits, &m, stop, None)
}

fn move_and_wait_inner(
    bench: &mut Bench<'_>,
    motion: &MotionSettings,
    limits: &JointLimits,
    m: &Move,
    stop: &AtomicBool,
    mut rec: Option<&mut Recorder>,
) -> Result<(), WorkflowError> {
    if let Some(a) = m
        .alpha_deg
        .iter()
        .flatten()
        .find(|a| !a.is_finite() || a.abs() > limits.alpha_limit_deg)
    {
        return Err(WorkflowError::Device(DeviceError::Limit(format!(
            "refusing to command α = {a:.3}° beyond ±{}°",
            limits.alpha_limit_deg
        ))));
    }
    bench.actuators.start_move(m)?;
    while bench.actuators.is_moving()? {
        check_stop(bench, stop)?;
        bench.clock.sleep_s(motion.poll_s);
        if let Some(r) = rec.as_deref_mut() {
            r.drain(bench)?;
        }
    }
    Ok(())
}
