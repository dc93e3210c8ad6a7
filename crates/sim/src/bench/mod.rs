//! The simulated bench: a world of actuators, tubes and a sensor that
//! advances only when its [`SimClock`] sleeps, behind the device traits.
//!
//! Physics at `physics_period_s` (1 ms by default): every axis follows its
//! coordinated trapezoidal move; each tube's rotation passes through gear
//! backlash and is offset by its true home (the manual pre-calibration error,
//! unknown to the workflow); while the sensor streams, the tip comes from the
//! Cosserat model, warm-started from the previous physics step. Encoders read
//! the motors (before the backlash), quantised.

use std::cell::RefCell;
use std::rc::Rc;

use ctcr_devices::{Actuators, Clock, DeviceError, EncoderSample, Move, Sensor, SensorSample};
use ctcr_model::{FkSolver, Joints, Robot};
use ctcr_sensors::physics::{EmPhysics, HallPhysics, InductivePhysics};
use ctcr_sensors::{RingMagnet, SensorKind};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::motion::{Backlash, Trapezoid};
use crate::noise::quantize;
use crate::readout::{Physics, Readout};
use crate::SimError;

/// Bench settings (`bench.toml`); the defaults are the paper's bench.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct BenchConfig {
    /// Seed of noise and timing (and of the true homes unless `home_seed` is set).
    pub seed: u64,
    /// Seed of the true homes alone: the manual pre-calibration, shared by
    /// repeated runs of one series (paper III-B).
    pub home_seed: Option<u64>,
    /// Sensor kind.
    pub sensor: SensorKind,
    /// Spread of the true homes: uniform in ±this (deg).
    pub home_spread_deg: f64,
    /// Gear backlash of every rotation axis (deg).
    pub backlash_deg: f64,
    /// Rotation speed during S-7 (deg/s).
    pub rotation_speed_deg_s: f64,
    /// Rotation acceleration (deg/s²).
    pub rotation_accel_deg_s2: f64,
    /// Translation speed (mm/s).
    pub translation_speed_mm_s: f64,
    /// Translation acceleration (mm/s²).
    pub translation_accel_mm_s2: f64,
    /// Rotation encoder resolution (counts/deg).
    pub counts_per_deg: f64,
    /// Translation encoder resolution (counts/mm).
    pub counts_per_mm: f64,
    /// Rotation joint limit: |α| ≤ this (deg).
    pub alpha_limit_deg: f64,
    /// Encoder stream period (s).
    pub encoder_period_s: f64,
    /// Physics period (s).
    pub physics_period_s: f64,
    /// Sensor sample period (s); default per kind (4 / 32 / 128 ms).
    pub sensor_period_s: Option<f64>,
    /// Sensor latency (s).
    pub sensor_latency_s: f64,
    /// Jitter of the sensor's sample instants, uniform over this fraction
    /// of the period (host-stamped samples on the simulated bench). An
    /// emulated device samples on its own regular clock: 0.
    pub sensor_jitter: f64,
    /// Sensor noise σ (V, mT per axis, mm per axis); default per kind.
    pub sensor_noise: Option<f64>,
    /// A streaming sensor that delivers nothing for this long times out (s).
    pub sensor_timeout_s: f64,
    /// Target gap between target and sensor at home (mm); default per kind.
    pub gap_mm: Option<f64>,
    /// A fixed sensor pose (mm, base frame) for every tube; default: the
    /// planner places the sensor (S-1..S-3).
    pub sensor_pose_mm: Option<[f64; 3]>,
    /// EM reference frame offset along y (mm).
    pub em_reference_y_mm: f64,
    /// EM field distortion near metal: peak displacement (mm); 0 = none.
    pub em_distortion_mm: f64,
    /// Position of the metal part (mm, base frame).
    pub em_metal_mm: [f64; 3],
    /// Fault injection: the sensor stops delivering at this bench time (s
    /// after the start); `None` = never.
    pub sensor_dropout_at_s: Option<f64>,
}

