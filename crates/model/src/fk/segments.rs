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
    pub(super) steps: usize,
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
    pub(super) fn new(robot: &Robot, q: &Joints, max_step: f64) -> Result<Self, ModelError> {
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
            seg.steps = if seg.any_curved {
                ((seg.len / max_step).ceil() as usize).max(1)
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

    pub(super) fn dim(&self) -> usize {
        2 * self.n - 1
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
