//! The simulated world in real time, as the physical side of the protocol
//! emulators: the same physics as the simulated bench (Cosserat tips,
//! backlash, encoders, sensor noise and latency, true homes from a seed),
//! advanced to the wall-clock time of every call.
//!
//! [`GalilPlant`], [`TrackerWorld`] and [`LineWorld`] implement the
//! emulators' plant traits on one shared [`RealTimeWorld`], so the tip the
//! tracker sees is the one the controller's motors put there.

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Instant;

use ctcr_emulate::plant::{AxisMove, AxisPlant, LinePlant, TrackerFrame, TrackerPlant};
use ctcr_sensors::SensorKind;
use ctcr_sim::bench::{Axis, World};
use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion};

/// Servo tick of the emulated controller (s): the Galil default.
const SERVO_TICK_S: f64 = 0.001;

/// The Aurora measures at 40 Hz and numbers its frames at that rate; a
/// slower sample stream (the paper's 128 ms) delivers every n-th frame.
pub const AURORA_FRAME_S: f64 = 0.025;

/// A simulated world whose bench time is the wall time since it was built.
pub struct RealTimeWorld {
    world: Mutex<World>,
    start: Instant,
}

impl RealTimeWorld {
    /// Starts the world's clock now.
    pub fn new(world: World) -> Arc<Self> {
        Arc::new(Self {
            world: Mutex::new(world),
            start: Instant::now(),
        })
    }

    /// Runs `f` on the world advanced to now.
    pub fn with<R>(&self, f: impl FnOnce(&mut World) -> R) -> R {
        let mut w = self.lock();
        w.advance_to(self.start.elapsed().as_secs_f64());
        f(&mut w)
    }

    /// Runs `f` on the world as it is (no physics step), e.g. to read the
    /// truth.
    pub fn peek<R>(&self, f: impl FnOnce(&World) -> R) -> R {
        f(&self.lock())
    }

    fn lock(&self) -> MutexGuard<'_, World> {
        // A panic in another server thread leaves a consistent world: every
        // mutation is a single assignment.
        self.world.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// How a Galil controller's axes map onto the world's joints: letters
/// innermost tube first, and the encoder resolutions.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisMap {
    /// Rotation axis letters (A..H), innermost tube first.
    pub rotation_axes: String,
    /// Translation axis letters, innermost tube first.
    pub translation_axes: String,
    /// Rotation encoder counts per degree.
    pub counts_per_deg: f64,
    /// Translation encoder counts per millimetre.
    pub counts_per_mm: f64,
    /// β at zero counts (mm).
    pub translation_zero_mm: f64,
}

/// The emulated DMC-4080's eight axes on the world's motors.
pub struct GalilPlant {
    world: Arc<RealTimeWorld>,
    joints: [Option<Axis>; 8],
    map: AxisMap,
    /// `DP` offsets (counts) and the positions of unconnected axes.
    offset_counts: [i64; 8],
    idle_counts: [i64; 8],
}

impl GalilPlant {
    /// The plant for `map`; letters outside A..H or beyond the robot's
    /// tubes are refused.
    pub fn new(world: Arc<RealTimeWorld>, map: AxisMap) -> Result<Self, String> {
        let tubes = world.peek(|w| w.tubes());
        let mut joints = [None; 8];
        for (letters, make) in [
            (&map.rotation_axes, Axis::Rotation as fn(usize) -> Axis),
            (
                &map.translation_axes,
                Axis::Translation as fn(usize) -> Axis,
            ),
        ] {
            if letters.len() != tubes {
                return Err(format!(
                    "axes \"{letters}\" name {} axes for a robot of {tubes} tubes",
                    letters.len()
                ));
            }
            for (tube, c) in letters.chars().enumerate() {
                let k = match c.to_ascii_uppercase() {
                    c @ 'A'..='H' => c as usize - 'A' as usize,
                    _ => return Err(format!("axis letter '{c}' is not one of A..H")),
                };
                if joints[k].is_some() {
                    return Err(format!("axis {c} is named twice"));
                }
                joints[k] = Some(make(tube));
            }
        }
        Ok(Self {
            world,
            joints,
            map,
            offset_counts: [0; 8],
            idle_counts: [0; 8],
        })
    }