impl Default for BenchConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            home_seed: None,
            sensor: SensorKind::Inductive,
            home_spread_deg: 5.0,
            backlash_deg: 0.5,
            rotation_speed_deg_s: 16.7,
            rotation_accel_deg_s2: 200.0,
            translation_speed_mm_s: 20.0,
            translation_accel_mm_s2: 100.0,
            counts_per_deg: 150.0,
            counts_per_mm: 8960.0,
            alpha_limit_deg: 180.0,
            encoder_period_s: 0.002,
            physics_period_s: 0.001,
            sensor_period_s: None,
            sensor_latency_s: 0.01,
            sensor_jitter: 0.1,
            sensor_noise: None,
            sensor_timeout_s: 0.5,
            gap_mm: None,
            sensor_pose_mm: None,
            em_reference_y_mm: -30.0,
            em_distortion_mm: 0.0,
            em_metal_mm: [0.0, -60.0, 150.0],
            sensor_dropout_at_s: None,
        }
    }
}

impl BenchConfig {
    /// Parses `bench.toml` text (missing keys take the paper's defaults).
    pub fn from_toml_str(text: &str) -> Result<Self, SimError> {
        let c: Self = toml::from_str(text)
            .map_err(|e| SimError::Setting(format!("bench file: {}", e.message())))?;
        c.validate()?;
        Ok(c)
    }

    /// Checks that every setting is usable.
    pub fn validate(&self) -> Result<(), SimError> {
        let positive = [
            ("rotation_speed_deg_s", self.rotation_speed_deg_s),
            ("rotation_accel_deg_s2", self.rotation_accel_deg_s2),
            ("translation_speed_mm_s", self.translation_speed_mm_s),
            ("translation_accel_mm_s2", self.translation_accel_mm_s2),
            ("counts_per_deg", self.counts_per_deg),
            ("counts_per_mm", self.counts_per_mm),
            ("alpha_limit_deg", self.alpha_limit_deg),
            ("encoder_period_s", self.encoder_period_s),
            ("physics_period_s", self.physics_period_s),
            ("sensor_timeout_s", self.sensor_timeout_s),
            ("sensor_period_s", self.sensor_period()),
        ];
        for (k, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(SimError::Setting(format!(
                    "bench: {k} must be a positive number"
                )));
            }
        }
        let non_negative = [
            ("home_spread_deg", self.home_spread_deg),
            ("backlash_deg", self.backlash_deg),
            ("sensor_latency_s", self.sensor_latency_s),
            ("sensor_jitter", self.sensor_jitter),
            ("sensor_noise", self.noise_sigma()),
            ("em_distortion_mm", self.em_distortion_mm),
        ];
        for (k, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(SimError::Setting(format!("bench: {k} must be ≥ 0")));
            }
        }
        if self.physics_period_s > 0.001 + 1e-12 || self.physics_period_s < 1e-5 {
            return Err(SimError::Setting(
                "bench: physics_period_s must lie between 10 µs and 1 ms".into(),
            ));
        }
        if self.encoder_period_s < 1e-5 || self.sensor_period() < 1e-5 {
            return Err(SimError::Setting(
                "bench: encoder and sensor periods must be at least 10 µs".into(),
            ));
        }
        if self.rotation_speed_deg_s < 0.1 || self.translation_speed_mm_s < 0.1 {
            return Err(SimError::Setting(
                "bench: speeds must be at least 0.1 deg/s and 0.1 mm/s".into(),
            ));
        }
        Ok(())
    }

    /// Sensor period (s).
    pub fn sensor_period(&self) -> f64 {
        self.sensor_period_s
            .unwrap_or(crate::readout::default_period_s(self.sensor))
    }

    /// Sensor noise σ.
    pub fn noise_sigma(&self) -> f64 {
        self.sensor_noise
            .unwrap_or(crate::readout::default_noise(self.sensor))
    }

    /// Gap at home the planner aims for (mm).
    pub fn gap(&self) -> f64 {
        self.gap_mm.unwrap_or(match self.sensor {
            SensorKind::Inductive => 0.8,
            SensorKind::Hall => 3.0,
            SensorKind::Em => 0.0,
        })
    }
}

pub use ctcr_devices::SensorPose;

/// A motor axis of the simulated actuation unit: tube `tube`'s rotation
/// (deg) or translation (mm).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axis {
    /// Rotation of a tube (0-based), in degrees.
    Rotation(usize),
    /// Translation of a tube (0-based), in millimetres.
    Translation(usize),
}

/// One axis' trapezoidal move, started at bench time `t0`.
#[derive(Debug, Clone, Copy)]
struct AxisMotion {
    t0: f64,
    profile: Trapezoid,
}

