//! Damped Newton on the shooting residual u_iz(end_i), with continuation
//! from the aligned configuration when a cold start fails.

use nalgebra::{Matrix3, Vector3};

use super::segments::{Setup, StepRule};
use super::{BackbonePoint, FkSolution, FkSolver, State};
use crate::robot::{Joints, Robot, MAX_TUBES};
use crate::ModelError;

/// Solves J Δ = b for n ≤ 4 by Gaussian elimination with partial pivoting.
pub(super) fn solve_small(
    j: &[[f64; MAX_TUBES]; MAX_TUBES],
    b: &[f64; MAX_TUBES],
    n: usize,
) -> Option<[f64; MAX_TUBES]> {
    let mut a = *j;
    let mut x = *b;
    for col in 0..n {
        let piv = (col..n).max_by(|&p, &q| a[p][col].abs().total_cmp(&a[q][col].abs()))?;
        if a[piv][col].abs() < 1e-300 {
            return None;
        }
        a.swap(col, piv);
        x.swap(col, piv);
        for row in col + 1..n {
            let f = a[row][col] / a[col][col];
            for c in col..n {
                a[row][c] -= f * a[col][c];
            }
            x[row] -= f * x[col];
        }
    }
    for col in (0..n).rev() {
        let mut v = x[col];
        for c in col + 1..n {
            v -= a[col][c] * x[c];
        }
        x[col] = v / a[col][col];
    }
    Some(x)
}

fn max_abs(r: &[f64; MAX_TUBES], n: usize) -> f64 {
    r[..n].iter().fold(0.0, |m, v| m.max(v.abs()))
}

impl FkSolver {
    pub(super) fn step_rule(&self) -> Result<StepRule, ModelError> {
        let ok = |x: f64| x > 0.0 && !x.is_nan();
        if !(ok(self.max_step_m) && ok(self.tolerance_mm) && ok(self.tolerance_per_m)) {
            return Err(ModelError::Joints(
                "solver step, tip tolerance and residual tolerance must be positive".into(),
            ));
        }
        Ok(StepRule {
            max_step_m: self.max_step_m,
            tolerance_m: self.tolerance_mm * 1e-3,
        })
    }

    /// Forward kinematics from a cold start: Newton from u_z(0) = 0, and if
    /// that fails (near a bifurcation, Newton can stall), continuation from
    /// the aligned configuration (where u_z ≡ 0 is exact) by rotating the
    /// tubes' relative angles to their targets, first the short way round,
    /// then the long way (which reaches the other solution branch).
    pub fn solve(&self, robot: &Robot, q: &Joints) -> Result<FkSolution, ModelError> {
        let first = self.solve_from(robot, q, None);
        match first {
            Err(ModelError::NotConverged { .. }) | Err(ModelError::Singular) => {
                let short = self.solve_by_homotopy(robot, q, false);
                if short.is_ok() {
                    return short;
                }
                self.solve_by_homotopy(robot, q, true).or(first)
            }
            other => other,
        }
    }

    /// Continuation from the aligned configuration to `q` in 36 steps.
    fn solve_by_homotopy(
        &self,
        robot: &Robot,
        q: &Joints,
        long_way: bool,
    ) -> Result<FkSolution, ModelError> {
        let tau = std::f64::consts::TAU;
        let a1 = q.alpha_rad[0];
        let delta: Vec<f64> = q
            .alpha_rad
            .iter()
            .map(|&a| {
                let d = (a - a1).rem_euclid(tau);
                let short = if d > 0.5 * tau { d - tau } else { d };
                if long_way && short != 0.0 {
                    short - tau * short.signum()
                } else {
                    short
                }
            })
            .collect();
        let steps = 36;
        let mut guess: Option<Vec<f64>> = Some(vec![0.0; robot.len()]);
        let mut last = Err(ModelError::Singular);
        for k in 1..=steps {
            let t = k as f64 / steps as f64;
            let qt = Joints {
                alpha_rad: delta.iter().map(|d| a1 + t * d).collect(),
                beta_m: q.beta_m.clone(),
            };
            last = self.solve_from(robot, &qt, guess.as_deref());
            match &last {
                Ok(sol) => guess = Some(sol.uz0_per_m.clone()),
                Err(_) => return last,
            }
        }
        last
    }

