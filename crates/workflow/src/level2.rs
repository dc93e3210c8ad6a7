//! Level 2 on the bench: after the rotational homes, the robot is driven
//! through designed configurations and the tracked tip is recorded at each
//! (the EM sensor through the same [`Sensor`](ctcr_devices::Sensor) trait
//! as S-7), into `level2/poses.csv` and `level2/tip_samples.csv`.
//!
//! Every configuration is reached the same way: all tubes to their homes
//! (aligned precurvatures, where no configuration snaps), then the
//! translations, then the rotations to the designed ones. That is the path
//! along which the design checked each configuration for snapping, so the
//! robot is on the branch the model predicts.
//!
//! Gear backlash leaves each tube b/2 behind its last direction of motion,
//! which the encoders do not see. So the tip is recorded twice, with the
//! rotations approached from below and from above (as the later rounds of
//! the rotational calibration do), and the two means are averaged: the
//! backlash errors cancel to second order (b = 0.5° leaves well under 1 µm).

use std::fs::File;
use std::path::Path;
use std::sync::atomic::AtomicBool;

use ctcr_devices::Move;
use ctcr_level2::Pose;
use ctcr_model::{Joints, Robot};
use ctcr_sensors::SensorKind;
use nalgebra::Vector3;
use serde::Serialize;

use crate::layout::SessionLayout;
use crate::{
    check_stop, execute_move, Bench, JointLimits, MotionSettings, Step, WorkflowError,
    APPROACH_OVERSHOOT_DEG,
};

/// What to record.
#[derive(Debug, Clone)]
pub struct PoseRun<'a> {
    /// The robot as the model knows it (configurations are checked
    /// against its joint constraints before anything moves).
    pub robot: &'a Robot,
    /// The designed configurations: rotations relative to the homes (rad),
    /// translations as joint readings (m).
    pub configs: &'a [Joints],
    /// The calibrated rotational homes (joint readings, deg).
    pub homes_deg: &'a [f64],
    /// Joint limits.
    pub limits: &'a JointLimits,
    /// Motion settings (positioning speeds, polling).
    pub motion: &'a MotionSettings,
    /// The EM reference frame's origin in the base frame (mm): a tracker
    /// sample plus this is the tip in the base frame.
    pub reference_mm: [f64; 3],
    /// Rest after each configuration is reached, before sampling (s).
    pub settle_s: f64,
    /// Tracker samples averaged per configuration and approach side.
    pub samples_per_pose: usize,
    /// The session folder.
    pub dir: &'a Path,
}

/// A pose is refused if its tracker samples do not arrive within this
/// many bench seconds (a stream that stops altogether fails sooner, by the
/// sensor's own timeout).
const SAMPLING_LIMIT_S: f64 = 30.0;

/// One row of `tip_samples.csv`.
#[derive(Serialize)]
struct SampleRow {
    pose: usize,
    /// `below` or `above`: how the rotations were approached.
    approach: &'static str,
    time_s: f64,
    x_mm: f64,
    y_mm: f64,
    z_mm: f64,
}

/// A write failure of a Level-2 file (csv errors carry their io error).
fn io_err(path: &Path, e: impl Into<std::io::Error>) -> WorkflowError {
    crate::session::io_err(path, e.into())
}

/// Checks every configuration before anything moves: one rotation and one
/// translation per tube, feasible for the model, every rotation command
/// (home plus designed rotation) within the limit.
fn check_configs(run: &PoseRun<'_>) -> Result<(), WorkflowError> {
    let n = run.robot.len();
    if run.homes_deg.len() != n {
        return Err(WorkflowError::Level2Homes {
            tubes: n,
            homes: run.homes_deg.len(),
        });
    }
    if run.samples_per_pose == 0 || !(run.settle_s >= 0.0 && run.settle_s.is_finite()) {
        return Err(WorkflowError::Level2Sampling);
    }
    for (k, q) in run.configs.iter().enumerate() {
        if q.alpha_rad.len() != n || q.beta_m.len() != n {
            return Err(WorkflowError::Level2PoseShape { pose: k + 1 });
        }
        run.robot
            .check_joints(q)
            .map_err(|source| WorkflowError::InfeasiblePose {
                pose: format!("Level-2 pose {}", k + 1),
                source,
            })?;
        for (i, (a, h)) in q.alpha_rad.iter().zip(run.homes_deg).enumerate() {
            let cmd = a.to_degrees() + h;
            if !cmd.is_finite() || cmd.abs() + APPROACH_OVERSHOOT_DEG > run.limits.alpha_limit_deg {
                return Err(WorkflowError::Device(ctcr_devices::DeviceError::Limit(format!(
                    "Level-2 pose {}: tube {} would need α = {cmd:.3}° ± {APPROACH_OVERSHOOT_DEG}° beyond ±{}°; design the poses with a smaller rotation range",
                    k + 1,
                    i + 1,
                    run.limits.alpha_limit_deg
                ))));
            }
        }
    }
    Ok(())
}