    fn counts_per_unit(&self, joint: Axis) -> f64 {
        match joint {
            Axis::Rotation(_) => self.map.counts_per_deg,
            Axis::Translation(_) => self.map.counts_per_mm,
        }
    }

    fn zero(&self, joint: Axis) -> f64 {
        match joint {
            Axis::Rotation(_) => 0.0,
            Axis::Translation(_) => self.map.translation_zero_mm,
        }
    }
}

impl AxisPlant for GalilPlant {
    fn axes(&self) -> usize {
        8
    }

    fn servo_ticks(&mut self) -> u64 {
        self.world
            .with(|w| (w.time_s() / SERVO_TICK_S).round() as u64)
    }

    fn snapshot(&mut self, axes: &[usize]) -> (u64, Vec<i64>) {
        // One world state for the tick and every axis: read one by one, the
        // world would advance between them and a record's positions would
        // belong to later instants than its sample number.
        let joints: Vec<Option<(Axis, f64, f64, i64)>> = axes
            .iter()
            .map(|&a| {
                self.joints.get(a).copied().flatten().map(|j| {
                    (
                        j,
                        self.counts_per_unit(j),
                        self.zero(j),
                        self.offset_counts[a],
                    )
                })
            })
            .collect();
        let (ticks, motor) = self.world.with(|w| {
            let ticks = (w.time_s() / SERVO_TICK_S).round() as u64;
            let motor: Vec<Option<f64>> = joints
                .iter()
                .map(|j| j.map(|(axis, ..)| w.motor_position(axis)))
                .collect();
            (ticks, motor)
        });
        let positions = axes
            .iter()
            .zip(joints.iter().zip(motor))
            .map(|(&a, (j, x))| match (j, x) {
                (Some((_, k, z, offset)), Some(x)) => ((x - z) * k).round() as i64 + offset,
                _ => self.idle_counts.get(a).copied().unwrap_or(0),
            })
            .collect();
        (ticks, positions)
    }

    fn position_counts(&mut self, axis: usize) -> i64 {
        match self.joints.get(axis).copied().flatten() {
            Some(j) => {
                let (k, z) = (self.counts_per_unit(j), self.zero(j));
                let x = self.world.with(|w| w.motor_position(j));
                ((x - z) * k).round() as i64 + self.offset_counts[axis]
            }
            None => self.idle_counts.get(axis).copied().unwrap_or(0),
        }
    }

    fn is_moving(&mut self, axis: usize) -> bool {
        match self.joints.get(axis).copied().flatten() {
            Some(j) => self.world.with(|w| w.is_axis_moving(j)),
            None => false,
        }
    }

    fn start_move(&mut self, axis: usize, m: AxisMove) {
        let AxisMove {
            target_counts,
            speed_counts_s,
            accel_counts_s2,
            decel_counts_s2,
        } = m;
        match self.joints.get(axis).copied().flatten() {
            Some(j) => {
                let (k, z) = (self.counts_per_unit(j), self.zero(j));
                let to = (target_counts - self.offset_counts[axis]) as f64 / k + z;
                // One symmetric profile: the slower of the two ramps.
                let accel = accel_counts_s2.min(decel_counts_s2) / k;
                self.world
                    .with(|w| w.start_axis_move(j, to, speed_counts_s / k, accel));
            }
            None => {
                if let Some(c) = self.idle_counts.get_mut(axis) {
                    *c = target_counts;
                }
            }
        }
    }

    fn stop(&mut self, axis: usize) {
        if let Some(j) = self.joints.get(axis).copied().flatten() {
            self.world.with(|w| w.stop_axis(j));
        }
    }

