//! The simulated world: axes, backlash, true homes, the Cosserat tip and
//! the sensor's sampling, advanced one physics step at a time.

use std::cell::RefCell;
use std::rc::Rc;

use ctcr_devices::EncoderSample;
use ctcr_model::{Continuation, FkSolver, Joints, Robot};
use ctcr_sensors::SensorKind;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{BenchConfig, SensorPose};
use crate::motion::{Backlash, Trapezoid};
use crate::noise::quantize;
use crate::readout::{Jitter, Readout, SampleClock};
use crate::SimError;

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
pub(super) struct AxisMotion {
    t0: f64,
    profile: Trapezoid,
}

/// The simulated world.
pub struct World {
    pub(super) cfg: BenchConfig,
    pub(super) robot: Robot,
    solver: FkSolver,
    rng: ChaCha8Rng,
    /// Bench time since start (s) = `step · physics_period_s`; the bench
    /// clock adds `origin`. An integer step count keeps every clock exact.
    pub(super) t: f64,
    step: u64,
    /// Motor positions one physics step ago, to read encoders between steps.
    prev_alpha_deg: Vec<f64>,
    prev_beta_mm: Vec<f64>,
    /// Tube rotations (after backlash) at the previous physics step.
    prev_tube_alpha_deg: Vec<f64>,
    pub(super) origin: f64,
    true_home_deg: Vec<f64>,
    motor_alpha_deg: Vec<f64>,
    motor_beta_mm: Vec<f64>,
    backlash: Vec<Backlash>,
    tube_alpha_deg: Vec<f64>,
    /// Moves in progress: rotations 0..n, then translations n..2n.
    pub(super) motions: Vec<Option<AxisMotion>>,
    /// Encoder stream.
    pub(super) stream_period: Option<f64>,
    pub(super) next_encoder_t: f64,
    pub(super) encoder_buf: Vec<EncoderSample>,
    /// Sensor stream.
    pub(super) readout: Readout,
    pub(super) sensor_on: bool,
    /// The sensor's sample instants, from the first start on.
    sensor_clock: Option<SampleClock>,
    /// Samples taken: (bench time of the sample instant, values).
    sensor_buf: Vec<(f64, Vec<f64>)>,
    pub(super) last_sensor_stamp: f64,
    /// Newton's starts along the sampled path, and the joints of its last
    /// solve (a static robot needs no new one).
    path: Continuation,
    /// Tip of the path's last solve (m).
    last_tip_m: Option<[f64; 3]>,
    pub(super) error: Option<String>,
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
            last_tip_m: None,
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
            sensor_clock: None,
            sensor_buf: Vec::new(),
            last_sensor_stamp: 0.0,
            path: Continuation::default(),
            error: None,
            cfg,
        };
        Ok(world)
    }

    /// The robot the world simulates (the truth).
    pub fn robot(&self) -> &Robot {
        &self.robot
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
            let (period, jitter) = (self.cfg.sensor_period(), self.cfg.sensor_jitter);
            let clock =
                SampleClock::start(self.t, period, Jitter::PerInterval(jitter), &mut self.rng);
            self.sensor_clock = Some(clock);
            self.last_sensor_stamp = self.t;
            self.sensor_buf.clear();
        }
        self.sensor_on = on;
    }

    /// Bench time of the sensor's next sample instant (its own clock, set
    /// when sampling starts): a device that numbers its frames, like an
    /// EM tracker, counts them on this grid.
    pub fn next_sensor_time_s(&self) -> f64 {
        self.sensor_clock.as_ref().map_or(0.0, SampleClock::next_s)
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
    fn tip_of(&mut self, q: &Joints, t: f64) -> Option<[f64; 3]> {
        if let (Some((q0, _)), Some(p0)) = (self.path.last(), self.last_tip_m) {
            if q0 == q {
                return Some(p0);
            }
        }
        match self.path.solve_tip(&self.solver, &self.robot, q) {
            Ok(tip) => {
                let p = [tip.x, tip.y, tip.z];
                self.last_tip_m = Some(p);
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
            // The clock leaves its slot while the samples use the rest of the world.
            let sampling = self.sensor_on && self.error.is_none();
            if let Some(mut clock) = sampling.then(|| self.sensor_clock.take()).flatten() {
                while clock.next_s() <= t {
                    let t_take = clock.next_s();
                    clock.advance(&mut self.rng);
                    let dropped = self.cfg.sensor_dropout_at_s.is_some_and(|d| t_take >= d);
                    if dropped {
                        continue;
                    }
                    // The robot where its joints are at the sample instant
                    // (linear between the physics steps): one solve per
                    // sample, started from the secant through the last two
                    // (Continuation).
                    let w = ((t_take - (t - dt)) / dt).clamp(0.0, 1.0);
                    let q = self.joints_between(w);
                    if let Some(p) = self.tip_of(&q, t_take) {
                        let p = distort(&self.cfg, p);
                        let values = self.readout.read(p, &mut self.rng);
                        self.last_sensor_stamp = t_take + self.cfg.sensor_latency_s;
                        self.sensor_buf.push((t_take, values));
                    } else {
                        break;
                    }
                }
                self.sensor_clock = Some(clock);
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
    pub(super) fn encoder_sample(&self, t: f64, w: f64) -> EncoderSample {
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

/// The bench's sensor at `pose`: tared, the paper's magnet for a Hall sensor.
fn readout_for(cfg: &BenchConfig, pose: SensorPose) -> Readout {
    let p = pose.position_mm.map(|v| v * 1e-3);
    Readout::new(cfg.sensor, p, cfg.em_reference_y_mm, cfg.noise_sigma())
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