/// The simulated world.
pub struct World {
    cfg: BenchConfig,
    robot: Robot,
    solver: FkSolver,
    rng: ChaCha8Rng,
    /// Bench time since start (s) = `step · physics_period_s`; the bench
    /// clock adds `origin`. An integer step count keeps every clock exact.
    t: f64,
    step: u64,
    /// Motor positions one physics step ago, to read encoders between steps.
    prev_alpha_deg: Vec<f64>,
    prev_beta_mm: Vec<f64>,
    /// Tube rotations (after backlash) at the previous physics step.
    prev_tube_alpha_deg: Vec<f64>,
    origin: f64,
    true_home_deg: Vec<f64>,
    motor_alpha_deg: Vec<f64>,
    motor_beta_mm: Vec<f64>,
    backlash: Vec<Backlash>,
    tube_alpha_deg: Vec<f64>,
    /// Moves in progress: rotations 0..n, then translations n..2n.
    motions: Vec<Option<AxisMotion>>,
    /// Encoder stream.
    stream_period: Option<f64>,
    next_encoder_t: f64,
    encoder_buf: Vec<EncoderSample>,
    /// Sensor stream.
    readout: Readout,
    sensor_on: bool,
    next_sensor_t: f64,
    /// Samples taken: (bench time of the sample instant, values).
    sensor_buf: Vec<(f64, Vec<f64>)>,
    last_sensor_stamp: f64,
    uz0: Option<Vec<f64>>,
    /// Configuration of the last solve (a static robot needs no new one).
    last_q: Option<(Joints, [f64; 3])>,
    error: Option<String>,
}

/// Shared handle to the world (the devices and the clock hold clones).
pub type WorldRef = Rc<RefCell<World>>;

impl World {
    /// A new bench with the robot at joint zero (all tubes retracted to
    /// their start pose `beta0_mm`) and the sensor at `pose`.
    pub fn new(
        robot: Robot,
        cfg: BenchConfig,
        beta0_mm: &[f64],
        pose: SensorPose,
    ) -> Result<WorldRef, SimError> {
        Ok(Rc::new(RefCell::new(Self::build(
            robot, cfg, beta0_mm, pose,
        )?)))
    }