    fn define_position(&mut self, axis: usize, counts: i64) {
        if axis >= 8 {
            return;
        }
        self.offset_counts[axis] = 0;
        let raw = self.position_counts(axis);
        if self.joints[axis].is_some() {
            self.offset_counts[axis] = counts - raw;
        } else {
            self.idle_counts[axis] = counts;
        }
    }
}

/// The reference bench's EM set-up: where the field generator and the
/// reference tool sit in the robot base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerGeometry {
    /// Field generator frame → base frame (mm).
    pub base_from_generator: Isometry3<f64>,
    /// Reference tool frame → base frame (mm), what `reference_to_base` in
    /// bench.toml states.
    pub base_from_reference: Isometry3<f64>,
}

impl TrackerGeometry {
    /// A field generator 250 mm below the robot axis, turned so that none
    /// of its axes is a base axis (the driver's transforms are exercised),
    /// and the reference tool at `base_from_reference`.
    pub fn beside_the_robot(base_from_reference: Isometry3<f64>) -> Self {
        let rotation = Rotation3::from_euler_angles(0.4, -1.1, 2.3);
        Self {
            base_from_generator: Isometry3::from_parts(
                Translation3::new(30.0, -250.0, 120.0),
                UnitQuaternion::from_rotation_matrix(&rotation),
            ),
            base_from_reference,
        }
    }
}

fn quat(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.w, q.i, q.j, q.k]
}

/// The Aurora's view of the world: the tip coil and the reference tool in
/// the field generator's frame, frame numbers on the tracker's own clock.
pub struct TrackerWorld {
    world: Arc<RealTimeWorld>,
    geometry: TrackerGeometry,
    /// The simulated EM readout is relative to this origin (mm, base).
    readout_origin_mm: [f64; 3],
    latest: Option<TrackerFrame>,
    /// Bench time of frame 0 of the tracker's frame clock: the frames of a
    /// stream lie on one grid with its samples, as a real tracker's frame
    /// numbers count the instants it measures at.
    frame_origin_s: f64,
}

impl TrackerWorld {
    /// The tracker on an EM world whose sample period is a whole number of
    /// the Aurora's 25 ms frames (so that every sample is a frame).
    pub fn new(world: Arc<RealTimeWorld>, geometry: TrackerGeometry) -> Result<Self, String> {
        let (kind, y, period_s) = world.peek(|w| {
            let c = w.config();
            (c.sensor, c.em_reference_y_mm, c.sensor_period())
        });
        if kind != SensorKind::Em {
            return Err(format!(
                "the emulated Aurora needs an EM world, this one has a {kind} sensor"
            ));
        }
        let frames = period_s / AURORA_FRAME_S;
        if frames < 0.999 || (frames - frames.round()).abs() > 1e-6 {
            return Err(format!(
                "the emulated Aurora samples on its 25 ms frames; a period of {period_s} s is not a whole number of them"
            ));
        }
        Ok(Self {
            world,
            geometry,
            readout_origin_mm: [0.0, y, 0.0],
            latest: None,
            frame_origin_s: 0.0,
        })
    }

    /// The nearest sample period the tracker can deliver: whole frames.
    pub fn frame_period_s(period_s: f64) -> f64 {
        (period_s / AURORA_FRAME_S).round().max(1.0) * AURORA_FRAME_S
    }
}

impl TrackerPlant for TrackerWorld {
    fn start_tracking(&mut self) {
        // A new stream starts with new frames, never the last one of the
        // stream before.
        self.latest = None;
        let first_sample_s = self.world.with(|w| {
            w.set_sensor_on(true);
            w.next_sensor_time_s()
        });
        // Frame numbers count from power-up (bench time 0), on the grid of
        // this stream's sample instants.
        self.frame_origin_s =
            first_sample_s - (first_sample_s / AURORA_FRAME_S).floor() * AURORA_FRAME_S;
    }

    fn stop_tracking(&mut self) {
        self.latest = None;
        self.world.with(|w| w.set_sensor_on(false));
    }

