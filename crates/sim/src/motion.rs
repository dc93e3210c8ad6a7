//! Actuator motion: trapezoidal velocity profiles and gear backlash.

/// A point-to-point move with a trapezoidal (or triangular) velocity profile.
#[derive(Debug, Clone, Copy)]
pub struct Trapezoid {
    from: f64,
    to: f64,
    v: f64,
    a: f64,
    t_acc: f64,
    t_flat: f64,
}

impl Trapezoid {
    /// Move from `from` to `to` with speed limit `v_max` and acceleration `a_max` (> 0).
    pub fn new(from: f64, to: f64, v_max: f64, a_max: f64) -> Self {
        let dist = (to - from).abs();
        let t_acc_full = v_max / a_max;
        let (v, t_acc, t_flat) = if a_max * t_acc_full * t_acc_full >= dist {
            let t = (dist / a_max).sqrt();
            (a_max * t, t, 0.0)
        } else {
            (
                v_max,
                t_acc_full,
                (dist - a_max * t_acc_full * t_acc_full) / v_max,
            )
        };
        Self {
            from,
            to,
            v,
            a: a_max,
            t_acc,
            t_flat,
        }
    }

    /// Total duration (s).
    pub fn duration(&self) -> f64 {
        2.0 * self.t_acc + self.t_flat
    }

    /// Position at time `t` after the start (clamped).
    pub fn position(&self, t: f64) -> f64 {
        let s = if t <= 0.0 {
            0.0
        } else if t < self.t_acc {
            0.5 * self.a * t * t
        } else if t < self.t_acc + self.t_flat {
            0.5 * self.a * self.t_acc * self.t_acc + self.v * (t - self.t_acc)
        } else if t < self.duration() {
            let r = self.duration() - t;
            (self.to - self.from).abs() - 0.5 * self.a * r * r
        } else {
            (self.to - self.from).abs()
        };
        self.from + s * (self.to - self.from).signum()
    }
}

/// Dead-band backlash of total width `width`: the output follows the input
/// only once the input has taken up the play, lagging by width/2 while it drives.
#[derive(Debug, Clone, Copy)]
pub struct Backlash {
    width: f64,
    out: f64,
}

impl Backlash {
    /// Starts centred in the play at `input`.
    pub fn new(width: f64, input: f64) -> Self {
        Self {
            width: width.max(0.0),
            out: input,
        }
    }

    /// Output for the next input.
    pub fn step(&mut self, input: f64) -> f64 {
        let h = 0.5 * self.width;
        if input - self.out > h {
            self.out = input - h;
        } else if input - self.out < -h {
            self.out = input + h;
        }
        self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trapezoid_reaches_its_target_at_the_speed_limit() {
        let m = Trapezoid::new(-60.0, 60.0, 16.7, 200.0);
        assert!((m.position(m.duration()) - 60.0).abs() < 1e-12);
        let mid = 0.5 * m.duration();
        let v = (m.position(mid + 1e-3) - m.position(mid - 1e-3)) / 2e-3;
        assert!((v - 16.7).abs() < 1e-6);
        let back = Trapezoid::new(60.0, -60.0, 16.7, 200.0);
        assert!((back.position(mid) - (-m.position(mid))).abs() < 1e-9);
    }

    #[test]
    fn backlash_lags_by_half_its_width_in_each_direction() {
        let mut b = Backlash::new(1.0, 0.0);
        assert_eq!(b.step(0.3), 0.0);
        assert_eq!(b.step(2.0), 1.5);
        assert_eq!(b.step(1.2), 1.5);
        assert_eq!(b.step(0.0), 0.5);
    }
}
