//! Level 2 on the bench: after the rotational homes, the robot is driven
//! through designed configurations and the tracked tip is recorded at each
//! (the EM sensor through the same [`Sensor`](ctcr_devices::Sensor) trait
//! as S-7), into `level2/poses.csv` and `level2/tip_samples.csv`.
//!
//! Every configuration is reached the same way: all tubes to their homes
//! (aligned precurvatures, where no configuration snaps), then the
//! translations, then the rotations on one coordinated profile. The
//! relative angles α_i − α_1 then grow linearly from zero, which is the path
//! the design checked each configuration for snapping along (the ±3°
//! approach turns every tube alike and leaves them unchanged), so the robot
//! is on the branch the model predicts.
//!
//! A configuration the bench cannot take with the homes actually found
//! (beyond the rotation limit, or infeasible with the translation margin)
//! is skipped with a note rather than ending Level 2. A run that stopped
//! carries on (`resume`) after the last row of `poses.csv`, once the rows
//! there are checked to be this design's; a file is never truncated.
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
    /// Every configuration must stay feasible with each tube's translation
    /// off by up to this (mm): the offsets Level 2 identifies are unknown.
    pub margin_mm: f64,
    /// Carry on after the poses already in `poses.csv`.
    pub resume: bool,
    /// The session folder.
    pub dir: &'a Path,
}

/// What [`record_poses`] recorded.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseRecord {
    /// Every pose in `poses.csv` (those of an earlier, stopped run first).
    pub poses: Vec<Pose>,
    /// Configurations skipped, and why (1-based design numbers).
    pub skipped: Vec<String>,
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

/// Checks the settings before anything moves, and returns per
/// configuration why the bench cannot take it, if it cannot: one rotation
/// and one translation per tube, feasible for the model with the margin,
/// every rotation command (home plus designed rotation, ± the approach)
/// within the limit.
fn check_configs(run: &PoseRun<'_>) -> Result<Vec<Option<String>>, WorkflowError> {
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
    let why = |q: &Joints| -> Option<String> {
        if q.alpha_rad.len() != n || q.beta_m.len() != n {
            return Some("it has not one rotation and one translation per tube".into());
        }
        if let Err(e) = run.robot.check_joints(q) {
            return Some(format!("infeasible: {e}"));
        }
        if !ctcr_level2::feasible_with_margin(run.robot, q, run.margin_mm * 1e-3) {
            return Some(format!(
                "infeasible if a translation is off by {} mm",
                run.margin_mm
            ));
        }
        q.alpha_rad
            .iter()
            .zip(run.homes_deg)
            .enumerate()
            .find_map(|(i, (a, h))| {
                let cmd = a.to_degrees() + h;
                (!cmd.is_finite() || cmd.abs() + APPROACH_OVERSHOOT_DEG > run.limits.alpha_limit_deg)
                    .then(|| {
                        format!(
                            "tube {} would need α = {cmd:.3}° ± {APPROACH_OVERSHOOT_DEG}° beyond the limit ±{}°",
                            i + 1,
                            run.limits.alpha_limit_deg
                        )
                    })
            })
    };
    Ok(run.configs.iter().map(why).collect())
}

/// The poses an earlier, stopped run left in `poses.csv`, checked to be
/// the first configurations of this design (within encoder resolution).
fn earlier_poses(
    run: &PoseRun<'_>,
    path: &Path,
    usable: &[usize],
) -> Result<Vec<Pose>, WorkflowError> {
    let n = run.robot.len();
    let file = File::open(path).map_err(|e| crate::session::io_err(path, e))?;
    let poses = ctcr_level2::read_poses(std::io::BufReader::new(file), n).map_err(|e| {
        WorkflowError::Plan(format!(
            "cannot resume Level 2 from {}: {e}",
            path.display()
        ))
    })?;
    let mismatch = |k: usize| WorkflowError::Level2OtherDesign {
        pose: k + 1,
        path: path.to_path_buf(),
    };
    if poses.len() > usable.len() {
        return Err(mismatch(usable.len()));
    }
    for (k, p) in poses.iter().enumerate() {
        let q = &run.configs[usable[k]];
        let close = p
            .alpha_deg
            .iter()
            .zip(&q.alpha_rad)
            .all(|(a, d)| (a - d.to_degrees()).abs() < 0.05)
            && p.beta_mm
                .iter()
                .zip(&q.beta_m)
                .all(|(b, d)| (b - d * 1e3).abs() < 0.05);
        if !close {
            return Err(mismatch(k));
        }
    }
    Ok(poses)
}