    fn latest_frame(&mut self) -> Option<TrackerFrame> {
        let (samples, now, latency_s) = self.world.with(|w| {
            (
                w.take_sensor_samples(),
                w.time_s(),
                w.config().sensor_latency_s,
            )
        });
        let generator_from_base = self.geometry.base_from_generator.inverse();
        let reference = generator_from_base * self.geometry.base_from_reference;
        let origin = self.frame_origin_s;
        let frame_at = |t: f64| ((t - origin) / AURORA_FRAME_S).round().max(0.0) as u32;
        let mut f = self.latest.unwrap_or(TrackerFrame {
            // Before the first sample the tracker still counts frames (the
            // newest one whose latency has passed); the tool has no
            // position yet.
            frame: ((now - latency_s - origin) / AURORA_FRAME_S)
                .floor()
                .max(0.0) as u32,
            tool_mm: None,
            tool_quat: quat(&generator_from_base.rotation),
            reference_mm: [
                reference.translation.x,
                reference.translation.y,
                reference.translation.z,
            ],
            reference_quat: quat(&reference.rotation),
        });
        if let Some((t, v)) = samples.last() {
            let o = self.readout_origin_mm;
            let tool = generator_from_base * Point3::new(v[0] + o[0], v[1] + o[1], v[2] + o[2]);
            f.frame = frame_at(*t);
            f.tool_mm = Some([tool.x, tool.y, tool.z]);
            self.latest = Some(f);
        }
        Some(f)
    }
}

/// A microcontroller sampling the world's inductive or Hall sensor on its
/// own microsecond clock.
pub struct LineWorld {
    world: Arc<RealTimeWorld>,
}

impl LineWorld {
    /// The line sensor on an inductive or Hall world.
    pub fn new(world: Arc<RealTimeWorld>) -> Result<Self, String> {
        let kind = world.peek(|w| w.config().sensor);
        if kind == SensorKind::Em {
            return Err(
                "an EM tracker does not stream serial lines; emulate aurora for the em sensor"
                    .into(),
            );
        }
        Ok(Self { world })
    }
}

impl LinePlant for LineWorld {
    fn start(&mut self) {
        self.world.with(|w| w.set_sensor_on(true));
    }

    fn stop(&mut self) {
        self.world.with(|w| w.set_sensor_on(false));
    }