/// Records the tip at every configuration of `run` and returns the poses
/// (rotations relative to the homes, translations and tip as read).
///
/// `poses.csv` gets a row, and `tip_samples.csv` the samples behind it, as
/// each pose is recorded (flushed at once), so a run that stops keeps every
/// pose taken so far. The sensor must be an EM tracker. Ends with every
/// tube at its home.
pub fn record_poses(
    run: &PoseRun<'_>,
    bench: &mut Bench<'_>,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&Step),
) -> Result<Vec<Pose>, WorkflowError> {
    if bench.sensor.kind() != SensorKind::Em {
        return Err(WorkflowError::Level2NeedsTracker {
            sensor: bench.sensor.kind(),
        });
    }
    check_configs(run)?;
    let n = run.robot.len();
    let layout = SessionLayout::new(run.dir, n);
    let dir = layout.level2_dir();
    std::fs::create_dir_all(&dir).map_err(|e| io_err(&dir, e))?;
    let poses_path = layout.level2_poses();
    let samples_path = layout.level2_samples();
    let mut poses_csv =
        csv::Writer::from_writer(File::create(&poses_path).map_err(|e| io_err(&poses_path, e))?);
    poses_csv
        .write_record(ctcr_level2::header(n, false))
        .map_err(|e| io_err(&poses_path, e))?;
    poses_csv.flush().map_err(|e| io_err(&poses_path, e))?;
    let mut samples_csv = csv::Writer::from_writer(
        File::create(&samples_path).map_err(|e| io_err(&samples_path, e))?,
    );
    let homes: Vec<Option<f64>> = run.homes_deg.iter().map(|&h| Some(h)).collect();
    let mut out = Vec::with_capacity(run.configs.len());
    let recorded = (|| -> Result<(), WorkflowError> {
        for (k, q) in run.configs.iter().enumerate() {
            progress(&Step::Level2Pose {
                pose: k + 1,
                poses: run.configs.len(),
            });
            // Aligned at the homes, then the translations, then the rotations.
            move_to(run, bench, stop, homes.clone(), vec![None; n])?;
            let beta: Vec<Option<f64>> = q.beta_m.iter().map(|b| Some(b * 1e3)).collect();
            move_to(run, bench, stop, homes.clone(), beta)?;
            let target: Vec<f64> = q
                .alpha_rad
                .iter()
                .zip(run.homes_deg)
                .map(|(a, h)| a.to_degrees() + h)
                .collect();
            let mut means = Vec::with_capacity(2);
            let mut readings = Vec::with_capacity(2);
            for (approach, side) in [("below", -1.0), ("above", 1.0)] {
                let pre: Vec<Option<f64>> = target
                    .iter()
                    .map(|a| Some(a + side * APPROACH_OVERSHOOT_DEG))
                    .collect();
                move_to(run, bench, stop, pre, vec![None; n])?;
                let at: Vec<Option<f64>> = target.iter().map(|&a| Some(a)).collect();
                move_to(run, bench, stop, at, vec![None; n])?;
                rest(run, bench, stop)?;
                let samples = sample_tip(run, bench, stop)?;
                readings.push(bench.actuators.read()?);
                for (t, p) in &samples {
                    samples_csv
                        .serialize(SampleRow {
                            pose: k + 1,
                            approach,
                            time_s: *t,
                            x_mm: p.x,
                            y_mm: p.y,
                            z_mm: p.z,
                        })
                        .map_err(|e| io_err(&samples_path, e))?;
                }
                samples_csv.flush().map_err(|e| io_err(&samples_path, e))?;
                means.push(
                    samples.iter().map(|(_, p)| p).sum::<Vector3<f64>>() / samples.len() as f64,
                );
            }
            let mean_of = |f: &dyn Fn(&ctcr_devices::EncoderSample) -> &Vec<f64>| -> Vec<f64> {
                (0..n)
                    .map(|i| readings.iter().map(|r| f(r)[i]).sum::<f64>() / readings.len() as f64)
                    .collect()
            };
            let enc_alpha = mean_of(&|r| &r.alpha_deg);
            let enc_beta = mean_of(&|r| &r.beta_mm);
            let mean = (means[0] + means[1]) / 2.0;
            let reference = Vector3::from(run.reference_mm);
            let pose = Pose {
                alpha_deg: enc_alpha
                    .iter()
                    .zip(run.homes_deg)
                    .map(|(a, h)| a - h)
                    .collect(),
                beta_mm: enc_beta,
                tip_mm: mean + reference,
                quat: None,
            };
            let row: Vec<String> = pose
                .alpha_deg
                .iter()
                .chain(&pose.beta_mm)
                .chain(pose.tip_mm.iter())
                .map(|v| v.to_string())
                .collect();
            poses_csv
                .write_record(&row)
                .map_err(|e| io_err(&poses_path, e))?;
            poses_csv.flush().map_err(|e| io_err(&poses_path, e))?;
            out.push(pose);
        }
        move_to(run, bench, stop, homes.clone(), vec![None; n])
    })();
    if recorded.is_err() {
        let _ = bench.actuators.stop();
        let _ = bench.sensor.stop();
    }
    recorded.map(|()| out)
}

