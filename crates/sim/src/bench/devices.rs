//! The world behind the device traits: its clock, actuation unit and sensor.

use ctcr_devices::{Actuators, Clock, DeviceError, EncoderSample, Move, Sensor, SensorSample};
use ctcr_sensors::SensorKind;

use super::{Axis, WorldRef};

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