    /// [`World::new`] without the single-threaded handle: the protocol
    /// emulators share a world between threads behind a mutex.
    pub fn build(
        robot: Robot,
        cfg: BenchConfig,
        beta0_mm: &[f64],
        pose: SensorPose,
    ) -> Result<World, SimError> {
        cfg.validate()?;
        let n = robot.len();
        if beta0_mm.len() != n {
            return Err(SimError::Setting(
                "start pose needs one translation per tube".into(),
            ));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        // The true homes come from their own seed when one is given, so that
        // repeated runs share one manual pre-calibration.
        let mut home_rng = cfg.home_seed.map(ChaCha8Rng::seed_from_u64);
        let true_home_deg: Vec<f64> = (0..n)
            .map(|_| {
                let u: f64 = match home_rng.as_mut() {
                    Some(h) => h.gen(),
                    None => rng.gen(),
                };
                (u * 2.0 - 1.0) * cfg.home_spread_deg
            })
            .collect();
        let origin = 1.7e9 + rng.gen::<f64>() * 1e3;
        let readout = readout_for(&cfg, pose);
        let world = World {
            robot,
            // Tips within 10 nm: the simulated truth must be far finer
            // than the 0.0005° a calibration resolves (10 nm on a 20 mm
            // tip path is 0.00003°, and smooth in α).
            solver: FkSolver {
                tolerance_mm: 1e-5,
                ..FkSolver::default()
            },
            last_q: None,
            rng,
            t: 0.0,
            step: 0,
            prev_alpha_deg: vec![0.0; n],
            prev_beta_mm: beta0_mm.to_vec(),
            origin,
            motor_alpha_deg: vec![0.0; n],
            motor_beta_mm: beta0_mm.to_vec(),
            backlash: (0..n)
                .map(|_| Backlash::new(cfg.backlash_deg, 0.0))
                .collect(),
            tube_alpha_deg: vec![0.0; n],
            prev_tube_alpha_deg: vec![0.0; n],
            true_home_deg,
            motions: vec![None; 2 * n],
            stream_period: None,
            next_encoder_t: 0.0,
            encoder_buf: Vec::new(),
            readout,
            sensor_on: false,
            next_sensor_t: 0.0,
            sensor_buf: Vec::new(),
            last_sensor_stamp: 0.0,
            uz0: None,
            error: None,
            cfg,
        };
        Ok(world)
    }

    /// Bench time since the start (s).
    pub fn time_s(&self) -> f64 {
        self.t
    }

    /// Physics steps taken since the start (each `physics_period_s`).
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// The bench settings.
    pub fn config(&self) -> &BenchConfig {
        &self.cfg
    }

    /// Number of tubes.
    pub fn tubes(&self) -> usize {
        self.robot.len()
    }

    /// Motor position of an axis (deg or mm, before the backlash).
    pub fn motor_position(&self, axis: Axis) -> f64 {
        match axis {
            Axis::Rotation(i) => self.motor_alpha_deg[i],
            Axis::Translation(i) => self.motor_beta_mm[i],
        }
    }

    fn motion_slot(&self, axis: Axis) -> usize {
        match axis {
            Axis::Rotation(i) => i,
            Axis::Translation(i) => self.robot.len() + i,
        }
    }

    /// Starts a trapezoidal move of one axis to `to` at `speed` and
    /// `accel` (deg or mm per s, s²), replacing any move of that axis.
    pub fn start_axis_move(&mut self, axis: Axis, to: f64, speed: f64, accel: f64) {
        let from = self.motor_position(axis);
        let slot = self.motion_slot(axis);
        self.motions[slot] = (to != from && speed > 0.0 && accel > 0.0).then(|| AxisMotion {
            t0: self.t,
            profile: Trapezoid::new(from, to, speed, accel),
        });
    }

    /// Whether an axis is moving.
    pub fn is_axis_moving(&self, axis: Axis) -> bool {
        self.motions[self.motion_slot(axis)].is_some()
    }

    /// Stops an axis where it is.
    pub fn stop_axis(&mut self, axis: Axis) {
        let slot = self.motion_slot(axis);
        self.motions[slot] = None;
    }

    /// Starts or stops the sensor's sampling (the sensor's own clock: the
    /// first sample after a random phase within one period).
    pub fn set_sensor_on(&mut self, on: bool) {
        if on && !self.sensor_on {
            let phase = self.rng.gen::<f64>() * self.cfg.sensor_period();
            self.next_sensor_t = self.t + phase;
            self.last_sensor_stamp = self.t;
            self.sensor_buf.clear();
        }
        self.sensor_on = on;
    }

    /// Bench time of the sensor's next sample instant (its own clock, set
    /// when sampling starts): a device that numbers its frames, like an
    /// EM tracker, counts them on this grid.
    pub fn next_sensor_time_s(&self) -> f64 {
        self.next_sensor_t
    }

    /// Samples whose latency has passed by now, as (bench time of the
    /// sample instant, values in the sensor's unit), oldest first.
    pub fn take_sensor_samples(&mut self) -> Vec<(f64, Vec<f64>)> {
        let due = self.t - self.cfg.sensor_latency_s;
        let ready = self.sensor_buf.partition_point(|s| s.0 <= due + 1e-12);
        self.sensor_buf.drain(..ready).collect()
    }

    /// Why the simulated robot failed (no equilibrium), once.
    pub fn take_error(&mut self) -> Option<String> {
        self.error.take()
    }

    /// The true home of each tube (joint reading, deg): what only a
    /// simulation knows.
    pub fn true_home_deg(&self) -> &[f64] {
        &self.true_home_deg
    }

    /// Moves the sensor (S-1..S-3 done by the operator on a real bench).
    pub fn place_sensor(&mut self, pose: SensorPose) {
        self.readout = readout_for(&self.cfg, pose);
    }

    fn step_axes(&mut self, t: f64) {
        let n = self.robot.len();
        for slot in 0..2 * n {
            if let Some(m) = self.motions[slot] {
                let x = m.profile.position(t - m.t0);
                if slot < n {
                    self.motor_alpha_deg[slot] = x;
                } else {
                    self.motor_beta_mm[slot - n] = x;
                }
                if t - m.t0 >= m.profile.duration() {
                    self.motions[slot] = None;
                }
            }
        }
        for i in 0..self.motor_alpha_deg.len() {
            self.tube_alpha_deg[i] = self.backlash[i].step(self.motor_alpha_deg[i]);
        }
    }

    /// The joints a fraction `w` of the way from the previous physics step
    /// to this one.
    fn joints_between(&self, w: f64) -> Joints {
        let lerp = |a: f64, b: f64| a + w * (b - a);
        Joints {
            alpha_rad: self
                .prev_tube_alpha_deg
                .iter()
                .zip(&self.tube_alpha_deg)
                .zip(&self.true_home_deg)
                .map(|((a, b), h)| (lerp(*a, *b) - h).to_radians())
                .collect(),
            beta_m: self
                .prev_beta_mm
                .iter()
                .zip(&self.motor_beta_mm)
                .map(|(a, b)| lerp(*a, *b) * 1e-3)
                .collect(),
        }
    }

    /// Tip position (m) at joints `q`, reusing the last solve when the
    /// joints have not moved; `None` (and the error kept) when the model
    /// has no equilibrium there.
    fn tip_of(&mut self, q: Joints, t: f64) -> Option<[f64; 3]> {
        if let Some((q0, p0)) = &self.last_q {
            if *q0 == q {
                return Some(*p0);
            }
        }
        match self.solver.solve_from(&self.robot, &q, self.uz0.as_deref()) {
            Ok(s) => {
                self.uz0 = Some(s.uz0_per_m.clone());
                let p = [s.tip_m.x, s.tip_m.y, s.tip_m.z];
                self.last_q = Some((q, p));
                Some(p)
            }
            Err(e) => {
                self.error = Some(format!(
                    "the simulated robot has no equilibrium at t = {t:.3} s: {e}"
                ));
                None
            }
        }
    }

    /// Advances the world to bench time `t_end` (s since start).
    pub fn advance_to(&mut self, t_end: f64) {
        let dt = self.cfg.physics_period_s;
        while (self.step + 1) as f64 * dt <= t_end + 1e-12 {
            let t = (self.step + 1) as f64 * dt;
            self.prev_alpha_deg.copy_from_slice(&self.motor_alpha_deg);
            self.prev_beta_mm.copy_from_slice(&self.motor_beta_mm);
            self.prev_tube_alpha_deg
                .copy_from_slice(&self.tube_alpha_deg);
            self.step_axes(t);
            if self.sensor_on && self.error.is_none() {
                let period = self.cfg.sensor_period();
                while self.next_sensor_t <= t {
                    let t_take = self.next_sensor_t;
                    let jitter = if self.cfg.sensor_jitter > 0.0 {
                        (self.rng.gen::<f64>() - 0.5) * self.cfg.sensor_jitter * period
                    } else {
                        0.0
                    };
                    self.next_sensor_t += period + jitter;
                    let dropped = self.cfg.sensor_dropout_at_s.is_some_and(|d| t_take >= d);
                    if dropped {
                        continue;
                    }
                    // The robot where its joints are at the sample instant
                    // (linear between the physics steps): one solve per
                    // sample, warm from the last.
                    let w = ((t_take - (t - dt)) / dt).clamp(0.0, 1.0);
                    let q = self.joints_between(w);
                    if let Some(p) = self.tip_of(q, t_take) {
                        let p = distort(&self.cfg, p);
                        let values = self.readout.read(p, &mut self.rng);
                        self.last_sensor_stamp = t_take + self.cfg.sensor_latency_s;
                        self.sensor_buf.push((t_take, values));
                    } else {
                        break;
                    }
                }
            }
            if let Some(period) = self.stream_period {
                while self.next_encoder_t <= t + 1e-12 {
                    // The encoder reads the motors at its own sample time,
                    // between the last two physics steps.
                    let w = ((self.next_encoder_t - (t - dt)) / dt).clamp(0.0, 1.0);
                    let s = self.encoder_sample(self.next_encoder_t, w);
                    self.encoder_buf.push(s);
                    self.next_encoder_t += period;
                }
            }
            self.t = t;
            self.step += 1;
        }
    }

    /// Encoder reading at bench time `t`, a fraction `w` of the way from the
    /// previous physics step to the current one.
    fn encoder_sample(&self, t: f64, w: f64) -> EncoderSample {
        let mix = |prev: &[f64], now: &[f64], q: f64| -> Vec<f64> {
            prev.iter()
                .zip(now)
                .map(|(a, b)| quantize(a + w * (b - a), q))
                .collect()
        };
        EncoderSample {
            time_s: self.origin + t,
            alpha_deg: mix(
                &self.prev_alpha_deg,
                &self.motor_alpha_deg,
                1.0 / self.cfg.counts_per_deg,
            ),
            beta_mm: mix(
                &self.prev_beta_mm,
                &self.motor_beta_mm,
                1.0 / self.cfg.counts_per_mm,
            ),
        }
    }
}

fn readout_for(cfg: &BenchConfig, pose: SensorPose) -> Readout {
    let p = pose.position_mm.map(|v| v * 1e-3);
    let physics = match cfg.sensor {
        SensorKind::Inductive => Physics::Inductive(InductivePhysics {
            face_m: p,
            ..InductivePhysics::default()
        }),
        SensorKind::Hall => Physics::Hall(HallPhysics {
            position_m: p,
            magnet: RingMagnet::default(),
            background_t: [0.0; 3],
            dipole_axis: None,
        }),
        SensorKind::Em => Physics::Em(EmPhysics {
            reference_origin_m: [0.0, cfg.em_reference_y_mm * 1e-3, 0.0],
        }),
    };
    Readout {
        physics,
        noise_sigma: cfg.noise_sigma(),
    }
}

/// EM field distortion: displacement away from a metal part, decaying with
/// distance (Gaussian, 30 mm scale).
fn distort(cfg: &BenchConfig, p: [f64; 3]) -> [f64; 3] {
    if cfg.sensor != SensorKind::Em || cfg.em_distortion_mm == 0.0 {
        return p;
    }
    let m = cfg.em_metal_mm.map(|v| v * 1e-3);
    let d = [p[0] - m[0], p[1] - m[1], p[2] - m[2]];
    let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-9);
    let s = cfg.em_distortion_mm * 1e-3 * (-(r * r) / (2.0 * 0.03f64.powi(2))).exp() / r;
    [p[0] + s * d[0], p[1] + s * d[1], p[2] + s * d[2]]
}

