//! The arc length cut at every tube's curve start and end, and the
//! per-configuration constants (stiffnesses, boundary values) of the
//! torsion problem.

use super::{Sens, State, MAXD, MAXSEG};
use crate::robot::{Joints, Robot, MAX_TUBES};
use crate::ModelError;

#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Segment {
    pub(super) start: f64,
    pub(super) len: f64,
    pub(super) present: [bool; MAX_TUBES],
    pub(super) curved: [bool; MAX_TUBES],
    pub(super) any_curved: bool,
    /// RK4 steps across the segment, equal ones (the shooting and the full
    /// integration take the same).
    pub(super) steps: usize,
}

/// How long the RK4 steps may be: at most `max_step_m`, and short enough
/// that the integration error of the tip stays within `tolerance_m`.
#[derive(Debug, Clone, Copy)]
pub(super) struct StepRule {
    pub(super) max_step_m: f64,
    pub(super) tolerance_m: f64,
}

/// RK4's global error on a backbone of length L whose states turn at a
/// rate λ (1/m) is ≈ C·L·(λh)⁴. C is measured, not assumed: over 200 random
/// configurations of the paper robot and of one with three times its
/// precurvatures, the worst tip error against a 0.25 mm-step solution stays
/// below a fifth of the tolerance for tolerances from 1e-2 to 1e-6 mm with
/// this value (`examples/stepstudy.rs`; `tests/reference.rs` checks it).
const RK4_ERROR_CONSTANT: f64 = 2e-2;

impl StepRule {
    /// The step (m) for a segment whose states turn at `rate_per_m` on a
    /// backbone of `length_m`.
    fn step_m(&self, rate_per_m: f64, length_m: f64) -> f64 {
        if rate_per_m.is_nan() || rate_per_m <= 0.0 {
            return self.max_step_m;
        }
        let h =
            (self.tolerance_m / (RK4_ERROR_CONSTANT * length_m.max(1e-3))).powf(0.25) / rate_per_m;
        h.min(self.max_step_m)
    }
}

/// Per-configuration constants: stiffnesses, segments, boundary values.
#[derive(Debug, Clone)]
pub(super) struct Setup {
    pub(super) n: usize,
    pub(super) bend: [f64; MAX_TUBES],
    /// K_i κ_i.
    pub(super) w: [f64; MAX_TUBES],
    /// K_i / k_i · κ_i (torsion gain; divided by ΣK per segment).
    pub(super) gain: [f64; MAX_TUBES],
    pub(super) alpha: [f64; MAX_TUBES],
    pub(super) beta: [f64; MAX_TUBES],
    pub(super) segs: [Segment; MAXSEG],
    pub(super) nseg: usize,
    /// 1/ΣK over present tubes, per segment.
    pub(super) inv_ksum: [f64; MAXSEG],
}