    fn take_samples(&mut self) -> Vec<(u64, Vec<f64>)> {
        self.world.with(|w| {
            w.take_sensor_samples()
                .into_iter()
                .map(|(t, v)| ((t * 1e6).round() as u64, v))
                .collect()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ctcr_devices::SensorPose;
    use ctcr_model::Robot;
    use ctcr_sim::bench::BenchConfig;

    fn world(sensor: SensorKind) -> Arc<RealTimeWorld> {
        let cfg = BenchConfig {
            sensor,
            sensor_jitter: 0.0,
            sensor_period_s: (sensor == SensorKind::Em).then_some(0.125),
            ..BenchConfig::default()
        };
        let w = World::build(
            Robot::paper(),
            cfg,
            &[-400.0, -300.0, -150.0],
            SensorPose {
                position_mm: [0.0, -20.0, 100.0],
            },
        )
        .unwrap();
        RealTimeWorld::new(w)
    }

    #[test]
    fn galil_counts_follow_the_motors_and_dp_only_shifts_the_reading() {
        let rt = world(SensorKind::Inductive);
        let mut g = GalilPlant::new(
            rt.clone(),
            AxisMap {
                rotation_axes: "ACE".into(),
                translation_axes: "BDF".into(),
                counts_per_deg: 150.0,
                counts_per_mm: 8960.0,
                translation_zero_mm: 0.0,
            },
        )
        .unwrap();
        // B is tube 1's translation: β = -400 mm.
        assert_eq!(g.position_counts(1), -400 * 8960);
        // A 1.5° move of tube 2's rotation (axis C) at 150 deg/s.
        g.start_move(
            2,
            AxisMove {
                target_counts: 225,
                speed_counts_s: 22_500.0,
                accel_counts_s2: 300_000.0,
                decel_counts_s2: 300_000.0,
            },
        );
        assert!(g.is_moving(2));
        std::thread::sleep(std::time::Duration::from_millis(100));
        assert!(!g.is_moving(2));
        assert_eq!(g.position_counts(2), 225);
        assert_eq!(rt.peek(|w| w.motor_position(Axis::Rotation(1))), 1.5);
        g.define_position(2, 0);
        assert_eq!(g.position_counts(2), 0);
        // An unconnected axis (H) holds what it was told.
        g.start_move(
            7,
            AxisMove {
                target_counts: 42,
                speed_counts_s: 1.0,
                accel_counts_s2: 1024.0,
                decel_counts_s2: 1024.0,
            },
        );
        assert_eq!(g.position_counts(7), 42);
        assert!(GalilPlant::new(
            rt,
            AxisMap {
                rotation_axes: "AC".into(),
                translation_axes: "BDF".into(),
                counts_per_deg: 1.0,
                counts_per_mm: 1.0,
                translation_zero_mm: 0.0
            }
        )
        .is_err());
    }

    #[test]
    fn tracker_frames_put_the_tip_back_in_the_base_frame_through_the_reference() {
        let rt = world(SensorKind::Em);
        let reference = Isometry3::from_parts(
            Translation3::new(0.0, -30.0, 10.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3),
        );
        let geometry = TrackerGeometry::beside_the_robot(reference);
        let mut t = TrackerWorld::new(rt, geometry).unwrap();
        t.start_tracking();
        std::thread::sleep(std::time::Duration::from_millis(400));
        let f = t.latest_frame().expect("a frame after 400 ms at 128 ms");
        // What a driver does: tool in the reference frame, then base.
        let q = |a: [f64; 4]| {
            UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(a[0], a[1], a[2], a[3]))
        };
        let generator_from_reference = Isometry3::from_parts(
            Translation3::new(f.reference_mm[0], f.reference_mm[1], f.reference_mm[2]),
            q(f.reference_quat),
        );
        let tool = f.tool_mm.unwrap();
        let in_reference =
            generator_from_reference.inverse() * Point3::new(tool[0], tool[1], tool[2]);
        let base = reference * in_reference;
        // The paper robot retracted: its tip is near the axis, ~0..10 mm out.
        assert!(base.x.abs() < 30.0 && base.y.abs() < 30.0, "{base}");
        assert!(base.z > -10.0 && base.z < 150.0, "{base}");
        // Frame numbers count the Aurora's 25 ms frames: 5 per 125 ms sample.
        std::thread::sleep(std::time::Duration::from_millis(300));
        let g = t.latest_frame().unwrap();
        let d = g.frame - f.frame;
        assert!((10..=15).contains(&d), "{} {}", f.frame, g.frame);
        assert_eq!(d % 5, 0, "whole samples apart");
        assert!(LineWorld::new(world(SensorKind::Em)).is_err());
    }

    #[test]
    fn line_samples_come_on_the_sensor_period_in_microseconds() {
        let rt = world(SensorKind::Hall);
        let mut l = LineWorld::new(rt).unwrap();
        l.start();
        std::thread::sleep(std::time::Duration::from_millis(200));
        let s = l.take_samples();
        assert!(s.len() >= 4, "{} samples in 200 ms at 32 ms", s.len());
        for w in s.windows(2) {
            // No jitter: exactly one 32 ms period apart (to the µs).
            assert!((w[1].0 as i64 - w[0].0 as i64 - 32_000).abs() <= 1);
            assert_eq!(w[0].1.len(), 3);
        }
        assert!(TrackerWorld::new(
            world(SensorKind::Hall),
            TrackerGeometry::beside_the_robot(Isometry3::identity())
        )
        .is_err());
    }
}