    /// Forward kinematics starting Newton from `uz0_guess` (1/m), e.g. the
    /// solution of a nearby configuration: the warm start for sweeps and
    /// Monte-Carlo studies.
    ///
    /// Damped Newton on the shooting residual u_iz(end_i). Each trial point
    /// is integrated once with frame and position but without
    /// sensitivities; only if it is not yet converged are the sensitivities
    /// (the exact Jacobian) computed there for the next step. The reported
    /// Jacobian is therefore the one at the last Newton iterate.
    pub fn solve_from(
        &self,
        robot: &Robot,
        q: &Joints,
        uz0_guess: Option<&[f64]>,
    ) -> Result<FkSolution, ModelError> {
        let setup = Setup::new(robot, q, self.step_rule()?)?;
        let n = setup.n;
        let mut u = [0.0; MAX_TUBES];
        if let Some(g) = uz0_guess {
            if g.len() == n && g.iter().all(|v| v.is_finite()) {
                u[..n].copy_from_slice(g);
            }
        }
        let residual = |x: &State| {
            let mut r = [0.0; MAX_TUBES];
            r[..n].copy_from_slice(&x[..n]);
            r
        };
        let sens_jacobian = |u: &[f64; MAX_TUBES]| {
            let (x, s) = setup.shoot(u);
            let mut j = [[0.0; MAX_TUBES]; MAX_TUBES];
            for i in 0..n {
                j[i][..n].copy_from_slice(&s[i][..n]);
            }
            (x, j)
        };
        let mut none = Vec::new();
        let (x, mut j) = sens_jacobian(&u);
        let mut r = residual(&x);
        let mut norm = max_abs(&r, n);
        let (mut tip, mut frame) = (Vector3::zeros(), Matrix3::identity());
        if norm <= self.tolerance_per_m {
            (tip, frame, _) = setup.integrate_full(&u, None, &mut none);
        }
        let mut it = 0;
        while norm > self.tolerance_per_m {
            if it >= self.max_iterations {
                return Err(ModelError::NotConverged {
                    iterations: it,
                    residual: norm,
                });
            }
            it += 1;
            let mut neg = [0.0; MAX_TUBES];
            for i in 0..n {
                neg[i] = -r[i];
            }
            let delta = solve_small(&j, &neg, n).ok_or(ModelError::Singular)?;
            // Backtracking: accept the first step length that reduces the residual.
            let mut t = 1.0;
            loop {
                let mut trial = u;
                for i in 0..n {
                    trial[i] += t * delta[i];
                }
                let (tp, tf, tx) = setup.integrate_full(&trial, None, &mut none);
                let rt = residual(&tx);
                let nt = max_abs(&rt, n);
                if nt.is_finite() && (nt < norm || t < 1e-3) {
                    u = trial;
                    r = rt;
                    norm = nt;
                    tip = tp;
                    frame = tf;
                    break;
                }
                t *= 0.5;
            }
            if norm > self.tolerance_per_m {
                j = sens_jacobian(&u).1;
            }
        }
        Ok(FkSolution {
            tip_m: tip,
            frame,
            uz0_per_m: u[..n].to_vec(),
            iterations: it,
            residual_per_m: norm,
            jacobian: (0..n).map(|r| j[r][..n].to_vec()).collect(),
        })
    }

    /// Backbone samples every `spacing_m` from the base plate to the tip
    /// (the last sample is the tip), for a solved configuration.
    pub fn backbone(
        &self,
        robot: &Robot,
        q: &Joints,
        solution: &FkSolution,
        spacing_m: f64,
    ) -> Result<Vec<BackbonePoint>, ModelError> {
        if !(spacing_m > 0.0 && spacing_m.is_finite()) {
            return Err(ModelError::Joints(
                "backbone spacing must be a positive length".into(),
            ));
        }
        let length: f64 = robot.tubes.iter().map(|t| t.length_m()).fold(0.0, f64::max);
        if length / spacing_m > 1e7 {
            return Err(ModelError::Joints(format!(
                "a backbone spacing of {:.3e} mm would give more than 10⁷ samples; use at least {:.3e} mm",
                spacing_m * 1e3,
                length / 1e7 * 1e3
            )));
        }
        let setup = Setup::new(robot, q, self.step_rule()?)?;
        let mut u = [0.0; MAX_TUBES];
        u[..setup.n].copy_from_slice(&solution.uz0_per_m);
        let mut out = Vec::new();
        setup.integrate_full(&u, Some(spacing_m), &mut out);
        Ok(out)
    }
}