fn move_to(
    run: &PoseRun<'_>,
    bench: &mut Bench<'_>,
    stop: &AtomicBool,
    alpha_deg: Vec<Option<f64>>,
    beta_mm: Vec<Option<f64>>,
) -> Result<(), WorkflowError> {
    let m = Move {
        alpha_deg,
        beta_mm,
        rotation_speed_deg_s: run.motion.positioning_speed_deg_s,
        translation_speed_mm_s: run.motion.translation_speed_mm_s,
    };
    execute_move(bench, &m, run.limits, run.motion.poll_s, stop, &mut |_| {
        Ok(())
    })
}

fn rest(run: &PoseRun<'_>, bench: &mut Bench<'_>, stop: &AtomicBool) -> Result<(), WorkflowError> {
    let steps = (run.settle_s / run.motion.poll_s).ceil() as usize;
    for _ in 0..steps {
        check_stop(bench, stop)?;
        bench.clock.sleep_s(run.motion.poll_s);
    }
    Ok(())
}

/// `samples_per_pose` tracker samples (bench time, position in the
/// reference frame, mm) taken with the robot at rest.
fn sample_tip(
    run: &PoseRun<'_>,
    bench: &mut Bench<'_>,
    stop: &AtomicBool,
) -> Result<Vec<(f64, Vector3<f64>)>, WorkflowError> {
    let columns = bench.sensor.columns();
    let col = |name: &str| columns.iter().position(|c| *c == name);
    let (Some(ix), Some(iy), Some(iz)) = (col("x_mm"), col("y_mm"), col("z_mm")) else {
        return Err(WorkflowError::Level2TrackerColumns {
            columns: columns.iter().map(|c| c.to_string()).collect(),
        });
    };
    let started = bench.clock.now_s();
    bench.sensor.start()?;
    let mut got = Vec::with_capacity(run.samples_per_pose);
    let taken = (|| -> Result<(), WorkflowError> {
        while got.len() < run.samples_per_pose {
            check_stop(bench, stop)?;
            if bench.clock.now_s() - started > SAMPLING_LIMIT_S {
                return Err(WorkflowError::Device(ctcr_devices::DeviceError::Timeout {
                    device: "tracker".into(),
                    what: format!("{} tip samples", run.samples_per_pose),
                    waited_s: SAMPLING_LIMIT_S,
                }));
            }
            bench.clock.sleep_s(run.motion.poll_s);
            for s in bench.sensor.drain()? {
                let v = |i: usize| s.values.get(i).copied().unwrap_or(f64::NAN);
                let p = Vector3::new(v(ix), v(iy), v(iz));
                // A tracker gap (tool out of volume) is no sample.
                if p.iter().all(|c| c.is_finite()) {
                    got.push((s.time_s, p));
                }
            }
        }
        Ok(())
    })();
    let stopped = bench.sensor.stop();
    taken?;
    stopped?;
    got.truncate(run.samples_per_pose);
    Ok(got)
}