impl Setup {
    pub(super) fn new(robot: &Robot, q: &Joints, rule: StepRule) -> Result<Self, ModelError> {
        robot.check_joints(q)?;
        let n = robot.len();
        let mut s = Setup {
            n,
            bend: [0.0; MAX_TUBES],
            w: [0.0; MAX_TUBES],
            gain: [0.0; MAX_TUBES],
            alpha: [0.0; MAX_TUBES],
            beta: [0.0; MAX_TUBES],
            segs: [Segment::default(); MAXSEG],
            nseg: 0,
            inv_ksum: [0.0; MAXSEG],
        };
        let mut ends = [0.0; MAX_TUBES];
        let mut curve_start = [0.0; MAX_TUBES];
        let mut cuts = [0.0; 2 * MAX_TUBES + 1];
        let mut nc = 1; // cuts[0] = 0
        let true_beta = robot.true_beta_m(&q.beta_m);
        for (i, t) in robot.tubes.iter().enumerate() {
            let kb = t.bending_stiffness();
            s.bend[i] = kb;
            s.w[i] = kb * t.kappa_per_m;
            s.gain[i] = kb / t.torsional_stiffness() * t.kappa_per_m;
            s.alpha[i] = q.alpha_rad[i];
            // The joint reading minus the tube's offset is its true β.
            let beta = true_beta[i];
            s.beta[i] = beta;
            ends[i] = beta + t.length_m();
            curve_start[i] = beta + t.straight_m;
            for c in [curve_start[i], ends[i]] {
                if c > 0.0 {
                    cuts[nc] = c;
                    nc += 1;
                }
            }
        }
        let cuts = &mut cuts[..nc];
        cuts.sort_by(|a, b| a.total_cmp(b));
        let backbone_m = cuts[nc - 1];
        let mut k = 0;
        for w in 1..nc {
            let (a, b) = (cuts[w - 1], cuts[w]);
            // Zero-length pieces (coincident ends) carry no state change.
            if b - a <= 1e-15 {
                continue;
            }
            let mid = 0.5 * (a + b);
            let mut seg = Segment {
                start: a,
                len: b - a,
                ..Segment::default()
            };
            let mut ksum = 0.0;
            for i in 0..n {
                seg.present[i] = mid < ends[i];
                seg.curved[i] = seg.present[i] && mid > curve_start[i] && s.w[i] != 0.0;
                if seg.present[i] {
                    ksum += s.bend[i];
                }
                seg.any_curved |= seg.curved[i];
            }
            // The rates at which the states turn here: the bending curvature
            // (at most the curved tubes' Σ K_j κ_j / ΣK; position and frame
            // turn with it) and the torsional wavenumber √(gain_i · that).
            let mut bend_max = 0.0;
            let mut gain_max: f64 = 0.0;
            for i in 0..n {
                if seg.curved[i] {
                    bend_max += s.w[i].abs();
                    gain_max = gain_max.max(s.gain[i].abs());
                }
            }
            bend_max /= ksum;
            // The twists θ_i turn at u_iz − u_1z: u_iz vanishes at the
            // tube's end and changes at most at gain_i · (bending) per metre,
            // so over the curved length left it is at most their product.
            let mut twist_max: f64 = 0.0;
            for i in 0..n {
                if seg.present[i] {
                    let curved_left = (ends[i] - a.max(curve_start[i])).max(0.0);
                    twist_max = twist_max.max(s.gain[i].abs() * bend_max * curved_left);
                }
            }
            let rate = bend_max
                .max((gain_max * bend_max).sqrt())
                .max(2.0 * twist_max);
            seg.steps = if seg.any_curved {
                ((seg.len / rule.step_m(rate, backbone_m)).ceil() as usize).max(1)
            } else {
                1
            };
            s.segs[k] = seg;
            s.inv_ksum[k] = 1.0 / ksum;
            k += 1;
        }
        s.nseg = k;
        Ok(s)
    }

    /// Twist of tube j relative to tube 1.
    #[inline]
    pub(super) fn theta(&self, x: &State, j: usize) -> f64 {
        if j == 0 {
            0.0
        } else {
            x[self.n + j - 1]
        }
    }

    /// Initial torsion state and sensitivities for unknowns u0.
    pub(super) fn initial(&self, u0: &[f64; MAX_TUBES]) -> (State, Sens) {
        let n = self.n;
        let mut x = [0.0; MAXD];
        let mut sens = [[0.0; MAX_TUBES]; MAXD];
        let psi0 = self.alpha[0] - self.beta[0] * u0[0];
        for i in 0..n {
            x[i] = u0[i];
            sens[i][i] = 1.0;
        }
        for i in 1..n {
            let psi = self.alpha[i] - self.beta[i] * u0[i];
            x[n + i - 1] = psi - psi0;
            sens[n + i - 1][i] = -self.beta[i];
            sens[n + i - 1][0] += self.beta[0];
        }
        (x, sens)
    }
}