/// The bench clock: sleeping advances the world.
pub struct SimClock(pub WorldRef);

impl Clock for SimClock {
    fn now_s(&self) -> f64 {
        let w = self.0.borrow();
        w.origin + w.t
    }
    fn sleep_s(&self, dt_s: f64) {
        let mut w = self.0.borrow_mut();
        let t = w.t + dt_s.max(0.0);
        w.advance_to(t);
    }
}

/// The simulated actuation unit.
pub struct SimActuators(pub WorldRef);

impl Actuators for SimActuators {
    fn tubes(&self) -> usize {
        self.0.borrow().robot.len()
    }

    fn start_move(&mut self, m: &Move) -> Result<(), DeviceError> {
        let mut w = self.0.borrow_mut();
        let n = w.robot.len();
        let limit = w.cfg.alpha_limit_deg;
        for a in m.alpha_deg.iter().flatten() {
            if a.abs() > limit + 1e-9 {
                return Err(DeviceError::Limit(format!(
                    "rotation target {a:.3}° is outside ±{limit}°"
                )));
            }
        }
        let targets: Vec<(Axis, f64)> =
            (0..n)
                .filter_map(|i| Some((Axis::Rotation(i), m.alpha_deg.get(i).copied().flatten()?)))
                .chain((0..n).filter_map(|i| {
                    Some((Axis::Translation(i), m.beta_mm.get(i).copied().flatten()?))
                }))
                .collect();
        let distances: Vec<f64> = targets
            .iter()
            .map(|&(ax, to)| (to - w.motor_position(ax)).abs())
            .collect();
        let lead_of = |rotation: bool| {
            targets
                .iter()
                .zip(&distances)
                .filter(|((ax, _), _)| matches!(ax, Axis::Rotation(_)) == rotation)
                .map(|(_, &d)| d)
                .fold(0.0, f64::max)
        };
        // The slowest axis (distance / speed) leads; the others scale its
        // profile to their distance, so every axis arrives at once.
        let (lead_rot, lead_tr) = (lead_of(true), lead_of(false));
        let (t_rot, t_tr) = (
            lead_rot / m.rotation_speed_deg_s.max(1e-9),
            lead_tr / m.translation_speed_mm_s.max(1e-9),
        );
        let (lead, v, a) = if t_rot >= t_tr {
            (
                lead_rot,
                m.rotation_speed_deg_s,
                w.cfg.rotation_accel_deg_s2,
            )
        } else {
            (
                lead_tr,
                m.translation_speed_mm_s,
                w.cfg.translation_accel_mm_s2,
            )
        };
        if lead <= 0.0 {
            return Ok(());
        }
        if v.is_nan() || v <= 0.0 {
            return Err(DeviceError::Refused {
                device: "simulated actuators".into(),
                command: "move".into(),
                reason: "speed must be positive".into(),
            });
        }
        for ((ax, to), d) in targets.into_iter().zip(distances) {
            let scale = d / lead;
            w.start_axis_move(ax, to, v * scale, a * scale);
        }
        Ok(())
    }