/// Records the tip at every configuration of `run` the bench can take and
/// returns the poses (rotations relative to the homes, translations as
/// read, tips in the base frame).
///
/// `poses.csv` gets a row, and `tip_samples.csv` the samples behind it (in
/// the base frame too), as each pose is recorded (flushed at once), so a
/// run that stops keeps every pose taken so far; with `resume` it carries
/// on after them. The sensor must be an EM tracker. Ends with every tube at
/// its home.
pub fn record_poses(
    run: &PoseRun<'_>,
    bench: &mut Bench<'_>,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&Step),
) -> Result<PoseRecord, WorkflowError> {
    if bench.sensor.kind() != SensorKind::Em {
        return Err(WorkflowError::Level2NeedsTracker {
            sensor: bench.sensor.kind(),
        });
    }
    check_stop(bench, stop)?;
    let reasons = check_configs(run)?;
    let mut skipped = Vec::new();
    let mut usable = Vec::new();
    for (k, r) in reasons.into_iter().enumerate() {
        match r {
            Some(why) => skipped.push(format!("Level-2 configuration {} skipped: {why}", k + 1)),
            None => usable.push(k),
        }
    }
    let n = run.robot.len();
    let layout = SessionLayout::new(run.dir, n);
    let dir = layout.level2_dir();
    std::fs::create_dir_all(&dir).map_err(|e| io_err(&dir, e))?;
    let poses_path = layout.level2_poses();
    let samples_path = layout.level2_samples();
    let mut out = if run.resume && poses_path.is_file() {
        earlier_poses(run, &poses_path, &usable)?
    } else {
        Vec::new()
    };
    // Append to what is there; a file that exists is only ever extended.
    let open = |path: &Path, fresh: bool| -> Result<File, WorkflowError> {
        let mut o = std::fs::OpenOptions::new();
        if fresh {
            o.write(true).create_new(true);
        } else {
            o.append(true);
        }
        o.open(path).map_err(|e| {
            if e.kind() == std::io::ErrorKind::AlreadyExists {
                WorkflowError::Plan(format!(
                    "{} already holds Level-2 poses; resume the session to carry on after them, or move the folder's level2/ aside",
                    path.display()
                ))
            } else {
                io_err(path, e)
            }
        })
    };
    let fresh = out.is_empty();
    let mut poses_csv = csv::Writer::from_writer(open(&poses_path, fresh)?);
    // A stopped run may have written its poses' header but no sample yet.
    let samples_fresh = fresh || !samples_path.is_file();
    let mut samples_csv = csv::WriterBuilder::new()
        .has_headers(samples_fresh)
        .from_writer(open(&samples_path, samples_fresh)?);
    if fresh {
        poses_csv
            .write_record(ctcr_level2::header(n, false))
            .map_err(|e| io_err(&poses_path, e))?;
        poses_csv.flush().map_err(|e| io_err(&poses_path, e))?;
    }
    let reference = Vector3::from(run.reference_mm);
    let homes: Vec<Option<f64>> = run.homes_deg.iter().map(|&h| Some(h)).collect();
    let recorded = (|| -> Result<(), WorkflowError> {
        for &k in &usable[out.len()..] {
            let q = &run.configs[k];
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
                crate::rest(
                    bench,
                    run.settle_s,
                    run.motion.poll_s,
                    stop,
                    &mut |_| Ok(()),
                )?;
                let samples = sample_tip(run, bench, stop)?;
                readings.push(bench.actuators.read()?);
                for (t, p) in &samples {
                    let p = p + reference;
                    samples_csv
                        .serialize(SampleRow {
                            pose: out.len() + 1,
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
            let pose = Pose {
                alpha_deg: mean_of(&|r| &r.alpha_deg)
                    .iter()
                    .zip(run.homes_deg)
                    .map(|(a, h)| a - h)
                    .collect(),
                beta_mm: mean_of(&|r| &r.beta_mm),
                tip_mm: (means[0] + means[1]) / 2.0 + reference,
                quat: None,
            };
            poses_csv
                .write_record(ctcr_level2::pose_record(&pose, false))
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
    recorded.map(|()| PoseRecord {
        poses: out,
        skipped,
    })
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