    fn is_moving(&mut self) -> Result<bool, DeviceError> {
        Ok(self.0.borrow().motions.iter().any(Option::is_some))
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        self.0
            .borrow_mut()
            .motions
            .iter_mut()
            .for_each(|m| *m = None);
        Ok(())
    }

    fn read(&mut self) -> Result<EncoderSample, DeviceError> {
        let w = self.0.borrow();
        Ok(w.encoder_sample(w.t, 1.0))
    }

    fn start_stream(&mut self, period_s: f64) -> Result<(), DeviceError> {
        let mut w = self.0.borrow_mut();
        w.stream_period = Some(period_s);
        w.next_encoder_t = w.t;
        w.encoder_buf.clear();
        Ok(())
    }

    fn drain_stream(&mut self) -> Result<Vec<EncoderSample>, DeviceError> {
        Ok(std::mem::take(&mut self.0.borrow_mut().encoder_buf))
    }

    fn stop_stream(&mut self) -> Result<(), DeviceError> {
        self.0.borrow_mut().stream_period = None;
        Ok(())
    }
}

/// The simulated sensor.
pub struct SimSensor(pub WorldRef);

impl Sensor for SimSensor {
    fn kind(&self) -> SensorKind {
        self.0.borrow().readout.kind()
    }

    fn columns(&self) -> Vec<&'static str> {
        self.0.borrow().readout.columns()
    }

    fn start(&mut self) -> Result<(), DeviceError> {
        let mut w = self.0.borrow_mut();
        w.sensor_on = false;
        w.set_sensor_on(true);
        Ok(())
    }

    fn drain(&mut self) -> Result<Vec<SensorSample>, DeviceError> {
        let mut w = self.0.borrow_mut();
        if let Some(e) = w.error.take() {
            return Err(DeviceError::Other {
                device: "simulated robot".into(),
                detail: e,
            });
        }
        let waited = w.t - w.last_sensor_stamp;
        if w.sensor_on && waited > w.cfg.sensor_timeout_s {
            return Err(DeviceError::Timeout {
                device: format!("{} sensor", w.cfg.sensor),
                what: "samples".into(),
                waited_s: waited,
            });
        }
        // A sample taken at t arrives `latency` later: deliver only those
        // whose stamp has passed on the bench clock.
        let (origin, latency) = (w.origin, w.cfg.sensor_latency_s);
        Ok(w.take_sensor_samples()
            .into_iter()
            .map(|(t, values)| SensorSample {
                time_s: origin + t + latency,
                values,
            })
            .collect())
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        self.0.borrow_mut().set_sensor_on(false);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_world_can_be_shared_between_threads() {
        fn send<T: Send>() {}
        send::<World>();
    }

    #[test]
    fn em_distortion_displaces_positions_near_the_metal_only() {
        let cfg = BenchConfig {
            sensor: SensorKind::Em,
            em_distortion_mm: 0.5,
            em_metal_mm: [0.0, -60.0, 150.0],
            ..BenchConfig::default()
        };
        let shift = |p_mm: [f64; 3]| {
            let p = p_mm.map(|v| v * 1e-3);
            let q = distort(&cfg, p);
            ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (q[2] - p[2]).powi(2)).sqrt() * 1e3
        };
        // 10 mm from the metal: e^(-1/18)·0.5 mm; 300 mm away: nothing.
        assert!((shift([0.0, -50.0, 150.0]) - 0.5 * (-1.0f64 / 18.0).exp()).abs() < 1e-9);
        assert!(shift([0.0, 0.0, 450.0]) < 1e-12);
        // Off by default.
        let p = [0.0, -0.05, 0.15];
        assert_eq!(distort(&BenchConfig::default(), p), p);
    }
}
